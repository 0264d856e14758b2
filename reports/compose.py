"""The report's documents: figures (PNG, SVG, PDF), one self-contained HTML, one PDF.

The content is laid out once, as a list of sections made of blocks
(paragraphs, tables, preformatted text, figures: `reports.sections`, one
function per section); `render_html` (here) and `render_pdf`
(`reports.pdf`) draw the same blocks, so the two documents say the same
things. The figures and their captions are `reports.report_figures`. The
HTML embeds its figures as data URIs and carries its style inline: it opens
offline and fetches nothing.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import matplotlib.pyplot as plt

from stability import atomic_write_text, written_beside

from .figures import COLORS, save_figure
from .pdf import render_pdf
from .report_figures import FigureSources, report_figures
from .sections import build_sections

__all__ = ["write_documents", "render_html"]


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


# -- all of it ------------------------------------------------------------------------


def write_documents(out, content, *, theory, curve, sim_runs, exp_sets, calibration) -> list:
    """Draw the figures (PNG, SVG and PDF under ``out/figures``, each from one drawing), write
    report.html (the PNGs embedded) and report.pdf (the PDFs merged in).

    Returns
    -------
    list of Path
        The figure files.
    """
    out = Path(out)
    figs = report_figures(FigureSources(content, theory, curve, sim_runs, exp_sets, calibration))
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
