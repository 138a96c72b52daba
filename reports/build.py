"""``build_report``: a run folder in, ``report.pdf`` (plus ``figures/`` and ``clouds/``) out.

The report is built from the run folder alone (``docs/contracts.md`` sections 4 and 5), so an old
run can be reported again; it never drives hardware.
"""

from __future__ import annotations

import json
import logging
import math
import platform
import shutil
import tempfile
import time
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

from reportlab.lib.units import mm
from reportlab.platypus import KeepTogether, PageBreak, Spacer, Table

import reports.budget as budgets
import reports.figures as vector
from reports.assets import Assets, build_assets
from reports.comparison import comparison_page
from reports.load import RunFolder, load_run
from reports.pdf import (
    FRAME_W,
    fmt,
    grid_table,
    image,
    paragraph,
    preformatted,
    verdict_table,
)
from reports.pdf import write_pdf as _write_pdf
from reports.publish import check_target, move_in, place
from reports.render3d import RenderOutcome, render_meshes

log = logging.getLogger(__name__)

TITLE = "OCFN Inspect acceptance report"


def _span_text(residual_um) -> str:
    """The 0.1–99.9 % span of a deviation map: its peak to valley without the rarest outliers."""
    import numpy as np

    values = residual_um[np.isfinite(residual_um)]
    low, high = np.percentile(values, [0.1, 99.9])
    return f"0.1–99.9 % span {float(high - low):.4g} µm"


def resolve_operator(run: RunFolder, operator: str | None) -> str:
    """The operator: ``--operator``, else the manifest's, else the recipe's, else 'not recorded'."""
    for candidate in (operator, run.info.operator, run.recipe.get("operator"),
                      (run.recipe.get("run") or {}).get("operator")
                      if isinstance(run.recipe.get("run"), dict) else None):
        if isinstance(candidate, str) and candidate.strip():
            return candidate.strip()
    return "not recorded"


def _limit_text(criterion: dict) -> str:
    limit, comparison = criterion.get("limit"), criterion.get("comparison") or ""
    unit = criterion.get("unit") or ""
    unit = "" if unit == "1" else f" {unit}"
    if isinstance(limit, list | tuple) and len(limit) == 2:
        return f"{fmt(limit[0])} to {fmt(limit[1])}{unit}"
    return f"{comparison} {fmt(limit)}{unit}".strip()


def _measured_text(criterion: dict) -> str:
    unit = criterion.get("unit") or ""
    unit = "" if unit == "1" else f" {unit}"
    u = criterion.get("uncertainty")
    if criterion.get("measured") is None:
        return str(criterion.get("note") or "not measured")
    if criterion.get("text"):  # rounded by the analysis: U to 2 significant digits
        return budgets.pdf_text(criterion["text"])
    text = fmt(criterion.get("measured"))
    return f"{text} ± {fmt(u)}{unit}" if u is not None else f"{text}{unit}"


def _first_page(run: RunFolder, operator: str, outcome: RenderOutcome) -> list:
    m, recipe, calib = run.info, run.info.recipe, run.info.calibration
    story: list = [paragraph(TITLE, "title"),
                   paragraph(f"{recipe.name or run.run_id} · {run.kind}", "body"),
                   Spacer(1, 3 * mm), verdict_table(run.verdict), Spacer(1, 4 * mm),
                   paragraph("Acceptance criteria", "h2")]
    rows: list[list[Any]] = [["criterion", "description", "measured ± U", "limit",
                              "margin", "status"]]
    for c in run.judged.criteria:
        rows.append([c.get("name"), c.get("description") or "", _measured_text(c),
                     _limit_text(c), fmt(c.get("margin"), 3), c.get("status")])
    widths = [28 * mm, 44 * mm, 42 * mm, 28 * mm, 18 * mm, 18 * mm]
    story.append(grid_table(rows, widths=widths, status_column=5))
    story += budgets.criteria_section(run.analysis)
    stage = m.stage or {}
    created = calib.created_utc or ((run.calibration or {}).get("metadata") or {}).get(
        "created_utc")
    info = [
        ["run id", run.run_id],
        ["recipe", f"{recipe.name or '-'} (kind {recipe.kind or run.kind}, {recipe.file}, "
                   f"sha256 {recipe.sha256 or '-'})"],
        ["operator", operator],
        ["started / ended (UTC)", f"{m.started_utc or '-'} / {m.ended_utc or '-'}"],
        ["run status", m.status + (f" ({m.error})" if m.error else "")],
        ["steps completed", str(len(run.steps))],
        ["camera", ", ".join(f"{k} {v}" for k, v in m.camera.items()) or "-"],
        ["stage", f"{stage.get('model', '-')}, serial {stage.get('serial', '-')}, firmware "
                  f"{stage.get('firmware', '-')}, actuator {stage.get('actuator', '-')}, "
                  f"url {stage.get('url', '-')}" if stage else "none (no stage in this run)"],
        ["calibration", f"{calib.file}, sha256 {calib.sha256 or '-'}, created {created or '-'}"],
        ["software version", f"OCFN Inspect {m.software_version or '-'} (run); report "
                             f"built with {_version()}"],
        ["3D views", f"Open3D ray caster (CPU), {len(outcome.rendered)} views" if outcome.ok
                     else f"unavailable: {outcome.reason}; 2D maps shown instead"],
    ]
    story += [paragraph("Run and rig", "h2"),
              grid_table(info, widths=[36 * mm, FRAME_W - 36 * mm], header=False)]
    for note in run.warnings:
        story.append(paragraph(f"Note: {note}", "note"))
    return story


def _version() -> str:
    try:
        return f"OCFN Inspect {metadata.version('ocfn-inspect')}"
    except metadata.PackageNotFoundError:
        return "OCFN Inspect (version unknown)"


def _slope_text(fit: dict) -> str:
    if fit.get("slope_text"):
        return budgets.pdf_text(fit["slope_text"])
    return f"{fmt(fit.get('slope'))} ± {fmt(fit.get('slope_u'))}"


def _sweep(run: RunFolder, figure_dir: Path) -> list:
    response = run.judged.step_response
    if not response:
        return []
    steps, fit = response["steps"], response.get("fit") or {}
    story: list = [PageBreak(), paragraph("Step response", "h1"), paragraph(
        f"Measured against commanded displacement of {len(steps)} positions. Test: "
        f"{response.get('test', '-')}. Fit: slope {_slope_text(fit)} (k = 2), offset "
        f"{fmt(fit.get('offset_um'))} µm, R² "
        f"{fmt(fit.get('r2'))}, residual RMS {fmt(fit.get('residual_rms_um'))} µm, largest "
        f"deviation {fmt(fit.get('max_deviation_um'))} µm. All steps resolved: "
        f"{fmt(response.get('all_resolved'))}; smallest resolved step "
        f"{fmt(response.get('smallest_resolved_step_um'))} µm; repeatability "
        f"{fmt(response.get('repeatability_um'))} µm.")]
    for name, drawing in (("step_response", vector.step_response_drawing(steps, fit)),
                          ("step_residuals", vector.residuals_drawing(steps, fit))):
        vector.save_drawing(drawing, figure_dir / name)
        story += [Spacer(1, 2 * mm), drawing]
    positions = {s.index: s for s in run.steps}
    rows: list[list[Any]] = [["step", "commanded (µm)", "stage (mm)", "measured ± U",
                              "std (µm)", "U (µm)", "depth (mm)", "p", "resolved"]]
    for s in steps:
        resolved = s.get("resolved")
        entry = positions.get(s.get("index"))
        rows.append([s.get("index"), fmt(s.get("commanded_um")),
                     fmt(entry.measured_mm if entry else None),
                     budgets.pdf_text(s["text"]) if s.get("budget") else fmt(s.get("measured_um")),
                     fmt(s.get("std_um"), 3), fmt(s.get("u_um"), 3), fmt(s.get("depth_mm"), 8),
                     fmt(s.get("p_value"), 3),
                     "reference" if resolved is None else
                     ("resolved" if resolved else "not resolved")])
    story += [paragraph("Positions", "h2"),
              grid_table(rows, status_column=8, font_size=7,
                         widths=[12 * mm, 22 * mm, 20 * mm, 22 * mm, 17 * mm, 17 * mm, 24 * mm,
                                 17 * mm, 25 * mm])]
    return story


def _whole(value: Any) -> str:
    """A µm value to the micrometre (``1240``, not ``1.24e+03``); '-' for none."""
    if value is None or not math.isfinite(float(value)):
        return "-"
    return f"{float(value):.0f}"


def _cards(run: RunFolder, assets: Assets, figure_dir: Path) -> list:
    cards = run.judged.cards
    if not cards:
        return []
    rows: list[list[Any]] = [["card", "nominal (mm)", "measured ± U", "k", "error ± U",
                              "error (%) ± U", "tolerance (%)", "flatness (µm)",
                              "noise σ (µm)", "status"]]
    for c in cards:
        k = (c.get("budget") or {}).get("k")
        rows.append([c.get("label"), fmt(c.get("nominal_mm")),
                     budgets.pdf_text(c.get("text") or fmt(c.get("measured_mm"))),
                     "-" if k is None else f"{k:.3g}",
                     budgets.pdf_text(c.get("error_text") or fmt(c.get("error_mm"), 4)),
                     budgets.pdf_text(c.get("error_pct_text") or fmt(c.get("error_pct"), 4)),
                     fmt(c.get("tolerance_pct")), _whole(c.get("flatness_um")),
                     _whole(c.get("noise_um")), c.get("status")])
    story: list = [PageBreak(), paragraph("Card depths", "h1"),
                   grid_table(rows, status_column=9, font_size=7)]
    for c in cards:
        if c.get("note"):
            story.append(paragraph(f"Card {c.get('label')}: {c['note']}.", "note"))
    if any(c.get("error_pct") is not None for c in cards):
        drawing = vector.card_error_drawing(cards)
        vector.save_drawing(drawing, figure_dir / "card_errors")
        story += [Spacer(1, 3 * mm), drawing]
    if assets.cards_png is not None:
        story += [paragraph("Cards on the rectified left view (masks outlined, green = PASS, "
                            "red = FAIL)", "h2"),
                  image(assets.cards_png, width=FRAME_W * 0.8, max_height=105 * mm)]
    return story


def _deviation(assets: Assets, outcome: RenderOutcome) -> list:
    if not assets.planes:
        return []
    story: list = [PageBreak(), paragraph("Deviation maps", "h1"), paragraph(
        "Each region is refitted with a plane (Huber-weighted least squares on the points "
        "back-projected with the rectified left camera); colours show the signed distance of every "
        "measured pixel to it, outliers included: green inside "
        "the tolerance band, warm above (towards the camera), cool below, grey unmeasured. The "
        f"scale, ±{fmt(assets.scale_um)} µm, is the same for every map of this report. Left: "
        "a 3D view of the region as a relief, ray cast with Open3D (height = deviation, "
        "exaggerated); "
        "right: the 2D map in pixels of the rectified left view.")]
    if not outcome.ok:
        story.append(paragraph(f"3D views unavailable ({outcome.reason}); the 2D maps are "
                               "shown alone where a view is missing.", "note"))
    # one colour bar per page when every plane has the same tolerance, else one per map
    shared = len({p.deviation.tolerance_um for p in assets.planes}) == 1
    bar = vector.deviation_colorbar(scale_um=assets.scale_um,
                                    tolerance_um=assets.planes[0].deviation.tolerance_um)
    if shared:
        story.append(bar)
    half = (FRAME_W - 6 * mm) / 2
    for number, plane in enumerate(assets.planes):
        dev, entry = plane.deviation, plane.entry
        if number and number % 2 == 0:
            story += [PageBreak(), paragraph("Deviation maps (continued)", "h1")]
            story += [bar] if shared else []
        heading = paragraph(f"Step {dev.step}, region {dev.region}: flatness (peak to valley) "
                            f"{fmt(entry.get('ptv_um'), 4)} µm", "h2")
        flat = image(plane.map_png, width=half, max_height=70 * mm)
        if plane.view_png.is_file():
            cells = [[image(plane.view_png, width=half, max_height=70 * mm), flat]]
        else:
            cells = [[paragraph("3D view unavailable: see the note above", "caption"), flat]]
        table = Table(cells, colWidths=[half + 3 * mm, half + 3 * mm])
        if dev.tolerance_um:
            tolerance = f"tolerance ±{fmt(dev.tolerance_um)} µm"
            inside = f", {plane.within_pct:.1f} % inside the tolerance"
        else:
            tolerance, inside = "no tolerance set (no green band)", ""
        caption = paragraph(
            f"analysis: depth {fmt(entry.get('depth_mm'), 8)} mm, RMS {fmt(entry.get('rms_um'), 4)}"
            f" µm, peak to valley {fmt(entry.get('ptv_um'), 4)} µm, {tolerance}. Report refit, "
            f"every pixel, outliers included: RMS {dev.rms_um:.3g} µm, peak to valley "
            f"{dev.ptv_um:.4g} µm over {dev.n_px} px ({_span_text(dev.residual_um)}){inside}; "
            f"relief exaggerated ×{plane.exaggeration:.3g}.", "small")
        own_bar = [] if shared else [vector.deviation_colorbar(scale_um=assets.scale_um,
                                                               tolerance_um=dev.tolerance_um)]
        story.append(KeepTogether([heading, table, *own_bar, caption, Spacer(1, 3 * mm)]))
    return story


def _appendix(run: RunFolder, assets: Assets, outcome: RenderOutcome) -> list:
    statement = run.judged.uncertainty_statement or "No uncertainty statement recorded."
    manifest = {k: v for k, v in run.manifest.items() if k != "steps"}
    environment = (f"Python {platform.python_version()}; " + ", ".join(
        f"{name} {_dist(name)}" for name in ("numpy", "open3d", "reportlab", "opencv-contrib-"
                                             "python-headless")))
    story: list = [PageBreak(), paragraph("Uncertainty", "h1"), paragraph(statement),
                   *budgets.appendix(run.analysis),
                   paragraph("Appendix A: recipe", "h1"),
                   preformatted(run.recipe_text or "(recipe.toml missing)"),
                   paragraph("Appendix B: configuration", "h1"),
                   paragraph("Run manifest (without the step journal)", "h2"),
                   preformatted(_compact_json(manifest))]
    if run.calibration is not None:
        story += [paragraph("Calibration", "h2"),
                  preformatted(_compact_json(run.calibration))]
    story += [paragraph("Report environment", "h2"), paragraph(environment, "small"),
              paragraph(f"Files written: {len(assets.clouds)} step point clouds and "
                        f"{len(assets.planes)} deviation clouds in clouds/, figures in figures/. "
                        f"3D rendering: {'ok' if outcome.ok else outcome.reason}.", "small")]
    return story


def _compact_json(data: Any, indent: int = 0) -> str:
    """JSON with one key per line but lists (matrices, ROIs) kept on one line each."""
    pad = "  " * indent
    if isinstance(data, dict) and data:
        items = [f'{pad}  {json.dumps(str(k))}: {_compact_json(v, indent + 1).lstrip()}'
                 for k, v in data.items()]
        return pad + "{\n" + ",\n".join(items) + "\n" + pad + "}"
    return pad + json.dumps(data, default=str)


def _dist(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "-"


def build_report(run_dir: str | Path, *, operator: str | None = None,
                 out: str | Path | None = None) -> Path:
    """Build the acceptance report of a run folder.

    Parameters
    ----------
    run_dir : path
        A finished or interrupted run folder (``docs/contracts.md`` section 4).
    operator : str, optional
        Overrides the operator named in the manifest or the recipe.
    out : path, optional
        Where to write the PDF; default ``RUN_DIR/report.pdf``.

    Returns
    -------
    Path of the PDF. ``figures/*.png`` and ``clouds/*.ply`` are written into the run folder.

    Raises
    ------
    ReportError
        The run folder is missing, broken or breaks the contract.
    """
    start = time.perf_counter()
    run = load_run(run_dir)
    target = Path(out) if out is not None else run.path / "report.pdf"
    check_target(target, run.path)
    log.info("building the report of %s into %s", run.path, target)
    # everything is built into a hidden staging folder inside the run folder and moved in only
    # once the PDF exists: a failure leaves the run folder exactly as it was
    staging = Path(tempfile.mkdtemp(prefix=".report-", dir=run.path))
    try:
        with tempfile.TemporaryDirectory(prefix="ocfn-report-") as scratch:
            assets = build_assets(run, Path(scratch), dest=staging)
            outcome = render_meshes(assets.jobs)
        log.info("3D views: %d of %d rendered in %.1f s%s", len(outcome.rendered),
                 len(assets.jobs), outcome.seconds,
                 "" if outcome.ok else f" ({outcome.reason})")
        run.warnings.extend(assets.warnings)
        who = resolve_operator(run, operator)
        built = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        story = _first_page(run, who, outcome)
        story.append(paragraph(f"Report built {built}.", "small"))
        story += _sweep(run, staging / "figures")
        story += _cards(run, assets, staging / "figures")
        story += _deviation(assets, outcome)
        story += comparison_page(assets, outcome, run.judged.truth_comparison)
        story += _appendix(run, assets, outcome)
        pdf = _write_pdf(staging / "report.pdf", story, run_id=run.run_id, title=TITLE)
        stale = [plane.view_png.name for plane in assets.planes if not plane.view_png.is_file()]
        move_in(staging, run.path, stale=stale)
        place(pdf, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    log.info("report written: %s (%.1f s)", target, time.perf_counter() - start)
    return target


__all__ = ["build_report", "resolve_operator"]
