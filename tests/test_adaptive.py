"""Adaptive campaigns (rig.adaptive_campaign) and `identify --adaptive`.

The truth of the resume test is the same campaign run without interruption
(the sim backend's runs are deterministic: run k is seeded seed + k); the
truth of the identification is the simulated pendulum's (the emulator's
--fr and --beta, the sim backend's --true-fr and --true-beta).
"""

import json
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from conftest import emulator

from rig import (
    AdaptiveChoice,
    AdaptiveSpec,
    SimOptions,
    adaptive_campaign,
    is_adaptive_campaign,
    read_adaptive,
)
from stability import LoopParameters

#: a scripted chooser's points: two rows across the paper's tongue (abar 0.25 and 0.4)
POINTS = [(0.8, 0.25), (1.0, 0.25), (1.3, 0.25), (0.7, 0.4), (1.1, 0.4), (1.7, 0.4)]
SIM = SimOptions(true_f_r_hz=1.6, noise_rad=2e-3, counts_per_rev=4096, seed=11)


def _spec(budget=6, duration=300.0):  # 6 = len(POINTS)
    return AdaptiveSpec(LoopParameters(), "sim", budget, duration, 0.03, 1.0, SIM)


def scripted(runs, remaining):
    """Next point of POINTS; stop (targets) after the last."""
    k = len(runs)
    if k >= len(POINTS):
        return AdaptiveChoice(None, None, {"seen": k}, stop=True)
    return AdaptiveChoice(*POINTS[k], {"seen": k})


def test_resume_after_sigkill_equals_uninterrupted(tmp_path):
    out = tmp_path / "killed"
    # runs of 300 s model time (about half a second each) so that the kill lands in a run
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(__file__.rsplit("/", 1)[0])!r})
        from test_adaptive import _spec, scripted
        from rig import adaptive_campaign
        adaptive_campaign(_spec(), scripted, {str(out)!r})
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    journal = out / "journal.jsonl"
    t = time.time()
    while time.time() - t < 120:
        if journal.exists() and journal.read_text().count('"event": "choice"') >= 3:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    before = read_adaptive(out)
    assert 0 < len(before.runs) < len(POINTS) and before.stop is None
    res = adaptive_campaign(_spec(), scripted, out, resume=True)
    assert res.stopped == "targets"
    assert res.runs_made == len(POINTS) - len(before.runs)
    whole = adaptive_campaign(_spec(), scripted, tmp_path / "whole")
    got = read_adaptive(out)
    assert [c["index"] for c in got.choices] == list(range(len(POINTS)))
    assert [(r.wbar, r.abar) for r in got.runs] == POINTS
    for a, b in zip(got.runs, whole.runs, strict=True):
        assert a.state == b.state and a.X_rad == b.X_rad and a.growth_per_s == b.growth_per_s
    assert got.stop["reason"] == "targets" and got.stop["update"] == {"seen": len(POINTS)}
    # no record of the killed session is left incomplete
    for r in got.runs:
        assert json.loads(open(r.record.replace(".csv", ".json")).read())["complete"]
    # a campaign of another identity is refused, one that ended is left as it was
    with pytest.raises(ValueError, match="differs in duration"):
        adaptive_campaign(_spec(duration=100.0), scripted, out, resume=True)
    again = adaptive_campaign(_spec(), scripted, out, resume=True)
    assert again.runs_made == 0 and len(again.runs) == len(POINTS)


def test_budget_stops_and_existing_folders_are_kept(tmp_path):
    out = tmp_path / "c"
    res = adaptive_campaign(_spec(budget=2, duration=30.0), scripted, out)
    assert res.stopped == "budget" and res.runs_made == 2 and is_adaptive_campaign(out)
    with pytest.raises(FileExistsError, match="--force"):
        adaptive_campaign(_spec(budget=2, duration=30.0), scripted, out)
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(FileExistsError, match="not an adaptive campaign"):
        adaptive_campaign(_spec(budget=2, duration=30.0), scripted, other, force=True)

    def bad(runs, remaining):
        return AdaptiveChoice(float("nan"), 0.3)

    with pytest.raises(ValueError, match="chooser: expected a point"):
        adaptive_campaign(_spec(budget=2, duration=30.0), bad, tmp_path / "bad")


def test_true_ar_is_the_simulated_levers():
    # the sim backend's pendulum feels a_r,true: a run with a_r = 0 in the nominal parameters
    # and true_a_r > 0 moves the real pendulum; with true_a_r = 0 it would not
    from rig import RunSpec, run_experiment

    p = LoopParameters(wbar=1.0, a_v=0.3, a_r=1e-9)
    still = run_experiment(RunSpec(p, 30.0, 0.3), None).result.final.X_rad
    moved = run_experiment(RunSpec(p, 30.0, 0.3, sim=SimOptions(true_a_r=0.3)), None)
    assert moved.result.final.X_rad > 100 * max(still or 0.0, 1e-6)
    with pytest.raises(ValueError, match="true-ar"):
        SimOptions(true_a_r=-1.0)


def _cli(capsys, *args):
    from conftest import cli

    return cli(capsys, *args)


def test_identify_refusals_one_line(capsys, tmp_path):
    cases = [
        (("identify",), "--campaign: expected at least one"),
        (("identify", "--adaptive"), "--budget: expected"),
        (("identify", "--adaptive", "--budget", "0"), "--budget: expected a whole number >= 1"),
        (("identify", "--adaptive", "--budget", "3", "--backend", "usb"), "backend: expected"),
        (
            (
                "identify",
                "--adaptive",
                "--budget",
                "3",
                "--backend",
                "serial:/dev/null",
                "--noise",
                "0.01",
            ),
            "realism flags",
        ),
        (("identify", "--campaign", "x.zarr", "--budget", "3"), "--budget: applies with"),
        (("identify", "--adaptive", "--budget", "3", "--resume"), "--resume: expected"),
        (("identify", "--adaptive", "--budget", "3", "--abar", "0.01"), "--abar: abar = 0.01"),
    ]
    for args, want in cases:
        code, so, se = _cli(capsys, *args)
        assert code == 2 and se.count("\n") == 1 and want in se, (args, se)
    # a decay calibration that is a tongue calibration: contradictory files
    cal = tmp_path / "t.json"
    cal.write_text(
        json.dumps(
            {
                "schema": "interreality.calibration",
                "schema_version": 1,
                "source": "tongue",
                "beta": 0.6,
                "beta_sigma": 0.02,
                "f_r": 1.6,
                "f_r_sigma": 0.01,
            }
        )
    )
    out = tmp_path / "c"
    adaptive_campaign(_spec(duration=45.0), scripted, out)
    code, so, se = _cli(
        capsys,
        "identify",
        "--campaign",
        str(out),
        "--decay-calibration",
        str(cal),
        "--delay-max",
        "0",
        "--out",
        str(tmp_path / "o.json"),
    )
    assert code == 2 and se.count("\n") == 1 and "expected a decay calibration" in se, se


@pytest.mark.slow
def test_adaptive_identification_through_the_emulator_reaches_its_target(capsys, tmp_path):
    # the emulated pendulum: f_r 1.60 Hz and beta 0.60 1/s against the nominal 1.57 and 0.45
    # (+1.9 %, +33 %), no actuator delay, a 16384-count encoder without noise (a 4096-line
    # quadrature encoder; runs near the edges that end in the quantiser's small cycles are
    # censored: the quantisation zone, A_q = 3.2 mrad), at 32 times real time (a reply is late
    # only after the real device's 35 ms). Two rows (abar 0.25 and 0.4), delay 0 tried: 6 seed
    # runs, then (the fit takes over once every edge is bracketed, and every edge needs a run
    # near it that entered by its rate or, in the quantisation zone, as a censored one)
    # D-optimal runs until sigma(f_r) <= 0.0032 Hz (0.2 %). Measured: 15 runs, f_r 1.5985 +-
    # 0.0012 Hz (-0.095 %, z -1.23), beta 0.595 +- 0.004 (-0.9 %, z -1.22), 45 s at load 9.
    # With the rig's default 4096 counts (A_q = 12.9 mrad) the runs near the edges end
    # censored, the design's stop never comes and the campaign ends on its budget: 48 runs,
    # f_r +0.09 % (z +1.03), beta +1.5 % (z +1.95), 124 s (docs/identification.md).
    # Asserted: the f_r within 0.3 % and 3 sigma, beta within 20 % and 3 sigma
    from rig import RigDescription, write_rig

    rig = write_rig(RigDescription(counts_per_rev=16384), tmp_path / "rig.toml")
    emu = emulator("--speed", "32", "--rig", rig, "--fr", "1.6", "--beta", "0.6", "--seed", "3")
    port = emu.path
    try:
        code, so, se = _cli(
            capsys,
            "identify",
            "--adaptive",
            "--budget",
            "32",
            "--backend",
            f"serial:{port}",
            "--rig",
            str(rig),
            "--max-overruns",
            "160",  # rig.late_reply_limit(32)
            "--abar",
            "0.25:0.4:2",
            "--delay-max",
            "0",
            "--target-sigma-fr",
            "0.0032",
            "--campaign-out",
            str(tmp_path / "c"),
            "--out",
            str(tmp_path / "cal.json"),
            "--json",
        )
        assert code == 0, se
        d = json.loads(so)
        assert d["stopped"] == "targets" and d["runs_made"] <= 32, d
        assert d["f_r_sigma"] <= 0.0032 and d["delay_steps"] == 0
        assert abs(d["f_r"] / 1.6 - 1) < 0.003 and abs(d["f_r"] - 1.6) < 3 * d["f_r_sigma"], d
        assert abs(d["beta"] / 0.6 - 1) < 0.2 and abs(d["beta"] - 0.6) < 3 * d["beta_sigma"], d
        assert d["sources"]["adaptive"] == str(tmp_path / "c")
        assert np.isfinite(d["log_likelihood"])
    finally:
        emu.stop()


def test_identify_adaptive_on_the_sim_backend_with_a_decay_cross_check(capsys, tmp_path):
    # one row (abar 0.4), budget 9: 3 seed runs and 6 bisections, then the fit (delay 0 only);
    # truth f_r 1.60 Hz, beta 0.60 1/s; the decay calibration says 1.6 +- 0.002 Hz and
    # 0.58 +- 0.01 1/s, so agreement_sigmas is (tongue - decay) / the combined sigma
    dec = tmp_path / "decay.json"
    dec.write_text(
        json.dumps(
            {
                "schema": "interreality.calibration",
                "schema_version": 1,
                "source": "decay",
                "beta": 0.58,
                "beta_sigma": 0.01,
                "f_r": 1.6,
                "f_r_sigma": 0.002,
            }
        )
    )
    args = (
        "identify",
        "--adaptive",
        "--budget",
        "9",
        "--abar",
        "0.4",
        "--delay-max",
        "0",
        "--true-fr",
        "1.6",
        "--true-beta",
        "0.6",
        "--noise",
        "0.002",
        "--seed",
        "2",
        "--campaign-out",
        str(tmp_path / "c"),
        "--decay-calibration",
        str(dec),
        "--json",
    )
    code, so, se = _cli(capsys, *args, "--out", str(tmp_path / "cal.json"))
    assert code == 0, se
    d = json.loads(so)
    assert d["runs_made"] == 9 and d["stopped"] == "budget" and d["runs_used"] == 9
    assert d["decay_calibration"]["f_r"] == 1.6 and d["decay_calibration"]["beta_sigma"] == 0.01
    z = (d["f_r"] - 1.6) / np.hypot(d["f_r_sigma"], 0.002)
    assert d["agreement_sigmas"]["f_r"] == pytest.approx(z)
    assert d["sources"]["adaptive"] == str(tmp_path / "c")
    # the folder is an input like a sweep store; resuming a finished campaign makes no run
    code, so2, se = _cli(capsys, *args, "--resume", "--out", str(tmp_path / "cal2.json"))
    assert code == 0, se
    d2 = json.loads(so2)
    # the same maximum: the resumed design fits from its starting grid, the first from its
    # chain of warm starts (the fit takes over once the edges are bracketed), equal to well
    # within a thousandth of a sigma (Newton stops at a gain in ln L below 1e-9)
    assert d2["runs_made"] == 0
    assert d2["f_r"] == pytest.approx(d["f_r"], abs=1e-3 * d["f_r_sigma"])
    code, so3, se = _cli(
        capsys,
        "identify",
        "--campaign",
        str(tmp_path / "c"),
        "--delay-max",
        "0",
        "--evidence",
        "growth",
        "--out",
        str(tmp_path / "cal3.json"),
        "--json",
    )
    assert code == 0 and json.loads(so3)["runs_used"] == 9, se
    # the same folder again without --resume or --force is refused, nothing lost
    code, _, se = _cli(capsys, *args, "--out", str(tmp_path / "cal4.json"))
    assert code == 2 and se.count("\n") == 1 and "--resume" in se
    assert len(read_adaptive(tmp_path / "c").runs) == 9


def test_a_record_whose_state_is_no_state_is_refused(tmp_path, capsys):
    # a sidecar edited by hand: its final state must be one of stability.STATES (an
    # unknown label was read as undetermined by the identification)
    from conftest import cli

    out = tmp_path / "c"
    adaptive_campaign(_spec(budget=2, duration=45.0), scripted, out)
    side = sorted((out / "runs").glob("*.json"))[0]
    meta = json.loads(side.read_text())
    meta["final_state"]["state"] = "locked"
    side.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"run-0000.json: state 'locked'; expected one of dual"):
        read_adaptive(out)
    code, _, err = cli(capsys, "identify", "--campaign", str(out), "--out", str(tmp_path / "i"))
    assert code == 2 and err.count("\n") == 1 and "state 'locked'" in err
