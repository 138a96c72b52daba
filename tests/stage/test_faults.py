"""Injected faults: the driver recovers (resynchronises, resends) or raises the right error."""

from __future__ import annotations

import _thread
import threading
import time

import pytest

from stage import messages as m
from stage.errors import (
    ConnectionLostError,
    DeviceError,
    MotionError,
    StageTimeoutError,
)
from stage.kdc101 import KDC101
from stage.messages import MsgId
from tests.helpers.stage import ScriptedTransport, make_sim


def _open(transport, **kw) -> KDC101:
    kw.setdefault("reply_timeout_s", 0.1)
    return KDC101(transport, url="sim://", margin_s=0.3,
                  speedup=transport.device.clock.time_scale, **kw).open()


def _later(seconds: float, fn) -> threading.Timer:
    timer = threading.Timer(seconds, fn)
    timer.start()
    return timer


@pytest.mark.parametrize("kind", ["corrupt", "drop", "delay"])
def test_frame_faults_are_survived(kind):
    transport = make_sim(fault_rate=0.15, kinds=(kind,), seed=11)
    with _open(transport) as stage:
        stage.home()
        for target in (1.0, 1.03, 0.5, 7.25, 7.22):
            got = stage.move_absolute(target)
            assert got == pytest.approx(target, abs=0.5e-3)
            assert transport.device.true_position_mm() == pytest.approx(target, abs=0.5e-3)
    assert transport.link.log.total > 0  # faults were really injected
    if kind != "delay":
        assert stage.conn.parser.discarded > 0 or transport.link.log.counts.get(f"{kind}_in")


def test_garbage_before_a_reply_is_skipped():
    vel = m.reply(MsgId.MOT_GET_VELPARAMS, data=m.pack_velparams(m.VelParams(0, 396, 1777857)))
    home = m.reply(MsgId.MOT_GET_HOMEPARAMS, data=m.pack_homeparams(m.HomeParams(2, 1, 772981, 1)))
    pos = m.reply(MsgId.MOT_GET_POSCOUNTER, data=m.pack_chan_i32(42))
    transport = ScriptedTransport([
        (m.command(MsgId.HW_NO_FLASH_PROGRAMMING), b"\x91\x04\x0e"),  # a partial frame
        (m.command(MsgId.HW_STOP_UPDATEMSGS), b""),
        (m.command(MsgId.MOT_REQ_VELPARAMS, 1), b"\xde\xad" + vel),
        (m.command(MsgId.MOT_REQ_HOMEPARAMS, 1), home[:7]),
        (m.command(MsgId.MOT_REQ_HOMEPARAMS, 1), home),  # the first reply was cut: resent
        (m.command(MsgId.MOT_REQ_POSCOUNTER, 1), b"\x00" * 3 + pos),
    ])
    with KDC101(transport, reply_timeout_s=0.1) as stage:
        assert stage.position() == pytest.approx(42 / 34554.96)
    assert transport.pairs == []
    assert stage.conn.parser.discarded > 0
    stats = stage.link_stats  # six writes, one of them the resent request for HOMEPARAMS
    assert (stats.sends, stats.resends) == (6, 1)
    assert stats.resyncs >= 1 and stats.garbled_bytes == stage.conn.parser.discarded


def test_delayed_replies_within_the_timeout_are_fine_beyond_it_time_out():
    transport = make_sim(time_scale=1.0)
    with _open(transport, reply_timeout_s=0.3, tries=2) as stage:
        transport.link.delay_replies(0.1)
        assert stage.position() == pytest.approx(0.0)
        transport.link.delay_replies(30.0)
        t0 = time.monotonic()
        with pytest.raises(StageTimeoutError, match="MOT_GET_POSCOUNTER reply to the position "
                                                    "counter .* after 2 tries of 0.30 s"):
            stage.position()
        assert time.monotonic() - t0 < 1.5


def test_a_stalled_move_times_out_and_is_stopped():
    transport = make_sim()
    with _open(transport) as stage:
        stage.home()
        transport.device.stall_next_move()
        with pytest.raises(StageTimeoutError, match="waiting for the end of the move to "
                                                    r"2.000000 mm.*still reports motion"):
            stage.move_absolute(2.0)
        assert not transport.device.moving  # the driver stopped the motor
        assert 0.5 < transport.device.true_position_mm() < 1.5  # stalled half-way
        assert stage.move_absolute(2.0) == pytest.approx(2.0, abs=1e-4)  # and it recovers


def test_a_limit_switch_hit_mid_move_is_a_motion_error():
    transport = make_sim()
    with _open(transport) as stage:
        stage.home()
        transport.device.trip_limit_next_move()
        with pytest.raises(MotionError, match=r"move to 4.000000 mm ended at 2.0\d+ mm: "
                                              "limit_forward"):
            stage.move_absolute(4.0)
        assert stage.status().at_limit


def test_an_unsolicited_richresponse_is_raised():
    transport = make_sim(time_scale=5.0)
    with _open(transport) as stage:
        stage.home()
        transport.link.send_rich_response(10, "Motor error: excessive position error")
        time.sleep(0.1)
        with pytest.raises(DeviceError, match="error code 10: 'Motor error: excessive"):
            stage.position()
        assert stage.position() == pytest.approx(0.0)  # raised once, then cleared
        timer = _later(0.2, lambda: transport.link.send_rich_response(7, "Overcurrent", 0x0453))
        with pytest.raises(DeviceError, match="code 7 about MOT_MOVE_ABSOLUTE"):
            stage.move_absolute(20.0)  # ~10 s simulated, 2 s real: interrupted by the fault
        timer.join()
        time.sleep(0.05)
        assert not transport.device.moving  # the driver stopped the motor


def test_a_disconnect_is_an_error_never_a_hang():
    transport = make_sim(time_scale=5.0)
    stage = _open(transport)
    stage.home()
    timer = _later(0.2, transport.link.disconnect)
    t0 = time.monotonic()
    with pytest.raises(ConnectionLostError, match="disconnected"):
        stage.move_absolute(20.0)
    assert time.monotonic() - t0 < 1.0
    timer.join()
    with pytest.raises(ConnectionLostError):
        stage.position()
    stage.close()


def test_ctrl_c_during_a_move_stops_the_motor():
    transport = make_sim(time_scale=5.0)
    with _open(transport) as stage:
        stage.home()
        timer = _later(0.3, _thread.interrupt_main)
        with pytest.raises(KeyboardInterrupt):
            stage.move_absolute(20.0)
        timer.join()
        time.sleep(0.05)
        assert not transport.device.moving
        assert 0.5 < stage.position() < 15.0
