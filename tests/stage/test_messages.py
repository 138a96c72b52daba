"""Message packing and status bits, checked against the independent ``thorlabs_apt_protocol``."""

from __future__ import annotations

import io

import pytest
import thorlabs_apt_protocol as apt

from stage import messages as m
from stage.messages import MsgId


def _decode(data: bytes):
    """Decode controller-to-host bytes with the independent implementation."""
    return list(apt.Unpacker(io.BytesIO(data)))


def test_header_only_command_bytes():
    assert m.command(MsgId.MOT_MOVE_HOME, 1) == bytes.fromhex("43 04 01 00 50 01")
    assert m.command(MsgId.MOT_MOVE_HOME, 1) == apt.mot_move_home(0x50, 0x01, 1)
    assert m.command(MsgId.MOT_MOVE_STOP, 1, 2) == apt.mot_move_stop(0x50, 0x01, 1, 2)
    assert m.command(MsgId.HW_REQ_INFO) == apt.hw_req_info(0x50, 0x01)
    assert m.command(MsgId.MOT_ACK_DCSTATUSUPDATE) == apt.mot_ack_dcstatusupdate(0x50, 0x01)


def test_long_form_command_bytes():
    raw = m.command(MsgId.MOT_MOVE_ABSOLUTE, data=m.pack_chan_i32(34555))
    assert raw == bytes.fromhex("53 04 06 00 d0 01 01 00 fb 86 00 00")
    assert raw == apt.mot_move_absolute(0x50, 0x01, 1, 34555)
    neg = m.command(MsgId.MOT_MOVE_RELATIVE, data=m.pack_chan_i32(-1037))
    assert neg == apt.mot_move_relative(0x50, 0x01, 1, -1037)
    vel = m.command(MsgId.MOT_SET_VELPARAMS, data=m.pack_velparams(m.VelParams(0, 396, 1777857)))
    assert vel == apt.mot_set_velparams(0x50, 0x01, 1, 0, 396, 1777857)


def test_dcstatus_roundtrip_and_independent_decode():
    status = m.DcStatus(position=-123456, velocity=-27, bits=0x80000420)
    raw = m.reply(MsgId.MOT_MOVE_COMPLETED, data=m.pack_dcstatus(status))
    assert raw[:6] == bytes.fromhex("64 04 0e 00 81 50")  # the real form (the drawing is wrong)
    assert m.unpack_dcstatus(raw[6:]) == status
    (decoded,) = _decode(raw)
    assert decoded.msg == "mot_move_completed"
    assert (decoded.position, decoded.velocity, decoded.homed) == (-123456, -27, True)


def test_info_packs_84_bytes_that_decode_independently():
    info = m.HwInfo(27000001, "KDC101", 16, (3, 0, 10), "APT DC Motor Controller", 1, 0, 1)
    data = m.pack_info(info)
    assert len(data) == 84
    assert m.unpack_info(data) == info
    (decoded,) = _decode(m.reply(MsgId.HW_GET_INFO, data=data))
    assert decoded.serial_number == 27000001
    assert decoded.model_number.rstrip(b"\x00") == b"KDC101"
    assert list(decoded.firmware_version) == [3, 0, 10]  # (major, interim, minor)
    assert decoded.nchs == 1


def test_richresponse_roundtrip():
    r = m.RichResponse(0x0453, 10, "Motor error")
    raw = m.reply(MsgId.HW_RICHRESPONSE, data=m.pack_richresponse(r))
    assert m.unpack_richresponse(raw[6:]) == r
    (decoded,) = _decode(raw)
    assert (decoded.msg_ident, decoded.code) == (0x0453, 10)


def test_status_flags_table():
    assert m.status_flags(0x80002500) == ("motor_connected", "homed", "settled", "enabled")
    assert m.status_bits("homed", "enabled") == 0x80000400
    assert m.status_flags(m.status_bits(*m.BIT)) == tuple(m.STATUS_BITS.values())
    with pytest.raises(ValueError, match="unknown status bit"):
        m.status_bits("levitating")


def test_every_data_length_matches_its_packer():
    assert len(m.pack_dcstatus(m.DcStatus(0, 0, 0))) == m.DATA_LENGTH[MsgId.MOT_MOVE_STOPPED]
    assert len(m.pack_velparams(m.VelParams(0, 1, 2))) == m.DATA_LENGTH[MsgId.MOT_GET_VELPARAMS]
    hp = m.pack_homeparams(m.HomeParams(2, 1, 3, 4))
    assert len(hp) == m.DATA_LENGTH[MsgId.MOT_GET_HOMEPARAMS]
    assert len(m.pack_limswitch(2, 2, 1, 0, 1)) == m.DATA_LENGTH[MsgId.MOT_GET_LIMSWITCHPARAMS]
    assert len(m.pack_richresponse(m.RichResponse(0, 0, ""))) == 68


def test_message_names():
    assert m.message_name(0x0464) == "MOT_MOVE_COMPLETED"
    assert m.message_name(0x7777) == "0x7777"
    assert str(m.Frame(0x0443, 0x50, 0x01, 1)) == "MOT_MOVE_HOME(param1=1, param2=0)"
