"""Plane fits over regions of a depth map, in 3D: depth, tilt and flatness.

The planes' own module: :class:`PlaneFit`, :func:`fit_plane`, the back-projection through the
rectified ``P1`` (:func:`intrinsics`, :func:`back_project`), region masks and boxes
(:func:`region_mask`, :func:`mask_bbox`) and grids of fits (:func:`region_grid`,
:func:`grid_planes`). :mod:`ocfn.measure` is the contract's name for them and the segmentation.

Each pixel ``(u, v)`` with depth ``Z`` (mm, along the rectified left camera's axis) is
back-projected with the rectified projection ``P1``: ``X = (u - cx)·Z / fx``,
``Y = (v - cy)·Z / fy``. A plane ``Z = c0 + c1·X + c2·Y`` is fitted to those points (least squares
in ``Z``, or Huber-weighted IRLS when ``robust``), and the residuals are the signed perpendicular
distances to it, in µm: their RMS, and their peak-to-valley (max − min), which is the flatness.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ocfn.errors import FrameError
from ocfn.robust import huber_irls, mad_scale

__all__ = [
    "PlaneFit",
    "back_project",
    "fit_plane",
    "grid_planes",
    "intrinsics",
    "mask_bbox",
    "region_grid",
    "region_mask",
]

_IRLS_ITERATIONS = 10
#: robust fits report RMS and peak-to-valley over residuals within this many robust sigmas
_INLIER_SIGMAS = 3.5
#: robust fits iterate their weights on at most this many pixels (an even subsample)
_ROBUST_MAX_POINTS = 100_000


@dataclass(frozen=True)
class PlaneFit:
    """A plane fitted to one region (``docs/contracts.md`` §1).

    Attributes
    ----------
    center_depth_mm : float
        Z of the plane on the viewing ray through the region's centre pixel.
    tilt_x_deg, tilt_y_deg : float
        Slope of the plane along X and along Y, ``atan(dZ/dX)`` and ``atan(dZ/dY)``, degrees.
    normal : tuple of 3 floats
        Unit normal ``(-c1, -c2, 1) / |...|``, pointing away from the camera.
    rms_um, ptv_um : float
        RMS and peak-to-valley (flatness) of the perpendicular residuals, µm.
    n_px : int
        Pixels used (finite depth inside the region; inliers only for a robust fit).
    residual_um : ndarray, shape (H, W), float32
        Signed perpendicular residual, µm (positive: behind the plane); NaN outside the region,
        where unmeasured, and at a robust fit's outliers.
    coefficients : tuple of 3 floats
        ``(c0 mm, c1, c2)`` of ``Z = c0 + c1·X + c2·Y``.
    center_px : tuple of 2 floats
        The region's centre pixel ``(u, v)`` (its centroid).
    robust : bool
    """

    center_depth_mm: float
    tilt_x_deg: float
    tilt_y_deg: float
    normal: tuple[float, float, float]
    rms_um: float
    ptv_um: float
    n_px: int
    residual_um: np.ndarray
    coefficients: tuple[float, float, float]
    center_px: tuple[float, float]
    robust: bool = False

    def to_dict(self) -> dict:
        """Every scalar field as plain JSON values (the residual map is left out)."""
        return {
            "center_depth_mm": self.center_depth_mm,
            "tilt_x_deg": self.tilt_x_deg,
            "tilt_y_deg": self.tilt_y_deg,
            "normal": list(self.normal),
            "rms_um": self.rms_um,
            "ptv_um": self.ptv_um,
            "n_px": self.n_px,
            "coefficients": list(self.coefficients),
            "center_px": list(self.center_px),
            "robust": self.robust,
        }


def intrinsics(P1: np.ndarray) -> tuple[float, float, float, float]:
    """``fx, fy, cx, cy`` (px) of a rectified (3, 4) projection; FrameError if it is not one."""
    P1 = np.asarray(P1, dtype=np.float64)
    if P1.shape != (3, 4) or not np.isfinite(P1).all():
        raise FrameError(f"P1 must be a finite (3, 4) projection matrix, got shape {P1.shape}")
    fx, fy, cx, cy = P1[0, 0], P1[1, 1], P1[0, 2], P1[1, 2]
    if fx <= 0 or fy <= 0:
        raise FrameError(f"P1 has non-positive focal lengths fx={fx}, fy={fy} px")
    return float(fx), float(fy), float(cx), float(cy)


def back_project(
    u: np.ndarray, v: np.ndarray, z: np.ndarray, P1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``X, Y`` (mm) of pixels ``(u, v)`` at depth ``z`` (mm) through the rectified ``P1``."""
    fx, fy, cx, cy = intrinsics(P1)
    return (u - cx) * z / fx, (v - cy) * z / fy


def mask_bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    """The bounding box ``(x, y, w, h)`` (px) of a mask's non-zero pixels; ``(0, 0, 0, 0)``
    for an empty mask (``cv2.boundingRect`` of the mask)."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise FrameError(f"mask must be 2-D, got shape {mask.shape}")
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(mask, dtype=bool).view(np.uint8))
    return int(x), int(y), int(w), int(h)


def region_mask(shape: tuple[int, int], region: Any) -> np.ndarray:
    """A bool mask of ``shape`` from a bool mask or an ``(x, y, w, h)`` box (px)."""
    if isinstance(region, np.ndarray) and region.dtype == bool:
        if region.shape != tuple(shape):
            raise FrameError(f"region mask has shape {region.shape}, expected {tuple(shape)}")
        return region
    try:
        x, y, w, h = (int(round(float(value))) for value in region)
    except (TypeError, ValueError):
        raise FrameError(
            f"region must be a bool mask or an (x, y, w, h) box in px, got {region!r}"
        ) from None
    height, width = shape
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > width or y + h > height:
        raise FrameError(
            f"region box (x={x}, y={y}, w={w}, h={h}) px is empty or outside the "
            f"{width}×{height} px map"
        )
    mask = np.zeros(shape, dtype=bool)
    mask[y : y + h, x : x + w] = True
    return mask


def _solve(design: np.ndarray, z: np.ndarray, weights: np.ndarray | None) -> np.ndarray:
    """Least squares by the 3×3 normal equations (the design is centred, so well conditioned)."""
    weighted = design if weights is None else design * weights[:, None]
    return np.linalg.solve(weighted.T @ design, weighted.T @ z)


def fit_plane(depth: np.ndarray, region: Any, *, P1: np.ndarray, robust: bool = False,
              scored: np.ndarray | None = None) -> PlaneFit:
    """Fit a plane to the 3D points of a region of a depth map.

    Parameters
    ----------
    depth : ndarray, shape (H, W), float32, mm
        Depth along the rectified left camera's axis; NaN where unmeasured.
    region : ndarray (H, W) bool or tuple (x, y, w, h)
        The pixels to fit: a mask or a box in px.
    P1 : ndarray, shape (3, 4)
        The rectified left projection (``DepthResult.P1``).
    robust : bool
        Huber-weighted IRLS; RMS and peak-to-valley then cover the inliers (3.5 robust sigmas).
    scored : ndarray (H, W) bool, optional
        For a robust fit, the pixels whose residuals set the robust scale (a fused map's
        measured pixels; filled ones lie smoothly on the plane and would shrink it); all the
        region's pixels when fewer than 16 of them are scored. Default: all.

    Returns
    -------
    PlaneFit
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise FrameError(f"depth must be a 2-D map, got shape {depth.shape}")
    mask = region_mask(depth.shape, region)
    use = mask & np.isfinite(depth)
    v, u = np.nonzero(use)
    if u.size < 3:
        raise FrameError(f"region holds {u.size} measured pixels; a plane needs at least 3")
    z = depth[v, u].astype(np.float64)
    x, y = back_project(u.astype(np.float64), v.astype(np.float64), z, P1)
    x0, y0, z0 = x.mean(), y.mean(), z.mean()  # centred for conditioning
    design = np.column_stack([np.ones_like(x), x - x0, y - y0])
    coef = _solve(design, z - z0, None)
    keep = np.ones(z.size, dtype=bool)
    if robust:
        judged = None if scored is None else np.asarray(scored, dtype=bool)[v, u]
        if judged is not None and np.count_nonzero(judged) < 16:
            judged = None
        # the weights are iterated on an even subsample of large regions (deterministic)
        step = max(1, int(np.ceil(z.size / _ROBUST_MAX_POINTS)))
        sub_design, sub_z = design[::step], (z - z0)[::step]
        sub_judged = None if judged is None else judged[::step]
        if sub_judged is not None and np.count_nonzero(sub_judged) < 16:
            sub_judged = None
        coef = huber_irls(lambda weights: _solve(sub_design, sub_z, weights),
                          lambda c: sub_z - sub_design @ c, coef, iterations=_IRLS_ITERATIONS,
                          centred=True, atol=1e-9, rtol=1e-7, scored=sub_judged)
        residual = (z - z0) - design @ coef
        scale = mad_scale(residual if judged is None else residual[judged], centred=True)
        if scale > 0:
            keep = np.abs(residual) <= _INLIER_SIGMAS * scale
    c1, c2 = float(coef[1]), float(coef[2])
    c0 = float(coef[0] + z0 - c1 * x0 - c2 * y0)
    norm = float(np.sqrt(1.0 + c1 * c1 + c2 * c2))
    perpendicular_um = (z - (c0 + c1 * x + c2 * y)) / norm * 1000.0
    residual_map = np.full(depth.shape, np.nan, dtype=np.float32)
    residual_map[v[keep], u[keep]] = perpendicular_um[keep]
    used = perpendicular_um[keep]
    mv, mu = np.nonzero(mask)
    cu, cv = float(mu.mean()), float(mv.mean())
    fx, fy, cx, cy = intrinsics(P1)
    center_depth = c0 / (1.0 - c1 * (cu - cx) / fx - c2 * (cv - cy) / fy)
    return PlaneFit(
        center_depth_mm=float(center_depth),
        tilt_x_deg=float(np.degrees(np.arctan(c1))),
        tilt_y_deg=float(np.degrees(np.arctan(c2))),
        normal=(-c1 / norm, -c2 / norm, 1.0 / norm),
        rms_um=float(np.sqrt(np.mean(used**2))),
        ptv_um=float(used.max() - used.min()),
        n_px=int(used.size),
        residual_um=residual_map,
        coefficients=(c0, c1, c2),
        center_px=(cu, cv),
        robust=robust,
    )


def region_grid(box: Any, rows: int, cols: int) -> list[tuple[int, int, int, int]]:
    """Split a box ``(x, y, w, h)`` (px) into ``rows × cols`` tiles, row by row.

    Tile edges are rounded to whole pixels, so the tiles cover the box exactly.

    >>> region_grid((0, 0, 10, 4), 2, 2)
    [(0, 0, 5, 2), (5, 0, 5, 2), (0, 2, 5, 2), (5, 2, 5, 2)]
    """
    try:
        x, y, w, h = (int(value) for value in box)
    except (TypeError, ValueError):
        raise FrameError(f"box must be (x, y, w, h) in px, got {box!r}") from None
    if w <= 0 or h <= 0:
        raise FrameError(f"box (x={x}, y={y}, w={w}, h={h}) px is empty")
    if not (isinstance(rows, int) and isinstance(cols, int)) or rows < 1 or cols < 1:
        raise FrameError(f"rows and cols must be integers >= 1, got {rows!r} × {cols!r}")
    if rows > h or cols > w:
        raise FrameError(f"a {w}×{h} px box cannot hold {rows}×{cols} tiles")
    xs = np.round(np.linspace(x, x + w, cols + 1)).astype(int)
    ys = np.round(np.linspace(y, y + h, rows + 1)).astype(int)
    return [
        (int(xs[c]), int(ys[r]), int(xs[c + 1] - xs[c]), int(ys[r + 1] - ys[r]))
        for r in range(rows)
        for c in range(cols)
    ]


def grid_planes(
    depth: np.ndarray, box: Any, rows: int, cols: int, *, P1: np.ndarray, robust: bool = False
) -> dict[str, tuple[tuple[int, int, int, int], PlaneFit]]:
    """A plane fit per tile of :func:`region_grid`, named ``r{row}c{col}``.

    Returns ``{name: (tile, PlaneFit)}`` in row order. Statistics across tiles (the spread of
    their depths, the worst flatness) follow from the fits.
    """
    tiles = region_grid(box, rows, cols)
    return {
        f"r{i // cols}c{i % cols}": (tile, fit_plane(depth, tile, P1=P1, robust=robust))
        for i, tile in enumerate(tiles)
    }
