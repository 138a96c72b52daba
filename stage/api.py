"""The public face of a stage: the :class:`Stage` protocol and the values it returns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from stage.messages import BIT, MOVING_MASK, status_flags


@dataclass(frozen=True)
class DeviceInfo:
    """Who the controller says it is, and what it drives."""

    model: str  #: e.g. ``"KDC101"``
    serial: str  #: e.g. ``"27000001"`` (KDC101 serial numbers start with 27)
    firmware: str  #: ``"major.interim.minor"``
    actuator: str  #: the actuator profile in use, e.g. ``"Z925"``
    travel_mm: tuple[float, float]  #: usable travel of the position counter, mm


@dataclass(frozen=True)
class StageStatus:
    """One status reading: position from the counter, velocity, and the status bits."""

    position_mm: float
    velocity_mm_s: float
    bits: int

    @property
    def flags(self) -> tuple[str, ...]:
        """Names of the set status bits (see :data:`stage.messages.STATUS_BITS`)."""
        return status_flags(self.bits)

    @property
    def moving(self) -> bool:
        return bool(self.bits & MOVING_MASK)

    @property
    def homed(self) -> bool:
        return bool(self.bits & BIT["homed"])

    @property
    def homing(self) -> bool:
        return bool(self.bits & BIT["homing"])

    @property
    def enabled(self) -> bool:
        return bool(self.bits & BIT["enabled"])

    @property
    def at_limit(self) -> bool:
        return bool(self.bits & (BIT["limit_reverse"] | BIT["limit_forward"]))

    @property
    def fault(self) -> bool:
        return bool(self.bits & (BIT["motion_error"] | BIT["instrument_error"]))


@runtime_checkable
class Stage(Protocol):
    """What the runner and the virtual rig use of a motorized stage (positions in mm)."""

    travel_mm: tuple[float, float]

    def identify(self) -> DeviceInfo: ...

    def home(self) -> None: ...

    def move_absolute(self, position_mm: float) -> float: ...

    def move_relative(self, distance_mm: float) -> float: ...

    def position(self) -> float: ...

    def stop(self, immediate: bool = True) -> None: ...

    def status(self) -> StageStatus: ...

    def close(self) -> None: ...


__all__ = ["DeviceInfo", "Stage", "StageStatus"]
