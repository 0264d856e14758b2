"""The rig loop on the simulated pendulum: pacing, records, safety, final state."""

import json
import math
import os
import signal
import time

import numpy as np
import pandas as pd
import pytest
from conftest import cli_process, steps

from rig import (
    Backend,
    ClassifierConfig,
    LoopConfig,
    RigFault,
    RunRecord,
    RunSpec,
    SimBackend,
    SimOptions,
    classify_series,
    read_record,
    record_decay,
    run_experiment,
    run_loop,
)
from stability import LoopParameters, sampled_boundaries, simulate_loop, spectral_radius

SAMPLES = ["theta_rad", "phi_rad", "fv_rad_s2", "fr_rad_s2", "drive_rad"]


def _run(tmp_path, name, w, a, **kw):
    spec = RunSpec(LoopParameters.from_abar(w, a), **kw)
    return run_experiment(spec, tmp_path / f"{name}.csv")


def test_fast_equals_realtime_bit_for_bit(tmp_path):
    fast = _run(tmp_path, "fast", 0.98, 0.19, duration_s=2.0)
    rt = _run(tmp_path, "rt", 0.98, 0.19, duration_s=2.0, realtime=True, max_overruns=10**6)
    a, b = read_record(fast.record), read_record(rt.record)
    assert a.n_rows == b.n_rows == steps(2.0)
    for c in SAMPLES:
        np.testing.assert_array_equal(a[c], b[c])
    assert np.isnan(a["lateness_s"]).all() and np.isfinite(b["lateness_s"]).all()
    assert fast.result.timing is None and rt.result.timing is not None
    # and both equal the stability package's own loop (the same step code)
    tr = simulate_loop(LoopParameters.from_abar(0.98, 0.19), 57)
    np.testing.assert_array_equal(a["theta_rad"], tr.theta_rad)


def test_paper_fig2_points(tmp_path):
    # Paper, Fig. 2: (0.98, 0.19) mixed reality, (0.72, 0.22) dual reality.
    m = _run(tmp_path, "m", 0.98, 0.19).to_dict()
    d = _run(tmp_path, "d", 0.72, 0.22).to_dict()
    assert m["state"] == "mixed" and m["X"] > 0.5
    assert m["freq_hz"] is not None and 1.0 < m["freq_hz"] < 1.7
    assert m["phase_rad"] is not None and m["corr"] is not None
    assert d["state"] == "dual" and d["X"] < 1e-3
    assert d["freq_hz"] is None


@pytest.mark.parametrize("abar", [0.2, 0.3])
def test_states_against_the_sampled_boundary(tmp_path, abar):
    b = sampled_boundaries([abar], dt=0.035)
    lo, hi = b.wbar_low[0], b.wbar_high[0]
    for w, expect in (
        (lo + 0.05, "mixed"),
        (hi - 0.05, "mixed"),
        (lo - 0.08, "dual"),
        (hi + 0.1, "dual"),
    ):
        assert _run(tmp_path, f"p{w:.3f}", w, abar).to_dict()["state"] == expect, w


def test_slowly_decaying_transient_is_not_mixed(tmp_path):
    b = sampled_boundaries([0.3], dt=0.035)
    w = b.wbar_high[0] + 0.008
    g_lin = math.log(spectral_radius(LoopParameters.from_abar(w, 0.3))) / 0.035
    assert -0.05 < g_lin < -0.005  # it decays, slowly: after 45 s still far above the floor
    d = _run(tmp_path, "slow", w, 0.3).to_dict()
    assert d["X"] > 0.01
    assert d["state"] == "undetermined"
    assert d["growth_per_s"] == pytest.approx(g_lin, rel=0.3)


def test_runaway_detected(tmp_path):
    assert _run(tmp_path, "r", 1.0, 0.6).to_dict()["state"] == "runaway"


def test_too_short_for_x(tmp_path):
    d = _run(tmp_path, "s", 0.98, 0.19, duration_s=10.0).to_dict()
    assert d["state"] is None and d["X"] is None and d["reason"].startswith("too_short")
    d = _run(tmp_path, "s2", 0.98, 0.19, duration_s=26.0).to_dict()
    assert d["state"] is None and d["X"] is not None and "state needs" in d["reason"]


def test_actuator_delay_equals_the_theorys_output_delay(tmp_path):
    # A physical delay of d steps in the sim backend and the loop step's own
    # output delay of d steps are the same loop: identical samples of theta.
    for d in (1, 3):
        o = _run(
            tmp_path, f"d{d}", 0.95, 0.25, duration_s=5.0, sim=SimOptions(actuator_delay_steps=d)
        )
        tr = simulate_loop(LoopParameters.from_abar(0.95, 0.25, delay_steps=d), steps(5.0))
        np.testing.assert_array_equal(read_record(o.record)["theta_rad"], tr.theta_rad)


def test_drive_is_clamped(tmp_path):
    o = _run(tmp_path, "c", 0.98, 0.19, duration_s=10.0, drive_limit_rad=0.05)
    rec = read_record(o.record)
    assert np.abs(rec["drive_rad"]).max() == pytest.approx(0.05)
    assert np.abs(rec["phi_rad"]).max() > 0.05


def test_true_parameters_differ_from_nominal(tmp_path):
    spec = RunSpec(
        LoopParameters(beta_v_per_s=0.45),
        duration_s=30.0,
        sim=SimOptions(true_beta_per_s=0.6, true_f_r_hz=1.5, theta0_rad=0.05),
    )
    o = record_decay(spec, tmp_path / "decay.csv")
    rec = read_record(o.record)
    th, t = rec["theta_rad"], rec["t_s"]
    assert np.isnan(rec["phi_rad"]).all() and (rec["drive_rad"] == 0).all()
    e0 = np.abs(th[(t < 3)]).max()
    e1 = np.abs(th[(t > 20) & (t < 23)]).max()
    assert -math.log(e1 / e0) / 20.0 == pytest.approx(0.6, rel=0.03)
    ups = np.nonzero((th[:-1] <= 0) & (th[1:] > 0))[0]
    f = (len(ups) - 1) / (t[ups[-1]] - t[ups[0]])
    assert f == pytest.approx(math.sqrt(1.5**2 - (0.6 / (2 * math.pi)) ** 2), rel=0.01)


def test_quantised_and_noisy_measurement(tmp_path):
    o = _run(tmp_path, "q", 0.98, 0.19, sim=SimOptions(counts_per_rev=4000, noise_rad=0.0))
    th = read_record(o.record)["theta_rad"]
    q = 2 * math.pi / 4000
    np.testing.assert_allclose(th / q, np.round(th / q), atol=1e-9)
    assert o.to_dict()["floor_rad"] == pytest.approx(2 * q)
    a = _run(tmp_path, "n1", 0.98, 0.19, duration_s=5, sim=SimOptions(noise_rad=1e-3, seed=3))
    b = _run(tmp_path, "n2", 0.98, 0.19, duration_s=5, sim=SimOptions(noise_rad=1e-3, seed=3))
    np.testing.assert_array_equal(
        read_record(a.record)["theta_rad"], read_record(b.record)["theta_rad"]
    )
    assert read_record(a.record).metadata["seed"] == 3


def test_record_opens_with_pandas_and_carries_metadata(tmp_path):
    o = _run(tmp_path, "p", 0.98, 0.19, duration_s=3.0, sim=SimOptions(seed=5))
    df = pd.read_csv(o.record)
    assert list(df.columns)[:3] == ["n", "t_s", "theta_rad"] and len(df) == steps(3.0)
    meta = json.loads((tmp_path / "p.json").read_text())
    for k in (
        "parameters",
        "sources",
        "backend",
        "backend_options",
        "seed",
        "version",
        "start_time",
        "command",
    ):
        assert k in meta
    assert meta["parameters"]["a_v"] == 0.19 and meta["parameters"]["a_r"] == 0.19
    assert meta["complete"] is True and meta["stopped"] == "completed"
    assert meta["safe_state"] is True and meta["final_drive"] == 0.0


class _FailingBackend(SimBackend):
    """A sim backend whose device fails at a given step."""

    def __init__(self, params, fail_at):
        super().__init__(params)
        self.fail_at = fail_at
        self.k = 0
        self.safe_calls = 0

    def _read(self):
        self.k += 1
        if self.k > self.fail_at:
            raise OSError("encoder unplugged")
        return super()._read()

    def _safe(self):
        self.safe_calls += 1
        super()._safe()


def test_fault_leaves_drive_at_zero_and_record_closed(tmp_path):
    p = LoopParameters.from_abar(0.98, 0.19)
    be = _FailingBackend(p, fail_at=40)
    rec = RunRecord(tmp_path / "f.csv", {"kind": "run"})
    with pytest.raises(RigFault, match="encoder unplugged") as ei:
        run_loop(be, p, LoopConfig(200), record=rec, classifier=ClassifierConfig())
    assert be.safe_calls >= 1 and be.last_drive == 0.0 and be.safe_state
    assert ei.value.result.steps == 40
    meta = json.loads((tmp_path / "f.json").read_text())
    assert meta["stopped"] == "fault" and meta["rows"] == 40 and meta["complete"] is False
    assert len(pd.read_csv(tmp_path / "f.csv")) == 40


def _wait_rows(path, n, timeout=30.0):
    t = time.time()
    while time.time() - t < timeout:
        if path.exists() and len(path.read_text().splitlines()) > n:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {n} rows")


def _realtime_run(out):
    """`interreality run` at (0.98, 0.19), 30 s in real time, as a subprocess."""
    return cli_process(
        "run",
        "--wbar",
        "0.98",
        "--abar",
        "0.19",
        "--realtime",
        "--duration",
        "30",
        # a loaded machine makes steps late; these tests are about signals and the
        # record, so lateness must not stop the run first
        "--max-overruns",
        "1000000",
        "--out",
        str(out),
    )


@pytest.mark.slow
def test_record_survives_sigkill(tmp_path):
    out = tmp_path / "k.csv"
    proc = _realtime_run(out)
    _wait_rows(out, 30)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    df = pd.read_csv(out)
    assert len(df) >= 30 and df.notna()[["theta_rad", "phi_rad"]].all().all()
    assert json.loads((tmp_path / "k.json").read_text())["complete"] is False
    tr = simulate_loop(LoopParameters.from_abar(0.98, 0.19), len(df))
    np.testing.assert_array_equal(df["theta_rad"].to_numpy(), tr.theta_rad)


@pytest.mark.slow
def test_ctrl_c_gives_safe_state_and_closed_record(tmp_path):
    out = tmp_path / "i.csv"
    proc = _realtime_run(out)
    _wait_rows(out, 20)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 130
    assert "interrupted" in err and "record kept" in err and "Traceback" not in err
    meta = json.loads((tmp_path / "i.json").read_text())
    assert meta["stopped"] == "interrupted" and meta["safe_state"] is True
    assert meta["final_drive"] == 0.0 and meta["rows"] == len(pd.read_csv(out)) >= 20


def test_classifier_stream_equals_series():
    tr = simulate_loop(LoopParameters.from_abar(0.98, 0.19), steps(45))
    r = classify_series(tr.theta_rad, tr.phi_rad, ClassifierConfig())
    assert r.state == "mixed" and r.X_rad == pytest.approx(np.abs(tr.theta_rad[715:]).max())


def test_backend_interface_is_a_template():
    class Minimal(Backend):
        name = "minimal"

    b = Minimal()
    with pytest.raises(NotImplementedError):
        b.open(dt_s=0.035)


def test_a_library_run_leaves_nothing_on_disk_unless_asked(tmp_path, monkeypatch):
    import tempfile

    from rig import default_record_path

    cwd = os.getcwd()
    work, tmp = tmp_path / "work", tmp_path / "tmp"
    work.mkdir()
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    os.chdir(work)
    try:
        spec = RunSpec(LoopParameters.from_abar(0.98, 0.19), duration_s=1.0)
        o = run_experiment(spec)
        assert o.record is None and list(work.iterdir()) == []
        assert list(tmp.iterdir()) == []  # its temporary folder is gone
        # the samples are the same as a recorded run's, bit for bit
        kept = run_experiment(spec, default_record_path("run"))
        assert kept.record.startswith("runs/") and kept.record.endswith("-run.csv")
        for col in ("theta_rad", "phi_rad", "drive_rad"):
            np.testing.assert_array_equal(o.data[col], read_record(kept.record)[col])
        assert o.data.n_rows == round(1.0 / 0.035) and o.to_dict()["record"] is None
    finally:
        os.chdir(cwd)


def test_release_time_of_a_hand_held_start(tmp_path):
    from stability.records import release_time

    rec = RunRecord(tmp_path / "h.csv", {})
    q = 2 * math.pi / 4096
    for n in range(60):
        th = 0.3 if n < 20 else 0.3 * math.cos(2 * math.pi * 1.57 * (n - 19) * 0.035)
        rec.append(n, n * 0.035, q * round(th / q), float("nan"), float("nan"), 0.0, 0.0)
    rec.close({"stopped": "completed"})
    d = read_record(tmp_path / "h.csv")
    assert release_time(d["t_s"], d["theta_rad"], q) == pytest.approx(19 * 0.035)  # last held


def test_run_spec_holds_one_loop_config():
    # RunSpec's constructor (positional, as the commands call it) fills one LoopConfig,
    # which the loop receives as it is: nothing of it copied, nothing dropped
    spec = RunSpec(LoopParameters(), 10.0, 0.2, "sim", None, True, 0.5, 7, {}, rt_priority=0)
    want = LoopConfig(steps(10.0), 0.2, True, 0.5, 7, rt_priority=0)
    assert spec.loop == want and spec.loop_config() is spec.loop
    assert (spec.n_steps, spec.phi0_rad, spec.realtime) == (steps(10.0), 0.2, True)
    assert (spec.drive_limit_rad, spec.max_overruns, spec.rt_priority) == (0.5, 7, 0)
    # a LoopConfig given whole: its step count follows the duration, a field given wins
    other = RunSpec(LoopParameters(), 1.0, loop=want, max_overruns=3)
    assert other.loop == LoopConfig(steps(1.0), 0.2, True, 0.5, 3, rt_priority=0)
    decay = spec.loop_config(zero_drive=True)
    assert decay.zero_drive and decay.phi0_rad == 0.0 and decay.rt_priority == 0
    with pytest.raises(ValueError, match="max-overruns"):
        RunSpec(LoopParameters(), max_overruns=-1)  # checked when the spec is made
