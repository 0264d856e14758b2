"""The likelihood of a tongue campaign's runs under the sampled-data model.

A run at the nominal (wbar, abar) sits at wbar_true = wbar f_nom / f_r,
abar_true = abar sqrt(s) on the true axes; the sampled-data edges of the
rig's own step (`stability.sampled_edges_many`) at (beta_r = beta, f_r,
delay) say whether it is inside the tongue. A probit link with a lapse rate
gives each run's probability of its label (or, for an undetermined run or
with evidence "growth", of its growth rate), for many parameter vectors at
once (`_Model`); `tongue_log_likelihood` is its sum for one parameter set.
The link and its terms are set out in `ident.tongue_fit`.

Reference: V. Gintautas and A. W. Hubler, Phys. Rev. E 75, 057201 (2007),
eqs. (1)-(3).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.special import ndtr

from stability import sampled_edges_many
from stability.sampled_hopf import sampled_hopf_coefficients
from stability.sampled_many import spectral_radius_many
from stability.states import INSIDE_STATES
from stability.tongue import TongueBoundary

from .tongue_data import _W_MAX, TongueData
from .tongue_envelope import (
    _window_a2,
    landau_shift,
    noise_compression,
    noise_kick,
    true_lever,
    wander_variance,
)

__all__ = [
    "NOISE_GROWTH_PER_S",
    "QUANTISED_GROWTH_PER_S",
    "SATURATED_RAD",
    "tongue_log_likelihood",
]


#: the box's wall (`_Model.set_box`): its length scale in u_f and in ln beta
_WALL_H = np.array([1e-3, 1e-2])


def _on_wall(u_f, u_b, f_r_rel, beta_factor) -> bool:
    """(u_f, u_b) lies within one wall length of the box's edge or beyond (`_Model.set_box`)."""
    hf, hb = _WALL_H
    return not (abs(u_f) < f_r_rel - hf and abs(u_b) < math.log(beta_factor) - hb)


@functools.lru_cache(maxsize=16)
def _reference_edges(lo, hi, beta, f_r, dt, delay, wbar_max):
    """Sampled edges at the nominal parameters on 12 rows from lo to hi (cached).

    One set in lanes (`stability.sampled_edges_many`, Newton from the continuous
    edges): the starting guesses of the fit's lanes, a few ms where the
    row-by-row solver takes about a second per delay.
    """
    a = np.geomspace(lo, hi, 12)
    e = sampled_edges_many(a, beta, f_r, dt, delay_steps=delay, wbar_max=wbar_max)
    return TongueBoundary(a, e.wbar_low[0], e.wbar_high[0], [None] * a.size, dt, delay)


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
        st, g, se, x = _evidence_arrays(data, keep, evidence)
        # evidence "growth": the runs of gauss enter by their growth rate itself (a Gaussian
        # about the rest state's ln(rho) / dt); the other undetermined runs (those of
        # evidence "labels", and those grown beyond SATURATED_RAD, whose rate is their
        # approach to a limit cycle) by its sign; the rest by their labels
        by_g = _by_growth(st, g, se, evidence, x, _saturated(data))
        self.gauss = by_g if evidence == "growth" else np.zeros(st.size, bool)
        sign = (st == "undetermined") & ~self.gauss
        self.und = self.gauss | sign
        self.inside = np.isin(st, INSIDE_STATES) & ~self.und
        # evidence "growth": a run of the quantisation zone is censored (its rate did not
        # exceed QUANTISED_GROWTH_PER_S), one of the noise zone likewise (below
        # NOISE_GROWTH_PER_S), not a label; with "labels" either counts as dual
        self.cens = data.zoned()[keep] if evidence == "growth" else np.zeros(st.size, bool)
        self.g_cens = np.where(data.quantised()[keep], QUANTISED_GROWTH_PER_S, NOISE_GROWTH_PER_S)
        self.outside = (st == "dual") & ~self.cens
        self.g, self.se = g, se
        self.q = np.where(sign, ndtr(np.where(sign, g / np.where(se > 0, se, 1.0), 0.0)), 0.5)
        self.wbar_max = float(wbar_max)
        self.w_min = float(w_min)
        self._ref = None
        self.n_sets = 0
        # the box of plausible parameters (f_r_rel, beta_factor), or None (`set_box`)
        self.box = None
        # the Landau coefficient's shift of each growth run's measured rate [1/s]
        # (`set_landau`): 0 until it is set at a parameter vector
        self.landau = np.zeros(int(np.sum(self.gauss | self.cens)))
        # and the variance of each growth run's rate from the noise-driven wander of its
        # envelope [1/s^2] (`wander_variance`; 0 until set, and without a noise level)
        self.wander = np.zeros(self.landau.size)
        # and the noise's compression of each decaying growth run's measured rate
        # (`noise_compression`; 1 without a noise level, for growing runs and censored ones)
        mg = self.gauss | self.cens
        dec = self.gauss[mg] & (np.nan_to_num(g[mg]) < 0)
        self.kappa = np.where(dec, noise_compression(x[mg], data.noise_rad), 1.0)
        self.landau_u = None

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

    def set_box(self, f_r_rel: float, beta_factor: float) -> None:
        """Confine the likelihood to a box of plausible f_r and beta (`nll`).

        |f_r / f_nom - 1| <= f_r_rel and beta_nom / beta_factor <= beta <=
        beta_nom beta_factor. Outside, `nll` is its value at the box's nearest
        point plus a quadratic wall, 1/2 ((u - u_box) / h)^2 with h = 1e-3 in
        u_f and 1e-2 in ln beta: the edges are never solved for parameters
        outside (where the loop's edges can be many times costlier to find),
        and an optimum on the wall shows that the runs do not yet confine the
        fit to the box.
        """
        self.box = (float(f_r_rel), float(beta_factor))

    def on_wall(self, u) -> bool:
        """u presses on the box's wall (`_on_wall`; False without a box)."""
        return self.box is not None and _on_wall(u[0], u[1], *self.box)

    def nll(self, U) -> np.ndarray:
        """Negative log likelihood of each row of U, shape (k, 4) or (k, 5)."""
        U = np.atleast_2d(np.asarray(U, float))
        wall = 0.0
        if self.box is not None:
            hi = np.array([self.box[0], math.log(self.box[1])])
            V = U.copy()
            V[:, :2] = np.clip(U[:, :2], -hi, hi)
            wall = 0.5 * np.sum(((U[:, :2] - V[:, :2]) / _WALL_H) ** 2, axis=1)
            U = V
        p, p_lab, ok = self.prob(U)
        q = self.q[None, :]
        lik = np.where(
            self.inside, p_lab, np.where(self.outside, 1.0 - p_lab, q * p + (1 - q) * (1 - p))
        )
        out = -np.sum(np.log(lik[:, ~(self.gauss | self.cens)]), axis=1)
        if self.gauss.any() or self.cens.any():
            out = out + self._nll_growth(U, ok)
        return np.where(ok, out + wall, np.inf)

    def set_landau(self, u) -> None:
        """Evaluate the growth runs' Landau shifts (`landau_shift`) at the parameter vector u.

        c = omega l1 / 4 of the sampled map at the edge nearer to each run
        (`stability.sampled_hopf_coefficients` at the edges of u), times the
        run's window mean of A^2 (`_window_a2`). The coefficient varies
        slowly with the parameters: `ident.fit_tongue` sets it at its start
        and again at the optimum (and optimises once more from there), so
        that it is the coefficient of the estimate. Rows without an edge at
        u keep a shift of 0.
        """
        u = np.asarray(u, float).ravel()
        m = self.gauss | self.cens
        self.landau_u = u.copy()
        if not m.any():
            return
        d = self.d
        f = d.f_r_nominal * (1.0 + u[0])
        br = d.beta_nominal * math.exp(u[1])
        s = math.exp(u[2]) if u.size > 2 else 1.0
        abar_t = self.rows * math.sqrt(s)
        e = sampled_edges_many(
            abar_t,
            d.beta_nominal,
            f,
            d.dt_s,
            delay_steps=self.delay,
            beta_r=br,
            reference=self._reference(),
            wbar_max=self.wbar_max,
        )
        lo, hi = e.wbar_low[0], e.wbar_high[0]
        # the lever apart (`true_lever`): a_v as the experimenter set it, a_r the lever's
        a_v, a_r = true_lever(self.rows, s, d.a_v, d.a_r)
        c = np.zeros((self.rows.size, 2))
        kick = np.zeros((self.rows.size, 2))
        for k, edge in enumerate((lo, hi)):
            ok = np.isfinite(edge)
            if ok.any() and d.noise_rad:
                kick[ok, k] = noise_kick(
                    edge[ok], a_v[ok], a_r[ok], d.beta_nominal, f, d.dt_s, self.delay, br
                )
            if ok.any():
                h = sampled_hopf_coefficients(
                    edge[ok],
                    a_v[ok],
                    a_r[ok],
                    d.beta_nominal,
                    f,
                    d.dt_s,
                    delay_steps=self.delay,
                    beta_r=br,
                )
                c[ok, k] = h.omega_rad_s * h.l1 / 4.0
        c = np.nan_to_num(c)
        wt = self.w[m] * d.f_r_nominal / f
        r = self.row[m]
        near_hi = np.isfinite(hi[r]) & (np.abs(wt - np.nan_to_num(hi[r])) < np.abs(wt - lo[r]))
        cr = np.where(near_hi, c[r, 1], c[r, 0])
        x = d.X_rad[d.usable()][m]
        self.landau = np.where(self.gauss[m], landau_shift(cr, x, self.g[m], d.f_r_nominal), 0.0)
        if d.noise_rad:
            kr = np.where(near_hi, kick[r, 1], kick[r, 0])
            a2 = _window_a2(x, self.g[m], d.f_r_nominal)
            v = wander_variance(kr, float(d.noise_rad), a2, d.dt_s, d.f_r_nominal)
            self.wander = np.where(self.gauss[m], np.nan_to_num(v), 0.0)

    def growth_amplitude(self) -> float | None:
        """The amplitude the growth rates were measured at [rad]: their weighted geometric mean X.

        With friction beyond linear damping (quadratic, Coulomb) the damping
        a growth rate measures is the equivalent linear one at the run's
        amplitude (`stability.equivalent_linear_beta`); the fit's beta is
        then that of this amplitude, the geometric mean of the X of the runs
        that enter by their growth rate, weighted by the inverse variance of
        each rate (se^2 + `GROWTH_MODEL_SE`^2 + (`GROWTH_MODEL_REL` g)^2).
        None when no run enters by its growth rate.
        """
        m = self.gauss
        x = self.d.X_rad[self.d.usable()][m]
        ok = np.isfinite(x) & (x > 0)
        if not ok.any():
            return None
        g, se = self.g[m][ok], self.se[m][ok]
        wt = 1.0 / (se**2 + GROWTH_MODEL_SE**2 + (GROWTH_MODEL_REL * g) ** 2)
        return float(np.exp(np.sum(wt * np.log(x[ok])) / np.sum(wt)))

    def _nll_growth(self, U, ok) -> np.ndarray:
        """-ln L of the runs that enter by their growth rate, at each row of U (inf where not ok).

        g_i ~ (1 - eps) N(kappa_i (gth_i + l_i), se_i^2 + w_i + s0^2 + (c gth_i)^2) + eps
        U(-G/2, G/2), gth_i = ln(rho_i) / dt, rho_i of the loop Jacobian at the run's true
        point (`stability.spectral_radius_many`), l_i the cubic terms' shift
        (`ident.tongue_envelope.landau_shift`), w_i the noise's wander
        (`~.wander_variance`), kappa_i its compression of a decaying run
        (`~.noise_compression`), s0 = `GROWTH_MODEL_SE` and c = `GROWTH_MODEL_REL` for
        what linear theory leaves out, G = 1 1/s. A run of the
        quantisation zone (censored) contributes (1 - eps) Phi((g_c - gth_i) / s_i) + eps,
        g_c = `QUANTISED_GROWTH_PER_S`, s_i^2 = s0^2 + (c gth_i)^2: the probability that the
        rest state's rate is below what would have grown the run out of the zone; one of
        the noise zone likewise with g_c = `NOISE_GROWTH_PER_S` (it decayed into the noise).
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
        m = self.gauss | self.cens
        wt = self.w[m][None, :] * (d.f_r_nominal / f)[:, None]
        at = np.broadcast_to(self.rows[self.row[m]][None, :] * np.sqrt(s)[:, None], wt.shape)
        rho = spectral_radius_many(
            wt, at, d.beta_nominal, f[:, None], d.dt_s, delay_steps=self.delay, beta_r=br[:, None]
        )
        gth = np.log(rho) / d.dt_s
        model = GROWTH_MODEL_SE**2 + (GROWTH_MODEL_REL * gth) ** 2
        # what the envelope measures: the rest state's rate slowed by the cubic terms at
        # the run's amplitude (`landau_shift`; 0 where not set), compressed by the noise's
        # lift of the envelope (`noise_compression`)
        gth = (gth + self.landau[None, :]) * self.kappa[None, :]
        g = self.g[m]
        gm = self.gauss[m]
        var = np.where(gm, np.nan_to_num(self.se[m]) ** 2 + self.wander, 0.0) + model
        dens = np.exp(-0.5 * (np.nan_to_num(g) - gth) ** 2 / var) / np.sqrt(2 * math.pi * var)
        cens = ndtr((self.g_cens[m] - gth) / np.sqrt(model))
        eps = self.lapse
        lik = np.where(gm, (1 - eps) * dens + eps, (1 - eps) * cens + eps)
        out[idx] = -np.sum(np.log(lik), axis=1)
        return out

    def edges_nominal(self, U) -> np.ndarray:
        """The sampled edges at each row of U on the nominal wbar axis, shape (k, rows, 2).

        [..., 0] the low edge, [..., 1] the high one: wbar_true f_r / f_nom (NaN where
        a row has no such edge); the a_r scale of U is taken as 1.
        """
        U = np.atleast_2d(np.asarray(U, float))
        d = self.d
        f = d.f_r_nominal * (1.0 + U[:, 0])
        e = sampled_edges_many(
            self.rows,
            d.beta_nominal,
            f,
            d.dt_s,
            delay_steps=self.delay,
            beta_r=d.beta_nominal * np.exp(U[:, 1]),
            reference=self._reference(),
            wbar_max=self.wbar_max,
        )
        r = (f / d.f_r_nominal)[:, None]
        return np.stack([e.wbar_low * r, e.wbar_high * r], axis=-1)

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
        # parameter sets far outside any pendulum (a Newton trial thrown far out) are
        # impossible, not evaluated: f_r within a factor 2, beta within a factor e^5
        ok = np.all(np.isfinite(U), axis=1) & (np.abs(U[:, 0]) < 0.5) & (np.abs(U[:, 1]) < 5.0)
        ok &= (f > 0) & np.isfinite(br) & (br > 0) & (np.abs(U[:, 2]) < 5.0)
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

#: a run of the quantisation zone counts as the probability that the rest state's growth rate is
#: below this [1/s] (evidence "growth"): runs of rates up to 0.042 1/s ended in the zone, stuck
#: in the quantiser's cycles near the lower edge of abar 0.4 (emulator, f_r 1.6 Hz, beta 0.6 1/s,
#: 4096 counts, no noise), 0.06 is that plus twice the growth model's spread there
QUANTISED_GROWTH_PER_S = 0.06

#: a run of the noise zone (`TongueData.in_noise`) counts as the probability that the rest state's
#: growth rate is below this [1/s]: started above the zone (phi0 = 0.03 rad, 15 sigma of the sim
#: backend's noise), it ended below 6 sigma: it decayed (by ln(0.4) over 45 s or more)
NOISE_GROWTH_PER_S = 0.0

#: with evidence "growth", a mixed or undetermined run of X at least this [rad] counts as inside
#: by its label: started at phi0 = 0.03 rad, runs within 0.01 of an edge reach X of 0.01-0.07
#: rad in 45 s, runs locked deep inside 0.15-0.3 rad (sim backend, abar 0.25 and 0.4, paper's
#: parameters); near the lower edge of abar 0.4 the limit cycle is only about 0.1 rad: runs of
#: X 0.08-0.09 rad measured 15-36 % of ln(rho) / dt, of X 0.049 rad 62 %, of X 0.018-0.028 rad
#: 68-122 % (emulator, f_r 1.6 Hz, beta 0.6 1/s, 4096 counts, no noise, 10 campaigns), as the
#: Landau form g = g_0 - l X^2 with l = 12 1/(s rad^2) there says (0.6 1/(s rad^2) at the upper)
SATURATED_RAD = 0.1

#: the same with an undithered encoder (`TongueData.quantum_rad`): the runs that grew out of its
#: quantisation zone near the lower edge of abar 0.4 had slowed by X 0.05-0.09 rad (above); with
#: a dithered one (noise 2e-3 rad, the sim backend's benchmark) runs of X up to 0.1 rad measure
#: 70-95 % of ln(rho) / dt, and SATURATED_RAD is kept (bench_ident.py --tongue, 5 truths)
SATURATED_QUANTISED_RAD = 0.03


def _saturated(data: TongueData) -> float:
    """X [rad] from which a run started near rest counts by its label (evidence "growth")."""
    return SATURATED_RAD if data.quantum_rad is None else SATURATED_QUANTISED_RAD


def _by_growth(st, g, se, evidence, x=None, saturated: float = SATURATED_RAD) -> np.ndarray:
    """Runs that enter by their growth rate: its Gaussian ("growth") or its sign ("labels").

    Evidence "growth": mixed and undetermined runs with a growth rate and its
    SE whose X is below ``saturated`` (`SATURATED_RAD`, or
    `SATURATED_QUANTISED_RAD` with an undithered encoder: a run grown beyond it measures its
    approach to a limit cycle, not the rest state's rate: an undetermined
    one enters by its sign, a mixed one by its label). Evidence "labels":
    the undetermined runs (by the sign, q = Phi(g / se)).
    """
    ok = np.isfinite(g) & np.isfinite(se) & (se > 0)
    if evidence == "growth":
        small = np.ones(st.shape, bool) if x is None else ~(x >= saturated)
        return ((st == "mixed") | (st == "undetermined")) & small & ok
    return st == "undetermined"


def _evidence_arrays(data: TongueData, keep=None, evidence: str = "labels"):
    """(state, g, se, X) of the runs as the likelihood takes them.

    A run of the quantisation zone (`TongueData.quantised`) or of the noise
    zone (`TongueData.in_noise`) is taken as "dual" (outside: the rest state
    holds to within the encoder's resolution, or the run decayed into its
    noise), and every SE has the floor of a quantised envelope
    (`TongueData.growth_se`); without a quantum the data as they are. With
    evidence "growth" (runs started near rest), an undetermined run grown to
    X >= `SATURATED_RAD` (`SATURATED_QUANTISED_RAD` with a quantum) is taken as "mixed"
    (inside by its label): it grew
    from rest, so the rest state is unstable, whatever the sign of its rate
    now (an overshoot decays towards its limit cycle).
    """
    keep = slice(None) if keep is None else keep
    st = np.where(data.zoned(), "dual", data.state)
    if evidence == "growth":
        grown = (st == "undetermined") & (np.nan_to_num(data.X_rad) >= _saturated(data))
        st = np.where(grown, "mixed", st)
    return st[keep], data.growth_per_s[keep], data.growth_se()[keep], data.X_rad[keep]


def _sides(data: TongueData, evidence: str, keep=None) -> np.ndarray:
    """`_inside` of the runs of ``data`` (``keep`` of them) as the likelihood takes them."""
    st, g, se, x = _evidence_arrays(data, keep, evidence)
    return _inside(st, g, se, evidence, x, _saturated(data))


def _inside(st, g, se, evidence, x=None, saturated: float = SATURATED_RAD) -> np.ndarray:
    """The side of each run for the checks and brackets: inside the tongue or not."""
    by_g = _by_growth(st, g, se, evidence, x, saturated) | (st == "undetermined")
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
