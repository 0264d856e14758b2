"""`interreality tongue`: the JSON contract, files, and the bad-input table."""

import json

import pytest
from conftest import cli as run
from conftest import cli_run

from stability import critical_wbar, sampled_boundaries


def test_json_contract_continuous(capsys):
    code, out, err = run(capsys, "tongue", "--json")
    assert code == 0
    d = json.loads(out)
    for k in ("beta", "f_r", "dt", "tip", "boundaries", "continuous", "sources"):
        assert k in d
    assert d["beta"] == 0.45 and d["f_r"] == 1.57 and d["dt"] == 0
    assert d["sources"] == {"beta": "default", "f_r": "default", "dt": "default"}
    # the number of rows of the command's default abar range (START:STOP:COUNT)
    from reports.cli import build_parser

    default_rows = int(build_parser().parse_args(["tongue"]).abar.split(":")[2])
    assert len(d["boundaries"]) == default_rows and d["boundaries"] == d["continuous"]
    row = d["boundaries"][30]
    assert set(row) == {"abar", "wbar_low", "wbar_high", "edge", "a_v", "a_r"}
    assert row["a_v"] == row["a_r"] == row["abar"] and d["split"] == {
        "rule": "equal",
        "value": None,
    }
    ref = critical_wbar([row["abar"]])
    assert row["wbar_low"] == pytest.approx(ref.wbar_low[0])
    assert d["boundaries"][0]["edge"] == "below_tip" and d["boundaries"][0]["wbar_low"] is None
    assert "NaN" not in out and "Infinity" not in out


def test_json_sampled_with_band_and_derivation(capsys):
    code, out, _ = run(
        capsys,
        "tongue",
        "--dt",
        "0.035",
        "--abar",
        "0.1:0.4:4",
        "--sigma-beta",
        "0.2",
        "--sigma-fr",
        "0.01",
        "--derive",
        "--json",
    )
    assert code == 0
    d = json.loads(out)
    assert d["dt"] == 0.035 and d["sources"]["dt"] == "flag"
    s = sampled_boundaries([0.2], dt=0.035)
    assert d["boundaries"][1]["wbar_low"] == pytest.approx(s.wbar_low[0], abs=1e-8)
    assert d["boundaries"] != d["continuous"]
    assert "wbar_low_sigma" in d["boundaries"][2] and "wbar_high_sigma" in d["continuous"][2]
    assert d["sigma_beta"] == 0.2 and d["sigma_fr"] == 0.01
    assert "polynomial" in d["derivation"] and len(d["derivation"]["errata"]) >= 3
    assert d["tip"]["abar"] > d["continuous_tip"]["abar"]  # sampling raises the tip


def test_criticality_with_a_split(capsys):
    from stability.criticality import CouplingSplit, tongue_criticality

    code, out, _ = run(
        capsys, "tongue", "--criticality", "--ar", "0.6", "--abar", "0.1:0.4:7", "--json"
    )
    assert code == 0
    d = json.loads(out)
    assert d["split"] == {"rule": "ar", "value": 0.6}
    ref = tongue_criticality([0.2], split=CouplingSplit(a_r=0.6))
    row = d["boundaries"][2]
    assert row["a_r"] == 0.6 and row["a_v"] == pytest.approx(0.2**2 / 0.6)
    assert row["l1_low"] == pytest.approx(ref.low.l1[0]) and row["amp_high"] > 0
    # the linear edges do not depend on the split
    assert row["wbar_low"] == pytest.approx(critical_wbar([0.2]).wbar_low[0])
    # with a_r = 0.6 the lower edge turns from hard (near the tip) to soft
    assert d["boundaries"][1]["l1_low"] > 0 > d["boundaries"][6]["l1_low"]
    # the Bautin points of the tongue's own range (tip to abar 0.999): one between the
    # rows asked, where l1_low changes sign, and one near the tip, below the first row
    low = [b for b in d["bautin"] if b["edge"] == "low"]
    assert all(set(b) == {"edge", "abar", "wbar"} for b in d["bautin"])
    assert [b for b in low if 0.2 < b["abar"] < 0.25]  # l1_low: + at 0.2, - at 0.25
    assert [b for b in low if d["tip"]["abar"] < b["abar"] < 0.1]
    code, _, err = run(capsys, "tongue", "--criticality", "--ar", "0.6", "--av", "0.3")
    assert code == 2 and "--ar" in err and "Traceback" not in err


def test_latex_derivation(capsys):
    code, out, _ = run(capsys, "tongue", "--latex", "--json", "--abar", "0.3")
    assert code == 0
    assert "\\" in json.loads(out)["derivation"]["polynomial"]


def test_human_summary(capsys):
    code, out, _ = run(capsys, "tongue", "--abar", "0.3", "--derive")
    assert code == 0
    assert "tip:" in out and "errata" in out and "0.300" in out


def test_plot_csv_and_no_overwrite(capsys, tmp_path):
    png, svg, csvf = tmp_path / "t.png", tmp_path / "t.svg", tmp_path / "t.csv"
    code, out, _ = run(
        capsys,
        "tongue",
        "--dt",
        "0.035",
        "--abar",
        "0:0.4:9",
        "--plot",
        str(png),
        "--csv",
        str(csvf),
        "--sigma-beta",
        "0.2",
        "--json",
    )
    assert code == 0 and png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads(out)
    assert d["plot"] == str(png) and d["csv"] == str(csvf)
    lines = csvf.read_text().splitlines()
    assert lines[0].startswith("# {") and "sha256" not in lines[1]
    meta = json.loads(lines[0][2:])
    assert meta["parameters"]["dt"] == 0.035 and meta["version"]
    assert lines[1].startswith("abar,wbar_low,wbar_high,edge")
    assert len(lines) == 2 + 9
    code, _, err = run(capsys, "tongue", "--plot", str(png))
    assert code == 2 and "exists" in err and "--force" in err
    code, _, _ = run(capsys, "tongue", "--plot", str(png), "--force")
    assert code == 0
    code, _, _ = run(capsys, "tongue", "--plot", str(svg))
    assert code == 0 and b"<svg" in svg.read_bytes()[:400]


BAD = [
    (["--beta", "-1"], "--beta: expected a number >= 0"),
    (["--beta", "abc"], "--beta: expected a number"),
    (["--beta", "nan"], "--beta: expected a finite number"),
    (["--fr", "0"], "--fr: expected a number > 0"),
    (["--dt", "-0.01"], "--dt: expected a number >= 0"),
    (["--dt", "0.1"], "quarter of the shortest natural period"),
    (["--abar", "x:0.4:3"], "--abar: expected a number"),
    (["--abar", "0:0.4:0"], "--abar: expected a COUNT >= 1"),
    (["--abar", "0:0.4"], "--abar: expected START:STOP:COUNT"),
    (["--abar", "-0.1"], "--abar: expected values >= 0"),
    (["--abar", "0.4:0.1:3"], "--abar: expected START <= STOP"),
    (["--wbar-min", "0"], "--wbar-min: expected a number > 0"),
    (["--wbar-max", "0.2"], "--wbar-max: expected a number > --wbar-min"),
    (["--delay-steps", "1.5"], "--delay-steps: expected a whole number"),
    (["--delay-steps", "2"], "--delay-steps 2: a delay is one of the sampled loop's"),
    (["--sigma-beta", "-0.2"], "--sigma-beta: expected a number >= 0"),
    (["--plot", "tongue.txt"], "--plot: expected a file ending in .png, .svg or .pdf"),
    (["--velocity", "guess"], "invalid choice"),
    (["--no-such-flag"], "unrecognized arguments"),
]


@pytest.mark.parametrize("args,message", BAD)
def test_bad_input_table(capsys, args, message):
    code, out, err = run(capsys, "tongue", *args)
    assert code == 2
    assert out == ""
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_console_script_exit_status_and_no_traceback():
    r = cli_run("tongue", "--fr", "-3")
    assert r.returncode == 2
    assert r.stderr.strip() == "interreality: --fr: expected a number > 0, found '-3'"
    r = cli_run("tongue", "--abar", "0.3", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["boundaries"][0]["abar"] == 0.3
