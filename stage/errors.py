"""Errors raised by the stage package. Every message says what was asked, what happened, in mm."""

from __future__ import annotations


class StageError(Exception):
    """Base class of every error the ``stage`` package raises on purpose."""


class LimitError(StageError, ValueError):
    """A target lies outside the stage's travel; raised before anything is sent."""


class StageTimeoutError(StageError, TimeoutError):
    """A bounded wait ran out; the message names what was awaited and for how long."""


class ProtocolError(StageError):
    """The controller sent something that breaks the APT protocol (or nothing decodable)."""


class ConnectionLostError(StageError, ConnectionError):
    """The link to the controller is gone (port closed, cable pulled, simulator stopped)."""


class DeviceError(StageError):
    """The controller reported a fault (HW_RESPONSE or HW_RICHRESPONSE)."""


class MotionError(StageError):
    """A move ended away from its target: a limit switch, a motion error, or a lost position."""


__all__ = [
    "ConnectionLostError",
    "DeviceError",
    "LimitError",
    "MotionError",
    "ProtocolError",
    "StageError",
    "StageTimeoutError",
]
