"""APT message ids, frames, and the data packets a KDC101 uses, packed and unpacked with ``struct``.

Everything here is a pure function of bytes; nothing does I/O. The layouts follow the Thorlabs
*APT Controllers Host-Controller Communications Protocol* (issue 16) with its known misprints
corrected: MOT_MOVE_COMPLETED carries the 14-byte DC status packet, and the limit-switch
parameters reply is 22 bytes long.

A frame is a 6-byte little-endian header, optionally followed by a data packet::

    header only:  id_lo id_hi param1 param2 dest        source
    with data:    id_lo id_hi len_lo len_hi dest|0x80   source   + len bytes
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

HOST = 0x01  #: address of the host (this program)
DEVICE = 0x50  #: address of a K-Cube's motherboard (the KDC101 itself)
CHANNEL = 1  #: the KDC101 has one channel
HEADER_SIZE = 6
LONG_FORM = 0x80  #: set in the dest byte when a data packet follows


class MsgId(IntEnum):
    """The APT messages this package sends or understands."""

    HW_DISCONNECT = 0x0002
    HW_REQ_INFO = 0x0005
    HW_GET_INFO = 0x0006
    HW_START_UPDATEMSGS = 0x0011
    HW_STOP_UPDATEMSGS = 0x0012
    HW_NO_FLASH_PROGRAMMING = 0x0018
    HW_RESPONSE = 0x0080
    HW_RICHRESPONSE = 0x0081
    MOD_SET_CHANENABLESTATE = 0x0210
    MOD_REQ_CHANENABLESTATE = 0x0211
    MOD_GET_CHANENABLESTATE = 0x0212
    MOD_IDENTIFY = 0x0223
    MOT_SET_ENCCOUNTER = 0x0409
    MOT_REQ_ENCCOUNTER = 0x040A
    MOT_GET_ENCCOUNTER = 0x040B
    MOT_SET_POSCOUNTER = 0x0410
    MOT_REQ_POSCOUNTER = 0x0411
    MOT_GET_POSCOUNTER = 0x0412
    MOT_SET_VELPARAMS = 0x0413
    MOT_REQ_VELPARAMS = 0x0414
    MOT_GET_VELPARAMS = 0x0415
    MOT_SET_LIMSWITCHPARAMS = 0x0423
    MOT_REQ_LIMSWITCHPARAMS = 0x0424
    MOT_GET_LIMSWITCHPARAMS = 0x0425
    MOT_REQ_STATUSBITS = 0x0429
    MOT_GET_STATUSBITS = 0x042A
    MOT_SET_HOMEPARAMS = 0x0440
    MOT_REQ_HOMEPARAMS = 0x0441
    MOT_GET_HOMEPARAMS = 0x0442
    MOT_MOVE_HOME = 0x0443
    MOT_MOVE_HOMED = 0x0444
    MOT_MOVE_RELATIVE = 0x0448
    MOT_MOVE_ABSOLUTE = 0x0453
    MOT_MOVE_COMPLETED = 0x0464
    MOT_MOVE_STOP = 0x0465
    MOT_MOVE_STOPPED = 0x0466
    MOT_REQ_DCSTATUSUPDATE = 0x0490
    MOT_GET_DCSTATUSUPDATE = 0x0491
    MOT_ACK_DCSTATUSUPDATE = 0x0492


#: data-packet length of every long-form message; ids missing here are header-only
DATA_LENGTH: dict[int, int] = {
    MsgId.HW_GET_INFO: 84,
    MsgId.HW_RICHRESPONSE: 68,
    MsgId.MOT_SET_ENCCOUNTER: 6,
    MsgId.MOT_GET_ENCCOUNTER: 6,
    MsgId.MOT_SET_POSCOUNTER: 6,
    MsgId.MOT_GET_POSCOUNTER: 6,
    MsgId.MOT_SET_VELPARAMS: 14,
    MsgId.MOT_GET_VELPARAMS: 14,
    MsgId.MOT_SET_LIMSWITCHPARAMS: 16,
    MsgId.MOT_GET_LIMSWITCHPARAMS: 22,
    MsgId.MOT_GET_STATUSBITS: 6,
    MsgId.MOT_SET_HOMEPARAMS: 14,
    MsgId.MOT_GET_HOMEPARAMS: 14,
    MsgId.MOT_MOVE_RELATIVE: 6,
    MsgId.MOT_MOVE_ABSOLUTE: 6,
    MsgId.MOT_MOVE_COMPLETED: 14,
    MsgId.MOT_MOVE_STOPPED: 14,
    MsgId.MOT_GET_DCSTATUSUPDATE: 14,
}

#: messages that may come either header-only or with their data packet
EITHER_FORM: frozenset[int] = frozenset(
    {MsgId.MOT_MOVE_RELATIVE, MsgId.MOT_MOVE_ABSOLUTE, MsgId.MOT_MOVE_COMPLETED,
     MsgId.MOT_MOVE_STOPPED}
)


def message_name(msg_id: int) -> str:
    """The APT name of a message id, or its hex value when unknown."""
    try:
        return MsgId(msg_id).name
    except ValueError:
        return f"0x{msg_id:04X}"


@dataclass(frozen=True)
class Frame:
    """One APT message: header fields and, for the long form, the data packet."""

    msg_id: int
    dest: int
    source: int
    param1: int = 0
    param2: int = 0
    data: bytes | None = None

    @property
    def name(self) -> str:
        return message_name(self.msg_id)

    def to_bytes(self) -> bytes:
        """The frame on the wire."""
        if self.data is None:
            return struct.pack(
                "<HBBBB", self.msg_id, self.param1 & 0xFF, self.param2 & 0xFF, self.dest,
                self.source,
            )
        return (
            struct.pack("<HHBB", self.msg_id, len(self.data), self.dest | LONG_FORM, self.source)
            + self.data
        )

    def __str__(self) -> str:
        if self.data is None:
            return f"{self.name}(param1={self.param1}, param2={self.param2})"
        return f"{self.name}[{len(self.data)} bytes]"


def command(msg_id: int, param1: int = 0, param2: int = 0, *, data: bytes | None = None,
            dest: int = DEVICE, source: int = HOST) -> bytes:
    """Bytes of a message from the host to the controller (or, with swapped addresses, back)."""
    return Frame(msg_id, dest, source, param1, param2, data).to_bytes()


def reply(msg_id: int, param1: int = 0, param2: int = 0, *, data: bytes | None = None) -> bytes:
    """Bytes of a message from the controller to the host."""
    return command(msg_id, param1, param2, data=data, dest=HOST, source=DEVICE)


# --- status bits --------------------------------------------------------------------------------
#: the one table of status bits (0x0491, 0x042A and end-of-move packets): mask -> name.
#: The document calls 0x01 and 0x10 "forward"; on a KDC101 with a Z8/Z9 actuator they are the home
#: side (decreasing position), which is how existing clients read them, so they are named so here.
STATUS_BITS: dict[int, str] = {
    0x00000001: "limit_reverse",
    0x00000002: "limit_forward",
    0x00000004: "soft_limit_reverse",
    0x00000008: "soft_limit_forward",
    0x00000010: "moving_reverse",
    0x00000020: "moving_forward",
    0x00000040: "jogging_reverse",
    0x00000080: "jogging_forward",
    0x00000100: "motor_connected",
    0x00000200: "homing",
    0x00000400: "homed",
    0x00001000: "tracking",
    0x00002000: "settled",
    0x00004000: "motion_error",
    0x00008000: "instrument_error",
    0x01000000: "current_limit",
    0x20000000: "active",
    0x80000000: "enabled",
}
BIT: dict[str, int] = {name: mask for mask, name in STATUS_BITS.items()}
MOVING_MASK = BIT["moving_reverse"] | BIT["moving_forward"] | BIT["jogging_reverse"] | \
    BIT["jogging_forward"] | BIT["homing"]


def status_flags(bits: int) -> tuple[str, ...]:
    """Names of the set status bits, in the order of :data:`STATUS_BITS`."""
    return tuple(name for mask, name in STATUS_BITS.items() if bits & mask)


def status_bits(*names: str) -> int:
    """The status word with the named bits set (inverse of :func:`status_flags`)."""
    word = 0
    for name in names:
        try:
            word |= BIT[name]
        except KeyError:
            raise ValueError(f"unknown status bit {name!r}; known: {sorted(BIT)}") from None
    return word


# --- data packets -------------------------------------------------------------------------------
_DCSTATUS = struct.Struct("<HihHI")  # chan, position, velocity, reserved, status bits
_CHAN_I32 = struct.Struct("<Hi")  # chan + one long (counters, moves, status bits)
_CHAN_U32 = struct.Struct("<HI")  # chan + status bits
_VELPARAMS = struct.Struct("<Hiii")  # chan, min velocity, acceleration, max velocity
_HOMEPARAMS = struct.Struct("<HHHii")  # chan, direction, limit switch, velocity, offset
_LIMSWITCH = struct.Struct("<HHHiiH6x")  # the 22-byte reply (16 meaningful bytes)
_INFO = struct.Struct("<i8sH4B48s12xHHH")  # serial, model, type, fw, notes, -, hw, mod, chans
_RICH = struct.Struct("<HH64s")  # msg ident, code, notes


@dataclass(frozen=True)
class DcStatus:
    """The 14-byte DC status packet: position (counts), velocity (units/65536), status bits."""

    position: int
    velocity: int
    bits: int
    channel: int = CHANNEL

    @property
    def flags(self) -> tuple[str, ...]:
        return status_flags(self.bits)


def pack_dcstatus(status: DcStatus) -> bytes:
    return _DCSTATUS.pack(status.channel, status.position, status.velocity, 0, status.bits)


def unpack_dcstatus(data: bytes) -> DcStatus:
    channel, position, velocity, _reserved, bits = _DCSTATUS.unpack(data)
    return DcStatus(position, velocity, bits, channel)


def pack_chan_i32(value: int, channel: int = CHANNEL) -> bytes:
    """Channel + a signed 32-bit value: move targets, distances, position and encoder counters."""
    return _CHAN_I32.pack(channel, value)


def unpack_chan_i32(data: bytes) -> tuple[int, int]:
    """``(channel, value)`` of a channel + i32 packet."""
    return _CHAN_I32.unpack(data)


def pack_statusbits(bits: int, channel: int = CHANNEL) -> bytes:
    """MOT_GET_STATUSBITS packet: channel + the status word (u32)."""
    return _CHAN_U32.pack(channel, bits)


def unpack_statusbits(data: bytes) -> int:
    return _CHAN_U32.unpack(data)[1]


@dataclass(frozen=True)
class VelParams:
    """Velocity profile in APT units (see :mod:`stage.units` for the scaling)."""

    min_velocity: int
    acceleration: int
    max_velocity: int
    channel: int = CHANNEL


def pack_velparams(p: VelParams) -> bytes:
    return _VELPARAMS.pack(p.channel, p.min_velocity, p.acceleration, p.max_velocity)


def unpack_velparams(data: bytes) -> VelParams:
    channel, vmin, acc, vmax = _VELPARAMS.unpack(data)
    return VelParams(vmin, acc, vmax, channel)


@dataclass(frozen=True)
class HomeParams:
    """Homing: direction (2 = reverse), limit switch (1 = reverse), velocity, offset (counts)."""

    direction: int
    limit_switch: int
    velocity: int
    offset: int
    channel: int = CHANNEL


def pack_homeparams(p: HomeParams) -> bytes:
    return _HOMEPARAMS.pack(p.channel, p.direction, p.limit_switch, p.velocity, p.offset)


def unpack_homeparams(data: bytes) -> HomeParams:
    channel, direction, switch, velocity, offset = _HOMEPARAMS.unpack(data)
    return HomeParams(direction, switch, velocity, offset, channel)


def pack_limswitch(cw_hard: int, ccw_hard: int, cw_soft: int, ccw_soft: int, mode: int) -> bytes:
    return _LIMSWITCH.pack(CHANNEL, cw_hard, ccw_hard, cw_soft, ccw_soft, mode)


@dataclass(frozen=True)
class HwInfo:
    """HW_GET_INFO: what the controller says it is."""

    serial: int
    model: str
    hw_type: int
    firmware: tuple[int, int, int]  #: (major, interim, minor)
    notes: str
    hw_version: int
    mod_state: int
    channels: int

    @property
    def firmware_text(self) -> str:
        return ".".join(str(v) for v in self.firmware)


def pack_info(info: HwInfo) -> bytes:
    major, interim, minor = info.firmware
    return _INFO.pack(
        info.serial, info.model.encode("ascii"), info.hw_type, minor, interim, major, 0,
        info.notes.encode("ascii"), info.hw_version, info.mod_state, info.channels,
    )


def _text(raw: bytes) -> str:
    return raw.split(b"\x00", 1)[0].decode("ascii", errors="replace").strip()


def unpack_info(data: bytes) -> HwInfo:
    serial, model, hw_type, minor, interim, major, _, notes, hw, mod, chans = _INFO.unpack(data)
    return HwInfo(serial, _text(model), hw_type, (major, interim, minor), _text(notes), hw, mod,
                  chans)


@dataclass(frozen=True)
class RichResponse:
    """HW_RICHRESPONSE: the message that evoked it (0 if none), an error code and a text."""

    msg_ident: int
    code: int
    notes: str


def pack_richresponse(r: RichResponse) -> bytes:
    return _RICH.pack(r.msg_ident, r.code, r.notes.encode("ascii"))


def unpack_richresponse(data: bytes) -> RichResponse:
    ident, code, notes = _RICH.unpack(data)
    return RichResponse(ident, code, _text(notes))


__all__ = [
    "BIT", "CHANNEL", "DATA_LENGTH", "DEVICE", "EITHER_FORM", "HEADER_SIZE", "HOST", "MOVING_MASK",
    "STATUS_BITS", "DcStatus", "Frame", "HomeParams", "HwInfo", "MsgId", "RichResponse",
    "VelParams", "command", "message_name", "pack_chan_i32", "pack_dcstatus", "pack_homeparams",
    "pack_info", "pack_limswitch", "pack_richresponse", "pack_statusbits", "pack_velparams",
    "reply", "status_bits",
    "status_flags", "unpack_chan_i32", "unpack_dcstatus", "unpack_homeparams", "unpack_info",
    "unpack_richresponse", "unpack_statusbits",
    "unpack_velparams",
]
