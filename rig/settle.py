"""Runs that go on until they have settled (`rig.classify.SettleRule`).

A 45 s run near an edge of the tongue has not finished its transient: the
growth or decay rate of the oscillation vanishes with the distance from the
edge (about 7 |dwbar| 1/s at the lower edge at abar = 0.364, dt = 35 ms).
`run_settled` runs each point for the paper's 45 s (X keeps the paper's
definition over that run), then continues it in segments with the existing
batch engine, checking the settle rule after each, until the run has settled
or reaches the cap. The settled state, the model time it took and the final
amplitude (max |theta| over ten periods after settling) are returned beside
the paper's X.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stability import LoopParameters, initial_state, parameter_vector, simulate_loop, state_size
from stability.step import PAR_AR, PAR_AV, PAR_OMEGA_V2

from .batch import advance_batch
from .classify import (
    ClassifierConfig,
    SettleRule,
    classifier_init,
    classifier_result,
    settled_state,
)
from .run import n_steps_for

__all__ = ["SettledRun", "run_settled"]


@dataclass(frozen=True)
class SettledRun:
    """One point run until settled.

    Attributes
    ----------
    X_rad : float or None
        The paper's X: max |theta| over 25 s <= t <= 45 s (first ``duration_s``) [rad].
    state_first : str or None
        The classifier's state at the end of the first ``duration_s``.
    state : str
        The settled state ("dual", "mixed", "runaway"), or "undetermined"
        when the cap was reached first.
    settled : bool
    duration_s : float
        Model time the point ran [s].
    amplitude_rad : float or None
        max |theta| over the last ten periods of the real pendulum [rad].
    growth_per_s : float or None
        Envelope growth rate at the end [1/s].
    final_state : ndarray
        Loop state at the end (for continuation).
    """

    X_rad: float | None
    state_first: str | None
    state: str
    settled: bool
    duration_s: float
    amplitude_rad: float | None
    growth_per_s: float | None
    final_state: np.ndarray

    def to_dict(self) -> dict:
        """The JSON fields of a point (without the loop state)."""
        return {
            "X": self.X_rad,
            "state_first": self.state_first,
            "state": self.state,
            "settled": self.settled,
            "duration_s": self.duration_s,
            "amplitude": self.amplitude_rad,
            "growth_per_s": self.growth_per_s,
        }


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


def run_settled(
    base: LoopParameters,
    wbar: float,
    abar: float,
    a_r: float | None = None,
    *,
    state: np.ndarray | None = None,
    phi0_rad: float = 0.3,
    duration_s: float = 45.0,
    rule: SettleRule | None = None,
    floor_rad: float = 1e-3,
) -> SettledRun:
    """Run one point of the loop until it has settled.

    Parameters
    ----------
    base : LoopParameters
        beta, f_r, dt, damping, delay, velocity mode.
    wbar, abar : float
    a_r : float, optional
        Fixed a_r (a_v = abar^2 / a_r); default a_v = a_r = abar.
    state : ndarray, optional
        Loop state to start from (continuation); default the paper's start.
    phi0_rad : float
        Initial virtual angle when ``state`` is not given [rad].
    duration_s : float
        The first run, over which X is taken [s] (the paper's 45 s).
    rule : SettleRule, optional
    floor_rad : float
        Amplitude floor of the classifier [rad].

    Returns
    -------
    SettledRun
    """
    rule = rule or SettleRule()
    dt = base.dt_s
    if a_r is None:
        av = ar = float(abar)
    else:
        ar = float(a_r)
        av = float(abar) ** 2 / ar if ar > 0 else 0.0
    p0 = parameter_vector(base.replace(wbar=1.0, a_v=0.0, a_r=0.0))
    ps = p0[None, :].copy()
    # the formula of rig.batch.run_points: bit for bit the vector a single run builds
    ps[:, PAR_OMEGA_V2] = (np.array([wbar]) * base.omega0) ** 2
    ps[:, PAR_AV] = av
    ps[:, PAR_AR] = ar
    if state is None:
        xs = initial_state(phi0_rad, base.delay_steps)[None, :].copy()
    else:
        xs = np.array(state, dtype=float, copy=True).reshape(1, state_size(base.delay_steps))
    cfg = ClassifierConfig.for_loop(dt, base.f_r_hz, floor_rad)
    cs = classifier_init(cfg)[None, :].copy()
    n_first = n_steps_for(duration_s, dt)
    advance_batch(xs, ps, cs, n_first)
    first = classifier_result(cs[0], cfg)
    t = n_first * dt
    settled = settled_state(cs[0], cfg, rule, base.f_r_hz) if first.state is not None else None
    # the continuation's classifier: from the end of the first run, a longer fit
    cfg2 = ClassifierConfig(
        dt_s=dt, t_from_s=0.0, floor_rad=floor_rad, block_s=cfg.block_s, fit_blocks=30
    )
    cs2 = classifier_init(cfg2)[None, :].copy()
    n_seg = max(1, n_steps_for(rule.segment_s, dt))
    last = first
    while settled is None and t < rule.max_duration_s - 1e-9:
        n = min(n_seg, max(1, int(round((rule.max_duration_s - t) / dt))))
        advance_batch(xs, ps, cs2, n)
        t += n * dt
        settled = settled_state(cs2[0], cfg2, rule, base.f_r_hz)
        last = classifier_result(cs2[0], cfg2)
    # amplitude: max |theta| over ten periods from here (the same step code)
    params = base.replace(wbar=float(wbar), a_v=av, a_r=ar)
    amp = None
    if settled != "runaway" and np.all(np.isfinite(xs[0])):
        n10 = max(1, int(math.ceil(rule.periods / base.f_r_hz / dt)))
        tr = simulate_loop(params, n10, state=xs[0])
        amp = float(np.max(np.abs(tr.theta_rad)))
        xs[0] = tr.final_state
        t += n10 * dt
    return SettledRun(
        X_rad=first.X_rad,
        state_first=first.state,
        state=settled or "undetermined",
        settled=settled is not None,
        duration_s=round(t, 9),
        amplitude_rad=amp,
        growth_per_s=_num(last.growth_per_s),
        final_state=xs[0].copy(),
    )
