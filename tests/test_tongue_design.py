"""The adaptive design of tongue identification (ident.TongueDesign, ident.tongue_rows).

Truths: the tongue is one interval in wbar on each row (the sampled-data edges of
`stability.sampled_edges_many`), so a point between two runs inside is inside and a point
beyond a run outside is outside; the simulated pendulum's own parameters (the sim backend's
--true-fr, --true-beta, --actuator-delay) for the campaigns.
"""

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from conftest import cli, cli_argv

from ident import TongueDesign
from ident.tongue_rows import known_points, row_edges, widen_point

NOMINAL = (0.45, 1.57, 0.035)  # beta [1/s], f_r [Hz], dt [s]: the paper's virtual pendulum


def test_known_points_follow_from_one_interval_a_row():
    # row 0.25: outside at 0.70, inside at 0.80, 1.00, 1.20, outside at 1.30 (all settled)
    w = np.array([0.70, 0.80, 1.00, 1.20, 1.30])
    a = np.full(5, 0.25)
    ins = np.array([False, True, True, True, False])
    ok = np.ones(5, bool)
    e = row_edges(w, a, ins, ok, [0.25, 0.4])
    assert e[0].low == (0.70, 0.80) and e[0].high == (1.30, 1.20) and not e[1].has_inside
    cw = np.array([0.65, 0.75, 0.90, 1.2005, 1.25, 1.35, 0.90])
    ca = np.array([0.25] * 6 + [0.4])
    got = known_points(cw, ca, w, a, ins, ok, gap=0.002)
    # beyond the outside run, unknown in the bracket, between insides, a repeat, unknown in
    # the bracket, beyond the outside run; the other row has no run: nothing known there
    assert got.tolist() == [True, False, True, True, False, True, False]
    # an unsettled run (an undetermined rate near zero) makes no bracket
    ok2 = ok.copy()
    ok2[4] = False
    assert row_edges(w, a, ins, ok2, [0.25])[0].high is None


def test_widening_steps_grow_geometrically_within_the_range():
    w = np.array([0.7, 1.0, 1.4])
    ins = np.array([False, True, True])
    (r,) = row_edges(w, np.full(3, 0.25), ins, np.ones(3, bool), [0.25])
    assert r.high is None and r.low is not None
    # the k-th widening run of a side: step0 2^k beyond the outermost run
    assert widen_point(r, "high", 1.4, 0) == pytest.approx(1.45)
    assert widen_point(r, "high", 1.3, 2) == pytest.approx(1.6)
    # clipped to the allowed range; at its end, no run (the edge lies beyond)
    (r2,) = row_edges([0.7, 2.9], [0.25, 0.25], [False, True], [True, True], [0.25])
    assert widen_point(r2, "high", 1.4, 3, w_hi=3.0) == pytest.approx(3.0)
    (r3,) = row_edges([0.7, 3.0], [0.25, 0.25], [False, True], [True, True], [0.25])
    assert widen_point(r3, "high", 1.4, 4, w_hi=3.0) is None


def _seed_runs(design, inside_high_row0):
    """The six seeds' outcomes: outer runs dual, middles mixed and grown (X 1 rad: by label)."""
    w, a, st = [], [], []
    for k, (wb, ab) in enumerate(design.seed):
        w.append(wb)
        a.append(ab)
        st.append("mixed" if k % 3 == 1 or (k == 2 and inside_high_row0) else "dual")
    return w, a, st


def _step(design, w, a, st, remaining=10):
    n = len(w)
    return design.step(
        w,
        a,
        st,
        np.full(n, np.nan),
        np.full(n, np.nan),
        remaining,
        np.where(np.array(st) == "mixed", 1.0, 0.005),
    )


def test_a_row_whose_outer_run_is_inside_is_widened_and_reported_when_the_budget_ends():
    d = TongueDesign(*NOMINAL)
    w, a, st = _seed_runs(d, inside_high_row0=True)
    s1 = _step(d, w, a, st)
    hi = d.seed[2][0]
    assert s1.phase == "widen" and s1.abar == pytest.approx(0.25)
    assert s1.wbar == pytest.approx(hi + 0.05) and s1.unbracketed == ((0.25, "high"),)
    s2 = _step(d, w + [s1.wbar], a + [0.25], st + ["mixed"])
    assert s2.phase == "widen" and s2.wbar == pytest.approx(hi + 0.05 + 0.10)
    # the budget spent with that edge still unbracketed: no stop, and the result says so
    s3 = _step(d, w + [s1.wbar, s2.wbar], a + [0.25] * 2, st + ["mixed"] * 2, remaining=0)
    assert s3.phase == "final" and not s3.stop and (0.25, "high") in s3.unbracketed
    assert s3.to_dict()["unbracketed"] == [[0.25, "high"]]
    # a dual run beyond brackets the edge: no widening any more
    s4 = _step(d, w + [s1.wbar, s2.wbar, hi + 0.35], a + [0.25] * 3, st + ["mixed"] * 2 + ["dual"])
    assert s4.phase != "widen" and s4.unbracketed == ()


def _campaign(truth, out, budget, seed):
    f, b, delay = truth
    return (
        "identify",
        "--adaptive",
        "--budget",
        str(budget),
        "--true-fr",
        str(f),
        "--true-beta",
        str(b),
        "--actuator-delay",
        str(delay),
        "--counts-per-rev",
        "4096",
        "--noise",
        "0.002",
        "--seed",
        str(seed),
        "--ar",
        "1",  # the lever of bench_ident.py --tongue (a_v = abar^2)
        "--target-sigma-fr",
        str(0.002 * f),  # sigma(f_r)/f_r < 0.2 %: the aim
        "--campaign-out",
        str(out),
        "--out",
        str(out) + ".json",
        "--json",
    )


def _check(d, truth, runs):
    f, b, delay = truth
    assert d["stopped"] == "targets" and d["unbracketed"] == [], d
    assert d["delay_steps"] == delay
    # the accuracy: f_r within 0.3 % and 3 sigma, beta within 20 % and 3 sigma
    assert abs(d["f_r"] / f - 1) < 0.003 and abs(d["f_r"] - f) < 3 * d["f_r_sigma"], d
    assert abs(d["beta"] / b - 1) < 0.2 and abs(d["beta"] - b) < 3 * d["beta_sigma"], d
    pts = [(r.wbar, r.abar) for r in runs]
    for i, p in enumerate(pts):  # the chooser never repeats a point
        for q in pts[:i]:
            assert not (abs(p[0] - q[0]) < 0.002 and p[1] == q[1]), (p, q)


@pytest.mark.slow
@pytest.mark.parametrize("truth, seed", [((1.60, 0.60, 1), 1000), ((1.59, 0.30, 2), 1388)])
def test_adaptive_campaign_recovers_the_truth_and_brackets_every_edge(
    capsys, tmp_path, truth, seed
):
    # delay 1 (bench_ident.py's truth 1) and the case whose upper edges lie beyond the seeds
    # (truth 5: beta 0.30 1/s, delay 2, f_r 1.59 Hz), with bench_ident.py --tongue's noise
    # seeds (1000 + 97 n for truth n): 13 and 17 runs there, budget 30
    from rig import read_adaptive

    code, so, se = cli(capsys, *_campaign(truth, tmp_path / "c", 30, seed))
    assert code == 0, se
    d = json.loads(so)
    _check(d, truth, read_adaptive(tmp_path / "c").runs)
    # the widened rows: every run within the allowed wbar range
    assert all(0.05 <= r.wbar <= 3.0 for r in read_adaptive(tmp_path / "c").runs)
    # the folder read back as --campaign: its runs started near rest, so their growth rates
    # are the evidence by default, and the estimate is the campaign's own
    code, so, se = cli(
        capsys,
        "identify",
        "--campaign",
        str(tmp_path / "c"),
        "--out",
        str(tmp_path / "again.json"),
        "--json",
    )
    assert code == 0, se
    again = json.loads(so)
    assert again["evidence"] == "growth" and again["delay_steps"] == d["delay_steps"]
    assert again["f_r"] == pytest.approx(d["f_r"], abs=0.5 * d["f_r_sigma"])
    assert again["beta"] == pytest.approx(d["beta"], abs=0.5 * d["beta_sigma"])


@pytest.mark.slow
def test_design_campaign_resumed_after_sigkill_goes_on_to_its_target(capsys, tmp_path):
    # truth 5 killed after 8 choices (the seeds and the widening of its upper edges), resumed
    # by a fresh process's design: it asks again where the journal ends and reaches the target
    from rig import read_adaptive

    truth, out = (1.59, 0.30, 2), tmp_path / "c"
    proc = subprocess.Popen(
        cli_argv(*_campaign(truth, out, 30, 1388)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    journal = out / "journal.jsonl"
    t = time.time()
    while time.time() - t < 240 and proc.poll() is None:
        if journal.exists() and journal.read_text().count('"event": "choice"') >= 8:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.stderr.read()
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    before = read_adaptive(out)
    # killed mid-campaign: at least the 6 seeds run, no stop written, the budget not spent
    # (how many runs beyond the 8th choice land before the kill depends on the machine's
    # speed: 4 ms a run on a quiet machine against the 50 ms poll)
    assert before.stop is None and 6 <= len(before.runs) < 30
    code, so, se = cli(capsys, *_campaign(truth, out, 30, 1388), "--resume")
    assert code == 0, se
    d = json.loads(so)
    runs = read_adaptive(out).runs
    assert [(r.wbar, r.abar) for r in runs[: len(before.runs)]] == [
        (r.wbar, r.abar) for r in before.runs
    ]
    assert d["runs_made"] == len(runs) - len(before.runs)
    _check(d, truth, runs)
