"""System identification from the tongue: f_r, beta, a_r and the latency from where runs lock.

The experimenter sets omega_v = wbar 2 pi f_nom with the nominal f_r they
believe in, the virtual damping beta_nom and a nominal lever a_r; the real
pendulum's true f_r, beta, a_r (a multiple ``s`` of the nominal) and the
actuator latency in whole samples are unknown. On the true axes a run at the
nominal (wbar, abar) sits at

    wbar_true = wbar f_nom / f_r,        abar_true = abar sqrt(s),

(omega_v is fixed by the experimenter, omega_r is the pendulum's; abar^2 =
a_v a_r and only a_r is the lever's), and the sampled-data edges of the
rig's own step (`stability.sampled_edges_many`, rho(M) = 1 of the loop
Jacobian) at (beta_v = beta_nom, beta_r = beta, f_r, delay) say whether it is
inside the tongue (the rest state unstable: a mixed or runaway run) or
outside (a dual run).

Likelihood (a probit link with a lapse rate eps, the edge width w estimated
with the rest)::

    p_in = eps + (1 - 2 eps) Phi(d / w),
    d = min(wbar_true - wbar_low, wbar_high - wbar_true)   (> 0 inside),

mixed and runaway runs contribute ln p_lab, dual runs ln(1 - p_lab), with
p_lab the same link at d + delta (the labels' boundary lies delta outside the
edge: just outside it a run decays so slowly that it ends "mixed"); an
undetermined run (its growth rate g significantly nonzero at the end) is
never used as a state: with q = Phi(g / se_g), the probability that its
growth rate is positive, it contributes ln(q p_in + (1 - q)(1 - p_in)). Rows
with no tongue at abar_true (below the tip) have p_in = eps.

The estimate maximises the likelihood over u = (f_r / f_nom - 1, ln(beta /
beta_nom), ln s, ln w) for each delay 0..delay_max (a grid over f_r and beta
for the start, then Nelder-Mead), the delay chosen by likelihood; its
covariance is the Laplace approximation, the inverse of the numerical Hessian
of the negative log likelihood in u (a central-difference stencil evaluated
as one batch of parameter sets), carried to the physical parameters by the
Jacobian of the transformation.

Reference: V. Gintautas and A. W. Hubler, Phys. Rev. E 75, 057201 (2007),
eqs. (1)-(3) and the closing remark on identification from the tongue.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtr

from stability import sampled_boundaries, sampled_edges_many
from stability.sampled_many import spectral_radius_many
from stability.states import INSIDE_STATES, STATES

from ._newton import _newton

__all__ = [
    "SATURATED_RAD",
    "STATES",
    "TongueData",
    "TongueFit",
    "fit_tongue",
    "tongue_log_likelihood",
]

#: parameter names of the internal vector u
_NAMES = ("f_r_rel", "ln_beta_rel", "ln_a_r_scale", "ln_edge_width")

#: smallest and largest edge width in wbar (the clamp of ln w)
_W_MIN, _W_MAX = 1e-4, 0.5


@dataclass(frozen=True)
class TongueData:
    """Observed coupled runs on the experimenter's nominal axes.

    Parameters
    ----------
    wbar, abar : array_like, shape (n,)
        Nominal frequency ratio (omega_v / (2 pi f_r_nominal)) and coupling
        sqrt(a_v a_r_nominal) of each run.
    state : array_like of str, shape (n,)
        Final state of each run, one of `STATES`.
    growth_per_s, growth_se_per_s : array_like, shape (n,), optional
        Envelope growth rate and its standard error [1/s] (NaN where
        undefined); needed for undetermined runs, which are left out without
        them.
    beta_nominal, f_r_nominal : float
        The parameters the experimenter gave the virtual pendulum [1/s], [Hz].
    dt_s : float
        Loop period [s].
    a_v, a_r : float or None
        The nominal lever (reported back; None when a_v = a_r = abar).
    X_rad : array_like, shape (n,), optional
        The paper's X of each run [rad] (NaN where undefined): with
        ``evidence="growth"`` a mixed run of X >= `SATURATED_RAD` counts as
        inside by its label (a locked oscillation grown to its limit cycle).
    """

    wbar: np.ndarray
    abar: np.ndarray
    state: np.ndarray
    growth_per_s: np.ndarray | None = None
    growth_se_per_s: np.ndarray | None = None
    beta_nominal: float = 0.45
    f_r_nominal: float = 1.57
    dt_s: float = 0.035
    a_v: float | None = None
    a_r: float | None = None
    X_rad: np.ndarray | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        w = np.atleast_1d(np.asarray(self.wbar, float))
        a = np.atleast_1d(np.asarray(self.abar, float))
        s = np.atleast_1d(np.asarray(self.state, dtype=object)).astype(str)
        n = w.size
        if a.shape != w.shape or s.shape != w.shape:
            raise ValueError(
                f"runs: expected wbar, abar and state of one length, found "
                f"{w.size}, {a.size} and {s.size}"
            )
        if n == 0:
            raise ValueError("runs: expected at least one coupled run, found none")
        if not (np.all(np.isfinite(w)) and np.all(w > 0)):
            raise ValueError("wbar: expected finite numbers > 0 in every run")
        if not (np.all(np.isfinite(a)) and np.all(a >= 0)):
            raise ValueError("abar: expected finite numbers >= 0 in every run")
        bad = sorted(set(s) - set(STATES))
        if bad:
            raise ValueError(f"state: expected one of {', '.join(STATES)}, found {bad[0]!r}")
        nan = np.full(n, np.nan)
        g = nan if self.growth_per_s is None else np.asarray(self.growth_per_s, float)
        se = nan if self.growth_se_per_s is None else np.asarray(self.growth_se_per_s, float)
        x = nan if self.X_rad is None else np.asarray(self.X_rad, float)
        if g.shape != w.shape or se.shape != w.shape or x.shape != w.shape:
            raise ValueError("growth_per_s, growth_se_per_s, X_rad: expected one value per run")
        set_(self, "X_rad", x)
        for name in ("beta_nominal", "f_r_nominal", "dt_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a number > 0, found {v!r}")
        for k, v in (("wbar", w), ("abar", a), ("state", s), ("growth_per_s", g)):
            set_(self, k, v)
        set_(self, "growth_se_per_s", se)

    def usable(self) -> np.ndarray:
        """Mask of the runs that enter the likelihood (undetermined ones need g and its SE > 0)."""
        und = self.state == "undetermined"
        ok_g = np.isfinite(self.growth_per_s) & np.isfinite(self.growth_se_per_s)
        ok_g &= self.growth_se_per_s > 0
        return ~und | ok_g


@dataclass(frozen=True)
class TongueFit:
    """The maximum-likelihood identification from the tongue.

    Attributes
    ----------
    f_r, f_r_sigma : float
        Natural frequency of the real pendulum and its standard uncertainty [Hz].
    beta, beta_sigma : float
        Its linear damping rate [1/s].
    a_r_scale, a_r_scale_sigma : float
        True a_r over the nominal a_r (fixed at 1 with sigma 0 when not fitted).
    delay_steps : int
        Actuator latency [loop steps], chosen by likelihood.
    edge_width, edge_width_sigma : float
        Width of the probit link in wbar (nominal axis scale); the sigma is
        NaN (null) when the width sits on its floor.
    edge_width_min : float
        The floor of the width (see `fit_tongue`).
    label_offset, label_offset_sigma : float
        How far outside the edge the mixed/dual labels switch [nominal wbar].
    log_likelihood : float
        ln L at the estimate (with the chosen delay).
    log_likelihood_by_delay : dict
        ln L maximised at each delay tried, {delay: value}.
    covariance : ndarray, shape (5, 5)
        Covariance of (f_r [Hz], beta [1/s], a_r_scale, edge_width,
        label_offset); rows of fixed quantities are 0.
    runs_used, runs_excluded : int
        Runs in the likelihood; undetermined runs without a growth rate and SE.
    beta_nominal, f_r_nominal, dt_s : float
    a_v, a_r : float or None
    converged : bool
        The optimiser converged and the Hessian was positive definite.
    evidence : str
        What mixed runs counted for ("labels" or "growth", see `fit_tongue`).
    u_by_delay : dict
        The optimum in the internal coordinates u at each delay tried,
        {delay: ndarray (5,)}: warm starts for the next fit (``start`` of
        `fit_tongue`).
    """

    f_r: float
    f_r_sigma: float
    beta: float
    beta_sigma: float
    a_r_scale: float
    a_r_scale_sigma: float
    delay_steps: int
    edge_width: float
    edge_width_sigma: float
    log_likelihood: float
    log_likelihood_by_delay: dict
    covariance: np.ndarray = field(repr=False)
    runs_used: int = 0
    runs_excluded: int = 0
    beta_nominal: float = 0.45
    f_r_nominal: float = 1.57
    dt_s: float = 0.035
    a_v: float | None = None
    a_r: float | None = None
    edge_width_min: float = 0.0
    label_offset: float = 0.0
    label_offset_sigma: float = 0.0
    converged: bool = True
    evidence: str = "labels"
    u_by_delay: dict = field(default_factory=dict, repr=False, compare=False)

    def to_dict(self) -> dict:
        """The JSON fields of ``interreality identify`` (no NaN: undefined values are None)."""

        def num(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "beta_nominal": self.beta_nominal,
            "f_r_nominal": self.f_r_nominal,
            "dt": self.dt_s,
            "a_v": self.a_v,
            "a_r": self.a_r,
            "f_r": num(self.f_r),
            "f_r_sigma": num(self.f_r_sigma),
            "beta": num(self.beta),
            "beta_sigma": num(self.beta_sigma),
            "a_r_scale": num(self.a_r_scale),
            "a_r_scale_sigma": num(self.a_r_scale_sigma),
            "delay_steps": int(self.delay_steps),
            "edge_width": num(self.edge_width),
            "edge_width_sigma": num(self.edge_width_sigma),
            "edge_width_min": num(self.edge_width_min),
            "label_offset": num(self.label_offset),
            "label_offset_sigma": num(self.label_offset_sigma),
            "runs_used": int(self.runs_used),
            "runs_excluded": int(self.runs_excluded),
            "log_likelihood": num(self.log_likelihood),
            "log_likelihood_by_delay": {
                str(k): num(v) for k, v in sorted(self.log_likelihood_by_delay.items())
            },
            "covariance": [[num(x) for x in row] for row in np.asarray(self.covariance)],
            "covariance_order": ["f_r", "beta", "a_r_scale", "edge_width", "label_offset"],
            "converged": bool(self.converged),
            "evidence": self.evidence,
        }


@functools.lru_cache(maxsize=16)
def _reference_edges(lo, hi, beta, f_r, dt, delay, wbar_max):
    """Sampled edges at the nominal parameters on 12 rows from lo to hi (cached)."""
    a = np.geomspace(lo, hi, 12)
    return sampled_boundaries(a, beta, f_r, dt, delay_steps=delay, wbar_max=wbar_max)


class _Model:
    """The likelihood of one data set at one delay, for many parameter vectors u at once."""

    def __init__(
        self, data, delay: int, lapse: float, wbar_max: float, w_min: float, evidence="labels"
    ):
        keep = data.usable()
        self.d = data
        self.delay = int(delay)
        self.lapse = float(lapse)
        self.w = data.wbar[keep]
        self.rows, self.row = np.unique(data.abar[keep], return_inverse=True)
        st = data.state[keep]
        g, se = data.growth_per_s[keep], data.growth_se_per_s[keep]
        self.und = _by_growth(st, g, se, evidence, data.X_rad[keep])
        self.inside = np.isin(st, INSIDE_STATES) & ~self.und
        self.outside = st == "dual"
        # evidence "growth": the runs of und enter by their growth rate itself (a Gaussian
        # about the rest state's ln(rho) / dt), the others by their labels
        self.gauss = self.und if evidence == "growth" else np.zeros(st.size, bool)
        self.g, self.se = g, se
        self.q = np.where(
            self.und, ndtr(np.where(self.und, g / np.where(se > 0, se, 1.0), 0.0)), 0.5
        )
        self.wbar_max = float(wbar_max)
        self.w_min = float(w_min)
        self._ref = None
        self.n_sets = 0

    def _reference(self):
        # the sampled edges at the nominal parameters over the rows' range (a_r scales of
        # 1/2 to 2 included): only the starting guesses of the Newton lanes, computed once
        # for a campaign (`_reference_edges` keeps the last few)
        if self._ref is None:
            d = self.d
            lo = max(self.rows.min(), 1e-3) / 2
            hi = max(self.rows.max(), lo) * 2.0
            self._ref = _reference_edges(
                round(lo, 3),
                round(hi, 3),
                d.beta_nominal,
                d.f_r_nominal,
                d.dt_s,
                self.delay,
                self.wbar_max,
            )
        return self._ref

    def nll(self, U) -> np.ndarray:
        """Negative log likelihood of each row of U, shape (k, 4) or (k, 5)."""
        U = np.atleast_2d(np.asarray(U, float))
        p, p_lab, ok = self.prob(U)
        q = self.q[None, :]
        lik = np.where(
            self.inside, p_lab, np.where(self.outside, 1.0 - p_lab, q * p + (1 - q) * (1 - p))
        )
        out = -np.sum(np.log(lik[:, ~self.gauss]), axis=1)
        if self.gauss.any():
            out = out + self._nll_growth(U, ok)
        return np.where(ok, out, np.inf)

    def _nll_growth(self, U, ok) -> np.ndarray:
        """-ln L of the runs that enter by their growth rate, at each row of U (inf where not ok).

        g_i ~ (1 - eps) N(gth_i, se_i^2 + s0^2 + (c gth_i)^2) + eps U(-G/2, G/2), gth_i =
        ln(rho_i) / dt, rho_i of the loop Jacobian at the run's true point
        (`stability.spectral_radius_many`), s0 = `GROWTH_MODEL_SE` and c =
        `GROWTH_MODEL_REL` for what linear theory leaves out, G = 1 1/s.
        """
        d = self.d
        out = np.full(U.shape[0], np.inf)
        idx = np.nonzero(ok)[0]
        if idx.size == 0:
            return out
        u = U[idx]
        f = d.f_r_nominal * (1.0 + u[:, 0])
        br = d.beta_nominal * np.exp(u[:, 1])
        s = np.exp(u[:, 2])
        m = self.gauss
        wt = self.w[m][None, :] * (d.f_r_nominal / f)[:, None]
        at = np.broadcast_to(self.rows[self.row[m]][None, :] * np.sqrt(s)[:, None], wt.shape)
        rho = spectral_radius_many(
            wt, at, d.beta_nominal, f[:, None], d.dt_s, delay_steps=self.delay, beta_r=br[:, None]
        )
        gth = np.log(rho) / d.dt_s
        var = self.se[m] ** 2 + GROWTH_MODEL_SE**2 + (GROWTH_MODEL_REL * gth) ** 2
        dens = np.exp(-0.5 * (self.g[m] - gth) ** 2 / var) / np.sqrt(2 * math.pi * var)
        eps = self.lapse
        out[idx] = -np.sum(np.log((1 - eps) * dens + eps), axis=1)
        return out

    def prob(self, U):
        """p_in and p_lab of every run at each row of U: (p, p_lab, ok), shapes (k, n), (k,)."""
        U = np.atleast_2d(np.asarray(U, float))
        d = self.d
        k = U.shape[0]
        f = d.f_r_nominal * (1.0 + U[:, 0])
        br = d.beta_nominal * np.exp(U[:, 1])
        s = np.exp(U[:, 2])
        w = self.w_min + np.exp(np.clip(U[:, 3], -50.0, math.log(_W_MAX)))
        lo = np.full((k, self.rows.size), np.nan)
        hi = np.full((k, self.rows.size), np.nan)
        ok = (f > 0) & np.isfinite(br) & (br > 0)
        su, inv = np.unique(np.round(s, 12), return_inverse=True)
        for g, sg in enumerate(su):
            idx = np.nonzero((inv == g) & ok)[0]
            if idx.size == 0:
                continue
            e = sampled_edges_many(
                self.rows * math.sqrt(sg),
                d.beta_nominal,
                f[idx],
                d.dt_s,
                delay_steps=self.delay,
                beta_r=br[idx],
                reference=self._reference(),
                wbar_max=self.wbar_max,
            )
            lo[idx], hi[idx] = e.wbar_low, e.wbar_high
            self.n_sets += idx.size
        wt = self.w[None, :] * (d.f_r_nominal / f)[:, None]  # true wbar of each run, (k, n)
        L = lo[:, self.row]
        H = hi[:, self.row]
        dist = np.where(np.isfinite(H), np.minimum(wt - L, H - wt), wt - L)
        dist = np.where(np.isfinite(L), dist, -np.inf)  # no tongue at this abar
        # the width on the true axis: w is given in nominal wbar, scaled like wbar
        wt_ = (w * d.f_r_nominal / f)[:, None]
        shift = (U[:, 4] * d.f_r_nominal / f)[:, None] if U.shape[1] > 4 else 0.0
        eps = self.lapse
        p = eps + (1.0 - 2.0 * eps) * ndtr(dist / wt_)  # the rest state unstable
        p_lab = eps + (1.0 - 2.0 * eps) * ndtr((dist + shift) / wt_)  # labelled mixed
        return p, p_lab, ok


#: what a run's growth rate counts for (`fit_tongue`'s ``evidence``)
EVIDENCE = ("labels", "growth")


#: model error of the growth rate predicted by linear theory [1/s] (evidence "growth"): beside
#: the classifier's SE, what the linearisation leaves out (friction beyond linear, transients)
GROWTH_MODEL_SE = 2e-3
#: and its relative part: started at phi0 = 0.03 rad, runs with X of 0.05-0.1 rad measure
#: 70-95 % of ln(rho) / dt (their growth slows as they approach their limit cycle), runs of
#: smaller X 90-110 % (sim backend, abar 0.25 and 0.4, beta 0.6 1/s, f_r 1.6 Hz, delay 1)
GROWTH_MODEL_REL = 0.25

#: with evidence "growth", a mixed run of X at least this [rad] counts as inside by its label:
#: started at phi0 = 0.03 rad, runs within 0.01 of an edge reach X of 0.01-0.07 rad in 45 s,
#: runs locked deep inside 0.15-0.3 rad (sim backend, abar 0.25 and 0.4, paper's parameters)
SATURATED_RAD = 0.1


def _by_growth(st, g, se, evidence, x=None) -> np.ndarray:
    """Runs that enter through the sign of their growth rate (q = Phi(g / se))."""
    ok = np.isfinite(g) & np.isfinite(se) & (se > 0)
    if evidence == "growth":
        small = np.ones(st.shape, bool) if x is None else ~(x >= SATURATED_RAD)
        return ((st == "mixed") & small | (st == "undetermined")) & ok
    return st == "undetermined"


def _inside(st, g, se, evidence, x=None) -> np.ndarray:
    """The side of each run for the checks and brackets: inside the tongue or not."""
    by_g = _by_growth(st, g, se, evidence, x)
    return (np.isin(st, INSIDE_STATES) & ~by_g) | (by_g & (np.nan_to_num(g) > 0))


def tongue_log_likelihood(
    data: TongueData,
    f_r,
    beta,
    *,
    a_r_scale=1.0,
    edge_width=0.01,
    delay_steps: int = 0,
    lapse: float = 1e-3,
) -> np.ndarray:
    """ln L of the runs at many parameter sets (broadcast together).

    Parameters
    ----------
    data : TongueData
    f_r, beta, a_r_scale, edge_width : array_like
        True natural frequency [Hz], damping [1/s], a_r over nominal, edge
        width in nominal wbar.
    delay_steps : int
    lapse : float
        Probability of a run classified against its side whatever its distance.

    Returns
    -------
    ndarray
        ln L of each set (the module's equation).
    """
    f, b, s, w = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(x, float)) for x in (f_r, beta, a_r_scale, edge_width))
    )
    U = np.stack(
        [f / data.f_r_nominal - 1, np.log(b / data.beta_nominal), np.log(s), np.log(w)], axis=1
    )
    return -_Model(data, delay_steps, lapse, 3.0, 0.0).nll(U)


def fit_tongue(
    data: TongueData,
    *,
    delay_max: int = 2,
    fit_a_r_scale: bool = False,
    lapse: float = 1e-3,
    f_r_range: float = 0.05,
    wbar_max: float = 3.0,
    edge_width_min: float | None = None,
    fit_label_offset: bool = False,
    start: dict | None = None,
    evidence: str = "labels",
    refit=None,
) -> TongueFit:
    """Maximum-likelihood f_r, beta, a_r scale, edge width and delay from coupled runs.

    Parameters
    ----------
    data : TongueData
    delay_max : int
        Delays 0..delay_max [loop steps] are tried; the most likely is kept.
    fit_a_r_scale : bool
        Estimate the lever's a_r over its nominal value (default: fixed at
        1, sigma 0). On runs near two or three rows of the edges the scale is
        nearly degenerate with beta and f_r (a larger a_r widens the tongue
        as a smaller beta does): estimate it only from runs that also cover
        the tip region and several rows.
    lapse : float
        Lapse rate eps of the probit link (0 <= eps < 0.5).
    f_r_range : float
        Relative half range of the starting grid in f_r around the nominal.
    wbar_max : float
        Upper end of the edges searched.
    fit_label_offset : bool
        Estimate the offset delta [nominal wbar] by which the mixed/dual
        labels' boundary lies outside the edge (a run just outside decays so
        slowly that the classifier calls it mixed); the growth-rate signs of
        undetermined runs fix the edge itself.
    edge_width_min : float, optional
        Floor of the edge width in wbar. Default: half the median wbar step
        between neighbouring runs of a row on opposite sides of the edge.
        Runs classified without noise are separated exactly by the edge,
        and their likelihood is flat between the two runs that bracket it:
        it has no curvature for the Laplace approximation, and the width's
        maximum would be 0. The floor turns the bracket into a curvature of
        its size (a uniform bracket of length L has standard deviation
        L / sqrt(12), a probit of width L/2 one of about the same size).
    evidence : {"labels", "growth"}
        What mixed runs count for. "labels": their label (inside);
        "growth": mixed and undetermined runs with a growth rate and its
        SE, and X below `SATURATED_RAD` (a locked run grown to its limit
        cycle keeps its label), enter by the growth rate itself, a Gaussian
        about the rest state's growth rate ln(rho(M)) / dt at the run's true
        point (variance se^2 + `GROWTH_MODEL_SE`^2 + (`GROWTH_MODEL_REL`
        times the predicted rate)^2, mixed with the lapse
        rate over 1 1/s); dual and runaway runs and the saturated ones by
        their labels. Runs started near rest
        (a small phi0) measure the rest state's own growth rate, whose sign
        says the side of the edge (rho(M) > 1 inside) even where a 45 s
        label does not: near an edge the classifier calls "mixed" every run
        whose |g| is below 3 SE, on both sides.
    start : dict, optional
        Warm starts {delay: u}, e.g. ``previous_fit.u_by_delay`` after one
        run more: Newton starts there instead of at the best point of the
        starting grid (evaluated only for the delays not given); a width
        that sat on its floor stays there.
    refit : iterable of int, optional
        With ``start``: the delays to optimise again; the others are only
        evaluated at their start (one likelihood each, a lower bound of
        their maximum), and optimised after all when one of them comes out
        the most likely. Default: all.

    Returns
    -------
    TongueFit

    Raises
    ------
    ValueError
        No usable runs, or runs all on one side of the tongue (the edge is
        then not bracketed); a delay_max or lapse out of range.
    """
    if isinstance(delay_max, bool) or int(delay_max) != delay_max or not 0 <= delay_max <= 20:
        raise ValueError(f"delay-max: expected a whole number in 0..20, found {delay_max!r}")
    if not 0 <= lapse < 0.5:
        raise ValueError(f"lapse: expected 0 <= lapse < 0.5, found {lapse!r}")
    keep = data.usable()
    n_used = int(keep.sum())
    if n_used == 0:
        raise ValueError(
            "runs: no usable coupled run (undetermined runs need a growth rate and its SE)"
        )
    if evidence not in EVIDENCE:
        raise ValueError(f"evidence: expected one of {', '.join(EVIDENCE)}, found {evidence!r}")
    in_ = _inside(
        data.state[keep],
        data.growth_per_s[keep],
        data.growth_se_per_s[keep],
        evidence,
        data.X_rad[keep],
    )
    if in_.all() or (~in_).all():
        side = "inside the tongue (mixed/runaway)" if in_.all() else "outside (dual)"
        raise ValueError(
            f"runs: all {n_used} runs are {side}; the edges are not bracketed: "
            "expected runs on both sides of the tongue's edge"
        )
    w_min = _width_floor(data, keep, evidence) if edge_width_min is None else float(edge_width_min)
    if not (math.isfinite(w_min) and 0 <= w_min < _W_MAX):
        raise ValueError(f"edge-width-min: expected 0 <= w < {_W_MAX}, found {w_min!r}")
    results = {}
    starts = {} if start is None else dict(start)
    for d in range(int(delay_max) + 1):
        model = _Model(data, d, lapse, wbar_max, w_min, evidence)
        free = [True, True, bool(fit_a_r_scale), True, bool(fit_label_offset)]
        u0 = None
        if d in starts:
            u0 = np.array(starts[d], float).copy()
            if not (u0.shape == (5,) and np.all(np.isfinite(u0))):
                raise ValueError(f"start: expected a finite vector of 5 for delay {d}")
            u0[2] = u0[2] if fit_a_r_scale else 0.0
            u0[4] = u0[4] if fit_label_offset else 0.0
            free[3] = bool(u0[3] > -49.0)  # a width on its floor stays there
        if u0 is None:
            # start: a grid over f_r and beta at the nominal a_r and a wide edge
            fg = np.linspace(-f_r_range, f_r_range, 41)
            bg = np.log(np.linspace(0.4, 2.0, 9))
            FG, BG = np.meshgrid(fg, bg, indexing="ij")
            U0 = np.zeros((FG.size, 5))
            U0[:, 0], U0[:, 1], U0[:, 3] = FG.ravel(), BG.ravel(), math.log(0.02)
            u0 = U0[int(np.argmin(model.nll(U0)))]
        if refit is not None and d in starts and d not in set(refit):
            results[d] = (model, free, u0, float(model.nll(u0[None, :])[0]), None, False)
            continue
        results[d] = _fit_delay(model, u0, free, w_min)
        starts[d] = results[d][2]
    d_best = min(results, key=lambda d: results[d][3])
    if results[d_best][4] is None:  # only evaluated, and the most likely: optimise it
        model, free, u0 = results[d_best][:3]
        results[d_best] = _fit_delay(model, u0, free, w_min)
        d_best = min(results, key=lambda d: results[d][3])
    model, free, U, f_min, H, converged = results[d_best]
    idx = np.nonzero(free)[0]
    try:
        if not np.all(np.isfinite(H)):
            raise np.linalg.LinAlgError("the Hessian is not finite")
        np.linalg.cholesky(H)
        C_u = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        C_u = np.full((idx.size, idx.size), np.nan)
        converged = False
    f = data.f_r_nominal * (1 + U[0])
    b = data.beta_nominal * math.exp(U[1])
    s = math.exp(U[2])
    ew = math.exp(min(U[3], math.log(_W_MAX)))
    w = w_min + ew
    # Jacobian of (f_r, beta, s, w) with respect to the free u
    J = np.diag([data.f_r_nominal, b, s, ew, 1.0])[:, idx]
    C = J @ C_u @ J.T
    dg = np.diag(C)
    sig = np.where(np.isfinite(dg) & (dg >= 0), np.sqrt(np.abs(dg)), np.nan)
    if not free[3]:
        sig[3] = np.nan
    return TongueFit(
        f_r=float(f),
        f_r_sigma=float(sig[0]),
        beta=float(b),
        beta_sigma=float(sig[1]),
        a_r_scale=float(s),
        a_r_scale_sigma=float(sig[2]) if fit_a_r_scale else 0.0,
        delay_steps=int(d_best),
        edge_width=float(w),
        edge_width_sigma=float(sig[3]),
        label_offset=float(U[4]),
        label_offset_sigma=float(sig[4]) if fit_label_offset else 0.0,
        log_likelihood=float(-f_min),
        log_likelihood_by_delay={d: float(-r[3]) for d, r in results.items()},
        covariance=C,
        runs_used=n_used,
        runs_excluded=int(data.state.size - n_used),
        beta_nominal=data.beta_nominal,
        f_r_nominal=data.f_r_nominal,
        dt_s=data.dt_s,
        a_v=data.a_v,
        a_r=data.a_r,
        edge_width_min=w_min,
        converged=bool(converged),
        evidence=evidence,
        u_by_delay={d: r[2].copy() for d, r in results.items()},
    )


def _fit_delay(model, u0, free, w_min):
    """Newton from u0 at one delay; a width that collapses onto its floor is fixed there."""
    free = list(free)
    res = _fit_free(model, u0, free)
    if free[3] and res[0][3] < math.log(0.05 * max(w_min, 1e-12)):
        # the width collapsed onto its floor (runs separated without overlap): keep
        # it there and fit the rest
        u1 = res[0].copy()
        u1[3] = -50.0
        free[3] = False
        res = _fit_free(model, u1, free)
    return (model, free) + res


#: stencil steps in u (f_r relative, ln beta, ln s, ln w)
_H = np.array([1e-4, 1e-2, 1e-2, 5e-2, 5e-4])


def _fit_free(model, start, free):
    """Newton on the free coordinates of u from start: (u, nll, Hessian, converged)."""
    idx = np.nonzero(free)[0]

    def fun(V):
        V = np.atleast_2d(V)
        U = np.repeat(start[None, :], V.shape[0], axis=0)
        U[:, idx] = V
        return model.nll(U)

    v, f0, _g, H, ok, _it = _newton(fun, start[idx], _H[idx])
    u = start.copy()
    u[idx] = v
    return u, f0, H, ok


def _width_floor(data, keep, evidence="labels") -> float:
    """Half the median wbar step between neighbouring runs of a row on opposite sides.

    A run is inside when mixed or runaway, or undetermined with a growth rate
    > 0; the brackets are the neighbours (in wbar, within a row) whose sides
    differ; 0 when there is none.
    """
    inside = _inside(
        data.state[keep],
        data.growth_per_s[keep],
        data.growth_se_per_s[keep],
        evidence,
        data.X_rad[keep],
    )
    w, a = data.wbar[keep], data.abar[keep]
    steps = []
    for row in np.unique(a):
        m = a == row
        o = np.argsort(w[m])
        ws, ins = w[m][o], inside[m][o]
        flip = ins[1:] != ins[:-1]
        steps += list(np.diff(ws)[flip & (np.diff(ws) > 0)])
    return 0.5 * float(np.median(steps)) if steps else 0.0
