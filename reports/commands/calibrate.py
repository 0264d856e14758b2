"""interreality calibrate: beta and f_r from free-decay recordings.

The command over `ident.calibrate`; writes the calibration file (the schema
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
    default_output_path,
    provenance,
    write_calibration,
)

from .._common import UsageError, check_output, dump_json, parse_number
from .._params import add_output_flags, whole
from .._progress import log, progress_bar

if TYPE_CHECKING:
    from ident import ReadOptions

HELP = "calibrate beta and f_r from free decays, with their uncertainties"

DESCRIPTION = """\
The damping rate beta and natural frequency f_r of the real pendulum, with
standard uncertainties, fitted to one or more free-decay recordings (records
of interreality record-decay, or any text, CSV or MAT file of time and
angle). The damping model (linear, quadratic or Coulomb) is chosen by the
data unless --damping names one. The calibration file is written to
calibrations/ unless --out is given; --calibration FILE of the other
commands reads it."""

EXAMPLES = """\
examples:
  interreality calibrate runs/20260101-120000-decay.csv
  interreality calibrate data/real/jensen-benard/pendulum_free_swing_data_0*.txt --plot fit.png
  interreality calibrate trial.txt --time-column 0 --angle-column 2 --angle-unit deg --json
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument(
        "files",
        nargs="+",
        metavar="FILE",
        help="recordings: records of record-decay, text, CSV or MAT files (required)",
    )
    p.add_argument(
        "--format",
        default="auto",
        choices=("auto", "csv", "text", "mat"),
        help="file format; auto decides by the suffix and the content",
    )
    p.add_argument(
        "--time-column",
        help="time column [s], NAME or INDEX from 0 (default: one named like time, t or "
        "t_s, else column 0)",
    )
    p.add_argument(
        "--angle-column",
        help="angle column, NAME or INDEX from 0 (default: one named like theta or angle, "
        "else column 1)",
    )
    p.add_argument(
        "--sigma-column",
        help="per-sample standard uncertainty of the angle, NAME or INDEX from 0, in the "
        "angle's unit (default: none)",
    )
    p.add_argument(
        "--angle-unit",
        default="rad",
        choices=("rad", "deg", "counts"),
        help="unit of the angle column (counts needs --counts-per-rev)",
    )
    p.add_argument(
        "--counts-per-rev",
        help="encoder counts per revolution; also sets the resolution (default: none)",
    )
    p.add_argument(
        "--sample-rate",
        help="sample rate [Hz] of a file without a time column (default: none)",
    )
    p.add_argument("--skip-rows", default="0", help="lines to skip before the data [lines]")
    p.add_argument(
        "--angle-scale",
        default="1",
        help="factor on the angle after the unit conversion [dimensionless]",
    )
    p.add_argument(
        "--variable", help="MAT file: variable holding the angle (default: the only large one)"
    )
    p.add_argument(
        "--time-variable",
        help="MAT file: variable holding the times [s] (default: one named time...)",
    )
    p.add_argument("--row", default="0", help="MAT file: row of the angle, from 0")
    p.add_argument("--segments", help="MAT file: cells to use, e.g. 0,1,3 (default: all)")
    p.add_argument(
        "--time-unit",
        default="s",
        choices=("s", "ms", "us", "ns"),
        help="unit of the time column",
    )
    p.add_argument(
        "--time-scale",
        help="seconds per unit of the time column, for any other unit [s] (default: none, "
        "--time-unit)",
    )
    p.add_argument(
        "--group-column",
        help="column naming the run or packet of each line, NAME or INDEX (default: none)",
    )
    p.add_argument("--groups", help="groups to use, e.g. 1,3, with --group-column (default: all)")
    p.add_argument("--start", help="first time to use [s, the file's clock] (default: the first)")
    p.add_argument("--stop", help="last time to use [s, the file's clock] (default: the last)")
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
        help="amplitude at which the equivalent linear damping is stated [rad]",
    )
    p.add_argument(
        "--damping",
        default="auto",
        choices=("auto", "linear", "quadratic", "coulomb"),
        help="damping model; auto selects it by the data (information criterion)",
    )
    add_output_flags(
        p,
        "calibration file, JSON (default: calibrations/<time>-calibration.json)",
        "fit and residuals, PNG, SVG or PDF (default: none)",
    )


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
    bar = progress_bar(args, len(args.files), "file", "calibrate") if len(args.files) > 1 else None

    def progress(done, total, path):
        log.info("calibrated %s (%d/%d)", path, done, total)
        if bar is not None:
            bar.update(1)

    try:
        result = calibrate(
            args.files,
            opts,
            args.damping,
            at_amplitude_rad=amp,
            split=not args.no_split,
            progress=progress,
        )
    except RecordingError as exc:
        raise UsageError(str(exc)) from exc
    finally:
        if bar is not None:
            bar.close()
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
    d = write_calibration(out, result.to_dict(meta))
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


def _summary(result, d, f) -> None:
    lines = result.summary().splitlines()
    f.write("".join(ln + "\n" for ln in lines if not ln.startswith("warning: ")))
    f.write(f"calibration: {d['out']}\n")
    if d.get("plot"):
        f.write(f"plot: {d['plot']}\n")
