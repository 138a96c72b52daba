"""The KDC101 driver's session: settings, the APT connection, and the requests it is built on.

:class:`KDC101Session` owns what every command needs: the actuator profile, the validated
settings, one :class:`~stage.connection.AptConnection` (the reader thread), the lock that
serialises commands, and the bounded requests for status, position and motion parameters, plus
the stop that may interrupt a move from another thread. The motion commands build on it
(:mod:`stage.moves`), and :class:`stage.kdc101.KDC101` adds the rest of the ``Stage`` protocol.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Self

import stage.messages as m
from stage.connection import AptConnection, LinkStats
from stage.errors import ProtocolError, StageError, StageTimeoutError
from stage.messages import MsgId
from stage.transport import Transport
from stage.units import (
    ActuatorProfile,
    acceleration_from_apt,
    counts_to_mm,
    get_actuator,
    velocity_from_apt,
)

POLL_S = 0.1  #: status poll interval while waiting for a move to end

log = logging.getLogger(__name__)


class KDC101Session:
    """The settings, the connection and the request primitives of a KDC101 driver.

    Parameters
    ----------
    transport : Transport
        An open link (see :func:`stage.transport.open_transport`).
    actuator : str or ActuatorProfile
        The actuator on the controller (Z906, Z912, Z925, Z806, Z812, Z825).
    url : str
        Where the transport leads, for messages.
    reply_timeout_s : float
        How long to wait for the reply to a request before resending it.
    tries : int
        How often a request is sent before :class:`StageTimeoutError`.
    tolerance_um : float
        Largest distance from the target, µm, at which a move counts as arrived.
    margin_s : float
        Added to every motion time budget.
    updates : bool
        Ask for periodic status (about 10 Hz) and keep it alive while the connection is open.
    speedup : float
        How much faster than real time the controller's clock runs (1 for hardware; a
        simulator's ``time_scale``): motion budgets are divided by it, the margin is not.
    """

    def __init__(self, transport: Transport, *, actuator: str | ActuatorProfile = "Z925",
                 url: str = "", reply_timeout_s: float = 0.5, tries: int = 4,
                 tolerance_um: float = 0.5, margin_s: float = 1.0, updates: bool = False,
                 speedup: float = 1.0):
        if reply_timeout_s <= 0 or tries < 1 or tolerance_um <= 0 or margin_s < 0 or \
                not speedup > 0:
            raise StageError(
                f"bad driver settings: reply_timeout_s={reply_timeout_s} (> 0), tries={tries} "
                f"(>= 1), tolerance_um={tolerance_um} (> 0), margin_s={margin_s} (>= 0), "
                f"speedup={speedup} (> 0)")
        self.speedup = float(speedup)
        self.profile = get_actuator(actuator)
        self.url = url
        self.reply_timeout_s = reply_timeout_s
        self.tries = tries
        self.tolerance_counts = max(1, round(tolerance_um * 1e-3 * self.profile.counts_per_mm))
        self.margin_s = margin_s
        self.want_updates = updates
        self.transport = transport
        self.conn = AptConnection(transport, name=f"KDC101 at {url or 'transport'}")
        self.travel_mm: tuple[float, float] = (0.0, self.profile.travel_mm)
        self._velocity_mm_s = self.profile.velocity_mm_s
        self._acceleration_mm_s2 = self.profile.acceleration_mm_s2
        self._home_velocity_mm_s = self.profile.home_velocity_mm_s
        self._lock = threading.RLock()
        self._opened = False
        self._closed = False
        self._stops = 0  # stop() calls, so that a move knows it was stopped on purpose

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> Self:
        """Start the reader, quiet the controller, and learn its motion parameters."""
        if self._opened:
            return self
        self.conn.start()
        self._opened = True
        try:
            self.conn.send(m.command(MsgId.HW_NO_FLASH_PROGRAMMING))
            self.conn.send(m.command(MsgId.HW_STOP_UPDATEMSGS))
            self.velocity_params()
            home = m.unpack_homeparams(self._request(
                m.command(MsgId.MOT_REQ_HOMEPARAMS, m.CHANNEL), MsgId.MOT_GET_HOMEPARAMS,
                "the homing parameters").data or b"")
            self._home_velocity_mm_s = velocity_from_apt(home.velocity, self.profile) or \
                self.profile.home_velocity_mm_s
            if self.want_updates:
                self.start_updates()
        except BaseException:
            self.close()
            raise
        log.info("%s: opened (%s, %.4f mm/s, %.4f mm/s², speedup %g)", self.conn.name,
                 self.profile.name, self._velocity_mm_s, self._acceleration_mm_s2, self.speedup)
        return self

    def close(self) -> None:
        """Stop periodic updates and close the link (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        if self._opened and self.conn.alive and self.conn.updates:
            try:
                self.conn.send(m.command(MsgId.HW_STOP_UPDATEMSGS))
            except StageError:
                pass
        self.conn.close()
        log.info("%s: closed; link %s", self.conn.name, self.link_stats)

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def link_stats(self) -> LinkStats:
        """Frames sent, resends and resynchronisations so far (subtract two for a delta)."""
        return self.conn.stats

    # ------------------------------------------------------------------ requests
    def _request(self, data: bytes, reply_id: int, what: str) -> m.Frame:
        return self.conn.request(data, reply_id, what, timeout_s=self.reply_timeout_s,
                                 tries=self.tries)

    def _mm(self, counts: int) -> float:
        return counts_to_mm(counts, self.profile)

    def _status(self) -> m.DcStatus:
        frame = self._request(m.command(MsgId.MOT_REQ_DCSTATUSUPDATE, m.CHANNEL),
                              MsgId.MOT_GET_DCSTATUSUPDATE, "a status update")
        return m.unpack_dcstatus(frame.data or b"")

    def _position_counts(self) -> int:
        frame = self._request(m.command(MsgId.MOT_REQ_POSCOUNTER, m.CHANNEL),
                              MsgId.MOT_GET_POSCOUNTER, "the position counter")
        return m.unpack_chan_i32(frame.data or b"")[1]

    def _stable_position_counts(self) -> int:
        """The position counter, read until two readings agree (a garbled reply is caught)."""
        slack = self.tolerance_counts + 2
        previous = self._position_counts()
        for _ in range(self.tries):
            counts = self._position_counts()
            if abs(counts - previous) <= slack:
                return counts
            log.info("%s: position readings %d and %d counts disagree; reading again",
                     self.conn.name, previous, counts)
            previous = counts
        raise ProtocolError(f"the position counter gives no two agreeing readings in "
                            f"{self.tries + 1} tries (last {self._mm(previous):.6f} mm)")

    def velocity_params(self) -> tuple[float, float]:
        """``(velocity_mm_s, acceleration_mm_s2)`` of moves, read from the controller."""
        with self._lock:
            frame = self._request(m.command(MsgId.MOT_REQ_VELPARAMS, m.CHANNEL),
                                  MsgId.MOT_GET_VELPARAMS, "the velocity parameters")
            for _ in range(self.tries):
                p = m.unpack_velparams(frame.data or b"")
                v = velocity_from_apt(p.max_velocity, self.profile)
                a = acceleration_from_apt(p.acceleration, self.profile)
                if 0 < v <= 2 * self.profile.max_velocity_mm_s and 0 < a <= 100:
                    self._velocity_mm_s, self._acceleration_mm_s2 = v, a
                    return v, a
                log.info("%s: implausible velocity parameters %.4g mm/s, %.4g mm/s² (garbled?); "
                         "asking again", self.conn.name, v, a)
                frame = self._request(m.command(MsgId.MOT_REQ_VELPARAMS, m.CHANNEL),
                                      MsgId.MOT_GET_VELPARAMS, "the velocity parameters")
            raise ProtocolError(f"implausible velocity parameters from the controller: "
                                f"{v:.4g} mm/s, {a:.4g} mm/s²")

    def start_updates(self) -> None:
        """Ask for periodic status messages; the reader keeps them alive while open."""
        self.conn.updates = True
        self.conn.send(m.command(MsgId.HW_START_UPDATEMSGS))

    def stop_updates(self) -> None:
        self.conn.updates = False
        self.conn.send(m.command(MsgId.HW_STOP_UPDATEMSGS))

    # ------------------------------------------------------------------ stopping
    def _safe_stop(self) -> None:
        try:
            self.conn.send(m.command(MsgId.MOT_MOVE_STOP, m.CHANNEL, 1))
        except StageError:
            pass

    def stop(self, immediate: bool = True) -> None:
        """Stop the motor, at once or with a profiled deceleration, and wait until it is idle.

        Not serialised with the other commands, so another thread can stop a move in progress;
        that move then raises :class:`MotionError`.
        """
        self._stops += 1
        self._stop_motor(immediate)

    def _stop_motor(self, immediate: bool) -> None:
        after = self.conn.snapshot(MsgId.MOT_MOVE_STOPPED)
        self.conn.send(m.command(MsgId.MOT_MOVE_STOP, m.CHANNEL, 1 if immediate else 2))
        budget = self.margin_s + self.reply_timeout_s + \
            (0 if immediate else 1.5 * self._velocity_mm_s / self._acceleration_mm_s2
             / self.speedup)
        deadline = time.monotonic() + budget
        while True:
            try:
                self.conn.wait_for(after, min(POLL_S * 3, max(deadline - time.monotonic(), 0)),
                                   "MOT_MOVE_STOPPED after a stop command")
                return
            except StageTimeoutError:
                pass
            st = self._status()
            if not st.bits & m.MOVING_MASK:
                return  # idle: the STOPPED message itself was lost
            if time.monotonic() > deadline:
                raise StageTimeoutError(
                    f"the motor still reports motion {budget:.1f} s after a "
                    f"{'n immediate' if immediate else ' profiled'} stop at "
                    f"{self._mm(st.position):.4f} mm")


__all__ = ["POLL_S", "KDC101Session"]
