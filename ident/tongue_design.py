"""Adaptive design of tongue identification: the next run that most reduces the uncertainty.

`TongueDesign` is the chooser of an adaptive campaign (rig's
`adaptive_campaign` asks it for each next point; reports wires the two, so
that neither ident nor rig imports the other). Its steps:

1. **seed**: per row abar_j, three runs that bracket the tongue whatever the
   truth within the stated ranges (`ident.tongue_rows.seed_points`);
2. **widen**: a row whose outermost run of a side is inside gets its next
   run further out, by steps growing geometrically within wbar 0.05..3
   (`ident.tongue_rows.widen_point`); an edge beyond that range stays
   unbracketed, and the targets never count as met (`DesignStep.unbracketed`);
3. **bracket**: bisection of the widest bracket of settled runs until every
   edge is bracketed to ``bracket`` in wbar (default 1: once bracketed at
   all, the fit chooses), and whenever the fit has no defined sigmas;
4. **d-optimal**: the fit (`fit_tongue`, warm-started) and `next_point` among
   candidates about its predicted edges, none whose outcome the runs tell
   (`ident.tongue_rows.known_points`): the run maximising ln det(P + I(x))
   on (f_r, beta), I(x) the information of its label and, in the window of
   rates a run from near rest measures, of its rate; while the delay is
   undecided, the run whose rate tells the two likeliest delays apart
   (`discriminating_point`, weighed by the rate's predicted noise: the
   classifier's SE and the envelope's wander), unless none separates them
   by a sigma. The information of a rate includes the wander variance of
   its envelope (`predicted_wander`), as the fit's likelihood does.

It stops when every edge is bracketed and has a run near it that entered
by its rate (`ident.tongue_rows.edges_measured`), the delay is decided (its
ln L ahead of every other's by ``delay_margin``) and the sigmas are at or
below the targets (with none, only the budget stops it).
"""

from __future__ import annotations

import math
import time

import numpy as np

from stability.paper import check_nonnegative, check_positive

from .tongue_data import DesignStep, TongueData, TongueFit
from .tongue_fit import fit_tongue
from .tongue_grid import GridPosterior
from .tongue_model import QUANTISED_GROWTH_PER_S, _on_wall, _sides
from .tongue_points import (
    discriminating_point,
    edge_points,
    next_point,
    predicted_wander,
    rest_rate,
)
from .tongue_rows import design_brackets, edges_measured, known_points, run_sides, seed_points

__all__ = ["TongueDesign"]


class TongueDesign:
    """The chooser of an adaptive identification campaign (module docstring).

    Parameters
    ----------
    beta_nominal, f_r_nominal, dt_s : float
        The virtual pendulum's parameters [1/s], [Hz], [s].
    rows : sequence of float
        Nominal couplings abar of the runs (default 0.25 and 0.4: two rows
        above the tip, whose four edges fix f_r, beta and the delay).
    delay_max : int
        Delays 0..delay_max [loop steps] tried by the fit.
    f_r_range : float
        Relative range of the true f_r about the nominal that the seed must
        bracket (default 0.05).
    beta_range : float
        The design's fits are confined to f_r within twice ``f_r_range`` of
        the nominal and beta within this factor of it either way (default 4;
        `fit_tongue`'s ``plausible``); a fit on that box's wall is neither
        used to choose nor kept as a warm start.
    margin : float
        Extra margin of the seed runs beyond the predicted edges [wbar]
        (beta off by half widens or narrows a row by a few hundredths).
    bracket : float
        Bisect until every edge is bracketed to this [wbar] (default 1.0:
        the fit takes over once every edge is bracketed at all).
    target_sigma_fr, target_sigma_beta : float, optional
        Stop when f_r_sigma [Hz] and beta_sigma [1/s] are at or below these.
    n_candidates : int
        Candidates per predicted edge for the D-optimal choice.
    evidence : {"growth", "labels"}
        What mixed runs count for in the fit (`fit_tongue`); "growth" asks
        for runs started near rest (phi0 of a few hundredths of a rad).
    delay_margin : float
        The targets count as met only when the chosen delay's ln L exceeds
        every other delay's by this much (`TongueFit.delay_margin`; default 3, a
        likelihood ratio of e^3 = 20: in the fixed band design of
        benchmarks/bench_ident_accuracy.py the third truth's margin is
        below 1 in 25 of 32 seeds, and the wrong delay wins 5 of them); while
        it is short, the chooser takes the run that tells the two
        likeliest delays apart.
    phi0_rad : float
        The runs' start angle [rad] (evidence "growth"): the predicted
        amplitude, hence the wander, of a run not yet made (`predicted_wander`).
    full_every : int
        Every delay is optimised again on every full_every-th update, at the
        end and before a stop; in between only the last fit's (``refit``).
    fit_options : dict, optional
        More keywords of `fit_tongue` (they override the design's own
        ``plausible`` and ``polish``).
    quantum_rad, noise_rad : float, optional
        The undithered step of the measured angle and its noise's standard
        deviation [rad] (`TongueData`'s quantisation and noise zones).
    explore : {"bisect", "grid"}
        Before the fit: seeds, widening and bisection, or the grid
        posterior's choice (`ident.tongue_grid`).
    settled_fr, settled_delay, gain_min : float
        explore "grid": the fit takes over at this relative sigma of f_r and
        delay probability, or below this information gain [nats] a run.
    spread : bool
        Candidates only about the predicted edge with the fewest runs within
        3 probit widths of it (False: about every edge).
    widen_step : float
        The first step outward of a row's widening [wbar] (then doubled).
    settled_z : float
        A run entering by its rate is settled when it is this many SE from 0.
    gap : float
        Candidates within this [wbar] of a run of their row count as known.
    measured_edges : bool
        Stop only when every edge has a run near it that entered by its rate.
    a_r : float, optional
        The lever's nominal a_r of the campaign's runs (a_v = abar^2 / a_r;
        default a_v = a_r = abar): the split of abar the cubic coefficient and
        the noise's kick are evaluated at (`ident.tongue_envelope.true_lever`).
    """

    def __init__(
        self,
        beta_nominal: float,
        f_r_nominal: float,
        dt_s: float,
        *,
        rows=(0.25, 0.4),
        delay_max: int = 2,
        f_r_range: float = 0.05,
        beta_range: float = 4.0,
        margin: float = 0.03,
        bracket: float = 1.0,
        target_sigma_fr: float | None = None,
        target_sigma_beta: float | None = None,
        n_candidates: int = 13,
        evidence: str = "growth",
        delay_margin: float = 3.0,
        full_every: int = 4,
        fit_options: dict | None = None,
        quantum_rad: float | None = None,
        noise_rad: float | None = None,
        explore: str = "bisect",
        settled_fr: float = 0.004,
        settled_delay: float = 0.95,
        gain_min: float = 0.05,
        spread: bool = True,
        widen_step: float = 0.05,
        settled_z: float = 2.0,
        gap: float = 0.002,
        measured_edges: bool = True,
        phi0_rad: float = 0.03,
        a_r: float | None = None,
    ):
        if explore not in ("grid", "bisect"):
            raise ValueError(f"explore: expected 'grid' or 'bisect', found {explore!r}")
        self.beta_nominal, self.f_r_nominal, self.dt_s = (
            check_nonnegative("beta", beta_nominal),
            check_positive("f_r", f_r_nominal),
            check_positive("dt", dt_s),
        )
        self.rows = np.atleast_1d(np.asarray(rows, float))
        if self.rows.size == 0 or not np.all(np.isfinite(self.rows) & (self.rows > 0)):
            raise ValueError(f"rows: expected couplings abar > 0, found {list(self.rows)}")
        for name, v in (
            ("target-sigma-fr", target_sigma_fr),
            ("target-sigma-beta", target_sigma_beta),
        ):
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a number > 0, found {v!r}")
        if not 0 < f_r_range < 0.5:
            raise ValueError(f"f_r_range: expected 0 < range < 0.5, found {f_r_range!r}")
        self.delay_max = int(delay_max)
        self.f_r_range = float(f_r_range)
        if not (math.isfinite(beta_range) and beta_range > 1):
            raise ValueError(f"beta_range: expected a factor > 1, found {beta_range!r}")
        self._box = (2 * self.f_r_range, float(beta_range))
        self.margin = float(margin)
        self.bracket = float(bracket)
        self.target_sigma_fr = target_sigma_fr
        self.target_sigma_beta = target_sigma_beta
        self.n_candidates = int(n_candidates)
        self.evidence = evidence
        self.delay_margin, self.full_every, self._updates = float(delay_margin), int(full_every), 0
        self.fit_options = dict(fit_options or {})
        self.quantum_rad, self.noise_rad = quantum_rad, noise_rad
        self.a_r = None if a_r is None else float(a_r)
        self._last: TongueFit | None = None
        self.seed = seed_points(
            self.rows,
            self.beta_nominal,
            self.f_r_nominal,
            self.dt_s,
            self.delay_max,
            self.f_r_range,
            self.margin,
        )
        # each row's centre for its brackets (`ident.tongue_rows.row_edges`): its middle seed
        mids = self.seed[1::3]
        self._centre = {round(float(a), 9): p[0] for a, p in zip(self.rows, mids, strict=True)}
        self.explore = explore
        self.settled_fr = float(settled_fr)
        self.settled_delay = float(settled_delay)
        self.gain_min = float(gain_min)
        self.spread = bool(spread)
        self.widen_step = float(widen_step)
        self.settled_z = float(settled_z)
        self.gap = float(gap)
        self.measured_edges = bool(measured_edges)
        self.phi0_rad = float(phi0_rad)
        self._grid = None
        if explore == "grid":
            self._grid = GridPosterior(
                self.rows,
                self.beta_nominal,
                self.f_r_nominal,
                self.dt_s,
                self.delay_max,
                self.f_r_range,
            )
            # candidates: every 0.0025 in wbar over the seed's span of each row
            cw, ca = [], []
            for j in range(self.rows.size):
                lo, _mid, hi = self.seed[3 * j : 3 * j + 3]
                g = np.arange(lo[0], hi[0] + 1e-9, 0.0025)
                cw.append(g)
                ca.append(np.full(g.size, lo[1]))
            self._cand = (np.concatenate(cw), np.concatenate(ca))

    @property
    def last_fit(self) -> TongueFit | None:
        """The last fit with defined sigmas (a warm start for a final fit), or None."""
        return self._last

    def _plausible(self, fit: TongueFit) -> bool:
        """The fit lies within the box of plausible f_r and beta, off its wall (`_on_wall`)."""
        u_f = fit.f_r / self.f_r_nominal - 1
        return not _on_wall(u_f, math.log(fit.beta / self.beta_nominal), *self._box)

    def _sides(self, data: TongueData):
        """Each run's side and whether it is settled (`ident.tongue_rows.run_sides`)."""
        return run_sides(data, self.evidence, self.settled_z)

    def _brackets(self, data: TongueData):
        """(br, unbracketed, widen) of the runs (`ident.tongue_rows.design_brackets`)."""
        return design_brackets(data, self.rows, self.seed, *self._sides(data), self.widen_step)

    def step(
        self, wbar, abar, state, growth_per_s=None, growth_se_per_s=None, remaining=1, X_rad=None
    ):
        """Update on the runs so far and choose the next one.

        Parameters
        ----------
        wbar, abar : array_like, shape (n,)
            Nominal points of the runs made.
        state : array_like of str, shape (n,)
            Their final states (runs without one are left out by the caller).
        growth_per_s, growth_se_per_s : array_like, shape (n,), optional
            Growth rates and SEs [1/s] (NaN where undefined).
        remaining : int
            Runs left in the budget (0: update only).
        X_rad : array_like, shape (n,), optional
            The paper's X of each run [rad] (`TongueData`).

        Returns
        -------
        DesignStep
        """
        t0 = time.perf_counter()
        w = np.atleast_1d(np.asarray(wbar, float))
        n = w.size
        data = None
        if n:  # the runs checked (lengths, states) before anything uses them
            data = TongueData(
                w,
                abar,
                [str(s) for s in np.atleast_1d(state)],
                growth_per_s,
                growth_se_per_s,
                self.beta_nominal,
                self.f_r_nominal,
                self.dt_s,
                a_r=self.a_r,
                X_rad=X_rad,
                quantum_rad=self.quantum_rad,
                noise_rad=self.noise_rad,
            )
        if self._grid is not None and n == 0 and remaining > 0:
            c = self._grid.choose(*self._cand)
            return DesignStep(
                c["wbar"], c["abar"], "explore", False, None, None, time.perf_counter() - t0, n
            )
        if self._grid is None and n < len(self.seed) and remaining > 0:
            done = {(round(x, 9), round(y, 9)) for x, y in zip(w, np.atleast_1d(abar), strict=True)}
            for p in self.seed:
                if (round(p[0], 9), round(p[1], 9)) not in done:
                    return DesignStep(
                        p[0], p[1], "seed", False, None, None, time.perf_counter() - t0, n
                    )
        br, unb, widen = ([], [], None) if data is None else self._brackets(data)
        unb = tuple(unb)
        wide = [b for b in br if b[4] > self.bracket or not b[3]]
        complete = not wide and not unb

        def done(w_, a_, phase, fit, err, stop=False):
            return DesignStep(w_, a_, phase, stop, fit, err, time.perf_counter() - t0, n, unb)

        def bisect(fit, err):
            new = [b for b in wide or br if b[1] - b[0] >= 2 * self.gap]  # no repeat
            b = max(new or wide or br, key=lambda b: (not b[3], b[4], b[1] - b[0]))
            return done(0.5 * (b[0] + b[1]), b[2], "bracket", fit, err)

        if self._grid is None and widen is not None and remaining > 0:
            # a row's outermost run of one side is inside: the next one further out
            return done(*widen, "widen", None, "an edge not yet bracketed")

        grid_start = None
        if self._grid is not None and data is not None:
            # exploration on the grid posterior of the runs' sides until the delay and f_r
            # are settled and every edge of every row is seen (a change of side)
            g = self._grid
            g.update(
                data.wbar,
                data.abar,
                _sides(data, self.evidence),
            )
            pd = g.delay_probability()
            fm, fs = g.f_r_summary()
            ins = _sides(data, self.evidence)
            seen = bool(ins.any() and not ins.all())
            c = g.choose(*self._cand)
            # settled, or no run left whose side the grid's sets still disagree on (the
            # grid's resolution reached, or sides it cannot fit): the fit takes over
            complete = bool(
                seen
                and (
                    (pd.max() >= self.settled_delay and fs <= self.settled_fr * fm)
                    or c["gain"] < self.gain_min
                )
            )
            if not complete and remaining > 0:
                return DesignStep(
                    c["wbar"],
                    c["abar"],
                    "explore",
                    False,
                    None,
                    "the grid posterior not yet settled",
                    time.perf_counter() - t0,
                    n,
                )
            grid_start = {}
            for d in range(self.delay_max + 1):
                k = int(np.argmax(g.logp[d]))
                grid_start[d] = np.array(
                    [
                        g.f[k] / self.f_r_nominal - 1,
                        math.log(g.b[k] / self.beta_nominal),
                        0.0,
                        math.log(0.02),
                        0.0,
                    ]
                )
        if self._grid is None and wide and remaining > 0:
            # bisection first: a likelihood on a few unbracketed runs is not worth its time
            return bisect(None, "edges not yet bracketed")
        targets = [t for t in (self.target_sigma_fr, self.target_sigma_beta) if t is not None]

        def update(full):
            fit, err = None, None
            try:
                last = self._last
                fit = fit_tongue(
                    data,
                    delay_max=self.delay_max,
                    start=grid_start if last is None else last.u_by_delay,
                    refit=None if (full or last is None) else {last.delay_steps},
                    evidence=self.evidence,
                    # the box and the polish unless fit_options says otherwise
                    **{"plausible": self._box, "polish": full or last is None, **self.fit_options},
                )
            except ValueError as exc:
                err = str(exc)
            ok = (
                fit is not None
                and fit.converged
                and math.isfinite(fit.f_r_sigma)
                and math.isfinite(fit.beta_sigma)
                and self._plausible(fit)
            )
            margin = fit.delay_margin if ok else math.nan
            decisive = ok and (math.isnan(margin) or margin >= self.delay_margin)
            met = (
                ok
                and complete
                and not unb
                and decisive
                and (
                    not self.measured_edges
                    or edges_measured(
                        *edge_points(fit, self.rows, offsets=(0.0,)), data, self.evidence
                    )
                )
                and bool(targets)
                and (self.target_sigma_fr is None or fit.f_r_sigma <= self.target_sigma_fr)
                and (self.target_sigma_beta is None or fit.beta_sigma <= self.target_sigma_beta)
            )
            return fit, err, ok, met

        # every delay optimised on every FULL_EVERY-th update, at the end and before a stop;
        # in between only the last fit's delay (the others' ln L at their last optimum)
        self._updates += 1
        full = remaining <= 0 or self._updates % self.full_every == 1
        fit, err, ok, met = update(full)
        if met and not full:
            full = True
            fit, err, ok, met = update(True)
        # a fit off the plausible range is no warm start (the next one starts from the grid)
        self._last = fit if ok else None
        if met or remaining <= 0:
            return done(None, None, "final", fit, err, met)
        # a fit not converged (the profile's sigmas) still chooses; it only may not stop
        usable = ok or (
            fit is not None
            and np.all(np.isfinite(np.asarray(fit.covariance)[:2, :2]))
            and self._plausible(fit)
        )
        if not usable:
            if self._grid is not None:
                c = self._grid.choose(*self._cand)
                return DesignStep(
                    c["wbar"],
                    c["abar"],
                    "explore",
                    False,
                    fit,
                    err or "the fit has no defined sigmas yet",
                    time.perf_counter() - t0,
                    n,
                )
            return bisect(fit, err or "the fit has no defined sigmas yet")
        # the D-optimal run among candidates about the predicted edges
        e_w, e_a = edge_points(fit, self.rows, offsets=(0.0,))
        if e_w.size == 0:  # no edge at the estimate in any row: bisect instead
            return bisect(fit, "no edge at the estimate")
        s = max(fit.edge_width, fit.f_r_sigma / fit.f_r * float(np.max(e_w)), 1e-3)
        # candidates: +-3 probit widths about each predicted edge, and every 0.0025 within
        # 0.03 of it (where runs started near rest stay small enough to measure the rest
        # state's rate); none whose outcome the runs already tell (`known_points`)
        off = np.union1d(
            s * np.linspace(-3.0, 3.0, self.n_candidates), np.linspace(-0.03, 0.03, 25)
        )
        inside, settled = self._sides(data)

        cw, ca = (e_w[:, None] + off[None, :]).ravel(), np.repeat(e_a, off.size)
        new = ~known_points(
            cw, ca, data.wbar, data.abar, inside, settled, gap=self.gap, centre=self._centre
        )
        if not new.any():  # every outcome told by the runs: only no repeat
            new = ~known_points(cw, ca, data.wbar, data.abar, inside, settled, self.gap, False)
        if self.spread and new.any():
            # the edge with the fewest runs within 3 s of it (among those with new candidates)
            near = np.abs(data.wbar[None, :] - e_w[:, None]) <= 3 * s
            near &= np.isclose(data.abar[None, :], e_a[:, None])
            edge = np.repeat(np.arange(e_w.size), off.size)
            count = np.where(np.bincount(edge[new], minlength=e_w.size) > 0, near.sum(1), np.inf)
            new &= edge == int(np.argmin(count))
        cw, ca = (cw[new], ca[new]) if new.any() else (cw, ca)
        se = data.growth_se()[np.isfinite(data.growth_per_s)]
        se = se[np.isfinite(se) & (se > 0)]
        growth_se = float(np.median(se)) if se.size else 2e-3
        lls = sorted(fit.log_likelihood_by_delay.items(), key=lambda kv: -kv[1])
        if self.evidence == "growth" and len(lls) > 1 and lls[0][1] - lls[1][1] < self.delay_margin:
            # the delay undecided: the run whose growth rate tells the two likeliest apart
            # (among the same candidates), unless no candidate separates them by a sigma
            c = discriminating_point(
                fit,
                cw,
                ca,
                (lls[0][0], lls[1][0]),
                growth_se=growth_se,
                noise_rad=self.noise_rad,
                phi0_rad=self.phi0_rad,
            )
            if c["separation"] >= 1.0:
                return done(c["wbar"], c["abar"], "delay", fit, err)
        wander = None
        if self.evidence == "growth" and self.noise_rad:
            gth = rest_rate(fit, cw, ca)
            wander = predicted_wander(
                fit, cw, ca, fit.delay_steps, gth, self.noise_rad, self.phi0_rad
            )
        try:
            c = next_point(
                fit,
                cw,
                ca,
                # a noise-free encoder: runs that stay in its quantisation zone tell little
                informative_growth=None if self.quantum_rad is None else QUANTISED_GROWTH_PER_S,
                growth_se=growth_se if self.evidence == "growth" else None,
                growth_var=wander,
            )
        except ValueError as exc:  # a singular covariance (a sigma of 0): bisect instead
            return bisect(fit, str(exc))
        return done(c["wbar"], c["abar"], "d-optimal", fit, err)
