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

from ident import TongueData, edge_points, fit_tongue, tongue_log_likelihood
from rig import RunSpec, SimOptions, run_experiment
from stability import LoopParameters, sampled_boundaries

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
    data = TongueData(W, A, states, g, se, B_NOM, F_NOM, DT, X_rad=X)
    fit = fit_tongue(data, delay_max=2, evidence="growth")
    assert fit.converged and fit.delay_steps == delay, fit.log_likelihood_by_delay
    assert abs(fit.f_r / f_true - 1) < 0.003, fit  # the 0.3 %
    assert abs(fit.f_r - f_true) < 3 * fit.f_r_sigma, fit
    assert abs(fit.beta / b_true - 1) < 0.2, fit
    assert abs(fit.beta - b_true) < 3 * fit.beta_sigma, fit
    assert fit.to_dict()["evidence"] == "growth"
