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


def test_runs_inside_beyond_an_edge_bracket_nothing():
    # a campaign of benchmarks/bench_ident.py (f_r 1.59 Hz, beta 0.3 1/s, latency 2, seed 3)
    # on abar 0.4: the tongue's high edge lies at nominal wbar 1.92, where runs decay (outside)
    # at 1.944-1.949; the runs at 2.51 (mixed, X 1.2 rad) and 3.0 (runaway) are in the second
    # band the latency opens above true wbar 2.24. They belonged to no edge, and the edge
    # had counted as unbracketed for 107 runs, until the budget was spent
    w = np.array([0.61, 0.68, 1.13, 1.76, 1.91, 1.944, 1.949, 2.51, 3.0])
    a = np.full(w.size, 0.4)
    ins = np.array([False, True, True, True, True, False, False, True, True])
    ok = np.ones(w.size, bool)
    for centre in (None, [1.13]):
        (e,) = row_edges(w, a, ins, ok, [0.4], centre)
        assert e.low == (0.61, 0.68) and e.high == (1.944, 1.91)
    # the runs between the bracket's inside runs are known inside, those beyond its outside
    # run known outside (the second band included: it is no edge of the interval)
    cw = np.array([1.5, 1.93, 2.2, 2.7])
    got = known_points(cw, np.full(4, 0.4), w, a, ins, ok, gap=0.002, centre={0.4: 1.13})
    assert got.tolist() == [True, False, True, True]
    # the same campaign before its first run outside above the core (runs 0-12): runs inside
    # at 1.91, 2.11 (the noise's label), 2.51 and 3.0 and none outside above 1.13. The edge
    # is unbracketed and may lie between any two of them, so only the runs between the low
    # bracket and the core are known: the candidates about the predicted edge 1.92 stay
    # open (when the outermost inside run bounded the known span, none could be chosen
    # there and the campaign spent its budget of 45 runs on the other rows)
    w2 = np.array([0.61, 0.68, 1.13, 1.76, 1.91, 2.11, 2.51, 3.0])
    ins2 = np.array([False, True, True, True, True, True, True, True])
    a2, ok2 = np.full(w2.size, 0.4), np.ones(w2.size, bool)
    (e,) = row_edges(w2, a2, ins2, ok2, [0.4], [1.13])
    assert e.high is None and e.core == 1.13
    cw = np.array([0.9, 1.5, 1.93, 1.96, 2.3])
    got = known_points(cw, np.full(5, 0.4), w2, a2, ins2, ok2, centre={0.4: 1.13})
    assert got.tolist() == [True, False, False, False, False]
    # a centre on a second interval's side finds that interval's edges
    (e,) = row_edges(w, a, ins, ok, [0.4], [2.8])
    assert e.low == (1.949, 2.51) and e.high is None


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


def _near_rest_band(f_true, b_true, delay, seed, abar=0.4, span=0.04, step=0.01):
    """Runs from phi0 = 0.03 rad in bands of +-span about the truth's own sampled edges of one
    row (sim backend, 4096 counts, noise 2e-3 rad): the fixed design of
    benchmarks/bench_ident_accuracy.py, as (wbar, abar, state, growth, SE, X)."""
    from rig import RunSpec, SimOptions, run_experiment
    from stability import LoopParameters, sampled_boundaries

    beta, f_nom, dt = NOMINAL
    e = sampled_boundaries([abar], beta, f_true, dt, delay_steps=delay, beta_r=b_true)
    W = [
        w * f_true / f_nom + off
        for w in (e.wbar_low[0], e.wbar_high[0])
        for off in np.arange(-span, span + 1e-9, step)
    ]
    cols = [[] for _ in range(4)]
    for k, w in enumerate(W):
        sim = SimOptions(
            true_f_r_hz=f_true,
            true_beta_per_s=b_true,
            actuator_delay_steps=delay,
            seed=seed * 1000 + k,
            noise_rad=2e-3,
            counts_per_rev=4096,
        )
        f = run_experiment(
            RunSpec(LoopParameters.from_abar(w, abar), phi0_rad=0.03, sim=sim), None
        ).result.final
        for c, v in zip(cols, (f.state, f.growth_per_s, f.growth_se_per_s, f.X_rad), strict=True):
            c.append(np.nan if v is None else v)
    return W, [abar] * len(W), *cols


@pytest.fixture(scope="module")
def short_margin():
    # the third truth of bench_ident_accuracy.py (f_r 1.59 Hz, beta 0.30 1/s, two samples
    # late), whose delay 2 leads delay 1 by less than 1 in ln L in 25 of 32 seeds of this
    # design; the design told to stop at any margin (delay_margin 0), every other condition
    # met: the edges bracketed and measured by growth runs, sigma(f_r) below a loose target
    from ident import undithered_quantum

    runs = _near_rest_band(1.59, 0.30, 2, 0)
    kw = dict(
        rows=(0.4,),
        target_sigma_fr=0.05,  # [Hz]: loose, met by the band's sigma of a few mHz
        noise_rad=2e-3,
        quantum_rad=undithered_quantum(4096, 2e-3),
    )
    free = TongueDesign(*NOMINAL, delay_margin=0.0, **kw).step(
        *runs[:5], remaining=5, X_rad=runs[5]
    )
    return runs, kw, free


def test_the_design_does_not_stop_while_the_delay_margin_is_short(short_margin):
    runs, kw, free = short_margin
    assert free.stop and free.phase == "final"  # nothing but the delay holds it
    fit = free.fit
    # the margin from the fit's own ln L by delay (every delay optimised: a first update)
    lls = sorted(fit.log_likelihood_by_delay.values(), reverse=True)
    assert len(lls) == 3 and fit.delay_margin == pytest.approx(lls[0] - lls[1])
    m = fit.delay_margin
    assert 0 < m < 3.0  # short of the default (a likelihood ratio of 20)

    def step(margin=None):
        d = TongueDesign(*NOMINAL, **kw, **({} if margin is None else {"delay_margin": margin}))
        return d.step(*runs[:5], remaining=5, X_rad=runs[5])

    held = step()  # the default margin of 3
    assert not held.stop and held.wbar is not None and held.phase in ("delay", "d-optimal")
    assert held.fit.delay_margin == pytest.approx(m)
    assert held.to_dict()["delay_margin"] == pytest.approx(m)  # the journal's record
    # just above the fit's margin it goes on; just below it, it stops
    assert not step(1.01 * m).stop
    assert step(0.99 * m).stop
    # with the budget spent it ends, not met
    last = TongueDesign(*NOMINAL, **kw).step(*runs[:5], remaining=0, X_rad=runs[5])
    assert last.phase == "final" and not last.stop


def test_the_discriminating_run_is_where_the_two_delays_predictions_differ(short_margin):
    # the rest state's rate under each delay's fit, computed directly from the scalar loop
    # matrix (stability.spectral_radius of LoopParameters at each candidate, rho -> ln rho / dt)
    from ident import discriminating_point
    from ident.tongue_points import growth_window
    from stability import DampingModel, LoopParameters
    from stability.sampled import spectral_radius

    runs, _kw, free = short_margin
    fit = free.fit
    beta, f_nom, dt = NOMINAL
    d1, d2 = sorted(fit.log_likelihood_by_delay, key=lambda d: -fit.log_likelihood_by_delay[d])[:2]
    w = np.concatenate([np.linspace(0.60, 0.76, 33), np.linspace(1.84, 2.00, 33)])
    a = np.full(w.size, 0.4)

    def rates(d):
        u = fit.u_by_delay[d]
        f, b = f_nom * (1 + u[0]), beta * np.exp(u[1])
        out = []
        for x in w:
            p = LoopParameters(
                wbar=x * f_nom / f,
                a_v=0.4,
                a_r=0.4,
                beta_v_per_s=beta,
                f_r_hz=f,
                dt_s=dt,
                damping_r=DampingModel(beta_per_s=b),
                delay_steps=d,
            )
            out.append(np.log(spectral_radius(p)) / dt)
        return np.array(out)

    g1, g2 = rates(d1), rates(d2)
    se = float(np.nanmedian(runs[4]))
    c = discriminating_point(fit, w, a, (d1, d2), growth_se=se, noise_rad=2e-3)
    k = c["index"]
    assert c["rates"] == pytest.approx((g1[k], g2[k]), abs=1e-6)
    # where both delays predict a measured rate (inside the window of growth runs)
    both = (growth_window(g1) > 0.5) & (growth_window(g2) > 0.5)
    assert both[k]
    gap = np.abs(g1 - g2)
    # the choice is where the predictions differ most, up to the noise weighting: among the
    # top quarter of |g1 - g2| of the candidates both delays let measure, and far above the
    # candidate where the two delays agree best
    assert gap[k] >= np.quantile(gap[both], 0.75), (gap[k], np.sort(gap[both]))
    agree = int(np.argmin(np.where(both, gap, np.inf)))
    sep_agree = discriminating_point(fit, w[[agree]], a[[agree]], (d1, d2), se, 2e-3)
    assert c["separation"] > 3 * sep_agree["separation"]
    # more predicted noise, less separation at the same run (the wander adds variance)
    quiet = discriminating_point(fit, w[[k]], a[[k]], (d1, d2), growth_se=se)
    assert quiet["separation"] > c["separation"]


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--adaptive", "--budget", "5", "--delay-margin", "-1"],
            "--delay-margin: expected a number >= 0",
        ),
        (["--adaptive", "--budget", "5", "--delay-margin", "x"], "--delay-margin:"),
        (
            ["--campaign", "c.zarr", "--delay-margin", "3"],
            "--delay-margin: applies with --adaptive only",
        ),
    ],
)
def test_identify_refuses_a_bad_delay_margin(capsys, tmp_path, args, message):
    out = ["--campaign-out", str(tmp_path / "c")] if "--adaptive" in args else []
    code, so, se = cli(capsys, "identify", *args, *out)
    assert code == 2 and se.count("\n") == 1 and message in se, se
    assert not (tmp_path / "c").exists()  # refused before any run


def test_the_design_fits_with_the_campaigns_lever(short_margin):
    # the design hands its lever to its fits (ident.tongue_envelope.true_lever): at abar 0.4
    # the lever a_r = 0.4 is the symmetric split a_v = a_r = abar the band's runs were made
    # with, so the fit is the one without a lever, number for number, and reports a_r 0.4;
    # the lever a_r = 1 (a_v = 0.16) moves the cubic shift and the wander, and the fit
    runs, kw, free = short_margin

    def fit(a_r):
        d = TongueDesign(*NOMINAL, delay_margin=0.0, a_r=a_r, **kw)
        return d.step(*runs[:5], remaining=5, X_rad=runs[5]).fit

    same, other = fit(0.4), fit(1.0)
    assert same.a_r == 0.4 and free.fit.a_r is None
    assert same.f_r == pytest.approx(free.fit.f_r, rel=1e-9)  # a_v = 0.16 / 0.4 in floating point
    assert same.beta == pytest.approx(free.fit.beta, rel=1e-9)
    assert other.a_r == 1.0 and abs(other.f_r - free.fit.f_r) > 1e-4  # measured 1.6e-3 Hz


#: the first 13 runs of the campaign above (benchmarks/bench_ident.py, the fifth truth: f_r
#: 1.59 Hz, beta 0.3 1/s, latency 2, noise 2e-3 rad, seed 3): (wbar, abar, state, growth [1/s],
#: its SE, X [rad]), the seeds and the widening runs, the second band's runs at 2.11-3.0 among them
EARLY_RUNS = (
    (0.7288, 0.25, "dual", 0.014396, 0.021491, 0.0061359),
    (1.0415, 0.25, "mixed", -3.5199e-05, 0.00028111, 1.6966),
    (1.3919, 0.25, "undetermined", 0.030862, 0.0010253, 0.28839),
    (0.6090, 0.4, "dual", 0.0046022, 0.013387, 0.0076699),
    (1.1300, 0.4, "mixed", 0.0093525, 0.0083314, 2.3056),
    (1.7640, 0.4, "undetermined", 0.031726, 0.0016168, 0.71023),
    (1.4419, 0.25, "mixed", 0.00026752, 0.0013242, 0.055223),
    (1.5419, 0.25, "dual", -0.036912, 0.017764, 0.012272),
    (1.8140, 0.4, "undetermined", 0.039729, 0.0009975, 0.34975),
    (1.9140, 0.4, "mixed", 0.0058887, 0.0037688, 0.052155),
    (2.1140, 0.4, "mixed", 0.048468, 0.01823, 0.012272),
    (2.5140, 0.4, "mixed", -0.0022282, 0.0015558, 1.1735),
    (3.0000, 0.4, "runaway", np.nan, np.nan, 274.31),
)


def test_the_designs_fits_stay_in_their_plausible_box():
    from ident import TongueData, fit_tongue
    from ident.tongue_model import _on_wall

    w, a, st, g, se, x = (np.array(c) for c in zip(*EARLY_RUNS, strict=True))
    data = TongueData(w, a, st, g, se, *NOMINAL, a_r=1.0, X_rad=x, noise_rad=2e-3)
    # unconfined, these runs' most likely delay-0 set lies far off the nominal (the
    # campaign's fit had f_r 1.10 Hz, -30 %, with beta 0.034 1/s and a wide edge)
    free = fit_tongue(data, delay_max=0, evidence="growth")
    assert abs(free.f_r / NOMINAL[1] - 1) > 0.2
    # the design's box (+-10 % in f_r, a factor of 4 in beta): the same fit pressed on its
    # wall, with no sigmas (no profile there) and within the wall's length of it
    boxed = fit_tongue(data, delay_max=0, evidence="growth", plausible=(0.1, 4.0))
    u_f, u_b = boxed.f_r / NOMINAL[1] - 1, np.log(boxed.beta / NOMINAL[0])
    assert _on_wall(u_f, u_b, 0.1, 4.0) and not boxed.converged
    assert abs(u_f) < 0.1 + 1e-3 and abs(u_b) < np.log(4.0) + 1e-2
    # inside the box the wall is not felt: a fit whose optimum lies inside is the same
    inner = fit_tongue(data, delay_max=0, evidence="growth", plausible=(0.5, 20.0))
    assert inner.f_r == pytest.approx(free.f_r, rel=1e-9)
    # the design bisects instead of choosing from such a fit, and keeps no warm start
    design = TongueDesign(*NOMINAL, noise_rad=2e-3, a_r=1.0, target_sigma_fr=0.003)
    step = design.step(w, a, st, g, se, remaining=30, X_rad=x)
    assert step.phase == "bracket" and design.last_fit is None
    assert _on_wall(step.fit.f_r / NOMINAL[1] - 1, np.log(step.fit.beta / NOMINAL[0]), 0.1, 4.0)
    # fit_options override the box: the design's fit is then as free as fit_tongue's
    open_ = TongueDesign(*NOMINAL, noise_rad=2e-3, a_r=1.0, fit_options={"plausible": None})
    step = open_.step(w, a, st, g, se, remaining=30, X_rad=x)
    assert abs(step.fit.f_r / NOMINAL[1] - 1) > 0.2 and step.phase == "bracket"
