"""The data and the result of the identification from the tongue.

`TongueData` holds the runs a campaign made (nominal wbar and abar, final
state, growth rate and its standard error, final amplitude X) and the
nominal parameters they were run at (f_nom [Hz], beta_nom [1/s], dt [s]);
`TongueFit` is the estimate of `ident.fit_tongue`: f_r [Hz], beta [1/s], the
lever's scale s, the edge width, the latency in whole samples, their
covariance and the likelihood of each delay. The model they are fitted with
is `ident.tongue_model`'s, the fit `ident.tongue_fit`'s. `DesignStep` is one
update of an adaptive design (`ident.tongue_design`) and its choice, the
record of the campaign's journal (`DesignStep.to_dict`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stability.states import STATES

__all__ = [
    "GROWTH_SE_SCALE",
    "NOISE_ZONE_SIGMAS",
    "DesignStep",
    "TongueData",
    "TongueFit",
    "undithered_quantum",
]

#: parameter names of the internal vector u
_NAMES = ("f_r_rel", "ln_beta_rel", "ln_a_r_scale", "ln_edge_width")

#: smallest and largest edge width in wbar (the clamp of ln w)
_W_MIN, _W_MAX = 1e-4, 0.5

#: blocks of the classifier's growth fit (`rig.ClassifierConfig.fit_blocks`, blocks of
#: max(1 s, 1.5 / f_r) as `ClassifierConfig.for_loop` sets them)
GROWTH_FIT_BLOCKS = 10

#: the noise zone's limit in standard deviations of the measurement noise
#: (`TongueData.noise_limit`): a run that decayed into its noise measures the noise's envelope,
#: not the rest state's rate. Sim backend, noise 2e-3 rad, 4096 counts, abar 0.4, 32 seeds at
#: each point from phi0 = 0.03 rad (f_r 1.55 Hz, beta 0.35 1/s, delay 0): outside the lower edge,
#: where the rest state decays at 0.08-0.27 1/s, runs ended at X 0.006-0.011 rad with rates of
#: -0.03 to +0.02 1/s (mixed, undetermined or dual), and one of them moved a fit of f_r by -2 %
#: (-5.3 sigma); outside the upper edge runs of X 0.014 rad measured 33-51 % of ln(rho(M)) / dt,
#: of X 0.017 rad 74 %. A limit of 10 sigma also took runs at the edges themselves (X 0.018 rad
#: at 1.60 Hz, 0.60 1/s, delay 1), the most informative ones, and the delay came out wrong in 6
#: of 32 fits: 6 sigma (0.012 rad) is kept
NOISE_ZONE_SIGMAS = 6.0

#: the scale of the classifier's SE of a growth rate (`TongueData.growth_se`): 1. The excess
#: scatter near the edges (the standard deviation of g over the root mean square SE was 1.06-1.37
#: at the upper edge of abar 0.4 and 2.1 at the lower one, sim backend, noise 2e-3 rad, 4096
#: counts, 32 seeds a point) is the noise-driven wander of the envelope, a random walk of ln A
#: whose least-squares slope the residual SE misses (it captures 8 % of that variance over 10
#: blocks); the likelihood adds it from the step code (`ident.tongue_envelope.wander_variance`)
#: instead of a scale (1.3 before it)
GROWTH_SE_SCALE = 1.0


def undithered_quantum(counts_per_rev, noise_rad: float = 0.0) -> float | None:
    """The step of a measured angle that its noise does not dither [rad], or None.

    One count, 2 pi / counts_per_rev, when the measurement noise (standard
    deviation) is below half a count; None without an encoder or with more
    noise (a noise of half a count or more makes the quantiser's error a
    random one, and the loop about rest stays the linear one plus noise).
    The `TongueData.quantum_rad` of runs made with that encoder.

    Parameters
    ----------
    counts_per_rev : int or None
        Encoder counts per revolution (None: not quantised).
    noise_rad : float
        Standard deviation of the measurement noise [rad] (0 on a still
        encoder: a real one reads a hanging pendulum as one steady count).
    """
    if counts_per_rev is None:
        return None
    q = 2.0 * math.pi / float(counts_per_rev)
    return q if float(noise_rad or 0.0) < 0.5 * q else None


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
    quantum_rad : float, optional
        The step of the measured angle when it is not dithered [rad]: one
        encoder count (2 pi / counts per revolution) when the measurement
        noise is below half a count, None when the angle is not quantised or
        its noise dithers the quantiser. With it, runs whose X lies in the
        quantisation zone (`quantisation_limit`) are taken as outside, and
        every growth rate's SE has the floor of its quantised envelope
        (`growth_se`); see `ident.tongue_model`.
    noise_rad : float, optional
        Standard deviation of the measurement noise of the angle [rad]
        (None: unknown, taken as none). With it, mixed and undetermined runs
        whose X lies in the noise zone (`noise_limit`) are taken as decayed
        into the noise (`in_noise`).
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
    quantum_rad: float | None = None
    noise_rad: float | None = None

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
            raise ValueError(f"state: expected one of {', '.join(STATES)}, found {str(bad[0])!r}")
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
        q = self.quantum_rad
        if q is not None:
            if not (isinstance(q, (int, float)) and math.isfinite(q) and 0 < q < 1):
                raise ValueError(f"quantum_rad: expected a number in (0, 1) rad, found {q!r}")
            set_(self, "quantum_rad", float(q))
        n_ = self.noise_rad
        if n_ is not None:
            if not (isinstance(n_, (int, float)) and math.isfinite(n_) and 0 <= n_ < 1):
                raise ValueError(f"noise_rad: expected a number in [0, 1) rad, found {n_!r}")
            set_(self, "noise_rad", float(n_))

    def quantisation_limit(self) -> float:
        """The amplitude below which the loop sees its quantiser more than the swing [rad].

        One step q of the measured angle is a jump of q / dt^2 in f''_v of
        eq. (2), the second difference the virtual pendulum is driven by; a
        swing of amplitude A gives a second difference of about
        (omega_r dt)^2 A / dt^2. Below

            A_q = q / (omega_r dt)^2,     omega_r = 2 pi f_r_nominal,

        (12.4 mrad, 8 counts, for a 4096-count encoder at 1.6 Hz and dt =
        35 ms) the undithered quantiser's own error drives the loop: the
        loop has small cycles of a few counts there on both sides of an
        edge, and the rest state's growth rate (linear theory) is not what a
        run measures. 0 without a quantum.
        """
        q = self.quantum_rad
        if q is None:
            return 0.0
        return q / (2.0 * math.pi * self.f_r_nominal * self.dt_s) ** 2

    def noise_limit(self) -> float:
        """The amplitude below which a run's envelope is its measurement noise's [rad].

        The classifier's envelope is half the peak-to-peak of the samples in
        blocks of about a second; with noise of standard deviation sigma it
        is about A + 2 sigma for a swing of amplitude A (the extremes of 29
        normal samples), and the slope of its logarithm is the swing's rate
        times A / (A + 2 sigma) or less: a run that decayed to a few sigma
        measures the noise, a rate near 0. The limit is
        `NOISE_ZONE_SIGMAS` sigma (0.012 rad for the sim backend's 2e-3 rad;
        runs started near rest, phi0 = 0.03 rad, begin above it); 0 without
        noise.
        """
        return NOISE_ZONE_SIGMAS * float(self.noise_rad or 0.0)

    def _moving_below(self, limit: float) -> np.ndarray:
        moving = np.isin(self.state, ("mixed", "undetermined"))
        return moving & (np.nan_to_num(self.X_rad, nan=np.inf) < limit)

    def quantised(self) -> np.ndarray:
        """Mask of the mixed and undetermined runs whose X lies in the quantisation zone.

        Their sustained or growing oscillation of a few counts is the
        quantiser's cycle, not evidence that the rest state is unstable:
        they count as outside the tongue (the rest state holds to within
        the encoder's resolution), as a dual run does.
        """
        return self._moving_below(self.quantisation_limit())

    def in_noise(self) -> np.ndarray:
        """Mask of the mixed and undetermined runs whose X lies in the noise zone (not quantised).

        Runs started above the zone (phi0 above `noise_limit`) that end in
        it have decayed: they count as outside the tongue, censored (their
        rest state's growth rate below 0, `ident.tongue_model`), whatever
        the rate of the noise's envelope they measured.
        """
        return self._moving_below(self.noise_limit()) & ~self.quantised()

    def zoned(self) -> np.ndarray:
        """Runs of the quantisation zone or of the noise zone (`quantised` | `in_noise`)."""
        return self._moving_below(max(self.quantisation_limit(), self.noise_limit()))

    def growth_se(self) -> np.ndarray:
        """Growth rates' standard errors as the likelihood takes them [1/s].

        The classifier's envelope is half the peak-to-peak of the samples in
        blocks of about a second; with both extremes rounded to a step q
        (uniform errors), a block's amplitude has the standard deviation
        q / sqrt(24), ln(amplitude) q / (sqrt(24) A), and the slope over the
        last blocks the SE

            se_q = q / (sqrt(24) X sqrt(S_tt)),   S_tt = n (n^2 - 1) T^2 / 12,

        with X for the amplitude, n = `GROWTH_FIT_BLOCKS` blocks of T =
        max(1 s, 1.5 / f_r_nominal) (S_tt = 82.5 s^2 at 1.57 Hz). A quantised
        envelope that stayed on one count has a least-squares SE of 0: its SE
        is se_q, not 0. Returned: sqrt((k se)^2 + se_q^2) (k se without a
        quantum), k = `GROWTH_SE_SCALE` the scatter of growth rates near an
        edge over the classifier's SE.
        """
        q = self.quantum_rad
        se = self.growth_se_per_s
        if q is None:
            return GROWTH_SE_SCALE * se
        x = np.where(np.isfinite(self.X_rad) & (self.X_rad > 0), self.X_rad, np.nan)
        n, t = GROWTH_FIT_BLOCKS, max(1.0, 1.5 / self.f_r_nominal)
        se_q = q / (math.sqrt(24.0) * x * math.sqrt(n * (n * n - 1) * t * t / 12.0))
        out = np.sqrt((GROWTH_SE_SCALE * se) ** 2 + np.nan_to_num(se_q) ** 2)
        # a run with no growth rate stays without one
        return np.where(np.isfinite(self.growth_per_s) & np.isfinite(se), out, se)

    def usable(self) -> np.ndarray:
        """Mask of the runs that enter the likelihood (undetermined ones need g and its SE > 0).

        A run of the quantisation zone (`quantised`) or of the noise zone
        (`in_noise`) enters by its side (outside) whatever its growth rate.
        """
        und = self.state == "undetermined"
        se = self.growth_se()
        ok_g = np.isfinite(self.growth_per_s) & np.isfinite(se)
        ok_g &= se > 0
        return ~und | ok_g | self.zoned()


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
    beta_amplitude_rad : float or None
        The amplitude beta is stated at [rad] (evidence "growth"): the
        weighted geometric mean X of the runs that entered by their growth
        rate. The fit's model is linear; with quadratic or Coulomb friction
        its beta is the equivalent linear damping at this amplitude
        (`stability.equivalent_linear_beta`). None with labels only.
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
    beta_amplitude_rad: float | None = None

    @property
    def delay_margin(self) -> float:
        """How far the chosen delay leads: ln L of the best delay minus the runner-up's.

        ln L_best - max over the other whole-sample delays d of ln L_d
        (``log_likelihood_by_delay``): the log of the likelihood ratio of the
        chosen delay against the next likeliest. NaN with one delay tried.
        When only the last delay was optimised again (`ident.fit_tongue`'s
        ``refit``) the others' ln L are at their last optimum, and the margin
        is an upper bound.
        """
        lls = sorted(self.log_likelihood_by_delay.values(), reverse=True)
        return float(lls[0] - lls[1]) if len(lls) > 1 else math.nan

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
            "delay_margin": num(self.delay_margin),
            "covariance": [[num(x) for x in row] for row in np.asarray(self.covariance)],
            "covariance_order": ["f_r", "beta", "a_r_scale", "edge_width", "label_offset"],
            "converged": bool(self.converged),
            "evidence": self.evidence,
            "beta_amplitude_rad": num(self.beta_amplitude_rad),
        }


@dataclass(frozen=True)
class DesignStep:
    """One update of the design and its choice.

    Attributes
    ----------
    wbar, abar : float or None
        The next run (None when ``stop`` or no run is left).
    phase : str
        "seed", "widen" (a row's outermost run of one side is inside: the
        next one further out), "bracket", "d-optimal", "delay" (a run that
        tells the two likeliest delays apart) or "final" (no run left or
        targets met).
    stop : bool
        The targets are met.
    fit : TongueFit or None
        The fit of this update (None in the seed phase or when it failed).
    fit_error : str or None
        Why there is no fit.
    elapsed_s : float
        Time of the update and the choice [s].
    runs : int
        Runs the update used.
    unbracketed : tuple of (float, str)
        The edges (abar, "low" or "high") that no pair of settled runs
        brackets yet; at a "final" step, the edges the budget left
        unbracketed (the estimate then rests on a row without them).
    """

    wbar: float | None
    abar: float | None
    phase: str
    stop: bool
    fit: TongueFit | None
    fit_error: str | None
    elapsed_s: float
    runs: int
    unbracketed: tuple = ()

    def to_dict(self) -> dict:
        """The journal's update: point, phase, estimate and sigmas (None where undefined)."""

        def num(x):
            return None if x is None or not math.isfinite(x) else float(x)

        f = self.fit
        return {
            "phase": self.phase,
            "wbar": num(self.wbar),
            "abar": num(self.abar),
            "stop": self.stop,
            "runs": self.runs,
            "f_r": None if f is None else num(f.f_r),
            "f_r_sigma": None if f is None else num(f.f_r_sigma),
            "beta": None if f is None else num(f.beta),
            "beta_sigma": None if f is None else num(f.beta_sigma),
            "delay_steps": None if f is None else int(f.delay_steps),
            "edge_width": None if f is None else num(f.edge_width),
            "log_likelihood": None if f is None else num(f.log_likelihood),
            "delay_margin": None if f is None else num(f.delay_margin),
            "fit_error": self.fit_error,
            "elapsed_s": round(self.elapsed_s, 4),
            "unbracketed": [[float(a), str(e)] for a, e in self.unbracketed],
        }
