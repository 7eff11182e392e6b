"""One publish per command (issue 12, item 2): a command's outputs appear
together or not at all, the outputs they make stale go, the temporaries of
killed commands are cleaned, ``-o ''`` is refused; and a command killed at any
stage leaves the directory as it was, or refused by the readers, never mixed."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from ssrtruth import atomic
from ssrtruth.atomic import MANIFEST, OutputSet, check_published, prepare_output_dir, read_manifest, remove_leftovers
from ssrtruth.exceptions import InputError

from test_cli_errors import assert_one_line_error, run_cli


def _publish(directory: Path, files: dict, *, command="test", stale=()):
    with OutputSet(directory, command=command, stale=stale) as out:
        for name, text in files.items():
            out.path(name).write_text(text)
    return out


def _visible(directory: Path) -> dict:
    """name -> sha256 of every file but the hidden temporaries."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(directory.iterdir())
            if p.is_file() and not atomic._TEMPORARY.match(p.name)}


def _temporaries(directory: Path) -> list[str]:
    return [p.name for p in directory.iterdir() if p.name.startswith(".") and ".tmp" in p.name]


# --- the publish itself (numpy-free) ------------------------------------------------------------------

def test_a_publish_lists_every_file_with_its_size_and_command(tmp_path):
    _publish(tmp_path, {"a.exr": "aaaa", "b.png": "bb"}, command="render")
    manifest = read_manifest(tmp_path)
    assert manifest["complete"] is True and "publishing" not in manifest
    assert manifest["files"] == {"a.exr": {"bytes": 4, "written_by": "render"},
                                 "b.png": {"bytes": 2, "written_by": "render"}}
    check_published(tmp_path, ["a.exr", "b.png", "absent.exr"])  # absent files are the readers' business
    assert _temporaries(tmp_path) == []


def test_stale_outputs_go_and_the_rest_stay_listed(tmp_path):
    _publish(tmp_path, {"gbuffer.exr": "g1", "report.html": "r1", "notes.txt": "mine"}, command="run")
    out = _publish(tmp_path, {"gbuffer.exr": "g2"}, command="render", stale=["report.html", "gbuffer.exr"])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([MANIFEST, "gbuffer.exr", "notes.txt"])
    assert [p.name for p in out.removed] == ["report.html"]  # a name it writes is replaced, not removed
    files = read_manifest(tmp_path)["files"]
    assert files["gbuffer.exr"] == {"bytes": 2, "written_by": "render"}
    assert files["notes.txt"]["written_by"] == "run" and "report.html" not in files


def test_a_failing_command_changes_nothing(tmp_path):
    _publish(tmp_path, {"a.exr": "old"})
    before = _visible(tmp_path)
    with pytest.raises(RuntimeError):
        with OutputSet(tmp_path, stale=["a.exr"]) as out:
            out.path("a.exr").write_text("new")
            out.path("b.exr").write_text("new")
            raise RuntimeError("killed while comparing")
    assert _visible(tmp_path) == before and _temporaries(tmp_path) == []


def test_the_manifest_is_not_an_output_name(tmp_path):
    with pytest.raises(ValueError, match="written by the publish"):
        with OutputSet(tmp_path) as out:
            out.path(MANIFEST)


@pytest.mark.parametrize("killed_after", [1, 2])
def test_a_publish_interrupted_between_renames_is_refused_by_the_readers(tmp_path, monkeypatch, killed_after):
    _publish(tmp_path, {"gbuffer.exr": "first", "truth.exr": "first"}, command="run")

    class Killed(BaseException):  # not an Exception: nothing catches it, like SIGKILL
        pass

    def kill(renamed):
        if renamed == killed_after:
            raise Killed

    monkeypatch.setattr(atomic, "_after_rename", kill)
    with pytest.raises(Killed):
        _publish(tmp_path, {"gbuffer.exr": "second!", "truth.exr": "second!"}, command="run")
    manifest = read_manifest(tmp_path)
    assert manifest["complete"] is False and manifest["publishing"] == "run"
    with pytest.raises(InputError, match=r"gbuffer.exr: not part of a complete set of outputs \(an earlier `run` "
                                         r"was interrupted while publishing\); run the command again"):
        check_published(tmp_path, ["gbuffer.exr", "truth.exr"])
    monkeypatch.setattr(atomic, "_after_rename", None)
    _publish(tmp_path, {"gbuffer.exr": "third", "truth.exr": "third"}, command="run")  # the rerun heals it
    check_published(tmp_path, ["gbuffer.exr", "truth.exr"])
    assert read_manifest(tmp_path)["complete"] is True


def test_a_file_changed_after_publishing_is_refused(tmp_path):
    _publish(tmp_path, {"gbuffer.exr": "published"})
    (tmp_path / "gbuffer.exr").write_text("copied in by hand")
    with pytest.raises(InputError, match="changed after it was published"):
        check_published(tmp_path, ["gbuffer.exr"])


def test_directories_without_a_manifest_are_read_as_they_are(tmp_path):
    (tmp_path / "gbuffer.exr").write_text("written before manifests")
    check_published(tmp_path, ["gbuffer.exr"])


def test_a_broken_manifest_is_one_line(tmp_path):
    (tmp_path / MANIFEST).write_text("{not json")
    with pytest.raises(InputError, match="manifest.json: not a readable ssrtruth manifest"):
        check_published(tmp_path, ["gbuffer.exr"])


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid  # exited and reaped; reuse within the test is vanishingly unlikely


def test_leftover_temporaries_of_dead_commands_are_removed(tmp_path):
    dead = tmp_path / f".gbuffer.{_dead_pid()}.k2j4x9qa.tmp.exr"
    alive = tmp_path / f".truth.{os.getpid()}.a8d7f6e5.tmp.exr"  # a command running beside this one
    legacy_old = tmp_path / ".cubemap.b8d7f6e5.tmp.exr"  # before the pid was in the name
    legacy_new = tmp_path / ".color.c8d7f6e5.tmp.png"
    mine = tmp_path / ".my-notes.txt"
    for path in (dead, alive, legacy_old, legacy_new, mine):
        path.write_bytes(b"x" * 10)
    hour_ago = time.time() - 2 * atomic._LEGACY_AGE
    os.utime(legacy_old, (hour_ago, hour_ago))
    removed = remove_leftovers(tmp_path)
    assert sorted(p.name for p in removed) == sorted([dead.name, legacy_old.name])
    assert alive.exists() and legacy_new.exists() and mine.exists()
    prepare_output_dir(tmp_path)  # every command does it before its work
    assert alive.exists()


def test_user_files_that_look_like_temporaries_stay(tmp_path):
    kept = [".notes.1234.backup.tmp",                    # not mkstemp's eight random characters
            ".notes.20261217093000123.abcdefgh.tmp",     # no pid this system can have: no crash either
            ".config.settings.tmp"]                      # an old-style temporary always had an extension
    for name in kept:
        (tmp_path / name).write_text("mine")
        os.utime(tmp_path / name, (0, 0))
    assert remove_leftovers(tmp_path) == []
    assert all((tmp_path / name).exists() for name in kept)


def test_publishes_side_by_side_wait_for_each_other(tmp_path):
    import fcntl
    import threading

    _publish(tmp_path, {"ssr-screen.exr": "screen"}, command="trace")
    held = os.open(tmp_path, os.O_RDONLY)
    fcntl.flock(held, fcntl.LOCK_EX)  # another command in the middle of its publish
    worker = threading.Thread(target=_publish, args=(tmp_path, {"ssr-dda.exr": "dda"}), kwargs={"command": "trace"})
    worker.start()
    worker.join(0.3)
    assert worker.is_alive()  # it waits for the lock instead of rewriting the manifest under the other
    os.close(held)
    worker.join(10)
    assert set(read_manifest(tmp_path)["files"]) == {"ssr-screen.exr", "ssr-dda.exr"}


def test_a_directory_from_before_manifests_keeps_working(tmp_path):
    (tmp_path / "gbuffer.exr").write_text("old render")
    (tmp_path / "report.html").write_text("old report")
    _publish(tmp_path, {"ssr-screen.exr": "new trace"}, command="trace", stale=["report.html"])
    check_published(tmp_path, ["gbuffer.exr", "ssr-screen.exr"])  # the old files are listed as they were
    assert not (tmp_path / "report.html").exists()  # an ssrtruth render directory: its report was stale
    assert read_manifest(tmp_path)["files"]["gbuffer.exr"]["written_by"] == "an earlier version"


def test_a_users_own_files_with_our_names_stay(tmp_path):
    (tmp_path / "report.html").write_text("the user's own page")  # a folder that is not a render directory
    _publish(tmp_path, {"ssr-screen.exr": "trace"}, command="trace", stale=["report.html"])
    assert (tmp_path / "report.html").read_text() == "the user's own page"
    _publish(tmp_path, {"ssr-dda.exr": "trace"}, command="trace", stale=["report.html"])  # with a manifest now
    assert (tmp_path / "report.html").exists()


def test_a_foreign_manifest_is_refused_before_any_work(tmp_path):
    (tmp_path / MANIFEST).write_text('{"name": "my web app", "files": []}')
    with pytest.raises(InputError, match="manifest.json: not an ssrtruth manifest"):
        prepare_output_dir(tmp_path, create=False)
    (tmp_path / MANIFEST).write_text("[" * 100000)  # deep nesting: RecursionError inside json
    with pytest.raises(InputError, match="not a readable ssrtruth manifest"):
        prepare_output_dir(tmp_path, create=False)


def test_an_error_reading_an_input_is_not_called_a_write_error(tmp_path):
    with pytest.raises(FileNotFoundError) as info:
        with OutputSet(tmp_path) as out:
            out.path("gbuffer.exr").write_text("half")
            open(tmp_path / "missing-input.exr")
    assert info.value.filename == str(tmp_path / "missing-input.exr")
    assert _temporaries(tmp_path) == []


def test_an_empty_output_path_is_refused():
    with pytest.raises(InputError, match="^output: empty path"):
        prepare_output_dir("")


# --- the commands -------------------------------------------------------------------------------------

SMALL = ("--size", "64x36", "--cubemap-size", "8", "--samples", "4")


@pytest.mark.mitsuba
@pytest.mark.parametrize("command", ["render", "run", "raster"])
def test_an_empty_output_is_one_line(capsys, command):
    code, _, err = run_cli(capsys, command, "table-room", *SMALL[:2], "-o", "")
    assert_one_line_error(code, err, "-o: empty path")


@pytest.fixture(scope="module")
def published_run(tmp_path_factory):
    """A small `run` of table-room, both methods, copied per test."""
    from ssrtruth.cli import main

    folder = tmp_path_factory.mktemp("published") / "run"
    assert main(["run", "table-room", *SMALL, "--fast", "-q", "-o", str(folder)]) == 0
    return folder


def _copy(folder: Path, target: Path) -> Path:
    import shutil

    shutil.copytree(folder, target)
    return target


@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.xdist_group("published-run")
def test_render_removes_the_traces_and_report_of_the_earlier_render(published_run, tmp_path, capsys):
    folder = _copy(published_run, tmp_path / "out")
    code, _, err = run_cli(capsys, "render", "atrium", *SMALL, "-o", folder)
    assert code == 0, err
    names = sorted(p.name for p in folder.iterdir())
    assert not [n for n in names if n.startswith(("ssr-", "errors-", "report.", "classes-", "panels-", "error-"))]
    assert "removed" in err and "no longer match" in err
    assert set(read_manifest(folder)["files"]) == set(names) - {MANIFEST}
    assert {e["written_by"] for e in read_manifest(folder)["files"].values()} == {"render"}


@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.xdist_group("published-run")
def test_a_new_trace_removes_the_report_and_keeps_the_other_traces(published_run, tmp_path, capsys):
    folder = _copy(published_run, tmp_path / "out")
    view_trace = (folder / "ssr-view.exr").read_bytes()
    code, _, err = run_cli(capsys, "trace", folder, "--method", "screen", "-q")
    assert code == 0, err
    assert not (folder / "report.html").exists() and not (folder / "errors-view.exr").exists()
    assert (folder / "ssr-view.exr").read_bytes() == view_trace
    code, _, err = run_cli(capsys, "compare", folder, "--method", "screen", "--fast", "-q")
    assert code == 0, err
    assert (folder / "report.html").exists() and not (folder / "errors-view.exr").exists()
    assert json.loads((folder / "report.json").read_text())["methods"].keys() == {"screen"}


@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.xdist_group("published-run")
def test_run_scores_exactly_what_it_wrote(published_run, tmp_path, capsys):
    # `run` scores its buffers in memory; `compare` on its directory reads them back: same report.
    folder = _copy(published_run, tmp_path / "out")
    before = json.loads((folder / "report.json").read_text())
    code, _, err = run_cli(capsys, "compare", folder, "--fast", "-q")
    assert code == 0, err
    after = json.loads((folder / "report.json").read_text())
    before.pop("created"), after.pop("created")
    assert after == before


# A command killed (SIGKILL) at a stage: the stage is recognised by its progress line on stderr.
_DRIVER = textwrap.dedent("""
    import os, signal, sys
    from ssrtruth import atomic
    from ssrtruth.cli import main
    kill_at_rename = int(os.environ.get("KILL_AT_RENAME", "0"))
    if kill_at_rename:
        def _kill(renamed):
            if renamed == kill_at_rename:
                os.kill(os.getpid(), signal.SIGKILL)
        atomic._after_rename = _kill
    sys.exit(main(sys.argv[1:]))
""")


def _run_and_kill(argv, *, at_line: str | None = None, at_rename: int = 0, timeout: float = 300) -> int:
    env = dict(os.environ, KILL_AT_RENAME=str(at_rename), PYTHONUNBUFFERED="1")
    child = subprocess.Popen([sys.executable, "-c", _DRIVER, *map(str, argv)], stderr=subprocess.PIPE, text=True,
                             env=env)
    deadline = time.monotonic() + timeout
    try:
        if at_line is not None:
            for line in child.stderr:
                if at_line in line:
                    child.send_signal(signal.SIGKILL)
                    break
                assert time.monotonic() < deadline, "the command never reached the stage"
            else:
                pytest.fail(f"the command ended before {at_line!r}")
        child.stderr.read()
        return child.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


#: Progress lines of `run` (jobs.run, gt.render), each the start of a stage.
STAGES = ["loading scene", "tracing G-buffer and mirror rays", "rendering cubemap", "reflective pixels with method",
          "comparing screen", "writing the report"]


@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.xdist_group("published-run")
@pytest.mark.parametrize("stage", STAGES)
def test_a_run_killed_at_any_stage_leaves_the_earlier_run(published_run, tmp_path, capsys, stage):
    folder = _copy(published_run, tmp_path / "out")
    before = _visible(folder)
    code = _run_and_kill(["run", "atrium", *SMALL, "--method", "screen", "--fast", "-o", folder], at_line=stage)
    assert code == -signal.SIGKILL
    assert _visible(folder) == before  # table-room's run, whole: nothing of atrium's
    code, _, err = run_cli(capsys, "compare", folder, "--fast", "-q")  # and it still reads as one
    assert code == 0, err
    assert json.loads((folder / "report.json").read_text())["scene"] == "table-room"
    assert _temporaries(folder) == []  # the next command cleaned what the killed one left


@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.xdist_group("published-run")
@pytest.mark.parametrize("at_rename", [1, 12])
def test_a_run_killed_while_publishing_is_refused_then_healed(published_run, tmp_path, capsys, at_rename):
    folder = _copy(published_run, tmp_path / "out")
    code = _run_and_kill(["run", "atrium", *SMALL, "--method", "screen", "--fast", "-q", "-o", folder],
                         at_rename=at_rename)
    assert code == -signal.SIGKILL
    assert read_manifest(folder)["publishing"] == "run"
    code, _, err = run_cli(capsys, "compare", folder, "--fast")
    assert_one_line_error(code, err, "not part of a complete set of outputs",
                          "an earlier `run` was interrupted while publishing", "run the command again")
    code, _, err = run_cli(capsys, "run", "atrium", *SMALL, "--method", "screen", "--fast", "-q", "-o", folder)
    assert code == 0, err
    manifest = read_manifest(folder)
    assert manifest["complete"] is True
    assert set(manifest["files"]) == set(_visible(folder)) - {MANIFEST}
    assert json.loads((folder / "report.json").read_text())["scene"] == "atrium"
    assert not (folder / "ssr-view.exr").exists()  # table-room's view trace was stale: removed
    assert _temporaries(folder) == []
