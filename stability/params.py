"""Physical parameters of the coupled real/virtual pendulum system.

Every quantity carries SI units: damping rates in 1/s, frequencies in Hz,
time steps in s, angles in rad. The coupling constants ``a_v`` and ``a_r``
and the frequency ratio ``wbar`` are dimensionless.

The paper's values (beta = 0.45 +- 0.2 1/s, f_r = 1.57 +- 0.01 Hz,
dt = 35 ms, 45 s runs started from phi_0 = 0.3 rad) are in `PAPER`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "grid_axis",
    "PAPER",
    "PaperDefaults",
    "DampingModel",
    "EquivalentDamping",
    "equivalent_linear_beta",
    "AMPLITUDE_OF_INTEREST_RAD",
    "Coupling",
    "split_abar",
    "LoopParameters",
    "check_finite",
    "check_positive",
    "check_nonnegative",
]


def _fail(name: str, expected: str, found: object) -> None:
    raise ValueError(f"{name}: expected {expected}, found {found!r}")


def check_finite(name: str, value: float) -> float:
    """Return ``float(value)`` or raise `ValueError` naming the argument."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a number, found {value!r}") from exc
    if not math.isfinite(v):
        _fail(name, "a finite number", value)
    return v


def check_positive(name: str, value: float) -> float:
    """Return ``float(value)`` if finite and > 0, else raise `ValueError`."""
    v = check_finite(name, value)
    if v <= 0:
        _fail(name, "a number > 0", value)
    return v


def check_nonnegative(name: str, value: float) -> float:
    """Return ``float(value)`` if finite and >= 0, else raise `ValueError`."""
    v = check_finite(name, value)
    if v < 0:
        _fail(name, "a number >= 0", value)
    return v


@dataclass(frozen=True)
class PaperDefaults:
    """The values of the paper, used wherever a parameter is not given.

    Attributes
    ----------
    beta_per_s : float
        Linear damping rate beta [1/s] (paper: 0.45 +- 0.2).
    sigma_beta_per_s : float
        Its stated uncertainty [1/s].
    f_r_hz : float
        Natural frequency of the real pendulum [Hz] (paper: 1.57 +- 0.01;
        printed as "omega_r = 1.57 s^-1" with omega_0 = 2 pi omega_r).
    sigma_f_hz : float
        Its stated uncertainty [Hz].
    dt_s : float
        Loop period [s] (35 ms).
    duration_s : float
        Length of one run [s] (45 s).
    phi0_rad : float
        Initial angle of the virtual pendulum [rad].
    x_from_s : float
        Start of the window over which the final amplitude X is taken [s].
    """

    beta_per_s: float = 0.45
    sigma_beta_per_s: float = 0.2
    f_r_hz: float = 1.57
    sigma_f_hz: float = 0.01
    dt_s: float = 0.035
    duration_s: float = 45.0
    phi0_rad: float = 0.3
    x_from_s: float = 25.0


PAPER = PaperDefaults()


def _terms(damping: DampingModel) -> tuple[str, ...]:
    """("linear", and "quadratic" and "coulomb" where present)."""
    q, c = damping.quadratic_per_rad, damping.coulomb_rad_per_s2
    return ("linear",) + tuple(k for k, v in (("quadratic", q), ("coulomb", c)) if v > 0)


@dataclass(frozen=True)
class DampingModel:
    """Damping of a pendulum: linear, plus optional quadratic and Coulomb terms.

    The angular acceleration due to friction is

    .. math:: -2 \\beta \\dot\\theta - c_q \\dot\\theta |\\dot\\theta|
              - c_c \\operatorname{sign}(\\dot\\theta)

    which for ``quadratic = coulomb = 0`` is the linear damping of the
    paper's eqs. (1), (3) and (4).

    Parameters
    ----------
    beta_per_s : float
        Linear damping rate beta [1/s], >= 0.
    quadratic_per_rad : float
        Quadratic (air-drag) coefficient c_q [1/rad], >= 0.
    coulomb_rad_per_s2 : float
        Dry-friction deceleration c_c [rad/s^2], >= 0.
    """

    beta_per_s: float = PAPER.beta_per_s
    quadratic_per_rad: float = 0.0
    coulomb_rad_per_s2: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "beta_per_s", check_nonnegative("beta", self.beta_per_s))
        object.__setattr__(
            self, "quadratic_per_rad", check_nonnegative("quadratic", self.quadratic_per_rad)
        )
        object.__setattr__(
            self, "coulomb_rad_per_s2", check_nonnegative("coulomb", self.coulomb_rad_per_s2)
        )

    @property
    def is_linear(self) -> bool:
        """True when only the linear term is present."""
        return self.quadratic_per_rad == 0.0 and self.coulomb_rad_per_s2 == 0.0

    @property
    def name(self) -> str:
        """The terms present: "linear", "quadratic", "coulomb" or "quadratic+coulomb"."""
        terms = _terms(self)[1:]
        return "+".join(terms) if terms else "linear"

    def to_dict(self) -> dict:
        """{"model", "beta_per_s", "quadratic_per_rad", "coulomb_rad_per_s2"}."""
        return {
            "model": self.name,
            "beta_per_s": self.beta_per_s,
            "quadratic_per_rad": self.quadratic_per_rad,
            "coulomb_rad_per_s2": self.coulomb_rad_per_s2,
        }


AMPLITUDE_OF_INTEREST_RAD = PAPER.phi0_rad
"""Default amplitude [rad] at which an equivalent linear damping is stated:
the paper's starting angle phi_0 = 0.3 rad, the scale of the swings of its
coupled runs."""


@dataclass(frozen=True)
class EquivalentDamping:
    """The viscous damping rate that loses as much energy per cycle as a model.

    Attributes
    ----------
    amplitude_rad : float
        Amplitude A of the swing at which it is stated [rad].
    beta_per_s : float
        Equivalent linear damping rate beta_eq(A) [1/s].
    linear_per_s, quadratic_per_s, coulomb_per_s : float
        The parts of beta_eq(A) from each term of the model [1/s].
    small_amplitude_limit_per_s : float or None
        lim_{A -> 0} beta_eq(A) [1/s]: the linear part for linear and
        quadratic damping; None when it diverges (Coulomb friction).
    linear_theory_applies : bool
        False when the small-amplitude limit diverges: with dry friction the
        rest state sticks, and a linear analysis of the rest state (the
        tongue) does not describe the pendulum at small amplitude.
    note : str
        What the number means, in one sentence.
    """

    amplitude_rad: float
    beta_per_s: float
    linear_per_s: float
    quadratic_per_s: float
    coulomb_per_s: float
    small_amplitude_limit_per_s: float | None
    linear_theory_applies: bool
    note: str

    def to_dict(self) -> dict:
        """Plain dict (JSON-ready: no NaN or Infinity)."""
        return {
            "amplitude_rad": self.amplitude_rad,
            "beta_per_s": self.beta_per_s,
            "linear_per_s": self.linear_per_s,
            "quadratic_per_s": self.quadratic_per_s,
            "coulomb_per_s": self.coulomb_per_s,
            "small_amplitude_limit_per_s": self.small_amplitude_limit_per_s,
            "small_amplitude_limit": "finite"
            if self.small_amplitude_limit_per_s is not None
            else "diverges",
            "linear_theory_applies": self.linear_theory_applies,
            "note": self.note,
        }


def equivalent_linear_beta(
    damping: DampingModel, amplitude_rad: float, omega0_rad_s: float
) -> EquivalentDamping:
    r"""Equivalent linear damping of a damping model at a swing amplitude.

    The energy per unit inertia E = theta'^2 / 2 + omega_0^2 (1 - cos theta)
    lost in one cycle of amplitude A under the friction
    g(theta') = 2 beta theta' + c_q theta'|theta'| + c_c sign(theta'),

    .. math::

        \Delta E = \oint g(\dot\theta)\,\dot\theta\,dt
                  = 4 \int_0^A (2\beta v + c_q v^2 + c_c)\,d\theta,
        \quad v(\theta) = \sqrt{2\omega_0^2(\cos\theta - \cos A)},

    is set equal to the loss of a viscous damper 2 beta_eq theta' on the same
    orbit, Delta E = 2 beta_eq oint theta'^2 dt = 8 beta_eq int_0^A v dtheta:

    .. math::

        \beta_{eq}(A) = \beta
                  + c_q \frac{\int_0^A v^2 d\theta}{2 \int_0^A v\,d\theta}
                  + c_c \frac{A}{2 \int_0^A v\,d\theta}.

    The orbit is the undamped pendulum's at amplitude A (first order in the
    damping: the loss of one cycle is small against E). For small A
    (v = omega_0 sqrt(A^2 - theta^2)) this is the classical harmonic-balance
    result beta + 4 c_q omega_0 A / (3 pi) + 2 c_c / (pi omega_0 A)
    (e.g. Den Hartog, "Mechanical Vibrations", 4th ed., sec. 2.15): the
    quadratic term vanishes as A -> 0 (the small-amplitude limit is the
    linear part) and the Coulomb term diverges.

    Parameters
    ----------
    damping : DampingModel
        beta [1/s], c_q [1/rad], c_c [rad/s^2].
    amplitude_rad : float
        A, 0 < A < pi [rad].
    omega0_rad_s : float
        omega_0 = 2 pi f_r [rad/s], > 0.

    Returns
    -------
    EquivalentDamping

    Raises
    ------
    ValueError
        A not in (0, pi), or omega_0 not > 0.
    """
    from scipy.integrate import quad

    a = check_positive("amplitude", amplitude_rad)
    if not a < math.pi:
        _fail("amplitude", "a number in (0, pi) rad (a swing, not a rotation)", amplitude_rad)
    w0 = check_positive("omega0", omega0_rad_s)
    ca = math.cos(a)

    def v(th):
        return w0 * math.sqrt(max(2.0 * (math.cos(th) - ca), 0.0))

    # int_0^A v dtheta: the integrand has a square-root zero at A; theta = A sin(u)
    # removes it (dtheta = A cos(u) du, smooth on [0, pi/2])
    iv = quad(
        lambda u: v(a * math.sin(u)) * a * math.cos(u),
        0.0,
        math.pi / 2,
        epsabs=0,
        epsrel=1e-10,
        limit=200,
    )[0]
    iv2 = w0 * w0 * 2.0 * (math.sin(a) - a * ca)  # int_0^A v^2 dtheta, closed form
    lin = damping.beta_per_s
    qd = damping.quadratic_per_rad * iv2 / (2.0 * iv)
    cc = damping.coulomb_rad_per_s2 * a / (2.0 * iv)
    coulomb = damping.coulomb_rad_per_s2 > 0
    if coulomb:
        note = (
            f"equivalent viscous beta at amplitude {a:g} rad; with Coulomb friction it "
            "grows as 2 c / (pi omega_0 A) as the amplitude goes to zero and the rest "
            "state sticks, so a linear analysis of the rest state does not apply at "
            "small amplitude"
        )
    else:
        note = (
            f"equivalent viscous beta at amplitude {a:g} rad; its small-amplitude limit "
            "is the linear part"
        )
    return EquivalentDamping(
        amplitude_rad=a,
        beta_per_s=lin + qd + cc,
        linear_per_s=lin,
        quadratic_per_s=qd,
        coulomb_per_s=cc,
        small_amplitude_limit_per_s=None if coulomb else lin,
        linear_theory_applies=not coulomb,
        note=note,
    )


@dataclass(frozen=True)
class Coupling:
    """The two coupling constants and their geometric mean.

    Attributes
    ----------
    a_v, a_r : float
        Dimensionless coupling of the virtual and the real pendulum.
    """

    a_v: float
    a_r: float

    @property
    def abar(self) -> float:
        """abar = sqrt(a_v a_r), the coupling strength of the paper."""
        return math.sqrt(self.a_v * self.a_r)


def split_abar(
    abar: float | None = None, a_v: float | None = None, a_r: float | None = None
) -> Coupling:
    """Split the coupling strength abar into a_v and a_r.

    Rules (../CLI conventions): given ``a_r``, a_v = abar^2 / a_r; given
    ``a_v``, a_r = abar^2 / a_v; given neither, a_v = a_r = abar; given both
    and no abar, abar = sqrt(a_v a_r); a contradictory triple is refused.

    Parameters
    ----------
    abar : float, optional
        sqrt(a_v a_r), >= 0.
    a_v, a_r : float, optional
        The individual couplings, >= 0.

    Returns
    -------
    Coupling

    Raises
    ------
    ValueError
        Negative or non-finite values, a zero a_r (or a_v) with abar > 0, or
        a triple with abar^2 != a_v a_r.
    """
    if abar is not None:
        abar = check_nonnegative("abar", abar)
    if a_v is not None:
        a_v = check_nonnegative("av", a_v)
    if a_r is not None:
        a_r = check_nonnegative("ar", a_r)
    if abar is None:
        if a_v is None or a_r is None:
            raise ValueError("abar: expected abar, or both av and ar, found neither")
        return Coupling(a_v, a_r)
    if a_v is not None and a_r is not None:
        if not math.isclose(a_v * a_r, abar * abar, rel_tol=1e-9, abs_tol=1e-15):
            raise ValueError(
                f"abar: expected abar^2 = av*ar, found abar={abar!r}, av={a_v!r}, ar={a_r!r}"
            )
        return Coupling(a_v, a_r)
    if a_r is not None:
        if a_r == 0.0:
            if abar == 0.0:
                return Coupling(0.0, 0.0)
            raise ValueError("ar: expected a number > 0 when abar > 0, found 0.0")
        return Coupling(abar * abar / a_r, a_r)
    if a_v is not None:
        if a_v == 0.0:
            if abar == 0.0:
                return Coupling(0.0, 0.0)
            raise ValueError("av: expected a number > 0 when abar > 0, found 0.0")
        return Coupling(a_v, abar * abar / a_v)
    return Coupling(abar, abar)


VELOCITY_MODES = ("state", "difference")


class _RealPendulum:
    """What the parameter objects derive from the real pendulum's f_r_hz and damping_r."""

    @property
    def beta_r_per_s(self) -> float:
        """Linear damping rate of the real pendulum [1/s]."""
        return self.damping_r.beta_per_s

    @property
    def omega0(self) -> float:
        """omega_0 = 2 pi f_r [rad/s]."""
        return 2.0 * math.pi * self.f_r_hz


@dataclass(frozen=True)
class LoopParameters(_RealPendulum):
    """Everything the loop step needs: both pendula, the coupling, the period.

    Parameters
    ----------
    wbar : float
        omega_v / omega_r, the frequency ratio of the virtual to the real
        pendulum (> 0).
    a_v, a_r : float
        Dimensionless couplings (>= 0); abar = sqrt(a_v a_r).
    beta_v_per_s : float
        Linear damping rate of the virtual pendulum [1/s] (eq. 1).
    f_r_hz : float
        Natural frequency of the real pendulum [Hz]; omega_0 = 2 pi f_r.
    dt_s : float
        Loop period Delta t [s] (> 0 for the loop step; the continuous
        theory uses dt = 0).
    damping_r : DampingModel, optional
        Damping of the real pendulum. Default: linear with beta_r = beta_v.
    delay_steps : int
        Output delay in whole loop steps: the drive applied at step n is
        phi_{n - delay_steps} (actuator latency), >= 0.
    velocity : {"state", "difference"}
        How the simulated real pendulum's integrator gets its velocity at the
        start of a step. "state" (default): it carries its own velocity, as a
        real pendulum does. "difference": the literal reading of the paper,
        velocity reset to (theta_n - theta_{n-1}) / dt before each step.
    """

    wbar: float = 1.0
    a_v: float = 0.0
    a_r: float = 0.0
    beta_v_per_s: float = PAPER.beta_per_s
    f_r_hz: float = PAPER.f_r_hz
    dt_s: float = PAPER.dt_s
    damping_r: DampingModel | None = field(default=None)
    delay_steps: int = 0
    velocity: str = "state"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "wbar", check_positive("wbar", self.wbar))
        set_(self, "a_v", check_nonnegative("av", self.a_v))
        set_(self, "a_r", check_nonnegative("ar", self.a_r))
        set_(self, "beta_v_per_s", check_nonnegative("beta", self.beta_v_per_s))
        set_(self, "f_r_hz", check_positive("fr", self.f_r_hz))
        set_(self, "dt_s", check_nonnegative("dt", self.dt_s))
        if self.damping_r is None:
            set_(self, "damping_r", DampingModel(self.beta_v_per_s))
        elif not isinstance(self.damping_r, DampingModel):
            _fail("damping_r", "a DampingModel", self.damping_r)
        d = self.delay_steps
        if isinstance(d, bool) or not isinstance(d, int) or d < 0:
            if isinstance(d, float) and d.is_integer() and d >= 0:
                set_(self, "delay_steps", int(d))
            else:
                _fail("delay_steps", "a whole number >= 0", d)
        if self.velocity not in VELOCITY_MODES:
            _fail("velocity", f"one of {VELOCITY_MODES}", self.velocity)

    @classmethod
    def from_abar(cls, wbar: float, abar: float, *, a_v=None, a_r=None, **kw) -> LoopParameters:
        """Build from abar with the CLI split rule of `split_abar`."""
        c = split_abar(abar, a_v=a_v, a_r=a_r)
        return cls(wbar=wbar, a_v=c.a_v, a_r=c.a_r, **kw)

    @property
    def abar(self) -> float:
        """sqrt(a_v a_r)."""
        return math.sqrt(self.a_v * self.a_r)

    @property
    def omega_v(self) -> float:
        """Natural angular frequency of the virtual pendulum, wbar omega_0 [rad/s]."""
        return self.wbar * self.omega0

    def replace(self, **changes) -> LoopParameters:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def grid_axis(start: float, stop: float, count: int) -> np.ndarray:
    """The grid axis START:STOP:COUNT, inclusive of both ends, as the user wrote it.

    Point i is start + i (stop - start) / (count - 1), rounded to 12
    significant digits of the axis' largest value, so that 0:0.4:41 holds 0.3
    rather than 0.30000000000000004 (the values of `numpy.linspace`
    otherwise), and a point meant to be 0 is 0.

    Parameters
    ----------
    start, stop : float
        The ends (included).
    count : int
        Number of points, at least 1 (one point: ``start``).

    Returns
    -------
    ndarray, shape (count,)
    """
    import numpy as np

    count = int(count)
    if count < 1:
        raise ValueError(f"count: expected a whole number >= 1, found {count}")
    raw = np.linspace(float(start), float(stop), count)
    top = max(abs(float(start)), abs(float(stop)))
    if top == 0 or not np.isfinite(top):
        return raw
    # 12 significant digits of the axis' largest value: np.round divides by an exact
    # power of ten, giving the double nearest to the 12-digit decimal
    return np.round(raw, 11 - int(np.floor(np.log10(top))))


def __getattr__(name):
    # CouplingSplit moved to stability.model (the split rules); still importable from here
    if name == "CouplingSplit":
        from .model import CouplingSplit

        return CouplingSplit
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
