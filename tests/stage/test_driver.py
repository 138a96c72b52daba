"""Driver behaviour against the in-process simulator: keep-alive, routing, threads."""

from __future__ import annotations

import threading
import time

import pytest

from stage import messages as m
from stage.errors import DeviceError, MotionError, StageError
from stage.kdc101 import KDC101, open_stage
from stage.messages import MsgId
from stage.sim import UNACKED_LIMIT
from stage.transport import SerialTransport
from stage.units import status_velocity_to_mm_s
from tests.helpers.stage import ScriptedTransport, make_sim


def test_keepalive_keeps_periodic_updates_coming():
    transport = make_sim(time_scale=50.0)
    with KDC101(transport, updates=True, speedup=50.0) as stage:
        time.sleep(0.4)  # 20 s simulated: 200 updates, far beyond the 50 allowed unacknowledged
        first = stage.conn.seq.get(MsgId.MOT_GET_DCSTATUSUPDATE, 0)
        time.sleep(0.2)
        assert first > UNACKED_LIMIT
        assert stage.conn.seq[MsgId.MOT_GET_DCSTATUSUPDATE] > first
        stage.home()  # periodic status and replies share one id; commands still work
        assert stage.move_absolute(0.5) == pytest.approx(0.5, abs=0.5e-3)
    assert not transport.device.updates  # close() stopped them


def test_without_keepalive_updates_stop():
    transport = make_sim(time_scale=50.0)
    with KDC101(transport, speedup=50.0) as stage:
        transport.write(m.command(MsgId.HW_START_UPDATEMSGS))  # behind the driver's back
        time.sleep(0.4)
        seen = stage.conn.seq.get(MsgId.MOT_GET_DCSTATUSUPDATE, 0)
        time.sleep(0.2)
        assert seen == stage.conn.seq.get(MsgId.MOT_GET_DCSTATUSUPDATE, 0) == UNACKED_LIMIT


def test_hw_response_is_a_device_error():
    transport = ScriptedTransport([(m.command(MsgId.HW_NO_FLASH_PROGRAMMING),
                                    m.reply(MsgId.HW_RESPONSE, 3)),
                                   (m.command(MsgId.HW_STOP_UPDATEMSGS), b""),
                                   (m.command(MsgId.MOT_REQ_VELPARAMS, 1), b"")])
    with pytest.raises(DeviceError, match="HW_RESPONSE"):
        KDC101(transport, reply_timeout_s=0.05, tries=1).open()


def test_commands_from_many_threads_are_serialised(sim_stage):
    stage, transport = sim_stage
    stage.home()
    errors: list[BaseException] = []

    def worker(offset: float) -> None:
        try:
            for k in range(5):
                target = 2.0 + offset + 0.03 * k
                assert stage.move_absolute(target) == pytest.approx(target, abs=0.5e-3)
                stage.position()
        except BaseException as exc:  # collected, re-raised below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert errors == []


def test_stop_from_another_thread_interrupts_a_move():
    transport = make_sim(time_scale=5.0)
    with KDC101(transport, speedup=5.0, margin_s=0.3) as stage:
        stage.home()
        timer = threading.Timer(0.3, stage.stop)
        timer.start()
        with pytest.raises(MotionError, match="move to 20.000000 mm was stopped by a stop"):
            stage.move_absolute(20.0)
        timer.join()
        assert not transport.device.moving


def test_bad_settings_are_refused():
    with pytest.raises(StageError, match="reply_timeout_s=0"):
        KDC101(make_sim(), reply_timeout_s=0)
    with pytest.raises(StageError, match="speedup=-1"):
        KDC101(make_sim(), speedup=-1)


def test_open_stage_options_reach_the_simulator():
    with open_stage("sim://?time_scale=50&start_mm=7&serial=27999999", actuator="Z906") as stage:
        assert stage.transport.device.profile.name == "Z906"
        assert stage.identify().serial == "27999999"
        assert stage.travel_mm == (0.0, 6.0)
        assert stage.speedup == 50.0


def test_transports_say_what_the_driver_needs_without_url_sniffing(capsys):
    # through spy://, the simulator still learns the actuator and tells its clock's speed
    with open_stage("spy://sim://?time_scale=40", actuator="Z912") as stage:
        assert stage.transport.speedup == 40.0 and stage.speedup == 40.0
        assert stage.transport.device.profile.name == "Z912"
    # an actuator the URL names is the one simulated; speedup given by the caller wins
    with open_stage("sim://?time_scale=40&actuator=Z906", actuator="Z925", speedup=8) as stage:
        assert stage.transport.device.profile.name == "Z906" and stage.speedup == 8.0
    assert SerialTransport.speedup == 1.0  # hardware keeps real time


def test_status_while_cruising_reports_velocity_and_motion():
    transport = make_sim(time_scale=5.0)
    with KDC101(transport, speedup=5.0, margin_s=0.3) as stage:
        stage.home()
        errors: list[BaseException] = []

        def move() -> None:
            try:
                stage.move_absolute(20.0)
            except MotionError as exc:  # stopped below, on purpose
                errors.append(exc)

        mover = threading.Thread(target=move)
        mover.start()
        time.sleep(0.6)  # 3 s simulated: past the 1.5 s ramp, cruising at 2.3 mm/s
        st = transport.device.status_word()
        # stage.status() would wait for the move (commands are serialised): ask on the wire
        reading = stage.conn.request(m.command(MsgId.MOT_REQ_DCSTATUSUPDATE, 1),
                                     MsgId.MOT_GET_DCSTATUSUPDATE, "status", timeout_s=0.5,
                                     tries=2)
        status = m.unpack_dcstatus(reading.data)
        assert st & m.BIT["moving_forward"] and st & m.BIT["active"]
        assert status_velocity_to_mm_s(status.velocity) == pytest.approx(2.3, abs=0.1)
        stage.stop(immediate=False)
        mover.join(timeout=5)
        assert len(errors) == 1 and "stopped by a stop command" in str(errors[0])
