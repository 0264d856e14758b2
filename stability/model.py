"""The loop's model without its operating point, the uncertainty, the split and dt rules.

`ModelParameters` (beta, f_r, dt, delay, velocity mode, the real
pendulum's damping) is what the theory, the sweeps and the report share;
``.at(wbar, a_v, a_r)`` gives the `stability.LoopParameters` of one run.
`ParameterUncertainty` is the one spelling of sigma_beta and sigma_f.
`split_couplings` is `stability.split_abar`'s rule for arrays (a batch's
points), `CouplingSplit` the rule along a tongue, `check_dt` the one check
of the loop period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from .damping_model import DampingModel
from .paper import PAPER, _fail, check_nonnegative, check_positive
from .params import LoopParameters, _RealPendulum

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "ModelParameters",
    "ParameterUncertainty",
    "split_couplings",
    "check_dt",
    "CouplingSplit",
]


def split_couplings(abar, a_r=None) -> tuple[np.ndarray, np.ndarray]:
    """`split_abar`'s rule for arrays: (a_v, a_r) of each abar, a_r fixed or a_v = a_r.

    Parameters
    ----------
    abar : array_like, shape (N,)
        >= 0.
    a_r : float or array_like, optional
        Fixed a_r of each point (a_v = abar^2 / a_r); default a_v = a_r = abar.

    Returns
    -------
    (ndarray, ndarray)
        a_v and a_r, shape (N,).

    Raises
    ------
    ValueError
        The rule of `split_abar`: an a_r of 0 with abar > 0 (no a_v gives it),
        negative or non-finite values.
    """
    import numpy as np

    a = np.atleast_1d(np.asarray(abar, dtype=float))
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        _fail("abar", "numbers >= 0", a[~(np.isfinite(a) & (a >= 0))][0])
    if a_r is None:
        return a, a.copy()
    ar = np.broadcast_to(np.asarray(a_r, dtype=float), a.shape).copy()
    if not np.all(np.isfinite(ar)) or np.any(ar < 0):
        _fail("ar", "numbers >= 0", ar[~(np.isfinite(ar) & (ar >= 0))][0])
    bad = (ar == 0) & (a > 0)
    if bad.any():
        raise ValueError(
            f"ar: expected a number > 0 when abar > 0, found 0.0 (at abar = {a[bad][0]!r})"
        )
    av = np.where(ar > 0, a * a / np.where(ar > 0, ar, 1.0), 0.0)
    return av, ar


def check_dt(dt: float, f_r: float, wbar_max: float = 1.0) -> float:
    """Validate the loop period against the shortest natural period.

    dt must be >= 0 and at most a quarter of the shortest natural period,
    1 / (f_r max(1, wbar_max)) [s]: the one dt check of the theory, the runs
    and the sweeps.

    Parameters
    ----------
    dt : float
        Loop period [s] (0: the continuous theory).
    f_r : float
        Natural frequency of the real pendulum [Hz].
    wbar_max : float
        Highest frequency ratio in the request.

    Returns
    -------
    float
        dt [s].
    """
    dt = check_nonnegative("dt", dt)
    period = 1.0 / (f_r * max(1.0, wbar_max))
    if dt > period / 4:
        raise ValueError(
            f"dt: expected at most a quarter of the shortest natural period "
            f"({period / 4:.4g} s for f_r={f_r:g} Hz and wbar up to {wbar_max:g}), found {dt!r}"
        )
    return dt


@dataclass(frozen=True)
class ModelParameters(_RealPendulum):
    """The loop's parameters but its operating point (wbar, a_v, a_r).

    What the theory of the tongue, a sweep and the report share: the
    pendula, their damping, the loop period and its delay. `at` adds an
    operating point and gives the `LoopParameters` of one run.

    Parameters
    ----------
    beta_per_s : float
        Linear damping rate beta [1/s] of the virtual pendulum (eq. 1) and,
        unless ``damping_r`` says otherwise, of the real one.
    f_r_hz : float
        Natural frequency of the real pendulum [Hz].
    dt_s : float
        Loop period [s]; 0 for the continuous theory.
    delay_steps : int
        Output delay [whole loop steps], >= 0.
    velocity : {"state", "difference"}
        Velocity mode of the simulated real pendulum (`LoopParameters`).
    damping_r : DampingModel, optional
        Damping of the real pendulum. Default: linear with beta_per_s.
    """

    beta_per_s: float = PAPER.beta_per_s
    f_r_hz: float = PAPER.f_r_hz
    dt_s: float = 0.0
    delay_steps: int = 0
    velocity: str = "state"
    damping_r: DampingModel | None = None

    def __post_init__(self) -> None:
        # validated by the very rules of LoopParameters
        p = self.at()
        for k in ("beta_per_s", "f_r_hz", "dt_s", "delay_steps", "damping_r"):
            object.__setattr__(self, k, getattr(p, k if k != "beta_per_s" else "beta_v_per_s"))

    def at(self, wbar: float = 1.0, a_v: float = 0.0, a_r: float = 0.0) -> LoopParameters:
        """The `LoopParameters` of the operating point (wbar, a_v, a_r)."""
        return LoopParameters(
            wbar=wbar,
            a_v=a_v,
            a_r=a_r,
            beta_v_per_s=self.beta_per_s,
            f_r_hz=self.f_r_hz,
            dt_s=self.dt_s,
            damping_r=self.damping_r,
            delay_steps=self.delay_steps,
            velocity=self.velocity,
        )

    @classmethod
    def from_rates(
        cls, beta, f_r, dt=0.0, delay_steps=0, velocity="state", beta_r=None
    ) -> ModelParameters:
        """From the theory's argument list ``(beta, f_r, dt, delay_steps, velocity, beta_r)``.

        The one place that list becomes the object: ``beta_r`` (default
        ``beta``) is the real pendulum's linear damping [1/s].
        """
        return cls(
            beta,
            f_r,
            dt,
            delay_steps,
            velocity,
            None if beta_r is None else DampingModel(beta_r),
        )

    @classmethod
    def of(cls, params: LoopParameters) -> ModelParameters:
        """The model parameters of a `LoopParameters` (its operating point dropped)."""
        return cls(
            params.beta_v_per_s,
            params.f_r_hz,
            params.dt_s,
            params.delay_steps,
            params.velocity,
            params.damping_r,
        )

    def replace(self, **changes) -> ModelParameters:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """The JSON names: {"beta", "f_r", "dt", "delay_steps", "velocity", "beta_r"}."""
        return {
            "beta": self.beta_per_s,
            "f_r": self.f_r_hz,
            "dt": self.dt_s,
            "delay_steps": self.delay_steps,
            "velocity": self.velocity,
            "beta_r": self.beta_r_per_s,
        }


@dataclass(frozen=True)
class ParameterUncertainty:
    """Standard uncertainties of beta and f_r: the one spelling of the band's inputs.

    Parameters
    ----------
    sigma_beta_per_s : float or None
        Standard uncertainty of beta [1/s]; None: not given.
    sigma_f_hz : float or None
        Standard uncertainty of f_r [Hz]; None: not given.
    """

    sigma_beta_per_s: float | None = None
    sigma_f_hz: float | None = None

    def __post_init__(self) -> None:
        for k, name in (("sigma_beta_per_s", "sigma-beta"), ("sigma_f_hz", "sigma-fr")):
            v = getattr(self, k)
            if v is not None:
                object.__setattr__(self, k, check_nonnegative(name, v))

    @classmethod
    def paper(cls) -> ParameterUncertainty:
        """The paper's: beta +- 0.2 1/s, f_r +- 0.01 Hz."""
        return cls(PAPER.sigma_beta_per_s, PAPER.sigma_f_hz)

    @property
    def given(self) -> bool:
        """True when either uncertainty is given (a band is wanted)."""
        return self.sigma_beta_per_s is not None or self.sigma_f_hz is not None

    @property
    def sigma_beta(self) -> float:
        """sigma_beta [1/s], 0 when not given."""
        return self.sigma_beta_per_s or 0.0

    @property
    def sigma_f(self) -> float:
        """sigma_f [Hz], 0 when not given."""
        return self.sigma_f_hz or 0.0

    def to_dict(self) -> dict:
        """{"sigma_beta", "sigma_fr"} [1/s, Hz] (0 where not given): the JSON names."""
        return {"sigma_beta": self.sigma_beta, "sigma_fr": self.sigma_f}


@dataclass(frozen=True)
class CouplingSplit:
    """How abar is split into a_v and a_r along the tongue (CLI.md's rule).

    Parameters
    ----------
    a_r : float, optional
        Fixed a_r: a_v = abar^2 / a_r.
    a_v : float, optional
        Fixed a_v: a_r = abar^2 / a_v.
    ratio : float, optional
        Fixed a_r / a_v: a_r = abar sqrt(ratio), a_v = abar / sqrt(ratio).
    With none given, a_v = a_r = abar (ratio 1).
    """

    a_r: float | None = None
    a_v: float | None = None
    ratio: float | None = None

    def __post_init__(self) -> None:
        given = [k for k in ("a_r", "a_v", "ratio") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"split: expected at most one of ar, av, ratio, found {given}")
        for k in ("a_r", "a_v", "ratio"):
            v = getattr(self, k)
            if v is not None:
                object.__setattr__(self, k, check_positive(k.replace("_", ""), v))

    def couplings(self, abar) -> tuple[np.ndarray, np.ndarray]:
        """(a_v, a_r) arrays for an array of abar."""
        import numpy as np  # not at the top: the command line reads params without numpy

        a = np.asarray(abar, dtype=float)
        if self.a_r is not None:
            return a * a / self.a_r, np.full(a.shape, self.a_r)
        if self.a_v is not None:
            return np.full(a.shape, self.a_v), a * a / self.a_v
        r = 1.0 if self.ratio is None else self.ratio
        return a / math.sqrt(r), a * math.sqrt(r)

    def to_dict(self) -> dict:
        """{"rule": "equal" | "ar" | "av" | "ratio", "value": float or None}."""
        for k, name in (("a_r", "ar"), ("a_v", "av"), ("ratio", "ratio")):
            if getattr(self, k) is not None:
                return {"rule": name, "value": float(getattr(self, k))}
        return {"rule": "equal", "value": None}
