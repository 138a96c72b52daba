"""The KDC101 driver: a Thorlabs K-Cube brushed-DC controller with a Z8/Z9-series actuator.

Every operation is serialised by one lock (except :meth:`KDC101.stop`, which must be able to
interrupt a move from another thread) and every wait is bounded. The driver is built in three
layers: :mod:`stage.session` (settings, the connection, requests, stop), :mod:`stage.moves`
(moves and homing, with resends) and this module (identification, status, the channel and the
velocity profile, and :func:`open_stage`).
"""

from __future__ import annotations

from typing import Any

import stage.messages as m
from stage.api import DeviceInfo, StageStatus
from stage.errors import StageError
from stage.messages import MsgId
from stage.moves import MotionCommands
from stage.transport import open_transport
from stage.units import (
    ActuatorProfile,
    acceleration_to_apt,
    get_actuator,
    status_velocity_to_mm_s,
    velocity_to_apt,
)


class KDC101(MotionCommands):
    """A KDC101 over any :mod:`stage.transport`; satisfies the :class:`stage.api.Stage` protocol.

    The parameters are those of :class:`stage.session.KDC101Session`; :attr:`link_stats`
    counts what the link cost (frames sent, resends, resynchronisations).
    """

    def identify(self) -> DeviceInfo:
        """Model, serial number and firmware from HW_GET_INFO, with the actuator and travel."""
        with self._lock:
            self.conn.raise_pending_fault()
            frame = self._request(m.command(MsgId.HW_REQ_INFO), MsgId.HW_GET_INFO,
                                  "the hardware information")
            info = m.unpack_info(frame.data or b"")
            return DeviceInfo(info.model, str(info.serial), info.firmware_text,
                              self.profile.name, self.travel_mm)

    def position(self) -> float:
        """Position in mm from the position counter."""
        with self._lock:
            self.conn.raise_pending_fault()
            return self._mm(self._position_counts())

    def status(self) -> StageStatus:
        """Position, velocity and status bits (MOT_GET_DCSTATUSUPDATE)."""
        with self._lock:
            self.conn.raise_pending_fault()
            st = self._status()
            velocity = status_velocity_to_mm_s(st.velocity, self.profile)
            return StageStatus(self._mm(st.position), velocity, st.bits)

    def enable(self, enabled: bool = True) -> None:
        """Enable (or disable) the motor channel, and check that the controller did."""
        with self._lock:
            self.conn.raise_pending_fault()
            self.conn.send(m.command(MsgId.MOD_SET_CHANENABLESTATE, m.CHANNEL,
                                     1 if enabled else 2))
            frame = self._request(m.command(MsgId.MOD_REQ_CHANENABLESTATE, m.CHANNEL),
                                  MsgId.MOD_GET_CHANENABLESTATE, "the channel enable state")
            if (frame.param2 == 1) != enabled:
                raise StageError(f"the controller did not {'en' if enabled else 'dis'}able "
                                 f"channel 1 (state {frame.param2})")

    def set_velocity_params(self, velocity_mm_s: float,
                            acceleration_mm_s2: float) -> tuple[float, float]:
        """Set the move velocity (mm/s) and acceleration (mm/s²); returns them as read back."""
        vmax = self.profile.max_velocity_mm_s
        if not 0 < velocity_mm_s <= vmax:
            raise StageError(f"velocity {velocity_mm_s} mm/s must be within (0, {vmax}] mm/s "
                             f"for the {self.profile.name}")
        if not 0 < acceleration_mm_s2 <= 20:
            raise StageError(f"acceleration {acceleration_mm_s2} mm/s² must be within (0, 20]")
        params = m.VelParams(0, acceleration_to_apt(acceleration_mm_s2, self.profile),
                             velocity_to_apt(velocity_mm_s, self.profile))
        with self._lock:
            self.conn.send(m.command(MsgId.MOT_SET_VELPARAMS, data=m.pack_velparams(params)))
            v, a = self.velocity_params()
            if abs(v - velocity_mm_s) > 1e-3 or abs(a - acceleration_mm_s2) > 1e-2:
                raise StageError(f"the controller kept {v:.4f} mm/s and {a:.4f} mm/s² instead "
                                 f"of {velocity_mm_s} mm/s and {acceleration_mm_s2} mm/s²")
            return v, a


def open_stage(url: str, *, actuator: str | ActuatorProfile = "Z925",
               **options: Any) -> KDC101:
    """Open the controller a URL names and return the opened driver (a context manager).

    URLs: a serial device path or ``serial:///dev/ttyUSB0``; ``sim://`` with options such as
    ``sim://?seed=1&noise_um=0.05``; ``spy://<url>`` to log traffic. Keyword options go to
    :class:`KDC101`. The transport is told the actuator (a simulator that names none in its URL
    simulates this one), and the driver's motion budgets follow the transport's ``speedup``
    (a simulator's ``time_scale``; 1 for hardware) unless ``speedup`` is given.
    """
    transport = open_transport(url, actuator=get_actuator(actuator).name)
    options.setdefault("speedup", transport.speedup)
    try:
        return KDC101(transport, actuator=actuator, url=url, **options).open()
    except BaseException:
        transport.close()
        raise


__all__ = ["KDC101", "open_stage"]
