"""The Python API explains itself: repr, summary() and HTML of every result, reports.plot.

Truth: each summary() holds the numbers of its result object (checked against
the object's own fields), the tongue's summary is the text the command prints,
and the lower floors do not import matplotlib (checked in a fresh interpreter).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import reports
from ident import Recording, calibrate_recording
from rig import RunSpec, SweepSpec, response_curve, run_experiment, sweep
from stability import LoopParameters, TongueRequest, compute_tongue, grid_axis


def _check_display(obj, *facts):
    r = repr(obj)
    assert r.startswith(f"<{type(obj).__name__}: ") and "\n" not in r and len(r) < 200
    s = obj.summary()
    assert s.endswith("\n") and len(s.splitlines()) >= 1
    h = obj._repr_html_()
    assert h.startswith("<div>") and type(obj).__name__ in h and "<pre" in h
    for f in facts:
        assert f in s, (f, s)
    return s


def test_tongue_displays_and_plots():
    t = compute_tongue(TongueRequest(abar=grid_axis(0.0, 0.4, 5)))
    s = _check_display(t, f"{t.tip.abar:7.4f}", "beta = 0.45 1/s")
    # the summary is what the command prints
    from reports.commands.tongue import _summary

    class W(list):
        write = list.append

    w = W()
    _summary(t.to_dict(), w)
    assert "".join(w) == s
    fig = reports.plot(t)
    assert fig.axes and fig.axes[0].get_xlabel()


def test_run_sweep_response_display_and_plot(tmp_path):
    import matplotlib.pyplot as plt

    o = run_experiment(RunSpec(LoopParameters.from_abar(1.0, 0.3), duration_s=30.0))
    d = o.to_dict()
    _check_display(o, f"state: {d['state']}", f"{d['steps']} steps")
    fig, ax = plt.subplots()
    assert reports.plot(o, ax=ax) is fig and len(ax.lines) == 2  # theta and phi
    spec = SweepSpec(grid_axis(0.9, 1.1, 3), np.array([0.3]), LoopParameters(), duration_s=30.0)
    res = sweep(spec, tmp_path / "s.zarr")
    mixed = int((res.dataset["state"].values == 1).sum())
    _check_display(res, "3 wbar x 1 abar = 3 points", f"mixed {mixed}")
    assert reports.plot(res).axes
    curve = response_curve(spec, "up")
    _check_display(curve, "up: mixed for wbar in", f"abar = {curve.abar:g}")
    fig, ax = plt.subplots()
    assert reports.plot(curve, ax=ax) is fig
    plt.close("all")


def test_calibration_displays_and_plots():
    # a linear decay in closed form: beta 0.45 1/s, f_r 1.57 Hz (the paper's values)
    t = np.arange(0, 15, 0.035)
    w0 = 2 * np.pi * 1.57
    wd = np.sqrt(w0**2 - 0.45**2)
    th = 0.2 * np.exp(-0.45 * t) * np.cos(wd * t)
    q = 2 * np.pi / 4096
    fit = calibrate_recording(Recording(t, q * np.round(th / q), None, q, "decay"), "linear")
    from ident import calibrate as _cal  # noqa: F401  (the public job)
    from ident.calibrate import CalibrationResult

    res = CalibrationResult(
        [fit],
        fit.beta,
        fit.beta_sigma,
        fit.f_r,
        fit.f_r_sigma,
        fit.cov,
        None,
        None,
        fit.damping_model,
        [],
        [],
    )
    _check_display(res, f"beta = {fit.beta:.5g}", "linear damping")
    assert abs(fit.beta - 0.45) < 0.02 and abs(fit.f_r - 1.57) < 0.005
    assert reports.plot(res).axes


def test_plot_refuses_what_it_cannot_draw():
    with pytest.raises(TypeError, match="result: expected a TongueResult"):
        reports.plot(object())


def test_lower_floors_do_not_import_matplotlib_or_reports():
    # their sources name neither (python-control, a dependency, may load matplotlib itself)
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for pkg in ("stability", "ident", "rig"):
        for f in (root / pkg).glob("*.py"):
            for node in ast.walk(ast.parse(f.read_text())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    names = [node.module or ""]
                for n in names:
                    assert n.split(".")[0] not in ("matplotlib", "reports"), (f, n)
    # and importing them loads no module of the top floor
    code = (
        "import sys, stability, ident, rig; "
        "print(any(m.startswith('reports') for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_grid_axes_are_the_numbers_written():
    a = grid_axis(0.0, 0.4, 41)
    assert a[30] == 0.3 and a[15] == 0.15 and a[-1] == 0.4
    # start + i (stop - start) / (count - 1) to 12 significant digits
    i = np.arange(41)
    np.testing.assert_allclose(a, 0.0 + i * 0.4 / 40, rtol=1e-12, atol=0)
    t = compute_tongue(TongueRequest())
    assert [r["abar"] for r in t.to_dict()["boundaries"]][30] == 0.3


def test_sweep_store_has_units_long_names_and_consolidated_metadata(tmp_path):
    import warnings

    import xarray as xr

    spec = SweepSpec(grid_axis(0.9, 1.1, 3), grid_axis(0.1, 0.3, 3), LoopParameters(), duration_s=5)
    sweep(spec, tmp_path / "s.zarr")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # opened plainly, without a warning
        ds = xr.open_zarr(tmp_path / "s.zarr")
    for name in ds.variables:
        assert ds[name].attrs.get("units") and ds[name].attrs.get("long_name"), name
    assert ds["abar"].values.tolist() == [0.1, 0.2, 0.3]


def test_a_settled_sweep_store_lists_its_added_variables(tmp_path, capsys):
    import warnings

    import xarray as xr
    from conftest import cli

    out = tmp_path / "st.zarr"
    args = ["sweep", "--wbar", "0.9:1.1:3", "--abar", "0.3", "--settle", "--out", str(out)]
    assert cli(capsys, *args, "--json")[0] == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(out)  # the consolidated metadata holds the settled variables
    assert {"state_settled", "settled", "duration_s", "amplitude"} <= set(ds.data_vars)
    for name in ds.variables:
        assert ds[name].attrs.get("units") and ds[name].attrs.get("long_name"), name
