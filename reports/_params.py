"""The physical and realism flags shared by every command that runs the loop.

The same parameter has the same flag everywhere; the precedence is an
explicit flag over a calibration over the paper's defaults, and the sources
are returned beside the values.
"""

from __future__ import annotations

from stability import PAPER, LoopParameters, ModelParameters, check_dt, split_abar

from ._common import UsageError, parse_number

__all__ = [
    "add_calibration_flags",
    "add_output_flags",
    "add_uncertainty_flags",
    "uncertainty_of",
    "wbar_range",
    "fixed_split",
    "damping_of",
    "pick",
    "positive",
    "nonnegative",
    "rig_of",
    "calibration_of",
    "add_loop_flags",
    "add_physics_flags",
    "add_realism_flags",
    "realism_given",
    "loop_parameters",
    "sim_options",
    "whole",
]


def add_calibration_flags(p, calibration_help: str | None = None) -> None:
    """--calibration --beta --fr: the pendulum, by CLI.md's precedence."""
    p.add_argument(
        "--calibration",
        metavar="FILE",
        help=calibration_help
        or "calibration file (beta, f_r) written by interreality calibrate (default: none)",
    )
    p.add_argument(
        "--beta",
        help=f"damping rate [1/s] (default: the calibration's, else {PAPER.beta_per_s})",
    )
    p.add_argument(
        "--fr",
        help="natural frequency of the real pendulum [Hz] (default: the calibration's, "
        f"else {PAPER.f_r_hz})",
    )


def add_output_flags(
    p, out: str | None, plot: str | None, force: str = "overwrite existing outputs"
) -> None:
    """--out FILE (when ``out`` names it), --force, --plot FILE (when ``plot`` does), --json."""
    if out is not None:
        p.add_argument("--out", metavar="FILE", help=out)
    p.add_argument("--force", action="store_true", help=force)
    if plot is not None:
        p.add_argument("--plot", metavar="FILE", help=plot)
    p.add_argument(
        "--json", action="store_true", help="one JSON object on stdout instead of the summary"
    )


def add_uncertainty_flags(p) -> None:
    """--sigma-beta --sigma-fr: the standard uncertainties of beta and f_r."""
    for flag, what, unit in (("sigma-beta", "beta", "1/s"), ("sigma-fr", "f_r", "Hz")):
        p.add_argument(
            f"--{flag}",
            help=f"standard uncertainty of {what} [{unit}] (default: the calibration's, else "
            "none: no band)",
        )


def uncertainty_of(args, cal, sources: dict):
    """The `stability.ParameterUncertainty` of --sigma-beta/--sigma-fr over a calibration's.

    Records "calibration" in ``sources`` (keys sigma_beta, sigma_fr) where it is used.
    """
    from stability import ParameterUncertainty

    values = {}
    for flag, key, cal_key in (
        ("sigma-beta", "sigma_beta", "beta_sigma"),
        ("sigma-fr", "sigma_fr", "f_r_sigma"),
    ):
        text = getattr(args, flag.replace("-", "_"), None)
        if text is not None:
            v = parse_number(flag, text)
            nonnegative(flag, v, text)
        elif cal is not None:
            v = getattr(cal, cal_key)
            sources[key] = "calibration"
        else:
            v = None
        values[key] = v
    return ParameterUncertainty(values["sigma_beta"], values["sigma_fr"])


def wbar_range(args, default=(0.3, 3.0)) -> tuple[float, float]:
    """--wbar-min and --wbar-max, checked (0 < min < max)."""
    lo, hi = (
        d if getattr(args, k, None) is None else parse_number(k.replace("_", "-"), getattr(args, k))
        for k, d in (("wbar_min", default[0]), ("wbar_max", default[1]))
    )
    if lo <= 0:
        raise UsageError(f"--wbar-min: expected a number > 0, found {args.wbar_min!r}")
    if hi <= lo:
        raise UsageError(f"--wbar-max: expected a number > --wbar-min ({lo:g}), found {hi:g}")
    return lo, hi


def fixed_split(args, flags=("ar", "av")) -> dict:
    """--ar / --av of a tongue or a sweep: {"a_r": x} or {"a_v": x} (> 0), at most one."""
    split = {}
    for flag in flags:
        v = getattr(args, flag, None)
        if v is not None:
            x = parse_number(flag, v)
            if x <= 0:
                raise UsageError(f"--{flag}: expected a number > 0, found {v!r}")
            split["a_" + flag[1]] = x
    if len(split) > 1:
        raise UsageError("--ar: expected at most one of --ar and --av, found both")
    return split


def add_physics_flags(p, *, coupling: bool = True) -> None:
    """--wbar --abar --av --ar --beta --fr --dt --duration --phi0 --seed."""
    if coupling:
        p.add_argument(
            "--wbar",
            required=True,
            help="frequency ratio omega_v / omega_r of the virtual to the real pendulum "
            "[dimensionless]",
        )
        p.add_argument(
            "--abar",
            help="coupling strength sqrt(a_v a_r) [dimensionless] (default: none; "
            "required unless --av and --ar are given)",
        )
        p.add_argument(
            "--av",
            help="coupling of the virtual pendulum [dimensionless] (default: abar^2 / a_r, "
            "or abar when --ar is not given either)",
        )
        p.add_argument(
            "--ar",
            help="coupling of the real pendulum [dimensionless] (default: the rig file's "
            "a_r, else abar^2 / a_v, else abar)",
        )
        p.add_argument("--phi0", help=f"initial virtual angle [rad] (default: {PAPER.phi0_rad})")
    add_calibration_flags(p)
    p.add_argument("--dt", help=f"loop period [s] (default: {PAPER.dt_s})")
    p.add_argument(
        "--duration",
        help=f"run length [s]; the loop makes round(duration / dt) steps "
        f"(default: {PAPER.duration_s:g})",
    )
    p.add_argument(
        "--seed",
        help="seed of the measurement noise, a whole number (default: none, fresh "
        "randomness, recorded)",
    )


#: Realism flags describing the simulated pendulum (their argparse names).
PENDULUM_REALISM = (
    "counts_per_rev",
    "noise",
    "actuator_delay",
    "quadratic",
    "coulomb",
    "true_beta",
    "true_fr",
    "true_ar",
)


def realism_given(args) -> bool:
    """True when any realism flag of the simulated pendulum was given."""
    return any(getattr(args, k, None) is not None for k in PENDULUM_REALISM)


def add_realism_flags(p) -> None:
    """Realism options of the simulated pendulum, off by default."""
    g = p.add_argument_group("realism of the simulated pendulum (each off by default)")
    g.add_argument(
        "--counts-per-rev",
        help="encoder quantisation [counts per revolution] (default: none, exact angles)",
    )
    g.add_argument("--noise", help="measurement noise, standard deviation [rad] (default: 0)")
    g.add_argument("--actuator-delay", help="actuator delay [whole steps] (default: 0)")
    g.add_argument(
        "--drive-limit",
        help="clamp of |drive| [rad] (default: the rig file's limit, else none)",
    )
    g.add_argument("--quadratic", help="quadratic damping coefficient [1/rad] (default: 0)")
    g.add_argument("--coulomb", help="Coulomb friction [rad/s^2] (default: 0)")
    g.add_argument(
        "--true-beta",
        help="damping of the simulated pendulum when it differs from --beta [1/s] "
        "(default: --beta)",
    )
    g.add_argument(
        "--true-fr",
        help="natural frequency of the simulated pendulum when it differs from --fr [Hz] "
        "(default: --fr)",
    )
    g.add_argument(
        "--true-ar",
        help="the lever's true a_r of the simulated pendulum when it differs from the nominal "
        "a_r [dimensionless] (default: the nominal)",
    )


def add_rig_ar_flag(p) -> None:
    """--rig-ar: which of the rig file's a_r to use."""
    p.add_argument(
        "--rig-ar",
        default="measured",
        choices=("measured", "geometric"),
        help="with --rig and no --ar: the a_r check-rig measured (when the file has one) "
        "or the geometric one from the lever and the pendulum",
    )


def rig_coupling(args, rig) -> float:
    """The rig file's a_r that --rig-ar asks for, said on stderr when the file has both."""
    ar, which = rig.coupling_a_r(getattr(args, "rig_ar", "measured"))
    from ._progress import log

    other = rig.a_r if which == "measured" else rig.a_r_measured
    if other is not None:
        alt = "geometric" if which == "measured" else "measured"
        log.warning(
            "a_r = %.4g, the %s one of the rig file (the %s one is %.4g; --rig-ar %s to use it)",
            ar,
            which,
            alt,
            other,
            alt,
        )
    else:
        log.info("a_r = %.4g, the %s one of the rig file", ar, which)
    return ar


def add_loop_flags(p, kind: str) -> None:
    """Backend, realism, pacing and output flags of the commands that run the loop."""
    p.add_argument(
        "--backend",
        default="sim",
        help="the real pendulum: sim (simulated) or serial:PORT (a device or the emulator)",
    )
    p.add_argument(
        "--rig",
        metavar="FILE",
        help="rig description (TOML) of the hardware; interreality check-rig --init writes "
        "a template (default: none)",
    )
    add_rig_ar_flag(p)
    add_realism_flags(p)
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace the loop at dt on the host clock (a serial device paces itself)",
    )
    p.add_argument(
        "--max-overruns",
        default="5",
        help="consecutive late steps tolerated before the run stops as a fault [steps]",
    )
    p.add_argument(
        "--rt-priority",
        default="10",
        help="SCHED_FIFO priority asked for with --realtime, 0 to not ask [1-99]",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        help=f"record CSV, its JSON sidecar beside it (default: runs/<time>-{kind}.csv)",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing record or plot")
    p.add_argument(
        "--plot",
        metavar="FILE",
        help="angles against time, PNG, SVG or PDF (default: none)",
    )
    p.add_argument(
        "--json", action="store_true", help="one JSON object on stdout instead of the summary"
    )


def whole(name: str, text, minimum: int = 0) -> int:
    """Parse a whole number >= minimum for flag ``name``."""
    v = parse_number(name, text)
    if v != int(v) or v < minimum:
        raise UsageError(f"--{name}: expected a whole number >= {minimum}, found {text!r}")
    return int(v)


def calibration_of(args):
    """The calibration named by --calibration, or None (a bad file is exit 2)."""
    path = getattr(args, "calibration", None)
    if path is None:
        return None
    from stability import read_calibration

    try:
        return read_calibration(path)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from exc


def damping_of(args, beta: float, cal=None, beta_r: float | None = None):
    """The real pendulum's damping model and its source, by the precedence of CLI.md.

    The linear part is ``beta_r`` (default ``beta``: already picked flag over
    calibration over default); the quadratic and Coulomb terms are
    --quadratic / --coulomb where the command has them and they are given,
    else the calibration's (`stability.Calibration.damping`), else 0.

    Returns
    -------
    (stability.DampingModel, str)
        The model and its source: "flag", "calibration" or "default".
    """
    from stability import DampingModel

    terms, source = {}, "calibration" if cal is not None else "default"
    for flag, key in (("quadratic", "quadratic_per_rad"), ("coulomb", "coulomb_rad_per_s2")):
        text = getattr(args, flag, None)
        if text is not None:
            x = parse_number(flag, text)
            nonnegative(flag, x, text)
            terms[key] = x
            source = "flag"
        else:
            terms[key] = 0.0 if cal is None else getattr(cal.damping, key)
    if source == "default" and getattr(args, "beta", None) is not None:
        source = "flag"
    return DampingModel(beta if beta_r is None else beta_r, **terms), source


def pick(args, flag, name, default, sources, check=None, calibrated=None):
    """The value of --flag, else ``calibrated`` (not None), else ``default``; its source.

    Records "flag", "calibration" or "default" in ``sources[name]``; ``check(flag,
    value, text)`` refuses a bad value (`positive`, `nonnegative`).
    """
    v = getattr(args, flag.replace("-", "_"), None)
    if v is None:
        if calibrated is not None:
            sources[name] = "calibration"
            return calibrated
        sources[name] = "default"
        return default
    sources[name] = "flag"
    x = parse_number(flag, v)
    if check is not None:
        check(flag, x, v)
    return x


def positive(flag, x, text):
    """Refuse a value not > 0 of --flag (exit 2)."""
    if x <= 0:
        raise UsageError(f"--{flag}: expected a number > 0, found {text!r}")


def nonnegative(flag, x, text):
    """Refuse a value not >= 0 of --flag (exit 2)."""
    if x < 0:
        raise UsageError(f"--{flag}: expected a number >= 0, found {text!r}")


def rig_of(args):
    """The rig named by --rig, or None (a bad file is exit 2)."""
    path = getattr(args, "rig", None)
    if path is None:
        return None
    from rig import read_rig

    try:
        return read_rig(path)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from exc


def loop_parameters(args, *, coupling: bool = True, rig=None) -> tuple[LoopParameters, dict, dict]:
    """LoopParameters, run settings (duration, phi0) and sources from the flags.

    Returns
    -------
    (LoopParameters, dict, dict)
        The parameters, {"duration_s", "phi0_rad", "seed"}, and the sources.
    """
    src: dict = {}
    cal = calibration_of(args)
    beta = pick(
        args, "beta", "beta", PAPER.beta_per_s, src, nonnegative, None if cal is None else cal.beta
    )
    f_r = pick(args, "fr", "f_r", PAPER.f_r_hz, src, positive, None if cal is None else cal.f_r)
    dt = pick(args, "dt", "dt", PAPER.dt_s, src, positive)
    duration = pick(args, "duration", "duration", PAPER.duration_s, src, positive)
    try:
        check_dt(dt, f_r)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None
    damping, src["damping"] = damping_of(args, beta, cal)
    if duration < dt:
        raise UsageError(
            f"--duration: expected at least one step of dt = {dt:g} s, found {duration!r}"
        )
    from rig import n_steps_for

    try:
        n_steps_for(duration, dt)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None
    seed = None if args.seed is None else whole("seed", args.seed)
    src["seed"] = "default" if seed is None else "flag"
    extra = {
        "duration_s": duration,
        "seed": seed,
        "phi0_rad": 0.0,
        "calibration": None if cal is None else {"path": cal.path, "sha256": cal.sha256},
    }
    model = ModelParameters(beta, f_r, dt, damping_r=damping)
    if not coupling:
        return model.at(), extra, src
    if args.wbar is None:
        raise UsageError("--wbar: expected a number > 0, found nothing (it is required)")
    wbar = parse_number("wbar", args.wbar)
    positive("wbar", wbar, args.wbar)
    abar = None if args.abar is None else parse_number("abar", args.abar)
    av = None if args.av is None else parse_number("av", args.av)
    ar = None if args.ar is None else parse_number("ar", args.ar)
    from_rig = rig is not None and ar is None and av is None
    if from_rig:
        ar = rig_coupling(args, rig)
        src["a_r_rig"] = rig.coupling_a_r(getattr(args, "rig_ar", "measured"))[1]
    for flag, v, t in (("abar", abar, args.abar), ("av", av, args.av), ("ar", ar, args.ar)):
        if v is not None:
            nonnegative(flag, v, t)
    try:
        c = split_abar(abar, a_v=av, a_r=ar)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from exc
    src["a_v"] = "flag" if av is not None else "abar"
    src["a_r"] = "rig" if from_rig else ("flag" if args.ar is not None else "abar")
    extra["phi0_rad"] = pick(args, "phi0", "phi0", PAPER.phi0_rad, src)
    return model.at(wbar, c.a_v, c.a_r), extra, src


def _term(flag_value, damping, key: str) -> float:
    """A friction term: the flag's value, else the damping model's, else 0."""
    if flag_value is not None:
        return flag_value
    return 0.0 if damping is None else getattr(damping, key)


def sim_options(args, seed, theta0: float = 0.0, damping=None):
    """SimOptions from the realism flags (and the drive limit, returned apart).

    ``damping`` (the `stability.DampingModel` of `loop_parameters`, which
    holds --quadratic and --coulomb or a calibration's terms) sets the
    simulated pendulum's friction beyond linear damping.

    Returns
    -------
    (rig.SimOptions, float or None)
    """
    from rig import SimOptions

    def num(flag, check=nonnegative):
        v = getattr(args, flag.replace("-", "_"), None)
        if v is None:
            return None
        x = parse_number(flag, v)
        check(flag, x, v)
        return x

    cpr = None if args.counts_per_rev is None else whole("counts-per-rev", args.counts_per_rev, 4)
    delay = 0 if args.actuator_delay is None else whole("actuator-delay", args.actuator_delay)
    from stability import check_memory

    check_memory("--actuator-delay", 16.0 * delay, f"an actuator delay of {delay} steps")
    limit = num("drive-limit", positive)
    opts = SimOptions(
        counts_per_rev=cpr,
        noise_rad=num("noise") or 0.0,
        actuator_delay_steps=delay,
        quadratic_per_rad=_term(num("quadratic"), damping, "quadratic_per_rad"),
        coulomb_rad_per_s2=_term(num("coulomb"), damping, "coulomb_rad_per_s2"),
        true_beta_per_s=num("true-beta"),
        true_f_r_hz=num("true-fr", positive),
        true_a_r=num("true-ar", positive),
        theta0_rad=theta0,
        seed=seed,
    )
    return opts, limit
