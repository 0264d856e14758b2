"""The edges of the simulated tongue: from a sweep's grid, and refined by bisection.

`grid_boundary` reads each abar row of a sweep's states and gives the
midpoints of the mixed run's ends; `refine_boundary` bisects each edge on
wbar to a tolerance, lengthening the runs that end undetermined. Both give
one `stability.TongueBoundary` (rows of abar with their edges and reasons),
the type of every tongue of the project; `grid_edges` and `refine_edges`
are its JSON rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from stability import TongueBoundary

from .batch import STATE_CODES, run_points
from .classify import ClassifierConfig
from .run import n_steps_for

if TYPE_CHECKING:
    import xarray as xr

    from .grid import SweepSpec

__all__ = [
    "grid_boundary",
    "grid_edges",
    "RefinedEdges",
    "refine_boundary",
    "refine_edges",
    "state_counts",
    "with_undetermined",
]


def grid_boundary(ds: xr.Dataset) -> TongueBoundary:
    """Edges of the simulated tongue per abar: midpoints of the mixed run's ends.

    Parameters
    ----------
    ds : xarray.Dataset or rig.store.SweepArrays
        A sweep's grid (its wbar, abar and state).

    Returns
    -------
    stability.TongueBoundary
        wbar_low, wbar_high (NaN where none) and the reason of each row: None,
        "below_tip" when every point came to rest (or went over the top),
        "undetermined" when no point is mixed but some ended undetermined (too
        close to an edge for the run's length) or are not computed yet: the
        runs do not say whether the row is below the tip; "beyond_range" when
        the mixed run touches the grid's end.
    """
    w = ds["wbar"].values
    a = np.asarray(ds["abar"].values, float)
    lows, highs = np.full(a.size, np.nan), np.full(a.size, np.nan)
    reasons = []
    for i in range(a.size):
        row = ds["state"].values[i]
        mixed = np.nonzero(row == STATE_CODES["mixed"])[0]
        if mixed.size == 0:
            # an undetermined run, or a point not computed yet (-1), leaves the row open
            unsure = bool(((row == STATE_CODES["undetermined"]) | (row < 0)).any())
            reasons.append("undetermined" if unsure else "below_tip")
            continue
        lo, hi = mixed[0], mixed[-1]
        reason = None
        if lo == 0:
            reason = "beyond_range"
        else:
            lows[i] = 0.5 * (w[lo - 1] + w[lo])
        if hi == w.size - 1:
            reason = "beyond_range"
        else:
            highs[i] = 0.5 * (w[hi] + w[hi + 1])
        reasons.append(reason)
    return TongueBoundary(a, lows, highs, reasons, wbar_min=float(w[0]), wbar_max=float(w[-1]))


def grid_edges(ds: xr.Dataset) -> list[dict]:
    """The rows of `grid_boundary` (abar, wbar_low, wbar_high, edge; None: no edge)."""
    return grid_boundary(ds).rows()


def state_counts(state) -> dict:
    """Points of each final state ({"dual", "mixed", "undetermined", "runaway"}: int).

    Parameters
    ----------
    state : array_like of int
        State codes (`rig.batch.STATE_CODES`; -1, not computed, is not counted).
    """
    st = np.asarray(state)
    return {name: int((st == code).sum()) for name, code in STATE_CODES.items()}


def with_undetermined(rows: list[dict], state) -> list[dict]:
    """``rows`` (one per abar row of ``state``), each with ``undetermined``: its count of
    undetermined points, in place.

    A row's grid edges are the ends of its mixed run; undetermined points
    beside them (runs too close to an edge to end at rest or locked in their
    duration) mean that the tongue's edge may lie further out, up to the
    nearest point at rest (`refine_boundary` decides them).
    """
    counts = (np.asarray(state) == STATE_CODES["undetermined"]).sum(axis=-1)
    for row, k in zip(rows, np.atleast_1d(counts), strict=True):
        row["undetermined"] = int(k)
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


@dataclass(frozen=True)
class RefinedEdges:
    """The simulated edges bisected to a tolerance (`refine_boundary`).

    Attributes
    ----------
    boundary : stability.TongueBoundary
    tolerance : float
        Width of the final brackets in wbar.
    lengthened_runs : int
        Runs lengthened because they ended undetermined.
    """

    boundary: TongueBoundary
    tolerance: float
    lengthened_runs: int

    def to_dict(self) -> dict:
        """{"boundaries": rows as `grid_edges`, "tolerance", "lengthened_runs"}."""
        return {
            "boundaries": self.boundary.rows(),
            "tolerance": self.tolerance,
            "lengthened_runs": self.lengthened_runs,
        }


def refine_boundary(spec: SweepSpec, ds: xr.Dataset, tol: float = 0.002) -> RefinedEdges:
    """Bisect each edge on wbar to ``tol``, lengthening undetermined runs.

    Per abar row: an inside seed (a mixed point, or else the undetermined
    point of largest X that a lengthened run finds mixed), and on each side
    the nearest grid point at rest (dual) as the outside bracket; then
    bisection, each midpoint classified with `_mixed_at` (runs still
    undetermined are lengthened to 2 and 4 times the duration).

    Returns
    -------
    RefinedEdges
        The grid's boundary (`grid_boundary`) with the rows refined.
    """
    grid = grid_boundary(ds)
    lows, highs, reasons = grid.wbar_low.copy(), grid.wbar_high.copy(), list(grid.edge)
    w = ds["wbar"].values
    counter = {"lengthened": 0}
    for i, a in enumerate(grid.abar):
        st = ds["state"].values[i]
        a = float(a)
        seeds = list(np.nonzero(st == STATE_CODES["mixed"])[0])
        if not seeds:
            und = np.nonzero(st == STATE_CODES["undetermined"])[0]
            if und.size:
                k = int(und[np.nanargmax(ds["X"].values[i][und])])
                if _mixed_at(spec, float(w[k]), a, counter):
                    seeds = [k]
        if not seeds:
            continue
        reasons[i] = None
        for out, k_in, side in ((lows, seeds[0], -1), (highs, seeds[-1], +1)):
            # the nearest point outward that is not locked (lengthened if undetermined)
            k_out = None
            j = k_in + side
            while 0 <= j < w.size:
                # an undetermined point, or one not computed yet (-1), is run to decide it
                if st[j] in (STATE_CODES["dual"], STATE_CODES["runaway"]) or (
                    (st[j] == STATE_CODES["undetermined"] or st[j] < 0)
                    and not _mixed_at(spec, float(w[j]), a, counter)
                ):
                    k_out = j
                    break
                k_in = j
                j += side
            if k_out is None:
                out[i] = np.nan
                reasons[i] = "beyond_range"
                continue
            inside = float(w[k_in])
            outside = float(w[k_out])
            while abs(inside - outside) > tol:
                mid = 0.5 * (inside + outside)
                if _mixed_at(spec, mid, a, counter):
                    inside = mid
                else:
                    outside = mid
            out[i] = 0.5 * (inside + outside)
    b = TongueBoundary(
        grid.abar, lows, highs, reasons, wbar_min=grid.wbar_min, wbar_max=grid.wbar_max
    )
    return RefinedEdges(b, tol, counter["lengthened"])


def refine_edges(spec: SweepSpec, ds: xr.Dataset, tol: float = 0.002) -> dict:
    """`refine_boundary` as a dict: {"boundaries", "tolerance", "lengthened_runs"}."""
    return refine_boundary(spec, ds, tol).to_dict()
