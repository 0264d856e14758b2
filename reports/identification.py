"""The identification figure and summary shared by ``identify --plot`` and the report.

`identification_summary` computes what the figure draws (the fitted edges
with their band on rows through the runs', `ident.fitted_edges`; the
likelihood grid, `ident.likelihood_grid`) and returns it with the JSON of
what is drawn; `draw_identification` draws it (`reports.figures.plot_identification`).
`adaptive_choices` reads the chosen points of any adaptive campaign among the
inputs (`rig.read_adaptive`). report.json's ``identification`` object is
`campaign_stage` in the main job (its adaptive campaign,
`reports.identification_campaign`, with the choices read back from the
campaign's journal; `campaign_text` its account in the section) and
`identification_stage` on given sweep stores; `report_identification` picks
one, `draw_from_content` draws the figure from the object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

__all__ = [
    "IdentificationSummary",
    "adaptive_choices",
    "campaign_stage",
    "campaign_text",
    "draw_from_content",
    "draw_identification",
    "edge_rows",
    "identification_stage",
    "identification_summary",
    "report_identification",
]


def edge_rows(abar) -> np.ndarray:
    """The rows the fitted edges are drawn on: 13 from 0.6 to 1.15 times the runs' range,
    with the runs' own rows (nominal abar)."""
    a = np.unique(np.asarray(abar, float))
    a = a[a > 0]
    if a.size == 0:
        raise ValueError("abar: expected runs at abar > 0")
    fine = np.linspace(0.6 * a.min(), 1.15 * a.max(), 13)
    return np.unique(np.round(np.concatenate([fine, a]), 6))


def adaptive_choices(paths) -> list:
    """(wbar, abar) of the choices of every adaptive campaign among ``paths``, in order."""
    from rig import is_adaptive_campaign, read_adaptive

    out = []
    for p in paths:
        if p is not None and is_adaptive_campaign(p):
            out += [(float(c["wbar"]), float(c["abar"])) for c in read_adaptive(p).choices]
    return out


@dataclass(frozen=True)
class IdentificationSummary:
    """What the identification figure draws.

    Attributes
    ----------
    edges : ident.FittedEdges
    grid : ident.LikelihoodGrid
    choices : list of (wbar, abar)
    seconds : float
        Time to compute the edges and the grid [s].
    """

    edges: object
    grid: object
    choices: list
    seconds: float

    def to_dict(self) -> dict:
        """The JSON of the figure: its edges, the grid's extent and levels, the choices."""
        g = self.grid
        return {
            "edges": self.edges.to_dict(),
            "contour_levels": list(g.levels),
            "grid": {
                "f_r": [float(g.f_r[0]), float(g.f_r[-1]), int(g.f_r.size)],
                "beta": [float(g.beta[0]), float(g.beta[-1]), int(g.beta.size)],
            },
            "choices": [[w, a] for w, a in self.choices],
        }


def identification_summary(data, fit, *, choices=(), n_grid: int = 25) -> IdentificationSummary:
    """The fitted edges on `edge_rows` and the likelihood grid around the estimate."""
    import time

    from ident import fitted_edges, likelihood_grid

    t = time.perf_counter()
    keep = data.usable()
    edges = fitted_edges(fit, edge_rows(data.abar[keep]))
    grid = likelihood_grid(data, fit, n_f=n_grid, n_beta=n_grid)
    return IdentificationSummary(edges, grid, list(choices), time.perf_counter() - t)


def _est(d):
    return {k: d.get(k) for k in ("f_r", "f_r_sigma", "beta", "beta_sigma")}


def draw_identification(path, data, fit, summary, *, others=(), metadata=None, ax=None):
    """Draw the summary (`reports.figures.plot_identification`) with the runs used."""
    from .figures import plot_identification

    keep = data.usable()
    est = _est(fit.to_dict())
    return plot_identification(
        path,
        wbar=data.wbar[keep],
        abar=data.abar[keep],
        state=data.state[keep],
        edges=summary.edges,
        grid=summary.grid,
        estimate=est,
        choices=summary.choices,
        others=[(lab, _est(o)) for lab, o in others if o and _finite(o)],
        metadata=metadata,
        ax=ax,
    )


def _finite(o) -> bool:
    return all(isinstance(o.get(k), (int, float)) and math.isfinite(o[k]) for k in ("f_r", "beta"))


def _z(a, sa, b, sb):
    s = math.hypot(sa, sb) if sa is not None and sb is not None else float("nan")
    if not (math.isfinite(s) and s > 0 and math.isfinite(a - b)):
        return None
    return (a - b) / s


def identification_stage(stores, decay=None, *, quick=False, delay_max: int = 2, truth=None):
    """The report's identification from the tongue: report.json's ``identification`` object.

    Parameters
    ----------
    stores : list of str
        Sweep stores (or campaign folders) of the experiment (the main job's
        emulated tongue campaign): their runs, read as ``identify --campaign``
        reads them (`reports.tongue_inputs.read_runs`).
    decay : dict or None
        The decay calibration's ``f_r``, ``f_r_sigma``, ``beta``, ``beta_sigma``;
        the fit starts from its f_r and beta at every delay (Newton to the
        likelihood's maximum, instead of a starting grid per delay).
    quick : bool
        ``report --quick``: the fit is skipped (it costs seconds, not the
        about 1 s the quick look can spend); the object says so and names
        the command that makes it. (The main job's quick look has its
        adaptive campaign instead, `campaign_stage`.)
    delay_max : int
        Delays 0..delay_max are tried.
    truth : dict, optional
        The emulated pendulum's truth (``f_r`` [Hz], ``beta`` [1/s] linear,
        ``delay_steps``; ``quadratic_per_rad``, ``coulomb_rad_per_s2``),
        compared in sigmas; with friction beyond linear also its equivalent
        linear beta (`stability.equivalent_linear_beta`) at the amplitude the
        fit states beta at (``estimate.beta_amplitude_rad``), which is what a
        fit of growth rates near rest measures.

    Returns
    -------
    dict or None
        None without stores. Else ``sources``, ``command``, and either
        ``skipped`` (why) or ``estimate`` (`ident.TongueFit.to_dict`),
        ``decay_calibration``, ``agreement_sigmas`` ((tongue - decay) /
        sqrt(sigma_tongue^2 + sigma_decay^2)), ``truth``, ``truth_sigmas``,
        ``runs`` (wbar, abar, state of the runs used), ``edges``
        (`ident.FittedEdges.to_dict`), ``likelihood``
        (`ident.LikelihoodGrid.to_dict`), ``choices``, ``design`` ("adaptive"
        when an adaptive campaign is among the stores, else "grid"),
        ``campaign`` (None here; `campaign_stage`) and ``elapsed_s``;
        ``truth`` gains ``beta_equivalent_linear`` and ``beta_amplitude_rad``,
        ``truth_sigmas`` ``beta_equivalent_linear``, where they apply.
    """
    import time

    from ._common import UsageError
    from .tongue_inputs import read_runs, tongue_data

    paths = [str(p) for p in stores if p]
    if not paths:
        return None
    cmd = (
        "interreality identify "
        + " ".join(f"--campaign {p}" for p in paths)
        + f" --delay-max {delay_max} --plot identification.png --json"
    )
    out = {"sources": paths, "command": cmd}
    if quick:
        out["skipped"] = (
            "report --quick: the tongue fit of the given stores and its figure's grid cost "
            "seconds of CPU (1.4-2.4 s on 18 runs), more than a quick look spends on a "
            "section; the report without --quick makes it"
        )
        return out
    t = time.perf_counter()
    try:
        data = tongue_data(read_runs(paths))
        from ident import fit_tongue

        start = None
        if decay is not None and all(decay.get(k) for k in ("f_r", "beta")):
            # Newton from the decay calibration's f_r and beta at every delay, instead of
            # fit_tongue's own start from the brackets (the same maximum; the stage's CPU
            # 2.4 s instead of 3.3 s on the main job's 175 runs)
            u0 = [decay["f_r"] / data.f_r_nominal - 1, math.log(decay["beta"] / data.beta_nominal)]
            start = {k: [*u0, 0.0, math.log(0.02), 0.0] for k in range(delay_max + 1)}
        fit = fit_tongue(data, delay_max=delay_max, start=start)
    except (UsageError, ValueError) as exc:
        out["skipped"] = " ".join(str(exc).split())
        return out
    s = identification_summary(data, fit, choices=adaptive_choices(paths), n_grid=21)
    out.update(_compared(data, fit, s, decay, truth))
    out["design"] = "adaptive" if s.choices else "grid"
    out["campaign"] = None
    out["elapsed_s"] = round(time.perf_counter() - t, 3)
    return out


def _equivalent_truth(truth, fit):
    """The truth's equivalent linear beta at the amplitude the fit states beta at (None
    without friction beyond linear or without that amplitude)."""
    amp = getattr(fit, "beta_amplitude_rad", None)
    q, c = truth.get("quadratic_per_rad") or 0.0, truth.get("coulomb_rad_per_s2") or 0.0
    if not (q or c) or not amp or not math.isfinite(amp):
        return None
    from stability import DampingModel
    from stability.damping_model import equivalent_linear_beta

    dm = DampingModel(truth["beta"], q, c)
    return equivalent_linear_beta(dm, amp, 2 * math.pi * truth["f_r"]).beta_per_s


def _compared(data, fit, s, decay, truth) -> dict:
    """The estimate beside the decay calibration and the truth, with what the figure draws."""
    keep = data.usable()
    truth = None if truth is None else dict(truth)
    b_eq = None if truth is None else _equivalent_truth(truth, fit)
    if b_eq is not None:
        truth["beta_equivalent_linear"] = b_eq
        truth["beta_amplitude_rad"] = fit.beta_amplitude_rad
    ts = None
    if truth is not None:
        ts = {
            "f_r": _z(fit.f_r, fit.f_r_sigma, truth["f_r"], 0.0),
            "beta": _z(fit.beta, fit.beta_sigma, truth["beta"], 0.0),
            "delay_right": fit.delay_steps == truth.get("delay_steps"),
        }
        if b_eq is not None:
            ts["beta_equivalent_linear"] = _z(fit.beta, fit.beta_sigma, b_eq, 0.0)
    return {
        "estimate": fit.to_dict(),
        "decay_calibration": None if decay is None else dict(decay),
        "agreement_sigmas": None
        if decay is None
        else {
            "f_r": _z(fit.f_r, fit.f_r_sigma, decay["f_r"], decay["f_r_sigma"]),
            "beta": _z(fit.beta, fit.beta_sigma, decay["beta"], decay["beta_sigma"]),
            "definition": "(tongue - decay) / sqrt(sigma_tongue^2 + sigma_decay^2)",
        },
        "truth": truth,
        "truth_sigmas": ts,
        "runs": {
            "wbar": [float(x) for x in data.wbar[keep]],
            "abar": [float(x) for x in data.abar[keep]],
            "state": [str(x) for x in data.state[keep]],
        },
        "edges": s.edges.to_dict(),
        "likelihood": s.grid.to_dict(),
        "choices": [[w, a] for w, a in s.choices],
    }


def campaign_stage(c, decay=None, truth=None) -> dict:
    """report.json's ``identification`` from the main job's adaptive campaign.

    Parameters
    ----------
    c : reports.identification_campaign.EmulatedIdentification
        The campaign, its fit and the figure's summary (made beside the
        experiment).
    decay, truth : dict, optional
        As `identification_stage`.

    Returns
    -------
    dict
        The keys of `identification_stage` (``choices`` read back from the
        campaign's journal, `rig.read_adaptive`), ``design`` "adaptive", and
        ``campaign``: ``path``, ``journal``, ``budget``, ``target_sigma_fr``
        [Hz], ``target_sigma_fr_relative``, ``delay_max``, ``rows``,
        ``duration_s``, ``phi0_rad``, ``runs_made``, ``stopped`` ("targets" or
        "budget"), ``steps`` (per run in order: ``index``, ``wbar``, ``abar``,
        ``phase`` of the design that chose it, ``state``), ``elapsed_s`` and
        ``cpu_s`` (the campaign, its fit and the figure's grid), ``main_job``
        (the main job's ``budget`` and ``target_sigma_fr_relative``, which a
        quick look loosens).
    """
    from rig import read_adaptive

    from .identification_campaign import ADAPTIVE_FULL

    j = read_adaptive(c.path)
    choices = [(float(x["wbar"]), float(x["abar"])) for x in j.choices]
    states = {r.index: r.state for r in j.runs}
    p = c.plan
    out = {"sources": [c.path], "command": c.command, "design": "adaptive"}
    out.update(_compared(c.data, c.fit, replace(c.summary, choices=choices), decay, truth))
    out["campaign"] = {
        "path": c.path,
        "journal": str(Path(c.path) / "journal.jsonl"),
        "budget": p.budget,
        "target_sigma_fr": c.target_sigma_fr,
        "target_sigma_fr_relative": p.target_sigma_fr_relative,
        "delay_max": p.delay_max,
        "rows": list(p.rows),
        "duration_s": p.duration_s,
        "phi0_rad": p.phi0_rad,
        "runs_made": c.runs_made,
        "stopped": c.stopped,
        "steps": [
            {
                "index": int(x["index"]),
                "wbar": float(x["wbar"]),
                "abar": float(x["abar"]),
                "phase": (x.get("update") or {}).get("phase"),
                "state": states.get(int(x["index"])),
            }
            for x in j.choices
        ],
        "elapsed_s": c.elapsed_s,
        "cpu_s": c.cpu_s,
        "main_job": {
            "budget": ADAPTIVE_FULL.budget,
            "target_sigma_fr_relative": ADAPTIVE_FULL.target_sigma_fr_relative,
        },
    }
    out["elapsed_s"] = c.elapsed_s
    return out


def campaign_text(d: dict) -> str:
    """The section's account of the adaptive campaign of report.json's ``identification``:
    who chose the runs, how many were made of the budget by phase, why it stopped, and
    beta's truth as a fit of growth rates near rest measures it."""
    cp = d["campaign"]
    phases: dict = {}
    for st in cp["steps"]:
        phases[st["phase"]] = phases.get(st["phase"], 0) + 1
    by_phase = ", ".join(f"{n} {k}" for k, n in phases.items())
    rel = cp["target_sigma_fr_relative"] * 100
    stop = (
        f"stopped with its target met (sigma(f_r) <= {cp['target_sigma_fr']:.2g} Hz, "
        f"{rel:g} % of the nominal f_r, and the delay decided)"
        if cp["stopped"] == "targets"
        else f"stopped with its budget spent, before its target (sigma(f_r) <= "
        f"{cp['target_sigma_fr']:.2g} Hz, {rel:g} % of the nominal f_r)"
    )
    text = (
        f"The runs are an adaptive campaign on the sim backend with the emulated pendulum's "
        f"realism (ident.TongueDesign choosing each next run, rig.adaptive_campaign running "
        f"it; {cp['duration_s']:g} s runs from phi0 = {cp['phi0_rad']:g} rad at abar = "
        f"{', '.join(f'{a:g}' for a in cp['rows'])}, delays 0..{cp['delay_max']}): "
        f"{cp['runs_made']} runs of a budget of {cp['budget']} ({by_phase}), numbered in "
        f"the order the design chose them; it {stop}, and took {cp['elapsed_s']:.1f} s "
        f"({cp['cpu_s']:.1f} s CPU) beside the experiment."
    )
    main = cp.get("main_job") or {}
    if main and (main["budget"], main["target_sigma_fr_relative"]) != (
        cp["budget"],
        cp["target_sigma_fr_relative"],
    ):
        text += (
            f" In a quick look the target is {rel:g} % and the budget {cp['budget']} runs (the "
            f"main job's: {main['target_sigma_fr_relative'] * 100:g} % and {main['budget']})."
        )
    tr = d.get("truth") or {}
    if tr.get("beta_equivalent_linear") is not None:
        text += (
            f" The truth's beta is linear {tr['beta']:g} 1/s with quadratic and Coulomb "
            f"friction, so the growth rates of runs near rest measure its equivalent linear "
            f"beta at their amplitude ({tr['beta_amplitude_rad']:.3g} rad; "
            "stability.equivalent_linear_beta), and the decay calibration the one at its "
            "release amplitude."
        )
    return text


def draw_from_content(ident_d: dict, path=None, others=()):
    """The identification figure from report.json's ``identification`` object (None: skipped)."""
    from ident import FittedEdges, LikelihoodGrid

    from .figures import plot_identification

    if not ident_d or "estimate" not in ident_d:
        return None

    def arr(x):
        return np.array([np.nan if v is None else v for v in x], float)

    e = ident_d["edges"]
    keys = ("abar", "wbar_low", "wbar_high", "low_sigma", "high_sigma")
    edges = FittedEdges(*(arr(e[k]) for k in keys))
    g = ident_d["likelihood"]
    delta = np.array([[np.inf if v is None else v for v in r] for r in g["delta"]], float)
    grid = LikelihoodGrid(arr(g["f_r"]), arr(g["beta"]), delta, tuple(g["levels"]))
    r = ident_d["runs"]
    others = [(lab, _est(o)) for lab, o in others if o and _finite(o)]
    return plot_identification(
        path,
        wbar=r["wbar"],
        abar=r["abar"],
        state=r["state"],
        edges=edges,
        grid=grid,
        estimate=_est(ident_d["estimate"]),
        choices=[tuple(c) for c in ident_d["choices"]],
        others=others,
    )


def report_identification(exp_sets, decay_cal, emulator, quick, commands, log=None, campaign=None):
    """The report's stage, beside the decay calibration and, in the main job, the emulated
    pendulum's truth; ``commands`` gets its command.

    In the main job (``emulator`` given) it is the adaptive campaign made beside
    the experiment (``campaign``, `reports.identification_campaign.emulated_identification`;
    None when it failed: no section), through `campaign_stage`; else
    `identification_stage` on the experiment's sweep stores.
    """
    decay = None
    if decay_cal is not None:
        c = decay_cal.to_dict()
        decay = {k: c[k] for k in ("f_r", "f_r_sigma", "beta", "beta_sigma")}
    if emulator is not None:
        if campaign is None:
            return None
        t = emulator.emulated
        truth = {
            "f_r": t.true_f_r_hz,
            "beta": t.true_beta_per_s,
            "delay_steps": t.actuator_delay_steps,
            "quadratic_per_rad": t.quadratic_per_rad,
            "coulomb_rad_per_s2": t.coulomb_rad_per_s2,
        }
        d = campaign_stage(campaign, decay, truth)
    else:
        stores = [s["path"] for s in exp_sets["stores"] if s.get("path")]
        d = identification_stage(stores, decay, quick=quick)
    if d is not None:
        commands["identification"] = d["command"]
        cp = d.get("campaign")
        if log and cp:
            log(
                f"      identification from the tongue: an adaptive campaign of "
                f"{cp['runs_made']} runs ({cp['stopped']}), {cp['elapsed_s']:.1f} s beside the "
                "experiment"
            )
        elif log and "elapsed_s" in d:
            log(f"      identification from the tongue: {d['elapsed_s']:.1f} s")
    return d
