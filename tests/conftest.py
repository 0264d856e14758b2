"""Shared fixtures. Reference values name their source in each test."""

import numpy as np
import pytest

#: The quick report's figures as drawn (matplotlib Figures), caught by `quick_report`.
QUICK_FIGURES = {}


@pytest.fixture(autouse=True)
def _cwd_outside_the_checkout(tmp_path_factory, monkeypatch):
    """Every test runs in a fresh empty folder of its own, so that a command's default
    outputs (``calibrations/``, ``responses/``, ``sweeps/`` ... in the working folder) land
    there and never in the checkout; tests find the repository by their own path."""
    monkeypatch.chdir(tmp_path_factory.mktemp("cwd"))


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory):
    """``interreality report --quick`` (the main job's quick look), made once per session.

    Returns (the command's JSON, report.json, stderr); its figures as drawn are in
    `QUICK_FIGURES`.
    """
    import json
    from pathlib import Path

    import reports.compose as compose

    real = compose.report_figures

    def catch(*args, **kwargs):
        figs = real(*args, **kwargs)
        QUICK_FIGURES.update({name: fig for name, (fig, _) in figs.items()})
        return figs

    compose.report_figures = catch
    try:
        out = tmp_path_factory.mktemp("report") / "r"
        code, so, err = cli(None, "report", "--quick", "--out", str(out), "--json", "-v")
    finally:
        compose.report_figures = real
    assert code == 0, err
    d = json.loads(so)
    return d, json.loads(Path(d["data"]).read_text()), err


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def random_parameter_sets(n, seed=7):
    """(beta_v, beta_r, f_r, wbar) drawn over physically sensible ranges."""
    r = np.random.default_rng(seed)
    return [
        (
            float(r.uniform(0.05, 1.5)),
            float(r.uniform(0.05, 1.5)),
            float(r.uniform(0.5, 3.0)),
            float(r.uniform(0.5, 1.8)),
        )
        for _ in range(n)
    ]


def sim_finals(wbar, abar, a_r, seeds, **sim):
    """Final states of 45 s sim runs from phi0 = 0.03 rad, one per (wbar, abar) and seed.

    ``sim`` are `rig.SimOptions` fields (the truth and the realism); returns
    the lists (state, growth_per_s, growth_se_per_s, X_rad).
    """
    from rig import RunSpec, SimOptions, run_experiment
    from stability import LoopParameters

    cols = ([], [], [], [])
    for w, a, seed in zip(wbar, abar, seeds, strict=True):
        spec = RunSpec(
            LoopParameters.from_abar(w, a, a_r=a_r), 45.0, 0.03, sim=SimOptions(seed=seed, **sim)
        )
        f = run_experiment(spec, None).result.final
        for c, v in zip(cols, (f.state, f.growth_per_s, f.growth_se_per_s, f.X_rad), strict=True):
            c.append(v)
    return cols


def steps(duration_s, dt_s=0.035):
    """Loop steps of a run: round(duration / dt) (CLI.md; dt defaults to the paper's 35 ms)."""
    return round(duration_s / dt_s)


def cli(capsys, *args):
    """Run the command line in-process: (exit status, stdout, stderr).

    The one way tests call ``interreality`` in-process. ``capsys`` is pytest's
    fixture; None (a module-scoped fixture has none) captures by redirecting
    sys.stdout and sys.stderr instead.
    """
    import contextlib
    import io

    from reports.cli import main

    if capsys is None:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(list(args))
        return code, out.getvalue(), err.getvalue()
    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def cli_argv(*args):
    """The command line of ``interreality ARGS`` in a child process, as the toolkit starts one."""
    from reports.emulated import child_command

    return child_command("reports.cli", *(str(a) for a in args))


def cli_run(*args, **kw):
    """``interreality ARGS`` in a child process, to its end (`subprocess.run`, text mode).

    stdout and stderr are captured unless ``kw`` says otherwise (a terminal, a pipe).
    """
    import subprocess

    if "stdout" not in kw and "stderr" not in kw:
        kw["capture_output"] = True
    return subprocess.run(cli_argv(*args), text=True, **kw)


def cli_process(*args, **kw):
    """``interreality ARGS`` started in a child process (`subprocess.Popen`, pipes, text mode)."""
    import subprocess

    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen(cli_argv(*args), text=True, **kw)


def emulator(*args):
    """``interreality emulate ARGS`` as the toolkit runs it (`reports.emulated.EmulatorProcess`)."""
    from reports.emulated import EmulatorProcess

    return EmulatorProcess(args=args)


def edge_stores(folder, rows, half_width=0.07, step=0.01):
    """Sweep stores of the paper's loop about its sampled-data edges, one store a row.

    Each row's wbar are the edges of `stability.sampled_boundaries` (paper's
    beta, f_r, dt = 35 ms) rounded to 0.01, +-``half_width`` in steps of
    ``step``: runs on both sides of every edge, for the tongue identification.
    Returns the stores' paths (str).
    """
    from rig import SweepSpec, sweep
    from stability import LoopParameters, sampled_boundaries

    ref = sampled_boundaries(rows, 0.45, 1.57, 0.035)
    out = []
    for i, a in enumerate(rows):
        w = np.concatenate(
            [
                np.round(e, 2) + np.arange(-half_width, half_width + 1e-4, step)
                for e in (ref.wbar_low[i], ref.wbar_high[i])
            ]
        )
        p = folder / f"s{i}.zarr"
        sweep(SweepSpec(np.unique(w), np.array([a]), LoopParameters()), p)
        out.append(str(p))
    return out
