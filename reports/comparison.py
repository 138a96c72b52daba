"""The report's depth comparison page: the view, the stereo and fused depth, the 3D surface and,
on the virtual rig, the comparison with ground truth."""

from __future__ import annotations

from typing import Any

from reportlab.lib.units import mm
from reportlab.platypus import PageBreak, Table

import reports.figures as vector
from reports.assets import Assets
from reports.pdf import FRAME_W, fmt, grid_table, image, paragraph
from reports.render3d import RenderOutcome


def comparison_page(assets: Assets, outcome: RenderOutcome, truth_comparison: Any) -> list:
    """The depth comparison page (the paper's Fig. 4): view, stereo, fused and 3D surface.

    Parameters
    ----------
    assets : the report's built images (``assets.comparison`` is None when the run has none)
    outcome : the 3D rendering's outcome (its reason is shown when the surface is missing)
    truth_comparison : ``analysis.json``'s comparison with ground truth (virtual rig), if any

    Returns
    -------
    list of reportlab flowables (empty without a comparison)
    """
    comp = assets.comparison
    if comp is None:
        return []
    panels = list(comp.panels)
    if comp.surface_png.is_file():
        panels.append(("rendered 3D surface (Open3D)", comp.surface_png))
    width = (FRAME_W - 4 * mm) / max(len(panels), 1)
    images = [[image(path, width=width - 2 * mm, max_height=70 * mm) for _, path in panels],
              [paragraph(label, "caption") for label, _ in panels]]
    text = (f"Step {comp.step}. Like the paper's Fig. 4: the view, the physics-based stereo "
            f"depth ({comp.stereo_valid_pct:.1f} % of pixels have one), the OCFN fused depth and "
            "a rendered 3D surface of the fused depth.")
    if comp.truth_error_mm is not None:
        text += f" Median |OCFN depth - ground truth| (virtual rig): {comp.truth_error_mm:.4g} mm."
    story: list = [PageBreak(), paragraph("Depth comparison", "h1"), paragraph(text),
                   Table(images, colWidths=[width] * len(panels)),
                   vector.depth_colorbar(low_mm=comp.low_mm, high_mm=comp.high_mm)]
    story += _truth_table(truth_comparison)
    if not comp.surface_png.is_file():
        story.append(paragraph(f"3D surface unavailable ({outcome.reason}).", "note"))
    return story


def _truth_table(comparison: Any) -> list:
    """The analysis's comparison with ground truth (virtual rig), when it has one."""
    if not isinstance(comparison, dict) or not comparison:
        return []
    rows: list[list[Any]] = [["depth map", "coverage (%)", "RMSE (mm)", "mean error (mm)",
                              "median |error| (mm)", "within 1 % (%)", "pixels"]]

    def percent(value: Any) -> str:
        return fmt(None if value is None else 100.0 * float(value), 4)

    entries = [(name, values) for name, values in comparison.items() if name != "by_object"]
    by_object = comparison.get("by_object")
    if isinstance(by_object, dict):
        for obj, maps in by_object.items():
            if isinstance(maps, dict):
                entries += [(f"{obj}: {name}", values) for name, values in maps.items()]
    for name, values in entries:
        if not isinstance(values, dict) or "rmse_mm" not in values:
            continue
        rows.append([name, percent(values.get("coverage")), fmt(values.get("rmse_mm"), 4),
                     fmt(values.get("mean_error_mm"), 4),
                     fmt(values.get("median_abs_error_mm"), 4),
                     percent(values.get("within_1pct")), fmt(values.get("n_px"))])
    if len(rows) == 1:
        return []
    return [paragraph("Against the ground truth (analysis.json, virtual rig)", "h2"),
            grid_table(rows)]


__all__ = ["comparison_page"]
