"""interreality report: the end-to-end main job, its documents, its numbers, its refusals.

The quick report (no inputs: the whole pipeline with the emulated experiment)
is made once for the session (`conftest.quick_report`). Its numbers are
checked against the JSON of the `tongue`, `sweep`, `calibrate` and `identify`
commands it names as their recompute commands; its HTML is rendered in
headless Chromium and its PDF turned into PNG pages by poppler, and the
figures are looked for by their colours.
"""

import html
import json
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import QUICK_FIGURES
from conftest import cli as _cli

from reports.figures import COLORS

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
PDFTOPPM = shutil.which("pdftoppm")


#: The report's figures as drawn (matplotlib Figures), caught by the `quick` fixture.
FIGURES = QUICK_FIGURES


@pytest.fixture(scope="module")
def quick(quick_report):
    """The quick report, made once per session (`conftest.quick_report`)."""
    return quick_report


def _command(cmdline: str) -> list[str]:
    argv = shlex.split(cmdline)
    assert argv[0] == "interreality"
    return argv[1:]


@pytest.mark.slow
def test_report_writes_every_document_and_figure(quick):
    d, c, err = quick
    assert set(d) == {"report", "pdf", "data", "figures", "elapsed_s", "failed"}
    assert d["failed"] == []
    for k in ("report", "pdf", "data"):
        assert Path(d[k]).is_file() and Path(d[k]).stat().st_size > 1000
    names = {Path(p).name for p in d["figures"]}
    for fig in ("phase_diagram", "response", "time_series", "calibration"):
        assert {f"{fig}.png", f"{fig}.svg"} <= names
    # identification from the tongue: an adaptive campaign in the quick look too, with the
    # command that makes it (tests/test_report_identification.py checks its numbers)
    ident = c["identification"]
    assert ident["design"] == "adaptive" and "estimate" in ident
    assert "identify --adaptive" in ident["command"]
    assert {"identification.png", "identification.svg"} <= names
    assert "<h2>Identification from the tongue</h2>" in Path(d["report"]).read_text()
    assert all(Path(p).stat().st_size > 5000 for p in d["figures"])
    # progress on stderr step by step (with --json in a pipe only with -v), each
    # step's elapsed time said once
    assert "[1/6]" in err and "[6/6]" in err
    assert "s) (" not in err and err.count("computed (") == 1
    # clearly labelled as emulated, with the truth it was emulated from
    emu = c["experiment"]["emulated"]
    assert emu is not None and "emulat" in emu["note"]
    assert emu["truth"]["true_f_r_hz"] != c["parameters"]["f_r"]
    assert all("emulated" in i["label"] for i in c["experiment"]["inputs"])
    html = Path(d["report"]).read_text()
    assert "EMULATED EXPERIMENT" in html and "EMULATED EXPERIMENT" in _pdf_text(d["pdf"])
    # the sections the report holds
    for title in (
        "Parameters and their sources",
        "Derivation in brief",
        "Phase diagram",
        "Critical frequency ratio per coupling",
        "Response curves at abar = 0.364",
        "Time series (Fig. 2 points)",
        "Calibration",
        "Provenance",
    ):
        assert f"<h2>{title}</h2>" in html
    pv = c["provenance"]
    assert pv["version"] and pv["date"] and "report --quick" in pv["command"]
    assert {"theory", "simulation", "response", "calibration"} <= set(pv["commands"])
    # the experiment reached both Fig. 2 points through the serial backend
    runs = {(r["wbar"], r["abar"]): r for r in c["experiment"]["runs"]}
    assert runs[(0.98, 0.19)]["state"] == "mixed"
    assert runs[(0.72, 0.22)]["state"] == "dual"
    assert c["missing"] == [] and c["set_aside"] == []


def _pdf_text(path) -> str:
    # the PDF's text as matplotlib wrote it (Type 3/42 fonts keep ASCII runs)
    if shutil.which("pdftotext"):
        r = subprocess.run(["pdftotext", str(path), "-"], capture_output=True, text=True)
        return r.stdout
    return Path(path).read_bytes().decode("latin-1")


@pytest.mark.slow
def test_report_numbers_equal_the_commands_json(quick, tmp_path, capsys, monkeypatch):
    d, c, _ = quick
    cmds = c["provenance"]["commands"]
    # no command printed in the report writes into the report's own folder (it may
    # read an input kept there, such as the emulated rig's file)
    folder = str(Path(d["report"]).parent)
    for name, cmd in cmds.items():
        argv = shlex.split(cmd)
        if "--out" in argv:
            assert folder not in argv[argv.index("--out") + 1], (name, cmd)
        assert not ("--force" in argv and folder in cmd), (name, cmd)
    monkeypatch.chdir(tmp_path)  # the commands write to their default places here
    # theory: `interreality tongue ... --json`
    code, so, err = _cli(capsys, *_command(cmds["theory"]))
    assert code == 0, err
    t = json.loads(so)
    for k in ("boundaries", "continuous", "tip", "continuous_tip", "derivation"):
        assert c["theory"][k] == t[k], k
    # simulation: `interreality sweep ... --refine --json`, into another store
    code, so, err = _cli(capsys, *_command(cmds["simulation"]))
    assert code == 0, err
    s = json.loads(so)
    for k in ("points", "mixed", "boundaries", "refine", "a_r"):
        assert c["simulation"]["sweep"][k] == s[k], k
    # response: `interreality response ... --json`
    code, so, err = _cli(capsys, *_command(cmds["response"]))
    assert code == 0, err
    r = json.loads(so)
    for k in ("up", "down", "hysteresis", "abar"):
        assert c["simulation"]["response"][k] == r[k], k
    # and the curve is kept in its file (the CLI.md Files rule)
    kept = json.loads(Path(r["out"]).read_text())
    assert Path(r["out"]).parent.name == "responses" and kept["software"] == "interreality"
    for k in ("up", "down", "hysteresis", "abar"):
        assert kept[k] == r[k], k
    # calibration: `interreality calibrate DECAY --json`
    argv = _command(cmds["calibration"]) + ["--out", str(tmp_path / "cal.json")]
    code, so, err = _cli(capsys, *argv)
    assert code == 0, err
    k = json.loads(so)
    for key in ("beta", "beta_sigma", "f_r", "f_r_sigma", "damping_model", "per_file"):
        assert c["calibration"][key] == k[key], key
    # identification: `interreality identify --adaptive ... --json` makes the same campaign
    # (the sim backend seeded run by run) and finds the same estimate
    code, so, err = _cli(capsys, *_command(cmds["identification"]))
    assert code == 0, err
    i, ident = json.loads(so), c["identification"]
    for key in ("f_r", "f_r_sigma", "beta", "beta_sigma", "delay_steps", "log_likelihood"):
        assert ident["estimate"][key] == i[key], key
    assert i["plot"]["choices"] == ident["choices"]
    assert (i["runs_made"], i["stopped"]) == (
        ident["campaign"]["runs_made"],
        ident["campaign"]["stopped"],
    )
    # the table's theory columns are the theory's edges at the same abar
    by_abar = {round(b["abar"], 9): b for b in t["boundaries"]}
    for row in c["table"]:
        b = by_abar.get(round(row["abar"], 9))
        if b is not None:
            assert row["sampled_low"] == b["wbar_low"] and row["sampled_high"] == b["wbar_high"]


@pytest.mark.slow
def test_emulated_experiment_agrees_with_theory_where_it_should(quick):
    _, c, _ = quick
    # the emulated pendulum is 1.3 % slower than nominal, its calibration finds it
    cal = c["calibration"]
    truth = c["experiment"]["emulated"]["truth"]
    assert cal["f_r"] == pytest.approx(truth["true_f_r_hz"], abs=5 * cal["f_r_sigma"] + 1e-3)
    assert abs(cal["f_r"] - c["parameters"]["f_r"]) > 10 * cal["f_r_sigma"]
    # simulated edges against the sampled theory, in the table (grid step 0.02, refined 0.002)
    rows = [r for r in c["table"] if r["abar"] >= 0.15 and r["simulation_low"] is not None]
    assert rows
    for r in rows:
        assert abs(r["simulation_minus_sampled_low"]) < 0.01
    # the experimental tongue brackets the theory's within its grid step (0.1 in wbar)
    exp_rows = [r for r in c["table"] if r["experiment_low"] is not None]
    assert exp_rows
    for r in exp_rows:
        assert abs(r["experiment_minus_sampled_low"]) < 0.15


def _colour_fraction(png: Path, hex_colour: str, tol: int = 40) -> float:
    import matplotlib.image as mpimg

    img = mpimg.imread(png)[..., :3]
    if img.dtype != np.uint8:
        img = (img * 255).astype(int)
    rgb = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)])
    close = np.all(np.abs(img.astype(int) - rgb) < tol, axis=-1)
    return float(close.mean())


def _chromium(*args, timeout=60):
    base = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
    ]
    return subprocess.run([*base, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is installed by .ci/run")
def test_html_renders_offline_in_headless_chromium(quick, tmp_path):
    d, _, _ = quick
    html = Path(d["report"]).read_text()
    # self-contained: nothing to fetch
    refs = re.findall(r'(?:src|href)="([^"]*)"', html)
    images = [r for r in refs if r.startswith("data:image/png;base64,")]
    links = [r for r in refs if r not in images]
    assert len(images) == 5
    # the other references are the records and stores each section used, addressed
    # relative to the report's folder: a copy of the folder keeps them
    assert links and not any(re.match(r"[a-z]+:|/|\.\.", r) for r in links), links
    copy = tmp_path / "copied"
    shutil.copytree(Path(d["report"]).parent, copy)
    assert all((copy / r).exists() for r in links), links
    assert "http://" not in html and "https://" not in html
    # every figure decodes in the browser: the page reports its images' sizes
    probe = tmp_path / "probe.html"
    probe.write_text(
        html.replace(
            "</body>",
            "<script>document.title = JSON.stringify([...document.images].map("
            "i => [i.alt, i.complete, i.naturalWidth, i.naturalHeight]));</script></body>",
        )
    )
    r = _chromium(f"--user-data-dir={tmp_path / 'u1'}", "--dump-dom", probe.as_uri())
    title = re.search(r"<title>(.*?)</title>", r.stdout, re.S).group(1)
    images = json.loads(title.replace("&quot;", '"'))
    assert {i[0] for i in images} == {
        "phase_diagram",
        "response",
        "time_series",
        "calibration",
        "identification",
    }
    assert all(i[1] and i[2] > 500 and i[3] > 300 for i in images)
    # the rendered page is not blank: each source's colour is on it
    shot = tmp_path / "page.png"
    r = _chromium(
        f"--user-data-dir={tmp_path / 'u2'}",
        "--window-size=1100,9000",
        f"--screenshot={shot}",
        Path(d["report"]).as_uri(),
    )
    assert shot.exists(), r.stderr[-500:]
    for source, colour in COLORS.items():
        assert _colour_fraction(shot, colour) > 2e-4, source


@pytest.mark.slow
@pytest.mark.skipif(PDFTOPPM is None, reason="poppler-utils is installed by .ci/run")
def test_pdf_pages_carry_the_figures(quick, tmp_path):
    d, _, _ = quick
    subprocess.run([PDFTOPPM, "-png", "-r", "50", d["pdf"], str(tmp_path / "p")], check=True)
    pages = sorted(tmp_path.glob("p-*.png"))
    assert len(pages) >= 6
    found = {s: max(_colour_fraction(p, c) for p in pages) for s, c in COLORS.items()}
    assert all(v > 1e-3 for v in found.values()), found
    # and the text pages are not blank either
    dark = [(1 - _colour_fraction(p, "#ffffff", tol=30)) for p in pages]
    assert min(dark) > 0.002


@pytest.mark.slow
def test_report_figures_keep_legends_off_the_data(quick):
    from test_figures import legend_problems

    assert set(FIGURES) == {
        "phase_diagram",
        "response",
        "time_series",
        "calibration",
        "identification",
    }
    for name, fig in FIGURES.items():
        assert legend_problems(fig) == [], name
    # the phase diagram: the x-range fits the data, the simulation is drawn as markers only
    # (it does not hide the theory under it), experimental edges carry their bracket
    ax = FIGURES["phase_diagram"].axes[0]
    lo, hi = ax.get_xlim()
    assert 0.45 < lo < 0.75 and 1.45 < hi < 1.8, (lo, hi)
    sim = [ln for ln in ax.get_lines() if ln.get_color().lower() == COLORS["simulation"].lower()]
    assert sim and all(ln.get_linestyle() == "None" for ln in sim)
    from matplotlib.container import ErrorbarContainer

    bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert bars and all(c.has_xerr for c in bars)
    # the time series: a zoom on the last 5 s beside each whole run
    ts = FIGURES["time_series"].axes
    zooms = [a for a in ts if a.get_title() == "last 5 s"]
    assert len(zooms) == 2 and all(
        a.get_xlim()[1] - a.get_xlim()[0] == pytest.approx(5.0) for a in zooms
    )


@pytest.mark.slow
def test_each_section_names_the_records_and_stores_it_used(quick):
    d, c, _ = quick
    html_text = Path(d["report"]).read_text()
    sections = re.findall(r"<section><h2>(.*?)</h2>(.*?)</section>", html_text, re.S)
    used = {t: re.findall(r'href="([^"]+)"', body) for t, body in sections if "Records and" in body}
    # the sections drawn from data, each with the files they came from
    assert used["Time series (Fig. 2 points)"] == [
        "data/run-w0.98-a0.19.csv",
        "data/run-w0.72-a0.22.csv",
        "experiment/run-w0.72-a0.22.csv",
        "experiment/run-w0.98-a0.19.csv",
    ]
    assert used["Phase diagram"][:2] == ["data/sweep.zarr", "experiment/tongue.zarr"]
    assert used["Response curves at abar = 0.364"] == ["experiment/response.zarr"]
    assert used["Calibration"] == ["experiment/decay.csv"]
    # each is the very file the section's numbers are from (report.json says so)
    assert c["simulation"]["sweep"]["out"].endswith("data/sweep.zarr")
    assert {Path(r["path"]).name for r in c["experiment"]["runs"]} <= {
        Path(x).name for x in used["Time series (Fig. 2 points)"]
    }
    assert "Records and stores used" in _pdf_text(d["pdf"])


_NUM = r'"(-?[\d.]+)"'
_WORD = rf"<word xMin={_NUM} yMin={_NUM} xMax={_NUM} yMax={_NUM}>(.*?)</word>"


def _pdf_words(path):
    """Pages of `pdftotext -bbox`: (width, height, [(x0, y0, x1, y1, word)]), y from the top."""
    import html as _html

    xml = subprocess.run(
        ["pdftotext", "-bbox", str(path), "-"], capture_output=True, text=True, check=True
    ).stdout
    pages = []
    for m in re.finditer(r'<page width="([\d.]+)" height="([\d.]+)">(.*?)</page>', xml, re.S):
        words = [
            (float(a), float(b), float(c), float(d_), _html.unescape(t))
            for a, b, c, d_, t in re.findall(_WORD, m.group(3))
        ]
        pages.append((float(m.group(1)), float(m.group(2)), words))
    return pages


@pytest.mark.slow
@pytest.mark.skipif(PDFTOPPM is None, reason="poppler-utils is installed by .ci/run")
def test_pdf_pages_are_a4_with_text_in_its_place(quick, tmp_path):
    d, c, _ = quick
    pages = _pdf_words(d["pdf"])
    layout = c["pdf_layout"]
    assert len(pages) == layout["pages"] >= 4
    # one page size, A4 (595.28 x 841.89 pt), for text and figure pages alike
    for w, h, _ in pages:
        assert w == pytest.approx(595.28, abs=0.5) and h == pytest.approx(841.89, abs=0.5)
    # each figure's box holds exactly the figure's own words (those of figures/NAME.pdf, put
    # where the placement puts them): no caption or body text overprints it, nothing of the
    # figure is lost
    assert set(layout["figures"]) == {
        "phase_diagram",
        "response",
        "time_series",
        "calibration",
        "identification",
    }
    fig_dir = Path(d["pdf"]).parent / "figures"
    figure_words = set()  # (page, index) of the words that belong to a figure
    for name, f in layout["figures"].items():
        w, h, words = pages[f["page"] - 1]
        bx0, by0, bx1, by1 = f["box_pt"]
        assert 50 <= bx0 < bx1 <= w - 50 and 50 <= by0 < by1 <= h - 50, name  # in the frame
        top, bottom = h - by1, h - by0  # to pdftotext's coordinates, y from the top
        k = f["scale"]
        own = _pdf_words(fig_dir / f"{name}.pdf")[0][2]
        assert own, name
        unmatched = []
        for x0, y0, _, _, t in own:
            want = (bx0 + k * x0, top + k * y0)
            hit = [
                n
                for n, (a, b, _, _, u) in enumerate(words)
                if u == t and abs(a - want[0]) < 1.5 and abs(b - want[1]) < 1.5
            ]
            if hit:
                figure_words.add((f["page"], hit[0]))
            else:
                unmatched.append(t)
        assert unmatched == [], (name, unmatched)
        foreign = [
            t
            for n, (x0, y0, x1, y1, t) in enumerate(words)
            if (f["page"], n) not in figure_words
            and not (x1 <= bx0 or x0 >= bx1 or y1 <= top or y0 >= bottom)
        ]
        assert foreign == [], (name, foreign)
        # the axes lie inside the box, and the caption's words right below it
        for ax0, ay0, ax1, ay1 in f["axes_pt"]:
            assert bx0 - 1 <= ax0 < ax1 <= bx1 + 1 and by0 - 1 <= ay0 < ay1 <= by1 + 1
        assert [t for _, y0, _, _, t in words if bottom <= y0 <= bottom + 16], name
    # no other text outside the text frame (margins of 18 mm = 51 pt, 3 pt of slack)
    for k, (w, h, words) in enumerate(pages):
        for n, (x0, y0, x1, y1, t) in enumerate(words):
            if (k + 1, n) not in figure_words:
                assert 48 <= x0 and x1 <= w - 48 and 48 <= y0 and y1 <= h - 48, (k + 1, t)
    # a heading is never the last line of its page
    titles = set(re.findall(r"<h2>(.*?)</h2>", Path(d["report"]).read_text()))
    for k, (_, _, words) in enumerate(pages):
        lines = {}
        for x0, y0, _, _, t in words:
            lines.setdefault(round(y0), []).append((x0, t))
        last = max(lines)
        text = " ".join(t for _, t in sorted(lines[last]))
        assert text not in {html.unescape(x) for x in titles}, (k + 1, text)
    # tables are wrapped, never cut short with "..."
    all_words = [t for *_, ws in pages for *_, t in ws]
    source = json.dumps(c)  # an ellipsis the content itself has (a quotation) is no cut
    assert [t for t in all_words if t.endswith("...") and t not in source] == []
    for cmd in c["provenance"]["commands"].values():
        for token in cmd.split():
            if len(token) <= 20:
                assert token in all_words, token
    # no page mostly empty: the ink spans at least half of every page but the last
    subprocess.run([PDFTOPPM, "-gray", "-r", "30", d["pdf"], str(tmp_path / "g")], check=True)
    import matplotlib.image as mpimg

    for k, p in enumerate(sorted(tmp_path.glob("g-*.pgm"))):
        img = mpimg.imread(p)
        rows = (
            np.nonzero((img < 200).any(axis=1))[0]
            if img.dtype == np.uint8
            else np.nonzero((img < 0.78).any(axis=1))[0]
        )
        assert rows.size, k + 1
        if k < len(pages) - 1:
            assert (rows[-1] - rows[0]) / img.shape[0] > 0.5, k + 1


# -- bad input -----------------------------------------------------------------------


def _one_line(err):
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("interreality: [")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_missing_and_corrupt_inputs_are_refused(capsys, tmp_path):
    code, out, err = _cli(capsys, "report", "--experiment", str(tmp_path / "nope.csv"))
    assert code == 2 and "nope.csv: no such file" in _one_line(err)
    bad = tmp_path / "bad.csv"
    bad.write_text("this,is\nnot,a record\n")
    code, out, err = _cli(capsys, "report", "--experiment", str(bad), "--out", str(tmp_path / "r"))
    assert code == 2 and "cannot be read as a run record" in _one_line(err)
    cal = tmp_path / "cal.json"
    cal.write_text("{not json")
    code, out, err = _cli(capsys, "report", "--calibration", str(cal))
    assert code == 2 and "expected a JSON calibration file" in _one_line(err)
    code, out, err = _cli(capsys, "report", "--experiment", str(tmp_path / "x.txt"))
    assert code == 2
    (tmp_path / "x.txt").write_text("1 2\n")
    code, out, err = _cli(capsys, "report", "--experiment", str(tmp_path / "x.txt"))
    assert code == 2 and "expected a run record" in _one_line(err)
    code, out, err = _cli(capsys, "report", "--rig", str(tmp_path / "none.toml"))
    assert code == 2 and "none.toml" in _one_line(err)
    # nothing was written for a refused report
    assert not (tmp_path / "r").exists()


def test_an_empty_sweep_is_refused(capsys, tmp_path):

    from rig import SweepSpec, sweep
    from stability import LoopParameters

    store = tmp_path / "s.zarr"
    sweep(SweepSpec(np.linspace(0.9, 1.1, 3), np.array([0.3]), LoopParameters()), store)
    import zarr

    zarr.open_group(str(store), mode="r+")["done"][...] = 0  # in place: no point done
    code, out, err = _cli(capsys, "report", "--sweep", str(store))
    line = _one_line(err)
    assert code == 2 and "no computed points (0 of 3)" in line and "--resume" in line


def test_existing_report_is_not_overwritten(capsys, tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / "report.html").write_text("mine")
    code, so, err = _cli(capsys, "report", "--quick", "--out", str(out))
    assert code == 2 and "--force" in _one_line(err)
    assert (out / "report.html").read_text() == "mine"


@pytest.mark.slow
def test_inputs_from_another_parameter_set_are_set_aside(capsys, tmp_path):
    # an emulated experiment (sim backend with realism) made with beta = 0.6, and
    # a plain simulation: neither is mixed into a report on the paper's parameters
    other = tmp_path / "other.csv"
    code, so, err = _cli(
        capsys,
        *("run", "--wbar", "1.0", "--abar", "0.3", "--beta", "0.6", "--noise", "1e-3"),
        *("--counts-per-rev", "4096", "--out", str(other), "--json"),
    )
    assert code == 0, err
    plain = tmp_path / "plain.csv"
    code, so, err = _cli(
        capsys, "run", "--wbar", "0.98", "--abar", "0.19", "--out", str(plain), "--json"
    )
    assert code == 0, err
    same = tmp_path / "same.csv"
    code, so, err = _cli(
        capsys,
        *("run", "--wbar", "0.98", "--abar", "0.19", "--noise", "1e-3"),
        *("--counts-per-rev", "4096", "--out", str(same), "--json"),
    )
    assert code == 0, err
    code, so, err = _cli(
        capsys,
        *("report", "--quick", "--experiment", str(other), str(plain), str(same)),
        *("--out", str(tmp_path / "r"), "--json"),
    )
    assert code == 0, err
    c = json.loads(Path(json.loads(so)["data"]).read_text())
    why = {Path(s["path"]).name: s["why"] for s in c["set_aside"]}
    assert "beta = 0.6 1/s (the report's: 0.45)" in why["other.csv"]
    assert "not an experiment" in why["plain.csv"]
    used = [Path(i["path"]).name for i in c["experiment"]["inputs"]]
    assert used == ["same.csv"]
    assert c["experiment"]["emulated"] is None  # inputs given: no emulation
    html = Path(json.loads(so)["report"]).read_text()
    assert "Set aside" in html and "other.csv" in html
    # and the report says plainly what is missing
    assert any("no decay" in m for m in c["missing"])
    assert any("response curve" in m for m in c["missing"])
    assert any("(0.72, 0.22)" in m for m in c["missing"])


@pytest.mark.slow
def test_a_given_sweep_is_used_and_a_partial_one_said_so(capsys, tmp_path):

    store = tmp_path / "s.zarr"
    code, so, err = _cli(
        capsys,
        "sweep",
        "--wbar",
        "0.6:1.6:21",
        "--abar",
        "0.1:0.4:4",
        "--out",
        str(store),
        "--json",
    )
    assert code == 0, err
    import zarr

    g = zarr.open_group(str(store), mode="r+")  # in place, as an interrupted sweep leaves it
    g["done"][0, :] = 0  # the first abar row not done
    g["state"][0, :] = -1
    code, so, err = _cli(
        capsys, "report", "--quick", "--sweep", str(store), "--out", str(tmp_path / "r"), "--json"
    )
    assert code == 0, err
    c = json.loads(Path(json.loads(so)["data"]).read_text())
    sw = c["simulation"]["sweep"]
    assert sw["points"] == 84 and sw["out"] == str(store)
    assert [round(b["abar"], 3) for b in sw["boundaries"]] == [0.1, 0.2, 0.3, 0.4]
    assert any("63 of 84 points computed" in n for n in c["notes"])
    assert "--resume" in c["provenance"]["commands"]["simulation"]


@pytest.mark.slow
def test_a_decay_becomes_the_reports_calibration(capsys, tmp_path):
    # a free decay of a pendulum slower and more damped than the paper's, recorded
    # through the sim backend with quantisation and noise
    decay = tmp_path / "d.csv"
    code, so, err = _cli(
        capsys,
        *("record-decay", "--beta", "0.5", "--fr", "1.6", "--duration", "15"),
        *("--counts-per-rev", "4096", "--noise", "2e-4", "--seed", "3"),
        *("--out", str(decay), "--json"),
    )
    assert code == 0, err
    # a rig file whose check-rig measured a latency of two loop steps
    from rig import RigDescription, write_rig

    rig = write_rig(RigDescription(bringup={"delay_steps": 2}), tmp_path / "rig.toml")
    code, so, err = _cli(
        capsys,
        *("report", "--quick", "--decay", str(decay), "--rig", str(rig)),
        *("--out", str(tmp_path / "r"), "--json"),
    )
    assert code == 0, err
    c = json.loads(Path(json.loads(so)["data"]).read_text())
    tc = c["theory_calibrated"]
    assert tc["delay"]["source"] == "check-rig" and tc["delay_steps"] == 2
    assert tc["damping"]["terms_used"] == ["linear"] and tc["damping"]["source"] == "calibration"
    p = c["parameters"]
    assert p["sources"]["beta"] == "calibration of the decays"
    assert p["beta"] == pytest.approx(0.5, abs=0.01) and p["f_r"] == pytest.approx(1.6, abs=1e-3)
    assert p["sigma_beta"] == c["calibration"]["beta_sigma"] < 0.01
    # the theory is the tongue of that calibration, as `tongue --calibration` computes it
    assert "--calibration" in c["provenance"]["commands"]["theory"]
    code, so, err = _cli(capsys, *_command(c["provenance"]["commands"]["theory"]))
    assert code == 0, err
    t = json.loads(so)
    assert c["theory"]["boundaries"] == t["boundaries"] and t["f_r"] == p["f_r"]
    assert c["experiment"]["emulated"] is None
    assert any("no experiment" in m for m in c["missing"])


@pytest.mark.slow
def test_calibrated_theory_and_edge_gaps(quick):
    """theory_calibrated is the sampled theory at the calibration (beta_r, f_r) and the
    emulated rig's one-step delay, on the experiment's wbar axis; it is nearer the
    emulated experiment's edges than the nominal theory (at most half the gap)."""
    from stability import sampled_boundaries

    d, c, _ = quick
    tc = c["theory_calibrated"]
    cal = c["calibration"]
    assert tc["delay_steps"] == 1 and tc["beta"] == 0.45
    assert tc["beta_r"] == pytest.approx(cal["beta"]) and tc["f_r"] == pytest.approx(cal["f_r"])
    row = next(r for r in tc["boundaries"] if r["wbar_low"] is not None and r["abar"] >= 0.2)
    ref = sampled_boundaries(
        [row["abar"]], 0.45, tc["f_r"], tc["dt"], delay_steps=1, beta_r=tc["beta_r"]
    )
    scale = tc["f_r"] / tc["f_r_nominal"]
    assert row["wbar_low"] == pytest.approx(ref.wbar_low[0] * scale, abs=1e-9)
    assert tc["delay"]["source"] == "emulator" and tc["damping"]["terms_used"] == ["linear"]
    g = c["edge_gaps"]
    assert g["experiment_vs_calibrated"]["n"] == g["experiment_vs_nominal"]["n"] > 0
    assert g["experiment_vs_calibrated"]["max"] <= 0.5 * g["experiment_vs_nominal"]["max"]
    assert g["experiment_vs_calibrated"]["median"] <= 0.5 * g["experiment_vs_nominal"]["median"]


@pytest.mark.slow
def test_the_gaps_are_taken_on_the_emulated_experiments_refined_edges(quick):
    """The emulated tongue's edges are traced (not the grid's), and the gaps are those of
    the refined edges: recomputed here from the refined rows and the two theories."""
    from stability import sampled_boundaries

    _, c, _ = quick
    (store,) = [e for e in c["experiment"]["edges"] if e["boundaries"]]
    ref = store["refined"]
    assert ref is not None and ref["tolerance"] <= 0.005 and ref["runs"] > 0
    assert "sweep --trace" in ref["command"] and "--true-fr" in ref["command"]
    grid = {r["abar"]: r for r in ref["grid_boundaries"]}
    from reports.report import QUICK

    wgrid = np.linspace(*QUICK.experiment_tongue_wbar)  # the grid the campaign ran on
    tc = c["theory_calibrated"]
    scale = tc["f_r"] / tc["f_r_nominal"]
    dn, dc, off_grid = [], [], 0
    for r in store["boundaries"]:
        a = r["abar"]
        nom = sampled_boundaries([a], 0.45, 1.57, 0.035)
        cal = sampled_boundaries([a], 0.45, tc["f_r"], 0.035, delay_steps=1, beta_r=tc["beta_r"])
        # the emulated pendulum's truth (beta_r 0.48, f_r 1.55, one-step delay), independent
        # of the calibration: the traced edges lie within the final bracket (tol / 2) and
        # 0.01 of it (nonlinear friction, encoder, noise, 30 s runs; measured up to 0.008)
        true = sampled_boundaries([a], 0.45, 1.55, 0.035, delay_steps=1, beta_r=0.48)
        for side in ("wbar_low", "wbar_high"):
            e = r[side]
            if e is None:
                assert grid[a][side] is None
                continue
            off_grid += int(np.min(np.abs(wgrid - e)) > 1e-6)
            assert abs(e - getattr(true, side)[0] * 1.55 / 1.57) <= ref["tolerance"] / 2 + 0.01
            dn.append(abs(e - getattr(nom, side)[0]))
            dc.append(abs(e - getattr(cal, side)[0] * scale))
    g = c["edge_gaps"]
    assert g["experiment_vs_calibrated"]["edges"] == "refined"
    assert off_grid == len(dn) == g["experiment_vs_nominal"]["n"] >= 3
    assert g["experiment_vs_nominal"]["max"] == pytest.approx(max(dn), abs=1e-12)
    assert g["experiment_vs_calibrated"]["max"] == pytest.approx(max(dc), abs=1e-12)
    assert g["experiment_vs_calibrated"]["median"] == pytest.approx(np.median(dc), abs=1e-12)
    assert "refined by tracing" in Path(quick[0]["report"]).read_text()


@pytest.mark.slow
def test_table_has_the_calibrated_columns(quick):
    _, c, _ = quick
    rows = [r for r in c["table"] if r["experiment_low"] is not None]
    assert rows
    for r in rows:
        assert r["calibrated_low"] is not None
        assert r["experiment_minus_calibrated_low"] == pytest.approx(
            r["experiment_low"] - r["calibrated_low"]
        )


@pytest.mark.slow
def test_the_report_says_where_the_linear_theory_stops(quick):
    """The emulated pendulum's Coulomb friction (0.005 rad/s^2): a tiny kick stays at rest
    inside the linear tongue where without friction it locks (`rig.coulomb_onset`)."""
    d, c, _ = quick
    lim = c["linear_theory_limits"]
    co = lim["coulomb_onset"]
    assert co["coulomb_rad_per_s2"] == 0.005 and co["friction_of"] == "emulated"
    n = len(co["wbar"])
    assert co["without_coulomb"]["small"] == ["mixed"] * n
    assert co["with_coulomb"]["small"] == ["dual"] * n
    assert co["with_coulomb"]["large"] == ["mixed"] * n
    assert all(co["kick_small_rad"] < t < co["kick_large_rad"] for t in co["threshold_rad"])
    text = Path(d["report"]).read_text()
    assert "Where the linear theory stops applying" in text and "coulomb onset" in text
