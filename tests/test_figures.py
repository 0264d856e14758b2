"""Every figure of each command's --plot, drawn as a reader sees it: legends off the data,
units on every axis label, one colour per source (theory, simulation, experiment).

The figures are caught as the commands save them (`reports.figures.save_figure`) and
checked with matplotlib's own bounding boxes in display coordinates. The report's
figures get the same checks in tests/test_report.py, with the report's data.
"""

import os

import numpy as np
import pytest
from conftest import cli as _cli
from matplotlib.colors import to_hex

import reports.figures as F

# -- the checks -----------------------------------------------------------------------


def _visible_points(ax):
    """Display coordinates of every drawn data vertex inside the axes."""
    pts = []
    for ln in ax.get_lines():
        if not ln.get_visible():
            continue
        xy = np.column_stack([np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)])
        xy = xy[np.isfinite(xy).all(axis=1)]
        if xy.size:
            pts.append(ln.get_transform().transform(xy))
    for c in ax.collections:
        if not c.get_visible():
            continue
        t = c.get_transform()
        for p in c.get_paths():
            v = p.vertices[np.isfinite(p.vertices).all(axis=1)]
            if v.size:
                pts.append(t.transform(v))
        off = np.asarray(c.get_offsets(), float)
        if off.size and off.ndim == 2:
            off = off[np.isfinite(off).all(axis=1)]
            if off.size:
                pts.append(c.get_offset_transform().transform(off))
    if not pts:
        return np.empty((0, 2))
    p = np.concatenate(pts)
    bb = ax.get_window_extent()
    inside = (p[:, 0] >= bb.x0) & (p[:, 0] <= bb.x1) & (p[:, 1] >= bb.y0) & (p[:, 1] <= bb.y1)
    return p[inside]


def legend_problems(fig) -> list[str]:
    """What a reader would object to: legends over data or axes, labels without units."""
    if not hasattr(fig.canvas, "get_renderer"):  # a figure closed by pyplot: draw it with Agg
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        FigureCanvasAgg(fig)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    out = []
    legends = list(fig.legends) + [a.get_legend() for a in fig.axes if a.get_legend()]
    assert legends, "a figure without a legend"
    for leg in legends:
        lb = leg.get_window_extent(r)
        for ax in fig.axes:
            p = _visible_points(ax)
            inside = (p[:, 0] > lb.x0) & (p[:, 0] < lb.x1) & (p[:, 1] > lb.y0) & (p[:, 1] < lb.y1)
            if inside.any():
                out.append(f"legend covers {int(inside.sum())} data points of {ax.get_title()!r}")
            if lb.overlaps(ax.get_window_extent(r)):
                out.append(f"legend overlaps the axes {ax.get_title()!r}")
        fb = fig.bbox
        if lb.x0 < fb.x0 - 1 or lb.x1 > fb.x1 + 1 or lb.y0 < fb.y0 - 1 or lb.y1 > fb.y1 + 1:
            out.append("legend outside the figure")
    for ax in fig.axes:
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            if label and "[" not in label and "(dimensionless)" not in label:
                out.append(f"label without unit: {label!r}")
        if not ax.get_xlabel():
            out.append(f"axes {ax.get_title()!r} without an x label")
    # one colour per source: every legend entry named for a source has that source's colour
    for leg in legends:
        for h, t in zip(leg.legend_handles, leg.get_texts(), strict=True):
            name = t.get_text()
            src = next(
                (
                    s
                    for s in ("theory", "simulation")
                    if name.startswith(("linear theory" if s == "theory" else "simulation"))
                ),
                None,
            )
            if src is None or not hasattr(h, "get_color"):
                continue
            c = h.get_color()
            if isinstance(c, str) or np.ndim(c) == 1:
                if to_hex(c).lower() != F.COLORS[src].lower():
                    out.append(f"{name!r} drawn in {to_hex(c)}, not the {src} colour")
    return out


@pytest.fixture
def caught(monkeypatch):
    """The figures the commands save, by file name."""
    figs = {}
    real = F.save_figure

    def catch(fig, path, metadata=None, *, close=True):
        figs[str(path)] = fig
        return real(fig, path, metadata, close=False)

    monkeypatch.setattr(F.style, "save_figure", catch)  # every figure saves through it
    return figs


def test_legend_check_catches_a_legend_over_data():
    # the check itself must fail on the figures this issue was filed against: a legend
    # in the upper right corner over a line that passes through it
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    x = np.linspace(0, 1, 50)
    ax.plot(x, x, label="simulation")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right")
    probs = legend_problems(fig)
    assert any("covers" in p for p in probs) and any("overlaps the axes" in p for p in probs)
    ax.set_xlabel("time")
    assert any("without unit" in p for p in legend_problems(fig))
    plt.close(fig)


@pytest.mark.slow
def test_every_commands_plot_keeps_legends_off_the_data(tmp_path, capsys, caught):
    t = tmp_path
    runs = [
        ("tongue", "--dt", "0.035", "--abar", "0:0.4:9", "--plot", str(t / "tongue.png")),
        (
            "run",
            "--wbar",
            "0.98",
            "--abar",
            "0.19",
            "--out",
            str(t / "run.csv"),
            "--plot",
            str(t / "run.png"),
        ),
        (
            "record-decay",
            "--duration",
            "8",
            "--counts-per-rev",
            "4096",
            "--noise",
            "2e-4",
            "--out",
            str(t / "decay.csv"),
            "--plot",
            str(t / "decay.png"),
        ),
        (
            "calibrate",
            str(t / "decay.csv"),
            "--out",
            str(t / "cal.json"),
            "--plot",
            str(t / "cal.png"),
        ),
        (
            "sweep",
            "--wbar",
            "0.7:1.3:13",
            "--abar",
            "0.1:0.4:4",
            "--out",
            str(t / "s.zarr"),
            "--plot",
            str(t / "sweep.png"),
        ),
        ("response", "--abar", "0.364", "--wbar", "0.6:1.5:19", "--plot", str(t / "resp.png")),
    ]
    for argv in runs:
        code, out, err = _cli(capsys, *argv)
        assert code == 0, (argv[0], err)
    names = {p.rsplit("/", 1)[1] for p in caught}
    assert names == {"tongue.png", "run.png", "decay.png", "cal.png", "sweep.png", "resp.png"}
    for path, fig in caught.items():
        assert legend_problems(fig) == [], path
    # the calibration figure has the ODE fit's residuals beside the smoother's
    cal = caught[str(t / "cal.png")]
    titles = [a.get_title() for a in cal.axes]
    assert "residual of the ODE least-squares fit" in titles
    ode_ax = cal.axes[titles.index("residual of the ODE least-squares fit")]
    assert len(ode_ax.get_lines()) == 1
    # the sweep's legend names its final states, dual and undetermined in different colours
    sw = caught[str(t / "sweep.png")]
    texts = [x.get_text() for x in sw.legends[0].get_texts()]
    assert "final state: mixed" in texts and "final state: dual" in texts
    assert len(set(F.STATE_COLORS.values())) == 4


def test_ode_residuals_are_the_fits_own(tmp_path, capsys):
    # the residual panel redraws the ODE fit from its stated parameters: its rms equals
    # the fit's reported residual rms (which uses n - p degrees of freedom, hence the tolerance)
    code, out, err = _cli(
        capsys,
        "record-decay",
        "--duration",
        "8",
        "--counts-per-rev",
        "4096",
        "--noise",
        "2e-4",
        "--out",
        str(tmp_path / "d.csv"),
    )
    assert code == 0, err
    from ident import calibrate

    f = calibrate([str(tmp_path / "d.csv")]).per_file[0]
    res = F.ode_fit_residuals(f)
    chk = next(c for c in f.cross_checks if c["method"] == "ode_least_squares")
    assert np.sqrt(np.mean(res**2)) == pytest.approx(chk["residual_rms_rad"], rel=0.02)


def test_theory_curves_reach_the_tip():
    from stability import TongueRequest, compute_tongue, critical_wbar

    res = compute_tongue(TongueRequest(dt=0.035, abar=np.linspace(0.0, 0.4, 5)))
    c = F.theory_curves(res)
    # the coarse grid's lowest edge row is abar = 0.1, above the tip (0.0911 continuous,
    # 0.0997 sampled); the fine curves pass through the tips themselves
    assert np.min(c.continuous_abar) == pytest.approx(res.continuous_tip.abar, abs=1e-12)
    assert np.min(c.sampled_abar) == pytest.approx(res.tip.abar, abs=1e-12)
    # and the fine continuous curve is the closed form at its own abar
    k = np.argmax(c.continuous_abar > 0.2)
    b = critical_wbar([c.continuous_abar[k]])
    assert c.continuous_wbar[k] in (pytest.approx(b.wbar_low[0]), pytest.approx(b.wbar_high[0]))


def test_brackets_and_gaps():
    grid = np.linspace(0.6, 1.4, 9)  # step 0.1
    assert F.edge_brackets([0.65, 1.25, np.nan], grid)[:2] == pytest.approx([0.05, 0.05])
    # points 0.6, 0.7 and 1.0 of that grid: a line from 0.6 to 0.7, none from 0.7 to 1.0
    x, y = F.response._break_gaps([0.6, 0.7, 1.0], [1.0, 2.0, 3.0], grid)
    assert np.isnan(x[2]) and list(x[[0, 1, 3]]) == [0.6, 0.7, 1.0]
    t = np.arange(0, 10, 0.01)
    tm, lo, hi = F.envelope(t, np.sin(2 * np.pi * t), 1.0)
    assert hi == pytest.approx(np.ones(10), abs=1e-3) and lo == pytest.approx(
        -np.ones(10), abs=1e-3
    )


def test_the_tongue_plot_draws_the_edges_its_json_holds(capsys, tmp_path, monkeypatch):
    # tongue --plot: the sampled curve passes through every edge of the JSON's rows and
    # through its tip (the finer rows between them are the theory at more abar)
    import json

    drawn = {}
    real = F.save_figure

    def keep(fig, path, *a, **k):
        ax = fig.axes[0]
        for ln in ax.get_lines():
            drawn[ln.get_label()] = np.column_stack([ln.get_xdata(), ln.get_ydata()])
        return real(fig, path, *a, **k)

    monkeypatch.setattr(F.style, "save_figure", keep)  # every figure saves through it
    code, out, err = _cli(
        capsys,
        *("tongue", "--dt", "0.035", "--abar", "0:0.4:5", "--plot", str(tmp_path / "t.png")),
        "--json",
    )
    assert code == 0, err
    d = json.loads(out)
    curve = next(v for k, v in drawn.items() if k.startswith("linear theory, sampled"))
    vertices = {(float(x), float(y)) for x, y in curve}
    edges = [(r[k], r["abar"]) for r in d["boundaries"] for k in ("wbar_low", "wbar_high") if r[k]]
    assert len(edges) == 8  # abar 0.1 to 0.4, above the sampled tip (abar 0.0997): both edges
    assert set(edges) <= vertices
    assert (d["tip"]["wbar"], d["tip"]["abar"]) in vertices


def test_save_figures_in_a_child_writes_what_one_process_writes(tmp_path, monkeypatch):
    """The report's figures saved half in a forked child: the same files, the PNGs byte for
    byte those saved in one process; a child that fails has its share saved by the parent."""
    import matplotlib.pyplot as plt

    from reports import compose

    def figs():
        out = {}
        for k in range(3):
            fig = plt.figure(figsize=(3, 2), layout="constrained")
            fig.add_subplot().plot([0, 1, 2], [0, k, 1], label=f"line {k}")
            fig.axes[0].set_xlabel(r"$\bar\omega$ (dimensionless)")
            out[f"f{k}"] = fig
        return out

    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir()
    two.mkdir()
    a = compose.save_figures(figs(), one, {"t": 1}, parallel=False)
    b = compose.save_figures(figs(), two, {"t": 1}, parallel=True)
    assert [p.name for p in a] == [p.name for p in b] and len(a) == 9
    for p, q in zip(a, b, strict=True):
        assert q.is_file() and q.stat().st_size > 1000
        if p.suffix == ".png":
            assert p.read_bytes() == q.read_bytes()
    # the child's share when the child fails: saved by the parent
    three = tmp_path / "three"
    three.mkdir()
    real = compose._save_each
    parent = os.getpid()

    def failing_in_child(figs_, names, folder, meta):
        if os.getpid() != parent:
            raise SystemExit(3)
        real(figs_, names, folder, meta)

    monkeypatch.setattr(compose, "_save_each", failing_in_child)
    c = compose.save_figures(figs(), three, {"t": 1}, parallel=True)
    assert all(p.is_file() for p in c)
    assert [p.read_bytes() for p in c if p.suffix == ".png"] == [
        p.read_bytes() for p in a if p.suffix == ".png"
    ]
    plt.close("all")
