"""The calibrated theory of the report (`reports.calibrated`): which damping, which delay."""

import json
import math

import pytest

from reports.calibrated import calibrated_theory, linear_damping, rig_delay
from stability import DampingModel, equivalent_linear_beta, read_calibration


def _calibration(tmp_path, model, quadratic=0.0, coulomb=0.0, delay=None):
    d = {
        "schema": "interreality.calibration",
        "schema_version": 1,
        "beta": 0.48,
        "beta_sigma": 0.01,
        "f_r": 1.55,
        "f_r_sigma": 0.001,
        "damping_model": model,
        "damping_coefficients": {"quadratic_per_rad": quadratic, "coulomb_rad_per_s2": coulomb},
        "equivalent_linear_damping": {"beta_per_s": 0.5, "amplitude_rad": 0.3},
    }
    if delay is not None:
        d["delay_steps"] = delay
    p = tmp_path / f"{model}.json"
    p.write_text(json.dumps(d))
    return read_calibration(p)


def test_linear_damping_says_which_part_of_a_nonlinear_model_the_theory_uses(tmp_path):
    # the theory's beta_r is the linear part (the small-amplitude limit of the equivalent
    # linear damping, which is what a linear analysis of the rest state sees); the
    # equivalent at the calibration's 0.3 rad is stated beside it
    w0 = 2 * math.pi * 1.55
    lin = linear_damping(_calibration(tmp_path, "linear"))
    assert lin.damping.beta_per_s == 0.48 and lin.linear_theory_applies
    assert lin.terms_used == ("linear",) and lin.not_applicable == ()
    q = linear_damping(_calibration(tmp_path, "quadratic", quadratic=0.05))
    eq = equivalent_linear_beta(DampingModel(0.48, 0.05, 0.0), 0.3, w0)
    assert q.damping.beta_per_s == eq.small_amplitude_limit_per_s == 0.48
    assert q.not_applicable == ("quadratic",) and q.linear_theory_applies
    assert q.equivalent.beta_per_s == pytest.approx(eq.beta_per_s)
    # Coulomb friction: no linearisation; flagged, the equivalent at 0.3 rad beside it
    c = linear_damping(_calibration(tmp_path, "coulomb", coulomb=0.01))
    eqc = equivalent_linear_beta(DampingModel(0.48, 0.0, 0.01), 0.3, w0)
    assert not c.linear_theory_applies and c.not_applicable == ("coulomb",)
    assert c.equivalent.beta_per_s == pytest.approx(eqc.beta_per_s)
    assert c.equivalent.beta_per_s > 0.48
    # harmonic balance for small A: beta + 2 c / (pi omega0 A) (Den Hartog, sec. 2.15)
    assert c.equivalent.beta_per_s == pytest.approx(
        0.48 + 2 * 0.01 / (math.pi * w0 * 0.3), rel=2e-2
    )
    d = c.to_dict()
    assert d["coulomb_rad_per_s2"] == 0.01 and "does not apply" in d["used"]


def test_the_rig_delay_comes_from_the_emulator_check_rig_or_the_calibration(tmp_path):
    from reports.emulated import EmulatedRig
    from rig import RigDescription

    emu = EmulatedRig()
    assert rig_delay(emulated=emu).to_dict()["steps"] == emu.actuator_delay_steps
    measured = RigDescription(bringup={"delay_steps": 2, "latency_p50_s": 0.05})
    d = rig_delay(rig=measured, rig_path="rig.toml")
    assert (d.steps, d.source) == (2, "check-rig")
    runs = [("run.csv", {"rig": {"bringup": {"delay_steps": 3}}})]
    assert rig_delay(runs=runs).steps == 3
    cal = _calibration(tmp_path, "linear", delay=4)
    assert rig_delay(calib=cal).to_dict() == {
        "steps": 4,
        "source": "calibration",
        "detail": "identified from the tongue",
    }
    assert rig_delay(rig=RigDescription()).source == "none"


def test_calibrated_theory_uses_the_delay_and_damping_it_states(tmp_path):
    from stability import sampled_boundaries

    cal = _calibration(tmp_path, "coulomb", coulomb=0.01)
    prm = {"beta": 0.45, "f_r": 1.57, "dt": 0.035}
    delay = rig_delay(rig=None, runs=[("r", {"rig": {"bringup": {"delay_steps": 1}}})])
    tc, gaps = calibrated_theory(prm, cal, delay, [0.3], [{"abar": 0.3, "wbar_low": 0.75}])
    ref = sampled_boundaries([0.3], 0.45, 1.55, 0.035, delay_steps=1, beta_r=0.48)
    assert tc["boundaries"][0]["wbar_low"] == pytest.approx(ref.wbar_low[0] * 1.55 / 1.57)
    assert tc["delay"]["source"] == "check-rig" and tc["beta_r"] == 0.48
    assert tc["damping"]["not_applicable"] == ["coulomb"]
    assert not tc["damping"]["linear_theory_applies"]
    nom = sampled_boundaries([0.3], 0.45, 1.57, 0.035)
    assert gaps["experiment_vs_nominal"] == {
        "max": pytest.approx(abs(0.75 - nom.wbar_low[0])),
        "median": pytest.approx(abs(0.75 - nom.wbar_low[0])),
        "n": 1,
    }
    assert calibrated_theory(prm, None, delay, [0.3], [])[0] is None
