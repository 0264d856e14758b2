"""The report's section "Identification from the tongue" and report.json's ``identification``.

Two sources: a sim sweep at the nominal parameters (f_r 1.57 Hz, beta 0.45
1/s, no delay) in bands about the sampled edges, the stage of a report given
sweep stores, with a decay calibration beside it that is that pendulum's truth
with the sigmas of a decay fit (1 mHz, 0.01 1/s); and the main job's adaptive
campaign in the session's quick report (`conftest.quick_report`), against the
emulated pendulum's truth and the report's own decay calibration. The
section's table, the figure's edges and report.json's object must say the
same numbers.
"""

from pathlib import Path

import numpy as np
import pytest
from conftest import edge_stores

from reports.identification import identification_stage
from reports.report_figures import FigureSources
from reports.report_figures import identification as identification_figure
from reports.sections import SECTIONS, identification

ROWS = np.array([0.25, 0.4])
DECAY = {"f_r": 1.57, "f_r_sigma": 1e-3, "beta": 0.45, "beta_sigma": 0.01}
TRUTH = {"f_r": 1.57, "beta": 0.45, "delay_steps": 0}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    t = tmp_path_factory.mktemp("report-identification")
    paths = edge_stores(t, ROWS)
    return paths, identification_stage(paths, DECAY, delay_max=0, truth=TRUTH)


def test_the_section_and_the_json_agree(made):
    paths, d = made
    e, ag = d["estimate"], d["agreement_sigmas"]
    assert d["sources"] == paths and "--campaign " + paths[0] in d["command"]
    # the estimate against the decay calibration of the same pendulum: within 3 sigma
    for k in ("f_r", "beta"):
        z = (e[k] - DECAY[k]) / np.hypot(e[f"{k}_sigma"], DECAY[f"{k}_sigma"])
        assert ag[k] == pytest.approx(z) and abs(z) < 3
    assert d["truth_sigmas"]["delay_right"] is True
    sec = identification({"identification": d})
    assert sec["title"] == "Identification from the tongue" and identification in SECTIONS
    table = next(b for b in sec["blocks"] if b[0] == "table")
    rows = {r[0]: r for r in table[2]}
    assert rows["f_r [Hz]"][1] == f"{e['f_r']:.5f} +- {e['f_r_sigma']:.2g}"
    assert rows["f_r [Hz]"][3] == f"{ag['f_r']:+.2f}"
    assert rows["beta [1/s]"][2] == f"{DECAY['beta']:.4f} +- {DECAY['beta_sigma']:.2g}"
    assert rows["delay [loop steps]"][1] == str(e["delay_steps"])
    text = next(b[1] for b in sec["blocks"] if b[0] == "p")
    assert f"From where {e['runs_used']} coupled runs lock" in text
    # the figure draws the JSON's edges and its runs
    made_fig = identification_figure(FigureSources({"identification": d}, None, None, [], {}))
    fig, caption = made_fig
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    low = lines["fitted sampled edges"]
    want = [(w, a) for w, a in zip(d["edges"]["wbar_low"], d["edges"]["abar"], strict=True) if w]
    assert list(zip(low.get_xdata(), low.get_ydata(), strict=True)) == want
    n_drawn = sum(len(ln.get_xdata()) for k, ln in lines.items() if k.startswith("run: "))
    assert n_drawn == len(d["runs"]["wbar"]) == e["runs_used"]
    assert "1, 2 and 3 sigma" in caption


def test_quick_skips_it_and_says_how_to_make_it(made):
    paths, _ = made
    d = identification_stage(paths, DECAY, quick=True)
    assert "estimate" not in d and d["skipped"].startswith("report --quick")
    sec = identification({"identification": d})
    assert sec["blocks"] == [("p", f"Not made: {d['skipped']}. Made by: {d['command']}")]
    assert identification_figure(FigureSources({"identification": d}, None, None, [], {})) is None
    assert identification_stage([], DECAY) is None


# -- the main job's adaptive campaign (the session's quick report, conftest.quick_report) -----


@pytest.mark.slow
def test_the_sections_runs_are_the_campaigns_journal_choices(quick_report):
    from rig import read_adaptive

    rj, c, err = quick_report
    d = c["identification"]
    cp = d["campaign"]
    assert d["design"] == "adaptive" and d["sources"] == [cp["path"]]
    # the campaign was written under the report folder and is read back by rig's reader
    # of its journal (beside its writer, rig.adaptive): its choices, in order, are the
    # section's, and its records' final states the runs' states
    folder = Path(cp["path"])
    report_folder = Path(rj["data"]).parent
    assert folder.parent == report_folder / "experiment" and folder.name == "identification"
    j = read_adaptive(folder)
    journal = [[float(x["wbar"]), float(x["abar"])] for x in j.choices]
    assert d["choices"] == journal and len(journal) == cp["runs_made"] == len(j.runs)
    assert d["runs"]["wbar"] == [r.wbar for r in j.runs]
    assert d["runs"]["abar"] == [r.abar for r in j.runs]
    assert d["runs"]["state"] == [r.state for r in j.runs]
    assert [s["state"] for s in cp["steps"]] == [r.state for r in j.runs]
    assert [s["phase"] for s in cp["steps"]] == [x["update"]["phase"] for x in j.choices]
    assert j.stop is not None and j.stop["reason"] == cp["stopped"]
    assert d["estimate"]["runs_used"] == len(j.runs)
    # the report's --force replaces only what the toolkit wrote: the journal is ours
    from stability import foreign_files, written_by_us

    assert written_by_us(folder / "journal.jsonl") and foreign_files(folder) == []
    # the quick look's plan, stated in the section, and its stop reason
    from reports.identification_campaign import ADAPTIVE_FULL, ADAPTIVE_QUICK

    assert cp["budget"] == ADAPTIVE_QUICK.budget and cp["runs_made"] <= cp["budget"]
    assert cp["target_sigma_fr"] == pytest.approx(ADAPTIVE_QUICK.target_sigma_fr_relative * 1.57)
    assert cp["main_job"]["budget"] == ADAPTIVE_FULL.budget
    if cp["stopped"] == "targets":
        assert d["estimate"]["f_r_sigma"] <= cp["target_sigma_fr"]
    else:
        assert cp["stopped"] == "budget" and cp["runs_made"] == cp["budget"]
    assert f"an adaptive campaign of {cp['runs_made']} runs ({cp['stopped']})" in err
    sec = identification(c)
    text = next(b[1] for b in sec["blocks"] if b[0] == "p")
    assert f"{cp['runs_made']} runs of a budget of {cp['budget']}" in text
    assert ("target met" if cp["stopped"] == "targets" else "budget spent") in text
    assert "In a quick look the target is 0.5 %" in text


@pytest.mark.slow
def test_the_campaigns_estimate_beside_the_decay_calibration_and_the_truth(quick_report):
    _, c, _ = quick_report
    d = c["identification"]
    e, dec, ag, tr, ts = (
        d[k] for k in ("estimate", "decay_calibration", "agreement_sigmas", "truth", "truth_sigmas")
    )
    # beside the report's own decay calibration, in sigmas
    cal = c["calibration"]
    assert all(dec[k] == cal[k] for k in ("f_r", "f_r_sigma", "beta", "beta_sigma"))
    for k in ("f_r", "beta"):
        z = (e[k] - dec[k]) / np.hypot(e[f"{k}_sigma"], dec[f"{k}_sigma"])
        assert ag[k] == pytest.approx(z) and abs(z) < 3
    # against the emulated pendulum's truth (reports.emulated.EmulatedRig): f_r 1.55 Hz,
    # one sample late; the accuracy: f_r within 0.3 % and 3 sigma, the delay right
    truth = c["experiment"]["emulated"]["truth"]
    assert tr["f_r"] == truth["true_f_r_hz"] == 1.55 and tr["delay_steps"] == 1
    assert abs(e["f_r"] / 1.55 - 1) < 3e-3 and abs(e["f_r"] - 1.55) < 3 * e["f_r_sigma"]
    assert ts["delay_right"] is True and e["delay_steps"] == 1
    # beta: with quadratic (0.02 1/rad) and Coulomb (0.005 rad/s^2) friction the growth
    # rates near rest measure the equivalent linear beta at their amplitude A; the report's
    # value against the small-amplitude harmonic balance beta + 4 c_q w A / (3 pi) +
    # 2 c_c / (pi w A) (Den Hartog, Mechanical Vibrations, sec. 2.15; O(A^2) at A ~ 0.02)
    a, w = tr["beta_amplitude_rad"], 2 * np.pi * 1.55
    assert a == e["beta_amplitude_rad"] and 0 < a < 0.1
    hb = 0.48 + 4 * 0.02 * w * a / (3 * np.pi) + 2 * 0.005 / (np.pi * w * a)
    assert tr["beta_equivalent_linear"] == pytest.approx(hb, rel=2e-3)
    z_eq = (e["beta"] - tr["beta_equivalent_linear"]) / e["beta_sigma"]
    assert ts["beta_equivalent_linear"] == pytest.approx(z_eq) and abs(z_eq) < 3
    assert abs(e["beta"] / tr["beta_equivalent_linear"] - 1) < 0.2
    # the section's table says the same numbers
    rows = {r[0]: r for r in next(b for b in identification(c)["blocks"] if b[0] == "table")[2]}
    assert rows["f_r [Hz]"][1:4] == [
        f"{e['f_r']:.5f} +- {e['f_r_sigma']:.2g}",
        f"{dec['f_r']:.5f} +- {dec['f_r_sigma']:.2g}",
        f"{ag['f_r']:+.2f}",
    ]
    eq = next(r for k, r in rows.items() if k.startswith("beta, truth's equivalent linear"))
    assert eq[4:] == [f"{tr['beta_equivalent_linear']:.4f}", f"{z_eq:+.2f}"]


@pytest.mark.slow
def test_the_figure_draws_the_designs_choices_in_order(quick_report):
    from conftest import QUICK_FIGURES

    _, c, _ = quick_report
    d = c["identification"]
    fig = QUICK_FIGURES["identification"]
    ax = fig.axes[0]
    # the line joining the choices in the journal's order
    line = next(ln for ln in ax.get_lines() if ln.get_label() == "design's choices in order")
    drawn = np.column_stack([line.get_xdata(), line.get_ydata()]).tolist()
    assert drawn == d["choices"]
    # each choice on a ring coloured by its place in the order, numbered 1..n
    from reports.figures.identification import ORDER_LABEL

    rings = next(col for col in ax.collections if col.get_label() == ORDER_LABEL)
    assert rings.get_offsets().tolist() == d["choices"]
    assert rings.get_array().tolist() == list(range(1, len(d["choices"]) + 1))
    numbers = [t.get_text() for t in ax.texts]
    assert numbers == [str(k) for k in range(1, len(d["choices"]) + 1)]
    # the runs (by state), the fitted edges and the contours are drawn too
    n_runs = sum(len(ln.get_xdata()) for ln in ax.get_lines() if ln.get_label().startswith("run: "))
    assert n_runs == len(d["runs"]["wbar"])
    assert fig.axes[1].collections, "no likelihood contours"


def test_a_journal_is_recognised_as_ours_by_its_first_line(tmp_path):
    from stability import written_by_us

    ours, theirs = tmp_path / "journal.jsonl", tmp_path / "other.jsonl"
    ours.write_text('{"event": "start", "schema": "interreality.adaptive-campaign"}\n{}\n')
    theirs.write_text('{"event": "start", "schema": "someone.else"}\n')
    assert written_by_us(ours) and not written_by_us(theirs)
    theirs.write_text("not json\n")
    assert not written_by_us(theirs)
