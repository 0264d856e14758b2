"""The edges of the simulated tongue: from a sweep's grid, and refined by bisection.

`grid_edges` reads each abar row of a sweep's states and gives the
midpoints of the mixed run's ends; `refine_edges` bisects each edge on wbar
to a tolerance, lengthening the runs that end undetermined.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from .batch import STATE_CODES, run_points
from .classify import ClassifierConfig
from .run import n_steps_for

if TYPE_CHECKING:
    from .grid import SweepSpec

__all__ = ["grid_edges", "refine_edges"]


def grid_edges(ds: xr.Dataset) -> list[dict]:
    """Edges of the simulated tongue per abar: midpoints of the mixed run's ends.

    Returns
    -------
    list of dict
        abar, wbar_low, wbar_high, edge (None, "below_tip" when no point is
        mixed, "beyond_range" when the mixed run touches the grid's end).
    """
    w = ds["wbar"].values
    rows = []
    for i, a in enumerate(ds["abar"].values):
        st = ds["state"].values[i]
        mixed = np.nonzero(st == STATE_CODES["mixed"])[0]
        if mixed.size == 0:
            rows.append(
                {"abar": float(a), "wbar_low": None, "wbar_high": None, "edge": "below_tip"}
            )
            continue
        lo, hi = mixed[0], mixed[-1]
        reason = None
        wl = wh = None
        if lo == 0:
            reason = "beyond_range"
        else:
            wl = float(0.5 * (w[lo - 1] + w[lo]))
        if hi == w.size - 1:
            reason = "beyond_range"
        else:
            wh = float(0.5 * (w[hi] + w[hi + 1]))
        rows.append({"abar": float(a), "wbar_low": wl, "wbar_high": wh, "edge": reason})
    return rows


def _mixed_at(spec: SweepSpec, w: float, a: float, counter: dict) -> bool:
    """Is (w, a) mixed? Undetermined runs are lengthened (x2, up to x4) first."""
    cfg = ClassifierConfig.for_loop(spec.base.dt_s, spec.base.f_r_hz)
    for factor in (1, 2, 4):
        n = n_steps_for(spec.duration_s * factor, spec.base.dt_s)
        r = run_points(
            spec.base, [w], [a], spec.a_r, n_steps=n, phi0_rad=spec.phi0_rad, classifier=cfg
        )
        st = int(r.state[0])
        if st != STATE_CODES["undetermined"]:
            return st == STATE_CODES["mixed"]
        if factor < 4:
            counter["lengthened"] += 1
    return False


def refine_edges(spec: SweepSpec, ds: xr.Dataset, tol: float = 0.002) -> dict:
    """Bisect each edge on wbar to ``tol``, lengthening undetermined runs.

    Per abar row: an inside seed (a mixed point, or else the undetermined
    point of largest X that a lengthened run finds mixed), and on each side
    the nearest grid point at rest (dual) as the outside bracket; then
    bisection, each midpoint classified with `_mixed_at` (runs still
    undetermined are lengthened to 2 and 4 times the duration).

    Returns
    -------
    dict
        {"boundaries": rows as `grid_edges` (refined), "tolerance": tol,
        "lengthened_runs": how many runs were lengthened}.
    """
    rows = grid_edges(ds)
    w = ds["wbar"].values
    counter = {"lengthened": 0}
    for i, row in enumerate(rows):
        st = ds["state"].values[i]
        a = float(ds["abar"].values[i])
        mixed = np.nonzero(st == STATE_CODES["mixed"])[0]
        seeds = list(mixed)
        if not seeds:
            und = np.nonzero(st == STATE_CODES["undetermined"])[0]
            if und.size:
                k = int(und[np.nanargmax(ds["X"].values[i][und])])
                if _mixed_at(spec, float(w[k]), a, counter):
                    seeds = [k]
        if not seeds:
            continue
        row["edge"] = None
        for key, k_in, side in (("wbar_low", seeds[0], -1), ("wbar_high", seeds[-1], +1)):
            # the nearest point outward that is not locked (lengthened if undetermined)
            k_out = None
            j = k_in + side
            while 0 <= j < w.size:
                if st[j] in (STATE_CODES["dual"], STATE_CODES["runaway"]) or (
                    st[j] == STATE_CODES["undetermined"]
                    and not _mixed_at(spec, float(w[j]), a, counter)
                ):
                    k_out = j
                    break
                k_in = j
                j += side
            if k_out is None:
                row[key] = None
                row["edge"] = "beyond_range"
                continue
            inside = float(w[k_in])
            outside = float(w[k_out])
            while abs(inside - outside) > tol:
                mid = 0.5 * (inside + outside)
                if _mixed_at(spec, mid, a, counter):
                    inside = mid
                else:
                    outside = mid
            row[key] = 0.5 * (inside + outside)
    return {"boundaries": rows, "tolerance": tol, "lengthened_runs": counter["lengthened"]}
