"""The paper's values and the checks every parameter goes through.

`PAPER` holds the values of the paper (beta = 0.45 +- 0.2 1/s,
f_r = 1.57 +- 0.01 Hz, dt = 35 ms, 45 s runs started from phi_0 = 0.3 rad),
used wherever a parameter is not given. `check_finite`, `check_positive` and
`check_nonnegative` turn a value into a float or raise a `ValueError` naming
the argument and what is accepted. Both the damping model
(`stability.damping_model`) and the loop's parameters (`stability.params`)
build on this module, which imports nothing of the package.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "PAPER",
    "PaperDefaults",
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
