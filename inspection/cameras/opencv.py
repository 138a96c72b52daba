"""A real camera through OpenCV's ``VideoCapture`` (USB/UVC device index, or a video path)."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from inspection.cameras.base import CameraBase, Capture, utc_timestamp
from inspection.errors import CameraError

log = logging.getLogger(__name__)


class OpenCVCamera(CameraBase):
    """A monochrome camera read with ``cv2.VideoCapture``.

    Parameters
    ----------
    device : int or str
        Device index (``0``) or a path/URL OpenCV can open (a video file, ``/dev/video0``).
    exposure_ms, gain : float, optional
        Applied with ``CAP_PROP_EXPOSURE`` / ``CAP_PROP_GAIN`` where the device supports them;
        what the device reports back is recorded in the metadata (``None`` if it cannot tell).
        OpenCV hands the exposure value to the driver unconverted and its unit is the
        backend's (V4L2: steps of 100 µs, DirectShow: log2 seconds), so ``exposure_ms`` is
        converted for V4L2 (× 10) and passed as is elsewhere; check the recorded value.
    average : int
        Number of consecutive frames averaged into one capture (reduces noise by √N).
    bit_depth : int
        8 or 16: frames are converted to single-channel ``uint8`` or ``uint16``. 16-bit asks
        the driver for raw frames (``CAP_PROP_CONVERT_RGB = 0``) and keeps them as delivered.
    open_timeout_frames : int
        Frames tried after opening before the device is declared dead.
    """

    def __init__(self, device: int | str = 0, *, exposure_ms: float | None = None,
                 gain: float | None = None, average: int = 1, bit_depth: int = 8,
                 open_timeout_frames: int = 5) -> None:
        super().__init__()
        if isinstance(device, bool) or not isinstance(device, int | str):
            raise CameraError(f"camera device must be an index or a path, got {device!r}")
        if not isinstance(average, int) or average < 1:
            raise CameraError(f"camera average must be an integer >= 1, got {average!r}")
        if bit_depth not in (8, 16):
            raise CameraError(f"camera bit_depth must be 8 or 16, got {bit_depth!r}")
        if exposure_ms is not None and not exposure_ms > 0:
            raise CameraError(f"camera exposure_ms must be > 0, got {exposure_ms}")
        self.device = device
        self.average = average
        self.bit_depth = bit_depth
        self._requested = {"exposure_ms": exposure_ms, "gain": gain}
        self._timeout = max(1, int(open_timeout_frames))
        self._cap = None

    def open(self) -> OpenCVCamera:
        """Open the device and apply the settings; raises :class:`CameraError` if missing."""
        import cv2

        self._check_open()
        cap = cv2.VideoCapture(self.device)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"camera device {self.device!r} cannot be opened (is it "
                              "connected, and not in use by another program?)")
        backend = cap.getBackendName()
        if self.bit_depth == 16:
            _apply(cap, cv2.CAP_PROP_CONVERT_RGB, 0, "raw frames (CONVERT_RGB 0)")
        if self._requested["exposure_ms"] is not None:
            value = float(self._requested["exposure_ms"])
            if backend == "V4L2":
                _apply(cap, cv2.CAP_PROP_AUTO_EXPOSURE, 1, "manual exposure")  # V4L2 "manual"
                value *= 10.0  # V4L2 exposure_time_absolute counts 100 µs steps
            _apply(cap, cv2.CAP_PROP_EXPOSURE, value, "exposure")
        if self._requested["gain"] is not None:
            _apply(cap, cv2.CAP_PROP_GAIN, float(self._requested["gain"]), "gain")
        self._cap = cap
        log.info("camera %r opened (backend %s, %d-bit, average %d, requested %s)", self.device,
                 backend, self.bit_depth, self.average, self._requested)
        return self

    def __enter__(self) -> OpenCVCamera:
        return self.open() if self._cap is None else self

    def _read_one(self) -> np.ndarray:
        import cv2

        for attempt in range(1, self._timeout + 1):
            ok, frame = self._cap.read()
            if ok and frame is not None:
                break
            log.debug("camera %r: no frame on read %d of %d", self.device, attempt, self._timeout)
        else:
            raise CameraError(f"camera device {self.device!r} delivered no frame "
                              f"({self._timeout} tries)")
        if frame.ndim == 3:
            if frame.shape[2] in (1, 2):  # mono, or raw YUYV whose first channel is Y
                frame = frame[:, :, 0]
            elif frame.shape[2] == 4:
                frame = cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY)
            else:
                frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        return to_mono(frame, bit_depth=self.bit_depth)

    def capture(self, *, seed: int | None = None, pose: int | None = None) -> Capture:
        """Grab ``average`` frames and return their mean (rounded, in the frame's dtype).

        A real sensor's noise cannot be seeded nor its scene posed: ``seed`` and ``pose`` are
        ignored.
        """
        import cv2

        self._check_open()
        if self._cap is None:
            self.open()
        stamp = utc_timestamp()
        first = self._read_one()
        if self.average == 1:
            frame = first
        else:
            acc = first.astype(np.float64)
            for _ in range(self.average - 1):
                nxt = self._read_one()
                if nxt.shape != first.shape:
                    raise CameraError(f"camera frame size changed during averaging: "
                                      f"{first.shape} then {nxt.shape}")
                acc += nxt
            frame = np.rint(acc / self.average).astype(first.dtype)
        self.frame_count += 1
        meta = {
            "exposure_ms": _reported(self._cap.get(cv2.CAP_PROP_EXPOSURE) / self._exposure_unit(),
                                     self._requested["exposure_ms"]),
            "gain": _reported(self._cap.get(cv2.CAP_PROP_GAIN), self._requested["gain"]),
            "timestamp_utc": stamp,
            "frame_count": self.frame_count,
            "averaged_frames": self.average,
        }
        return Capture(frame, meta)

    def _exposure_unit(self) -> float:
        """Driver exposure units per ms (10 on V4L2, else 1: passed as is)."""
        return 10.0 if self._cap.getBackendName() == "V4L2" else 1.0

    def identity(self) -> dict[str, Any]:
        return {"type": "opencv", "device": self.device, "average": self.average,
                "bit_depth": self.bit_depth, **self._requested}

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
            log.debug("camera %r closed after %d capture(s)", self.device, self.frame_count)
        super().close()


def _apply(cap: Any, prop: int, value: float, what: str) -> None:
    """Set a capture property; a refusal is logged (what the device kept is in the metadata)."""
    if not cap.set(prop, value):
        log.info("the camera refused the %s setting (%g); see the recorded metadata",
                    what, value)


def _reported(value: float, requested: float | None) -> float | None:
    """What the driver reports for a property, else what was asked (``None`` if neither)."""
    if value not in (-1.0, 0.0):
        return float(value)
    return None if requested is None else float(requested)


def to_mono(frame: np.ndarray, *, bit_depth: int) -> np.ndarray:
    """A single-channel frame as ``uint8`` (bit_depth 8) or ``uint16`` (bit_depth 16).

    8-bit from 16-bit keeps the top byte; 16-bit from 8-bit keeps values as they are (the
    dtype records the container, not a rescaling).
    """
    arr = np.asarray(frame)
    if arr.ndim != 2:
        raise CameraError(f"expected a single-channel frame, got shape {arr.shape}")
    if bit_depth == 8:
        if arr.dtype == np.uint8:
            return arr
        if arr.dtype == np.uint16:
            return (arr >> 8).astype(np.uint8)
    elif bit_depth == 16:
        if arr.dtype in (np.uint8, np.uint16):
            return arr.astype(np.uint16)
    raise CameraError(f"unsupported frame dtype {arr.dtype} for bit_depth {bit_depth}")
