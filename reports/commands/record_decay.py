"""interreality record-decay: a free decay with zero drive, for calibration.

Thin layer over `rig.record_decay`; the record has the format of a run's
(phi and f''_v empty).
"""

from __future__ import annotations

import math
import sys

from rig import RunSpec, record_decay

from .._common import UsageError, dump_json, parse_number
from .._params import add_loop_flags, add_physics_flags, loop_parameters, sim_options, whole
from .run import check_backend, check_outputs

HELP = "free decay of the (simulated) real pendulum, zero drive"


def add_parser(p) -> None:
    """Flags of the subcommand."""
    add_physics_flags(p, coupling=False)
    p.add_argument("--theta0", default="0.3", help="release angle [rad] (default 0.3)")
    add_loop_flags(p, "decay")


def run(args) -> int:
    """Parse, record, print."""
    params, extra, sources = loop_parameters(args, coupling=False)
    check_backend(args.backend)
    theta0 = parse_number("theta0", args.theta0)
    if not abs(theta0) < math.pi:
        raise UsageError(f"--theta0: expected |theta0| < pi, found {args.theta0!r}")
    opts, limit = sim_options(args, extra["seed"], theta0)
    out, plot = check_outputs(args)
    spec = RunSpec(
        params,
        extra["duration_s"],
        0.0,
        args.backend,
        opts,
        args.realtime,
        limit,
        whole("max-overruns", args.max_overruns),
        sources,
        rt_priority=whole("rt-priority", args.rt_priority),
        inputs={"calibration": args.calibration} if args.calibration else {},
    )
    outcome = record_decay(spec, out, force=args.force)
    r = outcome.result
    d = {
        "record": outcome.record,
        "steps": r.steps,
        "theta0": theta0,
        "theta_final": r.theta_final_rad,
        "beta": params.beta_v_per_s,
        "f_r": params.f_r_hz,
        "dt": params.dt_s,
        "duration": extra["duration_s"],
        "backend": args.backend,
        "backend_options": {k: v for k, v in opts.__dict__.items()},
        "seed": opts.seed,
        "sources": sources,
        "timing": None if r.timing is None else r.timing.to_dict(),
    }
    if plot is not None:
        from rig import read_record

        from ..figures import plot_run

        plot_run(read_record(outcome.record), plot)
    d["plot"] = None if plot is None else str(plot)
    if args.json:
        dump_json(d)
    else:
        sys.stdout.write(
            f"free decay from theta0 = {theta0:g} rad, {r.steps} steps of "
            f"{params.dt_s:g} s; theta_final = {r.theta_final_rad:.4g} rad\n"
            f"record: {outcome.record}\n"
        )
    return 0
