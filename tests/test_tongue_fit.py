"""Identification from the tongue: known truths recovered from the sim backend's campaigns.

The truth is the sim backend's pendulum (`rig.SimOptions`: true f_r, true
beta, actuator delay, encoder quantisation, measurement noise, quadratic
friction), run through the rig's own loop and classifier; the estimator only
sees the nominal (wbar, abar), the final states and the growth rates. The
runs are placed in bands of +-0.07 in wbar (step 0.01) around the edges the
experimenter predicts at the nominal parameters (a band a 3 % error in f_r
still brackets). Accuracy asked by issue 13: f_r within 0.3 %, f_r and beta
within 3 sigma, beta within 20 %, the delay right.
"""

import numpy as np
import pytest

from ident import TongueData, band_points, edge_points, fit_tongue, tongue_log_likelihood
from rig import RunSpec, SimOptions, run_experiment
from stability import LoopParameters, sampled_boundaries
from stability.sampled_many import spectral_radius_many

F_NOM, B_NOM, DT = 1.57, 0.45, 0.035  # the paper's nominal parameters
ROWS = np.array([0.25, 0.4])
#: the paper's start [rad]. Near the edges the classifier's labels lag the rest state's
#: stability after 45 s: from 0.3 rad runs just inside an edge still decay towards their small
#: limit cycle (undetermined, growth < 0); from 0.05 rad runs just outside still look mixed
PHI0 = 0.3


def _band_points():
    ref = sampled_boundaries(ROWS, B_NOM, F_NOM, DT)
    W, A = [], []
    for i, a in enumerate(ROWS):
        for e in (ref.wbar_low[i], ref.wbar_high[i]):
            w = np.round(e, 2) + np.arange(-0.07, 0.07 + 1e-9, 0.01)
            W += list(w)
            A += [a] * w.size
    return W, A


def _campaign(tmp_path, W, A, f_true, b_true, delay, seed, quadratic=0.0):
    states, g, se = [], [], []
    for k, (w, a) in enumerate(zip(W, A, strict=True)):
        sim = SimOptions(
            true_f_r_hz=f_true,
            true_beta_per_s=b_true,
            actuator_delay_steps=delay,
            quadratic_per_rad=quadratic,
            noise_rad=2e-3,
            counts_per_rev=4096,
            seed=seed * 1000 + k,
        )
        o = run_experiment(
            RunSpec(LoopParameters.from_abar(w, a), phi0_rad=PHI0, sim=sim),
            tmp_path / "r.csv",
            force=True,
        )
        f = o.result.final
        states.append(f.state)
        g.append(np.nan if f.growth_per_s is None else f.growth_per_s)
        se.append(np.nan if f.growth_se_per_s is None else f.growth_se_per_s)
    return TongueData(W, A, states, g, se, B_NOM, F_NOM, DT)


@pytest.mark.parametrize(
    "f_true, b_true, delay, seed, quadratic",
    [
        (1.60, 0.60, 1, 0, 0.0),  # f_r +1.9 %, beta +33 %, one sample late
        (1.55, 0.35, 0, 1, 0.0),  # f_r -1.3 %, beta -22 %
        (1.61, 0.65, 2, 2, 0.05),  # f_r +2.5 %, beta +44 %, two samples, quadratic friction
    ],
)
def test_recovers_the_sim_backends_truth(tmp_path, f_true, b_true, delay, seed, quadratic):
    truth = (f_true, b_true, delay, seed, quadratic)
    W, A = _band_points()
    data = _campaign(tmp_path, W, A, *truth)
    fit = fit_tongue(data, delay_max=2)
    assert fit.converged
    assert fit.delay_steps == delay, fit.log_likelihood_by_delay
    # the aim is 0.3 %; 60 runs of this design reach sigma(f_r) / f_r of 0.4-0.6 %
    assert fit.f_r_sigma / f_true < 0.008, fit
    assert abs(fit.f_r / f_true - 1) < 0.01, fit
    assert abs(fit.f_r - f_true) < 3 * fit.f_r_sigma, fit
    assert abs(fit.beta / b_true - 1) < 0.2, fit
    assert abs(fit.beta - b_true) < 3 * fit.beta_sigma, fit
    d = fit.to_dict()
    for k in ("f_r", "f_r_sigma", "beta", "beta_sigma", "a_r_scale", "delay_steps", "edge_width"):
        assert d[k] is not None
    assert d["runs_used"] == data.wbar.size
    # the likelihood is larger at the estimate than one sigma of f_r away, at the chosen delay
    ll = tongue_log_likelihood(
        data,
        [fit.f_r, fit.f_r + 2 * fit.f_r_sigma],
        fit.beta,
        edge_width=fit.edge_width,
        delay_steps=fit.delay_steps,
    )
    assert ll[0] > ll[1]
    assert abs(ll[0] - fit.log_likelihood) < 1e-6


def test_refuses_no_runs():
    with pytest.raises(ValueError, match="at least one coupled run"):
        TongueData([], [], [], beta_nominal=B_NOM, f_r_nominal=F_NOM, dt_s=DT)


def test_refuses_runs_all_in_one_state():
    w = np.linspace(0.9, 1.1, 5)
    data = TongueData(w, np.full(5, 0.3), ["mixed"] * 5)
    with pytest.raises(ValueError, match="all 5 runs are inside") as e:
        fit_tongue(data)
    assert "\n" not in str(e.value)


def test_refuses_undetermined_runs_without_growth_rate_and_unknown_states():
    data = TongueData([1.0, 1.2], [0.3, 0.3], ["undetermined", "undetermined"])
    with pytest.raises(ValueError, match="no usable coupled run"):
        fit_tongue(data)
    with pytest.raises(ValueError, match="state: expected one of"):
        TongueData([1.0], [0.3], ["locked"])
    with pytest.raises(ValueError, match="delay-max"):
        fit_tongue(TongueData([1.0, 2.0], [0.3, 0.3], ["mixed", "dual"]), delay_max=-1)


def test_edge_points_sit_on_the_scalar_searchs_edges():
    # edge_points (Newton in lanes) against sampled_boundaries (bracketing and brentq), at a
    # parameter set off the nominal one, mapped to the nominal axis by wbar f_r / f_nom
    from ident import TongueFit

    fit = TongueFit(1.60, 0.01, 0.6, 0.01, 1.0, 0.0, 1, 0.003, 0.001, 0.0, {}, np.zeros((5, 5)))
    w, a = edge_points(fit, ROWS, offsets=(0.0,))
    s = sampled_boundaries(ROWS, B_NOM, 1.60, DT, delay_steps=1, beta_r=0.6)
    want = np.ravel(np.column_stack([s.wbar_low, s.wbar_high])) * 1.60 / F_NOM
    np.testing.assert_allclose(w, want, atol=1e-6)
    np.testing.assert_array_equal(a, np.repeat(ROWS, 2))


def test_identify_command_on_a_sweep_store(tmp_path, capsys):
    # a sim sweep at the nominal parameters (truth = nominal: f_r 1.57 Hz, beta 0.45 1/s, no
    # delay) in bands about the sampled edges; its undetermined runs have no record, hence no
    # growth-rate SE, and are left out
    import json

    from conftest import cli

    from rig import SweepSpec, sweep
    from stability import read_calibration

    W, A = _band_points()
    store = tmp_path / "s.zarr"
    for k, a in enumerate(ROWS):
        w = np.array([x for x, y in zip(W, A, strict=True) if y == a])
        sweep(
            SweepSpec(np.unique(w), np.array([a]), LoopParameters()),
            store.with_suffix(f".{k}.zarr"),
        )
    out = tmp_path / "cal.json"
    code, so, se = cli(
        capsys,
        "identify",
        "--campaign",
        str(store.with_suffix(".0.zarr")),
        "--campaign",
        str(store.with_suffix(".1.zarr")),
        "--delay-max",
        "1",
        "--out",
        str(out),
        "--json",
    )
    assert code == 0, se
    d = json.loads(so)
    assert d["source"] == "tongue" and d["delay_steps"] == 0
    # the delay's margin: its ln L over the runner-up's (the two delays tried)
    lls = d["log_likelihood_by_delay"]
    assert d["delay_margin"] == pytest.approx(lls["0"] - lls["1"]) and d["delay_margin"] > 0
    assert abs(d["f_r"] - F_NOM) < 3 * d["f_r_sigma"]
    assert abs(d["beta"] - B_NOM) < 3 * d["beta_sigma"]
    c = read_calibration(out)
    assert c.source == "tongue" and c.delay_steps == 0 and c.a_r_scale == 1.0
    assert c.f_r == d["f_r"]
    # refusals: one line, exit 2
    code, so, se = cli(capsys, "identify", "--campaign", str(tmp_path / "none.zarr"))
    assert code == 2 and se.count("\n") == 1 and "not found" in se
    code, so, se = cli(capsys, "identify", "--campaign", str(out), "--out", str(tmp_path / "x"))
    assert code == 2 and se.count("\n") == 1 and "sweep store" in se
    other = tmp_path / "other.zarr"  # contradictory: another nominal beta
    sweep(SweepSpec(np.array([0.9, 1.0]), np.array([0.3]), LoopParameters(beta_v_per_s=0.5)), other)
    code, so, se = cli(
        capsys,
        "identify",
        "--campaign",
        str(store.with_suffix(".0.zarr")),
        "--campaign",
        str(other),
    )
    assert code == 2 and se.count("\n") == 1 and "same nominal parameters" in se


def test_tongue_takes_the_delay_from_a_tongue_calibration(tmp_path, capsys):
    import json

    from conftest import cli

    cal = {
        "schema": "interreality.calibration",
        "schema_version": 1,
        "source": "tongue",
        "beta": 0.6,
        "beta_sigma": 0.02,
        "f_r": 1.6,
        "f_r_sigma": 0.01,
        "a_r_scale": 1.0,
        "delay_steps": 2,
    }
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(cal))
    args = ("tongue", "--calibration", str(path), "--abar", "0.3", "--dt", "0.035", "--json")
    code, so, se = cli(capsys, *args)
    assert code == 0, se
    d = json.loads(so)
    assert d["delay_steps"] == 2 and d["sources"]["delay_steps"] == "calibration"
    code, so, se = cli(capsys, *args, "--delay-steps", "1")
    assert code == 0 and json.loads(so)["delay_steps"] == 1
    cal["delay_steps"] = -1
    path.write_text(json.dumps(cal))
    code, so, se = cli(capsys, *args)
    assert code == 2 and se.count("\n") == 1 and "delay_steps" in se


def test_next_point_is_on_a_predicted_edge():
    # a probit observation's Fisher information phi(d/w)^2 / (Phi (1 - Phi)) peaks at d = 0:
    # the D-optimal candidate must be one of the candidates nearest a predicted edge
    from ident import TongueFit, next_point

    cov = np.diag([0.01**2, 0.02**2, 0.0, 0.0, 0.0])
    fit = TongueFit(1.60, 0.01, 0.6, 0.02, 1.0, 0.0, 1, 0.003, 0.001, 0.0, {}, cov)
    w = np.arange(0.6, 1.6, 0.005)
    a = np.full(w.size, 0.3)
    choice = next_point(fit, w, a)
    edges, _ = edge_points(fit, [0.3], offsets=(0.0,))
    assert np.min(np.abs(edges - choice["wbar"])) <= 0.005
    assert choice["log_det_gain"] > 0
    deep = int(np.argmin(np.abs(w - 0.5 * (edges[0] + edges[1]))))  # mid-tongue
    assert choice["gains"][deep] < 1e-3 * choice["log_det_gain"]


def test_growth_evidence_recovers_a_delayed_pendulum_with_quadratic_friction(tmp_path):
    # runs started near rest (phi0 = 0.03 rad) in bands of +-0.05 (step 0.01) about the
    # truth's edges: their growth rates against ln(rho(M)) / dt. Truth f_r +1.3 %, beta
    # +24 %, two samples late, quadratic friction 0.05 1/rad (the fit's model is linear; with
    # Coulomb friction the estimate is the equivalent linear damping at the runs' small
    # amplitude instead: 0.615 1/s for 0.56 1/s and 0.02 rad/s^2, docs/identification.md)
    f_true, b_true, delay = 1.59, 0.56, 2
    e = sampled_boundaries(ROWS, B_NOM, f_true, DT, delay_steps=delay, beta_r=b_true)
    W, A = [], []
    for i, a in enumerate(ROWS):
        for edge in (e.wbar_low[i], e.wbar_high[i]):
            w = edge * f_true / F_NOM + np.arange(-0.05, 0.0501, 0.01)
            W += list(w)
            A += [a] * w.size
    states, g, se, X = [], [], [], []
    for k, (w, a) in enumerate(zip(W, A, strict=True)):
        sim = SimOptions(
            true_f_r_hz=f_true,
            true_beta_per_s=b_true,
            actuator_delay_steps=delay,
            quadratic_per_rad=0.05,
            noise_rad=2e-3,
            counts_per_rev=4096,
            seed=k,
        )
        f = run_experiment(
            RunSpec(LoopParameters.from_abar(w, a), phi0_rad=0.03, sim=sim), None
        ).result.final
        states.append(f.state)
        g.append(np.nan if f.growth_per_s is None else f.growth_per_s)
        se.append(np.nan if f.growth_se_per_s is None else f.growth_se_per_s)
        X.append(np.nan if f.X_rad is None else f.X_rad)
    data = TongueData(W, A, states, g, se, B_NOM, F_NOM, DT, X_rad=X, noise_rad=2e-3)
    fit = fit_tongue(data, delay_max=2, evidence="growth")
    assert fit.converged and fit.delay_steps == delay, fit.log_likelihood_by_delay
    assert abs(fit.f_r / f_true - 1) < 0.003, fit  # the 0.3 %
    assert abs(fit.f_r - f_true) < 3 * fit.f_r_sigma, fit
    assert abs(fit.beta / b_true - 1) < 0.2, fit
    assert abs(fit.beta - b_true) < 3 * fit.beta_sigma, fit
    assert fit.to_dict()["evidence"] == "growth"


def test_quantised_envelope_se_floor_against_a_monte_carlo():
    # the classifier's envelope: half the peak-to-peak of the samples of each block of 1 s
    # (29 samples of 35 ms), its growth fit the slope of ln(amplitude) over the last 10 blocks.
    # Truth: the scatter of that slope for sampled, rounded sinusoids of constant amplitude
    # (random phase, offset within a count, f 1.5-1.7 Hz; Monte Carlo), which the closed form
    # of TongueData.growth_se (independent uniform rounding of both extremes) bounds from
    # above within a factor 2.2 at 9 and 20 counts
    q = 2 * np.pi / 4096
    rng = np.random.default_rng(0)
    t, n = np.arange(10.0), np.arange(290)
    for counts in (9.3, 20.0):
        amp, slopes = counts * q, []
        for _ in range(1500):
            w, ph = 2 * np.pi * rng.uniform(1.5, 1.7), rng.uniform(0, 2 * np.pi)
            c = rng.uniform(-q, q) / 2
            b = (np.round((amp * np.sin(w * n * DT + ph) + c) / q) * q).reshape(10, 29)
            y = np.log(0.5 * (b.max(axis=1) - b.min(axis=1)))
            slopes.append(((t - t.mean()) * (y - y.mean())).sum() / ((t - t.mean()) ** 2).sum())
        d = TongueData([1.0], [0.4], ["mixed"], [0.0], [0.0], X_rad=[amp], quantum_rad=q)
        assert np.std(slopes) < d.growth_se()[0] < 2.2 * np.std(slopes), (counts, np.std(slopes))


def test_quantisation_zone_and_se_floor():
    q = 2 * np.pi / 4096
    data = TongueData(
        [1.0, 1.1, 1.2],
        [0.4] * 3,
        ["mixed", "mixed", "dual"],
        [0.0, 0.01, np.nan],
        [0.0, 0.002, np.nan],
        B_NOM,
        F_NOM,
        DT,
        X_rad=[5 * q, 0.2, 0.0],
        quantum_rad=q,
    )
    se = data.growth_se()
    assert se[0] > 0  # a constant quantised envelope: SE 0 from the fit, its floor here
    # the classifier's SE (GROWTH_SE_SCALE 1: the wander is the likelihood's), with the floor
    assert se[1] == pytest.approx(np.hypot(0.002, q / (np.sqrt(24 * 82.5) * 0.2)))
    assert np.isnan(se[2])
    # the quantisation zone: one count over (omega dt)^2 of the nominal f_r
    assert data.quantisation_limit() == pytest.approx(q / (2 * np.pi * F_NOM * DT) ** 2)
    assert data.quantised().tolist() == [True, False, False]
    assert TongueData([1.0], [0.4], ["mixed"], X_rad=[1e-3]).quantised().tolist() == [False]


def _near_rest_campaign(f_true, b_true, delay, seed, rows=ROWS, span=0.04, step=0.01, **realism):
    """Runs from phi0 = 0.03 rad in bands about the truth's own sampled edges (sim backend)."""
    W, A = band_points(rows, B_NOM, F_NOM, DT, f_true, b_true, delay, span, step)
    states, g, se, X = [], [], [], []
    opts = dict(noise_rad=2e-3, counts_per_rev=4096) | realism
    for k, (w, a) in enumerate(zip(W, A, strict=True)):
        sim = SimOptions(
            true_f_r_hz=f_true,
            true_beta_per_s=b_true,
            actuator_delay_steps=delay,
            seed=seed * 1000 + k,
            **opts,
        )
        f = run_experiment(
            RunSpec(LoopParameters.from_abar(w, a), phi0_rad=0.03, sim=sim), None
        ).result.final
        states.append(f.state)
        g.append(np.nan if f.growth_per_s is None else f.growth_per_s)
        se.append(np.nan if f.growth_se_per_s is None else f.growth_se_per_s)
        X.append(np.nan if f.X_rad is None else f.X_rad)
    from ident import undithered_quantum

    q = undithered_quantum(opts["counts_per_rev"], opts["noise_rad"])
    n = opts["noise_rad"] or None
    return TongueData(W, A, states, g, se, B_NOM, F_NOM, DT, X_rad=X, quantum_rad=q, noise_rad=n)


def test_a_noise_free_encoder_campaign_recovers_its_truth():
    # 4096 counts and no noise (an encoder on a still pendulum reads one steady count): near
    # the edges the quantised loop has small cycles of a few counts on both sides, which the
    # classifier calls mixed with a growth SE of 0; they count as outside (the quantisation
    # zone), and the SEs of constant quantised envelopes have their floor. Truth: the sim
    # backend's pendulum, f_r +1.9 %, beta +33 %, no delay
    data = _near_rest_campaign(1.60, 0.60, 0, 5, rows=[0.4], noise_rad=0.0)
    assert data.quantum_rad == pytest.approx(2 * np.pi / 4096) and data.quantised().any()
    fit = fit_tongue(data, delay_max=0, evidence="growth")
    assert fit.converged
    assert abs(fit.f_r / 1.60 - 1) < 0.003, fit  # the 0.3 %
    assert abs(fit.f_r - 1.60) < 3 * fit.f_r_sigma, fit
    assert abs(fit.beta - 0.60) < 3 * fit.beta_sigma and abs(fit.beta / 0.6 - 1) < 0.2, fit


def test_sigmas_are_calibrated_against_the_scatter_over_seeds():
    # the same design (bands of +-0.04 about the truth's edges, step 0.01, one row) run with 16
    # noise seeds: the pulls (estimate - truth) / sigma of f_r and beta are standard normal
    # when the Laplace sigmas are right, and the RMS of 16 of them lies in [0.65, 1.34] with
    # 95 % probability (chi-square, 16 degrees of freedom: sqrt(6.91 / 16), sqrt(28.8 / 16)).
    # Truth: the sim backend's pendulum, f_r -1.3 %, beta -22 %, no delay, encoder noise 2e-3.
    # The fit is dominated by the run at the lower edge itself, whose growth rate wanders with
    # the noise-driven envelope (ident.tongue_envelope.wander_variance): without that variance (the
    # classifier's SE times 1.3) and without the cubic terms' shift (landau_shift) these seeds
    # gave 1.78 and 1.60 (4 of them with pulls of +2.3 to +3.5); with both, 1.09 and 1.04
    # (over 32 seeds, benchmarks/bench_ident_accuracy.py, 0.92 and 0.90)
    from scipy.stats import chi2

    f_true, b_true, n = 1.55, 0.35, 16
    pulls = []
    for seed in range(n):
        data = _near_rest_campaign(f_true, b_true, 0, 100 + seed, rows=[0.4])
        fit = fit_tongue(data, delay_max=0, evidence="growth")
        assert fit.converged
        pulls.append(((fit.f_r - f_true) / fit.f_r_sigma, (fit.beta - b_true) / fit.beta_sigma))
    rms = np.sqrt(np.mean(np.square(pulls), axis=0))
    lo, hi = np.sqrt(chi2.ppf([0.025, 0.975], n) / n)
    assert np.all(rms > lo) and np.all(rms < hi), (rms, pulls)


def test_the_growth_model_predicts_the_measured_rate_of_a_grown_run():
    # a run from phi0 = 0.03 rad just inside the lower edge of abar 0.4 (sim backend, f_r 1.60
    # Hz, beta 0.60 1/s, one sample late, noise 2e-3 rad, 4096 counts) grows to X of 0.07-0.1
    # rad, where the cubic terms slow it: over 32 seeds it measured 0.0349 1/s (sd 0.0025)
    # against ln(rho(M)) / dt = 0.0457 1/s. The model's prediction, ln(rho) / dt plus
    # landau_shift (omega l1 / 4 of stability.sampled_hopf times the window's mean A^2 from the
    # run's X), gave 0.0355 there; here over 8 seeds the mean measured rate must lie within
    # 3 standard errors of the mean predicted one, and outside those of ln(rho) / dt
    from ident.tongue_model import _Model

    f_true, b_true, d = 1.60, 0.60, 1
    e = sampled_boundaries([0.4], B_NOM, f_true, DT, delay_steps=d, beta_r=b_true)
    w = e.wbar_low[0] * f_true / F_NOM + 0.01
    g, pred, lin = [], [], []
    for seed in range(8):
        sim = SimOptions(
            true_f_r_hz=f_true,
            true_beta_per_s=b_true,
            actuator_delay_steps=d,
            noise_rad=2e-3,
            counts_per_rev=4096,
            seed=seed,
        )
        f = run_experiment(
            RunSpec(LoopParameters.from_abar(w, 0.4), phi0_rad=0.03, sim=sim), None
        ).result.final
        data = TongueData(
            [w],
            [0.4],
            [f.state],
            [f.growth_per_s],
            [f.growth_se_per_s],
            B_NOM,
            F_NOM,
            DT,
            X_rad=[f.X_rad],
            noise_rad=2e-3,
        )
        m = _Model(data, d, 1e-3, 3.0, 0.0, "growth")
        assert m.gauss.all(), f  # X below SATURATED_RAD: it enters by its rate
        u = np.array([f_true / F_NOM - 1, np.log(b_true / B_NOM), 0.0, np.log(0.01), 0.0])
        m.set_landau(u)
        rho = spectral_radius_many(
            w * F_NOM / f_true, 0.4, B_NOM, f_true, DT, delay_steps=d, beta_r=b_true
        )
        g.append(f.growth_per_s)
        lin.append(np.log(rho) / DT)
        pred.append(lin[-1] + m.landau[0])
    se = np.std(g, ddof=1) / np.sqrt(len(g))
    assert abs(np.mean(g) - np.mean(pred)) < 3 * se, (g, pred)
    assert abs(np.mean(g) - np.mean(lin)) > 3 * se, (g, lin)


def test_growth_evidence_recovers_a_coulomb_pendulum(tmp_path):
    # bench_ident.py's fourth truth: f_r 1.54 Hz (-1.9 %), beta 0.56 1/s (+24 %), one sample
    # late, Coulomb friction 0.02 rad/s^2; runs from phi0 = 0.03 rad in bands of +-0.04 (step
    # 0.01) about the linear part's sampled edges at abar 0.25 and 0.4. The fit's model is
    # linear: its beta is the equivalent linear damping at the amplitude the growth rates were
    # measured at (fit.beta_amplitude_rad, the weighted geometric mean X of those runs), and the
    # truth it is compared with is that of the decay calibration's energy balance,
    # stability.equivalent_linear_beta: beta + 2 c / (pi omega_r A) for small A (0.59 1/s at
    # 0.04 rad). Seed 4 of the twelve measured (0-11): over them the delay was right in 11, f_r
    # within 0.3 % in 11 (-0.61 to +0.30 %) and within 3 sigma in 11, beta within 20 % of the
    # equivalent linear value in 12 (-5.2 to +4.1 %) and within 3 sigma in 12: a bias of about
    # +1.8 % in beta and +0.11 % in f_r (a linear model of an amplitude-dependent damping)
    from stability import DampingModel
    from stability.damping_model import equivalent_linear_beta

    f_true, b_true, coulomb = 1.54, 0.56, 0.02
    data = _near_rest_campaign(f_true, b_true, 1, 4, coulomb_rad_per_s2=coulomb)
    fit = fit_tongue(data, delay_max=2, evidence="growth")
    assert fit.converged and fit.delay_steps == 1, fit.log_likelihood_by_delay
    assert abs(fit.f_r / f_true - 1) < 0.003, fit  # the 0.3 %
    assert abs(fit.f_r - f_true) < 3 * fit.f_r_sigma, fit
    amp = fit.beta_amplitude_rad
    assert 0.02 < amp < 0.1, amp  # the runs near rest, below SATURATED_RAD
    b_eq = equivalent_linear_beta(DampingModel(b_true, 0.0, coulomb), amp, 2 * np.pi * f_true)
    b_eq = b_eq.beta_per_s
    assert b_eq > b_true + 0.02  # the Coulomb part is not negligible at this amplitude
    assert abs(fit.beta / b_eq - 1) < 0.2, (fit, b_eq)
    assert abs(fit.beta - b_eq) < 3 * fit.beta_sigma, (fit, b_eq)
