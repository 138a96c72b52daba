"""The run folder (ARCHITECTURE §6, contracts §4): atomic writes, the journal and resuming.

Every file is written to a temporary name in the same folder, flushed to disk and renamed, so a
run killed at any instant leaves each file either complete or absent. The journal is the
``steps`` list of ``manifest.json``: a step is complete once its entry is there, and
``ocfn run --resume`` continues after the last one.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

import exitcodes
import runformat
import runformat.schema as schema
from inspection import __version__
from inspection.errors import RunError
from ocfn.io import sha256_file, write_bytes_atomic
from runformat import MANIFEST_FORMAT, STATUSES, step_files


def utc_now() -> str:
    """The current UTC time as ``YYYY-mm-ddTHH:MM:SSZ``."""
    return datetime.now(UTC).strftime(schema.UTC_FORMAT)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (never half-written)."""
    write_bytes_atomic(path, data)


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON (NaN written as ``null``), atomically."""
    atomic_write_bytes(path, runformat.json_bytes(obj))


class RunLock:
    """An exclusive OS lock (``flock``) on ``RUN_DIR/run.lock``, which holds the owner's PID.

    Taken before anything else touches a run folder, by a new run and a resume alike, so two
    processes can never drive one run (and one stage) at once; the kernel drops it when the
    process dies, so a killed run never leaves a stale lock behind.
    """

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd = fd

    @classmethod
    def acquire(cls, run_dir: str | Path) -> RunLock:
        """Lock ``run_dir``; raises :class:`RunError` naming the holder when it is taken."""
        path = Path(run_dir) / schema.LOCK
        while True:
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as exc:
                raise RunError(f"{path}: cannot create the run lock: {exc.strerror}",
                               exit_code=exitcodes.IO_ERROR) from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise RunError(f"{Path(run_dir)}: another process (PID {holder}) is running "
                                   f"this run folder (run.lock is held); wait for it or stop "
                                   f"it first") from None
                raise RunError(f"{path}: cannot lock: {exc.strerror}") from exc
            try:  # the file we locked must still be the one at ``path`` (not unlinked meanwhile)
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        return cls(path, fd)

    @property
    def held(self) -> bool:
        return self._fd >= 0

    def release(self) -> None:
        """Remove ``run.lock`` and drop the lock (idempotent)."""
        if self._fd < 0:
            return
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = -1


class RunStore:
    """One run folder: create it, write into it atomically, journal the steps, resume it."""

    def __init__(self, root: Path, manifest: dict[str, Any]) -> None:
        self.root = Path(root)
        self.manifest = manifest
        #: the run folder's OS lock while this process runs it (:class:`RunLock`)
        self.lock: RunLock | None = None
        #: sha256 of every file written by this process, by relative path (for the journal)
        self._hashes: dict[str, str] = {}

    # --- life cycle ---------------------------------------------------------------------------
    @classmethod
    def create(cls, out_dir: str | Path, *, name: str, kind: str, recipe_text: str,
               calibration: dict[str, Any], stage: dict[str, Any] | None,
               camera: dict[str, Any], operator: str | None = None,
               started: datetime | None = None, lock_run: bool = False) -> RunStore:
        """Create ``out_dir/<YYYYmmddTHHMMSSZ>_<name>/`` with recipe, calibration and manifest.

        ``lock_run``: take the folder's :class:`RunLock` right after creating it (``.lock``).
        """
        started = started or datetime.now(UTC)
        stamp = started.strftime(schema.STAMP_FORMAT)
        out_dir = Path(out_dir)
        blocker = next((p for p in (out_dir, *out_dir.parents) if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise RunError(f"cannot create the output folder {out_dir}: {blocker} is a file, "
                           f"not a folder")
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunError(f"cannot create the output folder {out_dir}: {exc.strerror}",
                           exit_code=exitcodes.IO_ERROR) from exc
        run_id, suffix = f"{stamp}_{name}", 1
        while True:
            root = out_dir / run_id
            try:
                root.mkdir()
                break
            except FileExistsError:
                suffix += 1
                run_id = f"{stamp}_{name}-{suffix}"
        lock = RunLock.acquire(root) if lock_run else None
        try:
            return cls._populate(root, run_id, lock, name=name, kind=kind,
                                 recipe_text=recipe_text, calibration=calibration, stage=stage,
                                 camera=camera, operator=operator, started=started)
        except BaseException:  # nothing measured yet: leave no half-made folder behind
            import shutil

            if lock is not None:
                lock.release()
            shutil.rmtree(root, ignore_errors=True)
            raise

    @classmethod
    def _populate(cls, root: Path, run_id: str, lock: RunLock | None, *, name: str, kind: str,
                  recipe_text: str, calibration: dict[str, Any], stage: dict[str, Any] | None,
                  camera: dict[str, Any], operator: str | None, started: datetime) -> RunStore:
        recipe_bytes = recipe_text.encode("utf-8")
        atomic_write_bytes(root / schema.RECIPE, recipe_bytes)
        calib_text = runformat.json_bytes(calibration)
        atomic_write_bytes(root / schema.CALIBRATION, calib_text)
        created = (calibration.get("metadata") or {}).get("created_utc")
        manifest = runformat.ManifestHeader(
            run_id=run_id, software_version=__version__,
            recipe=runformat.RecipeRef(name=name, kind=kind, file=schema.RECIPE,
                                       sha256=sha256_bytes(recipe_bytes)),
            calibration=runformat.CalibrationRef(file=schema.CALIBRATION,
                                                 sha256=sha256_bytes(calib_text),
                                                 created_utc=created),
            stage=stage, camera=camera, operator=operator,
            started_utc=started.strftime(schema.UTC_FORMAT)).to_dict()
        for sub in schema.FOLDERS:
            (root / sub).mkdir()
        store = cls(root, manifest)
        store.lock = lock
        store.save()
        return store

    @classmethod
    def open(cls, run_dir: str | Path) -> RunStore:
        """Open an existing run folder (to resume it or to analyse it again)."""
        root = Path(run_dir)
        path = root / schema.MANIFEST
        try:
            manifest = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError as exc:
            raise RunError(f"{root} is not a run folder (no manifest.json)") from exc
        except (OSError, json.JSONDecodeError) as exc:
            raise RunError(f"{path}: cannot read the manifest: {exc}") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
            found = manifest.get("format") if isinstance(manifest, dict) else manifest
            raise RunError(f"{path}: format {found!r} is not {MANIFEST_FORMAT!r}")
        check_manifest(manifest, path)
        recipe = root / schema.RECIPE
        if not recipe.is_file():
            raise RunError(f"{root}: {schema.RECIPE} is missing")
        if sha256_bytes(recipe.read_bytes()) != manifest["recipe"]["sha256"]:
            raise RunError(f"{recipe}: changed since the run started (sha256 differs from "
                           f"manifest.json); a resumed run must use the exact recipe")
        return cls(root, manifest)

    def save(self) -> None:
        """Write ``manifest.json`` atomically."""
        atomic_write_json(self.root / schema.MANIFEST, self.manifest)

    @property
    def run_id(self) -> str:
        return str(self.manifest["run_id"])

    @property
    def status(self) -> str:
        return str(self.manifest["status"])

    def set_status(self, status: str, error: str | None = None) -> None:
        """Record the run's status (and end time when it stops)."""
        if status not in STATUSES:
            raise ValueError(f"status {status!r} is not one of {STATUSES}")
        self.manifest["status"] = status
        self.manifest["error"] = error
        self.manifest["ended_utc"] = None if status == "running" else utc_now()
        self.save()

    def mark_resumed(self) -> None:
        self.manifest.setdefault("resumed_utc", []).append(utc_now())
        self.set_status("running")

    # --- the journal ----------------------------------------------------------------------------
    @property
    def completed_steps(self) -> set[int]:
        return {int(entry["index"]) for entry in self.manifest["steps"]}

    def journal(self, entry: dict[str, Any]) -> None:
        """Append one completed step's entry and write the manifest (atomically)."""
        entry = {**entry, "completed_utc": utc_now()}
        entry["sha256"] = {f: self._hashes.get(f) or sha256_file(self.path(f))
                           for f in step_files(entry)}
        steps = [s for s in self.manifest["steps"] if s["index"] != entry["index"]]
        steps.append(entry)
        steps.sort(key=lambda s: s["index"])
        self.manifest["steps"] = steps
        self.save()

    # --- files --------------------------------------------------------------------------------
    def path(self, relative: str) -> Path:
        return self.root / relative

    def _write(self, relative: str, data: bytes) -> str:
        atomic_write_bytes(self.path(relative), data)
        self._hashes[relative] = sha256_bytes(data)
        return relative

    def verify_steps(self) -> list[tuple[int, str, str]]:
        """Check every journalled file: ``(step, file, problem)`` for each missing or changed.

        A file is ``missing`` or ``changed`` (its sha256 differs from the journal's); entries
        written before the journal held hashes are checked for existence only.
        """
        problems = []
        for entry in self.manifest["steps"]:
            hashes = entry.get("sha256") if isinstance(entry.get("sha256"), dict) else {}
            for relative in step_files(entry):
                path = self.path(relative)
                if not path.is_file():
                    problems.append((int(entry["index"]), relative, "missing"))
                elif hashes.get(relative) and sha256_file(path) != hashes[relative]:
                    problems.append((int(entry["index"]), relative, "changed"))
        return problems

    def forget_steps(self, indices: set[int]) -> None:
        """Drop steps from the journal (so a resume redoes them) and write the manifest."""
        self.manifest["steps"] = [s for s in self.manifest["steps"]
                                  if int(s["index"]) not in indices]
        self.save()

    def write_frame(self, step: int, frame: int, image: np.ndarray, *,
                    bit_depth: int | None = None) -> str:
        """Save a raw frame losslessly (16-bit or 8-bit PNG); returns its relative path.

        ``bit_depth`` (the camera's declared significant bits, e.g. 12 for the virtual rig) is
        written into the PNG's ``sBIT`` chunk, where :func:`ocfn.io.read_image` finds it.
        """
        if image.dtype not in (np.uint8, np.uint16):
            raise RunError(f"step {step} frame {frame}: raw frames must be uint8 or uint16, "
                           f"got {image.dtype}")
        relative = schema.frame_file(step, frame)
        data = runformat.encode_image(image, ".png", error=RunError)
        if bit_depth is not None:
            from ocfn.image import add_png_sbit

            data = add_png_sbit(data, int(bit_depth))
        return self._write(relative, data)

    def write_float(self, relative: str, image: np.ndarray) -> str:
        """Save a float32 map as TIFF (NaN preserved); returns ``relative``."""
        return self._write(relative, runformat.encode_image(np.asarray(image, dtype=np.float32),
                                                            ".tiff", error=RunError))

    def write_mask(self, step: int, name: str, mask: np.ndarray) -> str:
        return self._write(schema.mask_file(step, name), runformat.encode_image(
            np.where(mask, 255, 0).astype(np.uint8), ".png", error=RunError))

    def write_json(self, relative: str, obj: Any) -> str:
        return self._write(relative, runformat.json_bytes(obj))

    def write_results(self, table) -> list[str]:
        """Write ``results.csv`` (and ``results.parquet`` where pyarrow is installed)."""
        written = []
        atomic_write_bytes(self.path(schema.RESULTS_CSV),
                           table.to_csv(index=False, float_format="%.9g").encode("utf-8"))
        written.append(schema.RESULTS_CSV)
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            return written
        import io

        buffer = io.BytesIO()
        table.to_parquet(buffer, index=False)
        atomic_write_bytes(self.path(schema.RESULTS_PARQUET), buffer.getvalue())
        written.append(schema.RESULTS_PARQUET)
        return written


def check_manifest(manifest: dict[str, Any], path: Path) -> None:
    """Refuse a manifest whose journal (``steps``) was broken by hand, naming the entry."""
    runformat.parse_steps(manifest, path, error=RunError)
    for key in ("recipe", "calibration"):
        if not isinstance(manifest.get(key), dict):
            raise RunError(f"{path}: '{key}' must be an object with 'file' and 'sha256'")
    if not isinstance(manifest["recipe"].get("sha256"), str):
        raise RunError(f"{path}: recipe.sha256 is missing")


def read_float(path: str | Path) -> np.ndarray:
    """Read a float32 TIFF written by :meth:`RunStore.write_float`."""
    return runformat.read_float_tiff(path, error=RunError)


def read_frame(path: str | Path) -> np.ndarray:
    """Read a raw frame written by :meth:`RunStore.write_frame` (dtype and channels kept)."""
    return runformat.read_frame(path, error=RunError)


__all__ = ["RunLock", "RunStore", "atomic_write_bytes", "atomic_write_json", "check_manifest",
           "read_float", "read_frame", "sha256_file", "step_files", "utc_now"]
