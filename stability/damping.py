"""What a command uses of a damping model: the ``damping`` object of its JSON.

A calibration's `stability.DampingModel` (linear, quadratic, Coulomb) goes
to the theory, the runs, the sweeps and the report. The linear theory of
the rest state can use only its linear part (`linear_theory_damping`, with
the equivalent linear beta of `stability.equivalent_linear_beta` beside
it); a simulated pendulum integrates all of it (`simulated_damping`). Both
say so in one `DampingUse`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .damping_model import (
    AMPLITUDE_OF_INTEREST_RAD,
    DampingModel,
    EquivalentDamping,
    _terms,
    equivalent_linear_beta,
)

__all__ = ["DampingUse", "linear_theory_damping", "simulated_damping"]


@dataclass(frozen=True)
class DampingUse:
    """A damping model, where it came from, and what one command made of it.

    The ``damping`` object of the JSON of ``tongue``, ``run``, ``sweep`` and
    ``report``.

    Attributes
    ----------
    damping : DampingModel
    source : str
        "calibration", "flag" or "default" (the paper's linear beta).
    used : str
        What the command used of the model, in one sentence.
    terms_used : tuple of str
        The terms of the model the command used ("linear", "quadratic",
        "coulomb").
    not_applicable : tuple of str
        The terms the command could not use (a linear analysis of the rest
        state sees only the small-amplitude limit).
    linear_theory_applies : bool
        False with Coulomb friction (`EquivalentDamping.linear_theory_applies`).
    equivalent : EquivalentDamping or None
        The equivalent linear beta at the stated amplitude (nonlinear models
        in a linear theory), else None.
    """

    damping: DampingModel
    source: str
    used: str
    terms_used: tuple[str, ...]
    not_applicable: tuple[str, ...] = ()
    linear_theory_applies: bool = True
    equivalent: EquivalentDamping | None = None

    def to_dict(self) -> dict:
        """{"model", "beta_per_s", "quadratic_per_rad", "coulomb_rad_per_s2", "source",
        "used", "terms_used", "not_applicable", "linear_theory_applies",
        "equivalent_linear"} (JSON-ready)."""
        return {
            **self.damping.to_dict(),
            "source": self.source,
            "used": self.used,
            "terms_used": list(self.terms_used),
            "not_applicable": list(self.not_applicable),
            "linear_theory_applies": self.linear_theory_applies,
            "equivalent_linear": None if self.equivalent is None else self.equivalent.to_dict(),
        }


def linear_theory_damping(
    damping: DampingModel,
    source: str,
    f_r_hz: float,
    amplitude_rad: float = AMPLITUDE_OF_INTEREST_RAD,
) -> DampingUse:
    """What a linear analysis of the rest state (the tongue) can use of a damping model.

    The linearisation of the friction g(theta') = 2 beta theta' +
    c_q theta'|theta'| + c_c sign(theta') about rest keeps 2 beta theta' only:
    the quadratic term is of second order (its equivalent beta vanishes as the
    amplitude goes to zero), and Coulomb friction has no linearisation (its
    equivalent beta diverges; the rest state sticks). The theory therefore
    uses the linear part, names the other terms as not applicable, and states
    the equivalent linear beta at ``amplitude_rad`` (`equivalent_linear_beta`)
    beside it.

    Parameters
    ----------
    damping : DampingModel
    source : str
        Where the model came from ("calibration", "flag", "default").
    f_r_hz : float
        Natural frequency [Hz] (omega_0 of the equivalent beta).
    amplitude_rad : float
        Amplitude at which the equivalent beta is stated [rad].

    Returns
    -------
    DampingUse
    """
    b = damping.beta_per_s
    if damping.is_linear:
        return DampingUse(
            damping, source, f"the linear damping beta = {b:g} 1/s (the whole model)", ("linear",)
        )
    eq = equivalent_linear_beta(damping, amplitude_rad, 2.0 * math.pi * f_r_hz)
    other = _terms(damping)[1:]
    if eq.linear_theory_applies:
        used = (
            f"the linear part beta = {b:g} 1/s, the small-amplitude limit the linear theory "
            f"of the rest state sees; the {' and '.join(other)} term is not applicable to it "
            f"(equivalent linear beta at {eq.amplitude_rad:g} rad: {eq.beta_per_s:.4g} 1/s)"
        )
    else:
        used = (
            f"the linear part beta = {b:g} 1/s, but the linear theory does not apply at small "
            f"amplitude: with Coulomb friction the rest state sticks (equivalent linear beta "
            f"at {eq.amplitude_rad:g} rad: {eq.beta_per_s:.4g} 1/s, diverging as the "
            "amplitude goes to zero)"
        )
    return DampingUse(damping, source, used, ("linear",), other, eq.linear_theory_applies, eq)


def simulated_damping(damping: DampingModel, source: str, simulated: bool = True) -> DampingUse:
    """What a run or sweep uses of a damping model.

    The simulated real pendulum integrates the whole model (eq. 3 with the
    friction of `DampingModel`); the virtual pendulum of eq. (1) is damped
    linearly with beta. On a device (``simulated`` False) the pendulum damps
    itself and only beta is used, by the virtual pendulum.

    Returns
    -------
    DampingUse
    """
    if simulated:
        used = (
            f"the whole {damping.name} model: the simulated pendulum's damping; the virtual "
            f"pendulum's linear beta = {damping.beta_per_s:g} 1/s"
        )
        return DampingUse(damping, source, used, _terms(damping))
    used = (
        f"the linear beta = {damping.beta_per_s:g} 1/s of the virtual pendulum only; the "
        "pendulum on the device damps itself"
    )
    return DampingUse(damping, source, used, ("linear",), _terms(damping)[1:])
