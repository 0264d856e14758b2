"""interreality response: X(wbar) at fixed abar, swept up and down (the paper's Fig. 4).

Thin layer over `rig.response_curve`.
"""

from __future__ import annotations

import sys

from .._common import UsageError, check_output, dump_json
from .._params import add_physics_flags
from .sweep import spec_from_args

HELP = "response curve X(wbar) at fixed abar, up and down, with continuation"


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument("--abar", required=True, help="one value")
    p.add_argument("--wbar", required=True, help="START:STOP:COUNT")
    p.add_argument("--direction", default="both", choices=("up", "down", "both"))
    p.add_argument("--ar", help="fixed a_r (a_v = abar^2 / a_r)")
    add_physics_flags(p, coupling=False)
    p.add_argument("--phi0", default="0.3", help="initial virtual angle [rad]")
    p.add_argument("--backend", default="sim", help="sim")
    p.add_argument("--kick", default="1e-3", help="floor a state at rest is kicked to [rad]")
    p.add_argument(
        "--max-duration",
        default="600",
        help="cap on each point's model time [s]: points run until settled (default 600)",
    )
    p.add_argument(
        "--no-settle",
        action="store_true",
        help="run every point for --duration only (the paper's fixed 45 s)",
    )
    p.add_argument("--plot", metavar="FILE", help="the curves (PNG, SVG, PDF)")
    p.add_argument("--force", action="store_true", help="overwrite the plot")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def run(args) -> int:
    """Parse, sweep the line, print."""
    spec = spec_from_args(args)
    if spec.abar.size != 1:
        raise UsageError(f"--abar: expected one value, found {args.abar!r}")
    plot = check_output(args.plot, args.force, "--plot") if args.plot else None
    from rig import SettleRule, response_curve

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
    r = response_curve(spec, args.direction, parse_number("kick", args.kick), settle)
    d = r.to_dict()
    if plot is not None:
        from ..figures import plot_response

        plot_response(r, plot)
    d["plot"] = None if plot is None else str(plot)
    if args.json:
        dump_json(d)
    else:
        for k in ("up", "down"):
            if d[k] is None:
                continue
            mixed = [w for w, s in zip(d[k]["wbar"], d[k]["state"], strict=True) if s == "mixed"]
            span = f"{mixed[0]:.3f} .. {mixed[-1]:.3f}" if mixed else "none"
            sys.stdout.write(f"{k}: mixed for wbar in {span}\n")
        sys.stdout.write(d["hysteresis_note"] + "\n")
    return 0
