"""Offscreen 3D views with Open3D, isolated in a subprocess.

Open3D's ``OffscreenRenderer`` runs headless on the CPU through Mesa's Vulkan driver (llvmpipe,
Debian ``mesa-vulkan-drivers`` + ``libvulkan1``) with ``OPEN3D_CPU_RENDERING=true``. A machine
without a usable driver can abort the interpreter rather than raise, so every render happens in a
child process (:mod:`reports._render_worker`); if it fails, times out or is disabled with
``OCFN_REPORT_3D=0``, :func:`render_meshes` says why and the report shows its 2D maps instead.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

#: environment variable that turns the 3D views off (``0``, ``off``, ``false`` or ``no``)
DISABLE_VARIABLE = "OCFN_REPORT_3D"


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


def _worker_command(arguments: list[str]) -> list[str]:
    return [sys.executable, "-m", "reports._render_worker", *arguments]


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("OPEN3D_CPU_RENDERING", "true")
    package_root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
    return env


def disabled_reason() -> str | None:
    """Why 3D views are switched off by the environment, or None."""
    value = os.environ.get(DISABLE_VARIABLE, "").strip().lower()
    if value in ("0", "off", "false", "no"):
        return f"3D rendering disabled by {DISABLE_VARIABLE}={os.environ[DISABLE_VARIABLE]}"
    return None


def render_meshes(jobs: list[RenderJob], *, width: int = 720, height: int = 540,
                  timeout_s: float | None = None) -> RenderOutcome:
    """Render every job's mesh to its PNG in a child process.

    With Mesa's CPU driver on a loaded machine, Filament now and then stalls inside a frame and
    never returns (seen in a long-lived renderer after a few images); in a fresh process it has
    always finished, if sometimes only after 10 s or more. So the child
    (:mod:`reports._render_worker`) imports Open3D once and forks a fresh process per image,
    killed after ``IMAGE_WATCHDOG_S`` and tried up to ``IMAGE_ATTEMPTS`` times. Here, a second
    watchdog stops a worker that reports no image for ``PER_IMAGE_S`` seconds, and the remaining
    images go to a new worker.

    Parameters
    ----------
    jobs : list of RenderJob
    width, height : int, px
    timeout_s : float, optional
        Wall-clock limit for all of it; default 60 s plus 30 s per image.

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
    deadline = start + (timeout_s if timeout_s is not None else 60.0 + 30.0 * len(jobs))
    pending = list(jobs)
    stalls: dict[Path, int] = {}
    failures: list[str] = []
    with tempfile.TemporaryDirectory(prefix="ocfn-render-") as tmp:
        while pending and time.perf_counter() < deadline:
            batch = list(pending)
            done, problem = _run_child(batch, Path(tmp), width, height, deadline)
            pending = [j for j in pending if j.out not in done]
            if problem is None:
                continue
            started = any(j.out.is_file() for j in jobs)
            if problem.startswith("exit") and not started:  # the renderer cannot work here
                failures.append(problem)
                break
            if problem == "stalled" and pending:
                stalled = pending[0]
                stalls[stalled.out] = stalls.get(stalled.out, 0) + 1
                if stalls[stalled.out] >= 2:
                    failures.append(f"{stalled.out.name} stalled twice")
                    pending.pop(0)
            elif pending:
                failures.append(problem)
                pending.pop(0)
    rendered = [j.out for j in jobs if j.out.is_file()]
    elapsed = time.perf_counter() - start
    if len(rendered) == len(jobs):
        return RenderOutcome(ok=True, rendered=rendered, seconds=elapsed)
    if pending and not failures:
        failures.append(f"out of time after {elapsed:.0f} s")
    missing = len(jobs) - len(rendered)
    return RenderOutcome(ok=False, rendered=rendered, seconds=elapsed,
                         reason=f"Open3D offscreen rendering failed for {missing} of "
                         f"{len(jobs)} views ({'; '.join(failures)})")


#: the worker kills a forked renderer that has not finished its image after this long (a report
#: view takes 0.5-3 s on a loaded 2-core machine, but Filament's frame time on llvmpipe varies a
#: lot with the scene: a lit 600-vertex mesh took 8-13 s per frame; a stalled one never ends) ...
IMAGE_WATCHDOG_S = 30.0
#: ... and tries each image this many times
IMAGE_ATTEMPTS = 2
#: a worker that reports no image for this long is stopped (its first image includes start-up)
PER_IMAGE_S = IMAGE_ATTEMPTS * IMAGE_WATCHDOG_S + 30.0


def _run_child(batch: list[RenderJob], tmp: Path, width: int, height: int,
               deadline: float) -> tuple[set[Path], str | None]:
    """Run one worker on ``batch``; returns (images finished, None | problem)."""
    spec = {"width": int(width), "height": int(height), "per_image_s": IMAGE_WATCHDOG_S,
            "attempts": IMAGE_ATTEMPTS,
            "jobs": [{"mesh": str(j.mesh), "out": str(j.out), "view": list(j.view),
                      "up": list(j.up), "fov_deg": j.fov_deg} for j in batch]}
    jobs_file = tmp / "jobs.json"
    jobs_file.write_text(json.dumps(spec), encoding="utf-8")
    done: set[Path] = set()
    lines: queue.Queue[str | None] = queue.Queue()
    with open(tmp / "stderr.txt", "w+", encoding="utf-8", errors="replace") as errors:
        try:
            child = subprocess.Popen(_worker_command([str(jobs_file)]), env=_environment(),
                                     stdout=subprocess.PIPE, stderr=errors, text=True,
                                     errors="replace")
        except OSError as exc:
            return done, f"exit: the renderer could not start ({exc})"

        def pump() -> None:
            for line in child.stdout:
                lines.put(line)
            lines.put(None)

        reader = threading.Thread(target=pump, daemon=True)
        reader.start()
        problem: str | None = None
        while True:
            wait = min(PER_IMAGE_S, deadline - time.perf_counter())
            try:
                line = lines.get(timeout=max(wait, 0.01))
            except queue.Empty:
                problem = "stalled" if wait >= PER_IMAGE_S else "out of time"
                child.kill()
                break
            if line is None:
                break
            if line.startswith("rendered "):
                done.add(Path(line[len("rendered "):].strip()))
        code = child.wait()
        reader.join(timeout=5.0)
        child.stdout.close()
        if problem is None and code != 0:
            errors.seek(0)
            text = [t.strip() for t in errors.read().splitlines() if t.strip()]
            problem = f"exit status {code}: {text[-1] if text else 'no message'}"
    return done, problem


def probe_renderer(*, timeout_s: float = 60.0) -> RenderOutcome:
    """Render one triangle in a child process: is offscreen rendering usable here?"""
    reason = disabled_reason()
    if reason:
        return RenderOutcome(ok=False, reason=reason)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="ocfn-probe-") as tmp:
        out = Path(tmp) / "probe.png"
        command = _worker_command(["--probe", str(out)])
        try:
            result = subprocess.run(command, env=_environment(), capture_output=True,
                                    text=True, timeout=timeout_s, check=False)
        except subprocess.TimeoutExpired:
            return RenderOutcome(ok=False, reason=f"probe did not finish in {timeout_s:.0f} s")
        ok = result.returncode == 0 and out.is_file()
        reason = None if ok else (result.stderr.strip().splitlines() or ["no output"])[-1]
    return RenderOutcome(ok=ok, reason=reason, seconds=time.perf_counter() - start)


__all__ = ["DISABLE_VARIABLE", "RenderJob", "RenderOutcome", "probe_renderer", "render_meshes"]
