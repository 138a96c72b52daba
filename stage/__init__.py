"""Motorized stage: the Thorlabs APT protocol, a KDC101 driver and a simulated controller.

>>> from stage import open_stage
>>> with open_stage("sim://?time_scale=50") as stage:
...     stage.home()
...     round(stage.move_absolute(1.25), 4)
1.25
"""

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
