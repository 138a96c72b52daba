"""Actuator profiles and the conversion between millimetres and KDC101 (brushed DC) APT units.

For a KDC101 the document gives, with ``c`` the encoder counts per mm and ``T = 2048 / 6e6`` s
the servo sample interval:

- position     = c × mm
- velocity     = c × T × 65536 × mm/s
- acceleration = c × T² × 65536 × mm/s²

rounded to the nearest integer. For the Z8xx and Z9xx actuators ``c`` = 34 554.96 counts/mm
(512 counts per motor revolution × ~67.49:1 gearbox, 1 mm lead screw): one count is 28.94 nm,
1 mm/s is 772 981.37 velocity units and 1 mm/s² is 263.844 acceleration units. (The 2015
document still lists 34 304 for the Z8xx, which is 0.73 % off.)

>>> round(Z925.counts_per_mm * 1.0)
34555
>>> velocity_to_apt(1.0, Z925)
772981
>>> acceleration_to_apt(1.0, Z925)
264
"""

from __future__ import annotations

from dataclasses import dataclass

from stage.errors import StageError

SERVO_PERIOD_S = 2048 / 6e6  #: T, the KDC101 servo sample interval
_SCALE = 65536
Z_COUNTS_PER_MM = 34_554.96  #: Z8xx and Z9xx actuators


@dataclass(frozen=True)
class ActuatorProfile:
    """One actuator: its encoder scale, travel, speed limit and sensible default profile."""

    name: str
    counts_per_mm: float
    travel_mm: float
    max_velocity_mm_s: float
    velocity_mm_s: float  #: default move velocity
    acceleration_mm_s2: float  #: default move acceleration
    home_velocity_mm_s: float
    home_offset_mm: float  #: distance from the reverse limit switch to the home position

    @property
    def nm_per_count(self) -> float:
        return 1e6 / self.counts_per_mm


def _z(name: str, travel: float) -> ActuatorProfile:
    return ActuatorProfile(name, Z_COUNTS_PER_MM, travel, max_velocity_mm_s=2.6,
                           velocity_mm_s=2.3, acceleration_mm_s2=1.5, home_velocity_mm_s=1.0,
                           home_offset_mm=0.3)


#: the profiles known by name (Z8xx and Z9xx share the encoder and gearbox)
ACTUATORS: dict[str, ActuatorProfile] = {
    p.name: p
    for p in (_z("Z906", 6.0), _z("Z912", 12.0), _z("Z925", 25.0),
              _z("Z806", 6.0), _z("Z812", 12.0), _z("Z825", 25.0))
}
Z925 = ACTUATORS["Z925"]


def get_actuator(name: str | ActuatorProfile) -> ActuatorProfile:
    """The profile called ``name`` (case-insensitive), or the profile itself if given one."""
    if isinstance(name, ActuatorProfile):
        return name
    try:
        return ACTUATORS[str(name).upper()]
    except KeyError:
        raise StageError(
            f"unknown actuator {name!r}; known actuators: {', '.join(ACTUATORS)}"
        ) from None


def mm_to_counts(position_mm: float, profile: ActuatorProfile = Z925) -> int:
    """Encoder counts for a position or distance in mm (nearest count)."""
    return round(position_mm * profile.counts_per_mm)


def counts_to_mm(counts: int, profile: ActuatorProfile = Z925) -> float:
    """Millimetres for a number of encoder counts."""
    return counts / profile.counts_per_mm


def velocity_to_apt(velocity_mm_s: float, profile: ActuatorProfile = Z925) -> int:
    """APT velocity units for a velocity in mm/s (c × T × 65536 × v)."""
    return round(velocity_mm_s * profile.counts_per_mm * SERVO_PERIOD_S * _SCALE)


def velocity_from_apt(value: int, profile: ActuatorProfile = Z925) -> float:
    """mm/s for an APT velocity."""
    return value / (profile.counts_per_mm * SERVO_PERIOD_S * _SCALE)


def acceleration_to_apt(acceleration_mm_s2: float, profile: ActuatorProfile = Z925) -> int:
    """APT acceleration units for an acceleration in mm/s² (c × T² × 65536 × a)."""
    return round(acceleration_mm_s2 * profile.counts_per_mm * SERVO_PERIOD_S**2 * _SCALE)


def acceleration_from_apt(value: int, profile: ActuatorProfile = Z925) -> float:
    """mm/s² for an APT acceleration."""
    return value / (profile.counts_per_mm * SERVO_PERIOD_S**2 * _SCALE)


def status_velocity(velocity_mm_s: float, profile: ActuatorProfile = Z925) -> int:
    """The i16 velocity of a DC status packet: the APT velocity / 65536 (c × T × v), clipped."""
    value = round(velocity_mm_s * profile.counts_per_mm * SERVO_PERIOD_S)
    return max(-32768, min(32767, value))


def status_velocity_to_mm_s(value: int, profile: ActuatorProfile = Z925) -> float:
    """mm/s for the velocity field of a DC status packet (inverse of :func:`status_velocity`)."""
    return value / (profile.counts_per_mm * SERVO_PERIOD_S)


def move_duration_s(distance_mm: float, velocity_mm_s: float, acceleration_mm_s2: float) -> float:
    """Time of a trapezoidal move of ``distance_mm`` starting and ending at rest.

    The profile accelerates at ``a`` to ``v``, cruises, and decelerates at ``a``. Ramping up and
    down covers ``v²/a``; a shorter move is a triangle peaking at ``sqrt(d·a)`` and lasts
    ``2·sqrt(d/a)``; a longer one lasts ``d/v + v/a``.
    """
    d = abs(distance_mm)
    if velocity_mm_s <= 0 or acceleration_mm_s2 <= 0:
        raise StageError(
            f"velocity and acceleration must be > 0, got {velocity_mm_s} mm/s and "
            f"{acceleration_mm_s2} mm/s²"
        )
    if d * acceleration_mm_s2 <= velocity_mm_s**2:
        return 2.0 * (d / acceleration_mm_s2) ** 0.5
    return d / velocity_mm_s + velocity_mm_s / acceleration_mm_s2


__all__ = [
    "ACTUATORS", "SERVO_PERIOD_S", "Z925", "Z_COUNTS_PER_MM", "ActuatorProfile",
    "acceleration_from_apt", "acceleration_to_apt", "counts_to_mm", "get_actuator",
    "mm_to_counts", "move_duration_s", "status_velocity", "status_velocity_to_mm_s",
    "velocity_from_apt", "velocity_to_apt",
]
