"""Ray casting of analytic surfaces (rectangles, ellipsoids), vectorised over pixels.

Each pixel's ray ``X(t) = o + t·d`` has ``d`` scaled so that its component along the viewing
camera's optical axis is 1, so the ray parameter ``t`` at a hit *is* the hit's depth Z in that
camera. Only the pixels inside a surface's projected bounding box are tested.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import map_coordinates

import inspection.cameras.virtual.textures as textures
from inspection.cameras.virtual.scene import ObjectSpec, Scene, rotation_matrix
from inspection.errors import CameraError


@dataclass(frozen=True)
class Rays:
    """The rays of one camera: origin (3,) and direction components (H, W) float32 each.

    ``K``/``dist``/``rvec``/``tvec`` describe the camera for projecting bounding boxes
    (``X_cam = R X + t``); ``pixel_angle`` is the angle one pixel subtends (rad).
    """

    origin: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    K: np.ndarray
    dist: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    pixel_angle: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.dx.shape

    @classmethod
    def from_normalized(cls, x: np.ndarray, y: np.ndarray, *, rotation: np.ndarray,
                        translation: np.ndarray, K: np.ndarray, dist: np.ndarray,
                        pixel_angle: float) -> Rays:
        """Rays of a camera with ``X_cam = rotation @ X + translation``, pixel rays (x, y, 1)."""
        rt = rotation.T.astype(np.float32)
        dx = rt[0, 0] * x + rt[0, 1] * y + rt[0, 2]
        dy = rt[1, 0] * x + rt[1, 1] * y + rt[1, 2]
        dz = rt[2, 0] * x + rt[2, 1] * y + rt[2, 2]
        origin = -rotation.T @ translation
        return cls(origin, dx, dy, dz, np.asarray(K, float), np.asarray(dist, float),
                   cv2.Rodrigues(rotation)[0], np.asarray(translation, float), pixel_angle)


@dataclass
class Surface:
    """A scene object made ready to render: its texture and current placement."""

    spec: ObjectSpec
    label_id: int
    texture: textures.Texture
    texture_size_mm: tuple[float, float]
    center: np.ndarray
    rotation: np.ndarray

    def place(self, center_mm: tuple[float, float, float] | np.ndarray,
              rotation_deg: tuple[float, float, float] | None = None) -> None:
        """Move the surface (stage or pose); rotation stays unless given."""
        self.center = np.asarray(center_mm, dtype=np.float64)
        if rotation_deg is not None:
            self.rotation = rotation_matrix(rotation_deg)

    def corners(self) -> np.ndarray:
        """Corners of a box enclosing the surface, rig frame (N, 3)."""
        ext = self.spec.extent_mm
        half = (ext[0] / 2, ext[1] / 2, 0.0) if self.spec.shape == "rectangle" else ext
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return self.center + (signs * np.asarray(half)) @ self.rotation.T


def build_texture(spec: ObjectSpec, rng: np.random.Generator
                  ) -> tuple[textures.Texture, tuple[float, float]]:
    """Generate an object's texture from its ``texture`` table; returns it and its size (mm)."""
    tex = dict(spec.texture)
    kind = tex.pop("kind")
    where = f"object {spec.name!r} texture"
    if spec.shape == "rectangle":
        size = (spec.extent_mm[0], spec.extent_mm[1])
    else:  # longitude × latitude map over the ellipsoid
        a, b, c = spec.extent_mm
        size = (2 * math.pi * (a + c) / 2, math.pi * b)
    texel = float(tex.pop("texel_mm", 0.04))
    try:
        if kind == "paper":
            img = textures.paper(size, texel_mm=texel, rng=rng, **tex)
        elif kind == "noise":
            img = textures.noise(size, texel_mm=texel, rng=rng, **tex)
        elif kind == "natural":
            img = textures.natural(size, texel_mm=texel, rng=rng, **tex)
        elif kind == "card":
            img = textures.playing_card(str(tex.pop("rank")), size_mm=size, texel_mm=texel,
                                        rng=rng)
        elif kind == "text":
            img = textures.printed_text(str(tex.pop("text")), size_mm=size, texel_mm=texel,
                                        rng=rng, **tex)
        else:  # chessboard, charuco: the board defines its own size; it must match the object's
            make = textures.charuco if kind == "charuco" else textures.chessboard
            img, board = make(texel_mm=texel, rng=rng, **tex)
            if abs(board[0] - size[0]) > 1e-6 or abs(board[1] - size[1]) > 1e-6:
                raise CameraError(
                    f"{where}: the chessboard is {board[0]:g}×{board[1]:g} mm but size_mm is "
                    f"{size[0]:g}×{size[1]:g} mm"
                )
    except (TypeError, KeyError) as exc:
        raise CameraError(f"{where} ({kind}): bad or missing option: {exc}") from exc
    return textures.Texture(img.astype(np.float32), texel), size


def build_surfaces(scene: Scene) -> list[Surface]:
    """Textures and initial placements of every object, label ids 1..N in file order."""
    rng = np.random.default_rng(scene.seed)
    out = []
    for i, spec in enumerate(scene.objects, start=1):
        tex, size = build_texture(spec, rng)
        out.append(Surface(spec, i, tex, size, np.asarray(spec.center_mm, float),
                           rotation_matrix(spec.rotation_deg)))
    return out


def _bbox(surface: Surface, rays: Rays, pad: int = 4
          ) -> tuple[tuple[slice, slice], float] | None:
    """Pixel bounding box of a surface in a camera and a lower bound of its depth there.

    ``None`` if it cannot be seen. The bound is the smallest Z of the enclosing box's corners
    (the ray parameter is Z, so no hit on the surface can be nearer).
    """
    h, w = rays.shape
    corners = surface.corners()
    rot = cv2.Rodrigues(rays.rvec)[0]
    z = (corners @ rot.T + rays.tvec)[:, 2]
    if np.all(z <= 0):
        return None
    z_min = float(z.min())
    if np.any(z <= 1.0):
        return (slice(0, h), slice(0, w)), z_min
    px, _ = cv2.projectPoints(corners.reshape(-1, 1, 3), rays.rvec, rays.tvec, rays.K, rays.dist)
    px = px.reshape(-1, 2)
    x0, y0 = np.floor(px.min(axis=0)).astype(int) - pad
    x1, y1 = np.ceil(px.max(axis=0)).astype(int) + pad
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x0 >= x1 or y0 >= y1:
        return None
    return (slice(y0, y1), slice(x0, x1)), z_min


def _shade(nx, ny, nz, light: np.ndarray, ambient: float) -> np.ndarray:
    lam = np.maximum(nx * light[0] + ny * light[1] + nz * light[2], 0.0)
    return np.float32(ambient) + np.float32(1.0 - ambient) * lam


def _intersect(surface: Surface, o: np.ndarray, dx, dy, dz):
    """Ray parameter (inf where missed), texture (col, row) in mm, and the unit normal."""
    c, rot = surface.center, surface.rotation
    oc = (o - c).astype(np.float32)
    if surface.spec.shape == "rectangle":
        eu, ev, n = rot[:, 0].astype(np.float32), rot[:, 1].astype(np.float32), rot[:, 2]
        n = n.astype(np.float32)
        denom = dx * n[0] + dy * n[1] + dz * n[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -float(oc @ n) / denom
        s = float(oc @ eu) + t * (dx * eu[0] + dy * eu[1] + dz * eu[2])
        q = float(oc @ ev) + t * (dx * ev[0] + dy * ev[1] + dz * ev[2])
        w, h = surface.spec.extent_mm
        hit = (t > 0) & (np.abs(s) <= w / 2) & (np.abs(q) <= h / 2)
        t = np.where(hit, t, np.float32(np.inf))
        facing = np.float32(1.0 if float(oc @ n) >= 0 else -1.0)  # the side the ray comes from
        normal = tuple(np.float32(facing * n[k]) for k in range(3))  # constant over the plane
        return t, s + np.float32(w / 2), q + np.float32(h / 2), normal
    # ellipsoid: map into the unit sphere, p' = A^-1 R^T (x - c)
    radii = np.asarray(surface.spec.extent_mm)
    m = (rot.T / radii[:, None]).astype(np.float32)
    op = m @ oc
    dpx = m[0, 0] * dx + m[0, 1] * dy + m[0, 2] * dz
    dpy = m[1, 0] * dx + m[1, 1] * dy + m[1, 2] * dz
    dpz = m[2, 0] * dx + m[2, 1] * dy + m[2, 2] * dz
    a = dpx * dpx + dpy * dpy + dpz * dpz
    b = 2.0 * (op[0] * dpx + op[1] * dpy + op[2] * dpz)
    cc = float(op @ op) - 1.0
    disc = b * b - 4.0 * a * cc
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    hit = (disc >= 0) & (t > 0)
    t = np.where(hit, t, np.float32(np.inf))
    tt = np.where(hit, t, 0.0)
    px, py, pz = op[0] + tt * dpx, op[1] + tt * dpy, op[2] + tt * dpz
    # world normal ∝ R A^-1 p'
    g = rot / radii[None, :]
    nx = g[0, 0] * px + g[0, 1] * py + g[0, 2] * pz
    ny = g[1, 0] * px + g[1, 1] * py + g[1, 2] * pz
    nz = g[2, 0] * px + g[2, 1] * py + g[2, 2] * pz
    norm = np.sqrt(nx * nx + ny * ny + nz * nz) + np.float32(1e-12)
    tw, th = surface.texture_size_mm
    lon = np.arctan2(px, -pz)
    lat = np.arcsin(np.clip(py, -1.0, 1.0))
    col = (lon / np.float32(2 * np.pi) + 0.5) * np.float32(tw)
    row = (lat / np.float32(np.pi) + 0.5) * np.float32(th)
    return t, col, row, (nx / norm, ny / norm, nz / norm)


def _footprint(rays: Rays, t, dx, dy, dz, normal, *, step: int = 8) -> float:
    """Pixel footprint (mm) on a surface, from a sparse sample of its hits (for prefiltering)."""
    sample = t[::step, ::step]
    finite = np.isfinite(sample)
    if not finite.any():
        return 0.0
    rng_mm = float(np.median(sample[finite]))
    ddx, ddy, ddz = (a[::step, ::step][finite] for a in (dx, dy, dz))
    nrm = [np.broadcast_to(nk, dx.shape)[::step, ::step][finite] for nk in normal]
    dn = np.sqrt(ddx * ddx + ddy * ddy + ddz * ddz)
    cos = np.abs(ddx * nrm[0] + ddy * nrm[1] + ddz * nrm[2]) / dn
    return rays.pixel_angle * rng_mm * float(np.median(dn)) / max(float(np.median(cos)), 0.25)


def _radiance(surf: Surface, col_mm, row_mm, normal, footprint: float, light: np.ndarray,
              ambient: float, *, sparse: bool = False) -> np.ndarray:
    """Shaded radiance of a surface at texture positions (mm): albedo × Lambert."""
    image = surf.texture.prefiltered(footprint)
    texel = np.float32(surf.texture.texel_mm)
    map_x = col_mm / texel - np.float32(0.5)
    map_y = row_mm / texel - np.float32(0.5)
    np.nan_to_num(map_x, copy=False, nan=-1.0, posinf=-1.0, neginf=-1.0)
    np.nan_to_num(map_y, copy=False, nan=-1.0, posinf=-1.0, neginf=-1.0)
    if sparse:  # a few scattered samples: bilinear lookup without building 2-D maps
        albedo = map_coordinates(image, [map_y.ravel(), map_x.ravel()], order=1,
                                 mode="nearest").reshape(map_x.shape)
    else:
        albedo = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
    return albedo * _shade(*normal, light, ambient)


#: rows per band of the ray cast (a band is skipped where nearer surfaces already cover it)
_CAST_BAND_ROWS = 64

#: sub-pixel offsets of the 2×2 supersampling applied to pixels on object silhouettes
_EDGE_SAMPLES = ((-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25))


def _silhouette_pixels(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of pixels whose 4-neighbourhood sees another surface."""
    edge = np.zeros(labels.shape, bool)
    horiz = labels[:, 1:] != labels[:, :-1]
    vert = labels[1:, :] != labels[:-1, :]
    edge[:, 1:] |= horiz
    edge[:, :-1] |= horiz
    edge[1:, :] |= vert
    edge[:-1, :] |= vert
    return np.nonzero(edge)


def cast(surfaces: list[Surface], rays: Rays, *, scene: Scene | None = None,
         shade: bool = True) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """Ray-cast every surface; the nearest hit wins.

    Returns ``(radiance, depth, labels)``: relative radiance (H, W) float32 (``None`` when
    ``shade`` is false), depth Z along the camera axis in mm (H, W) float32, ``inf`` where
    nothing is hit, and the label id of the visible surface (H, W) int16, 0 where none.
    Textures are prefiltered for the pixel footprint; pixels on a silhouette (where two
    surfaces meet) are supersampled 2×2 so that edges are anti-aliased too. Labels, and the
    depth when ``shade`` is false (ground truth), are those of the pixel centre; with ``shade``
    a silhouette pixel's depth is the light-weighted depth of its sub-samples, the depth its
    light comes from (what the defocus blur must use).
    """
    h, w = rays.shape
    depth = np.full((h, w), np.inf, np.float32)
    labels = np.zeros((h, w), np.int16)
    radiance = np.zeros((h, w), np.float32) if shade else None
    light = None
    if shade:
        if scene is None:
            raise CameraError("cast(shade=True) needs the scene for its lighting")
        light = np.asarray(scene.light_direction, np.float32)
        light /= np.linalg.norm(light)
    footprints: dict[int, float] = {}
    placed = [(surf, found) for surf in surfaces if (found := _bbox(surf, rays)) is not None]
    placed.sort(key=lambda item: item[1][1])  # nearest first: farther ones test fewer pixels
    for surf, ((rows, cols), z_min) in placed:
        if shade:  # the footprint on the surface, from a sparse grid over its box
            sparse = (slice(rows.start, rows.stop, 8), slice(cols.start, cols.stop, 8))
            sdx, sdy, sdz = rays.dx[sparse], rays.dy[sparse], rays.dz[sparse]
            st, _, _, snormal = _intersect(surf, rays.origin, sdx, sdy, sdz)
            footprint = _footprint(rays, st, sdx, sdy, sdz, snormal, step=1)
        for b0 in range(rows.start, rows.stop, _CAST_BAND_ROWS):
            b1 = min(b0 + _CAST_BAND_ROWS, rows.stop)
            # only pixels whose current hit lies beyond the surface's nearest point can change
            open_cols = np.flatnonzero((depth[b0:b1, cols] > z_min).any(axis=0))
            if open_cols.size == 0:
                continue
            box = (slice(b0, b1), slice(cols.start + int(open_cols[0]),
                                        cols.start + int(open_cols[-1]) + 1))
            dx, dy, dz = rays.dx[box], rays.dy[box], rays.dz[box]
            t, col_mm, row_mm, normal = _intersect(surf, rays.origin, dx, dy, dz)
            closer = t < depth[box]
            if not closer.any():
                continue
            depth[box][closer] = t[closer]
            labels[box][closer] = surf.label_id
            if not shade:
                continue
            footprints[surf.label_id] = footprint
            rad = _radiance(surf, col_mm, row_mm, normal, footprint, light, scene.ambient)
            radiance[box][closer] = rad[closer]
    if shade:
        _antialias_silhouettes(radiance, depth, labels, surfaces, rays, footprints, light,
                               scene.ambient)
    return radiance, depth, labels


def _antialias_silhouettes(radiance: np.ndarray, depth: np.ndarray, labels: np.ndarray,
                           surfaces: list[Surface], rays: Rays, footprints: dict[int, float],
                           light: np.ndarray, ambient: float) -> None:
    """Silhouette pixels: radiance = mean of 2×2 sub-pixel samples, depth = their light-weighted
    depth (the plain mean of the hits where they are all black)."""
    rows, cols = _silhouette_pixels(labels)
    if rows.size == 0:
        return
    h, w = labels.shape
    total = np.zeros(rows.size, np.float32)
    weighted_depth = np.zeros(rows.size, np.float64)
    depth_sum = np.zeros(rows.size, np.float64)
    hits = np.zeros(rows.size, np.int32)
    for ox, oy in _EDGE_SAMPLES:
        # sub-pixel ray directions by bilinear interpolation (the ray field is smooth)
        coords = [np.clip(rows + oy, 0, h - 1), np.clip(cols + ox, 0, w - 1)]
        dx, dy, dz = (map_coordinates(comp, coords, order=1, mode="nearest")
                      .astype(np.float32) for comp in (rays.dx, rays.dy, rays.dz))
        best = np.full(rows.size, np.inf, np.float32)
        sample = np.zeros(rows.size, np.float32)
        for surf in surfaces:
            if surf.label_id not in footprints:
                continue
            t, col_mm, row_mm, normal = _intersect(surf, rays.origin, dx, dy, dz)
            closer = t < best
            if not closer.any():
                continue
            best[closer] = t[closer]
            sel = [np.broadcast_to(nk, dx.shape)[closer] for nk in normal]
            sample[closer] = _radiance(surf, col_mm[closer], row_mm[closer], sel,
                                       footprints[surf.label_id], light, ambient, sparse=True)
        total += sample
        hit = np.isfinite(best)
        weighted_depth[hit] += sample[hit] * best[hit]
        depth_sum[hit] += best[hit]
        hits += hit
    radiance[rows, cols] = total / np.float32(len(_EDGE_SAMPLES))
    seen = hits > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        lit_depth = np.where(total > 0, weighted_depth / total, depth_sum / np.maximum(hits, 1))
    depth[rows[seen], cols[seen]] = lit_depth[seen].astype(np.float32)
