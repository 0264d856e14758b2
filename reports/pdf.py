"""The report as an A4 PDF: reportlab lays out the sections, pypdf merges the figures in.

Text, tables whose cells wrap (columns sized to their content) and
headings kept with what follows them flow onto A4 pages; each figure is
matplotlib's own vector PDF, merged by pypdf into the box reserved for it
in the flow, its caption below the box. The sections are those of
`reports.sections.build_sections`, the same blocks `reports.compose.render_html`
draws.
"""

from __future__ import annotations

__all__ = ["render_pdf"]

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
