"""Where the linear theory stops: the onset with Coulomb friction, by simulation.

The tongue of `stability` is the linear instability of the rest state. With
dry (Coulomb) friction c_c on the real pendulum the rest state sticks: the
equivalent viscous damping of a swing of amplitude A grows without bound as
A -> 0 (2 c_c / (pi omega_0 A), `stability.equivalent_linear_beta`), so a
pendulum at rest, or one given too small a kick, stays at rest even inside
the linear tongue, where without friction any kick grows. `coulomb_onset`
shows it with the loop itself: across the linear tongue of one abar row it
runs the coupled loop, until settled (`rig.run_settled_points`), from a
tiny and from a large kick of the virtual pendulum, with Coulomb friction
and without, and finds by bisection (in log phi_0, all wbar as lanes of
the batch engine) the smallest kick that still locks. The linear theory
describes the onset only for kicks above that threshold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stability import DampingModel, LoopParameters, initial_state, sampled_boundaries

from .batch import STATE_CODES
from .classify import SettleRule
from .settle import run_settled_points

__all__ = ["KickOnset", "coulomb_onset"]

_NAMES = {v: k for k, v in STATE_CODES.items()}


@dataclass(frozen=True)
class KickOnset:
    """Settled states from small and large kicks across the linear tongue.

    Attributes
    ----------
    abar, a_r : float
        The row and its fixed a_r (a_v = abar^2 / a_r).
    coulomb_rad_per_s2 : float
        Coulomb friction of the real pendulum [rad/s^2].
    linear_low, linear_high : float
        The sampled theory's edges of the row (linear, no friction) [wbar].
    wbar : ndarray, shape (n,)
        Points inside the linear tongue.
    kick_small_rad, kick_large_rad : float
        The two kicks phi_0 of the virtual pendulum [rad].
    without : dict
        "small", "large": settled state names per point, Coulomb off.
    with_coulomb : dict
        Likewise with Coulomb friction.
    threshold_rad : ndarray, shape (n,)
        Smallest kick that locks with Coulomb friction (geometric midpoint of
        the final bracket; NaN where the small kick locks already or the
        large one does not).
    rounds : int
        Bisection rounds (bracket ratio kick_large / kick_small to the
        power 2^-rounds).
    """

    abar: float
    a_r: float
    coulomb_rad_per_s2: float
    linear_low: float
    linear_high: float
    wbar: np.ndarray
    kick_small_rad: float
    kick_large_rad: float
    without: dict
    with_coulomb: dict
    threshold_rad: np.ndarray
    rounds: int

    def to_dict(self) -> dict:
        """JSON form (no NaN: None)."""

        def num(x):
            return float(x) if np.isfinite(x) else None

        return {
            "abar": self.abar,
            "a_r": self.a_r,
            "coulomb_rad_per_s2": self.coulomb_rad_per_s2,
            "linear_low": num(self.linear_low),
            "linear_high": num(self.linear_high),
            "wbar": [float(w) for w in self.wbar],
            "kick_small_rad": self.kick_small_rad,
            "kick_large_rad": self.kick_large_rad,
            "without_coulomb": self.without,
            "with_coulomb": self.with_coulomb,
            "threshold_rad": [num(x) for x in self.threshold_rad],
            "rounds": self.rounds,
        }

    def summary(self) -> str:
        """One sentence: what the simulation shows."""
        t = self.threshold_rad[np.isfinite(self.threshold_rad)]
        small_rest = sum(s == "dual" for s in self.with_coulomb["small"])
        if not t.size:
            return (
                f"With Coulomb friction {self.coulomb_rad_per_s2:g} rad/s^2 at abar = "
                f"{self.abar:g}: no finite kick threshold found across the linear tongue."
            )
        return (
            f"With Coulomb friction {self.coulomb_rad_per_s2:g} rad/s^2 at abar = "
            f"{self.abar:g}, a kick of {self.kick_small_rad:g} rad stays at rest at "
            f"{small_rest} of {self.wbar.size} points inside the linear tongue (without "
            f"friction every one locks), and a kick of {self.kick_large_rad:g} rad locks; "
            f"the smallest kick that locks is {t.min():.2g}-{t.max():.2g} rad, largest "
            "near the edges: the linear theory describes the onset only for kicks above it."
        )


def _settled_states(base, w, abar, a_r, kicks, rule):
    n = w.size
    kicks = np.broadcast_to(np.asarray(kicks, float), (n,))
    states = np.stack([initial_state(float(k), base.delay_steps) for k in kicks])
    r = run_settled_points(base, w, np.full(n, abar), a_r, states=states, rule=rule, parallel=True)
    return r.state


def coulomb_onset(
    base: LoopParameters,
    abar: float,
    *,
    a_r: float,
    coulomb_rad_per_s2: float,
    n_wbar: int = 9,
    kick_small_rad: float = 1e-5,
    kick_large_rad: float = 0.3,
    rounds: int = 10,
    rule: SettleRule | None = None,
) -> KickOnset:
    """Settled states from small and large kicks across the linear tongue, with Coulomb friction.

    Parameters
    ----------
    base : LoopParameters
        beta, f_r, dt, delay of the loop; the real pendulum's linear damping
        is ``base.damping_r.beta_per_s``.
    abar : float
        The row (above the tip).
    a_r : float
        Fixed a_r (a_v = abar^2 / a_r).
    coulomb_rad_per_s2 : float
        Coulomb friction c_c [rad/s^2], > 0.
    n_wbar : int
        Points across the linear tongue (its edges excluded), >= 1.
    kick_small_rad, kick_large_rad : float
        Kicks phi_0 of the virtual pendulum [rad], 0 < small < large < pi.
    rounds : int
        Bisection rounds in log phi_0.
    rule : SettleRule, optional
        Default: a cap of 300 s.

    Returns
    -------
    KickOnset

    Raises
    ------
    ValueError
        A bad argument, or a row with no linear tongue.
    """
    if not (math.isfinite(coulomb_rad_per_s2) and coulomb_rad_per_s2 > 0):
        raise ValueError(f"coulomb: expected a number > 0, found {coulomb_rad_per_s2!r}")
    if not (0 < kick_small_rad < kick_large_rad < math.pi):
        raise ValueError(
            "kicks: expected 0 < kick_small < kick_large < pi, found "
            f"{kick_small_rad!r}, {kick_large_rad!r}"
        )
    if int(n_wbar) != n_wbar or not 1 <= n_wbar <= 1000:
        raise ValueError(f"n_wbar: expected a whole number from 1 to 1000, found {n_wbar!r}")
    if int(rounds) != rounds or not 0 <= rounds <= 60:
        raise ValueError(f"rounds: expected a whole number from 0 to 60, found {rounds!r}")
    rule = rule or SettleRule(max_duration_s=300.0)
    beta_r = base.damping_r.beta_per_s
    b = sampled_boundaries(
        [abar],
        base.beta_v_per_s,
        base.f_r_hz,
        base.dt_s,
        delay_steps=base.delay_steps,
        velocity=base.velocity,
        beta_r=beta_r,
    )
    lo, hi = float(b.wbar_low[0]), float(b.wbar_high[0])
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"abar: {abar:g} has no linear tongue in wbar 0.3..3 ({b.edge[0]})")
    w = np.linspace(lo, hi, int(n_wbar) + 2)[1:-1]
    free = base.replace(damping_r=DampingModel(beta_r, 0.0, 0.0))
    dry = base.replace(damping_r=DampingModel(beta_r, 0.0, float(coulomb_rad_per_s2)))
    out = {}
    for name, p in (("without", free), ("with", dry)):
        out[name] = {
            size: [_NAMES[int(s)] for s in _settled_states(p, w, abar, a_r, k, rule)]
            for size, k in (("small", kick_small_rad), ("large", kick_large_rad))
        }
    mixed = "mixed"
    lo_k = np.full(w.size, math.log(kick_small_rad))
    hi_k = np.full(w.size, math.log(kick_large_rad))
    open_ = np.array(
        [
            s != mixed and t == mixed
            for s, t in zip(out["with"]["small"], out["with"]["large"], strict=True)
        ]
    )
    idx = np.nonzero(open_)[0]
    for _ in range(int(rounds)):
        if not idx.size:
            break
        mid = 0.5 * (lo_k[idx] + hi_k[idx])
        st = _settled_states(dry, w[idx], abar, a_r, np.exp(mid), rule)
        locks = st == STATE_CODES[mixed]
        hi_k[idx[locks]] = mid[locks]
        lo_k[idx[~locks]] = mid[~locks]
    thr = np.where(open_, np.exp(0.5 * (lo_k + hi_k)), np.nan)
    return KickOnset(
        float(abar),
        float(a_r),
        float(coulomb_rad_per_s2),
        lo,
        hi,
        w,
        float(kick_small_rad),
        float(kick_large_rad),
        out["without"],
        out["with"],
        thr,
        int(rounds),
    )
