"""The report's raster assets, written into the run folder: deviation maps (2D PNG + 3D view),
the depth comparison of the paper's Fig. 4, the card overlay, and PLY point clouds per step.

Meshes for the 3D views are written to a scratch folder and ray cast on the CPU
(:mod:`reports.render3d`); the PNGs land in ``figures/`` and the clouds in ``clouds/``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from reports.colors import depth_range_mm, depth_rgb, deviation_rgb, deviation_scale_um
from reports.deviation import (
    DeviationMap,
    back_project,
    grid_mesh,
    plane_deviation,
    region_mask,
    relief_points,
    write_ply,
)
from reports.images import deviation_image, draw_regions, rectified_left, to_display, write_png
from reports.load import RunFolder
from reports.render3d import RenderJob

#: at most this many points per step cloud (the depth map is subsampled on a regular grid)
MAX_CLOUD_POINTS = 250_000
#: at most this many deviation maps get a 3D view (the others show their 2D map)
MAX_3D_VIEWS = 24


@dataclass
class PlaneFigure:
    """One deviation map on the page: the numbers and the images (3D view may be missing)."""

    entry: dict
    deviation: DeviationMap
    map_png: Path
    view_png: Path
    cloud_ply: Path
    exaggeration: float
    within_pct: float


@dataclass
class ComparisonFigure:
    """The depth comparison of one step: view, stereo, OCFN, 3D surface (and truth numbers)."""

    step: int
    panels: list[tuple[str, Path]]
    surface_png: Path
    low_mm: float
    high_mm: float
    truth_error_mm: float | None = None
    stereo_valid_pct: float = 0.0


@dataclass
class Assets:
    planes: list[PlaneFigure] = field(default_factory=list)
    scale_um: float = 1.0
    comparison: ComparisonFigure | None = None
    cards_png: Path | None = None
    clouds: list[Path] = field(default_factory=list)
    jobs: list[RenderJob] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _depth_cached(run: RunFolder, cache: dict, step: int) -> np.ndarray:
    if step not in cache:
        cache[step] = run.read_depth(step)
    return cache[step]


def _measured_depth(run: RunFolder, cache: dict, stereo: dict, step: int) -> np.ndarray:
    """The measured pixels of the map the step's planes were fitted on: its stereo depth for
    ``measure_on = "stereo"``; for ``"fused"`` the fused depth where the stereo answered. A
    fused map's filled pixels would draw as a flatness nothing measured, and the analysis
    leaves them out of a plane's RMS and peak to valley too
    (``inspection.analysis.sensitivity.measured_only``)."""
    if step not in stereo:
        stereo[step] = run.read_depth(step, which="stereo_depth")
    if run.step(step).measure_on == "stereo":
        return stereo[step]
    return np.where(np.isfinite(stereo[step]), _depth_cached(run, cache, step), np.nan)


def deviation_maps(run: RunFolder, cache: dict) -> tuple[list[tuple[dict, DeviationMap]],
                                                          list[str]]:
    """Refit every plane of ``analysis.json["planes"]``; planes that cannot be fitted are named
    in the returned warnings instead of stopping the report."""
    out, warnings = [], []
    stereo: dict[int, np.ndarray] = {}
    for entry in run.judged.planes:
        step, name = int(entry["step"]), str(entry["region"])
        if entry.get("depth_mm") is None:  # found but not measured: nothing to refit
            warnings.append(f"plane {name!r} of step {step}: {entry.get('depth_text')}")
            continue
        depth = _measured_depth(run, cache, stereo, step)
        mask = run.read_mask(entry["mask"], depth.shape) if entry.get("mask") else None
        try:
            region, _ = region_mask(depth.shape, bbox_px=entry.get("bbox_px"), mask=mask)
            tol = entry.get("tolerance_um")
            deviation = plane_deviation(depth, region, P1=run.projection(step), step=step,
                                        name=name, tolerance_um=None if tol is None else
                                        float(tol))
        except ValueError as exc:
            warnings.append(f"plane {name!r} of step {step}: {exc}")
            continue
        out.append((entry, deviation))
    return out, warnings


def build_assets(run: RunFolder, scratch: Path, *, dest: Path | None = None) -> Assets:
    """Compute and write every raster asset; returns what the pages need, plus render jobs.

    The PNGs and PLYs go to ``dest/figures`` and ``dest/clouds`` (default: the run folder);
    :func:`reports.build.build_report` stages them and moves them in only once the PDF is made.
    """
    base = run.path if dest is None else Path(dest)
    figures, clouds = base / "figures", base / "clouds"
    figures.mkdir(parents=True, exist_ok=True)
    clouds.mkdir(parents=True, exist_ok=True)
    assets = Assets()
    cache: dict[int, np.ndarray] = {}
    fitted, assets.warnings = deviation_maps(run, cache)
    assets.scale_um = deviation_scale_um([d.residual_um for _, d in fitted],
                                         [d.tolerance_um for _, d in fitted])
    for number, (entry, dev) in enumerate(fitted):
        stem = f"deviation_step{dev.step:04d}_{_safe(dev.region)}"
        rgb = deviation_rgb(dev.residual_um, tolerance_um=dev.tolerance_um,
                            scale_um=assets.scale_um)
        map_png = write_png(figures / f"{stem}_2d.png", deviation_image(rgb))
        finite = np.isfinite(dev.residual_um)
        cloud = write_ply(clouds / f"step{dev.step:04d}_{_safe(dev.region)}_deviation.ply",
                          dev.points_mm[finite], rgb[finite],
                          scalars={"deviation_um": dev.residual_um[finite]})
        extent = float(max(dev.bbox_px[2:]) * dev.points_mm[..., 2][finite].mean()
                       / run.projection(dev.step)[0, 0])
        exaggeration = 0.2 * extent / (assets.scale_um / 1000.0)
        tol = dev.tolerance_um or 0.0
        within = float(np.mean(np.abs(dev.residual_um[finite]) <= tol) * 100.0)
        figure = PlaneFigure(entry, dev, map_png, figures / f"{stem}_3d.png", cloud,
                             exaggeration, within)
        figure.view_png.unlink(missing_ok=True)  # never show a view left by an earlier build
        if number < MAX_3D_VIEWS:
            vertices, colors, faces = grid_mesh(relief_points(dev, exaggeration=exaggeration),
                                                rgb, max_side=140)
            mesh = write_ply(scratch / f"{stem}.ply", vertices, colors, faces=faces)
            assets.jobs.append(RenderJob(mesh=mesh, out=figure.view_png, view=(0.0, -1.1, 1.0)))
        assets.planes.append(figure)
    first = run.steps[0].index if run.steps else None
    if first is not None:
        assets.comparison = _comparison(run, cache, first, figures, scratch, assets)
        assets.cards_png = _cards(run, cache, first, figures)
    assets.clouds = _step_clouds(run, cache, clouds)
    return assets


def _view(run: RunFolder, step: int, shape: tuple[int, int]) -> np.ndarray | None:
    frame = run.read_frame(step)
    if frame is None or run.calibration is None:
        return None
    summary = run.read_summary(step)
    try:
        R1 = np.asarray(summary.get("R1", np.eye(3)), dtype=np.float64)
        view = rectified_left(frame, run.calibration, R1=R1, P1=run.projection(step),
                              shape=shape)
    except (KeyError, ValueError, TypeError) as exc:
        run.warnings.append(f"rectified view of step {step} unavailable ({exc})")
        return None
    return to_display(view)


def _comparison(run: RunFolder, cache: dict, step: int, figures: Path, scratch: Path,
                assets: Assets) -> ComparisonFigure:
    depth = _depth_cached(run, cache, step)
    stereo = run.read_depth(step, which="stereo_depth") if run.step(step).stereo_depth else None
    truth = run.read_truth(step)
    low, high = depth_range_mm(depth, stereo)
    panels: list[tuple[str, Path]] = []
    view = _view(run, step, depth.shape)
    if view is not None:
        panels.append(("rectified left view",
                       write_png(figures / f"view_step{step:04d}.png", view)))
    if stereo is not None:
        panels.append(("stereo depth (D_abs)", write_png(
            figures / f"stereo_depth_step{step:04d}.png",
            depth_rgb(stereo, low_mm=low, high_mm=high))))
    colours = depth_rgb(depth, low_mm=low, high_mm=high)
    panels.append(("OCFN depth", write_png(figures / f"ocfn_depth_step{step:04d}.png", colours)))
    points = back_project(depth, run.projection(step)).astype(np.float64)
    finite = np.all(np.isfinite(points), axis=-1)
    # a surf-like relief: image x to the right, image up, nearer = higher, depth exaggerated
    # so that a relief of the view's depth range is as tall as a third of its width
    width_mm = float(np.ptp(points[finite][:, 0])) if finite.any() else 1.0
    relief = max(high - low, 1e-6)
    surface = np.stack([points[..., 0], -points[..., 1],
                        -(np.clip(points[..., 2], low, high) - low) * (width_mm / 3) / relief],
                       axis=-1)
    surface[~finite] = np.nan
    vertices, vcolors, faces = grid_mesh(surface.astype(np.float32), colours, max_side=220)
    mesh = write_ply(scratch / f"surface_step{step:04d}.ply", vertices, vcolors, faces=faces)
    surface_png = figures / f"surface_step{step:04d}_3d.png"
    surface_png.unlink(missing_ok=True)
    assets.jobs.append(RenderJob(mesh=mesh, out=surface_png, view=(0.35, -1.0, 1.1)))
    error = None
    if truth is not None and truth.shape == depth.shape:
        both = np.isfinite(truth) & np.isfinite(depth)
        if both.any():
            error = float(np.median(np.abs(depth[both] - truth[both])))
    valid = float(np.isfinite(stereo).mean() * 100.0) if stereo is not None else 0.0
    return ComparisonFigure(step, panels, surface_png, low, high, error, valid)


def _cards(run: RunFolder, cache: dict, step: int, figures: Path) -> Path | None:
    cards = run.judged.cards
    if not cards:
        return None
    depth = _depth_cached(run, cache, step)
    view = _view(run, step, depth.shape)
    if view is None:
        low, high = depth_range_mm(depth)
        view = to_display(np.clip(depth, low, high))
    masks = {}
    for card in cards:
        if card.get("mask"):
            masks[str(card.get("label"))] = run.read_mask(card["mask"], depth.shape)
    return write_png(figures / "cards.png", draw_regions(view, cards, masks=masks))


def _step_clouds(run: RunFolder, cache: dict, clouds: Path) -> list[Path]:
    written = []
    ranges = None
    for entry in tqdm(run.steps, desc="point clouds", unit="step", disable=None, leave=False):
        if entry.depth is None:
            continue
        depth = cache.pop(entry.index, None)
        if depth is None:
            depth = run.read_depth(entry.index)
        if ranges is None:
            ranges = depth_range_mm(depth)
        stride = max(1, int(np.ceil(np.sqrt(depth.size / MAX_CLOUD_POINTS))))
        sub = np.ascontiguousarray(depth[::stride, ::stride])
        P1 = run.projection(entry.index).copy()
        P1[:2] /= stride  # pixel u of the subsampled grid is pixel stride * u of the full one
        points = back_project(sub, P1)
        finite = np.all(np.isfinite(points), axis=-1)
        colors = depth_rgb(sub, low_mm=ranges[0], high_mm=ranges[1])
        written.append(write_ply(clouds / f"step{entry.index:04d}.ply", points[finite],
                                 colors[finite]))
    return written


__all__ = ["Assets", "ComparisonFigure", "PlaneFigure", "build_assets", "deviation_maps"]
