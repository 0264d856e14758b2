"""Physical parameters of the coupled real/virtual pendulum system.

Every quantity carries SI units: damping rates in 1/s, frequencies in Hz,
time steps in s, angles in rad. The coupling constants ``a_v`` and ``a_r``
and the frequency ratio ``wbar`` are dimensionless.

`Coupling` and `split_abar` split the coupling strength abar into a_v and
a_r; `LoopParameters` is everything the loop step needs; `grid_axis` is a
grid axis as the user wrote it. The paper's values and the checks of every
parameter are in `stability.paper`, the damping model in
`stability.damping_model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from .damping_model import DampingModel
from .paper import PAPER, _fail, check_nonnegative, check_positive

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "grid_axis",
    "grid_axes",
    "Coupling",
    "split_abar",
    "LoopParameters",
]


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


def grid_axes(wbar, abar, bytes_per_point: float) -> tuple[np.ndarray, np.ndarray]:
    """A sweep's axes as 1-D float arrays, checked before the grid is allocated.

    Parameters
    ----------
    wbar, abar : array_like
        Frequency ratios (> 0) and coupling strengths (>= 0) [dimensionless].
    bytes_per_point : float
        Planned memory of one grid point [bytes] (a sweep's: `rig.store.BYTES_PER_POINT`).

    Returns
    -------
    (ndarray, ndarray)

    Raises
    ------
    ValueError
        An axis empty, not 1-D, not finite or out of range;
        `MemoryLimitError` (a ValueError): the grid's planned memory passes
        `memory_limit_bytes`.
    """
    import numpy as np

    from .limits import check_memory

    axes = []
    for name, v, low in (("wbar", wbar, "> 0"), ("abar", abar, ">= 0")):
        x = np.asarray(v, float)
        if x.ndim != 1 or x.size == 0:
            raise ValueError(
                f"{name}: expected a 1-D axis of at least one value, found shape {x.shape}"
            )
        bad = ~np.isfinite(x) | ((x <= 0) if low == "> 0" else (x < 0))
        if bad.any():
            raise ValueError(f"{name}: expected finite numbers {low}, found {float(x[bad][0])!r}")
        axes.append(x)
    points = axes[0].size * axes[1].size
    check_memory("wbar/abar", points * bytes_per_point, f"a grid of {points} points")
    return axes[0], axes[1]


#: names that moved to smaller modules, still importable from here
_MOVED = {
    "CouplingSplit": "model",
    "PaperDefaults": "paper",
    "check_finite": "paper",
    "EquivalentDamping": "damping_model",
    "equivalent_linear_beta": "damping_model",
    "AMPLITUDE_OF_INTEREST_RAD": "damping_model",
}


def __getattr__(name):
    # CouplingSplit moved to stability.model (the split rules); PaperDefaults and the
    # checks to stability.paper, the damping model to stability.damping_model
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(f"{__package__}.{_MOVED[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
