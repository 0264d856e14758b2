"""Hardware bring-up without guessing: the rig file's template and which a_r a run uses."""

from __future__ import annotations

import json
import re

import pytest
from conftest import cli

from rig import RigDescription, read_rig, rig_template, write_rig


def test_the_template_reads_as_the_built_in_rig_and_explains_every_field(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text(rig_template())
    assert read_rig(p) == RigDescription()  # every value its default, nothing unknown
    lines = p.read_text().splitlines()
    keys = [i for i, ln in enumerate(lines) if re.match(r"^[a-z_0-9]+ = ", ln)]
    from rig.description import _SECTIONS

    assert len(keys) == sum(map(len, _SECTIONS.values())) == 15  # every field of every section
    for i in keys:  # each preceded by its unit and how to measure it
        assert re.match(r"^# \[[^\]]+\] \S", lines[i - 1]), lines[i - 1]


def test_check_rig_init_writes_it_and_keeps_an_existing_file(capsys, tmp_path):
    p = tmp_path / "rig.toml"
    code, out, err = cli(capsys, "check-rig", "--init", str(p))
    assert code == 0 and p.read_text() == rig_template() and "check-rig --backend" in out
    p.write_text(p.read_text().replace("mass_kg = 0.0004", "mass_kg = 0.0005"))
    code, _, err = cli(capsys, "check-rig", "--init", str(p))
    assert code == 2 and "--force" in err and "mass_kg = 0.0005" in p.read_text()
    code, _, err = cli(capsys, "check-rig", "--init", str(p), "--force")
    assert code == 0 and p.read_text() == rig_template()
    code, _, err = cli(capsys, "check-rig")
    assert code == 2 and "--backend: expected serial:PORT" in err


@pytest.fixture
def measured_rig(tmp_path):
    rig = RigDescription(bringup={"a_r_measured": 0.2, "a_r_rig": RigDescription().a_r})
    return str(write_rig(rig, tmp_path / "m.toml")), rig


def test_a_run_uses_the_measured_a_r_and_says_so(capsys, tmp_path, measured_rig):
    path, rig = measured_rig
    assert rig.coupling_a_r() == (0.2, "measured")
    assert rig.coupling_a_r("geometric") == (rig.a_r, "geometric")
    args = ["run", "--wbar", "1", "--abar", "0.25", "--rig", path, "--duration", "2", "--json"]
    code, out, err = cli(capsys, *args, "--out", str(tmp_path / "a.csv"))
    d = json.loads(out)
    assert code == 0 and d["a_r"] == 0.2 and d["a_v"] == pytest.approx(0.25**2 / 0.2)
    assert "a_r = 0.2, the measured one of the rig file" in err and f"{rig.a_r:.4g}" in err
    assert d["sources"]["a_r"] == "rig" and d["sources"]["a_r_rig"] == "measured"
    code, out, err = cli(capsys, *args, "--rig-ar", "geometric", "--out", str(tmp_path / "g.csv"))
    d = json.loads(out)
    assert code == 0 and d["a_r"] == pytest.approx(rig.a_r)
    assert "the geometric one" in err and d["sources"]["a_r_rig"] == "geometric"
    # -q: said nothing
    code, out, err = cli(capsys, *args, "-q", "--out", str(tmp_path / "q.csv"))
    assert code == 0 and err == ""


def test_record_decay_on_serial_says_it_cannot_set_theta0(capsys, tmp_path):
    # the warning comes before the device is opened; a port that does not open then
    # leaves no record
    code, _, err = cli(
        capsys,
        "record-decay",
        "--backend",
        "serial:/dev/does-not-exist",
        "--theta0",
        "0.2",
        "--out",
        str(tmp_path / "d.csv"),
    )
    assert "cannot set theta0 (--theta0 0.2 not used)" in err and code == 1
    assert not (tmp_path / "d.csv").exists()
