"""The fault matrix: outputs that are not ours, bad inputs, sizes, full disks, foreign code.

One parametrised table (`CASES`): each case prepares a folder, runs the command line
in-process there, and checks the exit status, a fragment of the one-line message, the
files that must be left as they were, the files that must not exist, and no temporary
file left behind. Cases that need more than a table row (a killed sweep, a full disk,
a planted package) follow it. The README's table of faults is this file's.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import cli

import stability.outputs as so
import stability.replacing as sr
from stability import (
    ForeignOutputError,
    atomic_write_json,
    check_replace,
    open_exclusive,
    read_input_text,
    written_by_us,
)

QUICK_SWEEP = ["sweep", "--wbar", "0.9:1.1:3", "--abar", "0.2", "--quiet", "--duration", "5"]
RUN = ["run", "--wbar", "0.98", "--abar", "0.19", "--duration", "2"]

GOOD_RIG = """\
[encoder]
counts_per_rev = 4096
[pendulum]
mass_kg = 0.0004
com_m = 0.07685
inertia_kg_m2 = 3.15e-6
"""


def _foreign_dir(root: Path) -> None:
    (root / "d" / "keep").mkdir(parents=True)
    (root / "d" / "keep" / "a.txt").write_text("x\n")


def _file(name, text="mine\n"):
    def make(root: Path):
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)

    return make


def _rig(body):
    return _file("rig.toml", body)


def _foreign_report(root: Path):
    (root / "proj").mkdir()
    (root / "proj" / "report.html").write_text("<p>my own page</p>\n")
    (root / "proj" / "notes.txt").write_text("keep\n")


def _report_with_input_inside(root: Path):
    (root / "proj" / "data").mkdir(parents=True)
    (root / "proj" / "report.json").write_text(
        json.dumps({"schema": "interreality.report", "schema_version": 1}) + "\n"
    )
    (root / "proj" / "data" / "decay.csv").write_text("t,theta\n0,0.3\n0.01,0.29\n")


def _report_linking_figures(root: Path):
    _report_with_input_inside(root)
    _foreign_dir(root)
    (root / "proj" / "figures").symlink_to(root / "d" / "keep")


def _with_report_json(setup):
    def make(root: Path):
        setup(root)
        _ours("proj/report.json", {"schema": "interreality.report", "schema_version": 1})(root)

    return make


def _big_calibration(root: Path):
    with open(root / "cal.json", "wb") as f:
        f.truncate(so.MAX_INPUT_BYTES + 1)


def _header_only(root: Path):
    from rig import COLUMNS

    (root / "h.csv").write_text(",".join(COLUMNS) + "\n")
    (root / "h.json").write_text(json.dumps({"software": "interreality", "record": "h.csv"}))


def _nothing(root: Path):
    pass


def _with_env(setup, **env):
    """``setup``, then the environment variables the case runs with."""

    def make(root: Path):
        setup(root)
        return env

    return make


def _ours(name, body=None):
    return _file(name, json.dumps(body or {"software": "interreality", "beta": 0.45}) + "\n")


def _symlink_to_foreign(name):
    def make(root: Path):
        _foreign_dir(root)
        (root / name).symlink_to(root / "d")

    return make


def _store_holding(name):
    def make(root: Path):
        (root / "s").mkdir()
        _ours(f"s/{name}")(root)

    return make


def _angle_column(root: Path):
    t = np.arange(0, 10, 0.02)
    y = 0.3 * np.exp(-0.3 * t) * np.cos(2 * np.pi * 1.2 * t)
    (root / "y.txt").write_text("theta\n" + "".join(f"{v}\n" for v in y))


def _decay_text(root: Path):
    t = np.arange(0, 10, 0.02)
    y = 0.3 * np.exp(-0.3 * t) * np.cos(2 * np.pi * 1.2 * t)
    lines = "".join(f"{a} {b}\n" for a, b in zip(t, y, strict=True))
    (root / "x.txt").write_text("t theta\n" + lines)


def _coupled_record(root: Path):
    from rig import COLUMNS

    rows = [",".join(COLUMNS)]
    for n in range(400):
        th = 0.2 * float(np.cos(2 * np.pi * 1.57 * n * 0.035))
        rows.append(f"{n},{n * 0.035!r},{th!r},0.1,0.0,0.0,{0.01 * float(np.sin(n))!r},,")
    (root / "r.csv").write_text("\n".join(rows) + "\n")
    (root / "r.json").write_text(json.dumps({"kind": "run", "software": "interreality"}))


# (case, setup, argv, exit status, message fragment, files kept as they were, files absent)
# fmt: off
CASES = [
    # -- outputs that are not ours (item 1)
    ("sweep --force on a foreign folder", _foreign_dir, [*QUICK_SWEEP, "--out", "d", "--force"],
     2, "not an output of interreality", ["d/keep/a.txt"], ["d/zarr.json"]),
    ("sweep --out . --force", _file("mine.txt"), [*QUICK_SWEEP, "--out", ".", "--force"],
     2, "not an output of interreality", ["mine.txt"], ["zarr.json"]),
    ("sweep --force on our report folder", _report_with_input_inside,
     [*QUICK_SWEEP, "--out", "proj", "--force"], 2, "not a sweep store",
     ["proj/report.json", "proj/data/decay.csv"], ["proj.partial.zarr"]),
    ("sweep --force on a foreign .nc", _file("s.nc"), [*QUICK_SWEEP, "--out", "s.nc", "--force"],
     2, "not an output of interreality", ["s.nc"], ["s.nc.partial.zarr"]),
    ("run --force on a foreign CSV", _file("r.csv"), [*RUN, "--out", "r.csv", "--force"],
     2, "not an output of interreality", ["r.csv"], ["r.json", "r.partial.csv"]),
    ("run --force on a foreign sidecar", _file("r.json", "{}\n"),
     [*RUN, "--out", "r.csv", "--force"], 2, "not an output of interreality", ["r.json"],
     ["r.csv"]),
    ("record-decay --force on a foreign CSV", _file("d.csv"),
     ["record-decay", "--duration", "2", "--out", "d.csv", "--force"], 2,
     "not an output of interreality", ["d.csv"], ["d.json"]),
    ("run --plot --force on a foreign PNG", _file("p.png"),
     [*RUN, "--plot", "p.png", "--force"], 2, "not an output of interreality", ["p.png"], []),
    ("tongue --csv --force on a foreign CSV", _file("t.csv"),
     ["tongue", "--csv", "t.csv", "--force"], 2, "not an output of interreality", ["t.csv"], []),
    ("tongue --plot --force on a foreign SVG", _file("t.svg", "<svg/>"),
     ["tongue", "--plot", "t.svg", "--force"], 2, "not an output of interreality", ["t.svg"], []),
    ("response --plot --force on a foreign PDF", _file("c.pdf", "%PDF-1.4\n"),
     ["response", "--abar", "0.2", "--wbar", "0.9:1.1:3", "--plot", "c.pdf", "--force"], 2,
     "not an output of interreality", ["c.pdf"], []),
    ("report --force on a foreign folder", _foreign_report, ["report", "--out", "proj", "--force"],
     2, "no report.json of interreality", ["proj/report.html", "proj/notes.txt"],
     ["proj/figures"]),
    ("report --force on a report whose figures/ is a symlink", _report_linking_figures,
     ["report", "--out", "proj", "--force"], 2, "proj/figures was not written by interreality",
     ["proj/report.json", "d/keep/a.txt"], []),
    ("report --force with an input inside an output", _report_with_input_inside,
     ["report", "--out", "proj", "--force", "--decay", "proj/data/decay.csv"], 2,
     "lies inside", ["proj/data/decay.csv", "proj/report.json"], []),
    ("calibrate X --out X --force", _decay_text,
     ["calibrate", "x.txt", "--out", "x.txt", "--force"], 2, "never overwrites an input",
     ["x.txt"], []),
    ("run --out on a folder", _foreign_dir, [*RUN, "--out", "d", "--force"], 2,
     "is a folder", ["d/keep/a.txt"], []),
    ("run --out on an existing record without --force", _file("r.csv"), [*RUN, "--out", "r.csv"],
     2, "exists", ["r.csv"], ["r.json"]),
    # -- sizes (item 5)
    ("tongue --abar 0:0.4:100000000", _nothing, ["tongue", "--abar", "0:0.4:100000000"], 2,
     "--abar: a tongue of 100000000 abar rows does not fit in memory", [], []),
    ("tongue --delay-steps 100000", _nothing,
     ["tongue", "--dt", "0.035", "--delay-steps", "100000"], 2,
     "--delay-steps: a loop state of 100009 values does not fit in memory", [], []),
    ("run --actuator-delay 1e9", _nothing, [*RUN, "--actuator-delay", "1e9"], 2,
     "--actuator-delay: an actuator delay of 1000000000 steps does not fit", [], ["runs"]),
    ("emulate --actuator-delay 1e9", _nothing, ["emulate", "--actuator-delay", "1e9"], 2,
     "--actuator-delay: an actuator delay", [], []),
    ("run --duration 1e7", _nothing, [*RUN[:-2], "--duration", "1e7"], 2,
     "--duration: a run of 285714286 steps does not fit in memory", [], ["runs"]),
    ("sweep grid of 1e10 points", _nothing,
     ["sweep", "--wbar", "0.5:1.5:100000", "--abar", "0:0.4:100000", "--out", "s.zarr"], 2,
     "a grid of 10000000000 points does not fit in memory", [], ["s.zarr"]),
    ("tongue --calibration /dev/zero", _nothing, ["tongue", "--calibration", "/dev/zero"], 2,
     "--calibration: /dev/zero: not a regular file", [], []),
    ("tongue --calibration of 10 MB + 1", _big_calibration, ["tongue", "--calibration", "cal.json"],
     2, "expected a calibration file of at most 10 MiB", ["cal.json"], []),
    ("run --rig /dev/zero", _nothing, [*RUN, "--rig", "/dev/zero"], 2,
     "--rig: /dev/zero: not a regular file", [], ["runs"]),
    # -- the right file for the job (item 6)
    ("run --duration 1e308", _nothing, [*RUN[:-2], "--duration", "1e308"], 2,
     "--duration: 1e+308 s is inf steps", [], ["runs"]),
    ("sweep --duration 1e308", _nothing, [*QUICK_SWEEP[:-2], "--duration", "1e308", "--out", "s"],
     2, "--duration: 1e+308 s is inf steps", [], ["s"]),
    ("run --beta 1e308", _nothing, [*RUN, "--beta", "1e308"], 2,
     "--beta: expected a number of magnitude at most", [], ["runs"]),
    ("tongue --beta 1e308", _nothing, ["tongue", "--beta", "1e308"], 2,
     "--beta: expected a number of magnitude at most", [], []),
    ("tongue --calibration a folder", _foreign_dir, ["tongue", "--calibration", "d"], 2,
     "--calibration: d: is a folder", ["d/keep/a.txt"], []),
    ("run --rig a folder", _foreign_dir, [*RUN, "--rig", "d"], 2, "--rig: d: is a folder",
     ["d/keep/a.txt"], ["runs"]),
    ("run --out= (an empty value)", _nothing, [*RUN, "--out="], 2,
     "--out: expected a value, found an empty one ('')", [], ["runs"]),
    ("report --calibration= (an empty value)", _nothing, ["report", "--calibration="], 2,
     "--calibration: expected a value, found an empty one ('')", [], ["report"]),
    ("rig: a string for a whole number", _rig('[encoder]\ncounts_per_rev = "abc"\n'),
     [*RUN, "--rig", "rig.toml"], 2, "rig: rig.toml: encoder.counts_per_rev: expected a whole",
     ["rig.toml"], ["runs"]),
    ("rig: a float for a whole number", _rig("[dac]\nzero_code = 2048.5\n"),
     [*RUN, "--rig", "rig.toml"], 2, "rig.toml: dac.zero_code: expected a whole number",
     ["rig.toml"], ["runs"]),
    ("rig: a boolean for a number", _rig("[pendulum]\nmass_kg = true\n"),
     [*RUN, "--rig", "rig.toml"], 2, "rig.toml: pendulum.mass_kg: expected a number",
     ["rig.toml"], ["runs"]),
    ("rig: NaN", _rig("[pendulum]\nmass_kg = nan\n"), [*RUN, "--rig", "rig.toml"], 2,
     "rig.toml: pendulum.mass_kg: expected a finite number", ["rig.toml"], ["runs"]),
    ("rig: inf", _rig("[actuator]\ntravel_m = inf\n"), [*RUN, "--rig", "rig.toml"], 2,
     "rig.toml: actuator.travel_m: expected a finite number", ["rig.toml"], ["runs"]),
    ("rig: a section that is not a table", _rig("encoder = 3\n"), [*RUN, "--rig", "rig.toml"], 2,
     "rig.toml: [encoder]: expected a table", ["rig.toml"], ["runs"]),
    ("rig: a bringup that is not a table", _rig('bringup = "x"\n'),
     [*RUN, "--rig", "rig.toml"], 2, "rig.toml: [bringup]: expected a table", ["rig.toml"],
     ["runs"]),
    ("rig: an impossible inertia", _rig(GOOD_RIG.replace("3.15e-6", "1e-12")),
     [*RUN, "--rig", "rig.toml"], 2, "pendulum.inertia_kg_m2: expected at least",
     ["rig.toml"], ["runs"]),
    ("rig: a negative length", _rig("[pendulum]\ncom_m = -0.07\n"),
     [*RUN, "--rig", "rig.toml"], 2, "rig.toml: pendulum.com_m: expected a number > 0",
     ["rig.toml"], ["runs"]),
    ("rig: not TOML", _rig("[encoder\n"), [*RUN, "--rig", "rig.toml"], 2,
     "expected a TOML rig description", ["rig.toml"], ["runs"]),
    ("rig: an unknown key", _rig("[encoder]\ncpr = 4\n"), [*RUN, "--rig", "rig.toml"], 2,
     "unknown key encoder.cpr", ["rig.toml"], ["runs"]),
    ("calibrate a file given twice", _decay_text,
     ["calibrate", "x.txt", "./x.txt", "--out", "c.json"], 2, "given twice", ["x.txt"],
     ["c.json"]),
    ("calibrate a header-only CSV", _file("h.csv", "time,angle\n"),
     ["calibrate", "h.csv", "--out", "c.json"], 2, "no data lines", ["h.csv"], ["c.json"]),
    ("calibrate a folder", _foreign_dir, ["calibrate", "d", "--out", "c.json"], 2,
     "d: is a folder", ["d/keep/a.txt"], ["c.json"]),
    ("calibrate a record of a coupled run", _coupled_record,
     ["calibrate", "r.csv", "--out", "c.json"], 2, "a record of a coupled run",
     ["r.csv", "r.json"], ["c.json"]),
    # -- an output never overwrites an input of the same command (audit)
    ("run --out whose sidecar is the --calibration", _ours("r.json"),
     [*RUN, "--calibration", "r.json", "--out", "r.csv", "--force"], 2,
     "its sidecar r.json is also --calibration r.json", ["r.json"], ["r.csv"]),
    ("record-decay --out whose sidecar is the --calibration", _ours("d.json"),
     ["record-decay", "--duration", "2", "--calibration", "d.json", "--out", "d.csv", "--force"],
     2, "its sidecar d.json is also --calibration d.json", ["d.json"], ["d.csv"]),
    ("calibrate --out the recording's sidecar", _coupled_record,
     ["calibrate", "r.csv", "--out", "r.json", "--force"], 2, "is also the sidecar of FILE r.csv",
     ["r.csv", "r.json"], []),
    ("tongue --csv the --calibration", _ours("c.json"),
     ["tongue", "--calibration", "c.json", "--csv", "./c.json", "--force"], 2,
     "--csv ./c.json: is also --calibration c.json", ["c.json"], []),
    ("response --out the --calibration", _ours("c.json"),
     ["response", "--abar", "0.2", "--wbar", "1", "--calibration", "c.json", "--out", "c.json",
      "--force"], 2, "is also --calibration c.json", ["c.json"], []),
    ("check-rig --out the --calibration", _ours("c.json"),
     ["check-rig", "--calibration", "c.json", "--out", "c.json", "--force"], 2,
     "is also --calibration c.json", ["c.json"], []),
    ("identify --out the --campaign", _ours("c.json"),
     ["identify", "--campaign", "c.json", "--out", "c.json", "--force"], 2,
     "is also --campaign c.json", ["c.json"], []),
    ("record-decay --force over a calibration at its sidecar", _ours("d.json", {
        "schema": "interreality.calibration", "software": "interreality"}),
     ["record-decay", "--duration", "2", "--out", "d.csv", "--force"], 2,
     "--out d.json: holds interreality.calibration, not interreality.record", ["d.json"],
     ["d.csv"]),
    ("calibrate --force over a report's report.json", _with_report_json(_decay_text),
     ["calibrate", "x.txt", "--out", "proj/report.json", "--force"], 2,
     "holds interreality.report, not interreality.calibration", ["proj/report.json"], []),
    ("calibrate --out and --plot the same file", _decay_text,
     ["calibrate", "x.txt", "--out", "fit.png", "--plot", "./fit.png"], 2,
     "--plot ./fit.png: is also --out fit.png", ["x.txt"], ["fit.png"]),
    ("report --out the --calibration", _ours("c.json"),
     ["report", "--calibration", "c.json", "--out", "c.json", "--force"], 2,
     "is also --calibration c.json", ["c.json"], []),
    ("sweep --out a store holding the --calibration", _store_holding("cal.json"),
     [*QUICK_SWEEP, "--calibration", "s/cal.json", "--out", "s", "--force"], 2,
     "--out s: holds --calibration s/cal.json", ["s/cal.json"], ["s.partial.zarr"]),
    ("sweep --force on a symlink to a foreign folder", _symlink_to_foreign("s"),
     [*QUICK_SWEEP, "--out", "s", "--force"], 2, "--out s: not an output of interreality",
     ["d/keep/a.txt"], ["d/zarr.json", "s.partial.zarr"]),
    ("report --force on a symlink to a foreign folder", _symlink_to_foreign("proj"),
     ["report", "--out", "proj", "--force"], 2, "--out proj: a symbolic link",
     ["d/keep/a.txt"], ["d/figures", "d/report.json"]),
    # -- calibrate's sizes and clocks (audit)
    ("calibrate --sample-rate 1e-300", _angle_column,
     ["calibrate", "y.txt", "--sample-rate", "1e-300", "--accept-implausible"], 2,
     "--sample-rate: expected 3.125e-09 to 1e+15 Hz, not 1e-300", ["y.txt"], ["calibrations"]),
    ("calibrate --time-scale 1e-320", _decay_text,
     ["calibrate", "x.txt", "--time-scale", "1e-320", "--accept-implausible"], 2,
     "--time-scale: expected 1e-15 to 3.2e+08 s per unit, found 1e-320", ["x.txt"],
     ["calibrations"]),
    ("calibrate /dev/zero", _nothing, ["calibrate", "/dev/zero"], 2,
     "/dev/zero: not a regular file", [], ["calibrations"]),
    ("calibrate a recording larger than the memory limit", _with_env(_decay_text,
     INTERREALITY_MAX_MEMORY="16k"), ["calibrate", "x.txt", "--out", "c.json"], 2,
     "x.txt: reading a recording of", ["x.txt"], ["c.json"]),
    ("report --experiment a header-only record", _header_only,
     ["report", "--experiment", "h.csv", "--out", "rep"], 2, "holds no samples",
     ["h.csv", "h.json"], []),
]
# fmt: on


def _snapshot(root: Path, names) -> dict:
    return {n: (root / n).read_bytes() for n in names}


def _temporaries(root: Path) -> list:
    return [str(p) for p in root.rglob("*") if p.name.startswith(".") and ".tmp" in p.name]


@pytest.mark.parametrize(
    "case, setup, argv, status, fragment, kept, absent", CASES, ids=[c[0] for c in CASES]
)
def test_fault_matrix(
    case, setup, argv, status, fragment, kept, absent, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    for k, v in (setup(tmp_path) or {}).items():
        monkeypatch.setenv(k, v)
    before = _snapshot(tmp_path, kept)
    code, out, err = cli(capsys, *argv)
    assert code == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], err
    assert "Traceback" not in err
    assert _snapshot(tmp_path, kept) == before
    for a in absent:
        assert not (tmp_path / a).exists(), a
    assert _temporaries(tmp_path) == []


def test_matrix_counts_match_readme():
    """The README's table says how many faults and bad inputs this file checks."""
    root = Path(__file__).parents[1]
    assert f"{len(CASES)} cases in one table" in (root / "README.md").read_text()
    doc = (root / "docs" / "safety.md").read_text()
    assert f"{len(CASES)} cases in one table" in doc
    missing = [c[0] for c in CASES if f"\n| {c[0]} | `{' '.join(c[2])}` | {c[3]} |" not in doc]
    assert missing == []  # docs/safety.md has a row for each case


# -- replacing our own outputs ----------------------------------------------------------------


def test_force_replaces_our_sweep_store_and_leaves_no_partial(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli(capsys, *QUICK_SWEEP, "--out", "s.zarr")[0] == 0
    code, _, err = cli(
        capsys, "sweep", "--wbar", "0.9:1.1:5", *QUICK_SWEEP[3:], "--out", "s.zarr", "--force"
    )
    assert code == 0, err
    from rig import open_sweep

    assert open_sweep("s.zarr").sizes["wbar"] == 5
    assert sorted(os.listdir()) == ["s.zarr"]  # no partial store, no temporary


def test_killed_force_sweep_keeps_old_store_and_resume_finishes_the_partial(tmp_path):
    """A --force sweep stopped after its first tile: the old store is whole, the partial one
    lies beside it under PATH.partial.zarr, and --resume completes it and swaps it in."""
    from rig import SweepSpec, open_sweep, partial_store_path, sweep
    from stability import LoopParameters

    out = tmp_path / "s.zarr"
    base = LoopParameters()
    old = SweepSpec(np.array([0.9, 1.0, 1.1]), np.array([0.2]), base, duration_s=5.0, tile=3)
    sweep(old, out)
    ref = open_sweep(out).load()
    new = SweepSpec(np.linspace(0.9, 1.1, 6), np.array([0.2, 0.3]), base, duration_s=5.0, tile=6)

    def stop(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep(new, out, force=True, progress=stop)
    part = partial_store_path(out)
    assert part == tmp_path / "s.zarr.partial.zarr" and part.is_dir()
    kept = open_sweep(out).load()
    assert kept.identical(ref)  # the old store, bit for bit
    assert int(open_sweep(part)["done"].sum()) == 6  # one tile of the new grid
    res = sweep(new, out, resume=True)
    assert res.computed == 6 and not part.exists()
    whole = sweep(new, None)
    got = open_sweep(out).load()
    np.testing.assert_array_equal(got["state"].values, whole.dataset["state"].values)
    np.testing.assert_array_equal(got["X"].values, whole.dataset["X"].values)


def test_force_run_replaces_our_record_only_when_complete(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli(capsys, *RUN, "--out", "r.csv")[0] == 0
    first = Path("r.csv").read_bytes()
    import rig.loop

    calls = {"n": 0}
    real = rig.loop.virtual_step

    def failing(*a):
        calls["n"] += 1
        if calls["n"] > 20:
            raise RuntimeError("device gone")
        return real(*a)

    monkeypatch.setattr(rig.loop, "virtual_step", failing)
    # the step that fails is the Python loop's (a fast sim run otherwise runs compiled)
    monkeypatch.setattr(rig.loop, "_compiled_applies", lambda *a: False)
    code, _, err = cli(capsys, *RUN, "--out", "r.csv", "--force", "--seed", "4")
    assert code == 1 and "record kept: r.partial.csv" in err
    assert Path("r.csv").read_bytes() == first  # the old record, untouched
    part = json.loads(Path("r.partial.json").read_text())
    assert part["complete"] is False and part["final_drive"] == 0.0
    monkeypatch.setattr(rig.loop, "virtual_step", real)
    code, out, err = cli(capsys, *RUN, "--out", "r.csv", "--force", "--seed", "4", "--json")
    assert code == 0, err
    assert json.loads(out)["record"] == "r.csv"
    assert json.loads(Path("r.json").read_text())["seed"] == 4
    assert not Path("r.partial.csv").exists() and not Path("r.partial.json").exists()


def _old_report(out: Path) -> dict:
    """A report folder of ours (report.json, a figure, a record) and a file of the user's."""
    out.mkdir()
    (out / "report.json").write_text(json.dumps({"schema": "interreality.report"}) + "\n")
    (out / "figures").mkdir()
    # our figure's metadata, as save_figure writes it
    (out / "figures" / "old.png").write_bytes(b"\x89PNG\r\n\x1a\n....tEXtSoftware\x00interreality")
    (out / "notes.txt").write_text("mine\n")
    return {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}


def _files(out: Path) -> dict:
    return {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}


def test_report_force_writes_beside_and_a_failure_leaves_the_old_report(tmp_path, monkeypatch):
    """While the new report is made the old one stays in place, untouched; when it fails, the
    old one is all there is (the staging folder removed); the user's file is never touched."""
    import reports.report as rr

    out = tmp_path / "proj"
    before = _old_report(out)
    seen = {}

    def broken(job, inputs, emulator):
        (job.out / "figures" / "new.png").write_bytes(b"half")
        seen["stage"] = job.out
        seen["during"] = _files(out)  # the old files, and the new one in the staging folder
        raise RuntimeError("a section failed")

    monkeypatch.setattr(rr, "_report", broken)
    with pytest.raises(RuntimeError):
        rr.make_report(rr.ReportRequest(out=str(out), force=True, emulate=False))
    stage = seen["stage"]
    assert stage.parent == out and stage.name.startswith(".new-outputs.")
    assert seen["during"] == {**before, stage / "figures" / "new.png": b"half"}
    assert _files(out) == before and sorted(os.listdir(out)) == [
        "figures",
        "notes.txt",
        "report.json",
    ]


def _kill_self():
    os.kill(os.getpid(), 9)


@pytest.mark.parametrize("killed_after", [0, 1, 2], ids=["before-commit", "1-swap", "2-swaps"])
def test_report_killed_leaves_each_output_whole(tmp_path, killed_after):
    """SIGKILL while the new outputs are written (0) or while they are swapped in (after 1, 2
    of 3 swaps): every output is whole, the old or the new one; the user's file untouched.
    The next job in the folder removes the staging folder of the first, and finishes the
    commit of the others (the whole new report, never a mixture)."""
    out = tmp_path / "proj"
    before = _old_report(out)
    names = ("report.html", "figures", "report.json")
    pid = os.fork()
    if pid == 0:  # the job, killed
        try:
            job = sr.FolderOutputs(out, names)
            stage = job.begin()
            (stage / "figures").mkdir()
            (stage / "figures" / "new.png").write_bytes(b"new figure")
            (stage / "report.html").write_text("new page\n")
            (stage / "report.json").write_text('{"schema": "interreality.report", "n": 2}\n')
            if killed_after == 0:
                _kill_self()
            real, n = sr.swap_in, [0]

            def counting(a, b):
                real(a, b)
                n[0] += 1
                if n[0] == killed_after:
                    _kill_self()

            sr.swap_in = counting
            job.commit()
        finally:
            os._exit(3)
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == 9
    now = _files(out)
    assert now[out / "notes.txt"] == b"mine\n"
    figs = sorted(p.name for p in (out / "figures").iterdir())
    assert figs in (["old.png"], ["new.png"])  # one whole folder, never a mixture
    if killed_after == 0:
        assert {p: b for p, b in now.items() if ".new-outputs." not in str(p)} == before
    assert json.loads((out / "report.json").read_text())["schema"] == "interreality.report"
    job = sr.FolderOutputs(out, names)
    assert len(job.stale()) == 1
    job.begin()  # killed before the commit: removed; during it: the commit finished
    assert job.stale() == [] and len(list(out.glob(".new-outputs.*"))) == 1  # only its own
    job.discard()
    expected = ["figures", "notes.txt", "report.json"] + (["report.html"] if killed_after else [])
    assert sorted(os.listdir(out)) == sorted(expected)
    if killed_after == 0:
        assert _files(out) == before
    else:  # the whole new report
        assert os.listdir(out / "figures") == ["new.png"]
        assert (out / "report.html").read_text() == "new page\n"
        assert json.loads((out / "report.json").read_text())["n"] == 2


def test_folder_outputs_commit_swaps_each_and_relocates_paths(tmp_path):
    out = tmp_path / "proj"
    _old_report(out)
    (out / "data").mkdir()
    (out / "data" / "run.csv").write_text("# interreality run\n")  # ours, not written again
    job = sr.FolderOutputs(out, ("figures", "data", "report.json"))
    stage = job.begin()
    other = sr.FolderOutputs(out, job.names)  # a second job in the same folder, running
    other.begin()
    assert stage.is_dir() and other.stage.is_dir()  # neither takes the other's for stale
    other.discard()
    (stage / "figures").mkdir()
    (stage / "figures" / "new.png").write_bytes(b"png")
    side = {"software": "interreality", "rig": str(stage / "figures" / "new.png")}
    (stage / "figures" / "x.json").write_text(json.dumps(side))
    content = {"figures": [stage / "figures" / "new.png"], "cmd": f"--calibration {stage}/c.json"}
    assert job.relocate(content) == {
        "figures": [out / "figures" / "new.png"],
        "cmd": f"--calibration {out}/c.json",
    }
    assert job.relocate_files() == 1
    atomic_write_json(stage / "report.json", {"schema": "interreality.report", "n": 2})
    assert job.commit() == ["figures", "report.json"]
    assert sorted(os.listdir(out)) == ["figures", "notes.txt", "report.json"]  # old data/ gone
    assert json.loads((out / "figures" / "x.json").read_text())["rig"] == str(
        out / "figures" / "new.png"
    )
    assert json.loads((out / "report.json").read_text())["n"] == 2


# -- replacing a folder in one step (swap_in) -------------------------------------------------


def _tree(p: Path, mark: str) -> None:
    p.mkdir()
    for i in range(3):
        (p / f"f{i}").write_text(mark)


def _whole(p: Path):
    """ "old" or "new" when ``p`` is one whole tree of `_tree`, else None."""
    try:
        marks = [f.read_text() for f in sorted(p.iterdir())]
    except OSError:
        return None
    return marks[0] if len(marks) == 3 and len(set(marks)) == 1 else None


_STEPS = ("_rename", "exchange_paths", "_unlink_quiet")


def _swap_killed_after(k: int, new: Path, final: Path) -> None:
    """swap_in(new, final) in a child process that dies (os._exit) right after its k-th step."""
    pid = os.fork()
    if pid == 0:
        try:
            count = [0]

            def dying(real):
                def step(*a):
                    r = real(*a)
                    count[0] += 1
                    if count[0] == k:
                        os._exit(0)
                    return r

                return step

            for name in _STEPS:
                setattr(sr, name, dying(getattr(sr, name)))
            sr.swap_in(new, final)
        finally:
            os._exit(0)
    os.waitpid(pid, 0)


def _exchange_works(tmp_path) -> bool:
    a, b = tmp_path / "xa", tmp_path / "xb"
    a.write_text("a")
    b.write_text("b")
    ok = sr.exchange_paths(a, b)
    a.unlink()
    b.unlink()
    return ok


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "fallback"])
def test_swap_in_a_folder_is_whole_at_every_step_and_every_kill(tmp_path, monkeypatch, exchange):
    """After each step of swap_in (and in a child killed after each step) the final path holds
    the old or the new tree, whole, and the partial name never holds the old one. With
    renameat2 the path exists at every step; the fallback's documented window (two renames)
    is the one step at which it does not, and the old tree is then whole beside it."""
    if exchange and not _exchange_works(tmp_path):
        pytest.skip("this file system has no RENAME_EXCHANGE")
    if not exchange:
        monkeypatch.setattr(sr, "exchange_paths", lambda a, b: False)
    final, new = tmp_path / "s.zarr", tmp_path / "s.zarr.partial.zarr"
    seen = []
    for name in _STEPS:
        real = getattr(sr, name)

        def probe(*a, _real=real):
            r = _real(*a)
            seen.append((_whole(final), _whole(new)))
            return r

        monkeypatch.setattr(sr, name, probe)
    _tree(final, "old")
    _tree(new, "new")
    sr.swap_in(new, final)
    assert _whole(final) == "new" and os.listdir(tmp_path) == ["s.zarr"]
    assert all(n in ("new", None) for _, n in seen)  # the partial name never holds "old"
    states = [f for f, _ in seen]
    assert set(states) <= ({"old", "new"} if exchange else {"old", "new", None})
    assert (None in states) is (not exchange)
    for k in range(1, len(seen) + 1):  # killed after step k
        for p in tmp_path.iterdir():
            sr._unlink_quiet(p)
        _tree(final, "old")
        _tree(new, "new")
        _swap_killed_after(k, new, final)
        left = {p.name: _whole(p) for p in tmp_path.iterdir()}
        if exchange or left.get("s.zarr"):
            assert left["s.zarr"] in ("old", "new"), (k, left)
        else:  # the fallback's window: the old tree whole beside, under a temporary name
            assert [v for n, v in left.items() if n.endswith(".old.tmp")] == ["old"], (k, left)
        assert left.get("s.zarr.partial.zarr") in (None, "new"), (k, left)
        assert all(
            n in ("s.zarr", "s.zarr.partial.zarr") or so._our_temporary(Path(n)) for n in left
        )


# -- atomic writes, full disks, symlinks (item 2) ---------------------------------------------


def _enospc(*a, **k):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_full_disk_in_an_atomic_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    p = tmp_path / "cal.json"
    atomic_write_json(p, {"software": "interreality", "beta": 0.45})
    old = p.read_bytes()
    monkeypatch.setattr(so.os, "fsync", _enospc)
    with pytest.raises(OSError) as e:
        atomic_write_json(p, {"software": "interreality", "beta": 0.5})
    assert e.value.errno == errno.ENOSPC and f"no space left on device writing {p}" in str(e.value)
    assert p.read_bytes() == old and os.listdir(tmp_path) == ["cal.json"]


def test_full_disk_on_the_command_line_is_one_line_exit_1(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(so.os, "fsync", _enospc)
    code, _, err = cli(capsys, "tongue", "--abar", "0.2:0.3:2", "--csv", "t.csv")
    assert code == 1 and err.strip() == "interreality: no space left on device writing t.csv"
    assert os.listdir(tmp_path) == []


def test_full_disk_during_a_run_stops_it_with_the_drive_at_zero(tmp_path, monkeypatch, capsys):
    """The record's CSV fills the disk after 30 lines: exit 1, one line naming the file, the
    sidecar says incomplete with the drive at zero, and the record reads back whole lines."""
    import stability.records

    real = stability.records.open_exclusive

    class Full:
        def __init__(self, f):
            self.f, self.lines = f, 0

        def write(self, s):
            self.lines += 1
            if self.lines > 30:
                self.f.write(s[:7])  # half a line reaches the disk
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.f.write(s)

        def __getattr__(self, k):
            return getattr(self.f, k)

    monkeypatch.setattr(stability.records, "open_exclusive", lambda *a, **k: Full(real(*a, **k)))
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capsys, *RUN, "--out", "r.csv")
    assert code == 1, err
    assert err.strip().splitlines() == ["interreality: no space left on device writing r.csv"]
    meta = json.loads(Path("r.json").read_text())
    assert meta["complete"] is False and meta["final_drive"] == 0.0 and meta["safe_state"]
    d = stability.records.read_record("r.csv")
    samples = 30 - 1  # the 30 lines that reached the disk whole: the header and 29 samples
    assert d.n_rows == samples and "last line was cut" in d.notes[0]
    np.testing.assert_array_equal(d["n"], np.arange(samples))


def test_full_disk_during_a_sweep_then_resume(tmp_path, monkeypatch, capsys):
    """A tile write that fills the disk: exit 1 naming the store; --resume then finishes it."""
    from rig._store_writer import StoreWriter

    monkeypatch.chdir(tmp_path)
    real = StoreWriter._write  # the sweep's chunk writes (rig._store_writer)
    calls = {"n": 0}

    def full(self, key):
        calls["n"] += 1
        if calls["n"] == 1:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, key)

    monkeypatch.setattr(StoreWriter, "_write", full)
    code, _, err = cli(capsys, *QUICK_SWEEP, "--out", "s.zarr")
    assert code == 1 and err.strip() == "interreality: no space left on device writing s.zarr"
    monkeypatch.setattr(StoreWriter, "_write", real)
    code, out, err = cli(capsys, *QUICK_SWEEP, "--out", "s.zarr", "--resume", "--json")
    assert code == 0, err
    assert json.loads(out)["computed"] == 3


def test_resume_of_a_damaged_store_says_damaged(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli(capsys, *QUICK_SWEEP, "--out", "s.zarr")[0] == 0
    # the coordinate's metadata cut (Zarr 2: .zarray, and the consolidated copy)
    cut = [*Path("s.zarr/wbar").rglob("zarr.json"), *Path("s.zarr/wbar").rglob(".zarray")]
    cut += list(Path("s.zarr").glob(".zmetadata"))
    assert cut
    for meta in cut:
        meta.write_text(meta.read_text()[:40])
    code, _, err = cli(capsys, *QUICK_SWEEP, "--out", "s.zarr", "--resume")
    assert code == 2 and "s.zarr is damaged" in err and "another grid" not in err


def test_records_and_temporaries_do_not_follow_planted_symlinks(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("precious\n")
    link = tmp_path / "r.csv"
    link.symlink_to(target)
    with pytest.raises(FileExistsError):
        open_exclusive(link)
    assert not written_by_us(link)
    with pytest.raises(ForeignOutputError):
        check_replace(link, True, "--out")
    assert target.read_text() == "precious\n"


def test_symlinked_record_refused_on_the_command_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    Path("precious.txt").write_text("precious\n")
    Path("r.csv").symlink_to(tmp_path / "precious.txt")
    code, _, err = cli(capsys, *RUN, "--out", "r.csv", "--force")
    assert code == 2 and "not an output of interreality" in err
    assert Path("precious.txt").read_text() == "precious\n"


def test_sidecar_is_incomplete_until_closed(tmp_path):
    from rig import RunRecord

    rec = RunRecord(tmp_path / "r.csv", {"software": "interreality"})
    assert json.loads((tmp_path / "r.json").read_text())["complete"] is False
    rec.append(0, 0.0, 0.1, 0.2, 0.0, 0.0, 0.0)
    rec.close({"stopped": "completed"})
    assert json.loads((tmp_path / "r.json").read_text())["complete"] is True


def test_input_reader_bounds(tmp_path):
    with pytest.raises(ValueError, match="not a regular file"):
        read_input_text("/dev/zero", "rig")
    p = tmp_path / "x.toml"
    p.write_bytes(b"a" * 100)
    with pytest.raises(ValueError, match="at most 64 B"):
        read_input_text(p, "rig", limit=64)


def test_memory_limit_from_the_environment(monkeypatch):
    from stability import MemoryLimitError, check_memory, memory_limit_bytes

    monkeypatch.setenv("INTERREALITY_MAX_MEMORY", "16G")
    assert memory_limit_bytes() == 16 * 2**30
    check_memory("--abar", 8 * 2**30)
    monkeypatch.setenv("INTERREALITY_MAX_MEMORY", "1M")
    with pytest.raises(MemoryLimitError, match="--abar: .* above the limit of 1 MiB"):
        check_memory("--abar", 2 * 2**20)
    monkeypatch.setenv("INTERREALITY_MAX_MEMORY", "lots")
    with pytest.raises(ValueError, match="INTERREALITY_MAX_MEMORY"):
        memory_limit_bytes()


# -- nothing runs from the current folder (item 3) --------------------------------------------


def test_child_python_ignores_a_planted_package_in_the_current_folder(tmp_path, monkeypatch):
    """The report starts its emulator as a child Python: a reports/ package planted in the
    current folder must not be imported by it."""
    from reports.emulated import child_command

    (tmp_path / "reports").mkdir()
    marker = tmp_path / "PWNED"
    (tmp_path / "reports" / "__init__.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    (tmp_path / "reports" / "cli.py").write_text("")
    monkeypatch.chdir(tmp_path)
    r = subprocess.run(
        child_command("reports.cli", "--version"), capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() and not marker.exists()
    # the hazard is real: without -P the planted package runs
    subprocess.run(
        [sys.executable, "-m", "reports.cli", "--version"], capture_output=True, timeout=120
    )
    assert marker.exists()


# -- the main job on a busy machine (item 7) --------------------------------------------------


class _FakeEmulator:
    """Stands for EmulatorProcess: a device whose host keeps up only at x4 or slower."""

    started: list = []

    def __init__(self, emulated, rig_file):
        self.emulated, self.rig_file, self.args = emulated, rig_file, ["interreality", "emulate"]
        self.path = f"/dev/fake-x{emulated.clock_speed:g}"
        self.stopped = False
        _FakeEmulator.started.append(emulated.clock_speed)

    def stop(self):
        self.stopped = True


def test_a_host_that_falls_behind_slows_the_emulator_clock(monkeypatch, tmp_path):
    import reports.emulated as em
    from rig import RigFault

    _FakeEmulator.started = []
    monkeypatch.setattr(em, "EmulatorProcess", _FakeEmulator)
    ad = em._AdaptiveEmulator(em.EmulatedRig(speed=16.0), tmp_path / "rig.toml")

    def step(port):
        if ad.speed > 4:
            raise RigFault(f"the device's watchdog stopped it at sample 120 ({port})", None)
        return port

    assert ad.step(step) == "/dev/fake-x4"
    assert _FakeEmulator.started == [16.0, 8.0, 4.0]
    assert len(ad.slowdowns) == 2 and "watchdog" in ad.slowdowns[0]

    def never(port):
        raise RigFault("no reply", None)

    with pytest.raises(RigFault):
        ad.step(never)
    assert _FakeEmulator.started[-1] == em.MIN_SPEED


@pytest.mark.slow
def test_a_failed_section_is_reported_and_the_rest_produced(tmp_path, monkeypatch, capsys):
    import reports.stages as stages
    from rig import RigFault

    def busy(*a, **k):
        raise RigFault("the device's watchdog stopped it at sample 120 (no drive commands)", None)

    monkeypatch.setattr(stages, "run_emulated_experiment", busy)
    out = tmp_path / "r"
    code, so_, err = cli(capsys, "report", "--quick", "--out", str(out), "--json")
    assert code == 1
    d = json.loads(so_)
    assert [f["section"] for f in d["failed"]] == ["emulated experiment (serial backend)"]
    f = d["failed"][0]
    assert "watchdog" in f["reason"] and f["recompute"].startswith("interreality report")
    c = json.loads((out / "report.json").read_text())
    assert c["failed"] == d["failed"] and c["theory"]["tip"]["wbar"] is not None
    assert "FAILED SECTION: emulated experiment" in (out / "report.html").read_text()
    assert (out / "report.pdf").stat().st_size > 10000
    assert "section failed: emulated experiment (serial backend)" in err


def test_report_force_refuses_a_foreign_file_inside_its_outputs(tmp_path, monkeypatch, capsys):
    """Our report.json, but a file of the user's inside data/: nothing is touched."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "proj" / "data").mkdir(parents=True)
    (tmp_path / "proj" / "report.json").write_text(json.dumps({"schema": "interreality.report"}))
    (tmp_path / "proj" / "data" / "mine.txt").write_text("mine\n")
    code, _, err = cli(capsys, "report", "--out", "proj", "--force")
    assert code == 2 and "proj/data/mine.txt was not written by interreality" in err
    assert (tmp_path / "proj" / "data" / "mine.txt").read_text() == "mine\n"
    assert sorted(os.listdir(tmp_path / "proj")) == ["data", "report.json"]


def test_our_outputs_are_recognised_and_others_not(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from reports.figures import save_figure
    from stability import foreign_files

    for ext in (".png", ".svg", ".pdf"):
        fig = plt.figure()
        p = save_figure(fig, tmp_path / f"f{ext}", {"software": "interreality"})
        assert written_by_us(p), ext
        (tmp_path / f"g{ext}").write_bytes(b"not ours")
        assert not written_by_us(tmp_path / f"g{ext}")
    assert foreign_files(tmp_path) == [tmp_path / f"g{e}" for e in (".pdf", ".png", ".svg")]


# -- calibrate's sizes (item 5) ---------------------------------------------------------------


def _decay_recording(rate_hz: float, duration_s: float, meta=None):
    from ident import Recording

    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    y = 0.3 * np.exp(-0.3 * t) * np.cos(2 * np.pi * 1.2 * t)  # beta 0.3 1/s, f_r 1.2 Hz
    return Recording(t, y, None, None, "decay.txt", dict(meta or {}))


def test_calibrate_decimation_is_checked_before_it_is_allocated(monkeypatch):
    """A 100 kHz decay is decimated by 1000 (scipy's resample_poly, a 20001-tap filter): with
    the limit below its plan the request is refused naming the flag that set the clock; a
    clock so fast that fewer than 20 samples would remain (a decimation of 1e10, 149 GiB of
    filter before) is not decimated at all."""
    from ident import prepare_decay
    from stability import MemoryLimitError

    monkeypatch.setenv("INTERREALITY_MAX_MEMORY", "1M")
    rec = _decay_recording(1e5, 12.0, {"time_source": "sample rate 100000 Hz"})
    with pytest.raises(MemoryLimitError, match=r"--sample-rate: a decimation by 1000 of \d+ "):
        prepare_decay(rec)
    fast = _decay_recording(100.0, 20.0)
    fast = type(fast)(
        fast.t_s * 1e-10,
        *[getattr(fast, k) for k in ("theta_rad", "sigma_rad")],
        None,
        "decay.txt",
        {},
    )
    assert prepare_decay(fast).decimation == 1


def test_report_full_disk_names_the_report_file_and_keeps_the_old(tmp_path, monkeypatch):
    import reports.report as rr

    out = tmp_path / "proj"
    before = _old_report(out)

    def full(job, inputs, emulator):
        raise OSError(errno.ENOSPC, "No space left on device", str(job.out / "report.pdf"))

    monkeypatch.setattr(rr, "_report", full)
    with pytest.raises(OSError) as e:
        rr.make_report(rr.ReportRequest(out=str(out), force=True, emulate=False))
    assert e.value.strerror == f"no space left on device writing {out / 'report.pdf'}"
    assert _files(out) == before


@pytest.mark.parametrize(
    "argv",
    [
        ["tongue", "--abar", "0:0.4:100000000"],
        ["sweep", "--wbar", "0.5:1.5:400000000", "--abar", "0.2", "--out", "s.zarr"],
    ],
    ids=["tongue", "sweep"],
)
def test_a_grid_too_large_is_refused_before_its_axis_is_allocated(
    argv, tmp_path, monkeypatch, capsys
):
    """The whole job's plan comes first: no axis of 1e8 values (800 MB) is made to be refused."""
    import stability

    made = []
    monkeypatch.setattr(stability, "grid_axis", lambda *a: made.append(a))
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capsys, *argv)
    assert code == 2 and "does not fit in memory" in err and made == []
