"""Subprocess that renders meshes with Open3D's offscreen renderer (``python -m``, not imported).

Usage: ``python -m reports._render_worker JOBS.json`` where JOBS.json is
``{"width": W, "height": H, "jobs": [{"mesh": PLY, "out": PNG, "view": [dx, dy, dz],
"up": [ux, uy, uz], "fov_deg": 30}]}``; ``--probe`` renders one small triangle instead.

It runs in its own process because a renderer that cannot start (no Vulkan/EGL driver) may abort
the whole interpreter; the report reads only the PNG files it leaves behind. Each line it prints
on stdout starting with ``rendered`` names one finished image.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

#: Filament on Mesa's llvmpipe takes 10 s to minutes per frame for a mesh of a few hundred to a
#: thousand vertices, and well under a second for ten thousand; small meshes are subdivided
#: (midpoint, which keeps their shape and colours exactly) up to this many vertices
MIN_VERTICES = 8000


def _big_enough(mesh):
    while 0 < len(mesh.vertices) < MIN_VERTICES:
        mesh = mesh.subdivide_midpoint(number_of_iterations=1)
    return mesh


def _render(jobs: dict) -> int:
    import cv2
    import numpy as np
    import open3d as o3d
    from open3d.visualization import rendering

    width, height = int(jobs["width"]), int(jobs["height"])
    renderer = rendering.OffscreenRenderer(width, height)
    renderer.scene.set_background([1.0, 1.0, 1.0, 1.0])
    material = rendering.MaterialRecord()
    material.shader = "defaultLit"
    material.base_roughness = 0.9
    for job in jobs["jobs"]:
        if "mesh" in job:
            mesh = o3d.io.read_triangle_mesh(job["mesh"])
            if len(mesh.triangles) == 0:
                raise RuntimeError(f"{job['mesh']}: no triangles to render")
            geometry = _big_enough(mesh)
            geometry.compute_vertex_normals()
        else:  # the probe's triangle
            geometry = o3d.geometry.TriangleMesh(
                o3d.utility.Vector3dVector(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)),
                o3d.utility.Vector3iVector(np.array([[0, 1, 2]], np.int32)),
            )
            geometry.paint_uniform_color([0.2, 0.6, 0.3])
            geometry = _big_enough(geometry)
            geometry.compute_vertex_normals()
        renderer.scene.clear_geometry()
        renderer.scene.add_geometry("surface", geometry, material)
        box = geometry.get_axis_aligned_bounding_box()
        center = box.get_center()
        radius = max(float(np.linalg.norm(box.get_extent())) / 2.0, 1e-6)
        view = np.asarray(job.get("view", [0.0, -1.0, 1.2]), dtype=float)
        view /= np.linalg.norm(view)
        fov = float(job.get("fov_deg", 30.0))
        distance = 0.8 * radius / np.sin(np.radians(fov) / 2.0)  # fills most of the frame
        eye = center + view * distance
        renderer.setup_camera(fov, center, eye, job.get("up", [0.0, 1.0, 0.0]))
        image = np.asarray(renderer.render_to_image())
        if image.size == 0 or int(image.max()) == int(image.min()):
            raise RuntimeError("the renderer returned a blank image")
        out = Path(job["out"])
        tmp = out.with_name(f".{out.name}.tmp.png")
        if not cv2.imwrite(str(tmp), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{tmp}: could not write the rendered image")
        os.replace(tmp, out)
        print(f"rendered {out}", flush=True)
    return 0


def _render_forked(jobs: dict) -> int:
    """Import Open3D once, then render each image in a forked child with a watchdog.

    Filament may stall in a later frame of a process on Mesa's CPU driver; a fresh child per
    image avoids that without paying Open3D's import (seconds) for every image. A child that has
    not finished after ``per_image_s`` is killed and the image tried again, ``attempts`` times in
    all.
    """
    import open3d  # noqa: F401 - imported once here, inherited by every child

    per_image_s = float(jobs.get("per_image_s", 30.0))
    attempts = int(jobs.get("attempts", 2))
    failed = 0
    for job in jobs["jobs"]:
        single = {"width": jobs["width"], "height": jobs["height"], "jobs": [job]}
        for attempt in range(1, attempts + 1):
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:  # the child: render one image and leave without clean-up
                code = 1
                try:
                    code = _render(single)
                except BaseException as exc:  # noqa: BLE001 - reported through the exit code
                    print(f"render failed: {exc}", file=sys.stderr)
                finally:
                    sys.stdout.flush()
                    sys.stderr.flush()
                    os._exit(code)
            deadline = time.monotonic() + per_image_s
            status = None
            while time.monotonic() < deadline:
                finished, code = os.waitpid(pid, os.WNOHANG)
                if finished:
                    status = code
                    break
                time.sleep(0.02)
            if status is None:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                print(f"{Path(job['out']).name}: stalled (attempt {attempt})", file=sys.stderr,
                      flush=True)
                continue
            if status == 0 and Path(job["out"]).is_file():
                break
            print(f"{Path(job['out']).name}: render failed with status {status}", file=sys.stderr)
            break
        else:
            failed += 1
    return 0 if failed == 0 else 1


def main(argv: list[str]) -> int:
    if argv[:1] == ["--probe"]:
        out = Path(argv[1]) if len(argv) > 1 else None
        if out is None:
            print("usage: --probe OUT.png", file=sys.stderr)
            return 2
        return _render({"width": 64, "height": 48, "jobs": [{"out": str(out),
                                                             "view": [0, 0, 1]}]})
    if len(argv) != 1:
        print("usage: python -m reports._render_worker JOBS.json | --probe OUT.png",
              file=sys.stderr)
        return 2
    jobs = json.loads(Path(argv[0]).read_text(encoding="utf-8"))
    if hasattr(os, "fork"):
        return _render_forked(jobs)
    return _render(jobs)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
