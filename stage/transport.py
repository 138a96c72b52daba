"""Transports to a controller, chosen by URL, each with ``write``, ``read(timeout)`` and ``close``.

URL grammar::

    /dev/ttyUSB0 | serial:///dev/ttyUSB0     a serial port (or a pseudo-terminal)
    sim://[?option=value&...]                 the in-process simulator (see stage.simlink)
    spy://<URL>                               any of the above, logging traffic in hex

``read`` returns ``b""`` when nothing came within the timeout and raises
:class:`~stage.errors.ConnectionLostError` when the link is gone; it never blocks longer than
asked. Each transport also says how fast the controller's clock runs (``speedup``: 1 for
hardware, a simulator's ``time_scale``), so the driver need not look at the URL.
"""

from __future__ import annotations

import errno
import logging
import os
import sys
import time
from typing import Any, Protocol, TextIO

from stage.errors import ConnectionLostError, PortInUseError, StageError
from stage.framing import FrameParser
from stage.messages import DEVICE, HOST

BAUD_RATE = 115200
PURGE_DWELL_S = 0.05  #: Thorlabs' start-up waits, before and after purging the buffers
WRITE_TIMEOUT_S = 1.0

log = logging.getLogger(__name__)


class Transport(Protocol):
    """What the driver needs from a link to the controller."""

    @property
    def speedup(self) -> float:
        """Simulated seconds per real second of the controller's clock (1 for hardware)."""
        ...

    def write(self, data: bytes) -> None: ...

    def read(self, timeout: float) -> bytes: ...

    def close(self) -> None: ...


class SerialTransport:
    """A serial port at 115200 8N1 with RTS/CTS, opened with Thorlabs' start-up sequence.

    The sequence (from the APT document): set baud and framing, wait 50 ms, purge both buffers,
    wait 50 ms, set RTS/CTS flow control, set RTS. On a pseudo-terminal baud rate and flow control
    mean nothing and setting RTS fails with ENOTTY (or EINVAL); that failure is tolerated.
    """

    speedup = 1.0  #: a real controller keeps real time

    def __init__(self, port: str) -> None:
        import serial  # pyserial: imported here so that ``sim://`` users never need a port

        self.port = port
        self._serial_error = serial.SerialException
        ser = serial.Serial()
        ser.port = port
        ser.baudrate = BAUD_RATE
        ser.bytesize = serial.EIGHTBITS
        ser.parity = serial.PARITY_NONE
        ser.stopbits = serial.STOPBITS_ONE
        ser.timeout = 0.05
        ser.write_timeout = WRITE_TIMEOUT_S
        # exclusive: pyserial takes flock(LOCK_EX | LOCK_NB) on the port, so a second client
        # is refused instead of interleaving its commands with the first one's move
        ser.exclusive = True
        try:
            ser.open()
            time.sleep(PURGE_DWELL_S)
            ser.reset_input_buffer()
            ser.reset_output_buffer()
            time.sleep(PURGE_DWELL_S)
            ser.rtscts = True
            try:
                ser.rts = True
            except OSError as exc:  # a pseudo-terminal has no modem lines
                if exc.errno not in (errno.ENOTTY, errno.EINVAL):
                    raise
        except (OSError, serial.SerialException) as exc:
            ser.close()
            if "exclusively lock" in str(exc):
                raise PortInUseError(
                    f"serial port {port!r} is in use by another process (it holds the port "
                    f"exclusively); stop that client first") from exc
            # pyserial nests the OS error, path and all, in its own text: say the reason once
            reason = os.strerror(exc.errno) if isinstance(exc.errno, int) else str(exc)
            raise ConnectionLostError(f"cannot open serial port {port!r}: {reason}") from exc
        self._ser = ser
        log.info("opened serial port %s (%d baud, RTS/CTS)", port, BAUD_RATE)

    def write(self, data: bytes) -> None:
        try:
            self._ser.write(data)
        except (OSError, self._serial_error) as exc:
            raise ConnectionLostError(f"writing to {self.port!r} failed: {exc}") from exc

    def read(self, timeout: float) -> bytes:
        try:
            timeout = max(timeout, 0.0)
            if self._ser.timeout != timeout:  # pyserial reconfigures the port on every change
                self._ser.timeout = timeout
            first = self._ser.read(1)
            if not first:
                return b""
            waiting = self._ser.in_waiting
            return first + (self._ser.read(waiting) if waiting else b"")
        except (OSError, self._serial_error, TypeError) as exc:
            # pyserial raises SerialException when the other end of a pty has gone, and
            # TypeError when the port was closed under a reader
            raise ConnectionLostError(f"reading from {self.port!r} failed: {exc}") from exc

    def close(self) -> None:
        if self._ser.is_open:
            log.debug("closing serial port %s", self.port)
        self._ser.close()


class SpyTransport:
    """Wrap a transport and log every frame in hex, with its APT name, to ``stream``."""

    def __init__(self, inner: Transport, stream: TextIO | None = None) -> None:
        self.inner = inner
        self.stream = stream if stream is not None else sys.stderr
        self._tx = FrameParser(expect_dest=DEVICE)
        self._rx = FrameParser(expect_dest=HOST)
        self._t0 = time.monotonic()

    def __getattr__(self, name: str) -> Any:  # reach the inner transport's extras (simulator)
        return getattr(self.inner, name)

    @property
    def speedup(self) -> float:
        return self.inner.speedup

    def _log(self, direction: str, data: bytes, parser: FrameParser) -> None:
        names = ", ".join(str(f) for f in parser.feed(data))
        t = time.monotonic() - self._t0
        self.stream.write(f"{t:9.4f} {direction} {data.hex(' ')}" + (f"  {names}" if names else "")
                          + "\n")
        self.stream.flush()

    def write(self, data: bytes) -> None:
        self._log("TX", data, self._tx)
        self.inner.write(data)

    def read(self, timeout: float) -> bytes:
        data = self.inner.read(timeout)
        if data:
            self._log("RX", data, self._rx)
        return data

    def close(self) -> None:
        self.inner.close()


def open_transport(url: str, *, actuator: str | None = None) -> Transport:
    """The transport a URL or port path names (grammar in the module docstring).

    ``actuator`` is the actuator the driver expects: a simulator whose URL names none
    simulates that one (hardware has its own).
    """
    if not isinstance(url, str) or not url:
        raise StageError(f"stage URL must be a non-empty string, got {url!r}")
    if url.startswith("spy://"):
        return SpyTransport(open_transport(url[len("spy://"):], actuator=actuator))
    if url.startswith("sim://"):
        from stage.simlink import SimTransport

        return SimTransport.from_url(url, actuator=actuator)
    if url.startswith("serial://"):
        path = url[len("serial://"):]
        if not path:
            raise StageError(f"serial URL needs a device path, e.g. serial:///dev/ttyUSB0: {url!r}")
        return SerialTransport(path)
    if "://" in url:
        scheme = url.split("://", 1)[0]
        raise StageError(
            f"unknown stage URL scheme {scheme!r} in {url!r}; use a port path, serial://PATH, "
            "sim:// or spy://URL"
        )
    return SerialTransport(url)


__all__ = ["BAUD_RATE", "SerialTransport", "SpyTransport", "Transport", "open_transport"]
