"""The simulated controller, driven with raw frames and decoded with ``thorlabs_apt_protocol``."""

from __future__ import annotations

import io
import time

import pytest
import thorlabs_apt_protocol as apt

from stage import messages as m
from stage.errors import StageError
from stage.motion import Deceleration, Trapezoid
from stage.sim import UNACKED_LIMIT, SimKDC101, SimOptions
from stage.simlink import SimLink, parse_sim_url
from stage.units import Z925, move_duration_s

D, H = 0x50, 0x01


class Clock:
    """A clock the test moves by hand."""

    time_scale = 1.0

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def wall_seconds(self, s: float) -> float:
        return s


def _device(**options) -> tuple[SimKDC101, Clock]:
    clock = Clock()
    return SimKDC101(SimOptions(**options), clock=clock), clock


def _talk(link: SimLink, data: bytes) -> list:
    link.receive(data)
    return list(apt.Unpacker(io.BytesIO(link.collect())))


def test_identifies_as_a_kdc101():
    dev, _ = _device()
    (info,) = _talk(SimLink(dev), apt.hw_req_info(D, H))
    assert info.msg == "hw_get_info"
    assert info.model_number.rstrip(b"\x00") == b"KDC101"
    assert str(info.serial_number).startswith("27")


def test_starts_enabled_and_idle_with_active_clear():
    dev, _ = _device()
    link = SimLink(dev)
    (state,) = _talk(link, apt.mod_req_chanenablestate(D, H, 1))
    assert state.enabled
    (st,) = _talk(link, apt.mot_req_dcstatusupdate(D, H, 1))
    assert not (st.moving_forward or st.moving_reverse or st.homing or st.homed)
    assert not dev.status_word() & m.BIT["active"]


def test_move_is_flagged_in_the_very_next_status_and_completes_on_time():
    dev, clock = _device(start_mm=3.0)
    link = SimLink(dev)
    target = round(1.0 * Z925.counts_per_mm)
    assert _talk(link, apt.mot_move_absolute(D, H, 1, target)) == []
    (st,) = _talk(link, apt.mot_req_dcstatusupdate(D, H, 1))
    # thorlabs_apt_protocol names bits by the document: its "moving_reverse" is 0x20, which on a
    # Z8/Z9 is increasing position (see stage.messages.STATUS_BITS)
    assert st.moving_reverse and not st.moving_forward
    assert dev.status_word() & m.BIT["moving_forward"] and dev.status_word() & m.BIT["active"]
    duration = move_duration_s(1.0, 2.3, 1.5)
    clock.t = duration * 0.999
    assert link.collect() == b""
    clock.t = duration + 1e-6
    raw = link.collect()
    assert raw[:6] == bytes.fromhex("64 04 0e 00 81 50")  # MOT_MOVE_COMPLETED + 14-byte status
    (done,) = apt.Unpacker(io.BytesIO(raw))
    assert done.msg == "mot_move_completed" and done.position == target
    assert not (done.moving_forward or done.moving_reverse)
    assert not dev.status_word() & m.BIT["active"]


def test_homing_goes_to_the_reverse_limit_then_the_offset():
    dev, clock = _device(start_mm=2.0)
    link = SimLink(dev)
    _talk(link, apt.mot_move_home(D, H, 1))
    (st,) = _talk(link, apt.mot_req_dcstatusupdate(D, H, 1))
    assert st.homing and not st.homed
    assert st.moving_forward  # bit 0x10: decreasing position on a Z8/Z9
    seek = move_duration_s(2.0, 1.0, 1.5)
    clock.t = seek + 1e-6
    assert dev.advance() == []
    assert dev.motor_mm == pytest.approx(0.0) and dev.limit_bits == m.BIT["limit_reverse"]
    clock.t = seek + move_duration_s(Z925.home_offset_mm, 1.0, 1.5) + 1e-3
    (homed,) = apt.Unpacker(io.BytesIO(link.collect()))
    assert homed.msg == "mot_move_homed"
    (st,) = _talk(link, apt.mot_req_dcstatusupdate(D, H, 1))
    assert st.homed and not st.homing and st.position == 0
    assert dev.motor_mm == pytest.approx(Z925.home_offset_mm)


def test_periodic_updates_only_after_start_and_stop_without_keepalive():
    dev, clock = _device()
    link = SimLink(dev)
    clock.t = 1.0
    assert link.collect() == b""  # nothing unprompted before HW_START_UPDATEMSGS
    link.receive(apt.hw_start_updatemsgs(D, H))
    got = 0
    for i in range(1, 80):
        clock.t = 1.0 + 0.1 * i
        got += len(list(apt.Unpacker(io.BytesIO(link.collect()))))
    assert got == UNACKED_LIMIT  # then it falls silent until the host acknowledges
    link.receive(apt.mot_ack_dcstatusupdate(D, H))
    clock.t += 0.1
    assert len(list(apt.Unpacker(io.BytesIO(link.collect())))) == 1
    link.receive(apt.hw_stop_updatemsgs(D, H))
    clock.t += 1.0
    assert link.collect() == b""


def test_limit_switch_bounds_an_unhomed_move():
    dev, clock = _device(start_mm=1.0)
    link = SimLink(dev)
    link.receive(apt.mot_move_relative(D, H, 1, round(-3.0 * Z925.counts_per_mm)))
    clock.t = 10.0
    (stopped,) = apt.Unpacker(io.BytesIO(link.collect()))
    assert stopped.msg == "mot_move_stopped"
    assert stopped.forward_limit_switch  # bit 0x01: the home side on a Z8/Z9 (see messages)
    assert dev.motor_mm == pytest.approx(0.0)


def test_stop_immediate_and_profiled():
    dev, clock = _device(start_mm=0.0)
    link = SimLink(dev)
    link.receive(apt.mot_move_absolute(D, H, 1, round(10 * Z925.counts_per_mm)))
    clock.t = 2.0
    (stopped,) = _talk(link, apt.mot_move_stop(D, H, 1, 1))
    assert stopped.msg == "mot_move_stopped"
    at = dev.motor_mm
    assert 0 < at < 10
    link.receive(apt.mot_move_absolute(D, H, 1, round(10 * Z925.counts_per_mm)))
    clock.t = 5.0
    assert _talk(link, apt.mot_move_stop(D, H, 1, 2)) == []  # decelerating
    clock.t = 5.0 + 2.3 / 1.5 + 0.01
    (stopped,) = apt.Unpacker(io.BytesIO(link.collect()))
    assert stopped.msg == "mot_move_stopped" and not dev.moving


def test_encoder_quantisation_noise_and_backlash():
    dev, clock = _device(start_mm=5.0, noise_um=0.05, seed=3, backlash_um=2.0)
    link = SimLink(dev)
    readings = [_talk(link, apt.mot_req_poscounter(D, H, 1))[0].position for _ in range(200)]
    assert all(isinstance(r, int) for r in readings)
    spread_um = (max(readings) - min(readings)) * Z925.nm_per_count / 1000
    assert 0.05 < spread_um < 0.6  # a few counts of servo noise at rest
    link.receive(apt.mot_move_relative(D, H, 1, round(0.1 * Z925.counts_per_mm)))
    clock.t = 5.0
    link.collect()
    forward = dev.true_position_mm()
    link.receive(apt.mot_move_relative(D, H, 1, round(-0.1 * Z925.counts_per_mm)))
    clock.t = 10.0
    link.collect()
    back = dev.true_position_mm()
    assert forward - back == pytest.approx(0.1 - 0.002, abs=3e-5)  # the backlash is lost


def test_velparams_set_and_get():
    dev, _ = _device()
    link = SimLink(dev)
    link.receive(apt.mot_set_velparams(D, H, 1, 0, 264, 772981))
    (vp,) = _talk(link, apt.mot_req_velparams(D, H, 1))
    assert (vp.acceleration, vp.max_velocity) == (264, 772981)
    (hp,) = _talk(link, apt.mot_req_homeparams(D, H, 1))
    assert hp.home_velocity == 772981
    (ls,) = _talk(link, apt.mot_req_limswitchparams(D, H, 1))
    assert ls.msg == "mot_get_limswitchparams"


def test_motion_profiles():
    tri = Trapezoid(0.0, 0.0, 0.03, 2.3, 1.5)
    assert tri.duration == pytest.approx(move_duration_s(0.03, 2.3, 1.5))
    assert tri.position(tri.duration / 2) == pytest.approx(0.015)
    trap = Trapezoid(1.0, 10.0, 0.0, 2.0, 1.0)
    assert trap.duration == pytest.approx(7.0)
    assert trap.velocity(1.0 + 3.5) == pytest.approx(-2.0)
    assert trap.position(100.0) == pytest.approx(0.0)
    dec = Deceleration(0.0, 1.0, -2.0, 1.0)
    assert dec.x1 == pytest.approx(-1.0) and dec.end_time == pytest.approx(2.0)


def test_sim_url_options():
    opts, faults = parse_sim_url("sim://?seed=4&noise_um=0.05&time_scale=10&fault_rate=0.01")
    assert (opts.seed, opts.noise_um, opts.time_scale, faults.rate) == (4, 0.05, 10.0, 0.01)
    with pytest.raises(StageError, match="unknown simulator option 'speed'"):
        parse_sim_url("sim://?speed=3")
    with pytest.raises(StageError, match="not a number"):
        parse_sim_url("sim://?seed=x")
    with pytest.raises(StageError, match="no path"):
        parse_sim_url("sim://somewhere")
    with pytest.raises(StageError, match="fault rate"):
        parse_sim_url("sim://?fault_rate=2")
    with pytest.raises(StageError, match="unknown fault kind"):
        parse_sim_url("sim://?faults=fire")


def test_default_clock_is_real_time():
    dev = SimKDC101()
    t0 = dev.clock.now()
    time.sleep(0.05)
    assert 0.04 < dev.clock.now() - t0 < 0.5
    with pytest.raises(ValueError, match="time_scale"):
        SimKDC101(SimOptions(time_scale=0))
