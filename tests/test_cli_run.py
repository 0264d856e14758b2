"""`interreality run` and `record-decay`: JSON contract and bad-input table."""

import json

import pandas as pd
import pytest
from conftest import cli as run
from conftest import steps


def test_run_json_contract(capsys, tmp_path):
    out = tmp_path / "r.csv"
    code, so, _ = run(
        capsys,
        "run",
        "--wbar",
        "0.98",
        "--abar",
        "0.19",
        "--ar",
        "0.1",
        "--out",
        str(out),
        "--plot",
        str(tmp_path / "r.png"),
        "--json",
    )
    assert code == 0
    d = json.loads(so)
    for k in (
        "state",
        "X",
        "wbar",
        "abar",
        "a_v",
        "a_r",
        "steps",
        "theta_final",
        "phi_final",
        "freq_hz",
        "phase_rad",
        "corr",
        "record",
        "timing",
    ):
        assert k in d
    assert d["state"] == "mixed" and d["steps"] == steps(45) and d["timing"] is None
    assert d["a_r"] == 0.1 and d["a_v"] == pytest.approx(0.19**2 / 0.1)
    assert d["sources"]["a_r"] == "flag" and d["sources"]["beta"] == "default"
    assert d["record"] == str(out) and len(pd.read_csv(out)) == steps(45)
    assert (tmp_path / "r.png").stat().st_size > 1000


def test_run_realtime_timing_fields(capsys, tmp_path):
    code, so, _ = run(
        capsys,
        "run",
        "--wbar",
        "1",
        "--abar",
        "0.2",
        "--realtime",
        "--duration",
        "1",
        "--max-overruns",
        "1000000",
        "--out",
        str(tmp_path / "t.csv"),
        "--json",
    )
    assert code == 0
    t = json.loads(so)["timing"]
    assert set(t) >= {"lateness_p50_s", "lateness_p99_s", "lateness_max_s", "overruns", "drift_s"}


def test_record_decay(capsys, tmp_path):
    out = tmp_path / "d.csv"
    code, so, _ = run(
        capsys,
        "record-decay",
        "--theta0",
        "0.2",
        "--duration",
        "20",
        "--counts-per-rev",
        "4000",
        "--true-beta",
        "0.5",
        "--out",
        str(out),
        "--json",
    )
    assert code == 0
    d = json.loads(so)
    assert d["steps"] == steps(20) and d["record"] == str(out)
    df = pd.read_csv(out)
    assert df["theta_rad"].iloc[0] == pytest.approx(0.2, abs=2e-3) and df["phi_rad"].isna().all()
    meta = json.loads((tmp_path / "d.json").read_text())
    assert meta["kind"] == "decay" and meta["backend_options"]["true_beta_per_s"] == 0.5


def test_human_summary(capsys, tmp_path):
    code, so, _ = run(
        capsys, "run", "--wbar", "0.72", "--abar", "0.22", "--out", str(tmp_path / "h.csv")
    )
    assert code == 0 and "state: dual" in so and "record:" in so


BAD = [
    (["--abar", "0.2"], 2, "--wbar: expected a value, found nothing (required)"),
    (["--wbar", "-1", "--abar", "0.2"], 2, "--wbar: expected a number > 0"),
    (["--wbar", "1"], 2, "abar: expected abar, or both av and ar"),
    (["--wbar", "1", "--abar", "-0.2"], 2, "--abar: expected a number >= 0"),
    (["--wbar", "1", "--abar", "0.2", "--av", "0.1", "--ar", "0.1"], 2, "expected abar^2 = av*ar"),
    (
        ["--wbar", "1", "--abar", "0.2", "--backend", "usb"],
        2,
        "--backend: expected sim or serial:PORT",
    ),
    (["--wbar", "1", "--abar", "0.2", "--duration", "0"], 2, "--duration: expected a number > 0"),
    (["--wbar", "1", "--abar", "0.2", "--dt", "0.5"], 2, "--dt: expected at most a quarter"),
    (
        ["--wbar", "1", "--abar", "0.2", "--counts-per-rev", "2"],
        2,
        "--counts-per-rev: expected a whole number >= 4",
    ),
    (["--wbar", "1", "--abar", "0.2", "--noise", "-1"], 2, "--noise: expected a number >= 0"),
    (
        ["--wbar", "1", "--abar", "0.2", "--drive-limit", "0"],
        2,
        "--drive-limit: expected a number > 0",
    ),
    (
        ["--wbar", "1", "--abar", "0.2", "--actuator-delay", "0.5"],
        2,
        "--actuator-delay: expected a whole number",
    ),
    (["--wbar", "1", "--abar", "0.2", "--seed", "x"], 2, "--seed: expected a number"),
    (["--wbar", "1", "--abar", "0.2", "--out", "/dev/null/r.csv"], 2, "is not a folder"),
    (
        ["--wbar", "1", "--abar", "0.2", "--out", "r.txt"],
        2,
        "--out: expected a file ending in .csv",
    ),
]


@pytest.mark.parametrize("args,status,message", BAD)
def test_bad_input_table(capsys, args, status, message):
    code, so, err = run(capsys, "run", *args)
    assert code == status and so == ""
    assert message in err and len(err.strip().splitlines()) == 1


def test_existing_record_needs_force(capsys, tmp_path):
    out = tmp_path / "e.csv"
    args = ["run", "--wbar", "1", "--abar", "0.2", "--duration", "1", "--out", str(out)]
    assert run(capsys, *args)[0] == 0
    code, _, err = run(capsys, *args)
    assert code == 2 and "exists" in err and "--force" in err
    assert len(pd.read_csv(out)) == steps(1)  # the earlier record is untouched
    assert run(capsys, *args, "--force")[0] == 0


def test_decay_bad_theta0(capsys):
    code, _, err = run(capsys, "record-decay", "--theta0", "4")
    assert code == 2 and "--theta0: expected |theta0| < pi" in err


@pytest.mark.parametrize("priority", [0, 10])
def test_run_rt_priority_reaches_the_loop(capsys, tmp_path, priority):
    # --rt-priority 0 means "do not ask for SCHED_FIFO": the loop must run under the
    # normal scheduler. With 10 it asks, and gets it where the OS permits (root here).
    import os

    code, so, _ = run(
        capsys,
        "run",
        "--wbar",
        "1",
        "--abar",
        "0.2",
        "--realtime",
        "--duration",
        "0.2",
        "--max-overruns",
        "1000000",
        "--rt-priority",
        str(priority),
        "--out",
        str(tmp_path / "p.csv"),
        "--json",
    )
    assert code == 0
    d = json.loads(so)
    if priority == 0:
        assert d["timing"]["scheduler"] == "other"
    elif os.geteuid() == 0:  # SCHED_FIFO is permitted to root (as in CI)
        assert d["timing"]["scheduler"] == "fifo"
