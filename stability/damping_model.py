"""The damping model of a pendulum and its equivalent linear damping.

`DampingModel` is the friction of a pendulum: linear (the paper's eqs. 1, 3
and 4), plus optional quadratic (air drag) and Coulomb (dry friction) terms.
`equivalent_linear_beta` states the viscous damping rate that loses as much
energy per cycle at a given amplitude (`EquivalentDamping`), by default at
`AMPLITUDE_OF_INTEREST_RAD`, the paper's starting angle. Rates in 1/s,
amplitudes in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .paper import PAPER, _fail, check_nonnegative, check_positive

__all__ = [
    "DampingModel",
    "EquivalentDamping",
    "equivalent_linear_beta",
    "AMPLITUDE_OF_INTEREST_RAD",
]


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
