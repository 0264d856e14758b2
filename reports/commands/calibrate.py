"""interreality calibrate: beta and f_r from free-decay recordings.

The command over `ident.calibrate`; writes the calibration file (the schema
of `stability.read_calibration`) to calibrations/ unless --out is given.
"""

from __future__ import annotations

import sys

from ident import ReadOptions, RecordingError, calibrate
from stability import atomic_write_json, default_output_path, provenance

from .._common import UsageError, check_output, dump_json, parse_number
from .._params import whole
from .._progress import log, progress_bar

HELP = "calibrate beta and f_r from free decays (filterpy UKF, model selection)"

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
        "--damping",
        default="auto",
        choices=("auto", "linear", "quadratic", "coulomb"),
        help="damping model; auto selects it by the data (information criterion)",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        help="calibration file, JSON (default: calibrations/<time>-calibration.json)",
    )
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument(
        "--plot", metavar="FILE", help="fit and residuals, PNG, SVG or PDF (default: none)"
    )
    p.add_argument(
        "--json", action="store_true", help="one JSON object on stdout instead of the summary"
    )


def _col(v):
    if v is None:
        return None
    return int(v) if v.isdigit() else v


def read_options(args) -> ReadOptions:
    """ReadOptions from the flags."""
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
        )
    except RecordingError as exc:
        raise UsageError(f"--{exc}") from exc


def run(args) -> int:
    """Parse, calibrate, write, print."""
    opts = read_options(args)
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
        result = calibrate(args.files, opts, args.damping, progress=progress)
    except RecordingError as exc:
        raise UsageError(str(exc)) from exc
    finally:
        if bar is not None:
            bar.close()
    meta = provenance(
        {"damping": args.damping, **{k: v for k, v in opts.__dict__.items()}},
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
    for w in result.warnings:
        print(f"interreality: warning: {w}", file=sys.stderr)
    if args.json:
        dump_json(d)
    else:
        _summary(result, d, sys.stdout)
    return 0


def _summary(result, d, f) -> None:
    for r in result.per_file:
        f.write(
            f"{r.source}: beta = {r.beta:.5g} +- {r.beta_sigma:.2g} 1/s, f_r = "
            f"{r.f_r:.6g} +- {r.f_r_sigma:.2g} Hz ({r.damping_model} damping, "
            f"{r.samples} samples, residual rms {r.residual_rms_rad:.3g} rad)\n"
        )
    if len(result.per_file) > 1:
        f.write(
            f"combined: beta = {result.beta:.5g} +- {result.beta_sigma:.2g} 1/s "
            f"(scatter {result.beta_scatter:.2g}), f_r = {result.f_r:.6g} +- "
            f"{result.f_r_sigma:.2g} Hz (scatter {result.f_r_scatter:.2g})\n"
        )
    f.write(f"calibration: {d['out']}\n")
    if d.get("plot"):
        f.write(f"plot: {d['plot']}\n")
