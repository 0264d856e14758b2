"""interreality check-rig: bring-up of a new or changed rig.

The command over `rig.check_rig`: handshake, latency, encoder zero, drive sign
and a_r from a pulse; the results are written into the rig file (--rig, in
place, or --out). Exit status 1 when a check fails (after writing).
"""

from __future__ import annotations

import sys

from stability import PAPER, LoopParameters

from .._common import UsageError, check_output, dump_json, parse_number
from .._params import add_calibration_flags, calibration_of, rig_of

HELP = "bring-up of a rig: handshake, latency, encoder zero, drive sign and a_r"

DESCRIPTION = """\
Bring-up of a new or changed rig on a serial device (or the emulator):
the handshake, the loop's latency, the encoder zero at rest, the sign of the
drive and a_r from a pulse. The results are written into the rig file (--rig,
in place, or --out). Exit status 1 when a check fails (after writing)."""

EXAMPLES = """\
examples:
  interreality check-rig --init rig.toml
  interreality check-rig --backend serial:/dev/ttyACM0 --rig rig.toml
  interreality check-rig --backend serial:/dev/pts/5 --out rig-checked.toml --json
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument(
        "--backend",
        help="the device, serial:PORT (a port such as /dev/ttyACM0, or the emulator's) "
        "(required unless --init)",
    )
    p.add_argument(
        "--init",
        metavar="FILE",
        help="write a commented template of the rig file (every field, its unit, how to "
        "measure it) and stop (default: none)",
    )
    p.add_argument(
        "--rig",
        metavar="FILE",
        help="rig description (TOML), updated in place (default: none, the built-in rig)",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        help="write the updated rig here instead of into --rig (default: none)",
    )
    p.add_argument("--force", action="store_true", help="overwrite --out")
    add_calibration_flags(p, "calibration file: beta and f_r of the pendulum (default: none)")
    p.add_argument("--dt", default=str(PAPER.dt_s), help="sample period [s]")
    p.add_argument("--pulse", default="0.3", help="drive pulse for the sign and a_r [rad]")
    p.add_argument(
        "--json", action="store_true", help="one JSON object on stdout instead of the summary"
    )


def run(args) -> int:
    """Check, write, print."""
    from rig import RigDescription, check_rig, write_rig

    if args.init is not None:
        from rig import rig_template
        from stability import atomic_write_text

        out = check_output(args.init, args.force, "--init")
        atomic_write_text(out, rig_template())
        if args.json:
            dump_json({"rig": str(out), "template": True})
        else:
            sys.stdout.write(
                f"rig template: {out}\nedit it, then: interreality check-rig --backend "
                f"serial:PORT --rig {out}\n"
            )
        return 0
    if args.backend is None:
        raise UsageError("--backend: expected serial:PORT, found nothing (required unless --init)")
    name, _, port = args.backend.partition(":")
    if name != "serial" or not port:
        raise UsageError(f"--backend: expected serial:PORT, found {args.backend!r}")
    rig = rig_of(args) or RigDescription()
    if args.rig is None and args.out is None:
        raise UsageError("--rig: expected a rig file to update (or --out FILE), found neither")
    out = check_output(args.out, args.force, "--out") if args.out else None
    cal = calibration_of(args)
    beta = parse_number("beta", args.beta) if args.beta else (cal.beta if cal else PAPER.beta_per_s)
    fr = parse_number("fr", args.fr) if args.fr else (cal.f_r if cal else PAPER.f_r_hz)
    params = LoopParameters(beta_v_per_s=beta, f_r_hz=fr, dt_s=parse_number("dt", args.dt))
    rep = check_rig(port, rig, params, pulse_rad=parse_number("pulse", args.pulse))
    path = write_rig(rep.rig, out or args.rig)
    d = rep.to_dict()
    d["rig"] = str(path)
    if args.json:
        dump_json(d)
    else:
        sys.stdout.write(
            f"handshake: protocol {rep.handshake['version']}, {rep.handshake['cpr']} counts/rev, "
            f"clock x{rep.handshake['clock'] / 1000:g}\n"
            f"latency: p50 {rep.latency_p50_s * 1e3:.3f} ms, p99 {rep.latency_p99_s * 1e3:.3f} ms "
            f"(delay {rep.delay_steps} steps)\n"
            f"encoder zero: {rep.zero_count} (still to {rep.still_counts} counts)\n"
            f"pulse {rep.pulse_rad:g} rad: a_r = {rep.a_r_estimate:.4g} "
            f"(rig file {rep.a_r_rig:.4g}); sign {'ok' if rep.sign_ok else 'REVERSED'}\n"
            f"rig: {path}\n"
        )
    for prob in rep.problems:
        print(f"interreality: check-rig: {prob}", file=sys.stderr)
    return 1 if rep.problems else 0
