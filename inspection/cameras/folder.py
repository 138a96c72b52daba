"""Replay of recorded raw frames from a folder, one file per capture, in name order."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from inspection.cameras.base import CameraBase, Capture, utc_timestamp
from inspection.errors import CameraError

#: file name patterns replayed by default: every frame file ``ocfn depth`` reads
#: (:data:`ocfn.io.FRAME_SUFFIXES`: 8/16-bit PNG and TIFF, JPEG), in any case
DEFAULT_PATTERNS = ("*",)


def _natural_key(path: Path) -> list:
    """``frame2`` before ``frame10``: digit runs compare as numbers."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", path.name)]


class FolderCamera(CameraBase):
    """Replays the frames of a folder (a run's ``frames/`` folder, or any recording).

    Frames are taken in natural name order (``f2`` before ``f10``). A sidecar ``NAME.json``
    next to a frame, if present, supplies its metadata (``exposure_ms``, ``gain``...).

    Parameters
    ----------
    path : str or Path
        The folder.
    pattern : str, optional
        A glob (``"step*_f00.png"``); by default every frame file (PNG, TIFF, JPEG).
    loop : bool
        Start again at the first frame after the last one instead of raising.
    """

    def __init__(self, path: str | Path, *, pattern: str | None = None, loop: bool = False) -> None:
        super().__init__()
        self.path = Path(path)
        if not self.path.is_dir():
            raise CameraError(f"replay folder {str(self.path)!r} does not exist or is not a folder")
        patterns = (pattern,) if pattern else DEFAULT_PATTERNS
        from ocfn.io import is_frame_file

        files = {p for pat in patterns for p in self.path.glob(pat)
                 if p.is_file() and is_frame_file(p)}
        self.files = sorted(files, key=_natural_key)
        if not self.files:
            from ocfn.io import FRAME_SUFFIXES

            raise CameraError(f"replay folder {str(self.path)!r} holds no frames matching "
                              f"{', '.join(patterns)} with a suffix among "
                              f"{', '.join(FRAME_SUFFIXES)}")
        self.pattern = pattern
        self.loop = bool(loop)
        self._next = 0

    def __len__(self) -> int:
        return len(self.files)

    def capture(self, *, seed: int | None = None, pose: int | None = None) -> Capture:
        """Read the next frame; raises :class:`CameraError` once all have been replayed.

        A replayed frame has no noise to seed and no pose to choose: ``seed`` and ``pose``
        are ignored.
        """
        from ocfn.errors import FrameError
        from ocfn.io import read_image

        self._check_open()
        if self._next >= len(self.files):
            if not self.loop:
                raise CameraError(f"replay folder {str(self.path)!r} is exhausted: all "
                                  f"{len(self.files)} frames have been replayed")
            self._next = 0
        file = self.files[self._next]
        self._next += 1
        try:
            read = read_image(file)
        except FrameError as exc:
            raise CameraError(f"replay frame {file.name}: {exc}") from exc
        frame = read.image
        meta: dict[str, Any] = {"exposure_ms": None, "gain": None}
        if read.bit_depth is not None:
            meta["bit_depth"] = read.bit_depth
        if read.lossy:
            meta["lossy_compression"] = read.warnings[0]
        sidecar = file.with_suffix(".json")
        if sidecar.is_file():
            try:
                meta.update(json.loads(sidecar.read_text(encoding="utf-8")))
            except (OSError, json.JSONDecodeError) as exc:
                raise CameraError(f"replay metadata {sidecar.name}: cannot read it ({exc})") \
                    from exc
        self.frame_count += 1
        meta.setdefault("timestamp_utc", utc_timestamp())
        meta.update({"frame_count": self.frame_count, "source": file.name})
        return Capture(frame, meta)

    def identity(self) -> dict[str, Any]:
        return {"type": "folder", "path": str(self.path), "pattern": self.pattern,
                "frames": len(self.files), "loop": self.loop}
