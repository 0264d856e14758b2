"""Edges by tracing (`rig.trace_edges`, ``sweep --trace``) against bisection on a grid."""

import json

import numpy as np
import pytest
from conftest import cli

from rig import SweepSpec, TraceRequest, refine_edges, sweep, trace_edges
from stability import LoopParameters


def test_tracing_agrees_with_bisection_on_the_grid_and_with_the_sampled_theory():
    # two rows of the paper's loop: the grid's own bisection (`refine_edges`, grid step
    # 0.01, bisected to 0.002 with lengthened runs) and tracing (brackets from the
    # sampled-data theory, bisected to 0.002 in lanes) bracket the same simulated edges;
    # both are within 0.002 of each other (measured: 7e-5 .. 7e-4) and, from the tip
    # + 0.1 on, within 0.006 of the sampled-data boundary (the target; measured
    # 6e-4 .. 3e-3)
    a = np.array([0.2, 0.35])
    spec = SweepSpec(np.arange(0.6, 1.6001, 0.01), a, LoopParameters(), tile=500)
    grid = refine_edges(spec, sweep(spec, workers=2).dataset)["boundaries"]
    tr = trace_edges(TraceRequest(tuple(a), wbar_min=0.5, wbar_max=1.7))
    assert tr.runs > 0 and tr.rounds >= 4
    for g, t, th in zip(grid, tr.boundaries, tr.theory, strict=True):
        assert t["edge"] is None and g["edge"] is None
        for k in ("wbar_low", "wbar_high"):
            assert abs(t[k] - g[k]) <= 0.002, (k, t, g)
            assert abs(t[k] - th[k]) <= 0.006, (k, t, th)


def test_trace_on_the_command_line_writes_no_grid(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(
        capsys,
        "sweep",
        "--trace",
        "--abar",
        "0.05:0.3:2",
        "--wbar-min",
        "0.5",
        "--wbar-max",
        "1.7",
        "--tol",
        "0.004",
        "--json",
    )
    assert code == 0, err
    d = json.loads(out)
    assert {"boundaries", "elapsed_s", "runs", "theory", "out"} <= set(d)
    below, row = d["boundaries"]
    assert below["edge"] == "below_tip" and below["wbar_low"] is None  # under the tip 0.09
    assert row["edge"] is None and 0.74 < row["wbar_low"] < 0.78 and 1.35 < row["wbar_high"] < 1.39
    assert d["runs"] > 0 and d["out"] is None
    assert list(tmp_path.iterdir()) == []  # no store, no default folder


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--wbar", "0.5:1:3"], "--wbar: not used with --trace"),
        (["--refine"], "--refine: not used with --trace"),
        (["--resume"], "--resume: not used with --trace"),
        (["--processes"], "--processes: not used with --trace"),
        (["--plot", "p.png"], "--plot: not used with --trace"),
        (["--noise", "1e-3"], "--trace: traces the paper's simulated loop"),
        (["--backend", "serial:/dev/null"], "--trace: traces the paper's simulated loop"),
        (["--tol", "0"], "--tol: expected a number from 1e-6"),
        (["--tol", "5"], "--tol: expected a number from 1e-6"),
        (["--tol", "nan"], "--tol: expected a finite number"),
        (["--wbar-min", "0"], "--wbar-min: expected a number > 0"),
        (["--wbar-min", "1.2", "--wbar-max", "1.1"], "--wbar-max: expected a number > --wbar-min"),
        (["--out", "t.zarr"], "--out: with --trace, expected a file ending in .json"),
        (["--ar", "-1"], "--ar: expected a number > 0"),
    ],
)
def test_bad_trace_requests_are_refused(capsys, tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(capsys, "sweep", "--trace", "--abar", "0.2", *args)
    assert code == 2 and out == ""
    assert err.startswith("interreality: ") and message in err and err.count("\n") == 1, err


def test_trace_flags_without_trace_and_bad_rows_are_refused(capsys):
    code, _, err = cli(capsys, "sweep", "--wbar", "0.9:1:2", "--abar", "0.2", "--tol", "0.01")
    assert code == 2 and "--tol: only used with --trace" in err
    code, _, err = cli(capsys, "sweep", "--abar", "0.2")
    assert code == 2 and "--wbar: required" in err
    code, _, err = cli(capsys, "sweep", "--trace", "--abar", "-0.1")
    assert code == 2 and "--abar: expected values >= 0" in err
    with pytest.raises(ValueError, match="tol"):
        TraceRequest((0.2,), tol=-1.0)
    with pytest.raises(ValueError, match="abar"):
        TraceRequest(())
