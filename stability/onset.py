"""The onset along the tongue's edges: l1 on each edge per abar, and the Bautin points.

`tongue_criticality` finds the edges (continuous, or of the sampled loop
for dt > 0) and the first Lyapunov coefficient on each
(`stability.hopf_coefficients`, `stability.sampled_hopf_coefficients`):
a soft onset (l1 < 0, no hysteresis) or a hard one (l1 > 0); `bautin_points`
locates where l1 changes sign along an edge (a generalised Hopf point). The
theory is in `stability.criticality`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .analysis import boundary_of
from .criticality import HopfCoefficients, hopf_coefficients
from .model import CouplingSplit, ModelParameters
from .paper import PAPER, check_nonnegative
from .sampled_hopf import sampled_hopf_coefficients
from .tongue import TongueBoundary

__all__ = [
    "BautinPoint",
    "CriticalityResult",
    "tongue_criticality",
    "tongue_bautin",
    "bautin_points",
    "ABAR_MAX",
]


@dataclass(frozen=True)
class BautinPoint:
    """A generalised Hopf point: l1 changes sign along an edge.

    Attributes
    ----------
    edge : {"low", "high"}
    abar, wbar : float
    """

    edge: str
    abar: float
    wbar: float

    def to_dict(self) -> dict:
        """{"edge", "abar", "wbar"}."""
        return {"edge": self.edge, "abar": float(self.abar), "wbar": float(self.wbar)}


@dataclass(frozen=True)
class CriticalityResult:
    """l1 along both edges of a tongue.

    Attributes
    ----------
    boundary : TongueBoundary
        The edges (continuous, or sampled when ``dt`` > 0).
    split : CouplingSplit
    a_v, a_r : ndarray, shape (m,)
        Couplings of each row.
    low, high : HopfCoefficients
        At the lower and upper edges (NaN where there is no edge).
    bautin : list of BautinPoint
        Sign changes of l1 along each edge, refined in abar to 1e-6: between
        the rows asked, or (``bautin_over="tongue"``) over the tongue's own
        range, from its tip to abar = `ABAR_MAX` (`tongue_bautin`).
    """

    boundary: TongueBoundary
    split: CouplingSplit
    a_v: np.ndarray
    a_r: np.ndarray
    low: HopfCoefficients
    high: HopfCoefficients
    bautin: list = field(default_factory=list)

    def rows(self) -> list[dict]:
        """Per abar: a_v, a_r, l1_low, l1_high, amp_low, amp_high (None where no edge)."""
        out = []
        for i in range(self.boundary.abar.size):

            def num(x):
                return float(x) if np.isfinite(x) else None

            out.append(
                {
                    "a_v": float(self.a_v[i]),
                    "a_r": float(self.a_r[i]),
                    "l1_low": num(self.low.l1[i]),
                    "l1_high": num(self.high.l1[i]),
                    "amp_low": num(self.low.amp[i]),
                    "amp_high": num(self.high.amp[i]),
                }
            )
        return out


def _coefficients(wb, av, ar, model: ModelParameters):
    """HopfCoefficients at finite points, NaN elsewhere."""
    ok = np.isfinite(wb)
    n = wb.size
    nan = np.full(n, np.nan)
    res = [nan.copy() for _ in range(4)]
    m = model
    if ok.any():
        if m.dt_s > 0:
            c = sampled_hopf_coefficients(
                wb[ok],
                av[ok],
                ar[ok],
                m.beta_per_s,
                m.f_r_hz,
                m.dt_s,
                delay_steps=m.delay_steps,
                velocity=m.velocity,
                beta_r=m.beta_r_per_s,
            )
        else:
            c = hopf_coefficients(
                wb[ok], av[ok], ar[ok], m.beta_per_s, m.f_r_hz, beta_r=m.beta_r_per_s
            )
        for r, v in zip(res, (c.omega_rad_s, c.l1, c.dsigma_dwbar, c.amp), strict=True):
            r[ok] = v
    return HopfCoefficients(wb, av, ar, *res, dt=float(m.dt_s))


def _edges(abar, model: ModelParameters, wbar_min, wbar_max):
    return boundary_of(abar, model, wbar_min=wbar_min, wbar_max=wbar_max)


def tongue_criticality(
    abar,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    dt=0.0,
    *,
    split: CouplingSplit | None = None,
    delay_steps=0,
    velocity="state",
    beta_r=None,
    wbar_min=0.3,
    wbar_max=3.0,
    boundary: TongueBoundary | None = None,
    bautin_tol=1e-6,
    bautin_over="rows",
) -> CriticalityResult:
    """First Lyapunov coefficient along both edges of the tongue.

    Parameters
    ----------
    abar : array_like, shape (m,)
        Rows of the tongue.
    beta, f_r : float
        [1/s], [Hz].
    dt : float
        0: continuous model, eqs. (3)/(4); > 0: the sampled loop map.
    split : CouplingSplit, optional
        Default a_v = a_r = abar.
    delay_steps, velocity, beta_r
        As in `stability.sampled.sampled_boundaries`.
    wbar_min, wbar_max : float
        Range of the edges.
    boundary : TongueBoundary, optional
        Edges already computed for these rows (the same dt).
    bautin_tol : float
        Tolerance in abar of the Bautin points.
    bautin_over : {"rows", "tongue"}
        Search the Bautin points only between the rows asked (the default), or
        over the tongue's own range (`tongue_bautin`: from its tip to
        `ABAR_MAX`, whatever rows were asked; what `stability.compute_tongue`
        and ``tongue --criticality`` report, as they report the tip).

    Returns
    -------
    CriticalityResult
    """
    split = split or CouplingSplit()
    a = np.atleast_1d(np.asarray(abar, dtype=float))
    dt = check_nonnegative("dt", dt)
    model = ModelParameters.from_rates(beta, f_r, dt, delay_steps, velocity, beta_r)
    if boundary is None:
        boundary = _edges(a, model, wbar_min, wbar_max)
    av, ar = split.couplings(a)
    low = _coefficients(boundary.wbar_low, av, ar, model)
    high = _coefficients(boundary.wbar_high, av, ar, model)
    if bautin_over not in ("tongue", "rows"):
        raise ValueError(f"bautin_over: expected 'tongue' or 'rows', found {bautin_over!r}")
    if bautin_over == "tongue":
        bautin = tongue_bautin(
            beta,
            f_r,
            dt,
            split=split,
            delay_steps=delay_steps,
            velocity=velocity,
            beta_r=beta_r,
            tol=bautin_tol,
        )
        return CriticalityResult(boundary, split, av, ar, low, high, bautin)
    bautin = []
    for edge, coef in (("low", low), ("high", high)):
        l1 = coef.l1
        for i in range(a.size - 1):
            if np.isfinite(l1[i]) and np.isfinite(l1[i + 1]) and l1[i] * l1[i + 1] < 0:
                bautin.append(
                    _refine_bautin(
                        edge, a[i], a[i + 1], l1[i], split, model, wbar_min, wbar_max, bautin_tol
                    )
                )
    return CriticalityResult(boundary, split, av, ar, low, high, bautin)


def _l1_at(edge, abar, split, model: ModelParameters, wbar_min, wbar_max):
    b = _edges(np.array([abar]), model, wbar_min, wbar_max)
    wb = b.wbar_low if edge == "low" else b.wbar_high
    av, ar = split.couplings(np.array([abar]))
    c = _coefficients(wb, av, ar, model)
    return float(c.l1[0]), float(wb[0])


def _refine_bautin(edge, a0, a1, l0, split, model, wmin, wmax, tol):
    s0 = math.copysign(1.0, l0)
    w = math.nan
    for _ in range(60):
        if a1 - a0 <= tol:
            break
        mid = 0.5 * (a0 + a1)
        lm, w = _l1_at(edge, mid, split, model, wmin, wmax)
        if not math.isfinite(lm):
            break
        if math.copysign(1.0, lm) == s0:
            a0 = mid
        else:
            a1 = mid
    abar = 0.5 * (a0 + a1)
    _, w = _l1_at(edge, abar, split, model, wmin, wmax)
    return BautinPoint(edge, abar, w)


#: Top of the tongue's own range in abar: a_v a_r = abar^2 < 1 keeps the mass
#: matrix of eqs. (3), (4) invertible (its determinant is 1 - a_v a_r cos theta cos phi).
ABAR_MAX = 0.999

#: wbar range of the sampled tongue's own edges: the range its tip is searched over
#: (`stability.sampled.sampled_tip`).
SAMPLED_WBAR_RANGE = (0.3, 3.0)


def _bautin_key(beta, f_r, dt, split, delay_steps, velocity, beta_r, tol, n_scan) -> str:
    import hashlib
    import json
    from pathlib import Path

    here = Path(__file__).resolve()
    h = hashlib.sha256()
    for name in (
        "onset.py",
        "criticality.py",
        "sampled_hopf.py",
        "sampled.py",
        "sampled_many.py",
        "step.py",
        "tongue.py",
        "_cubic_forms.py",
    ):
        h.update(here.with_name(name).read_bytes())
    h.update(
        json.dumps(
            [beta, f_r, dt, split.to_dict(), delay_steps, velocity, beta_r, tol, n_scan]
        ).encode()
    )
    return h.hexdigest()[:32]


def _bautin_cache(key):
    """Cached Bautin points of `tongue_bautin` (JSON in the user's cache folder), or None."""
    import json

    from ._derived_cache import cache_dir

    try:
        d = json.loads((cache_dir() / f"bautin-{key}.json").read_text())
        return [BautinPoint(str(b["edge"]), float(b["abar"]), float(b["wbar"])) for b in d]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _bautin_store(key, points) -> None:
    import json
    import os

    from ._derived_cache import cache_dir

    try:
        folder = cache_dir()
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f"bautin-{key}.json.{os.getpid()}.tmp"
        tmp.write_text(json.dumps([b.to_dict() for b in points]))
        os.replace(tmp, folder / f"bautin-{key}.json")
    except OSError:
        pass  # no writable cache folder: computed each time


def tongue_bautin(
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    dt=0.0,
    *,
    split: CouplingSplit | None = None,
    delay_steps=0,
    velocity="state",
    beta_r=None,
    tol=1e-6,
    n_scan=None,
    cache=True,
) -> list:
    """Bautin points of the tongue over its own range, whatever rows are asked.

    Along each edge, from the tongue's tip (the closed-form tip of the
    continuous tongue, `stability.tongue.tongue_tip`; the sampled tip of
    `stability.sampled.sampled_tip` when dt > 0) to abar = `ABAR_MAX`, l1 is
    scanned on ``n_scan`` rows and every sign change refined in abar to
    ``tol`` (bisection for the continuous model; Brent's method on l1 along
    the sampled edge, each edge point by `stability.sampled_edges_many`).
    The sampled edges are those in the range the sampled tip is searched
    over (`SAMPLED_WBAR_RANGE`), the continuous ones anywhere. The result
    is cached in the user's cache folder (keyed by the parameters and the
    code of the theory), so that a repeated request costs a file read.

    Parameters
    ----------
    beta, f_r, dt, split, delay_steps, velocity, beta_r
        As in `tongue_criticality`.
    tol : float
        Tolerance in abar.
    n_scan : int, optional
        Rows of the scan (default 200 continuous, 60 sampled).
    cache : bool
        Read and write the cache.

    Returns
    -------
    list of BautinPoint
        Sorted by edge ("low" first) and abar.
    """
    split = split or CouplingSplit()
    dt = check_nonnegative("dt", dt)
    n_scan = int(n_scan or (60 if dt > 0 else 200))
    key = _bautin_key(beta, f_r, dt, split, delay_steps, velocity, beta_r, tol, n_scan)
    if cache:
        hit = _bautin_cache(key)
        if hit is not None:
            return hit
    model = ModelParameters.from_rates(beta, f_r, dt, delay_steps, velocity, beta_r)
    out = []
    if dt == 0:
        from .tongue import tongue_tip

        tip = tongue_tip(beta, f_r, beta_r=beta_r).abar
        rows = np.linspace(tip * (1 + 1e-6) + 1e-9, ABAR_MAX, n_scan)
        res = tongue_criticality(
            rows,
            beta,
            f_r,
            0.0,
            split=split,
            beta_r=beta_r,
            wbar_min=1e-6,
            wbar_max=1e6,
            bautin_tol=tol,
            bautin_over="rows",
        )
        out = list(res.bautin)
    else:
        from scipy.optimize import brentq

        from .sampled import sampled_boundaries, sampled_tip
        from .sampled_many import sampled_edges_many

        wmin, wmax = SAMPLED_WBAR_RANGE
        tip = sampled_tip(beta, f_r, dt, delay_steps=delay_steps, velocity=velocity, beta_r=beta_r)
        if math.isfinite(tip.abar) and tip.abar < ABAR_MAX:
            rows = np.linspace(tip.abar * (1 + 1e-6) + 1e-9, ABAR_MAX, n_scan)
            ref = sampled_boundaries(
                rows[:: max(1, n_scan // 12)],
                beta,
                f_r,
                dt,
                delay_steps=delay_steps,
                velocity=velocity,
                beta_r=beta_r,
                wbar_min=wmin,
                wbar_max=wmax,
            )

            def edges(a):
                e = sampled_edges_many(
                    a,
                    [beta],
                    [f_r],
                    dt,
                    delay_steps=delay_steps,
                    velocity=velocity,
                    beta_r=None if beta_r is None else [beta_r],
                    reference=ref,
                    wbar_min=wmin,
                    wbar_max=wmax,
                )
                return e.wbar_low[0], e.wbar_high[0]

            def l1_of(edge, a):
                lo, hi = edges(np.array([a]))
                wb = lo if edge == "low" else hi
                av, ar = split.couplings(np.array([a]))
                return float(_coefficients(wb, av, ar, model).l1[0]), float(wb[0])

            lo, hi = edges(rows)
            av, ar = split.couplings(rows)
            for edge, wb in (("low", lo), ("high", hi)):
                l1 = _coefficients(wb, av, ar, model).l1
                for i in range(rows.size - 1):
                    if not (np.isfinite(l1[i]) and np.isfinite(l1[i + 1])):
                        continue
                    if l1[i] * l1[i + 1] >= 0:
                        continue

                    def f(a, edge=edge):
                        v = l1_of(edge, a)[0]
                        return v if math.isfinite(v) else 0.0

                    a0 = brentq(f, rows[i], rows[i + 1], xtol=tol)
                    out.append(BautinPoint(edge, float(a0), l1_of(edge, a0)[1]))
    out.sort(key=lambda b: (b.edge != "low", b.abar))
    if cache:
        _bautin_store(key, out)
    return out


def bautin_points(
    ratios,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    *,
    abar_max=0.999,
    n_rows=200,
    beta_r=None,
) -> dict:
    """Bautin points of the continuous tongue against the split ratio a_r / a_v.

    Parameters
    ----------
    ratios : array_like
        Split ratios a_r / a_v (> 0), each held fixed along the edges.
    beta, f_r, beta_r
        As in `tongue_criticality`.
    abar_max : float
        Rows are searched from the tip to this abar.
    n_rows : int
        Rows of the scan before refinement.

    Returns
    -------
    dict
        ratio -> list of BautinPoint.
    """
    from .tongue import tongue_tip

    tip = tongue_tip(beta, f_r, beta_r=beta_r)
    rows = np.linspace(tip.abar * (1 + 1e-6) + 1e-9, abar_max, int(n_rows))
    out = {}
    for r in np.atleast_1d(np.asarray(ratios, dtype=float)):
        res = tongue_criticality(
            rows,
            beta,
            f_r,
            0.0,
            split=CouplingSplit(ratio=float(r)),
            beta_r=beta_r,
            wbar_min=1e-6,
            wbar_max=1e6,
            bautin_over="rows",
        )
        out[float(r)] = res.bautin
    return out
