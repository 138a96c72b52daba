"""The byte link to the simulated controller, with fault injection; and the ``sim://`` transport.

:class:`SimLink` turns bytes from the host into frames for :class:`~stage.sim.SimKDC101` and
its replies back into bytes, through the faults of a :class:`FaultConfig`: each frame, in either
direction, is corrupted (one byte flipped), cut short (bytes dropped), or delayed with the
probability ``rate``. One-shot faults are armed by method: an unsolicited HW_RICHRESPONSE, a
stalled move, a limit switch hit mid-move, a disconnect. The same link serves the in-process
transport below and the pseudo-terminal server (:mod:`stage.pty_server`).

URL grammar of the in-process simulator::

    sim://[?option=value[&option=value...]]

options: ``actuator`` (Z925), ``seed`` (0), ``start_mm`` (3.0), ``noise_um`` (0), ``backlash_um``
(0), ``time_scale`` (1), ``fault_rate`` (0), ``faults`` (``corrupt,drop,delay``), ``delay_s``
(0.05, simulated seconds).
"""

from __future__ import annotations

import random
import threading
import time
from dataclasses import dataclass, field, fields
from urllib.parse import parse_qsl

import stage.messages as m
from stage.errors import ConnectionLostError, StageError
from stage.framing import FrameParser
from stage.sim import SimKDC101, SimOptions

FAULT_KINDS = ("corrupt", "drop", "delay")


@dataclass
class FaultConfig:
    """Random per-frame faults: each frame is hit with probability ``rate``."""

    rate: float = 0.0
    kinds: tuple[str, ...] = FAULT_KINDS
    delay_s: float = 0.05  #: simulated seconds a delayed frame is held back
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.rate <= 1.0:
            raise StageError(f"fault rate must be within [0, 1], got {self.rate}")
        bad = [k for k in self.kinds if k not in FAULT_KINDS]
        if bad:
            raise StageError(f"unknown fault kind(s) {bad}; known: {list(FAULT_KINDS)}")


@dataclass
class FaultLog:
    """What was injected, by kind and direction (``"corrupt_out"``, ``"drop_in"``...)."""

    counts: dict[str, int] = field(default_factory=dict)
    frames: int = 0

    def add(self, name: str) -> None:
        self.counts[name] = self.counts.get(name, 0) + 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class SimLink:
    """Bytes in, bytes out, for one simulated controller; every method is thread-safe."""

    def __init__(self, device: SimKDC101, faults: FaultConfig | None = None) -> None:
        self.device = device
        self.faults = faults or FaultConfig()
        self.log = FaultLog()
        self._rng = random.Random(self.faults.seed + 7919)
        self._parser = FrameParser(expect_dest=m.DEVICE)
        self._outbox: list[tuple[float, bytes]] = []  # (due simulated time, bytes)
        self.lock = threading.RLock()
        self.disconnected = False

    # -------------------------------------------------------------- faults
    def _maybe_fault(self, raw: bytes, direction: str, now: float) -> tuple[bytes, float]:
        self.log.frames += 1
        if self.faults.rate <= 0 or self._rng.random() >= self.faults.rate:
            return raw, now
        kinds = self.faults.kinds if direction == "out" else \
            [k for k in self.faults.kinds if k != "delay"]  # the host's bytes are not held back
        if not kinds:
            return raw, now
        kind = self._rng.choice(kinds)
        self.log.add(f"{kind}_{direction}")
        if kind == "corrupt":
            i = self._rng.randrange(len(raw))
            flipped = raw[i] ^ (1 << self._rng.randrange(8))
            return raw[:i] + bytes([flipped]) + raw[i + 1:], now
        if kind == "drop":
            i = self._rng.randrange(len(raw))
            n = self._rng.randint(1, len(raw) - i)
            return raw[:i] + raw[i + n:], now
        return raw, now + self.faults.delay_s

    def send_rich_response(self, code: int = 10, notes: str = "Motor error", msg_ident: int = 0,
                           ) -> None:
        """Queue an unsolicited HW_RICHRESPONSE (a controller fault report)."""
        data = m.pack_richresponse(m.RichResponse(msg_ident, code, notes))
        with self.lock:
            self._outbox.append((self.device.clock.now(), m.reply(m.MsgId.HW_RICHRESPONSE,
                                                                  data=data)))

    def delay_replies(self, seconds: float) -> None:
        """Hold back every later reply by ``seconds`` of simulated time (0 to stop)."""
        with self.lock:
            self.faults = FaultConfig(rate=1.0 if seconds > 0 else self.faults.rate,
                                      kinds=("delay",) if seconds > 0 else self.faults.kinds,
                                      delay_s=seconds, seed=self.faults.seed)

    def disconnect(self) -> None:
        """Drop the link: later reads and writes fail as a pulled cable would."""
        with self.lock:
            self.disconnected = True

    # -------------------------------------------------------------- traffic
    def receive(self, data: bytes) -> None:
        """Bytes written by the host (one write may hold one or more frames)."""
        with self.lock:
            now = self.device.clock.now()
            data, _ = self._maybe_fault(data, "in", now)
            for frame in self._parser.feed(data):
                for raw in self.device.handle(frame):
                    self._queue(raw, now)

    def _queue(self, raw: bytes, now: float) -> None:
        raw, due = self._maybe_fault(raw, "out", now)
        if raw:
            if self._outbox:  # a link delays, it does not reorder: later frames wait too
                due = max(due, self._outbox[-1][0])
            self._outbox.append((due, raw))

    def collect(self) -> bytes:
        """The bytes due for the host now (replies and unsolicited frames)."""
        with self.lock:
            now = self.device.clock.now()
            for raw in self.device.advance(now):
                self._queue(raw, now)
            due = [item for item in self._outbox if item[0] <= now]
            if not due:
                return b""
            self._outbox = [item for item in self._outbox if item[0] > now]
            return b"".join(raw for _, raw in due)

    def wall_until_next(self) -> float | None:
        """Real seconds until something may become due (``None``: nothing scheduled)."""
        with self.lock:
            times = [t for t, _ in self._outbox]
            nxt = self.device.next_event()
            if nxt is not None:
                times.append(nxt)
            if not times:
                return None
            return max(0.0, self.device.clock.wall_seconds(min(times) - self.device.clock.now()))


def parse_sim_url(url: str, *, actuator: str | None = None) -> tuple[SimOptions, FaultConfig]:
    """Options of a ``sim://?...`` URL (see the module docstring for the grammar).

    ``actuator`` is the one simulated when the URL names none (else Z925).
    """
    if not url.startswith("sim://"):
        raise StageError(f"not a simulator URL: {url!r} (expected sim://[?options])")
    rest = url[len("sim://"):]
    path, _, query = rest.partition("?")
    if path.strip("/"):
        raise StageError(f"simulator URL takes no path, got {path!r} in {url!r}")
    sim_fields = {f.name: f.type for f in fields(SimOptions)}
    sim_kwargs: dict[str, object] = {}
    fault_kwargs: dict[str, object] = {}
    for key, value in parse_qsl(query, keep_blank_values=True):
        try:
            if key == "actuator":
                sim_kwargs[key] = value
            elif key in ("seed", "serial"):
                sim_kwargs[key] = int(value)
            elif key in sim_fields:
                sim_kwargs[key] = float(value)
            elif key == "fault_rate":
                fault_kwargs["rate"] = float(value)
            elif key == "faults":
                fault_kwargs["kinds"] = tuple(k for k in value.split(",") if k)
            elif key == "delay_s":
                fault_kwargs["delay_s"] = float(value)
            else:
                known = sorted([*sim_fields, "fault_rate", "faults", "delay_s"])
                raise StageError(f"unknown simulator option {key!r} in {url!r}; known: {known}")
        except ValueError:
            raise StageError(f"simulator option {key}={value!r} in {url!r} is not a number") \
                from None
    if actuator is not None:
        sim_kwargs.setdefault("actuator", actuator)
    options = SimOptions(**sim_kwargs)  # type: ignore[arg-type]
    fault_kwargs.setdefault("seed", options.seed)
    return options, FaultConfig(**fault_kwargs)  # type: ignore[arg-type]


class SimTransport:
    """The in-process ``sim://`` transport: reads wait on the simulated clock, no threads."""

    def __init__(self, link: SimLink) -> None:
        self.link = link
        self._cond = threading.Condition(link.lock)
        self._closed = False

    @classmethod
    def from_url(cls, url: str, *, actuator: str | None = None) -> SimTransport:
        """The simulator a ``sim://`` URL describes (``actuator`` where the URL names none)."""
        options, faults = parse_sim_url(url, actuator=actuator)
        return cls(SimLink(SimKDC101(options), faults))

    @property
    def device(self) -> SimKDC101:
        return self.link.device

    @property
    def speedup(self) -> float:
        """The simulated clock's ``time_scale``."""
        return self.device.clock.time_scale

    def _check(self) -> None:
        if self._closed:
            raise ConnectionLostError("the simulator transport is closed")
        if self.link.disconnected:
            raise ConnectionLostError("the simulated controller disconnected")

    def write(self, data: bytes) -> None:
        with self._cond:
            self._check()
            self.link.receive(bytes(data))
            self._cond.notify_all()

    def read(self, timeout: float) -> bytes:
        """Bytes from the controller, waiting at most ``timeout`` s (``b""`` if none came)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                self._check()
                out = self.link.collect()
                if out:
                    return out
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return b""
                nxt = self.link.wall_until_next()
                self._cond.wait(remaining if nxt is None else min(remaining, nxt + 1e-4))

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


__all__ = ["FAULT_KINDS", "FaultConfig", "FaultLog", "SimLink", "SimTransport", "parse_sim_url"]
