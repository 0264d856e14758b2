"""interreality run: one coupled run of the paper's experiment.

The command over `rig.run_experiment`. The record (CSV + JSON sidecar) is
written as the run goes, to runs/ unless --out is given.
"""

from __future__ import annotations

import contextlib
import sys
from typing import TYPE_CHECKING

from stability import check_memory

from .._common import UsageError, check_output, dump_json
from .._params import add_loop_flags, add_physics_flags, loop_parameters, rig_of, sim_options, whole
from .._progress import RecordProgress, progress_wanted

if TYPE_CHECKING:
    from rig import RunSpec

HELP = "one coupled run (real time or fast), recorded and classified"

DESCRIPTION = """\
One coupled run of the paper's experiment: the virtual pendulum of eq. (2)
driven by the measured angle of the real one, which the drive moves in
turn. The real pendulum is simulated (--backend sim, with optional realism)
or a device on a serial port (--backend serial:PORT with --rig). The record
(CSV of every step and a JSON sidecar) is written as the run goes; at the
end the final state (rest, mixed or runaway) is classified. On a terminal
a progress line shows the time, theta, phi and the state so far."""

EXAMPLES = """\
examples:
  interreality run --wbar 1.1 --abar 0.25
  interreality run --wbar 0.9 --abar 0.3 --realtime --plot run.png
  interreality run --wbar 1.0 --abar 0.2 --backend serial:/dev/ttyACM0 --rig rig.toml
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    add_physics_flags(p)
    add_loop_flags(p, "run")
    add_live_flags(p)


def add_live_flags(p) -> None:
    """--live and --http-port: the live view beside the run."""
    p.add_argument(
        "--live",
        action="store_true",
        help="serve a live view of the run in the browser (interreality monitor, on "
        "127.0.0.1) and print its address on stderr",
    )
    p.add_argument(
        "--http-port",
        default="0",
        metavar="P",
        help="TCP port of the live view, 0 for any free one (default: 0)",
    )


def check_backend(spec: str) -> str:
    """Refuse an unknown backend before anything runs."""
    from rig import parse_backend

    try:
        parse_backend(spec)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from exc
    return spec


def check_outputs(args):
    """--out and --plot: refuse existing files without --force and bad paths."""
    out = check_output(args.out, args.force, "--out") if args.out else None
    if out is not None and out.suffix.lower() != ".csv":
        raise UsageError(f"--out: expected a file ending in .csv, found {str(out)!r}")
    plot = check_output(args.plot, args.force, "--plot") if args.plot else None
    if plot is not None and plot.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise UsageError(
            f"--plot: expected a file ending in .png, .svg or .pdf, found {str(plot)!r}"
        )
    return out, plot


def run(args) -> int:
    """Parse, run, print."""
    rig = rig_of(args)
    params, extra, sources = loop_parameters(args, rig=rig)
    check_backend(args.backend)
    opts, limit = sim_options(args, extra["seed"], damping=params.damping_r)
    out, plot = check_outputs(args)
    if rig is not None and limit is None:
        limit = rig.drive_limit_rad
        sources["drive_limit"] = "rig"
    spec = build_spec(args, params, extra, sources, opts, limit, rig, extra["phi0_rad"])
    from rig import default_record_path, run_experiment

    path = out if out is not None else default_record_path("run")
    with live_view(args, path), progress_of(args, spec, path, "run"):
        outcome = run_experiment(spec, path, force=args.force)
    return emit(args, outcome.to_dict(), outcome.record, plot, _summary)


@contextlib.contextmanager
def live_view(args, path):
    """With --live: the monitor beside the run, following the record being written."""
    if not getattr(args, "live", False):
        yield
        return
    from rig import writing_path

    from ..monitor import LiveView
    from .monitor import _port

    view = LiveView(writing_path(path, args.force), _port(args.http_port))
    print(f"interreality: live view: {view.url}", file=sys.stderr, flush=True)
    try:
        yield
    finally:
        view.stop()


#: Planned memory per loop step of a run [bytes]: the loop's timing arrays (16) and the
#: record read back for the summary and the plot (text, frame and arrays, about 300).
BYTES_PER_STEP = 320

#: Planned memory per step of actuator delay [bytes] (the delay line of the sim backend).
BYTES_PER_DELAY_STEP = 16


def check_run_memory(n_steps: int, actuator_delay: int) -> None:
    """Refuse a run whose duration or actuator delay would not fit in memory."""
    check_memory("--duration", n_steps * BYTES_PER_STEP, f"a run of {n_steps} steps")
    check_memory(
        "--actuator-delay",
        actuator_delay * BYTES_PER_DELAY_STEP,
        f"an actuator delay of {actuator_delay} steps",
    )


def progress_of(args, spec: RunSpec, path, desc: str, coupled: bool = True) -> RecordProgress:
    """The progress display of a real-time or serial run (off in pipes, --json, -q)."""
    import math

    from rig import ClassifierConfig, writing_path

    timed = spec.realtime or spec.backend.startswith("serial:")
    cls = None
    if coupled:
        cpr = spec.rig.counts_per_rev if spec.rig is not None else spec.sim.counts_per_rev
        res = None if not cpr else 2 * math.pi / cpr
        floor = ClassifierConfig.amplitude_floor(res, spec.sim.noise_rad)
        cls = ClassifierConfig.for_loop(spec.params.dt_s, spec.params.f_r_hz, floor)
    return RecordProgress(
        writing_path(path, args.force),
        spec.n_steps,
        spec.params.dt_s,
        desc,
        cls,
        enabled=timed and progress_wanted(args),
    )


def build_spec(args, params, extra, sources, opts, limit, rig, phi0) -> RunSpec:
    """The RunSpec of the loop commands' flags (its size checked against the memory limit)."""
    from rig import RunSpec, n_steps_for

    check_run_memory(n_steps_for(extra["duration_s"], params.dt_s), opts.actuator_delay_steps)
    if args.backend.startswith("serial:"):
        from rig import spec as protocol

        lo, hi = (v / 1e6 for v in protocol()["dt_us_range"])
        if not lo <= params.dt_s <= hi:
            raise UsageError(
                f"--dt: a serial device samples every {lo:g} to {hi:g} s, found {params.dt_s:g}"
            )
    return RunSpec(
        params,
        extra["duration_s"],
        phi0,
        args.backend,
        opts,
        args.realtime,
        limit,
        whole("max-overruns", args.max_overruns),
        sources,
        rt_priority=whole("rt-priority", args.rt_priority),
        inputs={k: v for k, v in (("calibration", args.calibration), ("rig", args.rig)) if v},
        rig=rig,
    )


def emit(args, d: dict, record: str, plot, summary) -> int:
    """Draw the record if asked, then print the JSON or the summary."""
    if plot is not None:
        from rig import read_record

        from ..figures import plot_run

        plot_run(read_record(record), plot)
    d["plot"] = None if plot is None else str(plot)
    if args.json:
        dump_json(d)
    else:
        summary(d, sys.stdout)
    return 0


def _summary(d, f) -> None:
    from rig import run_text

    f.write(run_text(d))
    if d.get("plot"):
        f.write(f"plot: {d['plot']}\n")
