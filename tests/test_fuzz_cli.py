"""Fuzzing the command line (issue 12, item 9): random flags and values for
each subcommand, called in-process (``ssrtruth.cli.main``): success, or one
``ssrtruth: error: ...`` line and exit status 2, never a traceback, a hang
or a half-written output directory. Profiles and the contract:
tests/fuzz_support.py.

Values that are valid but expensive are left out on purpose (a 4096² cubemap
or a 16384-pixel film is a legitimate, slow request, not a bug): valid sizes
stay at most 24 pixels a side, cubemaps at most 4 texels, samples at most 4;
out-of-range values of every kind are drawn freely. ``bench`` and ``raster``
(minutes of work, a GL context) are fuzzed only with a bad argument somewhere
in the line, which must stop them at parsing.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz_support import fuzz_settings, report_outcomes, run_cli
from mesh_builders import quadrant_texture, write_textured_obj
from scene_files import FLOOR_DIFFUSE, write_scene


@pytest.fixture(scope="module", autouse=True)
def _outcomes():
    yield from report_outcomes(__name__)


# ------------------------------------------------------------------ values

GARBAGE = st.sampled_from(["", " ", "-", "--", "x", "nan", "inf", "-inf", "1e309", "-0", "0x10", "1_0", "１２",
                           "None", "auto", "\t", "a,b,c", "1,2", "1,2,3,4", ",,", "é", "--size", "-o"])
INTS = st.one_of(st.integers(-3, 6), st.sampled_from([2 ** 31, -2 ** 31, 10 ** 12, 4096, 4097, 10 ** 30])).map(str)
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
                   st.sampled_from(["0", "-1", "0.5", "1e-30", "1e30", "179.9", "180", "nan", "inf", "-inf"]))
SMALL_SIDE = st.integers(1, 24)
SIZES = st.one_of(st.builds(lambda w, h: f"{w}x{h}", SMALL_SIDE, SMALL_SIDE),
                  st.builds(lambda w, h, sep: f"{w}{sep}{h}", st.sampled_from(["0", "-1", "16", "65536", "10" * 10,
                                                                               "1.5", "", " 8"]),
                            st.sampled_from(["0", "9", "-9", "99999999", "a", ""]), st.sampled_from(["x", "X", "*", ""])),
                  GARBAGE)
VECTORS = st.one_of(st.builds(lambda *v: ",".join(v), FLOATS, FLOATS, FLOATS),
                    st.sampled_from(["0,0,0", "0,2,6", "0,0.5,0", "1,1", "1,2,3,4", "nan,0,0", "inf,0,0"]), GARBAGE)
CUBEMAP = st.one_of(st.integers(1, 4).map(str), st.sampled_from(["0", "-1", "4097", "1e3", "99999999999", "2.5"]),
                    GARBAGE)
SAMPLES = st.one_of(st.integers(1, 4).map(str), st.sampled_from(["0", "-1", "4097", "10000000", "1.5"]), GARBAGE)
NAMES = st.one_of(st.sampled_from(["front", "floor", "ball", "*", "fl*", "[", "nothing", "auto", "low"]), GARBAGE)
FLAG_NOISE = st.sampled_from(["--bogus", "-z", "--size=", "--method=", "--=", "---x", "-"])


def choice(valid) -> st.SearchStrategy:
    return st.one_of(st.sampled_from(list(valid)), GARBAGE, st.text(max_size=6))


# ------------------------------------------------------------------ per subcommand

def render_options(scene_paths):
    return {
        "--view": NAMES, "--size": SIZES, "--mirror": st.lists(NAMES, min_size=0, max_size=3),
        "--mirror-floor": None, "--look-from": VECTORS, "--look-at": VECTORS, "--fov": FLOATS,
        "--cubemap-size": CUBEMAP, "--probe": VECTORS, "--samples": SAMPLES,
    }


def trace_options():
    from ssrtruth.ssr_params import DEPTH_MODES
    from ssrtruth.vocabulary import BLEND_NAMES, FALLBACK_NAMES, METHOD_NAMES

    return {
        "--method": choice(METHOD_NAMES), "--max-steps": st.one_of(INTS, st.just("auto"), GARBAGE),
        "--binary-steps": st.one_of(INTS, GARBAGE), "--thickness": FLOATS, "--view-step": FLOATS,
        "--max-distance": FLOATS, "--depth": choice(DEPTH_MODES), "--edge-fade": FLOATS,
        "--fallback": choice(FALLBACK_NAMES), "--blend": choice(BLEND_NAMES), "--blur": FLOATS,
    }


def compare_options():
    from ssrtruth.vocabulary import METHOD_NAMES

    methods = list(METHOD_NAMES)
    return {"--method": st.one_of(st.lists(st.sampled_from(methods + ["nonsense", ""]), min_size=1, max_size=3)
                                  .map(",".join), GARBAGE), "--fast": None}


def valid_render_options():
    """Values each of which is accepted (so that lines of them reach the success path)."""
    small = st.floats(-3, 3, allow_nan=False).map(lambda v: f"{v:.3g}")
    vector = st.builds(lambda *v: ",".join(v), small, small, small)
    return {"--view": st.just("front"), "--size": st.builds(lambda w, h: f"{w}x{h}", SMALL_SIDE, SMALL_SIDE),
            "--mirror": st.lists(st.sampled_from(["floor", "ball", "*", "fl*"]), min_size=1, max_size=2),
            "--mirror-floor": None, "--look-from": vector, "--look-at": vector,
            "--fov": st.floats(1, 170).map(lambda v: f"{v:.4g}"), "--cubemap-size": st.integers(1, 4).map(str),
            "--probe": vector, "--samples": st.integers(1, 4).map(str)}


def valid_trace_options():
    from ssrtruth.ssr_params import DEPTH_MODES
    from ssrtruth.vocabulary import BLEND_NAMES, FALLBACK_NAMES, METHOD_NAMES

    def number(lo, hi):
        return st.floats(lo, hi).map(lambda v: f"{v:.4g}")

    return {"--method": st.sampled_from(METHOD_NAMES),
            "--max-steps": st.one_of(st.just("auto"), st.integers(1, 64).map(str)),
            "--binary-steps": st.integers(0, 8).map(str), "--thickness": number(0, 2),
            "--view-step": number(0.01, 2), "--max-distance": number(0.1, 200), "--depth": st.sampled_from(DEPTH_MODES),
            "--edge-fade": number(0, 0.5), "--fallback": st.sampled_from(FALLBACK_NAMES),
            "--blend": st.sampled_from(BLEND_NAMES), "--blur": number(0, 20)}


@st.composite
def some_options(draw, valid: dict, anything: dict):
    """Half the time a line of valid values only, else values of every kind."""
    if draw(st.booleans()):
        return draw(option_line(valid, noise=False))
    return draw(option_line(anything))


@st.composite
def option_line(draw, options: dict, *, noise: bool = True):
    """Flags drawn from ``options`` (flag -> value strategy, ``None`` for a switch;
    a list value is spread over several arguments), in random order, sometimes
    repeated, sometimes with ``=``; with ``noise``, sometimes without their
    value, sometimes with a stray flag."""
    argv = []
    for flag in draw(st.lists(st.sampled_from(sorted(options)), max_size=5)):
        values = options[flag]
        if values is None:
            argv.append(flag)
            continue
        value = draw(values)
        style = draw(st.sampled_from(["space", "space", "space", "equals"] + (["missing"] if noise else [])))
        if isinstance(value, list):
            argv += [flag, *value]
        elif style == "equals":
            argv.append(f"{flag}={value}")
        elif style == "missing":
            argv.append(flag)
        else:
            argv += [flag, value]
    if noise and draw(st.integers(0, 9)) == 0:
        argv.insert(draw(st.integers(0, len(argv))), draw(FLAG_NOISE))
    return argv


# ------------------------------------------------------------------ fixtures

class Dirs(dict):
    def __repr__(self):
        return "<fuzz CLI folders>"


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    from ssrtruth.cli import main

    root = tmp_path_factory.mktemp("fuzz-cli")
    dirs = Dirs(root=root, scene=write_scene(root), diffuse=write_scene(root, "diffuse.xml", floor=FLOOR_DIFFUSE),
                rendered=root / "rendered")
    assert main(["render", str(dirs["scene"]), "--size", "16x9", "--cubemap-size", "4", "--samples", "1", "-q",
                 "-o", str(dirs["rendered"])]) == 0
    assert main(["trace", str(dirs["rendered"]), "-q"]) == 0
    (root / "a-file").write_text("not a directory\n")
    (root / "empty").mkdir()
    (root / "mesh").mkdir()
    dirs["mesh"] = write_textured_obj(root / "mesh", texture=quadrant_texture())
    return dirs


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """Folders without a render (no Mitsuba): for the usage-error cases."""
    root = tmp_path_factory.mktemp("fuzz-cli-usage")
    (root / "rendered").mkdir()
    return Dirs(root=root, rendered=root / "rendered")


def _output_choice(draw_from, dirs, case: Path):
    kind = draw_from(st.sampled_from(["fresh", "fresh", "fresh", "nested", "file", "under-file", "existing"]))
    if kind == "fresh":
        return case / "out", case / "out"
    if kind == "nested":
        return case / "a" / "b" / "out", case / "a"
    if kind == "file":
        (case / "taken").write_text("x")
        return case / "taken", case
    if kind == "under-file":
        (case / "taken").write_text("x")
        return case / "taken" / "out", case
    shutil.copytree(dirs["rendered"], case / "existing")
    return case / "existing", case / "existing"


# ------------------------------------------------------------------ properties

def _render_property(capsys, dirs, data) -> None:
    scene = data.draw(st.sampled_from(["scene", "scene", "diffuse", "mesh", "mesh", "missing", "a-file", "directory",
                                       "bundled", "none", "garbage"]), label="scene")
    with tempfile.TemporaryDirectory() as folder:
        case = Path(folder)
        output, watched = _output_choice(lambda s: data.draw(s, label="output"), dirs, case)
        scene_arg = {"scene": [dirs["scene"]], "diffuse": [dirs["diffuse"]], "mesh": [dirs["mesh"]], "missing": [case / "missing.xml"],
                     "a-file": [dirs["root"] / "a-file"], "directory": [dirs["root"] / "empty"],
                     "bundled": ["mirror-sphere"], "none": [], "garbage": [data.draw(GARBAGE, label="garbage")]}
        argv = ["render", *scene_arg[scene],
                *data.draw(some_options(valid_render_options(), render_options(dirs)), label="options")]
        if scene in ("bundled", "none"):
            # bundled scenes render at their film size unless told: keep them small
            argv += ["--size", "16x9"]
        argv += ["-q", "-o", output]
        run_cli(capsys, argv, watched=[watched], what=" ".join(map(str, argv)))


def _trace_property(capsys, dirs, data) -> None:
    target = data.draw(st.sampled_from(["rendered", "rendered", "rendered", "missing", "a-file", "empty"]),
                       label="directory")
    path = {"rendered": dirs["rendered"], "missing": dirs["root"] / "missing", "a-file": dirs["root"] / "a-file",
            "empty": dirs["root"] / "empty"}[target]
    argv = ["trace", path, *data.draw(some_options(valid_trace_options(), trace_options()), label="options"), "-q"]
    run_cli(capsys, argv, watched=[path] if path.is_dir() else [], what=" ".join(map(str, argv)))


def _compare_property(capsys, dirs, data) -> None:
    with tempfile.TemporaryDirectory() as folder:
        directory = Path(folder) / "rendered"
        shutil.copytree(dirs["rendered"], directory)
        argv = ["compare", directory, *data.draw(option_line(compare_options()), label="options"), "--fast", "-q"]
        run_cli(capsys, argv, watched=[directory], what=" ".join(map(str, argv)))


def _run_property(capsys, dirs, data) -> None:
    with tempfile.TemporaryDirectory() as folder:
        case = Path(folder)
        output, watched = _output_choice(lambda s: data.draw(s, label="output"), dirs, case)
        options = {**render_options(dirs), **{k: v for k, v in compare_options().items() if k != "--fast"},
                   "--depth-bits": st.one_of(st.sampled_from(["16", "24", "32"]), INTS, GARBAGE)}
        options.pop("--cubemap-size")
        options.pop("--probe")
        valid = valid_render_options()
        for flag in ("--cubemap-size", "--probe", "--size", "--samples"):
            valid.pop(flag)
        argv = ["run", dirs["scene"], *data.draw(some_options(valid, options), label="options"), "--size", "12x8", "--fast",
                "--samples", "1", "-q", "-o", output]
        run_cli(capsys, argv, watched=[watched], what=" ".join(map(str, argv)), timeout=60)


def _usage_property(capsys, dirs, data) -> None:
    """Every subcommand with one argument that must fail parsing (unknown flag,
    bad choice, missing value): one usage line, status 2, nothing started."""
    from ssrtruth.bench import BENCHES

    command = data.draw(st.sampled_from(["scenes", "render", "trace", "compare", "run", "raster", "bench", "",
                                         "nonsense"]), label="command")
    options = {"render": render_options(dirs), "trace": trace_options(), "compare": compare_options(),
               "run": render_options(dirs),
               "raster": {**render_options(dirs), "--frames": INTS, "--variant": GARBAGE, "--no-shadows": None},
               "bench": {"--scene": NAMES, "--size": SIZES, "--cubemap-size": CUBEMAP, "--repeat": INTS},
               "scenes": {"--no-views": None}}.get(command, {})
    argv = [command] if command else []
    if command == "bench":
        argv.append(data.draw(st.sampled_from(sorted(BENCHES)), label="what"))
    if command in ("trace", "compare"):
        argv.append(dirs["rendered"])
    if options:
        argv += data.draw(option_line(options, noise=False), label="options")
    argv.insert(data.draw(st.integers(min(1, len(argv)), len(argv)), label="where"),
                data.draw(st.sampled_from(["--bogus", "-z", "--no-such-flag=1", "---"]), label="bad"))
    if command in ("render", "raster"):
        argv += ["-o", dirs["root"] / "never"]
    outcome = run_cli(capsys, argv, watched=[dirs["rendered"]], what=" ".join(map(str, argv)))
    assert outcome != "ok", f"{argv}: a bad flag was accepted"
    assert not (dirs["root"] / "never").exists()


@fuzz_settings(ci=25, thorough=1000)
@given(data=st.data())
def test_scenes_and_usage_errors_are_one_line(capsys, plain, data):
    _usage_property(capsys, plain, data)


@pytest.mark.mitsuba
@fuzz_settings(ci=20, thorough=600)
@given(data=st.data())
def test_render_with_random_flags_succeeds_or_fails_in_one_line(capsys, folders, data):
    _render_property(capsys, folders, data)


@pytest.mark.mitsuba
@fuzz_settings(ci=60, thorough=2000)
@given(data=st.data())
def test_trace_with_random_flags_succeeds_or_fails_in_one_line(capsys, folders, data):
    _trace_property(capsys, folders, data)


@pytest.mark.mitsuba
@fuzz_settings(ci=3, thorough=60)
@given(data=st.data())
def test_compare_with_random_flags_succeeds_or_fails_in_one_line(capsys, folders, data):
    _compare_property(capsys, folders, data)


@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.fuzz
@fuzz_settings(ci=2, thorough=30, profile="thorough")  # whole pipelines, seconds each: slow runs only
@given(data=st.data())
def test_run_with_random_flags_thorough(capsys, folders, data):
    _run_property(capsys, folders, data)


# ------------------------------------------------------------------ thorough (slow)

@pytest.mark.slow
@pytest.mark.fuzz
@fuzz_settings(ci=0, thorough=1000, profile="thorough")
@given(data=st.data())
def test_usage_errors_thorough(capsys, plain, data):
    _usage_property(capsys, plain, data)


@pytest.mark.slow
@pytest.mark.fuzz
@pytest.mark.mitsuba
@fuzz_settings(ci=0, thorough=600, profile="thorough")
@given(data=st.data())
def test_render_with_random_flags_thorough(capsys, folders, data):
    _render_property(capsys, folders, data)


@pytest.mark.slow
@pytest.mark.fuzz
@pytest.mark.mitsuba
@fuzz_settings(ci=0, thorough=2000, profile="thorough")
@given(data=st.data())
def test_trace_with_random_flags_thorough(capsys, folders, data):
    _trace_property(capsys, folders, data)


# ------------------------------------------------------------------ bugs found (minimal reproducers)

# `trace DIR --blend=--` (also --fallback, --method): argparse hands the job []
# without checking its choices; vocabulary._check raised
# "TypeError: unhashable type: 'list'" (a traceback). Fixed in the library while
# this file was written; kept as a regression test.
@pytest.mark.parametrize("flag", ["--blend", "--fallback", "--method"])
def test_regression_choice_flag_given_double_dash(capsys, plain, flag):
    from fuzz_support import check_cli_outcome
    from ssrtruth.cli import main

    code = main(["trace", str(plain["rendered"]), f"{flag}=--", "-q"])
    assert check_cli_outcome(code, capsys.readouterr().err) == "error"


@pytest.mark.mitsuba
def test_regression_nan_look_from_is_named(capsys, folders, tmp_path):
    from fuzz_support import check_cli_outcome
    from ssrtruth.cli import main

    code = main(["render", str(folders["mesh"]), "--mirror-floor", "--look-from", "nan,0,0", "--size", "8x6",
                 "--cubemap-size", "2", "--samples", "1", "-q", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert check_cli_outcome(code, err, watched=[tmp_path]) == "error"
    assert "--look-from" in err, err
