"""interreality report: theory, simulation and experiment side by side.

The command over `reports.report.make_report`. With no inputs it runs the
whole pipeline on the paper's parameters, with an emulated experiment
(clearly labelled); with inputs it compares them. Writes report.html
(self-contained), report.pdf, report.json and the figures (PNG, SVG) into
--out (default report/<time>-report). A section that cannot be made (the
emulated experiment on a machine too busy even at real time) is reported as
failed, with its reason and recompute command, in the HTML, the PDF and
report.json, while every other section is written; the exit status is then 1.
"""

from __future__ import annotations

import sys

from .._common import UsageError, dump_json
from .._progress import log as logger
from .._progress import progress_wanted

HELP = "comparison report (HTML, PDF, JSON): theory, simulation, experiment"

DESCRIPTION = """\
Theory, simulation and experiment side by side, in one self-contained
HTML page, a PDF and a JSON of every number. With no inputs it runs the
whole pipeline on the paper's parameters with an emulated experiment
(labelled as such); with a calibration, free decays, run records or sweep
stores it compares those. Everything goes into --out: report.html,
report.pdf, report.json and the figures (PNG, SVG)."""

EXAMPLES = """\
examples:
  interreality report --quick
  interreality report --decay runs/*-decay.csv --experiment runs/*-run.csv
  interreality report --calibration calibrations/cal.json --sweep sweeps/s.zarr --out rep
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument(
        "--calibration",
        metavar="FILE",
        help="calibration file: beta, f_r and their uncertainties (default: none; the "
        "decays' if --decay, else the paper's values)",
    )
    p.add_argument(
        "--decay",
        metavar="FILE",
        nargs="+",
        default=[],
        help="free-decay recordings to calibrate (default: none)",
    )
    p.add_argument(
        "--experiment",
        metavar="PATH",
        nargs="+",
        default=[],
        help="run records (.csv) and sweep stores (.zarr, .nc) made on the rig or the "
        "emulator (default: none, an emulated experiment)",
    )
    p.add_argument(
        "--sweep",
        metavar="PATH",
        help="a simulated sweep store to use (default: none, swept here)",
    )
    p.add_argument(
        "--rig",
        metavar="FILE",
        help="rig file of the experiment: the latency check-rig measured sets the calibrated "
        "theory's delay (default: the rig in the run records, else none)",
    )
    p.add_argument("--out", metavar="DIR", help="report folder (default: report/<time>-report)")
    p.add_argument("--force", action="store_true", help="overwrite an existing report")
    p.add_argument(
        "--quick", action="store_true", help="coarser grids and shorter runs (a quick look)"
    )
    p.add_argument(
        "--json", action="store_true", help="one JSON object on stdout instead of the summary"
    )


def run(args) -> int:
    """Compose the report, print where it is."""
    import shlex

    from ..inputs import InputError
    from ..report import ReportRequest, make_report

    req = ReportRequest(
        calibration=args.calibration,
        decays=tuple(args.decay),
        experiments=tuple(args.experiment),
        sweep=args.sweep,
        rig=args.rig,
        out=args.out,
        force=args.force,
        quick=args.quick,
        command=shlex.join(["interreality", *getattr(args, "argv", sys.argv[1:])]),
    )

    shown = progress_wanted(args)

    def log(message):
        # the steps on a terminal; in a pipe or with --json only with -v
        if shown:
            print(f"interreality: {message}", file=sys.stderr, flush=True)
        else:
            logger.info(message)

    try:
        res = make_report(req, log=log)
    except InputError as exc:
        raise UsageError(str(exc)) from None
    d = res.to_dict()
    for f in d["failed"]:
        # a failed section is a warning: on stderr in a pipe and with --json too
        logger.warning(
            f"section failed: {f['section']}: {f['reason']}; recompute: {f['recompute']}"
        )
    if args.json:
        dump_json(d)
    else:
        sys.stdout.write(res.summary())
    return 1 if d["failed"] else 0
