"""interreality emulate: a device emulator on a pseudo-terminal.

Prints the device path as the last word of its first line on stdout, then
behaves like the firmware, with a simulated pendulum inside, until
interrupted. The command over `rig.Emulator`.
"""

from __future__ import annotations

import sys

from stability import PAPER, DampingModel, LoopParameters, check_memory

from .._common import UsageError, parse_number
from .._params import rig_of, whole

HELP = "emulate the rig's device on a pseudo-terminal (for tests and rehearsal)"

DESCRIPTION = """\
A device emulator on a pseudo-terminal: it speaks the firmware's serial
protocol, with a simulated pendulum inside, so that run, record-decay,
check-rig and sweep --backend serial:PORT can be tried without hardware.
The device path is the last word of the first line printed on stdout; it
serves until interrupted (Ctrl-C) or for --serve-for seconds."""

EXAMPLES = """\
examples:
  interreality emulate
  interreality emulate --rig rig.toml --noise 0.002 --zero-offset 37
  interreality emulate --speed 10 --serve-for 60
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument(
        "--rig",
        metavar="FILE",
        help="rig description: encoder, DAC, a_r (default: none, the built-in rig)",
    )
    p.add_argument(
        "--counts-per-rev",
        help="encoder counts per revolution (default: the rig file's)",
    )
    p.add_argument("--beta", default=str(PAPER.beta_per_s), help="pendulum's damping rate [1/s]")
    p.add_argument("--fr", default=str(PAPER.f_r_hz), help="pendulum's natural frequency [Hz]")
    p.add_argument(
        "--dt", default=str(PAPER.dt_s), help="sample period until the host sets one [s]"
    )
    p.add_argument("--ar", help="the pendulum's true a_r [dimensionless] (default: the rig file's)")
    p.add_argument("--sign", default="1", help="true wiring sign of the actuator, 1 or -1")
    p.add_argument("--noise", default="0", help="encoder noise, standard deviation [rad]")
    p.add_argument("--quadratic", default="0", help="quadratic damping [1/rad]")
    p.add_argument("--coulomb", default="0", help="Coulomb friction [rad/s^2]")
    p.add_argument("--actuator-delay", default="0", help="actuator latency [whole samples]")
    p.add_argument("--theta0", default="0", help="initial angle, at rest [rad]")
    p.add_argument(
        "--zero-offset",
        default="0",
        help="encoder count at the hanging position [counts]",
    )
    p.add_argument(
        "--speed", default="1", help="clock K times faster than real time [dimensionless]"
    )
    p.add_argument("--seed", help="seed of the noise, a whole number (default: none)")
    p.add_argument(
        "--protocol-version",
        help="announce another protocol version, to test the host's refusal (default: the "
        "current one)",
    )
    p.add_argument("--serve-for", help="stop after this long [s] (default: never)")


def run(args) -> int:
    """Open the pty, announce it, serve."""
    rig = rig_of(args)
    from rig import Emulator, EmulatorConfig, RigDescription, SimOptions

    rig = rig or RigDescription()
    if args.counts_per_rev is not None:
        rig = rig.replace(counts_per_rev=whole("counts-per-rev", args.counts_per_rev, 4))
    beta = parse_number("beta", args.beta)
    fr = parse_number("fr", args.fr)
    dt = parse_number("dt", args.dt)
    speed = parse_number("speed", args.speed)
    from rig import spec

    lo, hi = (c / 1000 for c in spec()["clock_range"])
    if not lo <= speed <= hi:
        # the handshake announces round(speed * 1000); the host accepts clock_range
        raise UsageError(f"--speed: expected {lo:g} to {hi:g}, found {args.speed!r}")
    sign = whole("sign", args.sign.lstrip("-")) * (-1 if args.sign.startswith("-") else 1)
    if sign not in (1, -1):
        raise UsageError(f"--sign: expected 1 or -1, found {args.sign!r}")
    ar = rig.a_r if args.ar is None else parse_number("ar", args.ar)
    params = LoopParameters(
        wbar=1.0,
        a_v=0.0,
        a_r=ar,
        beta_v_per_s=beta,
        f_r_hz=fr,
        dt_s=dt,
        damping_r=DampingModel(beta),
    )
    delay = whole("actuator-delay", args.actuator_delay)
    check_memory("--actuator-delay", 16.0 * delay, f"an actuator delay of {delay} steps")
    sim = SimOptions(
        noise_rad=parse_number("noise", args.noise),
        quadratic_per_rad=parse_number("quadratic", args.quadratic),
        coulomb_rad_per_s2=parse_number("coulomb", args.coulomb),
        theta0_rad=parse_number("theta0", args.theta0),
        actuator_delay_steps=delay,
        seed=None if args.seed is None else whole("seed", args.seed),
    )
    cfg = EmulatorConfig(
        rig=rig,
        params=params,
        sim=sim,
        sign=sign,
        speed=speed,
        zero_offset_counts=int(parse_number("zero-offset", args.zero_offset)),
        protocol_version=None
        if args.protocol_version is None
        else whole("protocol-version", args.protocol_version),
    )
    emu = Emulator(cfg)
    path = emu.open()
    _realtime_priority()
    sys.stdout.write(
        f"emulating the interreality device (f_r {fr:g} Hz, a_r {ar:.4g}, "
        f"sign {sign:+d}, speed {speed:g}) on {path}\n"
    )
    sys.stdout.flush()
    try:
        emu.serve(None if args.serve_for is None else parse_number("serve-for", args.serve_for))
    except KeyboardInterrupt:
        return 130
    finally:
        emu.close()
    return 0


def _realtime_priority() -> None:
    """A device's timer is punctual: ask for SCHED_FIFO where permitted."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
    except (AttributeError, OSError):
        pass
