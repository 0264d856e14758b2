"""`interreality response` keeps its curve in a file (CLI.md, Files)."""

from __future__ import annotations

import json
from pathlib import Path

from conftest import cli

ARGS = ["response", "--abar", "0.2", "--wbar", "0.9:1.1:3", "--duration", "5"]


def test_the_curve_goes_to_responses_by_default_and_equals_the_json(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, so, err = cli(capsys, *ARGS, "--json")
    assert code == 0, err
    d = json.loads(so)
    out = Path(d["out"])
    assert out.parent == Path("responses") and out.suffix == ".json"
    kept = json.loads(out.read_text())
    for k in ("abar", "up", "down", "hysteresis", "kick_rad"):
        assert kept[k] == d[k], k
    # its metadata: the parameters, their sources, software and version, the time
    assert kept["software"] == "interreality" and kept["kind"] == "response"
    assert kept["parameters"]["duration"] == 5.0 and kept["parameters"]["abar"] == 0.2
    assert {"version", "time", "sources"} <= set(kept)


def test_an_existing_curve_is_kept_without_force(capsys, tmp_path):
    out = tmp_path / "c.json"
    assert cli(capsys, *ARGS, "--out", str(out))[0] == 0
    before = out.read_bytes()
    code, _, err = cli(capsys, *ARGS, "--out", str(out))
    assert code == 2 and "--force" in err and out.read_bytes() == before
    code, so, err = cli(capsys, *ARGS, "--out", str(out), "--force")
    assert code == 0 and f"curve: {out}" in so
    code, _, err = cli(capsys, *ARGS, "--out", str(tmp_path / "c.txt"))
    assert code == 2 and "expected a file ending in .json" in err
