"""Edges of the simulated tongue by tracing: brackets from theory, bisection in lanes.

A grid is the slowest way to find a boundary. `trace_edges` finds the
simulated edges of a list of abar rows directly:

1. each row's two edges are bracketed from the sampled-data theory
   (`stability.sampled_boundaries`), an inside point and an outside point
   ``delta`` away from the theoretical edge, and every bracket is checked by
   coupled runs and widened (``delta`` doubled) until it holds, so that edges
   moved by the loop's nonlinearity or by realism options are still found;
2. all brackets are then bisected together: each round runs every edge's
   midpoint as one lane of one call of the batch engine (`run_points`), until
   each bracket is at most ``tol`` wide.

A point is decided by `decide_points` (the stop rule, a hook: another rule
of "settled" plugs in as ``decide``): a run that ends mixed is inside, one
that ends at rest (dual) or over the top (runaway) is outside, one whose
envelope still grows by more than three standard errors is inside (its
rest state is unstable), and one that still decays goes on, 45 s at a
time, up to ``max_extensions`` times, and is outside if it has not stopped
decaying by then. All points of a round run in one call of the engine of
runs of different lengths (`rig.advance_pool`, rule "decided"): a lane
whose point is decided takes the next pending point.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from stability import PAPER, LoopParameters, ModelParameters, boundary_of

from .batch import STATE_CODES, run_points
from .classify import ClassifierConfig
from .run import n_steps_for

__all__ = ["TraceRequest", "TraceResult", "decide_points", "trace_edges"]

_MIXED, _DUAL, _UND, _RUN = (STATE_CODES[k] for k in ("mixed", "dual", "undetermined", "runaway"))


@dataclass(frozen=True)
class TraceRequest:
    """Parameters of a traced tongue, validated on construction.

    Attributes
    ----------
    abar : tuple of float
        The rows, each >= 0.
    base : LoopParameters
        beta, f_r, dt (and damping, delay, velocity mode) of every run.
    a_r : float or None
        Fixed a_r (a_v = abar^2 / a_r); None: a_v = a_r = abar.
    wbar_min, wbar_max : float
        The range the edges are searched in (0 < wbar_min < wbar_max).
    tol : float
        Width of the final brackets in wbar (the edge is their midpoint, so
        within tol / 2 of the simulated edge).
    duration_s : float
        Length of one run [s] (and of each continuation).
    phi0_rad : float
        Initial virtual angle [rad].
    delta : float
        Initial half-width of the brackets around the theoretical edges.
    max_extensions : int
        How many times a still-decaying run is continued before it counts as outside.
    """

    abar: tuple
    base: LoopParameters = LoopParameters()
    a_r: float | None = None
    wbar_min: float = 0.3
    wbar_max: float = 3.0
    tol: float = 2e-3
    duration_s: float = PAPER.duration_s
    phi0_rad: float = PAPER.phi0_rad
    delta: float = 0.01
    max_extensions: int = 3

    def __post_init__(self):
        a = tuple(float(x) for x in np.atleast_1d(np.asarray(self.abar, dtype=float)))
        if not a:
            raise ValueError("abar: expected at least one row, found none")
        if not all(math.isfinite(x) and x >= 0 for x in a):
            raise ValueError(f"abar: expected finite numbers >= 0, found {list(a)!r}")
        object.__setattr__(self, "abar", a)
        if not (math.isfinite(self.wbar_min) and self.wbar_min > 0):
            raise ValueError(f"wbar_min: expected a number > 0, found {self.wbar_min!r}")
        if not (math.isfinite(self.wbar_max) and self.wbar_max > self.wbar_min):
            raise ValueError(
                f"wbar_max: expected a number > wbar_min = {self.wbar_min:g}, "
                f"found {self.wbar_max!r}"
            )
        span = self.wbar_max - self.wbar_min
        if not (math.isfinite(self.tol) and 1e-6 <= self.tol < span):
            raise ValueError(
                f"tol: expected a number from 1e-6 to below the range's width {span:g}, "
                f"found {self.tol!r}"
            )
        if not (math.isfinite(self.delta) and 0 < self.delta):
            raise ValueError(f"delta: expected a number > 0, found {self.delta!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration: expected a number > 0, found {self.duration_s!r}")
        if self.a_r is not None and not (math.isfinite(self.a_r) and self.a_r > 0):
            raise ValueError(f"a_r: expected a number > 0, found {self.a_r!r}")
        if int(self.max_extensions) != self.max_extensions or self.max_extensions < 0:
            raise ValueError(
                f"max_extensions: expected a whole number >= 0, found {self.max_extensions!r}"
            )


@dataclass(frozen=True)
class TraceResult:
    """Traced edges of the simulated tongue.

    Attributes
    ----------
    boundaries : list of dict
        One row per abar: abar, wbar_low, wbar_high (None where there is no
        edge) and edge (None, "below_tip" when no point of the row locks,
        "beyond_range" when an edge lies outside [wbar_min, wbar_max]), as the
        ``boundaries`` of a sweep.
    theory : list of dict
        The sampled-data edges the brackets started from, in the same form.
    runs : int
        Coupled runs used (a continuation of a run counts as one more).
    extended_runs : int
        Runs continued because they were still decaying.
    rounds : int
        Calls of the batch engine (each one lane per open edge).
    tolerance : float
    elapsed_s : float
        Wall time [s].
    """

    boundaries: list
    theory: list
    runs: int
    extended_runs: int
    rounds: int
    tolerance: float
    elapsed_s: float

    def to_dict(self) -> dict:
        """The JSON object of ``interreality sweep --trace --json`` (without ``out``)."""
        return {
            "boundaries": self.boundaries,
            "theory": self.theory,
            "runs": self.runs,
            "extended_runs": self.extended_runs,
            "rounds": self.rounds,
            "tolerance": self.tolerance,
            "elapsed_s": self.elapsed_s,
        }


def decide_points(request: TraceRequest, wbar, abar, counter: dict) -> np.ndarray:
    """Is each point (wbar_i, abar_i) inside the simulated tongue? All points as lanes.

    The stop rule of tracing (see the module's docstring): mixed or growing
    beyond 3 standard errors inside; dual or runaway outside; still decaying
    after ``1 + max_extensions`` times ``duration_s`` outside.

    Parameters
    ----------
    request : TraceRequest
    wbar, abar : array_like, shape (N,)
    counter : dict
        "runs" (runs of duration_s: a point that went on counts once more for
        each extension) and "extended" are incremented.

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    w = np.asarray(wbar, dtype=float)
    a = np.asarray(abar, dtype=float)
    base = request.base
    n_steps = n_steps_for(request.duration_s, base.dt_s)
    cfg = ClassifierConfig.for_loop(base.dt_s, base.f_r_hz)
    # one engine call: every point runs in refilled lanes until decided (checked every
    # duration_s), at most 1 + max_extensions times duration_s (rig.advance_pool)
    r = run_points(
        base,
        w,
        a,
        request.a_r,
        n_steps=n_steps * (1 + int(request.max_extensions)),
        phi0_rad=request.phi0_rad,
        classifier=cfg,
        parallel=True,
        stop_rule="decided",
        check_every=n_steps,
        min_steps=n_steps,
    )
    segments = -(-r.steps // n_steps)  # runs of duration_s each point used
    counter["runs"] += int(segments.sum())
    counter["extended"] += int((segments - 1).sum())
    st, g = r.state, r.growth_per_s
    inside = (st == _MIXED) | ((st == _UND) & (g > 0))
    return inside


def trace_edges(request: TraceRequest, decide=None) -> TraceResult:
    """Find the simulated tongue's edges of every abar row (see the module's docstring).

    Parameters
    ----------
    request : TraceRequest
    decide : callable, optional
        ``decide(request, wbar, abar, counter) -> inside`` (arrays): the rule
        that decides points; default `decide_points`.

    Returns
    -------
    TraceResult
    """
    t0 = time.perf_counter()
    decide = decide or decide_points
    req = request
    base = req.base
    theory = boundary_of(
        np.array(req.abar), ModelParameters.of(base), wbar_min=req.wbar_min, wbar_max=req.wbar_max
    )
    counter = {"runs": 0, "extended": 0, "rounds": 0}
    lo_b, hi_b = req.wbar_min, req.wbar_max

    def run(points):
        # points: list of (wbar, abar); one call of the batch engine for all of them
        if not points:
            return []
        counter["rounds"] += 1
        w = np.array([p[0] for p in points])
        a = np.array([p[1] for p in points])
        return list(decide(req, w, a, counter))

    rows = []
    # edges: dicts with row index, side (-1 low, +1 high), inside, outside, delta
    edges = []
    for i, a in enumerate(req.abar):
        lo, hi = theory.wbar_low[i], theory.wbar_high[i]
        row = {"abar": a, "wbar_low": None, "wbar_high": None, "edge": None}
        rows.append(row)
        if not (np.isfinite(lo) or np.isfinite(hi)):
            row["edge"] = theory.edge[i] or "below_tip"
            continue
        lo = lo if np.isfinite(lo) else lo_b
        hi = hi if np.isfinite(hi) else hi_b
        centre = 0.5 * (lo + hi)
        for side, e in ((-1, lo), (+1, hi)):
            d = min(req.delta, 0.5 * abs(centre - e)) if hi > lo else req.delta
            edges.append(
                {
                    "row": i,
                    "side": side,
                    "theory": e,
                    "centre": centre,
                    "inside": min(max(e - side * d, lo_b), hi_b),
                    "outside": min(max(e + side * d, lo_b), hi_b),
                    "delta": d,
                    "state": "bracket",  # bracket -> bisect -> done | beyond | none
                }
            )
    # 1. brackets: the inside end must be inside, the outside end outside; an end
    # found on the wrong side becomes the other end, and the bracket moves on
    for e in edges:
        e["in_ok"] = e["out_ok"] = False
    while True:
        pending = [e for e in edges if e["state"] == "bracket"]
        if not pending:
            break
        pts, where = [], []
        for e in pending:
            a = req.abar[e["row"]]
            if not e["in_ok"]:
                where.append((e, "inside"))
                pts.append((e["inside"], a))
            if not e["out_ok"]:
                where.append((e, "outside"))
                pts.append((e["outside"], a))
        for (e, end), ins in zip(where, run(pts), strict=True):
            e[f"{end}_is_in"] = bool(ins)
        for e in pending:
            if not e["in_ok"] and not e.pop("inside_is_in"):
                e["outside"], e["out_ok"] = e["inside"], True  # known outside
                if e["inside"] == e["centre"]:
                    e["state"] = "none"  # not even the middle of the theory's tongue locks
                else:
                    e["inside"] = e["centre"]
                e.pop("outside_is_in", None)
                continue
            e["in_ok"] = True
            if not e["out_ok"] and e.pop("outside_is_in"):
                e["inside"] = e["outside"]  # known inside: widen outward
                e["delta"] *= 2
                nxt = e["theory"] + e["side"] * e["delta"]
                nxt = min(max(nxt, lo_b), hi_b)
                if nxt == e["inside"]:  # inside at the end of the range
                    e["state"] = "beyond"
                e["outside"] = nxt
                continue
            e["out_ok"] = True
            e["state"] = "bisect"
    # 2. bisection of every open bracket together
    while True:
        pending = [
            e for e in edges if e["state"] == "bisect" and abs(e["inside"] - e["outside"]) > req.tol
        ]
        if not pending:
            break
        mids = [0.5 * (e["inside"] + e["outside"]) for e in pending]
        got = run([(m, req.abar[e["row"]]) for m, e in zip(mids, pending, strict=True)])
        for m, ins, e in zip(mids, got, pending, strict=True):
            if ins:
                e["inside"] = m
            else:
                e["outside"] = m
    for e in edges:
        row = rows[e["row"]]
        key = "wbar_low" if e["side"] < 0 else "wbar_high"
        if e["state"] == "bisect":
            row[key] = float(0.5 * (e["inside"] + e["outside"]))
        elif e["state"] == "beyond":
            row["edge"] = "beyond_range"
        elif e["state"] == "none":
            row["edge"] = row["edge"] or "below_tip"
    for row in rows:
        if row["edge"] == "below_tip":
            row["wbar_low"] = row["wbar_high"] = None
    return TraceResult(
        boundaries=rows,
        theory=theory.rows(),
        runs=counter["runs"],
        extended_runs=counter["extended"],
        rounds=counter["rounds"],
        tolerance=req.tol,
        elapsed_s=round(time.perf_counter() - t0, 4),
    )
