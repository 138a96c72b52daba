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


def _options(parser, path=("ocfn",)):
    """Every (command path, option) of ``parser`` and its sub-parsers."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, (*path, name))
        else:
            yield path, action


def test_every_option_with_a_default_states_it_in_its_help() -> None:
    import argparse

    missing = []
    for path, action in _options(cli.build_parser()):
        if (action.default is None or action.default is False or action.default == []
                or action.default is argparse.SUPPRESS or not action.option_strings):
            continue
        if "default" not in (action.help or ""):
            missing.append(f"{' '.join(path)} {action.option_strings[0]}")
    assert missing == []


def test_every_positional_argument_has_a_help() -> None:
    undocumented = [f"{' '.join(path)} {action.dest}"
                    for path, action in _options(cli.build_parser())
                    if not action.option_strings and action.help is None
                    and action.nargs != 0 and action.dest not in ("command", "stage_command")]
    assert undocumented == []


def test_the_help_epilog_keeps_each_exit_code_meaning() -> None:
    import exitcodes

    epilog = exitcodes.help_epilog()
    assert "9 the depth is not metric" in epilog
    assert "NOT CONCLUSIVE" in epilog
    for code, meaning in exitcodes.TABLE:  # only a detail after a colon may be cut
        assert f"{code} {meaning.split(':')[0]}" in epilog
        assert len(meaning.split(":")[0].split()) >= 2
