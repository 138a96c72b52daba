"""The ``ocfn`` dispatcher: every sub-command is registered, user errors exit 2 with a message."""

from __future__ import annotations

import subprocess
import sys

import pytest

from inspection import cli


def test_every_command_is_registered() -> None:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == set(cli.COMMANDS)


def test_user_error_is_a_message_and_exit_code_2(tmp_path, capsys) -> None:
    missing = tmp_path / "nope.json"
    frame = tmp_path / "frame.png"
    rc = cli.main(["depth", str(frame), "--calib", str(missing), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("ocfn depth: error: ")
    assert "Traceback" not in err


def test_no_command_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main([])
    assert exc.value.code == 2


def test_module_entry_point_prints_version() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "inspection", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.startswith("ocfn ")
