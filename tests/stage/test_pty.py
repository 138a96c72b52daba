"""The driver and the CLI against ``ocfn stage serve-sim`` on a real pseudo-terminal."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from stage import messages as m
from stage.errors import ConnectionLostError
from stage.kdc101 import open_stage
from stage.messages import MsgId
from tests.helpers.files import run_ocfn
from tests.helpers.stage import serve_sim

TIME_SCALE = 20.0


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    link = tmp_path_factory.mktemp("pty") / "stage"
    with serve_sim(link, "--time-scale", str(TIME_SCALE), "--seed", "5", timeout_s=5) as proc:
        yield link, proc


def test_server_prints_the_link_and_it_is_a_pty(server):
    link, _ = server
    assert link.is_symlink()
    assert os.readlink(link).startswith("/dev/pts/")


def test_driver_over_the_pty(server):
    link, _ = server
    with open_stage(str(link), speedup=TIME_SCALE) as stage:
        info = stage.identify()
        assert (info.model, info.serial[:2]) == ("KDC101", "27")
        stage.home()
        assert stage.status().homed
        assert stage.move_absolute(1.0) == pytest.approx(1.0, abs=0.5e-3)
        assert stage.move_relative(0.03) == pytest.approx(1.03, abs=0.5e-3)
        assert stage.position() == pytest.approx(1.03, abs=0.5e-3)
        stage.start_updates()
        time.sleep(0.2)
        assert stage.conn.seq.get(MsgId.MOT_GET_DCSTATUSUPDATE, 0) > 1
    # spy:// over the same port logs the traffic and still works
    with open_stage(f"spy://{link}", speedup=TIME_SCALE) as stage:
        assert stage.position() == pytest.approx(1.03, abs=0.5e-3)


def test_cli_commands_and_exit_codes(server):
    link, _ = server
    r = run_ocfn("stage", "move", "--port", str(link), "2.5")
    assert r.returncode == 0, r.stderr
    assert "verified at 2.49998" in r.stdout  # the nearest count to 2.5 mm
    assert "µm" in r.stdout and "homed" in r.stdout
    r = run_ocfn("stage", "position", "--port", str(link))
    assert r.returncode == 0 and r.stdout.startswith("2.49998")
    r = run_ocfn("stage", "move", "--port", str(link), "26")
    assert r.returncode == 3
    assert "outside the travel 0–25 mm" in r.stderr
    r = run_ocfn("stage", "info", "--port", str(link) + "-missing")
    assert r.returncode == 5 and r.stderr.strip() == (
        f"ocfn stage info: error: cannot open serial port '{link}-missing': No such file or "
        f"directory")


def test_server_never_blocks_on_a_client_that_is_not_reading(server):
    link, _ = server
    fd = os.open(os.readlink(link), os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        request = m.command(MsgId.HW_REQ_INFO) * 50
        for _ in range(60):  # ~270 kB of replies, far more than the pty buffers, never read
            try:
                os.write(fd, request)
            except BlockingIOError:
                time.sleep(0.01)
        time.sleep(0.3)
        while select.select([fd], [], [], 0.2)[0]:  # drain what is left, then ask again
            try:
                os.read(fd, 65536)
            except BlockingIOError:
                break
        os.write(fd, m.command(MsgId.MOT_REQ_POSCOUNTER, 1))
        got = b""
        deadline = time.monotonic() + 3
        while bytes.fromhex("12 04 06 00 81 50") not in got:  # MOT_GET_POSCOUNTER
            assert time.monotonic() < deadline, "the server stopped answering"
            if select.select([fd], [], [], 0.1)[0]:
                got += os.read(fd, 65536)
    finally:
        os.close(fd)


def test_sigterm_stops_the_server_and_removes_the_link(tmp_path):
    link = tmp_path / "stage2"
    proc = subprocess.Popen([sys.executable, "-m", "inspection.cli", "stage", "serve-sim",
                             "--link", str(link)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().startswith(str(link))
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=5)
    assert proc.returncode == 0
    assert not Path(link).exists() and not Path(link).is_symlink()


def test_a_server_that_dies_is_a_lost_connection_not_a_hang(tmp_path):
    link = tmp_path / "stage3"
    proc = subprocess.Popen([sys.executable, "-m", "inspection.cli", "stage", "serve-sim",
                             "--link", str(link), "--time-scale", "5"], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().startswith(str(link))
    stage = open_stage(str(link), speedup=5.0)
    try:
        stage.home()
        killer = threading.Timer(0.2, proc.kill)
        killer.start()
        t0 = time.monotonic()
        with pytest.raises(ConnectionLostError):
            stage.move_absolute(20.0)
        assert time.monotonic() - t0 < 2.0
        killer.join()
    finally:
        stage.close()
        proc.communicate(timeout=5)
