"""interreality calibrate: beta and f_r from free-decay recordings.

Thin layer over `ident.calibrate`; writes the calibration file (the schema
of `stability.read_calibration`) to calibrations/ unless --out is given.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from stability import (
    AMPLITUDE_OF_INTEREST_RAD,
    atomic_write_json,
    default_output_path,
    provenance,
)

from .._common import UsageError, check_output, dump_json, parse_number
from .._params import whole

if TYPE_CHECKING:
    from ident import ReadOptions

HELP = "calibrate beta and f_r from free decays (filterpy UKF, model selection)"


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument("files", nargs="+", metavar="FILE", help="recordings (text, CSV, MAT, records)")
    p.add_argument("--format", default="auto", choices=("auto", "csv", "text", "mat"))
    p.add_argument("--time-column", help="time column, NAME or INDEX (from 0)")
    p.add_argument("--angle-column", help="angle column, NAME or INDEX (from 0)")
    p.add_argument("--sigma-column", help="per-sample uncertainty column, NAME or INDEX")
    p.add_argument("--angle-unit", default="rad", choices=("rad", "deg", "counts"))
    p.add_argument("--counts-per-rev", help="encoder counts per revolution")
    p.add_argument("--sample-rate", help="sample rate [Hz] of a file without a time column")
    p.add_argument("--skip-rows", default="0", help="lines to skip before the data")
    p.add_argument("--angle-scale", default="1", help="factor on the angle")
    p.add_argument("--variable", help="MAT file: variable holding the angle")
    p.add_argument("--time-variable", help="MAT file: variable holding the times")
    p.add_argument("--row", default="0", help="MAT file: row of the angle (from 0)")
    p.add_argument("--segments", help="MAT file: cells to use, e.g. 0,1,3 (default all)")
    p.add_argument(
        "--time-unit", default="s", choices=("s", "ms", "us", "ns"), help="unit of the time column"
    )
    p.add_argument("--time-scale", help="seconds per unit of the time column (any other unit)")
    p.add_argument("--group-column", help="column naming the run or packet of each line")
    p.add_argument("--groups", help="groups to use, e.g. 1,3 (default all; with --group-column)")
    p.add_argument("--start", help="first time to use [s, the file's clock]")
    p.add_argument("--stop", help="last time to use [s, the file's clock]")
    p.add_argument(
        "--no-split",
        action="store_true",
        help="fit only the longest free decay of each recording (default: every event)",
    )
    p.add_argument(
        "--accept-implausible",
        action="store_true",
        help="fit even when the units look wrong (the finding stays a warning)",
    )
    p.add_argument(
        "--at-amplitude",
        default=str(AMPLITUDE_OF_INTEREST_RAD),
        help="amplitude [rad] of the equivalent linear damping (default 0.3)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="every warning on stderr")
    p.add_argument("--damping", default="auto", choices=("auto", "linear", "quadratic", "coulomb"))
    p.add_argument("--out", metavar="FILE", help="calibration file (default calibrations/...)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument("--plot", metavar="FILE", help="fit and residuals (PNG, SVG, PDF)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _col(v):
    if v is None:
        return None
    return int(v) if v.isdigit() else v


def read_options(args) -> ReadOptions:
    """ReadOptions from the flags."""
    from ident import ReadOptions, RecordingError

    cpr = None if args.counts_per_rev is None else whole("counts-per-rev", args.counts_per_rev, 1)
    rate = None if args.sample_rate is None else parse_number("sample-rate", args.sample_rate)
    segs = None
    if args.segments:
        try:
            segs = tuple(int(s) for s in args.segments.split(","))
        except ValueError:
            raise UsageError(
                f"--segments: expected whole numbers separated by commas, found {args.segments!r}"
            ) from None
    groups = None
    if args.groups:
        if not args.group_column:
            raise UsageError("--groups: expected --group-column NAME with it")
        groups = tuple(g.strip() for g in args.groups.split(",") if g.strip())
    tscale = None if args.time_scale is None else parse_number("time-scale", args.time_scale)
    start = None if args.start is None else parse_number("start", args.start)
    stop = None if args.stop is None else parse_number("stop", args.stop)
    try:
        return ReadOptions(
            format=args.format,
            time_column=_col(args.time_column),
            angle_column=_col(args.angle_column),
            sigma_column=_col(args.sigma_column),
            angle_unit=args.angle_unit,
            counts_per_rev=cpr,
            sample_rate_hz=rate,
            skip_rows=whole("skip-rows", args.skip_rows),
            angle_scale=parse_number("angle-scale", args.angle_scale),
            variable=args.variable,
            time_variable=args.time_variable,
            row=whole("row", args.row),
            segments=segs,
            time_unit=args.time_unit,
            time_scale=tscale,
            group_column=_col(args.group_column),
            groups=groups,
            start_s=start,
            stop_s=stop,
            accept_implausible=args.accept_implausible,
        )
    except RecordingError as exc:
        raise UsageError(f"--{exc}") from exc


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def run(args) -> int:
    """Parse, calibrate, write, print."""
    from ident import RecordingError, calibrate

    opts = read_options(args)
    amp = parse_number("at-amplitude", args.at_amplitude)
    if not 0 < amp < math.pi:
        raise UsageError(f"--at-amplitude: expected an amplitude in (0, pi) rad, found {amp:g}")
    files = [Path(f) for f in args.files]
    for f in files:
        if f.is_dir():
            raise UsageError(f"{f}: is a folder; expected a recording file")
    for i, a in enumerate(files):
        for b in files[:i]:
            if a == b or _same_file(a, b):
                raise UsageError(f"{a}: given twice (also as {b}); expected each recording once")
    for flag, o in (("--out", args.out), ("--plot", args.plot)):
        if o is not None and any(Path(o) == f or _same_file(Path(o), f) for f in files):
            raise UsageError(
                f"{flag}: {o} is one of the recordings; an output never overwrites an input"
            )
    out = (
        check_output(args.out, args.force, "--out")
        if args.out
        else default_output_path("calibrations", "calibration", ".json")
    )
    plot = check_output(args.plot, args.force, "--plot") if args.plot else None
    if plot is not None and plot.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise UsageError(
            f"--plot: expected a file ending in .png, .svg or .pdf, found {str(plot)!r}"
        )
    try:
        result = calibrate(
            args.files, opts, args.damping, at_amplitude_rad=amp, split=not args.no_split
        )
    except RecordingError as exc:
        raise UsageError(str(exc)) from exc
    meta = provenance(
        {
            "damping": args.damping,
            "at_amplitude_rad": amp,
            "split": not args.no_split,
            **{k: v for k, v in opts.__dict__.items()},
        },
        {},
        {f"file{i}": f for i, f in enumerate(args.files)},
    )
    d = result.to_dict(meta)
    atomic_write_json(out, d)
    if plot is not None:
        from ..figures import plot_calibration

        plot_calibration(result, plot, metadata=meta)
    d["out"] = str(out)
    d["plot"] = None if plot is None else str(plot)
    shown = (
        result.warning_details
        if args.verbose
        else [w for w in result.warning_details if w["rank"] == "consequence"][:1]
    )
    for w in shown:
        print(f"interreality: warning: {w['text']}", file=sys.stderr)
    rest = len(result.warning_details) - len(shown)
    if rest and not args.verbose:
        print(f"interreality: {rest} more notes (-v, or warnings in the JSON)", file=sys.stderr)
    if args.json:
        dump_json(d)
    else:
        _summary(result, d, sys.stdout)
    return 0


def _eq_text(eq: dict) -> str:
    txt = (
        f"equivalent linear beta at {eq['amplitude_rad']:g} rad = {eq['beta_per_s']:.4g} +- "
        f"{eq['beta_sigma']:.2g} 1/s"
    )
    if not eq["linear_theory_applies"]:
        txt += " (Coulomb: diverges as the amplitude goes to zero; no small-amplitude value)"
    return txt


def _model_text(r) -> str:
    c = r.coefficients if hasattr(r, "coefficients") else r["damping_coefficients"]
    m = r.damping_model if hasattr(r, "damping_model") else r["damping_model"]
    if m == "quadratic":
        return f"quadratic damping, c_q = {c['quadratic_per_rad']:.3g} 1/rad"
    if m == "coulomb":
        return f"Coulomb friction, c_c = {c['coulomb_rad_per_s2']:.3g} rad/s^2"
    return "linear damping"


def _summary(result, d, f) -> None:
    for r in result.per_file:
        f.write(
            f"{r.source}: f_r = {r.f_r:.6g} +- {r.f_r_sigma:.2g} Hz (stat {r.f_r_sigma_stat:.2g}, "
            f"sys {r.f_r_sigma_sys:.2g}), beta = {r.beta:.4g} +- {r.beta_sigma:.2g} 1/s "
            f"({_model_text(r)}); {_eq_text(r.equivalent)}\n"
        )
    if len(result.per_file) > 1:
        worst = (result.pulls or {}).get("max_abs", {}).get("f_r")
        f.write(
            f"combined: f_r = {result.f_r:.6g} +- {result.f_r_sigma:.2g} Hz (scatter "
            f"{result.f_r_scatter:.2g}), beta = {result.beta:.4g} +- {result.beta_sigma:.2g} "
            f"1/s ({result.damping_model} most often); {_eq_text(result.equivalent)}"
            + (f"; largest pull between decays {worst:.1f}" if worst is not None else "")
            + "\n"
        )
    f.write(f"calibration: {d['out']}\n")
    if d.get("plot"):
        f.write(f"plot: {d['plot']}\n")
