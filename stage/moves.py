"""The KDC101 driver's motion commands: absolute and relative moves, and homing.

Moves are sent as absolute targets in counts, so that resending one (after a lost or garbled
command) is harmless; arrival is verified against the position counter. A move's time budget is
the trapezoidal duration at the controller's velocity and acceleration
(:func:`stage.units.move_duration_s`) times 1.5 plus a margin. Ctrl-C (KeyboardInterrupt) during
a move or homing stops the motor before it propagates. Every resend is counted in the link's
statistics and logged (logger ``stage.moves``).
"""

from __future__ import annotations

import logging
import math
import time

import stage.messages as m
from stage.errors import BadTargetError, LimitError, MotionError, StageTimeoutError
from stage.messages import BIT, MsgId
from stage.session import POLL_S, KDC101Session
from stage.units import mm_to_counts, move_duration_s

MAX_SENDS = 4  #: a move or home command is sent at most this often before giving up
_END_OF_MOVE = (MsgId.MOT_MOVE_COMPLETED, MsgId.MOT_MOVE_STOPPED)
_TROUBLE = BIT["limit_reverse"] | BIT["limit_forward"] | BIT["motion_error"] | \
    BIT["instrument_error"] | BIT["current_limit"]

log = logging.getLogger(__name__)


def _mm_text(value: float) -> str:
    """Six decimals, or every digit where six would round it (25.0000001 is not 25.000000)."""
    text = f"{value:.6f}"
    return text if float(text) == value else repr(float(value))


class MotionCommands(KDC101Session):
    """Moves and homing on top of the session's requests (positions in mm)."""

    def _check_target(self, position_mm: float, what: str) -> None:
        lo, hi = self.travel_mm
        if not isinstance(position_mm, int | float) or not math.isfinite(position_mm):
            raise BadTargetError(f"{what} must be a finite number of mm, got {position_mm!r}")
        if not lo - 1e-9 <= position_mm <= hi + 1e-9:
            raise LimitError(
                f"{what} {_mm_text(position_mm)} mm is outside the travel {lo:g}–{hi:g} mm of the "
                f"{self.profile.name} actuator (positions in mm)")

    def move_absolute(self, position_mm: float) -> float:
        """Move to ``position_mm`` and return the verified position in mm.

        Raises :class:`LimitError` (nothing sent) for a target outside the travel,
        :class:`MotionError` when the move ends elsewhere (limit switch, motion error),
        :class:`StageTimeoutError` when it does not end in its time budget (the motor is
        stopped first).
        """
        self._check_target(position_mm, "target")
        with self._lock:
            self.conn.raise_pending_fault()
            return self._move_counts(mm_to_counts(position_mm, self.profile), position_mm)

    def move_relative(self, distance_mm: float) -> float:
        """Move by ``distance_mm`` from the current position; returns the verified position.

        Sent as an absolute move to (counter + distance), so a resent command moves no further.
        """
        if not isinstance(distance_mm, int | float) or not math.isfinite(distance_mm):
            raise BadTargetError(f"distance must be a finite number of mm, got {distance_mm!r}")
        with self._lock:
            self.conn.raise_pending_fault()
            here = self._stable_position_counts()
            target = self._mm(here) + distance_mm
            self._check_target(target, f"target (current position + {distance_mm} mm)")
            return self._move_counts(mm_to_counts(target, self.profile), target, start=here)

    def _budget_s(self, distance_counts: int) -> float:
        """Time allowed for a move: 1.5 × its trapezoidal duration + the margin."""
        duration = move_duration_s(self._mm(abs(distance_counts)), self._velocity_mm_s,
                                   self._acceleration_mm_s2)
        return 1.5 * duration / self.speedup + self.margin_s

    def _move_counts(self, target: int, target_mm: float, *, start: int | None = None) -> float:
        command = m.command(MsgId.MOT_MOVE_ABSOLUTE, data=m.pack_chan_i32(target))
        try:
            reached = self._run_move(command, target, target_mm, start)
        except BaseException:  # a timeout, a fault, Ctrl-C: never leave the motor running
            self._safe_stop()
            raise
        log.debug("%s: moved to %.6f mm (verified %.6f mm)", self.conn.name, target_mm, reached)
        return reached

    def _arrived(self, st: m.DcStatus | None, target: int) -> float | None:
        """The verified position (mm) if the counter reads within tolerance of ``target``."""
        if st is not None and abs(st.position - target) > self.tolerance_counts:
            return None
        for _ in range(2):  # a reading garbled on the way may be off; ask again before deciding
            counts = self._position_counts()
            if abs(counts - target) <= self.tolerance_counts:
                return self._mm(counts)
        return None

    def _confirm_trouble(self, st: m.DcStatus) -> bool:
        """Whether a second status agrees with ``st`` on the limit/fault bits and position."""
        again = self._status()
        return bool(again.bits & _TROUBLE) and \
            abs(again.position - st.position) <= self.tolerance_counts + 2

    def _run_move(self, command: bytes, target: int, target_mm: float,
                  start: int | None) -> float:
        """Send a move, wait for its end, verify; resend if the command was lost or garbled.

        The deadline starts at the budget for the whole distance and is pushed out, to the
        budget for what is left, only while polls show the stage getting closer; a stall keeps
        its deadline. A status off the straight path from start to target means the command was
        garbled on the way (the protocol has no checksum): the motor is stopped and the command
        sent again. A limit switch or motion error met on the path is a :class:`MotionError`.
        """
        what = f"the end of the move to {target_mm:.6f} mm"
        stops = self._stops
        origin = self._stable_position_counts() if start is None else start
        slack = self.tolerance_counts + 2
        budget = self._budget_s(target - origin)
        deadline = time.monotonic() + budget
        best = abs(target - origin)
        after = self.conn.snapshot(*_END_OF_MOVE)
        self.conn.send(command)
        sends = 1

        # a servo may overshoot a little: only a clear excursion (> 10 µm) counts as garbled
        off_path = slack + mm_to_counts(0.010, self.profile)

        def on_path(counts: int) -> bool:
            return min(origin, target) - off_path <= counts <= max(origin, target) + off_path

        while True:
            remaining = deadline - time.monotonic()
            try:
                frame = self.conn.wait_for(after, max(0.0, min(POLL_S, remaining)), what)
                st: m.DcStatus | None = m.unpack_dcstatus(frame.data) if frame.data else None
                if st is None or not st.bits & m.MOVING_MASK:
                    pos = self._arrived(st, target)
                    if pos is not None:
                        return pos
            except StageTimeoutError:
                pass
            st = self._status()
            here = st.position
            if self._stops != stops:
                raise MotionError(f"the move to {target_mm:.6f} mm was stopped by a stop "
                                  f"command at {self._mm(here):.6f} mm")
            garbled = not on_path(here)
            if garbled:  # one garbled status must not stop a good move: look again
                st = self._status()
                here = st.position
                garbled = not on_path(here)
            if st.bits & m.MOVING_MASK and not garbled:
                if abs(target - here) < best - slack:  # progress: allow for what is left
                    best = abs(target - here)
                    deadline = max(deadline, time.monotonic() + self._budget_s(target - here))
                if time.monotonic() > deadline:
                    raise StageTimeoutError(
                        f"timed out after {budget:.2f} s waiting for {what}: the motor still "
                        f"reports motion at {self._mm(here):.6f} mm "
                        f"({', '.join(m.status_flags(st.bits))}); stopped it")
                continue
            if not st.bits & m.MOVING_MASK:
                pos = self._arrived(st, target)
                if pos is not None:
                    return pos  # arrived; the end-of-move message was lost on the way
                if st.bits & _TROUBLE and not garbled and self._confirm_trouble(st):
                    raise MotionError(
                        f"the move to {target_mm:.6f} mm ended at {self._mm(here):.6f} mm: "
                        f"{', '.join(m.status_flags(st.bits & _TROUBLE))}")
            if sends >= MAX_SENDS:
                raise MotionError(
                    f"the move to {target_mm:.6f} mm did not arrive: the counter reads "
                    f"{self._mm(here):.6f} mm after {sends} commands")
            if st.bits & m.MOVING_MASK:
                log.warning("%s: the stage heads away from the path to %.6f mm (at %.6f mm): "
                            "the move command was garbled; stopping it", self.conn.name,
                            target_mm, self._mm(here))
                self._stop_motor(immediate=True)
                why = "the move command was garbled"
            else:
                why = f"the move to {target_mm:.6f} mm did not start or stopped short at " \
                      f"{self._mm(here):.6f} mm (command lost?)"
            origin = self._stable_position_counts()
            best = abs(target - origin)
            deadline = time.monotonic() + self._budget_s(target - origin)
            after = self.conn.snapshot(*_END_OF_MOVE)
            sends += 1  # lost or garbled: an absolute move can be sent again
            self.conn.resend(command, why, sends, MAX_SENDS)

    def home(self) -> None:
        """Home: to the reverse limit switch, then the home offset; waits until homed."""
        with self._lock:
            self.conn.raise_pending_fault()
            worst = self.profile.travel_mm + 2 * self.profile.home_offset_mm + 0.2
            budget = 1.5 * (worst / self._home_velocity_mm_s + 2 * self._home_velocity_mm_s /
                            self._acceleration_mm_s2) / self.speedup + self.margin_s
            try:
                self._home(budget)
            except BaseException:
                self._safe_stop()
                raise
            log.debug("%s: homed", self.conn.name)

    def _home(self, budget: float) -> None:
        deadline = time.monotonic() + budget
        command = m.command(MsgId.MOT_MOVE_HOME, m.CHANNEL)
        after = self.conn.snapshot(MsgId.MOT_MOVE_HOMED, MsgId.MOT_MOVE_STOPPED)
        self.conn.send(command)
        sends, saw_homing = 1, False
        while True:
            remaining = deadline - time.monotonic()
            try:
                frame = self.conn.wait_for(after, max(0.0, min(POLL_S, remaining)),
                                           "MOT_MOVE_HOMED")
                if frame.msg_id == MsgId.MOT_MOVE_HOMED:
                    return
                raise MotionError("homing was stopped before the stage was homed")
            except StageTimeoutError:
                pass
            st = self._status()
            if st.bits & BIT["homing"]:
                saw_homing = True
                if time.monotonic() > deadline:
                    raise StageTimeoutError(
                        f"timed out after {budget:.1f} s waiting for MOT_MOVE_HOMED: still "
                        f"homing at {self._mm(st.position):.4f} mm; stopped it")
                continue
            if saw_homing and st.bits & BIT["homed"]:
                return  # homed; the MOVE_HOMED message was lost on the way
            if sends >= MAX_SENDS or time.monotonic() > deadline:
                raise MotionError(f"homing did not start or finish after {sends} commands "
                                  f"({', '.join(m.status_flags(st.bits))})")
            after = self.conn.snapshot(MsgId.MOT_MOVE_HOMED, MsgId.MOT_MOVE_STOPPED)
            sends += 1
            self.conn.resend(command, "homing did not start (command lost?)", sends, MAX_SENDS)


__all__ = ["MAX_SENDS", "MotionCommands"]
