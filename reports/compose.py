"""The report's documents: figures (PNG, SVG), one self-contained HTML, one PDF.

The content is laid out once, as a list of sections made of blocks
(paragraphs, tables, preformatted text, figures); `render_html` and
`render_pdf` draw the same blocks, so the two documents say the same
things. The HTML embeds its figures as data URIs and carries its style
inline: it opens offline and fetches nothing. The PDF is composed with
matplotlib (figures as vector pages, text and tables as typeset pages).
"""

from __future__ import annotations

import base64
import html
import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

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
            theory, simulation=content["simulation"]["sweep"]["boundaries"], experiments=exps
        ),
        "Phase diagram (the paper's Fig. 3). Blue: linear theory, continuous (dotted) and "
        "sampled at dt = 35 ms (solid), shaded +-1 sigma from the uncertainties of beta and "
        "f_r where linear propagation holds. Orange: the simulated tongue (batch engine, edges "
        "bisected to 0.002). Green: the experiment. Region I (mixed reality) is inside.",
    )
    prm = content["parameters"]
    edges_at = theory_edges_at(curve.abar, prm["beta"], prm["f_r"], prm["dt"])
    figs["response"] = (
        plot_response(curve, experiment=exp_sets["response"], theory=edges_at),
        f"Response curves X(wbar) at abar = {curve.abar:g} (the paper's Fig. 4). Simulation "
        "swept up and down, each point starting from the previous point's final state (kicked "
        f"to {curve.kick_rad:g} rad when at rest). Experimental points are separate runs, each "
        "from rest.",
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
        "Time series at a mixed and a dual point (the paper's Fig. 2): theta (solid) of the "
        "real pendulum and phi (dotted) of the virtual one.",
    )
    if calibration is not None:
        figs["calibration"] = (
            plot_calibration(calibration),
            "Free decay(s) with the fitted model (filterpy UKF + RTS smoother) and residuals.",
        )
    return figs


# -- sections -----------------------------------------------------------------------


def build_sections(content: dict) -> list[dict]:
    """The report's sections: {"title", "blocks": [(kind, ...)]}.

    Block kinds: ("p", text), ("table", header list, rows of str), ("pre", text),
    ("fig", name, caption), ("list", items).
    """
    c = content
    prm = c["parameters"]
    th = c["theory"]
    sim = c["simulation"]
    ex = c["experiment"]
    S = []

    # summary
    b = []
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
    resp = sim["response"]
    hy = resp["hysteresis"]
    b.append(
        (
            "p",
            f"Simulated response at abar = {resp['abar']:g}: "
            + (
                "hysteresis at wbar = " + ", ".join(f"{w:.3f}" for w in hy)
                if hy
                else "no hysteresis (up and down sweeps end in the same states)"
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
                ]
            )
    b = [
        (
            "p",
            "Critical wbar_c per abar. Simulation: edges bisected to 0.002 (runs near an "
            "edge lengthened); experiment: midpoints between the grid points of the "
            "experimental sweep(s). '-': no edge (below the tip, or outside the range).",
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
            ],
            rows,
        ),
    ]
    S.append({"title": "Critical frequency ratio per coupling", "blocks": b})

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
.legend span {{ display: inline-block; width: 1em; height: 0.6em; margin: 0 0.3em; }}
.theory {{ background: {COLORS["theory"]}; }} .simulation {{ background: {COLORS["simulation"]}; }}
.experiment {{ background: {COLORS["experiment"]}; }}
"""


def render_html(title: str, sections, images: dict, captions: dict) -> str:
    """One self-contained HTML page (figures as PNG data URIs, style inline)."""
    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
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

_PAGE = (8.27, 11.69)  # A4 [in]


def _text_lines(sections_part) -> list[tuple[str, str]]:
    """(style, line) for the text of a run of blocks, wrapped to the page."""
    lines = []
    for blk in sections_part:
        kind = blk[0]
        if kind == "h":
            lines += [("", ""), ("h", blk[1])]
        elif kind == "p":
            lines += [("p", x) for x in textwrap.wrap(blk[1], 95)] + [("", "")]
        elif kind == "pre":
            lines += [("pre", x) for x in textwrap.wrap(blk[1], 100, subsequent_indent="    ")]
        elif kind == "list":
            for x in blk[1]:
                w = textwrap.wrap(x, 92)
                lines += [("p", "- " + w[0])] + [("p", "  " + y) for y in w[1:]]
        elif kind == "table":
            head, rows = blk[1], blk[2]
            cells = [head] + [[str(x) for x in r] for r in rows]
            limit = max(8, 100 // max(1, len(head)) * 2)
            cells = [[x if len(x) <= limit else x[: limit - 3] + "..." for x in r] for r in cells]
            widths = [max(len(r[j]) for r in cells) for j in range(len(head))]

            def fmt(r, widths=widths):
                return "  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True))

            lines.append(("tt", fmt(cells[0])))
            lines.append(("tt", "-" * min(110, sum(widths) + 2 * len(widths))))
            for r in cells[1:]:
                line = fmt(r)
                for k in range(0, max(1, len(line)), 110):
                    lines.append(("tt", ("    " if k else "") + line[k : k + 110]))
            lines.append(("", ""))
    return lines


def _text_pages(pdf, lines, title=None) -> None:
    """Lay ``lines`` out on A4 pages; a run of lines of one style is one text object."""
    per_page = 62
    step = 0.0145  # line height, fraction of the page
    styles = {
        "h": {"fontsize": 11, "weight": "bold"},
        "pre": {"fontsize": 6.5, "family": "monospace"},
        "tt": {"fontsize": 6.5, "family": "monospace"},
    }
    for k in range(0, max(1, len(lines)), per_page):
        fig = plt.figure(figsize=_PAGE)
        y = 0.96
        if title and k == 0:
            head = textwrap.wrap(title, 72)
            fig.text(0.07, y, "\n".join(head), fontsize=12, weight="bold", va="top")
            y -= 0.022 * len(head) + 0.01
        page = lines[k : k + per_page]
        j = 0
        while j < len(page):
            style = page[j][0]
            n = 1
            while j + n < len(page) and page[j + n][0] == style and style != "h":
                n += 1
            kw = styles.get(style, {"fontsize": 8})
            spacing = step * _PAGE[1] * 72 / kw["fontsize"]
            text = "\n".join(t for _, t in page[j : j + n])
            fig.text(0.07, y, text, va="top", linespacing=spacing, **kw)
            y -= n * step if style != "h" else 0.02
            j += n
        pdf.savefig(fig)
        plt.close(fig)


def render_pdf(path, title: str, sections, figures: dict) -> None:
    """The same sections as a PDF: text pages, and each figure on a page of its own."""
    from matplotlib.backends.backend_pdf import PdfPages

    with PdfPages(path, metadata={"Title": title, "Creator": "interreality"}) as pdf:
        pending = []
        first = True
        for s in sections:
            pending.append(("h", s["title"]))
            for blk in s["blocks"]:
                if blk[0] == "fig":
                    if blk[1] not in figures:
                        continue
                    _text_pages(pdf, _text_lines(pending), title if first else None)
                    first = False
                    pending = []
                    fig, caption = figures[blk[1]]
                    fig.text(0.01, 0.005, textwrap.fill(caption, 140), fontsize=6, va="bottom")
                    pdf.savefig(fig)
                else:
                    pending.append(blk)
        if pending:
            _text_pages(pdf, _text_lines(pending), title if first else None)


# -- all of it ------------------------------------------------------------------------


def write_documents(out, content, *, theory, curve, sim_runs, exp_sets, calibration) -> list:
    """Draw the figures (PNG and SVG under ``out/figures``), write report.html and report.pdf.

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
        for ext in (".png", ".svg"):
            paths.append(save_figure(fig, out / "figures" / f"{name}{ext}", meta, close=False))
        images[name] = paths[-2].read_bytes()  # the PNG, embedded in the HTML as it is
    sections = build_sections(content)
    captions = {k: v[1] for k, v in figs.items()}
    (out / "report.html").write_text(
        render_html(content["title"], sections, images, captions), encoding="utf-8"
    )
    render_pdf(out / "report.pdf", content["title"], sections, figs)
    for fig, _ in figs.values():
        plt.close(fig)
    content["figures"] = {k: [str(p) for p in paths if p.stem == k] for k in figs}
    return paths
