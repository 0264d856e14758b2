"""Undetermined runs are reported as such: a grid row they leave open is not "below the tip",
and a run's summary says what would decide it."""

import json

import numpy as np
import xarray as xr
import zarr
from conftest import cli as _cli

from rig import grid_boundary, state_counts
from stability import STATE_CODES, sampled_boundaries

D, M, U, R = (STATE_CODES[k] for k in ("dual", "mixed", "undetermined", "runaway"))


def _grid(states):
    st = np.array(states, np.int8)
    return xr.Dataset(
        {"state": (("abar", "wbar"), st)},
        coords={"abar": np.linspace(0.1, 0.4, st.shape[0]), "wbar": np.linspace(0.5, 1.7, 7)},
    )


def test_reasons_follow_the_states_of_the_row():
    w = np.linspace(0.5, 1.7, 7)
    ds = _grid(
        [
            [D, D, D, D, D, D, D],  # every run at rest: below the tip
            [D, D, U, U, U, D, D],  # nothing locked, but not every run decided
            [D, U, M, M, M, U, D],  # locked, with undetermined runs beside the edges
            [D, D, M, M, M, D, D],  # locked, the edges decided to a grid step
            [R, R, R, D, R, R, R],  # over the top or at rest: no locking
            [M, M, M, D, D, D, D],  # the mixed run touches the grid's end
            [D, D, D, -1, -1, D, D],  # not computed yet (an interrupted store)
        ]
    )
    b = grid_boundary(ds)
    assert b.edge == [
        "below_tip",
        "undetermined",
        None,
        None,
        "below_tip",
        "beyond_range",
        "undetermined",
    ]
    assert np.isnan(b.wbar_low[[0, 1, 4]]).all() and np.isnan(b.wbar_high[[0, 1, 4]]).all()
    # the mixed run's ends, halfway to the next grid point (the grid's own definition)
    for i in (2, 3):
        assert b.wbar_low[i] == 0.5 * (w[1] + w[2]) and b.wbar_high[i] == 0.5 * (w[4] + w[5])
    assert np.isnan(b.wbar_low[5]) and b.wbar_high[5] == 0.5 * (w[2] + w[3])
    st = ds["state"].values
    assert state_counts(st) == {
        name: int(np.count_nonzero(st == code)) for name, code in STATE_CODES.items()
    }
    assert state_counts(st)["undetermined"] == 5 and state_counts([-1, -1]) == dict.fromkeys(
        STATE_CODES, 0
    )


def test_sweep_near_the_tip_reports_its_undetermined_rows(capsys, tmp_path):
    # abar 0.11 and 0.12 lie above the sampled tongue's tip (about 0.09 at the paper's
    # beta 0.45 1/s, f_r 1.57 Hz, dt 35 ms); inside their sampled edges the rest state is
    # unstable, but its growth is so slow that no 45 s run there ends locked
    out = tmp_path / "t.zarr"
    args = ["sweep", "--wbar", "0.9:1.1:21", "--abar", "0.11:0.12:2", "--out", str(out)]
    code, text, _ = _cli(capsys, *args, "--json")
    assert code == 0
    d = json.loads(text)
    g = zarr.open_group(str(out), mode="r")
    st = g["state"][:]
    s = sampled_boundaries(np.array([0.11, 0.12]))
    w = np.linspace(0.9, 1.1, 21)
    for i, row in enumerate(d["boundaries"]):
        inside = (w > s.wbar_low[i]) & (w < s.wbar_high[i])
        assert inside.sum() >= 5  # the theory puts points of the row inside the tongue
        assert not (st[i] == M).any()  # and none of them locked in 45 s
        assert row["edge"] == "undetermined" and row["wbar_low"] is None
        assert row["undetermined"] == int((st[i] == U).sum()) > 0
    assert d["states"] == {k: int((st == c).sum()) for k, c in STATE_CODES.items()}
    assert sum(d["states"].values()) == d["points"] == 42
    # the summary says so, and bisection with lengthened runs decides the rows
    code, text, _ = _cli(capsys, *args, "--force")
    assert code == 0
    assert f"0 mixed, {d['states']['undetermined']} undetermined" in text
    assert "abar 0.110: - .. - undetermined (" in text and "--refine or --settle" in text
    # run on until settled, the rows lock: the text gives the settled edges too
    code, text, _ = _cli(capsys, *args, "--force", "--settle")
    assert code == 0
    settled = text.split("settled (each point run on until settled, at most 600 s)")[1]
    assert "abar 0.110: 0." in settled and "abar 0.120: 0." in settled
    assert "--refine or --settle" not in text
    code, text, _ = _cli(capsys, *args, "--force", "--refine", "--json")
    rows = json.loads(text)["boundaries"]
    for i, row in enumerate(rows):
        # within 0.005 of the sampled edges near the tip (docs/sweeps.md: to 0.0025 from
        # the tip + 0.02 on)
        assert row["edge"] is None
        assert abs(row["wbar_low"] - s.wbar_low[i]) < 0.005
        assert abs(row["wbar_high"] - s.wbar_high[i]) < 0.005


def test_an_undetermined_run_says_what_would_decide_it(capsys, tmp_path):
    # (wbar 1.0, abar 0.11): inside the sampled tongue (edges about 0.96 and 1.05), where
    # the locked amplitude grows slowly; 45 s leave it growing, 90 s lock it
    args = ["run", "--wbar", "1.0", "--abar", "0.11"]
    code, text, _ = _cli(capsys, *args, "--out", str(tmp_path / "a.csv"))
    assert code == 0
    assert "state: undetermined" in text
    assert "undetermined: still growing after 45 s" in text and "--duration" in text
    code, text, _ = _cli(capsys, *args, "--duration", "90", "--out", str(tmp_path / "b.csv"))
    assert code == 0 and "state: mixed" in text and "undetermined:" not in text


def test_a_response_not_run_until_settled_claims_no_hysteresis():
    # abar = 0.364: the sampled edges are 0.7117 and 1.4977 (docs/python.md); near them the
    # two directions' 45 s runs end differently (an undetermined run against a settled
    # one), which the settled response shows is no hysteresis (onset supercritical)
    from rig import SweepSpec, response_curve
    from stability import LoopParameters, grid_axis

    spec = SweepSpec(grid_axis(0.65, 1.55, 31), [0.364], LoopParameters())
    fixed = response_curve(spec, settle=None)
    edges = (0.7117, 1.4977)
    near = [w for w in fixed.unsettled_differences if min(abs(w - e) for e in edges) < 0.05]
    assert near and fixed.hysteresis == []
    d = fixed.to_dict()
    assert d["hysteresis"] == [] and d["unsettled_differences"] == list(fixed.unsettled_differences)
    assert fixed.hysteresis_note.startswith("hysteresis not assessed")
    assert "hysteresis at" not in fixed.summary()
    settled = response_curve(spec)
    assert not [w for w in settled.hysteresis if min(abs(w - e) for e in edges) < 0.05]
    assert settled.hysteresis_note.startswith("no hysteresis at the edges")


def test_refining_a_partial_grid_runs_the_points_not_computed():
    # the points outside the lower edge (about 0.76 at abar 0.3) not computed yet: the
    # bisection must not take them for inside; its truth is the refined whole grid
    from rig import SweepSpec, refine_boundary, sweep
    from stability import LoopParameters, grid_axis

    spec = SweepSpec(grid_axis(0.6, 1.0, 9), [0.3], LoopParameters())
    ds = sweep(spec).dataset
    whole = refine_boundary(spec, ds)
    st = ds["state"].values
    assert st[0, 2] == D and st[0, 3] in (D, U)  # wbar 0.70 and 0.75 outside
    part = ds.copy(deep=True)
    part["state"].values[0, 1:4] = -1
    got = refine_boundary(spec, part)
    assert abs(got.boundary.wbar_low[0] - whole.boundary.wbar_low[0]) <= 0.002
    assert 0.74 < got.boundary.wbar_low[0] < 0.78
