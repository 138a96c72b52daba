"""Motion profiles of the simulated actuator: a trapezoidal move and a profiled (decelerating) stop.

A move of distance ``d`` from rest to rest at acceleration ``a`` and velocity limit ``v``:

- ramp time ``ta = vp / a`` where the peak velocity is ``vp = min(v, sqrt(d·a))``; a move shorter
  than ``v²/a`` never reaches ``v`` and its profile is a triangle;
- the ramps cover ``vp·ta`` together (``½·a·ta²`` each), the cruise the rest at ``vp`` for
  ``tc = (d − vp·ta) / vp``; the move lasts ``T = 2·ta + tc``;
- distance travelled at time ``τ``: ``½·a·τ²`` while ramping up, ``½·a·ta² + vp·(τ − ta)`` while
  cruising, ``d − ½·a·(T − τ)²`` while ramping down.

A move may be told to halt early after ``halt_mm`` (a limit switch or a stall); it then ends, or
for a stall freezes, at the time that distance is reached.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class Trapezoid:
    """A rest-to-rest move from ``x0`` to ``x1`` (mm) starting at time ``t0`` (s)."""

    t0: float
    x0: float
    x1: float
    v: float
    a: float
    halt_mm: float | None = None  #: distance along the path after which motion halts early

    def __post_init__(self) -> None:
        d = abs(self.x1 - self.x0)
        self.sign = 1.0 if self.x1 >= self.x0 else -1.0
        self.d = d
        self.vp = min(self.v, math.sqrt(d * self.a))
        self.ta = self.vp / self.a if self.vp > 0 else 0.0
        self.tc = (d - self.vp * self.ta) / self.vp if self.vp > 0 else 0.0
        self.duration = 2 * self.ta + self.tc
        if self.halt_mm is not None:
            self.halt_mm = min(max(self.halt_mm, 0.0), d)
            self.halt_time = self._time_at(self.halt_mm)
        else:
            self.halt_time = self.duration

    def _dist(self, tau: float) -> float:
        tau = min(max(tau, 0.0), self.duration)
        if tau < self.ta:
            return 0.5 * self.a * tau * tau
        if tau < self.ta + self.tc:
            return 0.5 * self.a * self.ta**2 + self.vp * (tau - self.ta)
        rest = self.duration - tau
        return self.d - 0.5 * self.a * rest * rest

    def _speed(self, tau: float) -> float:
        if tau <= 0 or tau >= self.duration:
            return 0.0
        if tau < self.ta:
            return self.a * tau
        if tau < self.ta + self.tc:
            return self.vp
        return self.a * (self.duration - tau)

    def _time_at(self, dist: float) -> float:
        lo, hi = 0.0, self.duration
        for _ in range(60):  # the distance is monotonic in time: bisect
            mid = 0.5 * (lo + hi)
            if self._dist(mid) < dist:
                lo = mid
            else:
                hi = mid
        return hi

    @property
    def end_time(self) -> float:
        """When the motion ends (early for a halted move)."""
        return self.t0 + self.halt_time

    def position(self, t: float) -> float:
        tau = min(t - self.t0, self.halt_time)
        return self.x0 + self.sign * self._dist(tau)

    def velocity(self, t: float) -> float:
        tau = t - self.t0
        if tau >= self.halt_time:
            return 0.0
        return self.sign * self._speed(tau)


@dataclass
class Deceleration:
    """A profiled stop: from ``x0`` at velocity ``v0`` (signed mm/s) down to rest at ``a``."""

    t0: float
    x0: float
    v0: float
    a: float

    def __post_init__(self) -> None:
        self.duration = abs(self.v0) / self.a
        self.x1 = self.position(self.t0 + self.duration)
        self.halt_mm = None

    @property
    def end_time(self) -> float:
        return self.t0 + self.duration

    def position(self, t: float) -> float:
        tau = min(max(t - self.t0, 0.0), self.duration)
        sign = 1.0 if self.v0 >= 0 else -1.0
        return self.x0 + self.v0 * tau - sign * 0.5 * self.a * tau * tau

    def velocity(self, t: float) -> float:
        tau = min(max(t - self.t0, 0.0), self.duration)
        sign = 1.0 if self.v0 >= 0 else -1.0
        return self.v0 - sign * self.a * tau


__all__ = ["Deceleration", "Trapezoid"]
