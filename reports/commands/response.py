"""interreality response: X(wbar) at fixed abar, swept up and down (the paper's Fig. 4).

The command over `rig.response_curve`.
"""

from __future__ import annotations

import math
import sys

from stability import default_output_path, provenance

from .._common import UsageError, check_output, dump_json
from .._params import add_physics_flags
from .._progress import progress_bar
from .sweep import spec_from_args

HELP = "response curve X(wbar) at fixed abar, up and down, with continuation"

DESCRIPTION = """\
The response curve of the paper's Fig. 4: the amplitude X of the final
state against wbar at one abar, swept up and down with continuation (each
run starts from the state the previous one ended in, so that hysteresis
shows). A state that has come to rest is first kicked to --kick."""

EXAMPLES = """\
examples:
  interreality response --abar 0.2 --wbar 0.6:1.4:41
  interreality response --abar 0.3 --wbar 0.8:1.2:21 --direction up --plot fig4.png
  interreality response --abar 0.2 --wbar 0.6:1.4:41 --json
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument("--abar", required=True, help="coupling strength [dimensionless], one value")
    p.add_argument(
        "--wbar",
        required=True,
        help="frequency ratios [dimensionless], START:STOP:COUNT inclusive",
    )
    p.add_argument(
        "--direction",
        default="both",
        choices=("up", "down", "both"),
        help="sweep wbar upwards, downwards or both ways",
    )
    p.add_argument(
        "--ar",
        help="fixed a_r, a_v = abar^2 / a_r [dimensionless] (default: a_v = a_r = abar)",
    )
    add_physics_flags(p, coupling=False)
    p.add_argument("--phi0", default="0.3", help="initial virtual angle of the first run [rad]")
    p.add_argument("--backend", default="sim", help="the simulated pendulum, sim (the only one)")
    p.add_argument(
        "--kick",
        default="1e-3",
        help="angle a state at rest is kicked to before a run, of magnitude below pi [rad]",
    )
    p.add_argument(
        "--max-duration",
        default="600",
        help="cap on each point's model time: points run until settled [s]",
    )
    p.add_argument(
        "--no-settle",
        action="store_true",
        help="run every point for --duration only (the paper's fixed 45 s)",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        help="the curve, JSON: both directions, each point's state, X, duration and "
        "settledness, with the parameters (default: responses/<time>-response.json)",
    )
    p.add_argument("--plot", metavar="FILE", help="the curves, PNG, SVG or PDF (default: none)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument(
        "--json", action="store_true", help="one JSON object on stdout instead of the summary"
    )


def run(args) -> int:
    """Parse, sweep the line, print."""
    spec = spec_from_args(args)
    if spec.abar.size != 1:
        raise UsageError(f"--abar: expected one value, found {args.abar!r}")
    plot = check_output(args.plot, args.force, "--plot") if args.plot else None
    if args.out:
        out = check_output(args.out, args.force, "--out")
        if out.suffix.lower() != ".json":
            raise UsageError(f"--out: expected a file ending in .json, found {str(out)!r}")
    else:
        out = default_output_path("responses", "response", ".json")
    from rig import SettleRule, response_curve, write_response

    from .._common import parse_number

    cap = parse_number("max-duration", args.max_duration)
    if not (cap >= spec.duration_s):
        raise UsageError(
            f"--max-duration: expected a number of seconds >= --duration "
            f"({spec.duration_s:g}), found {args.max_duration!r}"
        )
    if cap / spec.base.dt_s > 1e8:
        raise UsageError(
            f"--max-duration: expected at most 1e8 loop steps, found {cap / spec.base.dt_s:.3g}"
        )
    settle = None if args.no_settle else SettleRule(max_duration_s=cap)
    kick = parse_number("kick", args.kick)
    if not abs(kick) < math.pi:
        raise UsageError(
            f"--kick: expected an angle [rad] of magnitude below pi (rest, not over the top), "
            f"found {args.kick!r}"
        )
    total = spec.wbar.size * (2 if args.direction == "both" else 1)
    bar = progress_bar(args, total, "run", "response")

    def progress(done, total):
        if bar is not None:
            bar.update(done - bar.n)

    try:
        r = response_curve(spec, args.direction, kick, settle, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    d = r.to_dict()
    meta = provenance(
        {**spec.attrs(), "abar": float(spec.abar[0]), "a_r": spec.a_r, "kick_rad": kick},
        spec.sources or {},
        {"calibration": args.calibration} if args.calibration else None,
    )
    write_response(out, r, meta)
    d["out"] = str(out)
    if plot is not None:
        from ..figures import plot_response, theory_edges_at

        b = spec.base
        edges = theory_edges_at(
            float(spec.abar[0]), b.beta_v_per_s, b.f_r_hz, b.dt_s, b.delay_steps
        )
        plot_response(r, plot, theory=edges)
    d["plot"] = None if plot is None else str(plot)
    if args.json:
        dump_json(d)
    else:
        sys.stdout.write("".join(ln + "\n" for ln in r.summary().splitlines()[1:]))
        sys.stdout.write(f"curve: {out}\n")
    return 0
