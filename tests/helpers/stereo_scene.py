"""A small rendered stereo scene with known depth: two views, their calibration, a raw frame.

Fronto-parallel textured rectangles seen by two identical pinhole cameras ``B_MM`` apart along
x, ``F_PX`` focal length, ``WIDTH`` x ``HEIGHT`` px views; the ``scene`` fixture of
``tests/ocfn/conftest.py`` is ``make_scene()``.
"""

from __future__ import annotations

import cv2
import numpy as np

from ocfn.calibration import Calibration
from tests.helpers.textures import blurred_texture

F_PX, B_MM = 2400.0, 4.0
WIDTH, HEIGHT = 192, 144


def render_view(planes, texture, *, shift_mm: float, size=(WIDTH, HEIGHT), f_px=F_PX):
    """Ray-cast fronto-parallel textured rectangles; the nearest one wins per pixel.

    ``planes``: ``(z_mm, (x0, y0, x1, y1) mm)``, the first entry the background (unbounded).
    ``shift_mm``: camera centre on the x axis (0 left, B right). Returns image and depth.
    """
    texels_per_mm = 16.0 * f_px / F_PX  # about two texels per pixel at 300 mm
    width, height = size
    uu, vv = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    xn, yn = (uu - width / 2) / f_px, (vv - height / 2) / f_px
    depth = np.full((height, width), np.inf)
    tex_x = np.zeros_like(depth)
    tex_y = np.zeros_like(depth)
    for index, (z, bounds) in enumerate(planes):
        x = xn * z + shift_mm
        y = yn * z
        hit = z < depth
        if bounds is not None:
            x0, y0, x1, y1 = bounds
            hit &= (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        depth[hit] = z
        tex_x[hit] = (x[hit] * texels_per_mm + 700.0 + 97.0 * index) % texture.shape[1]
        tex_y[hit] = (y[hit] * texels_per_mm + 700.0 + 53.0 * index) % texture.shape[0]
    image = cv2.remap(texture, tex_x.astype(np.float32), tex_y.astype(np.float32), cv2.INTER_CUBIC)
    return image, depth.astype(np.float32)


def make_scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wall at 300 mm and a box face at 240 mm: 12-bit left and right views, depth (mm)."""
    texture = blurred_texture(np.random.default_rng(7))
    planes = [(300.0, None), (240.0, (-4.5, -3.0, 3.5, 3.5))]
    left, depth = render_view(planes, texture, shift_mm=0.0)
    right, _ = render_view(planes, texture, shift_mm=B_MM)
    to12 = lambda img: np.round(img * 3000 + 400).astype(np.uint16)  # noqa: E731
    return to12(left), to12(right), depth


def calibration(*, gap: int = 40) -> Calibration:
    """Two identical pinhole views side by side in one raw frame, baseline B along x."""
    K = [[F_PX, 0.0, WIDTH / 2], [0.0, F_PX, HEIGHT / 2], [0.0, 0.0, 1.0]]
    view = lambda x: {"roi": [x, 10, WIDTH, HEIGHT], "K": K, "dist": [0, 0, 0, 0, 0]}  # noqa: E731
    return Calibration.from_dict(
        {
            "format": "ocfn-calibration/1",
            "raw_size": [2 * WIDTH + gap + 20, HEIGHT + 20],
            "pixel_pitch_mm": 0.0024,
            "left": view(10),
            "right": view(10 + WIDTH + gap),
            "R": np.eye(3).tolist(),
            "T": [-B_MM, 0.0, 0.0],
            "metadata": {"depth_range_mm": [200.0, 400.0]},
        }
    )


def raw_frame(left, right, cal):
    """The raw sensor frame that holds ``left`` and ``right`` at the calibration's ROIs."""
    width, height = cal.raw_size
    frame = np.zeros((height, width), dtype=left.dtype)
    for view, image in ((cal.left, left), (cal.right, right)):
        x, y, w, h = view.roi
        frame[y : y + h, x : x + w] = image
    return frame
