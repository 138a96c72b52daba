"""The camera interface every recipe captures through, and what a capture returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from types import TracebackType
from typing import TYPE_CHECKING, Any, Protocol, Self, runtime_checkable

import numpy as np

from inspection.errors import CameraError

if TYPE_CHECKING:
    from ocfn.calibration import Calibration


@dataclass(frozen=True)
class GroundTruth:
    """What the virtual rig knows about a frame.

    Attributes
    ----------
    depth_mm : ndarray, shape (H, W), float32
        Z in mm in the rectified left camera of the rig's calibration, on its pixel grid (the
        grid of ``ocfn`` depth maps); NaN where no surface is seen.
    labels : ndarray, shape (H, W), int16
        Which object each pixel sees, 0 where none.
    label_names : dict of int to str
        Object label of each id (``{1: "8", 2: "9", ...}``).
    """

    depth_mm: np.ndarray
    labels: np.ndarray
    label_names: dict[int, str] = field(default_factory=dict)

    def mask(self, label: str) -> np.ndarray:
        """Boolean mask of the pixels that see the object labelled ``label``."""
        ids = [i for i, name in self.label_names.items() if name == label]
        if not ids:
            raise CameraError(f"no object labelled {label!r}; labels are "
                              f"{sorted(self.label_names.values())}")
        return np.isin(self.labels, ids)


@dataclass(frozen=True)
class Capture:
    """One capture: the whole raw sensor frame and how it was taken.

    ``frame`` is (H, W) uint16 holding 12-bit data (or uint8 from an 8-bit camera) with both
    views side by side; ``metadata`` holds at least ``exposure_ms``, ``gain``,
    ``timestamp_utc`` (ISO 8601) and ``frame_count``; ``truth`` is set by the virtual rig only.
    """

    frame: np.ndarray
    metadata: dict[str, Any]
    truth: GroundTruth | None = None


def utc_timestamp() -> str:
    """The current UTC time as ISO 8601 with a ``Z`` suffix (millisecond precision)."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@runtime_checkable
class Camera(Protocol):
    """A source of raw frames. Use it as a context manager: ``with open_camera(spec) as cam``.

    This is all the runner and ``ocfn run`` use of a camera (contracts §3): the virtual rig, the
    folder camera and the OpenCV camera each satisfy it (``tests/inspection/test_cameras.py``).
    """

    @property
    def calibration(self) -> Calibration | None:
        """The calibration the camera knows of itself (the virtual rig's exact geometry), or
        None when it must come from a file (a recipe's ``rig.calibration``)."""
        ...

    def capture(self, *, seed: int | None = None, pose: int | None = None) -> Capture:
        """Take one frame (or the average of the configured number of frames).

        ``seed`` draws the frame's noise from its own generator and ``pose`` shows that
        calibration pose, so that a resumed run reproduces its frames; a real camera has
        neither to choose and ignores both.
        """
        ...

    def identity(self) -> dict[str, Any]:
        """What the run manifest records about this camera (type and settings)."""
        ...

    def close(self) -> None:
        """Release the device; further captures raise :class:`CameraError`."""
        ...

    def __enter__(self) -> Camera: ...

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None: ...


class CameraBase:
    """Shared lifecycle of the cameras: context manager, closed state, frame counter."""

    def __init__(self) -> None:
        self._closed = False
        self.frame_count = 0

    @property
    def calibration(self) -> Calibration | None:
        """None: a real camera's calibration is read from the recipe's calibration file."""
        return None

    def _check_open(self) -> None:
        if self._closed:
            raise CameraError(f"{type(self).__name__} is closed")

    def close(self) -> None:
        self._closed = True

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
