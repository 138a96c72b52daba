"""Raster figures: the rectified view, card overlays, 2D deviation and depth maps (PNG).

Every image is written atomically (a temporary file in the same folder, then a rename) so a
report interrupted half-way never leaves a truncated PNG in ``figures/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ocfn.io import write_bytes_atomic


def write_png(path: Path, rgb: np.ndarray) -> Path:
    """Write an RGB (H, W, 3) or grey (H, W) uint8 image as PNG, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image = np.asarray(rgb)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    return write_bytes_atomic(path, data.tobytes())


def to_display(image: np.ndarray) -> np.ndarray:
    """A raw 8/12/16-bit grey image stretched to uint8 (1st-99.5th percentile)."""
    data = np.asarray(image, dtype=np.float64)
    finite = data[np.isfinite(data)]
    if finite.size == 0:
        return np.zeros(data.shape, dtype=np.uint8)
    low, high = np.percentile(finite, [1, 99.5])
    scale = 255.0 / max(high - low, 1e-9)
    return np.clip((np.nan_to_num(data, nan=low) - low) * scale, 0, 255).astype(np.uint8)


def rectified_left(frame: np.ndarray, calibration: dict[str, Any], *, R1: np.ndarray,
                   P1: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The rectified left view of a raw frame, on the depth maps' pixel grid.

    Uses the calibration's left ``roi``, ``K`` and ``dist`` with the pipeline's ``R1`` and ``P1``
    (from the step summary), so boxes in ``analysis.json`` land where the pipeline saw them.

    Returns
    -------
    view : ndarray, shape ``shape``, same dtype as ``frame``
    """
    left = calibration["left"]
    x, y, w, h = (int(v) for v in left["roi"])
    if frame.shape[0] < y + h or frame.shape[1] < x + w:
        raise ValueError(f"frame {frame.shape[::-1]} px is smaller than the left roi {left['roi']}")
    view = np.ascontiguousarray(frame[y : y + h, x : x + w])
    K = np.asarray(left["K"], dtype=np.float64)
    dist = np.asarray(left.get("dist", [0.0] * 5), dtype=np.float64)
    map_x, map_y = cv2.initUndistortRectifyMap(
        K, dist, np.asarray(R1, dtype=np.float64), np.asarray(P1, dtype=np.float64)[:, :3],
        (int(shape[1]), int(shape[0])), cv2.CV_32FC1,
    )
    return cv2.remap(view, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def upscale(rgb: np.ndarray, *, min_side: int = 480) -> np.ndarray:
    """Enlarge small images with nearest-neighbour sampling so pixels stay visible as pixels."""
    factor = max(1, int(np.ceil(min_side / max(1, min(rgb.shape[:2])))))
    if factor == 1:
        return rgb
    return cv2.resize(rgb, None, fx=factor, fy=factor, interpolation=cv2.INTER_NEAREST)


def draw_regions(grey: np.ndarray, regions: list[dict[str, Any]], *,
                 masks: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """Outline and label regions on a grey view.

    Parameters
    ----------
    grey : ndarray, shape (H, W), uint8
    regions : list of dict
        ``label``, ``bbox_px`` (x, y, w, h) and ``status`` (PASS draws green, else red).
    masks : dict label -> bool (H, W), optional
        Drawn as contours where present, else the box is drawn.

    Returns
    -------
    rgb : ndarray, shape (H', W', 3), uint8 (upscaled so labels are legible)
    """
    base = upscale(cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB), min_side=600)
    factor = base.shape[0] / grey.shape[0]
    thickness = max(2, int(round(base.shape[0] / 300)))
    for region in regions:
        if region.get("bbox_px") is None:  # e.g. a card the analysis did not find
            continue
        color = (40, 170, 60) if region.get("status") == "PASS" else (220, 40, 40)
        label = str(region.get("label", ""))
        mask = (masks or {}).get(label)
        if mask is not None:
            big = cv2.resize(mask.astype(np.uint8), (base.shape[1], base.shape[0]),
                             interpolation=cv2.INTER_NEAREST)
            contours, _ = cv2.findContours(big, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(base, contours, -1, color, thickness)
        x, y, w, h = (float(v) for v in region["bbox_px"])
        p0 = (int(round(x * factor)), int(round(y * factor)))
        p1 = (int(round((x + w) * factor)) - 1, int(round((y + h) * factor)) - 1)
        if mask is None:
            cv2.rectangle(base, p0, p1, color, thickness)
        scale = base.shape[0] / 700
        (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
        cv2.rectangle(base, (p0[0], p0[1]), (p0[0] + tw + 8, p0[1] + th + 10), color, -1)
        cv2.putText(base, label, (p0[0] + 4, p0[1] + th + 4), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    (255, 255, 255), thickness, cv2.LINE_AA)
    return base


def deviation_image(colors: np.ndarray, *, min_side: int = 360) -> np.ndarray:
    """A 2D deviation map (RGB colours per pixel) enlarged for the page."""
    return upscale(colors, min_side=min_side)


__all__ = ["deviation_image", "draw_regions", "rectified_left", "to_display", "upscale",
           "write_png"]
