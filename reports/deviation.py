"""Signed deviation from a fitted plane, and the point clouds and meshes that show it.

A region's pixels are back-projected with the rectified left camera's ``P1`` (X = (u - cx) Z / fx,
Y = (v - cy) Z / fy, Z = depth), a plane is fitted to the 3D points (Huber-weighted with
``ocfn.measure.fit_plane``, so a defect does not tilt it; total least squares on request), and
each point's signed distance to it is the deviation: positive **above** the surface (towards the
camera), negative below. Flatness is the peak-to-valley of the deviations.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ocfn.io import write_bytes_atomic
from ocfn.measure import fit_plane, mask_bbox


@dataclass(frozen=True)
class DeviationMap:
    """The deviation of one region from its plane.

    ``residual_um`` and ``points_mm`` cover the region's bounding box ``bbox_px`` (x, y, w, h) of
    the rectified left view; pixels outside the region or unmeasured are NaN.
    """

    step: int
    region: str
    bbox_px: tuple[int, int, int, int]
    residual_um: np.ndarray  # (h, w) float32, um
    points_mm: np.ndarray  # (h, w, 3) float32, camera frame, mm
    normal: np.ndarray  # (3,) unit, towards the camera
    rms_um: float
    ptv_um: float
    n_px: int
    tolerance_um: float | None


def back_project(depth_mm: np.ndarray, P1: np.ndarray, *, origin=(0, 0)) -> np.ndarray:
    """3D points of a depth map in the rectified left camera frame.

    Parameters
    ----------
    depth_mm : ndarray, shape (H, W), float32, mm (Z along the optical axis), NaN = none
    P1 : ndarray, shape (3, 4)
        Rectified left projection (fx, fy, cx, cy in px).
    origin : (x0, y0)
        Pixel coordinates of ``depth_mm[0, 0]`` when it is a crop.

    Returns
    -------
    points : ndarray, shape (H, W, 3), float32, mm
    """
    z = np.asarray(depth_mm, dtype=np.float32)
    h, w = z.shape
    u = np.arange(w, dtype=np.float32) + np.float32(origin[0])
    v = np.arange(h, dtype=np.float32) + np.float32(origin[1])
    x = (u[None, :] - np.float32(P1[0, 2])) * z / np.float32(P1[0, 0])
    y = (v[:, None] - np.float32(P1[1, 2])) * z / np.float32(P1[1, 1])
    return np.stack([x, y, z], axis=-1)


def region_mask(shape: tuple[int, int], *, bbox_px=None, mask: np.ndarray | None = None):
    """(bool mask of ``shape``, bbox (x, y, w, h)) from a box, a mask, or both (intersection)."""
    h, w = shape
    full = np.ones(shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if bbox_px is not None:
        x, y, bw, bh = (int(round(float(v))) for v in bbox_px)
        if bw <= 0 or bh <= 0 or x < 0 or y < 0 or x + bw > w or y + bh > h:
            raise ValueError(f"bbox_px {list(bbox_px)} is outside the {w} x {h} px depth map")
        box = np.zeros(shape, dtype=bool)
        box[y : y + bh, x : x + bw] = True
        full = full & box
    if not full.any():
        raise ValueError("the region is empty")
    return full, mask_bbox(full)


def _plane_through(points: np.ndarray, depth: np.ndarray, region: np.ndarray, P1: np.ndarray,
                   robust: bool) -> tuple[np.ndarray, np.ndarray]:
    """(unit normal towards the camera, a point on the plane) for the region's plane.

    ``robust`` uses ``ocfn.measure.fit_plane`` with Huber weights (a defect does not pull the
    plane); otherwise a total-least-squares fit.
    """
    if robust:
        c0, c1, c2 = fit_plane(depth, region, P1=P1, robust=True).coefficients
        normal = np.array([c1, c2, -1.0]) / np.sqrt(1.0 + c1 * c1 + c2 * c2)
        return normal, np.array([0.0, 0.0, c0])
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    normal = vt[2] / np.linalg.norm(vt[2])
    return (-normal if normal[2] > 0 else normal), centroid


def plane_deviation(depth_mm: np.ndarray, region: np.ndarray, *, P1: np.ndarray,
                    step: int = 0, name: str = "region", tolerance_um: float | None = None,
                    robust: bool = True) -> DeviationMap:
    """Fit a plane to a region and return every pixel's signed deviation from it.

    The plane is fitted robustly (Huber-weighted, ``ocfn.measure.fit_plane``) by default, but
    the deviation is reported for *every* measured pixel of the region, outliers included: the
    map is there to show them.

    Parameters
    ----------
    depth_mm : ndarray, shape (H, W), float32, mm
    region : ndarray, shape (H, W), bool
    P1 : ndarray, shape (3, 4)
    step, name, tolerance_um
        Carried into the result for labelling.
    robust : bool
        Huber-weighted plane (default) or plain total least squares.

    Returns
    -------
    DeviationMap

    Raises
    ------
    ValueError
        Fewer than 3 measured pixels in the region.
    """
    depth = np.asarray(depth_mm)
    if depth.ndim != 2 or region.shape != depth.shape:
        raise ValueError(f"depth {depth.shape} and region {region.shape} must be equal 2D shapes")
    _, (x0, y0, w, h) = region_mask(depth.shape, mask=region)
    crop = depth[y0 : y0 + h, x0 : x0 + w]
    inside = region[y0 : y0 + h, x0 : x0 + w] & np.isfinite(crop)
    n_px = int(inside.sum())
    if n_px < 3:
        raise ValueError(f"region {name!r} of step {step} has {n_px} measured px; need >= 3")
    points = back_project(crop, P1, origin=(x0, y0))
    normal, origin = _plane_through(points[inside].astype(np.float64), depth, region, P1, robust)
    # signed distance, positive towards the camera (which looks along +Z)
    distance_um = ((points.astype(np.float64) - origin) @ normal) * 1000.0
    residual = np.where(inside, distance_um, np.nan).astype(np.float32)
    values = residual[inside]
    points = np.where(inside[..., None], points, np.nan).astype(np.float32)
    return DeviationMap(
        step=step, region=name, bbox_px=(x0, y0, w, h), residual_um=residual, points_mm=points,
        normal=normal, rms_um=float(np.sqrt(np.mean(values.astype(np.float64) ** 2))),
        ptv_um=float(values.max() - values.min()), n_px=n_px, tolerance_um=tolerance_um,
    )


def _stride_for(shape: tuple[int, int], max_side: int) -> int:
    return max(1, int(np.ceil(max(shape) / max_side)))


def grid_mesh(points: np.ndarray, colors: np.ndarray, *, max_side: int = 160):
    """A triangle mesh over a grid of 3D points (NaN = hole), subsampled to ``max_side`` px.

    Parameters
    ----------
    points : ndarray, shape (H, W, 3), float32
    colors : ndarray, shape (H, W, 3), uint8

    Returns
    -------
    vertices : (N, 3) float32, vertex_colors : (N, 3) uint8, faces : (M, 3) int32
    """
    s = _stride_for(points.shape[:2], max_side)
    p = points[::s, ::s]
    c = colors[::s, ::s]
    h, w = p.shape[:2]
    valid = np.all(np.isfinite(p), axis=-1)
    index = np.full((h, w), -1, dtype=np.int64)
    index[valid] = np.arange(int(valid.sum()))
    a, b = index[:-1, :-1], index[:-1, 1:]
    d, e = index[1:, :-1], index[1:, 1:]
    tri1 = np.stack([a, d, b], axis=-1).reshape(-1, 3)
    tri2 = np.stack([b, d, e], axis=-1).reshape(-1, 3)
    faces = np.concatenate([tri1, tri2])
    faces = faces[np.all(faces >= 0, axis=1)].astype(np.int32)
    return p[valid].astype(np.float32), c[valid].astype(np.uint8), faces


def relief_points(deviation: DeviationMap, *, exaggeration: float) -> np.ndarray:
    """Points of a region's relief for a 3D view: in-plane X, Y (mm, image up = +Y) about the
    centroid, height = deviation x ``exaggeration`` (mm), NaN where unmeasured. (h, w, 3) float32.
    """
    p = deviation.points_mm.astype(np.float64)
    finite = np.all(np.isfinite(p), axis=-1)
    centroid = p[finite].mean(axis=0)
    n = deviation.normal
    e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    q = p - centroid
    out = np.stack([q @ e1, q @ e2, deviation.residual_um / 1000.0 * exaggeration], axis=-1)
    if np.median(out[finite][:, 1] * (p[finite][:, 1] - centroid[1])) > 0:
        out[..., 1] = -out[..., 1]  # image rows grow downwards; show them with up = +Y
    out[~finite] = np.nan
    return out.astype(np.float32)


def write_ply(path: Path, points: np.ndarray, colors: np.ndarray, *,
              faces: np.ndarray | None = None,
              scalars: dict[str, np.ndarray] | None = None) -> Path:
    """Write a binary little-endian PLY (float32 x y z, uchar red green blue, float32 scalars,
    optional triangles) atomically: a temporary file in the same folder, then a rename.
    """
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    if colors.shape != points.shape:
        raise ValueError(f"colors {colors.shape} must match points {points.shape}")
    scalars = scalars or {}
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
              ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    fields += [(name, "<f4") for name in scalars]
    vertex = np.empty(len(points), dtype=fields)
    for axis, name in enumerate("xyz"):
        vertex[name] = points[:, axis]
    for axis, name in enumerate(("red", "green", "blue")):
        vertex[name] = colors[:, axis]
    for name, values in scalars.items():
        vertex[name] = np.asarray(values, dtype=np.float32).reshape(-1)
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(points)}"]
    header += ["property float x", "property float y", "property float z",
               "property uchar red", "property uchar green", "property uchar blue"]
    header += [f"property float {name}" for name in scalars]
    face_bytes = b""
    if faces is not None and len(faces):
        faces = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
        header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
        packed = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
        packed["n"] = 3
        packed["v"] = faces
        face_bytes = packed.tobytes()
    header.append("end_header")
    data = ("\n".join(header) + "\n").encode("ascii") + vertex.tobytes() + face_bytes
    return write_bytes_atomic(path, data)


__all__ = ["DeviationMap", "back_project", "grid_mesh", "plane_deviation", "region_mask",
           "relief_points", "write_ply"]
