"""3D views of meshes, ray cast on the CPU with Open3D's ``RaycastingScene`` (Embree).

Every pixel's ray is cast at the mesh (:class:`open3d.t.geometry.RaycastingScene`); the hit's
triangle and barycentric coordinates give the interpolated vertex colour and normal, shaded here
in NumPy (two lights from the camera's side, a shadow ray towards the key light, 2 x 2
supersampling). No GPU, OpenGL or Vulkan stack is involved, the work per view is bounded (a ray
per sample against a BVH), and the result is deterministic. Open3D's ``OffscreenRenderer`` is not
used: headless, Open3D 0.20 runs Filament's Vulkan backend on Mesa's lavapipe, whose frame time
explodes with the size of the triangles on screen (see ``docs/reports.md``).

If Open3D cannot be imported or its ray caster fails, or ``OCFN_REPORT_3D=0``, the outcome says
why and the report shows its 2D maps instead.
"""

from __future__ import annotations

import functools
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: environment variable that turns the 3D views off (``0``, ``off``, ``false`` or ``no``)
DISABLE_VARIABLE = "OCFN_REPORT_3D"

#: samples per pixel along each axis (1.5: 2.25 rays per pixel, area-averaged: smooth edges)
SUPERSAMPLE = 1.5
#: the key light, in camera coordinates (x right, y up, z towards the viewer): from the upper
#: left, about 40 degrees off the normal of a surface seen from 45 degrees above (the report's
#: views), so that slopes of the relief show as light and shade
KEY_LIGHT = (-0.55, 0.75, 0.37)
#: a weak fill light from the lower right, so that no slope facing the camera is black
FILL_LIGHT = (0.5, -0.2, 0.84)
#: weights: a surface seen from 45 degrees above is lit to about 1 (its colour as in the colour
#: bar); steeper or shadowed slopes are darker, slopes towards the key light brighter
AMBIENT, KEY, FILL = 0.25, 0.85, 0.12
#: white Blinn-Phong highlight of the key light: weight and exponent (shows the shape)
SPECULAR, SHININESS = 0.12, 40.0
#: a sample in the key light's shadow keeps this share of the key light
SHADOW_KEEP = 0.45
BACKGROUND = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class RenderJob:
    """One image: the mesh (PLY) to draw, the PNG to write, and the viewing direction."""

    mesh: Path
    out: Path
    view: tuple[float, float, float] = (0.0, -1.0, 1.2)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_deg: float = 30.0


@dataclass
class RenderOutcome:
    """What a render attempt produced: ``ok`` only if every requested image exists."""

    ok: bool
    rendered: list[Path] = field(default_factory=list)
    reason: str | None = None
    seconds: float = 0.0


def disabled_reason() -> str | None:
    """Why 3D views are switched off by the environment, or None."""
    value = os.environ.get(DISABLE_VARIABLE, "").strip().lower()
    if value in ("0", "off", "false", "no"):
        return f"3D rendering disabled by {DISABLE_VARIABLE}={os.environ[DISABLE_VARIABLE]}"
    return None


def _normalised(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n == 0.0:
        raise ValueError(f"direction {v.tolist()} has no length")
    return v / n


@functools.lru_cache(maxsize=4)
def _camera_directions(fov_deg: float, width: int, height: int) -> np.ndarray:
    """Unit ray directions through pixel centres in camera coordinates (x right, y up, looking
    along -z): (height * width, 3) float32, row-major. Shared by every view of one size."""
    half_h = np.tan(np.radians(fov_deg) / 2.0)
    half_w = half_h * width / height
    xs = ((np.arange(width) + 0.5) / width * 2.0 - 1.0) * half_w
    ys = (1.0 - (np.arange(height) + 0.5) / height * 2.0) * half_h
    d = np.empty((height, width, 3), dtype=np.float32)
    d[..., 0] = xs[None, :]
    d[..., 1] = ys[:, None]
    d[..., 2] = -1.0
    d /= np.sqrt(np.sum(d * d, axis=-1, keepdims=True))
    d.flags.writeable = False
    return d.reshape(-1, 3)


def _camera_axes(forward, up) -> np.ndarray:
    """Rows: the camera's right, up and backward axes in world coordinates."""
    forward = _normalised(forward)
    right = np.cross(forward, _normalised(up))
    if np.linalg.norm(right) < 1e-9:
        raise ValueError(f"up {list(up)} is parallel to the viewing direction")
    right = _normalised(right)
    return np.stack([right, np.cross(right, forward), -forward])


def camera_rays(center, eye, up, *, fov_deg: float, width: int, height: int) -> np.ndarray:
    """Pinhole rays through pixel centres: (height, width, 6) float32, origin then unit direction.

    ``fov_deg`` is the vertical field of view; ``up`` need not be orthogonal to the view axis.
    """
    axes = _camera_axes(np.asarray(center, float) - np.asarray(eye, float), up)
    rays = np.empty((height * width, 6), dtype=np.float32)
    rays[:, :3] = np.asarray(eye, dtype=np.float32)
    rays[:, 3:] = _camera_directions(float(fov_deg), int(width), int(height)) @ axes.astype(
        np.float32)
    return rays.reshape(height, width, 6)


def _unit_rows(v: np.ndarray) -> np.ndarray:
    length = np.sqrt(np.einsum("nc,nc->n", v, v))[:, None]
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (unit; zero where a vertex has no triangle)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    face_normals = np.cross(b - a, c - a)  # length = twice the area: the weight
    normals = np.stack([sum(np.bincount(faces[:, k], weights=face_normals[:, axis],
                                        minlength=len(vertices)) for k in range(3))
                        for axis in range(3)], axis=1)
    return _unit_rows(normals)


def _window(points: np.ndarray, eye: np.ndarray, camera: np.ndarray, fov_deg: float,
            width: int, height: int) -> tuple[slice, slice]:
    """Rows and columns of the samples whose rays can meet the (convex hull of the) points."""
    local = (points - eye) @ camera.T  # camera coordinates, looking along -z
    depth = -local[:, 2]
    if np.any(depth <= 1e-9):  # something at or behind the eye: every ray
        return slice(0, height), slice(0, width)
    half_h = np.tan(np.radians(fov_deg) / 2.0)
    half_w = half_h * width / height
    col = ((local[:, 0] / depth) / half_w + 1.0) / 2.0 * width - 0.5
    row = (1.0 - (local[:, 1] / depth) / half_h) / 2.0 * height - 0.5
    c0 = int(np.clip(np.floor(col.min()) - 1, 0, width - 1))
    c1 = int(np.clip(np.ceil(col.max()) + 2, c0 + 1, width))
    r0 = int(np.clip(np.floor(row.min()) - 1, 0, height - 1))
    r1 = int(np.clip(np.ceil(row.max()) + 2, r0 + 1, height))
    return slice(r0, r1), slice(c0, c1)


def _interpolate(values: np.ndarray, triangle: np.ndarray, u: np.ndarray,
                 v: np.ndarray) -> np.ndarray:
    """Per-vertex ``values`` at barycentric (u, v) of each ``triangle`` (Embree's convention:
    p = (1 - u - v) p0 + u p1 + v p2)."""
    return (values[triangle[:, 0]] * (1.0 - u - v)[:, None] + values[triangle[:, 1]] * u[:, None]
            + values[triangle[:, 2]] * v[:, None])


def shade_view(vertices: np.ndarray, colors: np.ndarray, faces: np.ndarray, *,
               view=(0.0, -1.0, 1.2), up=(0.0, 1.0, 0.0), fov_deg: float = 30.0,
               width: int = 720, height: int = 540,
               supersample: float = SUPERSAMPLE) -> np.ndarray:
    """Ray cast a vertex-coloured triangle mesh; returns an (height, width, 3) uint8 RGB image.

    The camera looks at the centre of the mesh's bounding box from direction ``view`` (from the
    centre towards the eye), far enough for the bounding sphere to fill most of the frame.
    Shading: the vertex colours and normals interpolated at each hit (smooth), lit from both
    sides by an ambient term, a key light with a shadow ray and a highlight, and a fill light.

    Parameters
    ----------
    vertices : (N, 3) float, faces : (M, 3) int, colors : (N, 3) float in [0, 1]
    view, up : directions; fov_deg : vertical field of view, degrees
    width, height : px; supersample : rays per pixel along each axis

    Raises
    ------
    ValueError
        For a mesh without triangles or a degenerate camera.
    """
    import cv2
    import open3d as o3d

    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    colors = np.clip(np.asarray(colors, dtype=np.float32).reshape(-1, 3), 0.0, 1.0)
    if len(faces) == 0:
        raise ValueError("no triangles to render")
    if len(colors) != len(vertices):
        raise ValueError(f"{len(colors)} colours for {len(vertices)} vertices")
    used = vertices[np.unique(faces)]
    low, high = used.min(axis=0), used.max(axis=0)
    center = (low + high) / 2.0
    radius = max(float(np.linalg.norm(high - low)) / 2.0, 1e-6)
    distance = 0.8 * radius / np.sin(np.radians(fov_deg) / 2.0)  # fills most of the frame
    eye = center + _normalised(view) * distance
    forward = -_normalised(view)
    camera = _camera_axes(forward, up)
    key = (_normalised(KEY_LIGHT) @ camera).astype(np.float32)
    fill = (_normalised(FILL_LIGHT) @ camera).astype(np.float32)
    halfway = _normalised(key - forward).astype(np.float32)  # Blinn-Phong, viewer at infinity

    sample_w = max(int(round(width * supersample)), width)
    sample_h = max(int(round(height * supersample)), height)
    # cast only the rays inside the mesh's projected bounding box (plus a sample of margin)
    rows, cols = _window(used, eye, camera, fov_deg, sample_w, sample_h)
    directions = _camera_directions(float(fov_deg), sample_w, sample_h).reshape(
        sample_h, sample_w, 3)[rows, cols].reshape(-1, 3)
    rays = np.empty((len(directions), 6), dtype=np.float32)
    rays[:, :3] = eye.astype(np.float32)
    rays[:, 3:] = directions @ camera.astype(np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)),
                        o3d.core.Tensor(faces.astype(np.uint32)))
    hits = scene.cast_rays(o3d.core.Tensor(rays))
    t = hits["t_hit"].numpy()
    index = np.flatnonzero(np.isfinite(t))
    window = np.empty((len(rays), 3), dtype=np.float32)
    window[:] = BACKGROUND
    if len(index):
        triangle = faces[hits["primitive_ids"].numpy()[index].astype(np.int64)]
        uv = hits["primitive_uvs"].numpy()[index]
        u, v = uv[:, 0], uv[:, 1]
        albedo = _interpolate(colors, triangle, u, v)
        normal = _interpolate(_vertex_normals(vertices, faces).astype(np.float32), triangle,
                              u, v)
        flat = np.sqrt(np.einsum("nc,nc->n", normal, normal)) < 1e-6
        normal[flat] = hits["primitive_normals"].numpy()[index][flat]
        normal = _unit_rows(normal)
        direction = rays[index, 3:]
        normal[np.einsum("nc,nc->n", normal, direction) > 0] *= -1.0  # lit from both sides
        key_light = np.clip(normal @ key, 0.0, None)
        lit = np.flatnonzero(key_light > 0)
        if len(lit):  # shadow rays towards the key light, from just above the surface
            points = rays[index[lit], :3] + direction[lit] * t[index[lit], None]
            shadow = np.empty((len(lit), 6), dtype=np.float32)
            shadow[:, :3] = points + normal[lit] * np.float32(1e-4 * radius)
            shadow[:, 3:] = key
            blocked = scene.test_occlusions(o3d.core.Tensor(shadow)).numpy().astype(bool)
            key_light[lit[blocked]] *= SHADOW_KEEP
        light = AMBIENT + KEY * key_light + FILL * np.clip(normal @ fill, 0.0, None)
        highlight = SPECULAR * np.clip(normal @ halfway, 0.0, None) ** SHININESS
        highlight[key_light <= 0] = 0.0
        if len(lit):
            highlight[lit[blocked]] = 0.0
        window[index] = albedo * light[:, None] + highlight[:, None]
    image = np.empty((sample_h, sample_w, 3), dtype=np.float32)
    image[:] = BACKGROUND
    image[rows, cols] = window.reshape(rows.stop - rows.start, cols.stop - cols.start, 3)
    image = np.clip(image, 0.0, 1.0)
    if (sample_w, sample_h) != (width, height):
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    return np.round(image * 255.0).astype(np.uint8)


def _render_one(job: RenderJob, width: int, height: int) -> None:
    import cv2
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(job.mesh))
    faces = np.asarray(mesh.triangles)
    if len(faces) == 0:
        raise ValueError(f"{job.mesh}: no triangles to render")
    colors = np.asarray(mesh.vertex_colors)
    if len(colors) != len(mesh.vertices):
        colors = np.full((len(mesh.vertices), 3), 0.7)
    image = shade_view(np.asarray(mesh.vertices), colors, faces, view=job.view, up=job.up,
                       fov_deg=job.fov_deg, width=width, height=height)
    out = Path(job.out)
    tmp = out.with_name(f".{out.name}.tmp.png")
    if not cv2.imwrite(str(tmp), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{tmp}: could not write the rendered image")
    os.replace(tmp, out)


def render_meshes(jobs: list[RenderJob], *, width: int = 720,
                  height: int = 540) -> RenderOutcome:
    """Render every job's mesh to its PNG with the CPU ray caster.

    Parameters
    ----------
    jobs : list of RenderJob
    width, height : int, px

    Returns
    -------
    RenderOutcome
        ``ok`` False (with ``reason``) when some image could not be rendered; never raises for
        that, so the report can show its 2D maps instead.
    """
    start = time.perf_counter()
    if not jobs:
        return RenderOutcome(ok=True)
    reason = disabled_reason()
    if reason:
        return RenderOutcome(ok=False, reason=reason)
    try:
        import open3d as o3d

        o3d.t.geometry.RaycastingScene  # noqa: B018 - missing in builds without it
    except (ImportError, OSError, AttributeError) as exc:
        return RenderOutcome(ok=False, reason=f"Open3D's ray caster is unavailable ({exc})",
                             seconds=time.perf_counter() - start)
    failures: list[str] = []
    for job in jobs:
        try:
            _render_one(job, width, height)
            log.debug("rendered %s", Path(job.out).name)
        except (ValueError, OSError, RuntimeError, MemoryError) as exc:
            log.warning("3D view %s not rendered: %s", Path(job.out).name, exc)
            failures.append(f"{Path(job.out).name}: {exc}")
    rendered = [j.out for j in jobs if Path(j.out).is_file()]
    elapsed = time.perf_counter() - start
    if len(rendered) == len(jobs):
        return RenderOutcome(ok=True, rendered=rendered, seconds=elapsed)
    return RenderOutcome(ok=False, rendered=rendered, seconds=elapsed,
                         reason=f"3D rendering failed for {len(jobs) - len(rendered)} of "
                         f"{len(jobs)} views ({'; '.join(failures)})")


def probe_renderer() -> RenderOutcome:
    """Ray cast one triangle: can 3D views be rendered here?"""
    reason = disabled_reason()
    if reason:
        return RenderOutcome(ok=False, reason=reason)
    start = time.perf_counter()
    try:
        image = shade_view(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float),
                           np.array([[0.2, 0.6, 0.3]] * 3), np.array([[0, 1, 2]]),
                           view=(0, 0, 1), width=64, height=48)
    except (ImportError, OSError, AttributeError, ValueError, RuntimeError) as exc:
        return RenderOutcome(ok=False, reason=str(exc), seconds=time.perf_counter() - start)
    ok = int(image.max()) != int(image.min())
    return RenderOutcome(ok=ok, reason=None if ok else "the ray caster returned a blank image",
                         seconds=time.perf_counter() - start)


__all__ = ["DISABLE_VARIABLE", "RenderJob", "RenderOutcome", "camera_rays", "probe_renderer",
           "render_meshes", "shade_view"]
