"""The continuous-time Arnold tongue, evaluated from the symbolic closed form.

The expressions come from `stability.symbolic.derive` through
`sympy.lambdify`; nothing here re-types a formula. The generated code is
cached (`stability._derived_cache`), so that evaluating the tongue needs
neither sympy nor python-control to be imported. Cross-checks against the
roots of the quartic and against python-control live here too, so that users
can run them.

Region I ("unstable"): the rest state theta = phi = 0 is linearly unstable
and the pendula are expected to lock (mixed reality). Region II ("stable"):
the rest state is asymptotically stable (dual reality).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ._derived_cache import derived_functions
from .paper import PAPER, check_nonnegative, check_positive

__all__ = [
    "EDGE_REASONS",
    "TongueTip",
    "Classification",
    "TongueBoundary",
    "critical_abar",
    "classify",
    "critical_wbar",
    "closed_form_edges",
    "edge_reason",
    "tongue_tip",
    "boundary_frequency",
    "quartic_coefficients",
    "quartic_roots",
    "loop_transfer_function",
    "gain_margin_abar",
]

#: why a row has no edge pair; "undetermined" only for a grid of runs (`rig.grid_boundary`)
EDGE_REASONS = ("below_tip", "unbounded", "beyond_range", "undetermined")


@functools.lru_cache(maxsize=1)
def _compiled():
    return derived_functions("tongue", [__file__], _expressions)


def _expressions() -> dict:
    """{name: (argument symbols, expression)} of the closed forms (imports sympy)."""
    from .symbolic import SYMBOLS as S
    from .symbolic import derive

    args_w = (S["wbar"], S["beta_v"], S["beta_r"], S["omega_0"])
    args_a = (S["abar"], S["beta_v"], S["beta_r"], S["omega_0"])
    args_all = (S["wbar"], S["abar"], S["beta_v"], S["beta_r"], S["omega_0"])
    d = derive()
    q2, q1, q0 = d.wbar_c2_quadratic
    return {
        "abar_c2": (args_w, d.abar_c2),
        "q": (args_a, [q2, q1, q0]),
        "tip_abar2": (args_a[1:], d.tip_abar2),
        "omega_b": (args_w, d.boundary_omega),
        "coeffs": (args_all, list(d.coefficients)),
    }


def _betas(beta, beta_r):
    bv = check_nonnegative("beta", beta)
    br = bv if beta_r is None else check_nonnegative("beta_r", beta_r)
    return bv, br


def critical_abar(wbar, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None):
    """Critical coupling abar_c(wbar) of the continuous linear theory.

    Implements the closed form of `Derivation.abar_c2`,

    .. math:: \\bar a_c^2 = \\frac{\\beta_r\\beta_v\\,[4(\\beta_r+\\beta_v)
              (\\beta_r\\bar\\omega^2+\\beta_v) + \\omega_0^2(1-\\bar\\omega^2)^2]}
              {\\omega_0^2(\\beta_r\\bar\\omega^2+\\beta_v)^2},

    which for beta_v = beta_r = beta is
    ((1 - wbar^2)^2 + 8 (beta/omega_0)^2 (1 + wbar^2)) / (1 + wbar^2)^2.

    Parameters
    ----------
    wbar : array_like
        Frequency ratio(s), > 0.
    beta : float
        Damping of the virtual pendulum (and of the real one unless
        ``beta_r`` is given) [1/s].
    f_r : float
        Natural frequency of the real pendulum [Hz].
    beta_r : float, optional
        Damping of the real pendulum [1/s].

    Returns
    -------
    ndarray
        abar_c, same shape as ``wbar``; the rest state is unstable for
        abar > abar_c.
    """
    bv, br = _betas(beta, beta_r)
    w0 = 2.0 * math.pi * check_positive("fr", f_r)
    w = np.asarray(wbar, dtype=float)
    return np.sqrt(_compiled()["abar_c2"](w, bv, br, w0) * np.ones_like(w))


@dataclass(frozen=True)
class Classification:
    """Linear stability of the rest state over points (wbar, abar).

    Attributes
    ----------
    wbar, abar : ndarray
        The points, broadcast to a common shape.
    margin : ndarray
        abar^2 - abar_c(wbar)^2 (> 0 in Region I).
    unstable : ndarray of bool
        Region I: rest state linearly unstable, locking expected.
    """

    wbar: np.ndarray
    abar: np.ndarray
    margin: np.ndarray
    unstable: np.ndarray

    @property
    def region(self) -> np.ndarray:
        """'I' (unstable rest state) or 'II' (stable), per point."""
        return np.where(self.unstable, "I", "II")


def classify(wbar, abar, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None):
    """Classify points as Region I (unstable) or Region II (stable).

    Vectorised: ``wbar`` of shape (1, n) and ``abar`` of shape (m, 1) give
    an (m, n) grid at the cost of n evaluations of the closed form.

    Parameters
    ----------
    wbar, abar : array_like
        Broadcastable arrays of frequency ratios (> 0) and couplings (>= 0).
    beta, f_r, beta_r
        As in `critical_abar`.

    Returns
    -------
    Classification
    """
    w = np.asarray(wbar, dtype=float)
    a = np.asarray(abar, dtype=float)
    if np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise ValueError("wbar: expected finite numbers > 0")
    if np.any(a < 0) or not np.all(np.isfinite(a)):
        raise ValueError("abar: expected finite numbers >= 0")
    ac = critical_abar(w, beta, f_r, beta_r=beta_r)
    margin = a * a - ac * ac
    w_b, a_b = np.broadcast_arrays(w, a)
    return Classification(w_b, a_b, margin, margin > 0)


@dataclass(frozen=True)
class TongueTip:
    """The tip of the tongue: the smallest abar at which locking is possible.

    Attributes
    ----------
    wbar : float
        Frequency ratio at the tip.
    abar : float
        Coupling at the tip; for equal damping 2 b sqrt(1 - b^2), b = beta / omega_0.
    """

    wbar: float
    abar: float


def tongue_tip(beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None) -> TongueTip:
    """The tip of the continuous tongue, from the zero of the discriminant.

    abar_tip^2 = 4 beta_r beta_v (omega_0^2 - beta_r^2) / omega_0^4 and
    wbar_tip^2 = -q1 / (2 q2) there (`Derivation.tip_abar2`). For equal
    damping wbar_tip = sqrt((1 + 2 b^2) / (1 - 2 b^2)).

    Returns
    -------
    TongueTip
    """
    bv, br = _betas(beta, beta_r)
    w0 = 2.0 * math.pi * check_positive("fr", f_r)
    f = _compiled()
    a2 = float(f["tip_abar2"](bv, br, w0))
    if bv == 0.0 or br == 0.0:
        a2 = 0.0
    q2, q1, _ = (float(v) for v in f["q"](math.sqrt(max(a2, 0.0)), bv, br, w0))
    if q2 == 0.0:  # undamped limit: the tip is at wbar = 1
        return TongueTip(1.0, math.sqrt(max(a2, 0.0)))
    return TongueTip(math.sqrt(-q1 / (2.0 * q2)), math.sqrt(max(a2, 0.0)))


@dataclass(frozen=True)
class TongueBoundary:
    """Edges of the tongue, one row per abar.

    Attributes
    ----------
    abar : ndarray, shape (m,)
    wbar_low, wbar_high : ndarray, shape (m,)
        Critical frequency ratios; NaN where there is no edge.
    edge : list of (str or None), length m
        None when both edges exist in range, else the reason: "below_tip"
        (abar under the tip: no instability), "unbounded" (the unstable
        region extends to arbitrarily large wbar: abar^2 >= beta_v / beta_r),
        "beyond_range" (an edge lies outside [wbar_min, wbar_max]); for
        edges read off a grid of runs also "undetermined" (no run of the row
        locked, but some ended undetermined, so the runs do not say whether
        the row is below the tip).
    dt : float
        Loop period [s] the edges belong to (0: continuous theory).
    delay_steps : int
    wbar_min, wbar_max : float
        The range searched.
    """

    abar: np.ndarray
    wbar_low: np.ndarray
    wbar_high: np.ndarray
    edge: list
    dt: float = 0.0
    delay_steps: int = 0
    wbar_min: float = 0.3
    wbar_max: float = 3.0

    @classmethod
    def from_rows(
        cls, rows, *, dt: float = 0.0, delay_steps: int = 0, wbar_min=0.3, wbar_max=3.0
    ) -> TongueBoundary:
        """The boundary of JSON rows ({"abar", "wbar_low", "wbar_high", "edge"}, null: NaN).

        The inverse of `rows`: ``TongueBoundary.from_rows(b.rows())`` holds b's
        edges, so that what a command prints and what it draws are one object.
        """
        rows = list(rows)

        def col(k):
            return np.array([math.nan if r[k] is None else float(r[k]) for r in rows], float)

        return cls(
            col("abar"),
            col("wbar_low"),
            col("wbar_high"),
            [r.get("edge") for r in rows],
            float(dt),
            int(delay_steps),
            wbar_min,
            wbar_max,
        )

    def index(self, abar: float, rtol: float = 1e-9) -> int | None:
        """The row of ``abar`` (to ``rtol``, absolute below 1e-12), None if there is none.

        The one way rows of two boundaries are matched by abar (never by rounding
        floats to a key).
        """
        a = np.asarray(self.abar, float)
        hit = np.nonzero(np.isclose(a, float(abar), rtol=rtol, atol=1e-12))[0]
        return int(hit[0]) if hit.size else None

    def rows(self) -> list[dict]:
        """One dict per abar, with None (JSON null) for missing edges."""
        out = []
        for i, a in enumerate(self.abar):
            lo, hi = self.wbar_low[i], self.wbar_high[i]
            out.append(
                {
                    "abar": float(a),
                    "wbar_low": None if not np.isfinite(lo) else float(lo),
                    "wbar_high": None if not np.isfinite(hi) else float(hi),
                    "edge": self.edge[i],
                }
            )
        return out


def edge_reason(lo, hi, unbounded, below, wmin, wmax):
    """One row's edges and its reason: the rule every tongue (continuous, sampled) applies.

    Parameters
    ----------
    lo, hi : float
        The lower and upper critical wbar found (hi may be inf).
    unbounded, below : bool
        The unstable region has no upper edge; abar is under the tip.
    wmin, wmax : float
        The range searched.

    Returns
    -------
    (float, float, str or None)
        wbar_low, wbar_high (NaN where there is none in range) and the reason
        of `EDGE_REASONS` (None when both edges are in range).
    """
    if below:
        return math.nan, math.nan, "below_tip"
    reason = None
    if unbounded:
        hi = math.nan
        reason = "unbounded"
    elif not (wmin <= hi <= wmax):
        hi = math.nan
        reason = "beyond_range"
    if not (wmin <= lo <= wmax):
        lo = math.nan
        reason = reason or "beyond_range"
    return lo, hi, reason


def closed_form_edges(a, bv, br, w0):
    """Vectorised roots of Delta_3(u) = 0 (the continuous tongue); all arguments broadcast.

    Parameters
    ----------
    a : array_like
        abar.
    bv, br : array_like
        Damping rates of the virtual and the real pendulum [1/s].
    w0 : array_like
        omega_0 = 2 pi f_r [rad/s].

    Returns
    -------
    (ndarray, ndarray, ndarray, ndarray)
        wbar_low, wbar_high, below_tip, unbounded; wbar_high is inf where
        unbounded, NaN where below the tip.
    """
    f = _compiled()
    a, bv, br, w0 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (a, bv, br, w0)))
    q2, q1, q0 = (np.asarray(v, dtype=float) * np.ones(a.shape) for v in f["q"](a, bv, br, w0))
    tip2 = np.where((bv == 0) | (br == 0), 0.0, f["tip_abar2"](bv, br, w0) * np.ones(a.shape))
    disc = q1 * q1 - 4.0 * q2 * q0
    below = (a * a < tip2) | (disc < 0)
    unbounded = (q2 <= 0.0) & ~below
    sq = np.sqrt(np.maximum(disc, 0.0))
    # Numerically stable roots of q2 u^2 + q1 u + q0.
    qq = -0.5 * (q1 + np.copysign(sq, q1))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(q2 != 0.0, qq / q2, np.inf)
        r2 = np.where(qq != 0.0, q0 / qq, np.inf)
    ulo = np.minimum(r1, r2)
    uhi = np.maximum(r1, r2)
    # Unbounded: one positive root, the lower edge.
    pos = np.where((r1 > 0) & np.isfinite(r1), r1, np.inf)
    pos = np.minimum(pos, np.where((r2 > 0) & np.isfinite(r2), r2, np.inf))
    ulo = np.where(unbounded, np.where(np.isfinite(pos), pos, 0.0), ulo)
    lo = np.sqrt(np.maximum(ulo, 0.0))
    hi = np.where(unbounded, np.inf, np.sqrt(np.maximum(uhi, 0.0)))
    lo = np.where(below, np.nan, lo)
    hi = np.where(below, np.nan, hi)
    return lo, hi, below, unbounded


def critical_wbar(
    abar,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    *,
    beta_r=None,
    wbar_min=0.3,
    wbar_max=3.0,
) -> TongueBoundary:
    """The two critical frequency ratios wbar_c(abar) (the paper's "two values").

    Delta_3 = q2 u^2 + q1 u + q0 with u = wbar^2 (`Derivation.wbar_c2_quadratic`);
    its roots u_low < u_high bound Region I. For equal damping

    .. math:: \\bar\\omega_c^2 = \\frac{1 - 4b^2 + \\bar a^2 \\mp
              2\\sqrt{\\bar a^2 - 4b^2(1-b^2)}}{1 - \\bar a^2},\\quad b = \\beta/\\omega_0.

    Parameters
    ----------
    abar : array_like, shape (m,)
        Couplings, >= 0.
    beta, f_r, beta_r
        As in `critical_abar`.
    wbar_min, wbar_max : float
        Edges outside this range are reported as "beyond_range".

    Returns
    -------
    TongueBoundary
    """
    bv, br = _betas(beta, beta_r)
    w0 = 2.0 * math.pi * check_positive("fr", f_r)
    a = np.atleast_1d(np.asarray(abar, dtype=float))
    if np.any(a < 0) or not np.all(np.isfinite(a)):
        raise ValueError("abar: expected finite numbers >= 0")
    lo, hi, below, unbounded = closed_form_edges(a, bv, br, w0)
    lows = np.full(a.shape, np.nan)
    highs = np.full(a.shape, np.nan)
    reasons = []
    for i in range(a.size):
        lows[i], highs[i], r = edge_reason(lo[i], hi[i], unbounded[i], below[i], wbar_min, wbar_max)
        reasons.append(r)
    return TongueBoundary(a, lows, highs, reasons, 0.0, 0, float(wbar_min), float(wbar_max))


def boundary_frequency(wbar, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None):
    """Angular frequency of the oscillation born on the boundary [rad/s].

    sqrt(a1 / a3) = omega_0 sqrt((beta_r wbar^2 + beta_v) / (beta_r + beta_v));
    for equal damping omega_0 sqrt((1 + wbar^2) / 2), independent of beta.
    """
    bv, br = _betas(beta, beta_r)
    w0 = 2.0 * math.pi * check_positive("fr", f_r)
    w = np.asarray(wbar, dtype=float)
    return _compiled()["omega_b"](w, bv, br, w0) * np.ones_like(w)


def quartic_coefficients(wbar, abar, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None):
    """Coefficients (a4, a3, a2, a1, a0) of the characteristic polynomial.

    Returns
    -------
    ndarray, shape (5,)
        Highest power of s first [units s^0 ... s^-4].
    """
    bv, br = _betas(beta, beta_r)
    w0 = 2.0 * math.pi * check_positive("fr", f_r)
    c = _compiled()["coeffs"](float(wbar), float(abar), bv, br, w0)
    return np.array([float(x) for x in c])


def quartic_roots(wbar, abar, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None):
    """The four roots of the characteristic polynomial [1/s] (numpy.roots)."""
    return np.roots(quartic_coefficients(wbar, abar, beta, f_r, beta_r=beta_r))


def loop_transfer_function(wbar, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None):
    """The coupling loop as a python-control transfer function.

    With Theta = a_r s^2 Phi / P_r(s) and Phi = -a_v s^2 Theta / P_v(s), the
    loop closes through a negative feedback of gain abar^2 around

    .. math:: L(s) = \\frac{s^4}{(s^2 + 2\\beta_r s + \\omega_0^2)
              (s^2 + 2\\beta_v s + \\bar\\omega^2\\omega_0^2)},

    whose closed-loop characteristic polynomial P_r P_v + abar^2 s^4 is the
    quartic of `stability.symbolic`.

    Returns
    -------
    control.TransferFunction
    """
    bv, br = _betas(beta, beta_r)
    w0 = 2.0 * math.pi * check_positive("fr", f_r)
    pr = [1.0, 2.0 * br, w0 * w0]
    pv = [1.0, 2.0 * bv, (float(wbar) * w0) ** 2]
    import control

    return control.tf([1.0, 0.0, 0.0, 0.0, 0.0], np.polymul(pr, pv))


def gain_margin_abar(wbar, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None) -> float:
    """sqrt of python-control's gain margin of `loop_transfer_function`.

    The gain margin of L(s) is the loop gain abar^2 at which the closed loop
    becomes unstable; it equals abar_c^2 of the closed form (tested).

    Returns
    -------
    float
        sqrt(gm); inf where python-control finds no phase crossover.
    """
    import control

    gm, _pm, _sm, _wpc, _wgc, _wms = control.stability_margins(
        loop_transfer_function(wbar, beta, f_r, beta_r=beta_r)
    )
    return math.sqrt(gm) if np.isfinite(gm) else math.inf
