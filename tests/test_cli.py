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


def test_building_the_parser_imports_no_heavy_library() -> None:
    """``ocfn --help`` stays fast: the handlers, not the parsers, import NumPy, OpenCV and co."""
    code = ("import sys, inspection.cli as c; c.build_parser(); "
            "print(sorted(m for m in ('numpy', 'cv2', 'reportlab', 'open3d', 'scipy', "
            "'pandas', 'onnxruntime') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_parser_defaults_are_the_ones_the_code_applies() -> None:
    """The defaults ``--help`` states are those the library uses when no option is given."""
    import inspect

    from inspection.cli import build_parser
    from ocfn.calibration import rms_warning
    from ocfn.fusion import FUSION_MODES
    from ocfn.options import PipelineOptions

    parser = build_parser()
    calibrate = parser.parse_args(["calibrate", "f.png", "--board", "9x6", "--square", "4",
                                   "--out", "c.json"])
    assert calibrate.max_rms_px == inspect.signature(rms_warning).parameters["max_rms_px"].default
    depth = parser.parse_args(["depth", "f.png", "--calib", "c.json", "--out", "o"])
    assert depth.fusion == PipelineOptions().fusion
    assert depth.on_reject == PipelineOptions().refinement.on_reject
    depth_action = next(a for a in parser._subparsers._group_actions[0].choices["depth"]._actions
                        if a.dest == "fusion")
    assert tuple(depth_action.choices) == FUSION_MODES


def test_reports_exports_load_on_first_use() -> None:
    import reports
    from reports import RunFolder, build_report, load_run
    from reports.build import build_report as built
    from reports.load import RunFolder as folder
    from reports.load import load_run as loaded

    assert (build_report, load_run, RunFolder) == (built, loaded, folder)
    assert set(reports.__all__) <= set(dir(reports))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        reports.nope  # noqa: B018


def test_every_lazy_export_resolves() -> None:
    import importlib

    for name in ("ocfn", "reports", "stage", "inspection"):
        package = importlib.import_module(name)
        for export in package.__all__:
            assert getattr(package, export) is not None, (name, export)
        assert set(package.__all__) <= set(dir(package)) | {"__version__"}, name
