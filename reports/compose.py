"""The report's documents: figures (PNG, SVG, PDF), one self-contained HTML, one PDF.

The content is laid out once, as a list of sections made of blocks
(paragraphs, tables, preformatted text, figures); `render_html` and
`render_pdf` draw the same blocks, so the two documents say the same
things. The HTML embeds its figures as data URIs and carries its style
inline: it opens offline and fetches nothing. The PDF is composed with
reportlab on A4 pages (text, tables whose cells wrap, headings kept with
what follows them), each figure merged in as matplotlib's own vector PDF
(pypdf) into a box in the flow, its caption below it.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from stability import atomic_write_text, written_beside

from .figures import (
    COLORS,
    plot_calibration,
    plot_phase_diagram,
    plot_response,
    plot_time_series,
    save_figure,
    theory_edges_at,
)

__all__ = ["write_documents", "build_sections", "render_html", "render_pdf"]


def _g(x, fmt=".4f"):
    return "-" if x is None else format(x, fmt)


# -- figures ------------------------------------------------------------------------


def _figures(content, theory, curve, sim_runs, exp_sets, calibration) -> dict:
    """name -> (matplotlib Figure, caption)."""
    figs = {}
    exps = []
    for s in exp_sets["stores"]:
        if s["edges"]:
            grid = s["data"]["wbar"].values if "data" in s else None
            exps.append({"label": s["label"], "edges": s["edges"], "grid": grid, "points": []})
    pts_by_label = {}
    for r in exp_sets["runs"]:
        sm = r["summary"]
        pts_by_label.setdefault(r["label"], []).append((sm["wbar"], sm["abar"], sm["state"]))
    for lab, pts in pts_by_label.items():
        exps.append({"label": lab, "edges": None, "points": pts})
    figs["phase_diagram"] = (
        plot_phase_diagram(
            theory,
            simulation=content["simulation"]["sweep"]["boundaries"],
            experiments=exps,
            calibrated=(content.get("theory_calibrated") or {}).get("boundaries"),
        ),
        "Phase diagram (the paper's Fig. 3). Blue: linear theory, continuous (dotted) and "
        "sampled at dt = 35 ms (solid), each evaluated on a fine abar grid through its tip, "
        "shaded +-1 sigma from the uncertainties of beta and f_r where linear propagation "
        "holds (16-84 % of the Monte Carlo elsewhere); dash-dotted, when there is a "
        "calibration: the sampled theory at the calibrated pendulum and the rig's delay. "
        "Vermilion open circles: the simulated edges (batch engine, bisected to 0.002), drawn "
        "over the sampled theory. Green: the experiment; edges of an experimental sweep with "
        "bars spanning the grid interval that brackets them, runs filled where mixed and open "
        "where not locked. Black + and x: the paper's Fig. 2 points. Region I (mixed "
        "reality) is inside.",
    )
    prm = content["parameters"]
    edges_at = theory_edges_at(curve.abar, prm["beta"], prm["f_r"], prm["dt"])
    figs["response"] = (
        plot_response(curve, experiment=exp_sets["response"], theory=edges_at),
        f"Response curves X(wbar) at abar = {curve.abar:g} (the paper's Fig. 4). Simulation "
        "swept up and down, each point starting from the previous point's final state (kicked "
        f"to {curve.kick_rad:g} rad when at rest). Experimental points are separate runs, each "
        "from rest. Up: solid line, filled triangles; down: dashed line, open triangles; a "
        "line joins grid neighbours only. Blue vertical lines: the theory's edges at this "
        "abar (dotted continuous, solid sampled); x at the top: over the top (X > pi).",
    )
    panels = []
    by_point = {}
    for r in exp_sets["runs"]:
        sm = r["summary"]
        by_point.setdefault((round(sm["wbar"], 9), round(sm["abar"], 9)), r)
    for d in sim_runs:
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
    figs["time_series"] = (
        plot_time_series(panels),
        "Time series at a mixed and a dual point (the paper's Fig. 2). Left: the whole run "
        "as the envelope (extremes per period of the real pendulum) of theta (solid, shaded) "
        "and phi (dashed); right: the last 5 s, where the phase of theta (real pendulum, "
        "solid) and phi (virtual pendulum, dashed) can be read. Vermilion: simulation; "
        "green: experiment.",
    )
    if calibration is not None:
        figs["calibration"] = (
            plot_calibration(calibration),
            "Free decay(s), one colour per file, with the fitted model (filterpy UKF + RTS "
            "smoother) and each file's chosen damping model. Bottom: residuals (data - model) "
            "of the smoother, which tracks the data by construction, and of the independent "
            "least-squares fit of the ODE's solution.",
        )
    return figs


# -- sections -----------------------------------------------------------------------


def build_sections(content: dict) -> list[dict]:
    """The report's sections: {"title", "blocks": [(kind, ...)]}.

    Block kinds: ("p", text), ("table", header list, rows of str), ("pre", text),
    ("fig", name, caption), ("list", items), ("files", [(what, path), ...]): the
    records and stores a section's numbers and figures come from (`section_files`).
    """
    S = _build_sections(content)
    files = section_files(content)
    for sec in S:
        used = files.get(sec["title"].split(" at abar")[0])
        if used:
            sec["blocks"].append(("files", used))
    return S


def section_files(content: dict) -> dict:
    """Section title -> [(what, path)] of the records and stores it used.

    Sections whose numbers are computed and not stored (the theory, the simulated
    response curves) name the Provenance entry that recomputes them instead
    (path None).
    """
    c = content
    sim, ex = c["simulation"], c["experiment"]
    cal = c.get("calibration") or {}
    sweep = [("simulated sweep (Zarr store)", sim["sweep"].get("out"))]
    stores = [(f"{e['label']} (Zarr store)", e["path"]) for e in ex.get("edges", [])]
    exp_runs = [(f"{r['label']}, run record", r["path"]) for r in ex.get("runs", [])]
    sim_runs = [("simulated run record", r.get("record")) for r in sim.get("runs", [])]
    decays = [("decay recording", i["path"]) for i in cal.get("inputs", [])]
    cal_file = c.get("calibration_file")
    calib = [("calibration file", cal_file["path"])] if cal_file else []
    theory = [("linear theory: computed, recomputed by Provenance 'theory'", None)]
    resp = [("simulated response: computed, recomputed by Provenance 'response'", None)]
    resp += [(f"{r['label']} (Zarr store)", r["path"]) for r in ex.get("response", [])]
    out = {
        "Parameters and their sources": calib + decays,
        "Phase diagram": theory + sweep + stores + exp_runs,
        "Critical frequency ratio per coupling": theory + sweep + stores,
        "Response curves": resp,
        "Time series (Fig. 2 points)": sim_runs + exp_runs,
        "Calibration": decays + calib,
    }
    return {k: [(w, p) for w, p in v if p is not None or w.endswith("'")] for k, v in out.items()}


def _build_sections(content: dict) -> list[dict]:
    """The sections without their lists of files."""
    c = content
    prm = c["parameters"]
    th = c["theory"]
    sim = c["simulation"]
    ex = c["experiment"]
    S = []

    # summary
    b = []
    for f in c.get("failed", []):
        b.append(
            (
                "p",
                f"FAILED SECTION: {f['section']}: {f['reason']}. It is missing from this "
                f"report; recompute it with: {f['recompute']}",
            )
        )
    if ex["emulated"] is not None:
        b.append(("p", "EMULATED EXPERIMENT: " + ex["emulated"]["note"] + "."))
    tip, ctip = th["tip"], th["continuous_tip"]
    b.append(
        (
            "p",
            f"Tip of the tongue: continuous theory wbar = {_g(ctip['wbar'])}, abar = "
            f"{_g(ctip['abar'])}; sampled at dt = {th['dt']:g} s: wbar = {_g(tip['wbar'])}, "
            f"abar = {_g(tip['abar'])}.",
        )
    )
    for who in ("simulation", "experiment"):
        diffs = [
            abs(r[f"{who}_minus_sampled_{side}"])
            for r in c["table"]
            for side in ("low", "high")
            if r[f"{who}_minus_sampled_{side}"] is not None
        ]
        if diffs:
            b.append(
                (
                    "p",
                    f"{who.capitalize()} against the sampled theory: edges within "
                    f"{max(diffs):.4f} in wbar (median {np.median(diffs):.4f}) over "
                    f"{len(diffs)} edges of the table.",
                )
            )
    gap = calibrated_gap_text(c)
    if gap:
        b.append(("p", gap))
    co = (c.get("linear_theory_limits") or {}).get("coulomb_onset")
    if co:
        b.append(("p", co["summary"]))
    resp = sim["response"]
    hy = resp["hysteresis"]
    b.append(
        (
            "p",
            f"Simulated response at abar = {resp['abar']:g}: "
            + (
                resp["hysteresis_note"]
                if resp.get("hysteresis_note")
                else (
                    "hysteresis at wbar = " + ", ".join(f"{w:.3f}" for w in hy)
                    if hy
                    else "no hysteresis (up and down sweeps end in the same states)"
                )
            )
            + ".",
        )
    )
    if c["calibration"] is not None:
        cal = c["calibration"]
        line = (
            f"Calibration of the decay: beta = {cal['beta']:.4f} +- {cal['beta_sigma']:.2g} 1/s, "
            f"f_r = {cal['f_r']:.5f} +- {cal['f_r_sigma']:.2g} Hz ({cal['damping_model']} damping)"
        )
        if ex["emulated"] is not None:
            t = ex["emulated"]["truth"]
            line += (
                f"; the emulated pendulum's truth: beta = {t['true_beta_per_s']:g} 1/s "
                "(linear part), "
                f"f_r = {t['true_f_r_hz']:g} Hz; nominal: {prm['beta']:g} 1/s, {prm['f_r']:g} Hz"
            )
        b.append(("p", line + "."))
    if c["missing"]:
        b.append(("p", "Missing: " + "; ".join(c["missing"]) + "."))
    if c["set_aside"]:
        b.append(("p", f"{len(c['set_aside'])} input(s) set aside: see Inputs."))
    S.append({"title": "Summary", "blocks": b})

    # parameters
    src = prm["sources"]
    rows = [
        ["beta", f"{prm['beta']:.6g}", f"{prm['sigma_beta']:.3g}", "1/s", src["beta"]],
        ["f_r", f"{prm['f_r']:.6g}", f"{prm['sigma_fr']:.3g}", "Hz", src["f_r"]],
        ["dt", f"{prm['dt']:g}", "-", "s", src["dt"]],
        ["duration", f"{prm['duration']:g}", "-", "s", src["duration"]],
        ["phi0", f"{prm['phi0']:g}", "-", "rad", src["phi0"]],
        [
            "a_r",
            "= abar (a_v = a_r)" if prm["a_r"] is None else f"{prm['a_r']:.4g} (a_v = abar^2/a_r)",
            "-",
            "-",
            "experiment's lever" if prm["a_r"] is not None else "CLI rule",
        ],
    ]
    b = [
        ("table", ["parameter", "value", "sigma", "unit", "source"], rows),
        (
            "p",
            "beta is the damping of both pendula in the theory and the simulation (the "
            "virtual pendulum's and the nominal real one's); abar = sqrt(a_v a_r).",
        ),
    ]
    if c["calibration_file"] is not None:
        cf = c["calibration_file"]
        b.append(("p", f"Calibration file {cf['path']} (SHA-256 {cf['sha256'][:16]}...)."))
    if ex["emulated"] is not None:
        t = ex["emulated"]["truth"]
        b.append(
            (
                "table",
                ["emulated pendulum (truth)", "value"],
                [
                    ["beta (linear damping)", f"{t['true_beta_per_s']:g} 1/s"],
                    ["f_r", f"{t['true_f_r_hz']:g} Hz"],
                    ["quadratic damping", f"{t['quadratic_per_rad']:g} 1/rad"],
                    ["Coulomb friction", f"{t['coulomb_rad_per_s2']:g} rad/s^2"],
                    [
                        "encoder",
                        f"{t['rig']['counts_per_rev']} counts/rev, noise {t['noise_rad']:g} rad",
                    ],
                    ["actuator delay", f"{t['actuator_delay_steps']} sample(s)"],
                    ["a_r (lever)", f"{t['rig']['a_r']:.4g}"],
                    ["clock", f"x{t['speed']:g} real time"],
                ],
            )
        )
    S.append({"title": "Parameters and their sources", "blocks": b})

    # derivation
    d = th.get("derivation") or {}
    b = [
        (
            "p",
            "Linearising eqs. (1) and (3) about rest (eqs. 5, 6) and eliminating the "
            "coupling gives a fourth-order characteristic polynomial in s; the rest state "
            "loses stability (the tongue's edge) where its Hurwitz determinant Delta_3 "
            "vanishes. The sampled-data boundary is where the spectral radius of the "
            "Jacobian of the rig's very loop step reaches 1.",
        ),
        ("pre", "P(s) = " + d.get("polynomial_equal_damping", "")),
        ("pre", "abar_c^2(wbar) = " + d.get("critical_abar2_equal_damping", "")),
        ("pre", "wbar_c,low  = " + d.get("critical_wbar_low", "")),
        ("pre", "wbar_c,high = " + d.get("critical_wbar_high", "")),
        ("pre", f"tip: wbar = {d.get('tip_wbar', '')},  abar = {d.get('tip_abar', '')}"),
        ("pre", "frequency on the boundary: " + d.get("boundary_omega_equal_damping", "")),
        (
            "table",
            ["errata: where", "printed", "derived"],
            [[e["where"], e["printed"], e["derived"]] for e in d.get("errata", [])],
        ),
    ]
    S.append({"title": "Derivation in brief", "blocks": b})

    S.append(
        {
            "title": "Phase diagram",
            "blocks": [("fig", "phase_diagram", None)],
        }
    )

    # table
    rows = []
    for r in c["table"]:
        for side in ("low", "high"):
            rows.append(
                [
                    f"{r['abar']:.3f}",
                    side,
                    _g(r[f"continuous_{side}"]),
                    _g(r[f"sampled_{side}"]),
                    _g(r[f"simulation_{side}"]),
                    _g(r[f"experiment_{side}"]),
                    _g(r[f"sampled_minus_continuous_{side}"], "+.4f"),
                    _g(r[f"simulation_minus_sampled_{side}"], "+.4f"),
                    _g(r[f"experiment_minus_sampled_{side}"], "+.4f"),
                    _g(r.get(f"calibrated_{side}")),
                    _g(r.get(f"experiment_minus_calibrated_{side}"), "+.4f"),
                ]
            )
    b = [
        (
            "p",
            "Critical wbar_c per abar. Simulation: edges bisected to 0.002 (runs near an "
            "edge lengthened); experiment: midpoints between the grid points of the "
            "experimental sweep(s). Calibrated: the sampled theory at the calibrated "
            "pendulum and the rig's delay, on the experiment's wbar axis. '-': no edge "
            "(below the tip, or outside the range, or no calibration).",
        ),
        (
            "table",
            [
                "abar",
                "edge",
                "continuous",
                "sampled",
                "simulation",
                "experiment",
                "sampled-cont.",
                "sim.-sampled",
                "exp.-sampled",
                "calibrated",
                "exp.-calib.",
            ],
            rows,
        ),
    ]
    S.append({"title": "Critical frequency ratio per coupling", "blocks": b})
    lim = linear_limits_section(c)
    if lim is not None:
        S.append(lim)

    # response
    b = [("fig", "response", None)]
    for r in ex["response"]:
        mixed = [w for w, s in zip(r["wbar"], r["state"], strict=True) if s == "mixed"]
        b.append(
            (
                "p",
                f"{r['label']}: mixed for wbar in "
                + (f"{min(mixed):.3f} .. {max(mixed):.3f}" if mixed else "none")
                + f" ({len(r['wbar'])} runs).",
            )
        )
    for k in ("up", "down"):
        dd = resp[k]
        mixed = [w for w, s in zip(dd["wbar"], dd["state"], strict=True) if s == "mixed"]
        b.append(
            (
                "p",
                f"simulation, sweep {k}: mixed for wbar in "
                + (f"{min(mixed):.3f} .. {max(mixed):.3f}" if mixed else "none")
                + ".",
            )
        )
    S.append({"title": f"Response curves at abar = {resp['abar']:g}", "blocks": b})

    # time series
    rows = []
    for r in sim["runs"]:
        rows.append(
            [
                "simulation",
                f"{r['wbar']:g}",
                f"{r['abar']:g}",
                f"{r['a_v']:.4g}",
                f"{r['a_r']:.4g}",
                str(r["state"]),
                _g(r["X"]),
                _g(r["freq_hz"]),
                _g(r["phase_rad"], ".3f"),
            ]
        )
    for r in ex["runs"]:
        rows.append(
            [
                r["label"],
                f"{r['wbar']:g}",
                f"{r['abar']:g}",
                _g(r["a_v"], ".4g"),
                _g(r["a_r"], ".4g"),
                str(r["state"]),
                _g(r["X"]),
                _g(r["freq_hz"]),
                _g(r["phase_rad"], ".3f"),
            ]
        )
    b = [
        ("fig", "time_series", None),
        (
            "table",
            [
                "source",
                "wbar",
                "abar",
                "a_v",
                "a_r",
                "state",
                "X [rad]",
                "freq [Hz]",
                "phase [rad]",
            ],
            rows,
        ),
    ]
    S.append({"title": "Time series (Fig. 2 points)", "blocks": b})

    # calibration
    if c["calibration"] is not None:
        cal = c["calibration"]
        rows = [
            [
                Path(f["source"]).name,
                f["damping_model"],
                f"{f['beta']:.5g} +- {f['beta_sigma']:.2g}",
                f"{f['f_r']:.6g} +- {f['f_r_sigma']:.2g}",
                f"{f['residual_rms_rad']:.3g}",
                str(f["samples"]),
            ]
            for f in cal["per_file"]
        ]
        b = [
            ("fig", "calibration", None),
            (
                "table",
                ["file", "damping", "beta [1/s]", "f_r [Hz]", "residual rms [rad]", "samples"],
                rows,
            ),
            (
                "p",
                f"Combined: beta = {cal['beta']:.5g} +- {cal['beta_sigma']:.2g} 1/s, f_r = "
                f"{cal['f_r']:.6g} +- {cal['f_r_sigma']:.2g} Hz; damping model "
                f"{cal['damping_model']} (chosen by BIC).",
            ),
        ]
        for w in cal.get("warnings") or []:
            b.append(("p", "warning: " + w))
        S.append({"title": "Calibration", "blocks": b})
    elif c["calibration_file"] is not None:
        cf = c["calibration_file"]
        S.append(
            {
                "title": "Calibration",
                "blocks": [
                    (
                        "p",
                        f"From {cf['path']}: beta = {cf['beta']:.5g} +- {cf['beta_sigma']:.2g} "
                        f"1/s, f_r = {cf['f_r']:.6g} +- {cf['f_r_sigma']:.2g} Hz "
                        f"({cf['damping_model']} damping). No decay was given, so no fit or "
                        "residuals are shown (pass --decay FILE).",
                    )
                ],
            }
        )

    # inputs
    b = []
    if ex["inputs"]:
        b.append(
            (
                "table",
                ["input", "kind", "recognised as", "beta", "f_r", "dt"],
                [
                    [
                        i["path"],
                        i["kind"],
                        i["label"],
                        _g(i["parameters"].get("beta"), ".6g"),
                        _g(i["parameters"].get("f_r"), ".6g"),
                        _g(i["parameters"].get("dt"), "g"),
                    ]
                    for i in ex["inputs"]
                ],
            )
        )
    if c["set_aside"]:
        b.append(("p", "Set aside (not mixed into the comparison):"))
        b.append(("list", [f"{s['path']}: {s['why']}" for s in c["set_aside"]]))
    if c["notes"]:
        b.append(("list", c["notes"]))
    if c["missing"]:
        b.append(("p", "Missing:"))
        b.append(("list", c["missing"]))
    if not b:
        b.append(("p", "Every input was used."))
    S.append({"title": "Inputs", "blocks": b})

    # provenance
    pv = c["provenance"]
    b = [
        (
            "table",
            ["", ""],
            [
                ["software", f"{pv['software']} {pv['version']}"],
                ["command", pv["command"]],
                ["date (UTC)", pv["date"]],
            ],
        )
    ]
    if pv["inputs"]:
        b.append(
            (
                "table",
                ["input", "SHA-256"],
                [[i["path"], i["sha256"] or "(folder)"] for i in pv["inputs"]],
            )
        )
    b.append(("p", "Each section recomputed by:"))
    b.append(("table", ["section", "command"], [[k, v] for k, v in pv["commands"].items()]))
    S.append({"title": "Provenance", "blocks": b})
    return S


# -- HTML -----------------------------------------------------------------------------

_CSS = f"""
body {{ font-family: sans-serif; max-width: 60em; margin: 2em auto; color: #222;
  line-height: 1.4; }}
h1 {{ font-size: 1.5em; }}
h2 {{ font-size: 1.2em; border-bottom: 1px solid #ccc; margin-top: 2em; }}
table {{ border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }}
td, th {{ border: 1px solid #ccc; padding: 2px 6px; text-align: left; vertical-align: top; }}
pre {{ background: #f6f6f6; padding: 0.4em; white-space: pre-wrap; font-size: 0.85em; }}
figure {{ margin: 1em 0; }} figure img {{ max-width: 100%; }}
figcaption {{ font-size: 0.85em; color: #444; }}
.files {{ font-size: 0.8em; color: #444; }}
.legend span {{ display: inline-block; width: 1em; height: 0.6em; margin: 0 0.3em; }}
.theory {{ background: {COLORS["theory"]}; }} .simulation {{ background: {COLORS["simulation"]}; }}
.experiment {{ background: {COLORS["experiment"]}; }}
"""


def _file_link(what: str, path, base) -> str:
    """A file named in the report: a relative link when it lies in the report's folder."""
    e = html.escape
    if path is None:
        return e(what)
    p = Path(path)
    if base is not None:
        try:
            rel = p.resolve().relative_to(Path(base).resolve())
        except ValueError:
            rel = None
        if rel is not None:
            return f'{e(what)}: <a href="{e(rel.as_posix())}">{e(rel.as_posix())}</a>'
    return f"{e(what)}: <code>{e(str(p))}</code>"


def render_html(title: str, sections, images: dict, captions: dict, base=None) -> str:
    """One self-contained HTML page (figures as PNG data URIs, style inline).

    ``base``: the report's folder; files inside it are linked by relative
    address (the folder copied elsewhere keeps its links).
    """
    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="generator" content="interreality">',
        f"<title>{e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{e(title)}</h1>",
        '<p class="legend">Colours: <span class="theory"></span>theory '
        '<span class="simulation"></span>simulation <span class="experiment"></span>'
        "experiment</p>",
    ]
    for s in sections:
        out.append(f"<section><h2>{e(s['title'])}</h2>")
        for blk in s["blocks"]:
            kind = blk[0]
            if kind == "p":
                out.append(f"<p>{e(blk[1])}</p>")
            elif kind == "pre":
                out.append(f"<pre>{e(blk[1])}</pre>")
            elif kind == "list":
                out.append("<ul>" + "".join(f"<li>{e(x)}</li>" for x in blk[1]) + "</ul>")
            elif kind == "table":
                head = "".join(f"<th>{e(h)}</th>" for h in blk[1])
                body = "".join(
                    "<tr>" + "".join(f"<td>{e(str(x))}</td>" for x in r) + "</tr>" for r in blk[2]
                )
                out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
            elif kind == "files":
                out.append(
                    '<p class="files">Records and stores used: '
                    + "; ".join(_file_link(w, p, base) for w, p in blk[1])
                    + "</p>"
                )
            elif kind == "fig":
                name = blk[1]
                if name not in images:
                    continue
                data = base64.b64encode(images[name]).decode("ascii")
                out.append(
                    f'<figure id="fig-{name}"><img alt="{e(name)}" '
                    f'src="data:image/png;base64,{data}"><figcaption>{e(captions[name])}'
                    "</figcaption></figure>"
                )
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out)


# -- PDF ------------------------------------------------------------------------------

# A4 pages composed by reportlab (flowing text, tables whose cells wrap, headings kept
# with what follows them); each figure is matplotlib's own vector PDF, merged by pypdf
# into the box reserved for it, its caption below the box.

_MARGIN_PT = 51.0  # 18 mm
_FIG_DPI = 72.0


def _pdf_styles():
    from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet

    base = getSampleStyleSheet()
    body = ParagraphStyle("body", parent=base["BodyText"], fontSize=9, leading=11.5)
    return {
        "title": ParagraphStyle("title", parent=base["Title"], fontSize=14, leading=17),
        "h": ParagraphStyle(
            "h",
            parent=base["Heading2"],
            fontSize=11.5,
            leading=14,
            keepWithNext=1,
            spaceBefore=10,
            spaceAfter=4,
        ),
        "p": body,
        "alert": ParagraphStyle(
            "alert", parent=body, textColor="#a00000", fontName="Helvetica-Bold"
        ),
        "pre": ParagraphStyle(
            "pre",
            parent=body,
            fontName="Courier",
            fontSize=7.2,
            leading=8.8,
            leftIndent=8,
            splitLongWords=1,
        ),
        "cell": ParagraphStyle("cell", parent=body, fontSize=7.2, leading=8.6, splitLongWords=1),
        "head": ParagraphStyle(
            "head", parent=body, fontSize=7.2, leading=8.6, fontName="Helvetica-Bold"
        ),
        "caption": ParagraphStyle("caption", parent=body, fontSize=8, leading=10, spaceBefore=3),
        "files": ParagraphStyle(
            "files", parent=body, fontSize=7.5, leading=9.5, textColor="#444444", splitLongWords=1
        ),
        "list": ParagraphStyle("list", parent=body, leftIndent=12, bulletIndent=2),
    }


def _esc(text) -> str:
    from xml.sax.saxutils import escape

    return escape(str(text))


def _column_widths(head, rows, width, style) -> list:
    """Column widths [pt]: each wide enough for its longest word, the rest shared out.

    Every column first gets its longest word (bold header included) and the
    cell padding; what is left of ``width`` goes to the columns in proportion
    to how much more their longest cell needs. When even the longest words do
    not fit, all shrink alike (a long word then wraps inside its cell).
    """
    from reportlab.pdfbase.pdfmetrics import stringWidth

    pad = 6.0
    fs = style.fontSize
    lo, hi = [], []
    for j in range(len(head)):
        texts = [str(head[j])] + [str(r[j]) for r in rows]
        words = [w for t in texts for w in t.split()] or [""]
        lo.append(max(stringWidth(w, "Helvetica-Bold", fs) for w in words) + pad)
        hi.append(max(stringWidth(t, "Helvetica-Bold", fs) for t in texts) + pad)
    if sum(lo) >= width:
        return [w * width / sum(lo) for w in lo]
    extra = [h - low for h, low in zip(hi, lo, strict=True)]
    room = width - sum(lo)
    if sum(extra) <= room:
        return [h + (room - sum(extra)) / len(hi) for h in hi]
    return [low + room * e / sum(extra) for low, e in zip(lo, extra, strict=True)]


def _table(head, rows, width, st):
    """A table whose cells wrap at word boundaries (a long token is split, never cut)."""
    from reportlab.platypus import Paragraph, Table, TableStyle

    cells = [[Paragraph(_esc(h), st["head"]) for h in head]]
    cells += [[Paragraph(_esc(x), st["cell"]) for x in r] for r in rows]
    widths = _column_widths(head, rows, width, st["cell"])
    t = Table(cells, colWidths=widths, repeatRows=1, hAlign="LEFT")
    t.setStyle(
        TableStyle(
            [
                ("GRID", (0, 0), (-1, -1), 0.3, "#bbbbbb"),
                ("BACKGROUND", (0, 0), (-1, 0), "#eeeeee"),
                ("VALIGN", (0, 0), (-1, -1), "TOP"),
                ("LEFTPADDING", (0, 0), (-1, -1), 2.5),
                ("RIGHTPADDING", (0, 0), (-1, -1), 2.5),
                ("TOPPADDING", (0, 0), (-1, -1), 1.2),
                ("BOTTOMPADDING", (0, 0), (-1, -1), 1.2),
            ]
        )
    )
    return t


#: Smallest scale of a figure shrunk to fill the rest of a page (else it starts the next one).
_MIN_SHRINK = 0.62


def _figure_box_class():
    from reportlab.platypus import Flowable

    class FigureBox(Flowable):
        """Room for a figure and its caption below it; records where the figure lands.

        The figure keeps its aspect ratio; it shrinks (down to `_MIN_SHRINK`
        of its size) to fit the rest of a page, and otherwise moves to the
        next page whole. The caption is a paragraph under the figure's box,
        so it never overprints the axes.
        """

        def __init__(self, name, width, height, caption, placed):
            super().__init__()
            self.name, self.w0, self.h0 = name, width, height
            self.caption, self.placed = caption, placed
            self.k = 1.0

        def wrap(self, avail_w, avail_h):
            _, ch = self.caption.wrap(avail_w, avail_h)
            self.cap_h = ch + 3.0
            room = avail_h - self.cap_h
            self.k = 1.0 if room >= self.h0 else max(room / self.h0, 0.0)
            if self.k < _MIN_SHRINK:
                self.k = 1.0  # does not fit here: the frame moves it to the next page
            self.width, self.height = avail_w, self.h0 * self.k + self.cap_h
            return self.width, self.height

        def draw(self):
            fw, fh = self.w0 * self.k, self.h0 * self.k
            dx = 0.5 * (self.width - fw)
            x0, y0 = self.canv.absolutePosition(dx, self.cap_h)
            self.placed[self.name] = {
                "page": self.canv.getPageNumber(),
                "box_pt": [float(x0), float(y0), float(x0 + fw), float(y0 + fh)],
                "scale": self.k,
            }
            self.caption.drawOn(self.canv, 0, 0)

    return FigureBox


def render_pdf(path, title: str, sections, figures: dict, figure_pdfs=None) -> dict:
    """The same sections as an A4 PDF, figures in vector form with their captions below.

    Text, tables (cells wrapped, columns sized to their content) and headings
    (kept with the block that follows) are laid out by reportlab on A4 pages;
    each figure's own PDF (matplotlib) is scaled to the text width and merged
    by pypdf into a box reserved for it in the flow, the caption under the box.

    Parameters
    ----------
    path : str or Path
    title : str
    sections : list of dict
        As `build_sections`.
    figures : dict
        name -> (matplotlib Figure, caption).
    figure_pdfs : dict, optional
        name -> the figure's PDF as saved (`save_figure`); default: saved here.

    Returns
    -------
    dict
        {"pages", "page_size_pt", "figures": {name: {"page", "box_pt",
        "axes_pt": [[x0, y0, x1, y1], ...]}}}; points from the page's
        bottom-left corner.
    """
    import io

    from pypdf import PdfReader, PdfWriter, Transformation
    from reportlab.lib.pagesizes import A4
    from reportlab.platypus import KeepTogether, Paragraph, SimpleDocTemplate, Spacer

    st = _pdf_styles()
    frame_w = A4[0] - 2 * _MARGIN_PT - 12.0  # the frame pads its content by 6 pt a side
    frame_h = A4[1] - 2 * _MARGIN_PT - 12.0
    FigureBox = _figure_box_class()
    placed: dict = {}
    fig_pdfs, axes_frac, scale = {}, {}, {}
    story = [Paragraph(_esc(title), st["title"])]
    for s in sections:
        heading = Paragraph(_esc(s["title"]), st["h"])
        start = len(story)
        story.append(heading)
        for blk in s["blocks"]:
            kind = blk[0]
            if kind == "p":
                style = st["alert"] if blk[1].startswith("EMULATED") else st["p"]
                story.append(Paragraph(_esc(blk[1]), style))
            elif kind == "pre":
                story.append(Paragraph(_esc(blk[1]), st["pre"]))
            elif kind == "list":
                for x in blk[1]:
                    story.append(Paragraph(_esc(x), st["list"], bulletText="-"))
            elif kind == "files":
                text = "; ".join(w if p is None else f"{w}: {p}" for w, p in blk[1])
                story.append(Paragraph(_esc("Records and stores used: " + text), st["files"]))
            elif kind == "table":
                story.append(_table(blk[1], blk[2], frame_w, st))
                story.append(Spacer(1, 4))
            elif kind == "fig" and blk[1] in figures:
                name = blk[1]
                fig, caption = figures[name]
                w_in, h_in = fig.get_size_inches()
                k = min(frame_w / (w_in * _FIG_DPI), 0.75 * frame_h / (h_in * _FIG_DPI))
                scale[name] = k
                if figure_pdfs and name in figure_pdfs:
                    fig_pdfs[name] = figure_pdfs[name]
                else:
                    buf = io.BytesIO()
                    fig.savefig(buf, format="pdf")
                    fig_pdfs[name] = buf.getvalue()
                renderer = fig.canvas.get_renderer()
                fw, fh = fig.bbox.width, fig.bbox.height
                axes_frac[name] = []
                for ax in fig.axes:
                    b = ax.get_window_extent(renderer)
                    axes_frac[name].append([b.x0 / fw, b.y0 / fh, b.x1 / fw, b.y1 / fh])
                cap = Paragraph(_esc(caption), st["caption"])
                story.append(FigureBox(name, w_in * _FIG_DPI * k, h_in * _FIG_DPI * k, cap, placed))
                story.append(Spacer(1, 6))
        # a heading stays on the page of the block that follows it
        if len(story) > start + 1:
            story[start : start + 2] = [KeepTogether(story[start : start + 2])]
    buf = io.BytesIO()
    doc = SimpleDocTemplate(
        buf,
        pagesize=A4,
        leftMargin=_MARGIN_PT,
        rightMargin=_MARGIN_PT,
        topMargin=_MARGIN_PT,
        bottomMargin=_MARGIN_PT,
        title=title,
        creator="interreality",
        author="interreality",
    )
    doc.build(story)
    reader = PdfReader(io.BytesIO(buf.getvalue()))
    writer = PdfWriter()
    for page in reader.pages:
        writer.add_page(page)
    layout = {"pages": len(reader.pages), "page_size_pt": [A4[0], A4[1]], "figures": {}}
    for name, where in placed.items():
        fig_page = PdfReader(io.BytesIO(fig_pdfs[name])).pages[0]
        x0, y0, x1, y1 = where["box_pt"]
        k = scale[name] * where["scale"]
        page = writer.pages[where["page"] - 1]
        page.merge_transformed_page(fig_page, Transformation().scale(k, k).translate(x0, y0))
        w, h = x1 - x0, y1 - y0
        layout["figures"][name] = {
            "page": where["page"],
            "box_pt": where["box_pt"],
            "scale": k,
            "axes_pt": [
                [x0 + a * w, y0 + b * h, x0 + c * w, y0 + d * h] for a, b, c, d in axes_frac[name]
            ],
        }
    writer.add_metadata({"/Title": title, "/Creator": "interreality"})
    with open(path, "wb") as f:
        writer.write(f)
    return layout


# -- all of it ------------------------------------------------------------------------


def calibrated_gap_text(c: dict) -> str | None:
    """The summary's sentence on the two gaps: experiment against the nominal theory and
    against the theory at the calibrated pendulum and the rig's delay (None without them)."""
    gaps = c.get("edge_gaps") or {}
    gn, gc = gaps.get("experiment_vs_nominal", {}), gaps.get("experiment_vs_calibrated", {})
    if not (gn.get("n") and gc.get("n")):
        return None
    tc = c["theory_calibrated"]
    dm = tc.get("damping") or {}
    dl = tc.get("delay") or {}
    stores = [e for e in c.get("experiment", {}).get("edges", []) if e.get("boundaries")]
    refined = [e["refined"]["tolerance"] for e in stores if e.get("refined")]
    how = (
        f"experimental edges refined by tracing to {max(refined):g} in wbar"
        if refined and len(refined) == len(stores)
        else "experimental edges read off the grid, not refined"
    )
    used = {
        "linear": "the calibration's linear beta",
        "equivalent_small_amplitude": "the small-amplitude limit of the equivalent linear damping",
        "equivalent_at_amplitude": f"the equivalent linear damping at {dm.get('amplitude_rad')} "
        "rad (Coulomb friction: the linear theory does not hold at small amplitude)",
    }.get(dm.get("used"), "the calibration's beta")
    src = {"emulator": "the emulator's", "check-rig": "measured by check-rig", "none": "none"}
    return (
        f"Experiment against the nominal sampled theory: edges within {gn['max']:.4f} "
        f"(median {gn['median']:.4f}); against the theory at the calibrated pendulum "
        f"(beta_r = {tc['beta_r']:.4g} 1/s, {used}; f_r = {tc['f_r']:.5g} Hz) and the rig's "
        f"delay ({tc['delay_steps']} steps, {src.get(dl.get('source'), dl.get('source', ''))})"
        f": within {gc['max']:.4f} (median {gc['median']:.4f}), over {gc['n']} edges ({how})."
    )


def linear_limits_section(c: dict) -> dict | None:
    """The section "Where the linear theory stops applying" (None without its content).

    From report.json's ``linear_theory_limits``: the onset with Coulomb
    friction by simulation (`rig.coulomb_onset`): settled states from a tiny
    and a large kick across the linear tongue, and the smallest kick that
    locks; and what the encoder and the noise do to the experiment's edges.
    """
    lim = c.get("linear_theory_limits")
    if not lim:
        return None
    b = [("p", p) for p in lim.get("notes", [])]
    co = lim.get("coulomb_onset")
    if co:
        b.append(("p", co["summary"]))
        rows = [
            [
                f"{w:.4f}",
                co["without_coulomb"]["small"][k],
                co["with_coulomb"]["small"][k],
                co["with_coulomb"]["large"][k],
                _g(co["threshold_rad"][k]),
            ]
            for k, w in enumerate(co["wbar"])
        ]
        b.append(
            (
                "table",
                [
                    "wbar",
                    f"kick {co['kick_small_rad']:g} rad, no friction",
                    f"kick {co['kick_small_rad']:g} rad, Coulomb",
                    f"kick {co['kick_large_rad']:g} rad, Coulomb",
                    "smallest kick that locks [rad]",
                ],
                rows,
            )
        )
        b.append(
            (
                "p",
                f"Settled runs (the settle rule) at abar = {co['abar']:g}, a_r = "
                f"{co['a_r']:g}, inside the linear sampled tongue ({co['linear_low']:.4f} .. "
                f"{co['linear_high']:.4f}); Coulomb friction {co['coulomb_rad_per_s2']:g} "
                "rad/s^2 on the real pendulum. Recomputed by Provenance 'coulomb onset'.",
            )
        )
    return {"title": "Where the linear theory stops applying", "blocks": b}


def write_documents(out, content, *, theory, curve, sim_runs, exp_sets, calibration) -> list:
    """Draw the figures (PNG, SVG and PDF under ``out/figures``, each from one drawing), write
    report.html (the PNGs embedded) and report.pdf (the PDFs merged in).

    Returns
    -------
    list of Path
        The figure files.
    """
    out = Path(out)
    figs = _figures(content, theory, curve, sim_runs, exp_sets, calibration)
    paths, images = [], {}
    meta = {"software": "interreality", "version": content["provenance"]["version"]}
    for name, (fig, _) in figs.items():
        for ext in (".png", ".svg", ".pdf"):
            paths.append(save_figure(fig, out / "figures" / f"{name}{ext}", meta, close=False))
        images[name] = paths[-3].read_bytes()  # the PNG, embedded in the HTML as it is
    sections = build_sections(content)
    captions = {k: v[1] for k, v in figs.items()}
    atomic_write_text(
        out / "report.html",
        render_html(content["title"], sections, images, captions, base=out),
    )
    pdfs = {k: (out / "figures" / f"{k}.pdf").read_bytes() for k in figs}
    with written_beside(out / "report.pdf") as tmp:
        content["pdf_layout"] = render_pdf(tmp, content["title"], sections, figs, figure_pdfs=pdfs)
    for fig, _ in figs.values():
        plt.close(fig)
    content["figures"] = {k: [str(p) for p in paths if p.stem == k] for k in figs}
    return paths
