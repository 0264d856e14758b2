"""The report's figures, one function per figure, each with a caption from the values it shows.

Each function of `FIGURES` takes the `FigureSources` of a report (its
content, and the objects the figures draw: the theory, the response curve,
the run records, the experiment's sets, the calibration) and returns
``(matplotlib Figure, caption)``, or None where there is nothing to draw;
`report_figures` calls them in order. The drawing itself is
`reports.figures`; numbers in the captions (the sampling period, the
simulated edges' tolerance, the zoom) are those of the report.
"""

from __future__ import annotations

from dataclasses import dataclass

from .figures import (
    ZOOM_S,
    plot_calibration,
    plot_phase_diagram,
    plot_response,
    plot_time_series,
    theory_edges_at,
)
from .sections import simulated_edges

__all__ = ["FigureSources", "FIGURES", "report_figures", "phase_diagram_caption"]


@dataclass(frozen=True)
class FigureSources:
    """What the report's figures are drawn from.

    Attributes
    ----------
    content : dict
        The report's content (report.json).
    theory : stability.TongueResult
    curve : rig.ResponseCurve
        The simulated response curve.
    sim_runs : list of rig.Record
        The simulated runs at the paper's Fig. 2 points.
    exp_sets : dict
        The experiment's stores, runs and response points (with their data).
    calibration : ident.Calibration or None
        The calibration of the decays, if any.
    """

    content: dict
    theory: object
    curve: object
    sim_runs: list
    exp_sets: dict
    calibration: object | None = None


def phase_diagram(s: FigureSources):
    """The phase diagram (the paper's Fig. 3): theory, simulated and experimental edges."""
    content, exp_sets = s.content, s.exp_sets
    exps = []
    for st in exp_sets["stores"]:
        if st["edges"]:
            grid = st["data"]["wbar"].values if "data" in st else None
            exps.append({"label": st["label"], "edges": st["edges"], "grid": grid, "points": []})
    pts_by_label = {}
    for r in exp_sets["runs"]:
        sm = r["summary"]
        pts_by_label.setdefault(r["label"], []).append((sm["wbar"], sm["abar"], sm["state"]))
    for lab, pts in pts_by_label.items():
        exps.append({"label": lab, "edges": None, "points": pts})
    fig = plot_phase_diagram(
        s.theory,
        simulation=content["simulation"]["sweep"]["boundaries"],
        experiments=exps,
        calibrated=(content.get("theory_calibrated") or {}).get("boundaries"),
    )
    return fig, phase_diagram_caption(content)


def phase_diagram_caption(content: dict) -> str:
    """The phase diagram's caption, with the report's sampling period and simulated edges."""
    dt_ms = content["parameters"]["dt"] * 1000.0
    return (
        "Phase diagram (the paper's Fig. 3). Blue: linear theory, continuous (dotted) and "
        f"sampled at dt = {dt_ms:g} ms (solid), each evaluated on a fine abar grid through its "
        "tip, shaded +-1 sigma from the uncertainties of beta and f_r where linear propagation "
        "holds (16-84 % of the Monte Carlo elsewhere); dash-dotted, when there is a "
        "calibration: the sampled theory at the calibrated pendulum and the rig's delay. "
        f"Vermilion open circles: the simulated edges (batch engine, {simulated_edges(content)}),"
        " drawn over the sampled theory. Green: the experiment; edges of an experimental sweep "
        "with bars spanning the grid interval that brackets them, runs filled where mixed and "
        "open where not locked. Black + and x: the paper's Fig. 2 points. Region I (mixed "
        "reality) is inside."
    )


def response(s: FigureSources):
    """The response curves X(wbar) (the paper's Fig. 4), simulated and experimental."""
    prm, curve = s.content["parameters"], s.curve
    edges_at = theory_edges_at(curve.abar, prm["beta"], prm["f_r"], prm["dt"])
    fig = plot_response(curve, experiment=s.exp_sets["response"], theory=edges_at)
    return fig, (
        f"Response curves X(wbar) at abar = {curve.abar:g} (the paper's Fig. 4). Simulation "
        "swept up and down, each point starting from the previous point's final state (kicked "
        f"to {curve.kick_rad:g} rad when at rest). Experimental points are separate runs, each "
        "from rest. Up: solid line, filled triangles; down: dashed line, open triangles; a "
        "line joins grid neighbours only. Blue vertical lines: the theory's edges at this "
        "abar (dotted continuous, solid sampled); x at the top: over the top (X > pi)."
    )


def time_series(s: FigureSources):
    """theta and phi at the paper's Fig. 2 points, simulation beside experiment."""
    panels = []
    by_point = {}
    for r in s.exp_sets["runs"]:
        sm = r["summary"]
        by_point.setdefault((round(sm["wbar"], 9), round(sm["abar"], 9)), r)
    for d in s.sim_runs:
        p = d.metadata["parameters"]
        fs = d.metadata.get("final_state") or {}
        e = by_point.get((round(p["wbar"], 9), round(p["abar"], 9)))
        title = f"wbar = {p['wbar']:g}, abar = {p['abar']:g}: simulation {fs.get('state')}"
        if e is not None:
            title += f"; experiment {e['summary']['state']}"
        panels.append(
            {
                "title": title,
                "simulation": d,
                "experiment": None if e is None else e["data"],
                "experiment_label": None if e is None else e["label"],
            }
        )
    return plot_time_series(panels), (
        "Time series at a mixed and a dual point (the paper's Fig. 2). Left: the whole run "
        "as the envelope (extremes per period of the real pendulum) of theta (solid, shaded) "
        f"and phi (dashed); right: the last {ZOOM_S:g} s, where the phase of theta (real "
        "pendulum, solid) and phi (virtual pendulum, dashed) can be read. Vermilion: "
        "simulation; green: experiment."
    )


def calibration(s: FigureSources):
    """The free decays with the fitted model and the residuals (with a calibration)."""
    if s.calibration is None:
        return None
    return plot_calibration(s.calibration), (
        "Free decay(s), one colour per file, with the fitted model (filterpy UKF + RTS "
        "smoother) and each file's chosen damping model. Bottom: residuals (data - model) "
        "of the smoother, which tracks the data by construction, and of the independent "
        "least-squares fit of the ODE's solution."
    )


def identification(s: FigureSources):
    """The identification from the tongue: runs, fitted edges, likelihood contours."""
    from .identification import draw_from_content

    d = s.content.get("identification")
    fig = draw_from_content(d, others=[("decay calibration", (d or {}).get("decay_calibration"))])
    if fig is None:
        return None
    return fig, (
        "Identification from the tongue. Left: the runs used on the nominal (wbar, abar) "
        "axes they were run on (marker and colour by final state), the adaptive design's "
        "choices numbered in the order it chose them, each on a ring from dark (first) to "
        "light (last), and the sampled-data edges at the "
        "estimate with their +-1 sigma band (the covariance of f_r and beta). Right: the "
        "likelihood in (f_r, beta), the other parameters at their estimate, with contours at "
        "1, 2 and 3 sigma (Delta(-2 ln L) = 2.30, 6.18, 11.83), the estimate and the decay "
        "calibration with their standard uncertainties."
    )


#: The figures, by the name of their files (figures/NAME.png, .svg, .pdf). In this order
#: `reports.compose.save_figures` saves every other one in a child: the identification
#: (about 1 s of CPU in three formats) beside the response, the phase diagram, the time
#: series and the calibration here (2.8 s against 1.9 s in a quick look)
FIGURES = (
    ("phase_diagram", phase_diagram),
    ("response", response),
    ("time_series", time_series),
    ("identification", identification),
    ("calibration", calibration),
)


def report_figures(sources: FigureSources) -> dict:
    """name -> (matplotlib Figure, caption) of every figure of `FIGURES` that has something."""
    figs = {}
    for name, make in FIGURES:
        made = make(sources)
        if made is not None:
            figs[name] = made
    return figs
