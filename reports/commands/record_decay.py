"""interreality record-decay: a free decay with zero drive, for calibration.

The command over `rig.record_decay`; the record has the format of a run's
(phi and f''_v empty).
"""

from __future__ import annotations

import math
import sys

from stability import ModelParameters

from .._common import UsageError, parse_number
from .._params import add_loop_flags, add_physics_flags, loop_parameters, rig_of, sim_options
from .._progress import log
from .run import build_spec, check_backend, check_outputs, emit, progress_of

HELP = "free decay of the (simulated) real pendulum, zero drive"

DESCRIPTION = """\
A free decay of the real pendulum with zero drive, recorded for
calibration (interreality calibrate reads the record). The simulated
pendulum is released from --theta0; on a serial device, release the
pendulum by hand: the record says where it started. The record has the
format of a run's, with phi and f''_v empty."""

EXAMPLES = """\
examples:
  interreality record-decay --duration 30 --noise 0.002 --seed 1
  interreality record-decay --backend serial:/dev/ttyACM0 --rig rig.toml --realtime
  interreality record-decay --true-beta 0.5 --live
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    add_physics_flags(p, coupling=False)
    p.add_argument(
        "--theta0",
        help="release angle of the simulated pendulum [rad]; a serial device cannot set it: "
        "the pendulum starts where the hand releases it (default: 0.3)",
    )
    add_loop_flags(p, "decay")
    p.add_argument(
        "--live",
        action="store_true",
        help="follow beta and f_r with the online estimator while recording (printed "
        "on stderr once a second)",
    )


def run(args) -> int:
    """Parse, record, print."""
    rig = rig_of(args)
    params, extra, sources = loop_parameters(args, coupling=False)
    check_backend(args.backend)
    serial = args.backend.startswith("serial:")
    if serial:
        log.warning(
            "a serial device cannot set theta0%s: release the pendulum by hand; the record "
            "says where it started (theta_start_rad)",
            f" (--theta0 {args.theta0} not used)" if args.theta0 is not None else "",
        )
    theta0 = 0.3 if args.theta0 is None else parse_number("theta0", args.theta0)
    if not abs(theta0) < math.pi:
        raise UsageError(f"--theta0: expected |theta0| < pi, found {args.theta0!r}")
    opts, limit = sim_options(args, extra["seed"], theta0, params.damping_r)
    out, plot = check_outputs(args)
    if rig is not None and limit is None:
        limit = rig.drive_limit_rad
        sources["drive_limit"] = "rig"
    spec = build_spec(args, params, extra, sources, opts, limit, rig, 0.0)
    live, on_sample = None, None
    if args.live:
        live, on_sample = _live(params, opts, theta0)
    from rig import default_record_path, record_decay

    path = out if out is not None else default_record_path("decay")
    display = progress_of(args, spec, path, "decay", coupled=False)
    display.enabled = display.enabled and not args.live  # --live prints its own lines
    with display:
        outcome = record_decay(spec, path, force=args.force, on_sample=on_sample)
    r = outcome.result
    d = {
        "record": outcome.record,
        "steps": r.steps,
        "release_s": outcome.release_s,
        "theta0": theta0,
        "theta0_set": not serial,
        "theta_start": outcome.theta_start_rad,
        "theta_final": r.theta_final_rad,
        **ModelParameters.of(params).to_dict(),  # beta, f_r, dt, delay_steps, velocity, beta_r
        "duration": extra["duration_s"],
        "backend": args.backend,
        "backend_options": {k: v for k, v in opts.__dict__.items()},
        "seed": opts.seed,
        "sources": sources,
        "timing": None if r.timing is None else r.timing.to_dict(),
        "live": None if live is None else live.estimate(),
    }
    return emit(args, d, outcome.record, plot, _summary)


def _summary(d, f) -> None:
    start = d["theta_start"] if d["theta_start"] is not None else d["theta0"]
    f.write(
        f"free decay from theta = {start:.4g} rad, {d['steps']} steps of "
        f"{d['dt']:g} s; theta_final = {d['theta_final']:.4g} rad\n"
        f"record: {d['record']}\n"
    )


def _live(params, opts, theta0):
    """ident's online estimator fed by the rig's loop (composed here, on the top floor)."""
    from ident import OnlineEstimator

    q = 0.0 if not opts.counts_per_rev else 2 * math.pi / opts.counts_per_rev
    noise = max(q / math.sqrt(12), opts.noise_rad, 1e-4)
    est = OnlineEstimator(params.beta_v_per_s, params.f_r_hz, noise)
    every = max(1, int(round(1.0 / params.dt_s)))

    def on_sample(n, t, theta):
        est.update(t, theta)
        if (n + 1) % every == 0:
            e = est.estimate()
            sys.stderr.write(
                f"t = {t:6.2f} s: beta = {e['beta']:.4f} +- {e['beta_sigma']:.2g} "
                f"1/s, f_r = {e['f_r']:.5f} +- {e['f_r_sigma']:.2g} Hz\n"
            )
            sys.stderr.flush()

    return est, on_sample
