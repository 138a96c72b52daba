"""Motorized stage: the Thorlabs APT protocol, a KDC101 driver and a simulated controller.

>>> from stage import open_stage
>>> with open_stage("sim://?time_scale=50") as stage:
...     stage.home()
...     round(stage.move_absolute(1.25), 4)
1.25

The names below are loaded on first use (PEP 562), so that ``stage.cli`` builds its parser
without importing the protocol and the driver.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stage.api import DeviceInfo, Stage, StageStatus
    from stage.connection import LinkStats
    from stage.errors import (
        ConnectionLostError,
        DeviceError,
        LimitError,
        MotionError,
        ProtocolError,
        StageError,
        StageTimeoutError,
    )
    from stage.kdc101 import KDC101, open_stage
    from stage.units import ACTUATORS, ActuatorProfile

__all__ = [
    "ACTUATORS",
    "KDC101",
    "ActuatorProfile",
    "ConnectionLostError",
    "DeviceError",
    "DeviceInfo",
    "LimitError",
    "LinkStats",
    "MotionError",
    "ProtocolError",
    "Stage",
    "StageError",
    "StageStatus",
    "StageTimeoutError",
    "open_stage",
]

#: exported name -> module that defines it
_LAZY: dict[str, str] = {
    "DeviceInfo": "stage.api",
    "Stage": "stage.api",
    "StageStatus": "stage.api",
    "LinkStats": "stage.connection",
    "ConnectionLostError": "stage.errors",
    "DeviceError": "stage.errors",
    "LimitError": "stage.errors",
    "MotionError": "stage.errors",
    "ProtocolError": "stage.errors",
    "StageError": "stage.errors",
    "StageTimeoutError": "stage.errors",
    "KDC101": "stage.kdc101",
    "open_stage": "stage.kdc101",
    "ACTUATORS": "stage.units",
    "ActuatorProfile": "stage.units",
}


def __getattr__(name: str) -> Any:
    """Import one of ``__all__`` on first access."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'stage' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
