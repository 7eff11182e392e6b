"""Fuzzing the EXR readers (issue 12, item 9): real files written by
``ssrtruth render`` / ``ssrtruth trace`` of a tiny scene, and files written by
``ssrtruth.exr.write_exr``, mutated (truncated, bytes overwritten, foreign
magic numbers, channels dropped, retyped, resized, NaN/Inf injected,
attributes removed or replaced), then read by the ``exr.load_*`` functions
and by ``ssrtruth trace`` / ``compare``: success, or one ``InputError`` line
(exit status 2 on the CLI), never a traceback, a hang or a half-written
output. Profiles and the contract: tests/fuzz_support.py.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz_support import call_library, fuzz_settings, report_outcomes, run_cli
from scene_files import write_scene

LOADERS = {"gbuffer.exr": "load_gbuffer", "truth.exr": "load_truth", "cubemap.exr": "load_cubemap",
           "ssr-screen.exr": "load_trace"}

MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "zeros": b"\0\0\0\0", "exr-v1-wrong-version": b"\x76\x2f\x31\x01\x01\0\0\0",
         "text": b"<?xml version='1.0'?>"}

SPECIAL = [float("nan"), float("inf"), float("-inf"), 3.4e38, -3.4e38, 1e-45, -0.0, 0.0, 1.0, -1.0, 0.5, 65504.0]
SPECIAL_UINT = [0, 1, 2 ** 31 - 1, 2 ** 31, 2 ** 32 - 1, 7, 1000]
JSON_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-2 ** 40, 2 ** 40), st.sampled_from(SPECIAL),
    st.text(max_size=8), st.lists(st.sampled_from(SPECIAL + [1, 2, 3]), max_size=5),
    st.lists(st.lists(st.sampled_from([0.0, 1.0, -1.0, float("nan")]), min_size=4, max_size=4), min_size=0, max_size=5),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=3))


def dumps(value) -> str:
    return json.dumps(value)  # allow_nan: NaN/Infinity as Python's json writes them


@pytest.fixture(scope="module", autouse=True)
def _outcomes():
    yield from report_outcomes(__name__)


# ------------------------------------------------------------------ mutations

@st.composite
def byte_mutations(draw, size: int):
    kind = draw(st.sampled_from(["truncate", "overwrite", "magic", "empty", "garbage", "append"]))
    if kind == "truncate":
        return ("truncate", draw(st.integers(0, size - 1)))
    if kind == "overwrite":
        return ("overwrite", tuple(draw(st.lists(st.tuples(st.integers(0, size - 1), st.integers(0, 255)),
                                                 min_size=1, max_size=8))))
    if kind == "magic":
        return ("magic", draw(st.sampled_from(sorted(MAGIC))))
    if kind == "garbage":
        return ("garbage", draw(st.binary(min_size=1, max_size=64)))
    if kind == "append":
        return ("append", draw(st.binary(min_size=1, max_size=64)))
    return ("empty",)


def apply_bytes(data: bytes, mutation) -> bytes:
    kind = mutation[0]
    if kind == "truncate":
        return data[:mutation[1]]
    if kind == "overwrite":
        out = bytearray(data)
        for position, value in mutation[1]:
            out[position] = value
        return bytes(out)
    if kind == "magic":
        magic = MAGIC[mutation[1]]
        return magic + data[len(magic):]
    if kind == "garbage":
        return mutation[1]
    if kind == "append":
        return data + mutation[1]
    return b""


@st.composite
def structural_mutations(draw, channels: dict, attributes: dict):
    """A list of edits of a decoded file's (channels, attributes)."""
    names = sorted(channels)
    keys = sorted(k for k in attributes if isinstance(attributes[k], str))
    edits = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["drop", "retype", "inject", "resize", "attr-delete", "attr-set",
                                     "attr-number", "camera-field", "kind", "extra-channel"]))
        if kind == "drop":
            edits.append(("drop", draw(st.sampled_from(names))))
        elif kind == "retype":
            edits.append(("retype", draw(st.sampled_from(names)), draw(st.sampled_from(["float16", "float32",
                                                                                         "uint32"]))))
        elif kind == "inject":
            name = draw(st.sampled_from(names))
            edits.append(("inject", name, draw(st.integers(0, 10 ** 6)),
                          draw(st.sampled_from(SPECIAL_UINT if channels[name].dtype == np.uint32 else SPECIAL)),
                          draw(st.booleans())))
        elif kind == "resize":
            edits.append(("resize", draw(st.integers(1, 80)), draw(st.integers(1, 50))))
        elif kind == "attr-delete" and keys:
            edits.append(("attr-delete", draw(st.sampled_from(keys))))
        elif kind == "attr-set" and keys:
            edits.append(("attr-set", draw(st.sampled_from(keys)),
                          draw(st.one_of(st.text(max_size=12), JSON_VALUES.map(dumps)))))
        elif kind == "attr-number" and keys:
            edits.append(("attr-number", draw(st.sampled_from(keys)),
                          draw(st.one_of(st.integers(-2 ** 31, 2 ** 31 - 1), st.sampled_from(SPECIAL)))))
        elif kind == "camera-field":
            field = draw(st.sampled_from(["width", "height", "fov_y", "near", "far", "camera_to_world"]))
            edits.append(("camera-field", field, draw(JSON_VALUES)))
        elif kind == "kind":
            edits.append(("attr-set", "kind", draw(st.sampled_from(["gbuffer", "truth", "cubemap", "ssr", "", "x"]))))
        elif kind == "extra-channel":
            edits.append(("extra-channel", draw(st.sampled_from(["A", "foo.R", "color.A", "hit.B"]))))
    return tuple(edits)


def apply_structure(channels: dict, attributes: dict, edits) -> tuple[dict, dict]:
    channels = {k: v.copy() for k, v in channels.items()}
    attributes = dict(attributes)
    for edit in edits:
        kind = edit[0]
        if kind == "drop":
            channels.pop(edit[1], None)
        elif kind == "retype" and edit[1] in channels:
            value = channels[edit[1]]
            if edit[2] == "uint32":
                value = np.nan_to_num(value, nan=0, posinf=0, neginf=0).clip(0, 2 ** 32 - 1).astype(np.uint32) \
                    if value.dtype.kind == "f" else value.astype(np.uint32)
            else:
                value = value.astype(edit[2])
            channels[edit[1]] = value
        elif kind == "inject" and edit[1] in channels:
            value = channels[edit[1]]
            flat = value.reshape(-1)
            if value.dtype.kind == "f":
                fill = np.array(edit[3]).astype(value.dtype)
            else:  # a channel retyped to UINT by an earlier edit
                fill = np.uint32(int(edit[3]) if np.isfinite(edit[3]) and 0 <= edit[3] < 2 ** 32 else 0)
            if edit[4]:
                flat[:] = fill
            else:
                flat[edit[2] % flat.size] = fill
        elif kind == "resize" and channels:
            height, width = edit[2], edit[1]
            channels = {k: np.ascontiguousarray(np.resize(v, (height, width))) for k, v in channels.items()}
        elif kind == "attr-delete":
            attributes.pop(edit[1], None)
        elif kind in ("attr-set", "attr-number"):
            attributes[edit[1]] = edit[2]
        elif kind == "camera-field":
            try:
                camera = json.loads(attributes.get("camera", "{}"))
            except (TypeError, ValueError):
                continue
            if isinstance(camera, dict):
                camera[edit[1]] = edit[2]
                attributes["camera"] = dumps(camera)
        elif kind == "extra-channel" and channels:
            shape = next(iter(channels.values())).shape
            channels[edit[1]] = np.full(shape, 0.25, np.float32)
    return channels, attributes


def write_structure(path: Path, channels: dict, attributes: dict) -> None:
    from ssrtruth import exr

    keep = {k: v for k, v in attributes.items()
            if isinstance(v, (str, int, float)) or k in ("worldToCamera", "worldToNDC")}
    keep = {k: v for k, v in keep.items() if not k.startswith(("compression", "channels", "dataWindow",
                                                                 "displayWindow", "lineOrder",
                                                                 "pixelAspectRatio", "screenWindow", "type"))}
    if channels:
        exr.write_exr(path, channels, keep)
    else:
        path.write_bytes(b"")  # no channels left: OpenEXR cannot write such a file


# ------------------------------------------------------------------ base files

class Files(dict):
    """name -> (bytes, channels, attributes), with a short repr for Hypothesis' reports."""

    def __repr__(self):
        return f"<{len(self)} EXR files: {', '.join(sorted(self))}>"


def synthetic_files(folder: Path) -> dict[str, Path]:
    """A G-buffer, truth, cubemap and SSR trace written by ``exr.write_exr`` from
    plain arrays (no Mitsuba): what ssrtruth writes, made by hand."""
    from ssrtruth import exr
    from ssrtruth.buffers import GBuffer, Trace, Truth
    from ssrtruth.camera import Camera
    from ssrtruth.ssr_params import SSRParams

    width, height = 8, 6
    camera = Camera(width, height, 45.0, 0.1, 100.0, np.eye(4))
    rng = np.random.default_rng(12)

    def layers(cls):
        out = {}
        for layer in cls.LAYERS:
            for name in layer.channel_names():
                if layer.kind == "id":
                    out[name] = rng.integers(0, 3, (height, width)).astype(np.uint32)
                elif layer.kind == "mask":
                    out[name] = (rng.random((height, width)) > 0.5).astype(np.float32)
                else:
                    out[name] = rng.random((height, width), dtype=np.float32)
        return out

    common = {"camera": camera.to_json(), "scene": "synthetic", "view": "v"}
    paths = {}
    for name, cls, extra in (("gbuffer.exr", GBuffer, {"shape_names": dumps(["a", "b", "c"])}),
                             ("truth.exr", Truth, {}),
                             ("ssr-screen.exr", Trace, {"method": "screen", "params": dumps(SSRParams().to_dict()),
                                                         "seconds": "0.5"})):
        paths[name] = folder / name
        exr.write_exr(paths[name], layers(cls), {"kind": cls.KIND, **common, **extra})
    faces = {f"{face}.{c}": rng.random((4, 4), dtype=np.float32) for face in ("px", "nx", "py", "ny", "pz", "nz")
             for c in "RGB"}
    paths["cubemap.exr"] = folder / "cubemap.exr"
    exr.write_exr(paths["cubemap.exr"], faces, {"kind": "cubemap", "probe": "[0, 1, 0]",
                                                "proxy_min": "[-1, -1, -1]", "proxy_max": "[1, 1, 1]"})
    return paths


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    from ssrtruth import exr

    paths = synthetic_files(tmp_path_factory.mktemp("synthetic-exr"))
    return Files({name: (path.read_bytes(), *exr.read_exr(path)) for name, path in paths.items()})


class Rendered(tuple):
    def __repr__(self):
        return f"<render of {self[0].name}>"


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """``ssrtruth render`` + ``trace`` of the tiny scene of tests/scene_files.py (in-process)."""
    from ssrtruth import exr
    from ssrtruth.cli import main

    folder = tmp_path_factory.mktemp("rendered-exr")
    out = folder / "out"
    assert main(["render", str(write_scene(folder)), "--size", "16x9", "--cubemap-size", "4", "--samples", "1",
                 "-q", "-o", str(out)]) == 0
    assert main(["trace", str(out), "--method", "screen", "-q"]) == 0
    files = Files({name: ((out / name).read_bytes(), *exr.read_exr(out / name)) for name in LOADERS})
    return Rendered((out, files))


def mutate_and_load(files: dict, name: str, mutation, folder: Path) -> str:
    from ssrtruth import exr

    data, channels, attributes = files[name]
    path = folder / name
    if mutation[0] == "bytes":
        path.write_bytes(apply_bytes(data, mutation[1]))
    else:
        write_structure(path, *apply_structure(channels, attributes, mutation[1]))
    return call_library(getattr(exr, LOADERS[name]), path, what=f"{LOADERS[name]} of {name} after {mutation}")


def draw_mutation(data, files: dict, name: str):
    raw, channels, attributes = files[name]
    if data.draw(st.booleans(), label="byte-level"):
        return ("bytes", data.draw(byte_mutations(len(raw)), label="bytes"))
    return ("structure", data.draw(structural_mutations(channels, attributes), label="edits"))


# ------------------------------------------------------------------ tests

def _load_property(files: dict, data) -> None:
    name = data.draw(st.sampled_from(sorted(LOADERS)), label="file")
    mutation = draw_mutation(data, files, name)
    with tempfile.TemporaryDirectory() as folder:
        mutate_and_load(files, name, mutation, Path(folder))


@fuzz_settings(ci=120, thorough=3000)
@given(data=st.data())
def test_write_exr_files_mutated_load_or_fail_in_one_line(synthetic, data):
    _load_property(synthetic, data)


@pytest.mark.mitsuba
@fuzz_settings(ci=100, thorough=3000)
@given(data=st.data())
def test_rendered_exr_files_mutated_load_or_fail_in_one_line(rendered, data):
    _load_property(rendered[1], data)


def _trace_property(capsys, rendered, data, *, command: str = "trace") -> None:
    out, files = rendered
    targets = ["gbuffer.exr", "cubemap.exr"] if command == "trace" else sorted(LOADERS)
    name = data.draw(st.sampled_from(targets), label="file")
    mutation = draw_mutation(data, files, name)
    with tempfile.TemporaryDirectory() as folder:
        directory = Path(folder) / "out"
        shutil.copytree(out, directory)
        raw, channels, attributes = files[name]
        if mutation[0] == "bytes":
            (directory / name).write_bytes(apply_bytes(raw, mutation[1]))
        else:
            write_structure(directory / name, *apply_structure(channels, attributes, mutation[1]))
        argv = [command, directory, "-q"] + (["--method", "screen", "--fast"] if command == "compare" else [])
        run_cli(capsys, argv, watched=[directory], what=f"ssrtruth {command} with {name} after {mutation}")


@pytest.mark.mitsuba
@fuzz_settings(ci=60, thorough=1500)
@given(data=st.data())
def test_trace_of_mutated_render_succeeds_or_fails_in_one_line(capsys, rendered, data):
    _trace_property(capsys, rendered, data)


@pytest.mark.mitsuba
@fuzz_settings(ci=4, thorough=100)
@given(data=st.data())
def test_compare_of_mutated_render_succeeds_or_fails_in_one_line(capsys, rendered, data):
    _trace_property(capsys, rendered, data, command="compare")


# ------------------------------------------------------------------ thorough (slow)

@pytest.mark.slow
@pytest.mark.fuzz
@fuzz_settings(ci=0, thorough=3000, profile="thorough")
@given(data=st.data())
def test_write_exr_files_mutated_thorough(synthetic, data):
    _load_property(synthetic, data)


@pytest.mark.slow
@pytest.mark.fuzz
@pytest.mark.mitsuba
@fuzz_settings(ci=0, thorough=3000, profile="thorough")
@given(data=st.data())
def test_rendered_exr_files_mutated_thorough(rendered, data):
    _load_property(rendered[1], data)


@pytest.mark.slow
@pytest.mark.fuzz
@pytest.mark.mitsuba
@fuzz_settings(ci=0, thorough=1500, profile="thorough")
@given(data=st.data())
def test_trace_of_mutated_render_thorough(capsys, rendered, data):
    _trace_property(capsys, rendered, data)


# ------------------------------------------------------------------ bugs found (minimal reproducers)
# Each is a file ssrtruth did not write, with one header attribute of the wrong
# JSON type. When the fuzzers first ran, the loaders raised a bare
# TypeError/ValueError here, which the CLI printed as a traceback (it turns
# only InputError into its one line); the library was fixed while this file
# was written, so they are regression tests now.

def _rewrite(path: Path, **attributes) -> Path:
    from ssrtruth import exr

    channels, header = exr.read_exr(path)
    header = {k: v for k, v in header.items() if k in ("kind", "camera", "shape_names", "probe", "proxy_min",
                                                        "proxy_max", "method", "params", "seconds", "scene", "view")}
    header.update(attributes)
    exr.write_exr(path, channels, header)
    return path


@pytest.fixture
def synthetic_paths(tmp_path):
    return synthetic_files(tmp_path)


def _expect_input_error(loader, path):
    from ssrtruth.exceptions import InputError

    with pytest.raises(InputError):
        loader(path)


def test_regression_camera_attribute_not_text(synthetic_paths):
    from ssrtruth import exr

    _expect_input_error(exr.load_gbuffer, _rewrite(synthetic_paths["gbuffer.exr"], camera=0))


def test_regression_shape_names_not_a_list(synthetic_paths):
    from ssrtruth import exr

    _expect_input_error(exr.load_gbuffer, _rewrite(synthetic_paths["gbuffer.exr"], shape_names="5"))


def test_regression_cubemap_probe_not_numbers(synthetic_paths):
    from ssrtruth import exr

    _expect_input_error(exr.load_cubemap, _rewrite(synthetic_paths["cubemap.exr"], probe="abc"))


def test_regression_trace_method_not_text(synthetic_paths):
    from ssrtruth import exr

    _expect_input_error(exr.load_trace, _rewrite(synthetic_paths["ssr-screen.exr"], method='["screen"]'))


def test_regression_trace_seconds_not_a_number(synthetic_paths):
    from ssrtruth import exr

    _expect_input_error(exr.load_trace, _rewrite(synthetic_paths["ssr-screen.exr"], seconds="soon"))


def test_regression_corrupt_exr_prints_nothing_on_stdout(tmp_path):
    import subprocess
    import sys

    from fuzz_support import check_cli_outcome

    paths = synthetic_files(tmp_path)
    data = bytearray(paths["gbuffer.exr"].read_bytes())
    data[300] ^= 0xFF  # found by test_write_exr_files_mutated_*: a byte of the compressed pixel data
    paths["gbuffer.exr"].write_bytes(bytes(data))
    done = subprocess.run([sys.executable, "-m", "ssrtruth", "trace", str(tmp_path), "-q"], capture_output=True,
                          text=True, timeout=120)
    assert check_cli_outcome(done.returncode, done.stderr) == "error"
    assert done.stdout == "", done.stdout
