"""Vector plots for the report (reportlab graphics): step response, residuals, card errors and
the colour bars. Every axis carries its unit.

:func:`save_drawing` also writes each plot to ``figures/``: as PNG where ``pypdfium2`` can
rasterise it (reportlab 4 has no bitmap backend of its own without cairo), else as SVG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from reportlab.graphics.shapes import Drawing, Line, PolyLine, Rect, String
from reportlab.lib import colors

from ocfn.io import write_atomic
from reports.colors import deviation_rgb

FONT = "Helvetica"
INK = colors.Color(0.15, 0.15, 0.15)
GRID = colors.Color(0.86, 0.86, 0.86)
BLUE = colors.Color(0.12, 0.35, 0.70)
ORANGE = colors.Color(0.85, 0.40, 0.05)


def nice_ticks(low: float, high: float, count: int = 5) -> list[float]:
    """Round tick values covering [low, high], about ``count`` of them."""
    if not (math.isfinite(low) and math.isfinite(high)) or high <= low:
        return [low]
    raw = (high - low) / max(count, 1)
    exponent = math.floor(math.log10(raw))
    step = min(m * 10.0**exponent for m in (1, 2, 2.5, 5, 10) if m * 10.0**exponent >= raw)
    first = math.ceil(low / step - 1e-9) * step
    ticks = []
    value = first
    while value <= high + 1e-9 * step:
        ticks.append(0.0 if abs(value) < 1e-12 * step else value)
        value += step
    return ticks


def _format(value: float, ticks: Sequence[float]) -> str:
    span = max(abs(t) for t in ticks) if ticks else abs(value)
    step = abs(ticks[1] - ticks[0]) if len(ticks) > 1 else 1.0
    decimals = max(0, -math.floor(math.log10(step))) if step > 0 else 0
    if span >= 1e5 or (0 < span < 1e-3):
        return f"{value:.2e}"
    return f"{value:.{min(decimals, 6)}f}"


def _padded(values: np.ndarray, *, include_zero: bool = False) -> tuple[float, float]:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return 0.0, 1.0
    low, high = float(finite.min()), float(finite.max())
    if include_zero:
        low, high = min(low, 0.0), max(high, 0.0)
    pad = 0.06 * (high - low) if high > low else max(abs(high) * 0.1, 1.0)
    return low - pad, high + pad


class Axes:
    """A rectangular plot area inside a Drawing, mapping data to points, with ticks and labels."""

    def __init__(self, drawing: Drawing, *, box: tuple[float, float, float, float],
                 xlim: tuple[float, float], ylim: tuple[float, float], xlabel: str,
                 ylabel: str) -> None:
        self.d = drawing
        self.x0, self.y0, self.w, self.h = box
        self.xlim, self.ylim = xlim, ylim
        xt = nice_ticks(*xlim)
        yt = nice_ticks(*ylim)
        for t in xt:
            px = self.px(t)
            drawing.add(Line(px, self.y0, px, self.y0 + self.h, strokeColor=GRID,
                             strokeWidth=0.4))
            drawing.add(Line(px, self.y0, px, self.y0 - 3, strokeColor=INK, strokeWidth=0.6))
            drawing.add(String(px, self.y0 - 12, _format(t, xt), fontName=FONT, fontSize=7,
                               textAnchor="middle", fillColor=INK))
        for t in yt:
            py = self.py(t)
            drawing.add(Line(self.x0, py, self.x0 + self.w, py, strokeColor=GRID,
                             strokeWidth=0.4))
            drawing.add(Line(self.x0, py, self.x0 - 3, py, strokeColor=INK, strokeWidth=0.6))
            drawing.add(String(self.x0 - 5, py - 2.5, _format(t, yt), fontName=FONT, fontSize=7,
                               textAnchor="end", fillColor=INK))
        drawing.add(Rect(self.x0, self.y0, self.w, self.h, strokeColor=INK, strokeWidth=0.7,
                         fillColor=None))
        drawing.add(String(self.x0 + self.w / 2, self.y0 - 25, xlabel, fontName=FONT,
                           fontSize=8, textAnchor="middle", fillColor=INK))
        label = String(0, 0, ylabel, fontName=FONT, fontSize=8, textAnchor="middle",
                       fillColor=INK)
        from reportlab.graphics.shapes import Group

        group = Group(label)
        group.translate(self.x0 - 40, self.y0 + self.h / 2)
        group.rotate(90)
        drawing.add(group)

    def px(self, x: float) -> float:
        lo, hi = self.xlim
        return self.x0 + (x - lo) / (hi - lo) * self.w

    def py(self, y: float) -> float:
        lo, hi = self.ylim
        return self.y0 + (y - lo) / (hi - lo) * self.h

    def clip_y(self, y: float) -> float:
        return min(max(y, self.ylim[0]), self.ylim[1])

    def line(self, xs, ys, *, color=BLUE, width=1.0, dash=None) -> None:
        points = []
        for x, y in zip(xs, ys, strict=True):
            points += [self.px(x), self.py(self.clip_y(y))]
        self.d.add(PolyLine(points, strokeColor=color, strokeWidth=width, strokeDashArray=dash))

    def points(self, xs, ys, *, errors=None, color=ORANGE, size=2.2) -> None:
        errors = errors if errors is not None else [None] * len(xs)
        for x, y, e in zip(xs, ys, errors, strict=True):
            if not (math.isfinite(x) and math.isfinite(y)):
                continue
            if e is not None and math.isfinite(e) and e > 0:
                top, bottom = self.py(self.clip_y(y + e)), self.py(self.clip_y(y - e))
                px = self.px(x)
                self.d.add(Line(px, bottom, px, top, strokeColor=color, strokeWidth=0.7))
                for end in (top, bottom):
                    self.d.add(Line(px - 2, end, px + 2, end, strokeColor=color,
                                    strokeWidth=0.7))
            self.d.add(Rect(self.px(x) - size / 2, self.py(y) - size / 2, size, size,
                            fillColor=color, strokeColor=color, strokeWidth=0.3))

    def legend(self, entries: list[tuple[str, colors.Color, bool]]) -> None:
        y = self.y0 + self.h - 11
        for text, color, is_line in entries:
            x = self.x0 + 8
            if is_line:
                self.d.add(Line(x, y + 3, x + 14, y + 3, strokeColor=color, strokeWidth=1.2))
            else:
                self.d.add(Rect(x + 5, y + 1, 3, 3, fillColor=color, strokeColor=color))
            self.d.add(String(x + 18, y, text, fontName=FONT, fontSize=7, fillColor=INK))
            y -= 10


def step_response_drawing(steps: list[dict], fit: dict, *, width: float = 480,
                          height: float = 230) -> Drawing:
    """Measured against commanded displacement (um) with k = 2 error bars and the fitted line."""
    x = np.array([float(s.get("commanded_um", np.nan)) for s in steps])
    y = np.array([float(s["measured_um"]) if s.get("measured_um") is not None else np.nan
                  for s in steps])
    u = [s.get("u_um") for s in steps]
    drawing = Drawing(width, height)
    xlim = _padded(x, include_zero=True)
    ylim = _padded(np.concatenate([y, x]), include_zero=True)
    axes = Axes(drawing, box=(55, 40, width - 70, height - 52), xlim=xlim, ylim=ylim,
                xlabel="commanded displacement (µm)", ylabel="measured displacement (µm)")
    axes.line(xlim, xlim, color=colors.Color(0.55, 0.55, 0.55), width=0.6, dash=[3, 2])
    slope, offset = fit.get("slope"), fit.get("offset_um", 0.0)
    entries = [("measured, error bars: expanded uncertainty U (k = 2)", ORANGE, False),
               ("ideal (slope 1)", colors.Color(0.55, 0.55, 0.55), True)]
    if slope is not None:
        axes.line(xlim, [slope * v + (offset or 0.0) for v in xlim], color=BLUE, width=1.0)
        entries.append((f"fit: slope {slope:.5f}, offset {offset or 0.0:.3f} µm", BLUE, True))
    axes.points(list(x), list(y), errors=u)
    axes.legend(entries)
    return drawing


def residuals_drawing(steps: list[dict], fit: dict, *, width: float = 480,
                      height: float = 170) -> Drawing:
    """Residuals of the step response from its fitted line (um), with the same error bars."""
    x = np.array([float(s.get("commanded_um", np.nan)) for s in steps])
    y = np.array([float(s["measured_um"]) if s.get("measured_um") is not None else np.nan
                  for s in steps])
    slope, offset = fit.get("slope", 1.0) or 1.0, fit.get("offset_um", 0.0) or 0.0
    r = y - (slope * x + offset)
    u = np.array([float(s["u_um"]) if s.get("u_um") is not None else 0.0 for s in steps])
    drawing = Drawing(width, height)
    ylim = _padded(np.concatenate([r + u, r - u]), include_zero=True)
    xlim = _padded(x, include_zero=True)
    axes = Axes(drawing, box=(55, 40, width - 70, height - 52), xlim=xlim, ylim=ylim,
                xlabel="commanded displacement (µm)", ylabel="residual (µm)")
    axes.line(xlim, [0.0, 0.0], color=BLUE, width=0.8)
    axes.points(list(x), list(r), errors=list(u))
    return drawing


def card_error_drawing(cards: list[dict], *, width: float = 480, height: float = 170) -> Drawing:
    """Depth error (%) of each card against its nominal depth (mm), with the tolerance band.

    Cards without a measured error (not found) are left out; ``cards`` must hold at least one.
    """
    cards = [c for c in cards if c.get("error_pct") is not None and c.get("nominal_mm")]
    if not cards:
        raise ValueError("no card has a measured depth error")
    nominal = np.array([float(c["nominal_mm"]) for c in cards])
    error = np.array([float(c["error_pct"]) for c in cards])
    u = [100.0 * float(c["u_mm"]) / float(c["nominal_mm"]) if c.get("u_mm") is not None
         else None for c in cards]
    tol = max([float(c.get("tolerance_pct") or 0.0) for c in cards] or [0.0])
    drawing = Drawing(width, height)
    xlim = _padded(nominal)
    ylim = _padded(np.concatenate([error, [tol * 1.1, -tol * 1.1]]), include_zero=True)
    axes = Axes(drawing, box=(55, 40, width - 70, height - 52), xlim=xlim, ylim=ylim,
                xlabel="nominal depth (mm)", ylabel="depth error (%)")
    band = colors.Color(0.75, 0.90, 0.75)
    drawing.insert(0, Rect(axes.px(xlim[0]), axes.py(-tol), axes.w, axes.py(tol) - axes.py(-tol),
                           fillColor=band, strokeColor=None))
    axes.line(xlim, [0.0, 0.0], color=colors.Color(0.5, 0.5, 0.5), width=0.5)
    axes.points(list(nominal), list(error), errors=u, size=3)
    for n, e, c in zip(nominal, error, cards, strict=True):
        drawing.add(String(axes.px(n) + 4, axes.py(e) + 3, str(c.get("label", "")),
                           fontName=FONT, fontSize=7, fillColor=INK))
    axes.legend([(f"tolerance band ±{tol:g} %", band, True)])
    return drawing


def _colour_strip(drawing: Drawing, rgb: np.ndarray, x0: float, y0: float, bar_w: float,
                  bar_h: float) -> None:
    """Draw ``rgb`` (N x 3, 0-255) as N cells side by side in the box, outlined."""
    cell = bar_w / len(rgb)
    for i in range(len(rgb)):
        r, g, b = (float(c) / 255 for c in rgb[i])
        drawing.add(Rect(x0 + i * cell, y0, cell + 0.3, bar_h, strokeColor=None,
                         fillColor=colors.Color(r, g, b)))
    drawing.add(Rect(x0, y0, bar_w, bar_h, strokeColor=INK, strokeWidth=0.5, fillColor=None))


def deviation_colorbar(*, scale_um: float, tolerance_um: float | None, width: float = 460,
                       height: float = 44) -> Drawing:
    """Horizontal colour bar of the deviation scale (um) with the tolerance band marked."""
    drawing = Drawing(width, height)
    x0, bar_w, y0, bar_h = 40.0, width - 120.0, 20.0, 10.0
    n = 200
    values = np.linspace(-scale_um, scale_um, n)
    rgb = deviation_rgb(values, tolerance_um=tolerance_um, scale_um=scale_um)
    _colour_strip(drawing, rgb, x0, y0, bar_w, bar_h)
    ticks = nice_ticks(-scale_um, scale_um, 8)
    for t in ticks:
        px = x0 + (t + scale_um) / (2 * scale_um) * bar_w
        drawing.add(Line(px, y0, px, y0 - 3, strokeColor=INK, strokeWidth=0.5))
        drawing.add(String(px, y0 - 11, _format(t, ticks), fontName=FONT, fontSize=6.5,
                           textAnchor="middle", fillColor=INK))
    drawing.add(String(x0 + bar_w / 2, 2, "signed deviation from the fitted plane (µm), "
                       "+ = above (towards the camera)", fontName=FONT, fontSize=7,
                       textAnchor="middle", fillColor=INK))
    if tolerance_um:
        for sign in (-1, 1):
            px = x0 + (sign * tolerance_um + scale_um) / (2 * scale_um) * bar_w
            drawing.add(Line(px, y0 - 1, px, y0 + bar_h + 5, strokeColor=INK, strokeWidth=0.9))
        left = x0 + (scale_um - tolerance_um) / (2 * scale_um) * bar_w
        right = x0 + (scale_um + tolerance_um) / (2 * scale_um) * bar_w
        drawing.add(Line(left, y0 + bar_h + 5, right, y0 + bar_h + 5, strokeColor=INK,
                         strokeWidth=0.9))
        drawing.add(String((left + right) / 2, y0 + bar_h + 8,
                           f"tolerance ±{tolerance_um:g} µm", fontName=FONT, fontSize=6.5,
                           textAnchor="middle", fillColor=INK))
    gx = x0 + bar_w + 14
    drawing.add(Rect(gx, y0, 10, bar_h, fillColor=colors.Color(150 / 255, 150 / 255, 150 / 255),
                     strokeColor=INK, strokeWidth=0.5))
    drawing.add(String(gx + 13, y0 + 2, "unmeasured", fontName=FONT, fontSize=6.5,
                       fillColor=INK))
    return drawing


def depth_colorbar(*, low_mm: float, high_mm: float, width: float = 460,
                   height: float = 34) -> Drawing:
    """Horizontal colour bar of the depth maps (mm, turbo: near = red, far = blue)."""
    from reports.colors import depth_rgb

    drawing = Drawing(width, height)
    x0, bar_w, y0, bar_h = 40.0, width - 80.0, 18.0, 9.0
    n = 160
    values = np.linspace(low_mm, high_mm, n)[None, :]
    rgb = depth_rgb(values, low_mm=low_mm, high_mm=high_mm)[0]
    _colour_strip(drawing, rgb, x0, y0, bar_w, bar_h)
    ticks = nice_ticks(low_mm, high_mm, 6)
    for t in ticks:
        px = x0 + (t - low_mm) / (high_mm - low_mm) * bar_w
        drawing.add(Line(px, y0, px, y0 - 3, strokeColor=INK, strokeWidth=0.5))
        drawing.add(String(px, y0 - 10, _format(t, ticks), fontName=FONT, fontSize=6.5,
                           textAnchor="middle", fillColor=INK))
    drawing.add(String(x0 + bar_w / 2, 0, "depth Z (mm), grey = no depth", fontName=FONT,
                       fontSize=7, textAnchor="middle", fillColor=INK))
    return drawing


def save_drawing(drawing: Drawing, stem: Path) -> Path:
    """Write a drawing to ``stem``.png (rasterised with pypdfium2) or, without it, ``stem``.svg.

    Returns the path written; the file appears atomically.
    """
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    try:
        import pypdfium2
    except ImportError:
        pypdfium2 = None
    if pypdfium2 is not None:
        from reportlab.graphics import renderPDF

        document = pypdfium2.PdfDocument(renderPDF.drawToString(drawing))
        try:
            image = document[0].render(scale=200 / 72).to_pil()
        finally:
            document.close()
        return write_atomic(stem.with_suffix(".png"), lambda tmp: image.save(tmp, format="PNG"))
    from reportlab.graphics import renderSVG

    return write_atomic(stem.with_suffix(".svg"),
                        lambda tmp: renderSVG.drawToFile(drawing, str(tmp)))


__all__ = ["Axes", "card_error_drawing", "deviation_colorbar", "depth_colorbar", "nice_ticks",
           "residuals_drawing", "save_drawing", "step_response_drawing"]
