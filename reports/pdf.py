"""Page layout of the acceptance report (reportlab platypus): styles, tables, header and footer.

Every page carries a header with the run id and a footer "page N of M"; the total is known only
after layout, so :class:`NumberedCanvas` keeps each page's state and draws the footers at the end.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from reportlab import rl_config
from reportlab.lib import colors
from reportlab.lib.enums import TA_CENTER
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.pdfgen import canvas
from reportlab.platypus import Image, Paragraph, SimpleDocTemplate, Table, TableStyle, XPreformatted

from ocfn.io import write_atomic
from reports.fonts import draw_string, markup

PAGE_W, PAGE_H = A4
MARGIN = 16 * mm
FRAME_W = PAGE_W - 2 * MARGIN
PASS_GREEN = colors.Color(0.13, 0.55, 0.25)
FAIL_RED = colors.Color(0.78, 0.12, 0.12)
AMBER = colors.Color(0.85, 0.55, 0.05)
VERDICT_COLORS = {"PASS": PASS_GREEN, "FAIL": FAIL_RED, "INCOMPLETE": AMBER,
                  "NOT CONCLUSIVE": AMBER}

_base = getSampleStyleSheet()
STYLES = {
    "title": ParagraphStyle("title", parent=_base["Title"], fontSize=17, spaceAfter=4),
    "h1": ParagraphStyle("h1", parent=_base["Heading1"], fontSize=14, spaceBefore=6,
                         spaceAfter=5),
    "h2": ParagraphStyle("h2", parent=_base["Heading2"], fontSize=11.5, spaceBefore=6,
                         spaceAfter=3),
    "body": ParagraphStyle("body", parent=_base["BodyText"], fontSize=9, leading=11.5),
    "small": ParagraphStyle("small", parent=_base["BodyText"], fontSize=7.5, leading=9.5),
    "note": ParagraphStyle("note", parent=_base["BodyText"], fontSize=8.5, leading=11,
                           textColor=colors.Color(0.55, 0.25, 0.0)),
    "caption": ParagraphStyle("caption", parent=_base["BodyText"], fontSize=7.5, leading=9,
                              alignment=TA_CENTER),
    "code": ParagraphStyle("code", parent=_base["Code"], fontSize=7, leading=8.4),
}


def fmt(value: Any, digits: int = 6) -> str:
    """A number as the report prints it: ``digits`` significant figures, '-' for none."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-"
        return f"{value:.{digits}g}"
    return str(value)


def verdict_table(verdict: str) -> Table:
    """The verdict in large type on a coloured band."""
    color = VERDICT_COLORS.get(verdict, AMBER)
    style = ParagraphStyle("verdict", fontName="Helvetica-Bold", fontSize=34, leading=40,
                           alignment=TA_CENTER, textColor=colors.white)
    table = Table([[Paragraph(verdict, style)]], colWidths=[FRAME_W])
    table.setStyle(TableStyle([("BACKGROUND", (0, 0), (-1, -1), color),
                               ("TOPPADDING", (0, 0), (-1, -1), 8),
                               ("BOTTOMPADDING", (0, 0), (-1, -1), 12)]))
    return table


def grid_table(rows: list[list[Any]], *, widths: list[float] | None = None,
               status_column: int | None = None, header: bool = True,
               font_size: float = 8.0) -> Table:
    """A ruled table; the cells of ``status_column`` are coloured PASS green / FAIL red."""
    cell_style = ParagraphStyle("cell", fontName="Helvetica", fontSize=font_size,
                                leading=font_size + 2)
    head_style = ParagraphStyle("head", parent=cell_style, fontName="Helvetica-Bold")
    if status_column is not None:
        widths = _fit_status_column(rows, widths, status_column, font_size)
    body = []
    for r, row in enumerate(rows):
        style = head_style if header and r == 0 else cell_style
        body.append([c if hasattr(c, "wrap") else Paragraph(markup(str(c)), style)
                     for c in row])
    table = Table(body, colWidths=widths, repeatRows=1 if header else 0)
    commands = [("GRID", (0, 0), (-1, -1), 0.4, colors.Color(0.6, 0.6, 0.6)),
                ("VALIGN", (0, 0), (-1, -1), "MIDDLE"),
                ("TOPPADDING", (0, 0), (-1, -1), 1.5), ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5)]
    if header:
        commands.append(("BACKGROUND", (0, 0), (-1, 0), colors.Color(0.90, 0.92, 0.95)))
    if status_column is not None:
        for r, row in enumerate(rows[1:] if header else rows, start=1 if header else 0):
            value = str(row[status_column])
            if value in ("PASS", "resolved"):
                commands.append(("BACKGROUND", (status_column, r), (status_column, r),
                                 colors.Color(0.82, 0.94, 0.84)))
            elif value in ("FAIL", "not resolved"):
                commands.append(("BACKGROUND", (status_column, r), (status_column, r),
                                 colors.Color(0.98, 0.82, 0.82)))
            elif value in ("NOT CONCLUSIVE", "NOT MEASURABLE"):
                commands.append(("BACKGROUND", (status_column, r), (status_column, r),
                                 colors.Color(0.99, 0.90, 0.70)))
    table.setStyle(TableStyle(commands))
    return table


#: a cell's default left plus right padding in reportlab tables, pt
_CELL_PADDING = 12.0


def _fit_status_column(rows: list[list[Any]], widths: list[float] | None, column: int,
                       font_size: float) -> list[float] | None:
    """Widths that give the status column room for its longest word ("CONCLUSIVE" never splits).

    Only explicit widths are changed, and only where the column lacks the room: the width comes
    from the widest other column. Automatic widths (None) already give a long word its room.
    """
    from reportlab.pdfbase.pdfmetrics import stringWidth

    words = [word for row in rows[1:] for word in str(row[column]).split()]
    need = max((stringWidth(w, "Helvetica", font_size) for w in words), default=0.0)
    need += _CELL_PADDING + 1.0
    n = len(rows[0])
    if widths is None or widths[column] >= need:
        return widths
    out = list(widths)
    widest = max((i for i in range(n) if i != column), key=lambda i: out[i])
    out[widest] -= need - out[column]
    out[column] = need
    return out


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def paragraph(text: str, style: str = "body") -> Paragraph:
    """A paragraph of plain text (escaped; any script, see :mod:`reports.fonts`)."""
    return Paragraph(markup(text), STYLES[style])


def preformatted(text: str, style: str = "code") -> XPreformatted:
    """Text kept line by line (a recipe, JSON), with fallback fonts for any script."""
    return XPreformatted(markup(text), STYLES[style])


def image(path: Path, *, width: float, max_height: float | None = None) -> Image:
    """An image flowable ``width`` points wide, keeping its aspect ratio."""
    from PIL import Image as PILImage

    with PILImage.open(path) as handle:
        w, h = handle.size
    height = width * h / w
    if max_height is not None and height > max_height:
        width, height = max_height * w / h, max_height
    return Image(str(path), width=width, height=height)


class NumberedCanvas(canvas.Canvas):
    """A canvas that draws the header (run id) and the footer (page N of M) on every page."""

    run_id = ""
    title = ""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._pages: list[dict] = []

    def showPage(self) -> None:  # noqa: N802 (reportlab's name)
        self._pages.append(dict(self.__dict__))
        self._startPage()

    def save(self) -> None:
        total = len(self._pages)
        for state in self._pages:
            self.__dict__.update(state)
            self._decorate(total)
            super().showPage()
        super().save()

    def _decorate(self, total: int) -> None:
        self.saveState()
        self.setFont("Helvetica", 7.5)
        self.setFillColor(colors.Color(0.35, 0.35, 0.35))
        draw_string(self, MARGIN, PAGE_H - 10 * mm, f"run {self.run_id}", font="Helvetica",
                    size=7.5)
        self.drawRightString(PAGE_W - MARGIN, PAGE_H - 10 * mm, self.title)
        self.setStrokeColor(colors.Color(0.7, 0.7, 0.7))
        self.setLineWidth(0.4)
        self.line(MARGIN, PAGE_H - 11.5 * mm, PAGE_W - MARGIN, PAGE_H - 11.5 * mm)
        self.drawCentredString(PAGE_W / 2, 8 * mm, f"page {self._pageNumber} of {total}")
        self.restoreState()


def write_pdf(path: Path, story: list, *, run_id: str, title: str) -> Path:
    """Lay out ``story`` into a PDF at ``path``, atomically (temporary file, then rename)."""
    canvas_class = type("ReportCanvas", (NumberedCanvas,), {"run_id": run_id, "title": title})

    def build(tmp: Path) -> None:
        document = SimpleDocTemplate(
            str(tmp), pagesize=A4, leftMargin=MARGIN, rightMargin=MARGIN,
            topMargin=MARGIN + 2 * mm, bottomMargin=MARGIN, title=f"{title}: {run_id}",
            author="OCFN Inspect", subject="acceptance report",
        )
        # binary (zlib only) streams instead of reportlab's default ASCII85 text encoding, which
        # without its optional C accelerator is pure Python: ~0.3 s per embedded 720 x 540 image
        previous = rl_config.useA85
        rl_config.useA85 = 0
        try:
            document.build(story, canvasmaker=canvas_class)
        finally:
            rl_config.useA85 = previous

    return write_atomic(path, build)


__all__ = ["FRAME_W", "STYLES", "fmt", "grid_table", "image", "paragraph", "preformatted",
           "verdict_table", "write_pdf"]
