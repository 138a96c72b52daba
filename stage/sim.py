"""A simulated KDC101 K-Cube driving a Z9-series actuator on a PT1 stage.

The model speaks APT frames (:meth:`SimKDC101.handle` takes one host frame and returns the
reply frames) and keeps time with a :class:`SimClock`, which runs in real time unless told to
run faster (``time_scale``). Physical positions are millimetres from the reverse limit switch;
the position counter is zero at the home position once homed (at power-up, wherever the
actuator happens to be). What it models:

- trapezoidal moves at the configured velocity and acceleration (:mod:`stage.motion`);
- homing: to the reverse limit switch at the homing velocity, then forward by the home offset,
  where the counter is zeroed;
- encoder quantisation (one count = 28.94 nm), optional backlash between the actuator and the
  stage, optional position noise of the servo at rest, limit switches at both ends;
- the status bits as a KDC101 reports them: motion is flagged in the very next status reply after
  a move or home command, "active" is clear while idle, the channel starts enabled;
- periodic status (about 10 Hz) only after HW_START_UPDATEMSGS, and only while the host keeps
  acknowledging (50 unacknowledged status-type messages stop them);
- end-of-move messages in their real form: MOT_MOVE_COMPLETED and MOT_MOVE_STOPPED with the
  14-byte DC status, MOT_MOVE_HOMED header-only;
- two motion faults that can be armed: a move that stalls half-way and never completes, and a
  limit switch that trips half-way through the next move.

Byte-level faults (corruption, dropped bytes, delays, disconnects) live in :mod:`stage.simlink`.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from dataclasses import dataclass

import stage.messages as m
from stage.messages import BIT, Frame, MsgId
from stage.motion import Deceleration, Trapezoid
from stage.units import (
    ActuatorProfile,
    acceleration_from_apt,
    acceleration_to_apt,
    get_actuator,
    status_velocity,
    velocity_from_apt,
    velocity_to_apt,
)

UPDATE_PERIOD_S = 0.1  #: periodic status interval after HW_START_UPDATEMSGS
UNACKED_LIMIT = 50  #: status-type messages without MOT_ACK_DCSTATUSUPDATE before updates stop
OVERTRAVEL_MM = 0.2  #: forward limit switch beyond the end of the counter's travel


class SimClock:
    """Simulated seconds since creation: ``time_scale`` simulated seconds per real second."""

    def __init__(self, time_scale: float = 1.0) -> None:
        if not time_scale > 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        self.time_scale = float(time_scale)
        self._start = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._start) * self.time_scale

    def wall_seconds(self, sim_seconds: float) -> float:
        """Real seconds until ``sim_seconds`` of simulated time have passed."""
        return sim_seconds / self.time_scale


@dataclass(frozen=True)
class SimOptions:
    """Settings of the simulated controller and stage (all optional)."""

    actuator: str = "Z925"
    serial: int = 27000001
    start_mm: float = 3.0  #: physical power-up position, mm from the reverse limit switch
    backlash_um: float = 0.0
    noise_um: float = 0.0  #: standard deviation of the position at rest
    seed: int = 0
    time_scale: float = 1.0


class SimKDC101:
    """The device model. Not thread-safe by itself: :mod:`stage.simlink` serialises access."""

    def __init__(self, options: SimOptions = SimOptions(), *, clock: SimClock | None = None):
        self.options = options
        self.profile: ActuatorProfile = get_actuator(options.actuator)
        self.clock = clock or SimClock(options.time_scale)
        self.rng = random.Random(options.seed)
        p = self.profile
        self.max_mm = p.home_offset_mm + p.travel_mm + OVERTRAVEL_MM  # forward switch
        self.motor_mm = float(options.start_mm)  # actuator (encoder) position
        self.stage_mm = self.motor_mm  # where the stage really is (differs by backlash)
        self.zero_mm = self.motor_mm  # physical position of counter zero
        self.enabled = True
        self.homed = False
        self.velparams = m.VelParams(0, acceleration_to_apt(p.acceleration_mm_s2, p),
                                     velocity_to_apt(p.velocity_mm_s, p))
        self.homeparams = m.HomeParams(2, 1, velocity_to_apt(p.home_velocity_mm_s, p),
                                       round(p.home_offset_mm * p.counts_per_mm))
        self.segment: Trapezoid | Deceleration | None = None
        self.kind = ""  # "move" | "home_seek" | "home_offset" | "stop"
        self.stalled = False
        self.limit_bits = 0
        self.updates = False
        self.unacked = 0
        self._next_update = 0.0
        self._stall_next = False
        self._trip_next = False
        self._pending_limit = 0
        self.commands = 0  #: host frames handled (a count tests can check)

    # ------------------------------------------------------------------ armed motion faults
    def stall_next_move(self) -> None:
        """The next move stops half-way and never completes (until stopped)."""
        self._stall_next = True

    def trip_limit_next_move(self) -> None:
        """A limit switch trips half-way through the next move, which stops there."""
        self._trip_next = True

    # ------------------------------------------------------------------ truth for tests
    def counter(self) -> int:
        """Position counter now (no noise)."""
        return round((self.motor_mm - self.zero_mm) * self.profile.counts_per_mm)

    def true_position_mm(self) -> float:
        """Where the stage really is, in mm from counter zero (backlash included, no noise)."""
        self.advance()
        return self.stage_mm - self.zero_mm

    @property
    def moving(self) -> bool:
        return self.segment is not None

    # ------------------------------------------------------------------ time
    def advance(self, now: float | None = None) -> list[bytes]:
        """Bring the model to ``now``; return the unsolicited frames that became due."""
        now = self.clock.now() if now is None else now
        out: list[bytes] = []
        if self.segment is not None:
            self.motor_mm = self.segment.position(now)
            if not self.stalled and now >= self.segment.end_time:
                out += self._finish(now)
        self._apply_backlash()
        if self.updates and now >= self._next_update:
            self._next_update = now + UPDATE_PERIOD_S
            if self.unacked < UNACKED_LIMIT:
                self.unacked += 1
                out.append(self._status_frame(MsgId.MOT_GET_DCSTATUSUPDATE, now))
        return out

    def next_event(self) -> float | None:
        """Simulated time of the next unsolicited frame, if one is scheduled."""
        times = []
        if self.segment is not None and not self.stalled:
            times.append(self.segment.end_time)
        if self.updates and self.unacked < UNACKED_LIMIT:
            times.append(self._next_update)
        return min(times) if times else None

    def _apply_backlash(self) -> None:
        half = self.options.backlash_um * 1e-3 / 2
        self.stage_mm = min(max(self.stage_mm, self.motor_mm - half), self.motor_mm + half)

    def _finish(self, now: float) -> list[bytes]:
        seg, kind = self.segment, self.kind
        assert seg is not None
        self.motor_mm = seg.position(seg.end_time)
        self.segment = None
        self._apply_backlash()
        if kind == "home_seek":
            self.limit_bits = BIT["limit_reverse"]
            self._start(Trapezoid(now, self.motor_mm, self.profile.home_offset_mm,
                                  velocity_from_apt(self.homeparams.velocity, self.profile),
                                  self._accel()), "home_offset")
            return []
        if kind == "home_offset":
            self.limit_bits = 0
            self.zero_mm = self.motor_mm
            self.homed = True
            return [self._end_of_move(MsgId.MOT_MOVE_HOMED, now)]
        if seg.halt_mm is not None or kind == "stop":
            self.limit_bits = self._pending_limit
            return [self._end_of_move(MsgId.MOT_MOVE_STOPPED, now)]
        return [self._end_of_move(MsgId.MOT_MOVE_COMPLETED, now)]

    def _end_of_move(self, msg_id: MsgId, now: float) -> bytes:
        self.unacked += 1
        if msg_id == MsgId.MOT_MOVE_HOMED:
            return m.reply(msg_id, m.CHANNEL)
        return self._status_frame(msg_id, now)

    # ------------------------------------------------------------------ status
    def status_word(self, now: float | None = None) -> int:
        word = BIT["motor_connected"] | self.limit_bits
        if self.enabled:
            word |= BIT["enabled"]
        if self.homed:
            word |= BIT["homed"]
        if self.segment is not None:
            word |= BIT["active"]
            if self.kind.startswith("home"):
                word |= BIT["homing"]
            direction = self.segment.velocity(self.clock.now() if now is None else now)
            if direction == 0 and isinstance(self.segment, Trapezoid):
                direction = self.segment.x1 - self.segment.x0
            if not self.kind.startswith("home") or direction != 0:
                word |= BIT["moving_forward"] if direction >= 0 else BIT["moving_reverse"]
        elif self.enabled:
            word |= BIT["settled"]
        return word

    def _read_counter(self, now: float) -> int:
        pos = self.motor_mm
        if self.segment is None and self.options.noise_um > 0:
            pos += self.rng.gauss(0.0, self.options.noise_um * 1e-3)
        return round((pos - self.zero_mm) * self.profile.counts_per_mm)

    def _status_frame(self, msg_id: MsgId, now: float) -> bytes:
        velocity = self.segment.velocity(now) if self.segment is not None else 0.0
        status = m.DcStatus(self._read_counter(now), status_velocity(velocity, self.profile),
                            self.status_word(now))
        return m.reply(msg_id, data=m.pack_dcstatus(status))

    # ------------------------------------------------------------------ motion
    def _accel(self) -> float:
        return acceleration_from_apt(self.velparams.acceleration, self.profile)

    def _start(self, segment: Trapezoid | Deceleration, kind: str) -> None:
        self.segment, self.kind, self.stalled = segment, kind, False

    def _move_to(self, target_counts: int, now: float) -> None:
        if not self.enabled or (self.segment is not None and self.kind.startswith("home")):
            return  # a disabled channel, or homing in progress: the command is ignored
        target = self.zero_mm + target_counts / self.profile.counts_per_mm
        if self.segment is not None and self.kind == "move" and not self.stalled and \
                isinstance(self.segment, Trapezoid) and self.segment.x1 == target:
            return  # the same move again: keep the profile already running
        forward = target >= self.motor_mm
        end = min(max(target, 0.0), self.max_mm)  # the limit switches bound the travel
        halt, limit, stall = None, 0, False
        if end != target:
            halt = abs(end - self.motor_mm)
            limit = BIT["limit_forward"] if forward else BIT["limit_reverse"]
        if self._trip_next:
            self._trip_next = False
            halt = abs(end - self.motor_mm) / 2
            limit = BIT["limit_forward"] if forward else BIT["limit_reverse"]
        if self._stall_next:
            self._stall_next, stall = False, True
            halt = abs(end - self.motor_mm) / 2
        seg = Trapezoid(now, self.motor_mm, target, velocity_from_apt(
            self.velparams.max_velocity, self.profile), self._accel(), halt_mm=halt)
        self.limit_bits = 0
        self._start(seg, "move")
        self.stalled = stall  # a stalled move freezes at its halt point, reporting motion
        self._pending_limit = limit

    def _stop(self, immediate: bool, now: float) -> list[bytes]:
        if self.segment is None:
            return [self._end_of_move(MsgId.MOT_MOVE_STOPPED, now)]
        if self.kind.startswith("home"):
            self.homed = False
        if immediate or self.stalled:
            self.segment = None
            self.stalled = False
            self._apply_backlash()
            return [self._end_of_move(MsgId.MOT_MOVE_STOPPED, now)]
        v = self.segment.velocity(now)
        self._start(Deceleration(now, self.motor_mm, v, self._accel()), "stop")
        return []

    # ------------------------------------------------------------------ the command table
    def handle(self, frame: Frame) -> list[bytes]:
        """Act on one host frame; return any frames due now (replies first, then unsolicited)."""
        now = self.clock.now()
        out = self.advance(now)
        self.commands += 1
        handler = _HANDLERS.get(frame.msg_id)
        if handler is not None:
            out += handler(self, frame, now)
        return out

    def _h_info(self, frame: Frame, now: float) -> list[bytes]:
        info = m.HwInfo(self.options.serial, "KDC101", 16, (3, 0, 10),
                        "APT DC Motor Controller", 1, 0, 1)
        return [m.reply(MsgId.HW_GET_INFO, data=m.pack_info(info))]

    def _h_updates(self, frame: Frame, now: float) -> list[bytes]:
        self.updates = frame.msg_id == MsgId.HW_START_UPDATEMSGS
        self.unacked = 0
        self._next_update = now
        return []

    def _h_ack(self, frame: Frame, now: float) -> list[bytes]:
        self.unacked = 0
        return []

    def _h_enable(self, frame: Frame, now: float) -> list[bytes]:
        if frame.msg_id == MsgId.MOD_SET_CHANENABLESTATE:
            self.enabled = frame.param2 == 1
            if not self.enabled and self.segment is not None:
                return self._stop(True, now)
            return []
        return [m.reply(MsgId.MOD_GET_CHANENABLESTATE, m.CHANNEL, 1 if self.enabled else 2)]

    def _h_counter(self, frame: Frame, now: float) -> list[bytes]:
        if frame.msg_id in (MsgId.MOT_SET_POSCOUNTER, MsgId.MOT_SET_ENCCOUNTER):
            if frame.data is not None and self.segment is None:
                _, value = m.unpack_chan_i32(frame.data)
                self.zero_mm = self.motor_mm - value / self.profile.counts_per_mm
            return []
        reply_id = MsgId(frame.msg_id + 1)  # REQ_x -> GET_x
        return [m.reply(reply_id, data=m.pack_chan_i32(self._read_counter(now)))]

    def _h_velparams(self, frame: Frame, now: float) -> list[bytes]:
        if frame.msg_id == MsgId.MOT_SET_VELPARAMS:
            if frame.data is not None:
                p = m.unpack_velparams(frame.data)
                vmax = velocity_to_apt(self.profile.max_velocity_mm_s, self.profile)
                if 0 < p.max_velocity <= vmax and p.acceleration > 0:
                    self.velparams = m.VelParams(0, p.acceleration, p.max_velocity)
            return []
        return [m.reply(MsgId.MOT_GET_VELPARAMS, data=m.pack_velparams(self.velparams))]

    def _h_homeparams(self, frame: Frame, now: float) -> list[bytes]:
        if frame.msg_id == MsgId.MOT_SET_HOMEPARAMS:
            if frame.data is not None:
                self.homeparams = m.unpack_homeparams(frame.data)
            return []
        return [m.reply(MsgId.MOT_GET_HOMEPARAMS, data=m.pack_homeparams(self.homeparams))]

    def _h_limswitch(self, frame: Frame, now: float) -> list[bytes]:
        cpm = self.profile.counts_per_mm
        return [m.reply(MsgId.MOT_GET_LIMSWITCHPARAMS, data=m.pack_limswitch(
            2, 2, round(self.profile.travel_mm * cpm), 0, 1))]

    def _h_status(self, frame: Frame, now: float) -> list[bytes]:
        if frame.msg_id == MsgId.MOT_REQ_STATUSBITS:
            return [m.reply(MsgId.MOT_GET_STATUSBITS,
                            data=m.pack_statusbits(self.status_word(now)))]
        return [self._status_frame(MsgId.MOT_GET_DCSTATUSUPDATE, now)]

    def _h_home(self, frame: Frame, now: float) -> list[bytes]:
        if not self.enabled:
            return []
        self.homed = False
        self.limit_bits = 0
        self._start(Trapezoid(now, self.motor_mm, 0.0,
                              velocity_from_apt(self.homeparams.velocity, self.profile),
                              self._accel()), "home_seek")
        return []

    def _h_move(self, frame: Frame, now: float) -> list[bytes]:
        if frame.data is None:
            return []  # the short form uses stored move parameters this model does not keep
        _, value = m.unpack_chan_i32(frame.data)
        if frame.msg_id == MsgId.MOT_MOVE_RELATIVE:
            base = self.counter()
            if self.segment is not None and isinstance(self.segment, Trapezoid):
                base = round((self.segment.x1 - self.zero_mm) * self.profile.counts_per_mm)
            value += base
        self._move_to(value, now)
        return []

    def _h_stop(self, frame: Frame, now: float) -> list[bytes]:
        return self._stop(frame.param2 != 2, now)


_HANDLERS: dict[int, Callable[[SimKDC101, Frame, float], list[bytes]]] = {
    MsgId.HW_REQ_INFO: SimKDC101._h_info,
    MsgId.HW_START_UPDATEMSGS: SimKDC101._h_updates,
    MsgId.HW_STOP_UPDATEMSGS: SimKDC101._h_updates,
    MsgId.MOT_ACK_DCSTATUSUPDATE: SimKDC101._h_ack,
    MsgId.MOD_SET_CHANENABLESTATE: SimKDC101._h_enable,
    MsgId.MOD_REQ_CHANENABLESTATE: SimKDC101._h_enable,
    MsgId.MOT_SET_POSCOUNTER: SimKDC101._h_counter,
    MsgId.MOT_REQ_POSCOUNTER: SimKDC101._h_counter,
    MsgId.MOT_SET_ENCCOUNTER: SimKDC101._h_counter,
    MsgId.MOT_REQ_ENCCOUNTER: SimKDC101._h_counter,
    MsgId.MOT_SET_VELPARAMS: SimKDC101._h_velparams,
    MsgId.MOT_REQ_VELPARAMS: SimKDC101._h_velparams,
    MsgId.MOT_SET_HOMEPARAMS: SimKDC101._h_homeparams,
    MsgId.MOT_REQ_HOMEPARAMS: SimKDC101._h_homeparams,
    MsgId.MOT_REQ_LIMSWITCHPARAMS: SimKDC101._h_limswitch,
    MsgId.MOT_REQ_STATUSBITS: SimKDC101._h_status,
    MsgId.MOT_REQ_DCSTATUSUPDATE: SimKDC101._h_status,
    MsgId.MOT_MOVE_HOME: SimKDC101._h_home,
    MsgId.MOT_MOVE_ABSOLUTE: SimKDC101._h_move,
    MsgId.MOT_MOVE_RELATIVE: SimKDC101._h_move,
    MsgId.MOT_MOVE_STOP: SimKDC101._h_stop,
}

__all__ = ["SimClock", "SimKDC101", "SimOptions", "UPDATE_PERIOD_S"]
