"""Byte transcripts of every driver operation: what is sent, what comes back, every pair used.

Each expected host frame is written out in hex *and* compared with the frame the independent
``thorlabs_apt_protocol`` package builds for the same request, so the bytes are checked against
an implementation not written here.
"""

from __future__ import annotations

import time

import pytest
import thorlabs_apt_protocol as apt

from stage import messages as m
from stage.errors import LimitError
from stage.kdc101 import KDC101
from stage.messages import MsgId
from tests.helpers.stage import ScriptedTransport

D, H = 0x50, 0x01  # device and host addresses
VEL = m.VelParams(0, 396, 1777857)  # 1.5 mm/s², 2.3 mm/s
HOME = m.HomeParams(2, 1, 772981, 10366)


def _status(position: int, bits: int = 0x80002500) -> bytes:
    return m.pack_dcstatus(m.DcStatus(position, 0, bits))


OPEN = [
    (bytes.fromhex("18 00 00 00 50 01"), b""),  # HW_NO_FLASH_PROGRAMMING
    (bytes.fromhex("12 00 00 00 50 01"), b""),  # HW_STOP_UPDATEMSGS
    (bytes.fromhex("14 04 01 00 50 01"),  # MOT_REQ_VELPARAMS
     m.reply(MsgId.MOT_GET_VELPARAMS, data=m.pack_velparams(VEL))),
    (bytes.fromhex("41 04 01 00 50 01"),  # MOT_REQ_HOMEPARAMS
     m.reply(MsgId.MOT_GET_HOMEPARAMS, data=m.pack_homeparams(HOME))),
]
REQ_POS = bytes.fromhex("11 04 01 00 50 01")


def _pos_reply(counts: int) -> bytes:
    return m.reply(MsgId.MOT_GET_POSCOUNTER, data=m.pack_chan_i32(counts))


def _run(pairs, operation):
    transport = ScriptedTransport(OPEN + pairs)
    stage = KDC101(transport, url="transcript").open()
    try:
        result = operation(stage)
    finally:
        stage.close()
    assert transport.pairs == [], f"transcript not used up: {transport.pairs}"
    return result, transport


def test_open_matches_the_independent_implementation():
    expected = [apt.hw_no_flash_programming(D, H), apt.hw_stop_updatemsgs(D, H),
                apt.mot_req_velparams(D, H, 1), apt.mot_req_homeparams(D, H, 1)]
    assert [sent for sent, _ in OPEN] == expected
    _, transport = _run([], lambda s: None)
    assert transport.written == expected
    assert transport.closed


def test_identify():
    info = m.HwInfo(27000123, "KDC101", 16, (3, 0, 10), "APT DC Motor Controller", 1, 0, 1)
    req = bytes.fromhex("05 00 00 00 50 01")
    assert req == apt.hw_req_info(D, H)
    got, _ = _run([(req, m.reply(MsgId.HW_GET_INFO, data=m.pack_info(info)))],
                  lambda s: s.identify())
    assert (got.model, got.serial, got.firmware, got.actuator) == ("KDC101", "27000123",
                                                                  "3.0.10", "Z925")
    assert got.travel_mm == (0.0, 25.0)


def test_position_and_status():
    assert REQ_POS == apt.mot_req_poscounter(D, H, 1)
    req_status = bytes.fromhex("90 04 01 00 50 01")
    assert req_status == apt.mot_req_dcstatusupdate(D, H, 1)
    pairs = [(REQ_POS, _pos_reply(34555)),
             (req_status, m.reply(MsgId.MOT_GET_DCSTATUSUPDATE, data=_status(-34555, 0x80000520)))]
    (pos, st), _ = _run(pairs, lambda s: (s.position(), s.status()))
    assert pos == pytest.approx(1.0000012, abs=1e-7)
    assert st.position_mm == pytest.approx(-1.0000012, abs=1e-7)
    assert st.flags == ("moving_forward", "motor_connected", "homed", "enabled")
    assert st.moving and st.homed and st.enabled and not st.at_limit


def test_enable_and_disable():
    enable = bytes.fromhex("10 02 01 01 50 01")
    disable = bytes.fromhex("10 02 01 02 50 01")
    req = bytes.fromhex("11 02 01 00 50 01")
    assert enable == apt.mod_set_chanenablestate(D, H, 1, 1)
    assert disable == apt.mod_set_chanenablestate(D, H, 1, 2)
    assert req == apt.mod_req_chanenablestate(D, H, 1)
    pairs = [(enable, b""), (req, m.reply(MsgId.MOD_GET_CHANENABLESTATE, 1, 1)),
             (disable, b""), (req, m.reply(MsgId.MOD_GET_CHANENABLESTATE, 1, 2))]
    _run(pairs, lambda s: (s.enable(True), s.enable(False)))


def test_home_waits_for_move_homed():
    home = bytes.fromhex("43 04 01 00 50 01")
    assert home == apt.mot_move_home(D, H, 1)
    _run([(home, m.reply(MsgId.MOT_MOVE_HOMED, 1))], lambda s: s.home())


def test_move_absolute_verifies_against_the_counter():
    move = bytes.fromhex("53 04 06 00 d0 01 01 00 fb 86 00 00")  # 34555 counts = 1.0 mm
    assert move == apt.mot_move_absolute(D, H, 1, 34555)
    pairs = [(REQ_POS, _pos_reply(0)), (REQ_POS, _pos_reply(0)),  # two agreeing readings
             (move, m.reply(MsgId.MOT_MOVE_COMPLETED, data=_status(34555))),
             (REQ_POS, _pos_reply(34555))]
    got, _ = _run(pairs, lambda s: s.move_absolute(1.0))
    assert got == pytest.approx(34555 / 34554.96)


def test_move_relative_is_sent_as_an_absolute_target():
    move = apt.mot_move_absolute(D, H, 1, 34555 + 1037)  # +30 µm = 1036.6 counts
    pairs = [(REQ_POS, _pos_reply(34555)), (REQ_POS, _pos_reply(34555)),
             (move, m.reply(MsgId.MOT_MOVE_COMPLETED, data=_status(35592))),
             (REQ_POS, _pos_reply(35592))]
    got, _ = _run(pairs, lambda s: s.move_relative(0.030))
    assert got == pytest.approx(1.030, abs=29e-6)  # within one count


def test_stop_immediate_and_profiled():
    immediate = bytes.fromhex("65 04 01 01 50 01")
    profiled = bytes.fromhex("65 04 01 02 50 01")
    assert immediate == apt.mot_move_stop(D, H, 1, 1)
    assert profiled == apt.mot_move_stop(D, H, 1, 2)
    stopped = m.reply(MsgId.MOT_MOVE_STOPPED, data=_status(100))
    _run([(immediate, stopped), (profiled, stopped)],
         lambda s: (s.stop(immediate=True), s.stop(immediate=False)))


def test_velocity_parameters():
    new = m.VelParams(0, 264, 772981)  # 1 mm/s², 1 mm/s
    setp = m.command(MsgId.MOT_SET_VELPARAMS, data=m.pack_velparams(new))
    assert setp == apt.mot_set_velparams(D, H, 1, 0, 264, 772981)
    pairs = [(setp, b""), (bytes.fromhex("14 04 01 00 50 01"),
                           m.reply(MsgId.MOT_GET_VELPARAMS, data=m.pack_velparams(new)))]
    (v, a), _ = _run(pairs, lambda s: s.set_velocity_params(1.0, 1.0))
    assert v == pytest.approx(1.0, abs=1e-6)
    assert a == pytest.approx(1.0, abs=3e-3)


def test_velocity_parameters_validation():
    transport = ScriptedTransport(OPEN)
    with KDC101(transport) as stage:
        with pytest.raises(Exception, match="velocity 9 mm/s"):
            stage.set_velocity_params(9, 1.0)
        with pytest.raises(Exception, match="acceleration 0"):
            stage.set_velocity_params(1.0, 0)


def test_periodic_updates_are_acknowledged():
    start = bytes.fromhex("11 00 00 00 50 01")
    ack = bytes.fromhex("92 04 00 00 50 01")
    assert start == apt.hw_start_updatemsgs(D, H)
    assert ack == apt.mot_ack_dcstatusupdate(D, H)
    periodic = m.reply(MsgId.MOT_GET_DCSTATUSUPDATE, data=_status(0))
    stop = bytes.fromhex("12 00 00 00 50 01")
    transport = ScriptedTransport(OPEN + [(start, periodic), (ack, b""), (stop, b"")])
    stage = KDC101(transport, updates=True).open()
    deadline = time.monotonic() + 2
    while transport.pairs[:1] != [(stop, b"")] and time.monotonic() < deadline:
        time.sleep(0.01)
    stage.close()
    assert transport.pairs == []


def test_out_of_travel_sends_nothing():
    transport = ScriptedTransport(OPEN)
    with KDC101(transport) as stage:
        sent = len(transport.written)
        with pytest.raises(LimitError, match=r"25.500000 mm is outside the travel 0–25 mm"):
            stage.move_absolute(25.5)
        with pytest.raises(LimitError, match="outside the travel"):
            stage.move_absolute(-0.001)
        with pytest.raises(LimitError, match="finite"):
            stage.move_absolute(float("nan"))
        assert len(transport.written) == sent
