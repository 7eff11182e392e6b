"""The command line's rough edges: values starting with a minus sign, --version, every option's default
in its help, and results on stdout with progress and warnings on stderr."""

from __future__ import annotations

from pathlib import Path

import pytest
from scene_files import write_scene
from test_cli_errors import assert_one_line_error, run_cli

from ssrtruth import __version__
from ssrtruth.cli import _join_signed_values, build_parser


@pytest.mark.parametrize("command", ["render", "run"])
@pytest.mark.parametrize("size", ["-5x3", "-5", "5x-3"])
def test_a_negative_size_is_the_usual_one_line(capsys, tmp_path, command, size):
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, command, write_scene(tmp_path), "--size", size, "-o", out)
    assert_one_line_error(code, err, f"--size {size!r}: expected WIDTHxHEIGHT, e.g. 1280x720")
    assert "expected one argument" not in err
    assert not out.exists() or not any(out.iterdir())


def test_vectors_may_start_with_a_minus_sign(capsys, tmp_path):
    code, _, err = run_cli(capsys, "render", write_scene(tmp_path), "--probe", "-1,2", "-o", tmp_path / "out")
    assert_one_line_error(code, err, "--probe '-1,2': expected X,Y,Z")
    code, _, err = run_cli(capsys, "run", tmp_path / "scene.xml", "--look-from", "-.5,1", "-o", tmp_path / "out")
    assert_one_line_error(code, err, "--look-from '-.5,1': expected X,Y,Z")


def test_only_signed_values_of_value_options_are_joined():
    assert _join_signed_values(["run", "--size", "-5x3", "--probe", "-1,0,2", "--look-at", "0,0,0"]) == [
        "run", "--size=-5x3", "--probe=-1,0,2", "--look-at", "0,0,0"]
    # A forgotten value stays an argparse error, and nothing after "--" changes.
    assert _join_signed_values(["run", "--size", "-q"]) == ["run", "--size", "-q"]
    assert _join_signed_values(["run", "--", "--size", "-5x3"]) == ["run", "--", "--size", "-5x3"]


def test_version(capsys):
    code, out, err = run_cli(capsys, "--version")
    assert code == 0 and err == ""
    assert out == f"ssrtruth {__version__}\n"


def _commands():
    parser = build_parser()
    return parser, next(a for a in parser._actions if a.dest == "command").choices


def test_every_option_states_its_default():
    _, commands = _commands()
    missing = []
    for name, command in commands.items():
        if name == "scenes":  # its options belong to the scenes command's own change
            continue
        for action in command._actions:
            if action.dest == "help":
                continue
            text = action.help or ""
            required = action.required or (not action.option_strings and action.nargs is None)
            if not required and "default" not in text:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
    assert missing == []


def test_defaults_in_the_help_are_the_defaults():
    _, commands = _commands()
    text = commands["run"].format_help()
    for fragment in ("(default 256)", "(default 0.2)", "(default 8)", "(default linear)", "(default 0.1)",
                     "default pccm", "(default fade)", "(default 0: off)", "(default ./ssrtruth-out)",
                     "(default mitsuba)", "(default 24)"):
        assert fragment in " ".join(text.split()), fragment
    assert "(default 128)" in " ".join(commands["raster"].format_help().split())


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("streams")
    write_scene(folder)
    return folder


def _progress_only(err: str) -> None:
    """Every stderr line is a progress line, a warning or the summary of a method."""
    for line in err.splitlines():
        assert line.startswith(("[", "ssrtruth: warning: ", "screen: ", "view: ")), line


@pytest.mark.mitsuba
def test_render_and_trace_print_the_files_they_wrote_on_stdout(capsys, folder):
    out = folder / "render"
    code, stdout, err = run_cli(capsys, "render", folder / "scene.xml", "--size", "32x18", "--cubemap-size", "4",
                                "-o", out)
    assert code == 0, err
    written = stdout.splitlines()
    assert written and all(Path(line).is_file() and Path(line).parent == out for line in written)
    assert "loading scene" in err  # progress on stderr
    _progress_only(err)
    code, stdout, err = run_cli(capsys, "trace", out, "--max-steps", "3")
    assert code == 0, err
    assert stdout.splitlines() and all(Path(line).is_file() for line in stdout.splitlines())
    assert "tracing" in err
    _progress_only(err)
    assert "ssrtruth: warning: screen: the step budget (--max-steps 3) ended " in err  # the trace alone tells
    code, _, err = run_cli(capsys, "trace", out, "-q")
    assert code == 0 and err == ""  # the auto budget never ends a screen-space ray on screen


@pytest.mark.mitsuba
def test_run_and_compare_print_the_report_path_on_stdout(capsys, folder):
    out = folder / "run"
    code, stdout, err = run_cli(capsys, "run", folder / "scene.xml", "--size", "32x18", "--cubemap-size", "4",
                                "--max-steps", "3", "--fast", "-o", out)
    assert code == 0, err
    assert stdout == f"report: {out / 'report.html'}\n"
    assert "ssrtruth: warning: screen: the step budget (--max-steps 3) ended " in err
    _progress_only(err)
    code, stdout, err = run_cli(capsys, "compare", out, "--fast")
    assert code == 0, err
    assert stdout == f"{out / 'report.html'}\n"
    assert "ssrtruth: warning: screen: the step budget (--max-steps 3) ended " in err  # compare warns too
    _progress_only(err)
