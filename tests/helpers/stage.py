"""Stage test helpers: a scripted transport (byte transcripts), simulators, ``serve-sim``."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from stage.sim import SimKDC101, SimOptions
from stage.simlink import FaultConfig, SimLink, SimTransport
from tests.helpers.files import ROOT


class ScriptedTransport:
    """A transport that plays a transcript: each write must equal the next expected bytes, and
    is answered with the bytes paired with it (pymeasure's ``expected_protocol`` idea)."""

    speedup = 1.0  # the Transport protocol's clock rate: a transcript has no clock of its own

    def __init__(self, pairs: list[tuple[bytes, bytes]]) -> None:
        self.pairs = list(pairs)
        self.written: list[bytes] = []
        self._out = bytearray()
        self._cv = threading.Condition()
        self.closed = False

    def push(self, data: bytes) -> None:
        """Bytes the "controller" sends unprompted."""
        with self._cv:
            self._out += data
            self._cv.notify_all()

    def write(self, data: bytes) -> None:
        with self._cv:
            self.written.append(bytes(data))
            if not self.pairs:
                raise AssertionError(f"unexpected write {data.hex(' ')}: transcript exhausted")
            expected, answer = self.pairs.pop(0)
            if data != expected:
                raise AssertionError(f"wrote {data.hex(' ')}, transcript expects "
                                     f"{expected.hex(' ')}")
            self._out += answer
            self._cv.notify_all()

    def read(self, timeout: float) -> bytes:
        deadline = time.monotonic() + timeout
        with self._cv:
            while not self._out:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return b""
                self._cv.wait(remaining)
            data = bytes(self._out)
            self._out.clear()
            return data

    def close(self) -> None:
        self.closed = True


def make_sim(*, time_scale: float = 50.0, fault_rate: float = 0.0, seed: int = 0,
             kinds: tuple[str, ...] = ("corrupt", "drop", "delay"), **options) -> SimTransport:
    """An in-process simulator transport (fast clock by default)."""
    device = SimKDC101(SimOptions(seed=seed, time_scale=time_scale, **options))
    return SimTransport(SimLink(device, FaultConfig(rate=fault_rate, seed=seed, kinds=kinds)))


@contextmanager
def serve_sim(link: Path, *args: str, timeout_s: float = 10.0) -> Iterator[subprocess.Popen]:
    """``ocfn stage serve-sim --link LINK ARGS`` in a subprocess, SIGTERM-ed at the end.

    Yields once the server has printed its link (``LINK -> /dev/pts/N``), so the link exists.
    """
    proc = subprocess.Popen([sys.executable, "-m", "inspection", "stage", "serve-sim",
                             "--link", str(link), *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith(str(link)), (line, proc.stderr.read() if proc.poll() else "")
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=timeout_s)
