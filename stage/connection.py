"""One APT connection: a reader thread, routing of what arrives, and bounded waits for it.

The reader thread is the only reader of the transport. Every frame it decodes is counted by
message id (:attr:`AptConnection.seq`) and kept as the latest of its id, so a caller waits for
"a MOT_GET_POSCOUNTER newer than the one I had before I asked" — a reply and an unsolicited
message of another id can never be confused, and a periodic status that arrives after a request
is as fresh as its reply. Controller fault reports (HW_RESPONSE, HW_RICHRESPONSE) are queued and
raised, as :class:`~stage.errors.DeviceError`, from the wait in progress or from the next one.
While periodic updates run, the reader acknowledges them (MOT_ACK_DCSTATUSUPDATE, the "server
alive" message) at least twice a second and every 10 messages (the controller gives up after
50). A lost link wakes every waiter with :class:`~stage.errors.ConnectionLostError`.

The connection counts what the link cost (:class:`LinkStats`: frames sent, resends, runs of
garbled bytes skipped) and logs each resend and resynchronisation at INFO, a lost link and a
controller fault report at WARNING (logger ``stage.connection``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import stage.messages as m
from stage.errors import ConnectionLostError, DeviceError, StageTimeoutError
from stage.framing import FrameParser
from stage.messages import Frame, MsgId
from stage.transport import Transport

READ_SLICE_S = 0.05  #: the reader's longest blocking read (it notices a close this fast)
WAIT_SLICE_S = 0.05  #: waits wake at least this often (so Ctrl-C is seen promptly)
KEEPALIVE_S = 0.5  #: acknowledge periodic status at least this often ...
KEEPALIVE_EVERY = 10  #: ... and at least every this many status messages (the limit is 50)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinkStats:
    """What a link has cost so far; subtract two readings for what happened in between."""

    sends: int = 0  #: writes to the transport (one or more frames each), resends included
    resends: int = 0  #: requests and commands sent again after a lost, late or garbled reply
    resyncs: int = 0  #: runs of garbled bytes the reader skipped to find the next frame
    garbled_bytes: int = 0  #: bytes skipped in those runs

    def __sub__(self, other: LinkStats) -> LinkStats:
        return LinkStats(self.sends - other.sends, self.resends - other.resends,
                         self.resyncs - other.resyncs, self.garbled_bytes - other.garbled_bytes)

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    def __str__(self) -> str:
        return (f"{self.sends} sends, {self.resends} resends, {self.resyncs} resyncs "
                f"({self.garbled_bytes} garbled bytes)")


class AptConnection:
    """The reader thread and the request/wait primitives the driver is built on."""

    def __init__(self, transport: Transport, *, name: str = "stage") -> None:
        self.transport = transport
        self.name = name
        self.parser = FrameParser(expect_dest=m.HOST)
        self.seq: dict[int, int] = {}
        self.latest: dict[int, Frame] = {}
        self._cv = threading.Condition()
        self._write_lock = threading.Lock()
        self._faults: list[DeviceError] = []
        self._dead: BaseException | None = None
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self.updates = False
        self._last_ack = 0.0
        self._since_ack = 0
        self._sends = 0
        self._resends = 0

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-reader", daemon=True)
        self._thread.start()
        log.debug("%s: reader started", self.name)

    def close(self) -> None:
        self._stopping.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self.transport.close()
        with self._cv:
            if self._dead is None:
                self._dead = ConnectionLostError(f"the connection to {self.name} is closed")
            self._cv.notify_all()
        log.debug("%s: reader stopped", self.name)

    @property
    def alive(self) -> bool:
        return self._dead is None

    @property
    def stats(self) -> LinkStats:
        """The link's counters now."""
        return LinkStats(self._sends, self._resends, self.parser.resyncs, self.parser.discarded)

    # ------------------------------------------------------------------ the reader thread
    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                data = self.transport.read(READ_SLICE_S)
            except Exception as exc:  # any failure of the link ends the connection
                lost = exc if isinstance(exc, ConnectionLostError) else ConnectionLostError(
                    f"the link to {self.name} failed: {exc!r}")
                with self._cv:
                    self._dead = lost
                    self._cv.notify_all()
                log.warning("%s: link lost: %s", self.name, lost)
                return
            if data:
                skipped = self.parser.discarded
                frames = self.parser.feed(data)
                if self.parser.discarded > skipped:
                    log.info("%s: skipped %d garbled byte(s) to resynchronise (%d so far)",
                             self.name, self.parser.discarded - skipped, self.parser.discarded)
                if frames:
                    self._route(frames)

    def _route(self, frames: Iterable[Frame]) -> None:
        ack = False
        with self._cv:
            for frame in frames:
                self.seq[frame.msg_id] = self.seq.get(frame.msg_id, 0) + 1
                self.latest[frame.msg_id] = frame
                if frame.msg_id == MsgId.HW_RICHRESPONSE and frame.data is not None:
                    r = m.unpack_richresponse(frame.data)
                    about = f" about {m.message_name(r.msg_ident)}" if r.msg_ident else ""
                    self._fault(f"{self.name} reported error code {r.code}{about}: {r.notes!r}")
                elif frame.msg_id == MsgId.HW_RESPONSE:
                    self._fault(f"{self.name} reported a fault (HW_RESPONSE, "
                                f"param1={frame.param1})")
                elif frame.msg_id == MsgId.MOT_GET_DCSTATUSUPDATE and self.updates:
                    self._since_ack += 1
                    ack = ack or self._since_ack >= KEEPALIVE_EVERY or \
                        time.monotonic() - self._last_ack >= KEEPALIVE_S
            self._cv.notify_all()
        if ack:
            self._last_ack, self._since_ack = time.monotonic(), 0
            try:
                self.send(m.command(MsgId.MOT_ACK_DCSTATUSUPDATE))
            except ConnectionLostError:
                pass  # the next read reports it

    def _fault(self, text: str) -> None:
        log.warning("%s", text)
        self._faults.append(DeviceError(text))

    # ------------------------------------------------------------------ primitives
    def send(self, data: bytes) -> None:
        """Write one or more frames (writes are serialised; fails fast on a dead link)."""
        if self._dead is not None:
            raise ConnectionLostError(str(self._dead))
        with self._write_lock:
            self._sends += 1
            self.transport.write(data)

    def resend(self, data: bytes, why: str, sends: int, most: int) -> None:
        """Send ``data`` again, its ``sends``-th time of at most ``most``: counted and logged."""
        self._resends += 1
        log.info("%s: %s; resending (send %d of %d)", self.name, why, sends, most)
        self.send(data)

    def snapshot(self, *ids: int) -> dict[int, int]:
        """Current counts of the given message ids (what "newer" is measured against)."""
        with self._cv:
            return {i: self.seq.get(i, 0) for i in ids}

    def raise_pending_fault(self) -> None:
        """Raise (and forget) the oldest controller fault report not yet raised."""
        with self._cv:
            if self._faults:
                raise self._faults.pop(0)

    def wait_for(self, after: dict[int, int], timeout_s: float, what: str) -> Frame:
        """The first frame of an id in ``after`` newer than its count there.

        Raises :class:`StageTimeoutError` naming ``what`` after ``timeout_s``,
        :class:`DeviceError` when the controller reports a fault meanwhile, and
        :class:`ConnectionLostError` when the link goes.
        """
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for msg_id, count in after.items():
                    if self.seq.get(msg_id, 0) > count:
                        after[msg_id] = self.seq[msg_id]  # consumed: the next wait needs newer
                        return self.latest[msg_id]
                if self._faults:
                    raise self._faults.pop(0)
                if self._dead is not None:
                    raise ConnectionLostError(f"{self._dead} (while waiting for {what})")
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    names = " or ".join(m.message_name(i) for i in after)
                    raise StageTimeoutError(
                        f"timed out after {timeout_s:.2f} s waiting for {what} ({names})")
                self._cv.wait(min(remaining, WAIT_SLICE_S))

    def request(self, data: bytes, reply_id: int, what: str, *, timeout_s: float,
                tries: int) -> Frame:
        """Send a request and wait for its reply, resending (requests are idempotent)."""
        for attempt in range(1, tries + 1):
            after = self.snapshot(reply_id)
            if attempt == 1:
                self.send(data)
            else:
                self.resend(data, f"no {m.message_name(reply_id)} reply to {what} within "
                                  f"{timeout_s:.2f} s", attempt, tries)
            try:
                return self.wait_for(after, timeout_s, what)
            except StageTimeoutError:
                if attempt == tries:
                    log.warning("%s: no %s reply to %s after %d tries", self.name,
                                m.message_name(reply_id), what, tries)
                    raise StageTimeoutError(
                        f"no {m.message_name(reply_id)} reply to {what} from {self.name} after "
                        f"{tries} tries of {timeout_s:.2f} s") from None
        raise AssertionError("unreachable")  # pragma: no cover


__all__ = ["AptConnection", "LinkStats"]
