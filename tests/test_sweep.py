"""Sweeps: the batch engine against single runs, resumable stores, Dask, edges."""

import json
import shutil
import signal
import time

import numpy as np
import pytest
from conftest import cli as _cli
from conftest import cli_process, cli_run, emulator, steps

from rig import (
    RunSpec,
    SweepSpec,
    grid_edges,
    open_sweep,
    read_record,
    response_curve,
    run_experiment,
    run_points,
    sweep,
)
from stability import STATE_CODES, LoopParameters, grid_axis, sampled_boundaries


def test_batch_equals_single_runs(tmp_path):
    pts = [(0.98, 0.19), (0.72, 0.22), (1.3, 0.35), (1.0, 0.6)]
    r = run_points(LoopParameters(), [p[0] for p in pts], [p[1] for p in pts], n_steps=steps(45))
    for k, (w, a) in enumerate(pts):
        o = run_experiment(RunSpec(LoopParameters.from_abar(w, a)), tmp_path / f"{k}.csv")
        d = o.to_dict()
        assert d["X"] == r.X[k] or (d["X"] is None and np.isnan(r.X[k]))  # bit for bit
        assert STATE_CODES[d["state"]] == r.state[k]
        th = read_record(o.record)["theta_rad"]
        assert th[-1] == d["theta_final"]
    par = run_points(
        LoopParameters(), [p[0] for p in pts], [p[1] for p in pts], n_steps=steps(45), parallel=True
    )
    np.testing.assert_array_equal(par.X, r.X)


def test_simulated_edges_against_the_sampled_boundary():
    # abar from the tip + 0.02 up to 0.4, grid step 0.005 in wbar
    a = np.array([0.15, 0.25, 0.35])
    spec = SweepSpec(np.arange(0.6, 1.65, 0.005), a, LoopParameters(), tile=500)
    e = grid_edges(sweep(spec).dataset)
    s = sampled_boundaries(a)
    for i, row in enumerate(e):
        assert abs(row["wbar_low"] - s.wbar_low[i]) <= 0.012, (row, s.rows()[i])
        assert abs(row["wbar_high"] - s.wbar_high[i]) <= 0.02, (row, s.rows()[i])


@pytest.mark.slow
def test_resume_after_sigkill_equals_uninterrupted(tmp_path):
    out = tmp_path / "s.zarr"
    args = [
        "sweep",
        "--wbar",
        "0.6:1.5:400",
        "--abar",
        "0.1:0.4:120",
        "--duration",
        "45",
        "--workers",
        "1",
        "--out",
        str(out),
        "--quiet",
        "--json",
    ]
    # rows of 400 points: the store's chunks hold 40 rows (rig._store_writer.CHUNK_POINTS,
    # 16384 points), three on this grid, and the writer stores each once its points are
    # done, so a kill after the first chunk lands while one or two are still to be
    # computed (a chunk takes about 0.8 s on one thread); one numba thread leaves the
    # other core to the store's threads and to this test's polling, so that the kill
    # lands while the sweep computes however loaded the machine is
    total = 400 * 120
    # the reader warmed first (xarray and dask.array imported: seconds on a loaded machine,
    # longer than the sweep takes to store its first chunks and finish)
    tiny = SweepSpec(np.array([1.0]), np.array([0.2]), LoopParameters())
    open_sweep(sweep(tiny, tmp_path / "warm.zarr").path)["done"].values.sum()
    proc = cli_process(*args)
    t = time.time()
    while time.time() - t < 60:
        if out.exists() and (out / "done").exists():
            try:
                n = int(open_sweep(out)["done"].values.sum())
            except Exception:
                n = 0
            if n >= 16000:
                break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    done = int(open_sweep(out)["done"].values.sum())
    assert 0 < done < total
    r = cli_run(*args[:-2], "--resume", "--quiet", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["computed"] == total - done
    full = sweep(
        # the command line's grid (START:STOP:COUNT to 12 significant digits)
        SweepSpec(
            grid_axis(0.6, 1.5, 400), grid_axis(0.1, 0.4, 120), LoopParameters(), duration_s=45.0
        ),
        workers=2,
    ).dataset
    got = open_sweep(out).load()
    np.testing.assert_array_equal(got["state"].values, full["state"].values)
    np.testing.assert_array_equal(got["X"].values, full["X"].values)
    assert got["done"].values.all()


@pytest.mark.slow
def test_dask_local_cluster_equals_local():
    from distributed import LocalCluster

    spec = SweepSpec(np.linspace(0.6, 1.5, 30), np.array([0.2, 0.3]), LoopParameters(), tile=10)
    local = sweep(spec).dataset
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = sweep(spec, scheduler=cluster.scheduler_address).dataset
    np.testing.assert_array_equal(remote["state"].values, local["state"].values)
    np.testing.assert_array_equal(remote["X"].values, local["X"].values)


def test_threads_and_worker_processes_equal_local():
    spec = SweepSpec(np.linspace(0.6, 1.5, 20), np.array([0.2, 0.3]), LoopParameters(), tile=10)
    a = sweep(spec).dataset
    b = sweep(spec, workers=2).dataset
    c = sweep(spec, workers=2, processes=True).dataset
    np.testing.assert_array_equal(a["X"].values, b["X"].values)
    np.testing.assert_array_equal(a["X"].values, c["X"].values)


def test_response_curve_switches_inside_the_sampled_edges():
    # The paper's Fig. 4: abar = 0.364
    r = response_curve(SweepSpec(np.linspace(0.6, 1.6, 51), np.array([0.364]), LoopParameters()))
    s = sampled_boundaries([0.364])
    lo, hi = s.wbar_low[0], s.wbar_high[0]
    for d in (r.up, r.down):
        w = np.array(d["wbar"])
        st = np.array(d["state"], dtype=object)
        mixed = w[st == "mixed"]
        # locked only inside the sampled edges (one grid step of 0.02 of slack) ...
        assert mixed.min() >= lo - 0.02 and mixed.max() <= hi + 0.02
        # ... from close to the lower edge, and at rest well outside
        assert mixed.min() <= lo + 0.05
        assert (st[w < lo - 0.03] == "dual").all() and (st[w > hi + 0.08] == "dual").all()
        assert (st[(w > lo + 0.03) & (w < 1.05)] == "mixed").all()
    # the down sweep, started at rest beyond the upper edge, locks close to it
    dm = np.array(r.down["wbar"])[np.array(r.down["state"], dtype=object) == "mixed"]
    assert dm.max() >= hi - 0.06
    assert isinstance(r.hysteresis, list)


def test_store_attrs_and_a_v_a_r(tmp_path):
    spec = SweepSpec(np.linspace(0.8, 1.2, 5), np.array([0.2, 0.3]), LoopParameters(), a_r=0.25)
    res = sweep(spec, tmp_path / "a.zarr")
    ds = open_sweep(res.path)
    assert ds.attrs["beta"] == 0.45 and ds.attrs["a_r_fixed"] == 0.25 and ds.attrs["version"]
    np.testing.assert_allclose(ds["a_v"].values, np.array([0.2, 0.3]) ** 2 / 0.25)
    assert ds["state"].attrs["flag_meanings"] == "dual mixed undetermined runaway"


def test_sweep_json_and_bad_inputs(capsys, tmp_path):
    out = tmp_path / "j.zarr"
    code, so, _ = _cli(
        capsys,
        "sweep",
        "--wbar",
        "0.7:1.3:13",
        "--abar",
        "0.2:0.3:2",
        "--out",
        str(out),
        "--plot",
        str(tmp_path / "j.png"),
        "--json",
    )
    assert code == 0
    d = json.loads(so)
    assert d["points"] == 26 and d["computed"] == 26 and d["out"] == str(out)
    assert d["boundaries"][0]["wbar_low"] is not None and d["mixed"] > 0
    bad = [
        (["--wbar", "0.7:1.3", "--abar", "0.2"], "--wbar: expected START:STOP:COUNT"),
        (["--wbar", "0.7:1.3:0", "--abar", "0.2"], "--wbar: expected a COUNT >= 1"),
        (["--wbar", "0.7:1.3:5", "--abar", "x"], "--abar: expected a number or START:STOP:COUNT"),
        (["--trace", "--abar", "0.1,0.2"], "--abar: expected a number or START:STOP:COUNT"),
        (["--wbar", "0.5:1.5:100000", "--abar", "0:0.4:100000"], "does not fit in memory"),
        (["--wbar", "0.7:1.3:5", "--abar", "0.2", "--out", str(out)], "exists"),
        (
            ["--wbar", "0.7:1.3:6", "--abar", "0.2:0.3:2", "--out", str(out), "--resume"],
            "another grid",
        ),
        (
            [
                "--wbar",
                "0.7:1.3:13",
                "--abar",
                "0.2:0.3:2",
                "--beta",
                "0.5",
                "--out",
                str(out),
                "--resume",
            ],
            "was made with beta",
        ),
        (
            [
                "--wbar",
                "0.7:1.3:5",
                "--abar",
                "0.2",
                "--scheduler",
                "tcp://127.0.0.1:9",
                "--out",
                str(tmp_path / "s.zarr"),
            ],
            "cannot reach",
        ),
        (
            ["--wbar", "0.7:1.3:5", "--abar", "0.2", "--noise", "1e-3", "--drive-limit", "abc"],
            "--drive-limit: expected a number",
        ),
        (
            ["--wbar", "0.7:1.3:5", "--abar", "0.2", "--noise", "1e-3"]
            + ["--backend", "serial:/dev/null"],
            "realism flags describe the sim backend",
        ),
    ]
    for args, msg in bad:
        code, so, err = _cli(capsys, "sweep", *args)
        assert code == 2 and msg in err, (args, err)
        assert len(err.strip().splitlines()) == 1
    code, so, _ = _cli(
        capsys,
        "response",
        "--abar",
        "0.364",
        "--wbar",
        "0.6:1.6:11",
        "--json",
        "--out",
        str(tmp_path / "resp.json"),
    )
    r = json.loads(so)
    assert set(r) >= {"up", "down", "hysteresis"} and len(r["up"]["wbar"]) == 11
    shutil.rmtree(out)


@pytest.mark.slow
def test_refined_edges_match_the_sampled_boundary_to_0005():
    # abar from the tip + 0.02 (0.12) to 0.4 at dt = 35 ms: within max(grid, 0.005)
    from rig import refine_edges

    a = np.array([0.12, 0.2, 0.3, 0.4])
    spec = SweepSpec(np.linspace(0.6, 1.6, 51), a, LoopParameters())
    ref = refine_edges(spec, sweep(spec).dataset)
    s = sampled_boundaries(a)
    for i, row in enumerate(ref["boundaries"]):
        assert abs(row["wbar_low"] - s.wbar_low[i]) <= 0.005, (row, s.rows()[i])
        assert abs(row["wbar_high"] - s.wbar_high[i]) <= 0.005, (row, s.rows()[i])
    assert ref["tolerance"] == 0.002 and ref["lengthened_runs"] >= 0


def test_netcdf_output(tmp_path):
    import xarray as xr

    spec = SweepSpec(np.linspace(0.8, 1.2, 5), np.array([0.2, 0.3]), LoopParameters())
    res = sweep(spec, tmp_path / "s.nc")
    assert res.path.endswith("s.nc") and not (tmp_path / "s.nc.partial.zarr").exists()
    ds = xr.open_dataset(tmp_path / "s.nc")  # the project's dependencies (scipy) suffice
    np.testing.assert_array_equal(ds["state"].values, res.dataset["state"].values)
    assert ds.attrs["beta"] == 0.45


@pytest.mark.slow
def test_experimental_campaign_against_the_emulator(capsys, tmp_path):
    from rig import RigDescription, write_rig

    rig = write_rig(RigDescription(), tmp_path / "rig.toml")
    emu = emulator("--speed", "16", "--rig", str(rig))
    port = emu.path
    try:
        out = tmp_path / "c.zarr"
        code, so, err = _cli(
            capsys,
            "sweep",
            "--backend",
            f"serial:{port}",
            "--max-overruns",
            "80",  # rig.late_reply_limit(16): the emulator runs 16 times real time
            "--rig",
            str(rig),
            "--wbar",
            "0.9:1.6:2",
            "--abar",
            "0.3",
            "--duration",
            "30",
            "--out",
            str(out),
            "--json",
        )
        assert code == 0, err
        assert "campaign of 2 runs" in err
        d = json.loads(so)
        ds = open_sweep(out)
        assert ds["done"].values.all() and ds.attrs["backend"] == f"serial:{port}"
        np.testing.assert_allclose(ds["a_r"].values, RigDescription().a_r)
        # wbar = 0.9 lies inside the tongue at abar = 0.3 (locked, or still settling
        # after 45 s with the DAC's 12 bits and its clamp), 1.6 far outside it
        st = list(ds["state"].values[0])
        assert st[0] in (1, 2) and ds["X"].values[0, 0] > 0.1 and st[1] == 0
        assert len(list((tmp_path / "c.zarr.runs").glob("*.csv"))) == 2
        assert d["points"] == 2 and d["computed"] == 2
    finally:
        emu.stop()


def test_workers_flag_reaches_the_sweep(capsys, tmp_path, monkeypatch):
    import rig

    seen = {}

    def fake(spec, out, **kw):
        seen.update(kw)
        return sweep(spec)

    monkeypatch.setattr(rig, "sweep", fake)  # the command imports rig.sweep where it runs
    code, _, err = _cli(
        capsys,
        "sweep",
        "--wbar",
        "0.9:1.1:3",
        "--abar",
        "0.2",
        "--workers",
        "1",
        "--out",
        str(tmp_path / "w.zarr"),
        "--json",
    )
    assert code == 0, err
    assert seen["workers"] == 1


def test_refined_sweep_plot_draws_the_edges_its_json_holds(capsys, tmp_path, monkeypatch):
    # sweep --refine --plot: the figure's simulated edges are the refined ones of the JSON,
    # not the grid's midpoints recomputed.
    import reports.figures as figures

    drawn = {}
    real = figures.plot_sweep

    def spy(ds, path=None, **kw):
        fig = real(ds, None, **kw)
        drawn["lines"] = [
            (ln.get_xdata(), ln.get_ydata())
            for ln in fig.axes[0].lines
            if ln.get_label().startswith("simulation")
        ]
        return real(ds, path, **kw)

    monkeypatch.setattr(figures, "plot_sweep", spy)
    code, so, _ = _cli(
        capsys,
        "sweep",
        "--wbar",
        "0.7:1.5:5",
        "--abar",
        "0.3",
        "--refine",
        "--out",
        str(tmp_path / "s.zarr"),
        "--plot",
        str(tmp_path / "s.png"),
        "--json",
    )
    assert code == 0
    rows = json.loads(so)["boundaries"]
    lo_x, lo_y = drawn["lines"][0]
    assert list(lo_y) == [r["abar"] for r in rows]
    assert list(lo_x) == [r["wbar_low"] for r in rows]
    grid = grid_edges(open_sweep(tmp_path / "s.zarr"))
    assert [r["wbar_low"] for r in grid] != [r["wbar_low"] for r in rows]  # refining moved them


def test_resume_refuses_a_store_made_by_another_step_version(capsys, tmp_path):
    # a store records the loop step's version (stability.STEP_VERSION) and the realism of
    # the loop (velocity mode, damping model): resuming it with other numbers is refused
    import zarr

    from stability import STEP_VERSION

    out = tmp_path / "s.zarr"
    args = ["sweep", "--wbar", "0.9:1.1:3", "--abar", "0.2", "--out", str(out), "--quiet"]
    assert _cli(capsys, *args)[0] == 0
    ds = open_sweep(out)
    assert ds.attrs["step_version"] == STEP_VERSION
    assert json.loads(ds.attrs["damping_r"])["quadratic_per_rad"] == 0.0
    assert ds.attrs["velocity"] == "state"
    zarr.open_group(str(out), mode="r+").attrs["step_version"] = "an older step"
    code, _, err = _cli(capsys, *args, "--resume")
    assert code == 2 and "step_version" in err and "an older step" in err, err
