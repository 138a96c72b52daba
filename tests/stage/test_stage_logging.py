"""``ocfn -v`` and ``--log-file``: stage resends reach stderr and the log; quiet by default."""

from __future__ import annotations

import logging

import pytest

from inspection.cli import main
from inspection.logs import level_for, set_up_logging

LOSSY = "sim://?time_scale=50&fault_rate=0.15&faults=corrupt,drop&seed=3"


@pytest.fixture(autouse=True)
def _restore_logging():
    yield
    set_up_logging(0)  # leave the root logger as a plain run finds it: warnings on stderr


def test_levels():
    assert [level_for(n) for n in (0, 1, 2, 5)] == [logging.WARNING, logging.INFO,
                                                    logging.DEBUG, logging.DEBUG]


def test_default_is_quiet_and_stdout_unchanged(capsys):
    assert main(["stage", "move", "--port", LOSSY, "1.0"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("moved to 1.0 mm; verified at 1.000")
    assert "resending" not in err and "INFO" not in err


@pytest.mark.parametrize("argv", [["-v", "stage"], ["stage", "-v"]])
def test_verbose_shows_resends_on_stderr(capsys, argv):
    assert main([*argv, "move", "--port", LOSSY, "1.0"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("moved to 1.0 mm; verified at 1.000")
    assert "INFO stage.connection: KDC101 at sim://" in err and "resending (send 2 of 4)" in err
    assert "DEBUG" not in err


def test_log_file_records_info_with_times(tmp_path, capsys):
    path = tmp_path / "stage.log"
    assert main(["--log-file", str(path), "stage", "move", "--port", LOSSY, "1.0"]) == 0
    assert "resending" not in capsys.readouterr().err  # stderr stays at warnings
    lines = path.read_text(encoding="utf-8").splitlines()
    assert any("INFO stage.connection" in line and "resending" in line for line in lines)
    assert any("stage.session" in line and "closed; link" in line for line in lines)
    assert lines[0][:4].isdigit()  # each record starts with its time


def test_an_unwritable_log_file_is_an_io_error(tmp_path, capsys):
    code = main(["--log-file", str(tmp_path / "missing" / "x.log"), "stage", "position",
                 "--port", "sim://"])
    assert code == 8 and "--log-file" in capsys.readouterr().err


def test_other_libraries_show_warnings_only(capsys):
    set_up_logging(2)
    logging.getLogger("PIL.Image").info("a library's detail")
    logging.getLogger("PIL.Image").warning("a library's warning")
    logging.getLogger("stage.moves").debug("our detail")
    err = capsys.readouterr().err
    assert "a library's detail" not in err
    assert "WARNING PIL.Image: a library's warning" in err
    assert "DEBUG stage.moves: our detail" in err
