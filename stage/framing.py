"""Splitting a byte stream into APT frames, resynchronising after garbage or a partial frame.

The APT protocol has no start byte and no checksum, so a reader can only recognise a frame by
its header: a known message id, plausible addresses, and (for the long form) exactly the data
length that message has. When the bytes at the front of the buffer do not look like a header,
one byte is discarded and the search goes on; a frame whose channel field is not channel 1 is
discarded the same way. A partial frame at the end stays in the buffer until the rest arrives.

>>> from stage.messages import MsgId, reply
>>> parser = FrameParser(expect_dest=0x01)
>>> frames = parser.feed(b"\\xff\\x00" + reply(MsgId.MOT_MOVE_HOMED, 1))
>>> [f.name for f in frames], parser.discarded
(['MOT_MOVE_HOMED'], 2)
"""

from __future__ import annotations

import struct

from stage.messages import (
    CHANNEL,
    DATA_LENGTH,
    DEVICE,
    EITHER_FORM,
    HEADER_SIZE,
    HOST,
    LONG_FORM,
    Frame,
    MsgId,
)

_KNOWN_IDS = frozenset(int(m) for m in MsgId)
#: messages whose data packet starts with the channel as a u16
_CHANNEL_FIRST = frozenset(DATA_LENGTH) - {MsgId.HW_GET_INFO, MsgId.HW_RICHRESPONSE}
#: header-only messages whose param1 is the channel
_CHANNEL_PARAM = frozenset(
    {MsgId.MOD_SET_CHANENABLESTATE, MsgId.MOD_REQ_CHANENABLESTATE, MsgId.MOD_GET_CHANENABLESTATE,
     MsgId.MOT_REQ_POSCOUNTER, MsgId.MOT_REQ_ENCCOUNTER, MsgId.MOT_REQ_VELPARAMS,
     MsgId.MOT_REQ_HOMEPARAMS, MsgId.MOT_MOVE_HOME, MsgId.MOT_MOVE_HOMED,
     MsgId.MOT_MOVE_STOP, MsgId.MOT_REQ_DCSTATUSUPDATE, MsgId.MOT_REQ_STATUSBITS,
     MsgId.MOT_REQ_LIMSWITCHPARAMS}
)


def header_length(buf: bytes | bytearray, *, expect_dest: int, expect_source: int) -> int | None:
    """Total frame length if ``buf`` starts with a plausible header, else ``None``.

    Parameters
    ----------
    buf : bytes
        At least :data:`~stage.messages.HEADER_SIZE` bytes.
    expect_dest, expect_source : int
        The addresses a frame in this direction must carry (host 0x01, device 0x50).
    """
    msg_id, length, dest, source = struct.unpack_from("<HHBB", buf)
    if msg_id not in _KNOWN_IDS or source != expect_source:
        return None
    if dest & LONG_FORM:
        if dest & ~LONG_FORM != expect_dest or DATA_LENGTH.get(msg_id) != length:
            return None
        return HEADER_SIZE + length
    if dest != expect_dest:
        return None
    if msg_id in DATA_LENGTH and msg_id not in EITHER_FORM:
        return None  # this message always carries data
    if msg_id in _CHANNEL_PARAM and buf[2] != CHANNEL:
        return None
    return HEADER_SIZE


def decode_frame(raw: bytes) -> Frame:
    """A :class:`Frame` from exactly one frame's bytes (as delimited by :func:`header_length`)."""
    msg_id, p1, p2, dest, source = struct.unpack_from("<HBBBB", raw)
    if dest & LONG_FORM:
        return Frame(msg_id, dest & ~LONG_FORM, source, data=bytes(raw[HEADER_SIZE:]))
    return Frame(msg_id, dest, source, p1, p2)


def split_frames(
    buf: bytes | bytearray, *, expect_dest: int, expect_source: int
) -> tuple[list[Frame], int, int]:
    """Split as many whole frames as possible off the front of ``buf``.

    Returns
    -------
    frames : list of Frame
    consumed : int
        Bytes used (frames plus discarded garbage); the rest is an incomplete frame, kept.
    discarded : int
        Bytes skipped because they did not start a valid frame.
    """
    frames, consumed, discarded, _ = _split(buf, expect_dest, expect_source)
    return frames, consumed, discarded


def _split(buf: bytes | bytearray, expect_dest: int,
           expect_source: int) -> tuple[list[Frame], int, int, int]:
    """:func:`split_frames`, also counting the runs of discarded bytes (resynchronisations)."""
    frames: list[Frame] = []
    pos = discarded = runs = 0
    skipping = False
    n = len(buf)
    while n - pos >= HEADER_SIZE:
        size = header_length(buf[pos:pos + HEADER_SIZE], expect_dest=expect_dest,
                             expect_source=expect_source)
        if size is not None and n - pos < size:
            break  # a partial frame: wait for the rest
        if size is not None:
            frame = decode_frame(bytes(buf[pos:pos + size]))
            if frame.data is None or frame.msg_id not in _CHANNEL_FIRST or \
                    struct.unpack_from("<H", frame.data)[0] == CHANNEL:
                frames.append(frame)
                pos += size
                skipping = False
                continue
            # else a header that happened to fit, but its packet is not ours: resync
        pos += 1
        discarded += 1
        runs += 0 if skipping else 1
        skipping = True
    return frames, pos, discarded, runs


class FrameParser:
    """Accumulate bytes and hand out whole frames (the stateful shell around :func:`split_frames`).

    ``expect_dest`` is the address frames travel to: :data:`~stage.messages.HOST` for a driver
    reading a controller, :data:`~stage.messages.DEVICE` for a controller reading a host.
    """

    def __init__(self, *, expect_dest: int = HOST) -> None:
        if expect_dest not in (HOST, DEVICE):
            raise ValueError(
                f"expect_dest must be 0x01 (host) or 0x50 (device), got {expect_dest:#x}")
        self.expect_dest = expect_dest
        self.expect_source = DEVICE if expect_dest == HOST else HOST
        self._buf = bytearray()
        self.discarded = 0  #: bytes skipped so far while resynchronising
        self.resyncs = 0  #: runs of skipped bytes so far (each one a resynchronisation)
        self.frames = 0  #: frames decoded so far

    def feed(self, data: bytes) -> list[Frame]:
        """Add bytes; return the frames that are now complete."""
        self._buf += data
        frames, consumed, discarded, runs = _split(self._buf, self.expect_dest,
                                                   self.expect_source)
        del self._buf[:consumed]
        self.discarded += discarded
        self.resyncs += runs
        self.frames += len(frames)
        return frames

    @property
    def pending(self) -> int:
        """Bytes held back as the start of a frame not yet complete."""
        return len(self._buf)


__all__ = ["FrameParser", "decode_frame", "header_length", "split_frames"]
