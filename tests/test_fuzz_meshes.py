"""Fuzzing the mesh loaders (issue 12, item 9): small valid OBJ + MTL, ASCII
and binary PLY, glTF and GLB files written here, mutated (bytes, tokens,
lines, face indices, header counts, glTF JSON fields), then loaded by
``gt.load_scene`` and rendered by ``ssrtruth render``: success, or one
``InputError`` line (exit status 2 on the CLI), never a traceback, a hang or
a half-written output. Every test here loads Mitsuba. Profiles and the
contract: tests/fuzz_support.py.
"""

from __future__ import annotations

import json
import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz_support import call_library, fuzz_settings, report_outcomes, run_cli
from mesh_builders import QUAD, ply_text, quadrant_texture, write_gltf, write_textured_obj

pytestmark = pytest.mark.mitsuba

TOKENS = ["-1", "0", "1", "2", "3", "4", "5", "-5", "999999", "2147483648", "-2147483649", "nan", "inf", "-inf",
          "1e309", "-0", "0.5", "abc", "v", "vt", "vn", "f", "o", "g", "usemtl", "mtllib", "newmtl", "Kd", "Ks",
          "Ns", "illum", "map_Kd", "1/2/3", "1//1", "//", "/", "1/", "-1/-1/-1", "#", "\\", "é", "\x00", "",
          "ply", "end_header", "element", "property", "list", "uchar", "int", "float", "double", "vertex", "face",
          "format", "binary_little_endian", "ascii", "1.0", "quad.mtl", "missing.png", "../x.png"]
JSON_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-2 ** 33, 2 ** 33),
                        st.sampled_from([0, 1, 2, 3, 4, 5, 6, 5120, 5121, 5123, 5125, 5126, -1, 2 ** 31]),
                        st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
                        st.sampled_from(["SCALAR", "VEC2", "VEC3", "VEC4", "MAT4", "card.bin", "data:,", "../etc"]),
                        st.lists(st.integers(-3, 7), max_size=4))


@pytest.fixture(scope="module", autouse=True)
def _outcomes():
    yield from report_outcomes(__name__)


# ------------------------------------------------------------------ base files

CUBE_OBJ = """# a cube in two groups, negative indices, normals
mtllib cube.mtl
o box
v -1 0 -1
v 1 0 -1
v 1 2 -1
v -1 2 -1
v -1 0 1
v 1 0 1
v 1 2 1
v -1 2 1
vn 0 0 1
vn 0 0 -1
g front
usemtl shiny
f 5//1 6//1 7//1 8//1
g back
usemtl matte
f -5//2 -6//2 -7//2
f -5//2 -7//2 -8//2
o floor
v -5 0 -5
v 5 0 -5
v 5 0 5
v -5 0 5
f -4 -1 -2 -3
"""
CUBE_MTL = """newmtl shiny
Kd 0.2 0.3 0.4
Ks 0.9 0.9 0.9
Ns 900
illum 3
newmtl matte
Kd 0.8 0.1 0.1
illum 2
"""


class Bases(dict):
    """name -> (folder-relative files: name -> bytes, main file name); short repr for Hypothesis."""

    def __repr__(self):
        return f"<mesh files {', '.join(sorted(self))}>"


def _binary_ply(vertices, faces) -> bytes:
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    body = np.asarray(vertices, "<f4").tobytes()
    for face in faces:
        body += struct.pack("<B", len(face)) + np.asarray(face, "<i4").tobytes()
    return header + body


def _glb(gltf_path: Path) -> bytes:
    """The glTF file of ``write_gltf`` (data-URI buffer) as a GLB with a BIN chunk."""
    import base64

    document = json.loads(gltf_path.read_text())
    uri = document["buffers"][0].pop("uri")
    binary = base64.b64decode(uri.split(",", 1)[1])
    binary += b"\0" * (-len(binary) % 4)
    document["buffers"][0]["byteLength"] = len(binary)
    document.pop("images", None)
    document.pop("textures", None)
    document["materials"][0]["pbrMetallicRoughness"].pop("baseColorTexture", None)
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    chunks = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mesh-bases")
    out = Bases()
    (folder / "quad").mkdir()
    obj = write_textured_obj(folder / "quad", texture=quadrant_texture())
    out["obj-textured"] = ({p.name: p.read_bytes() for p in obj.parent.iterdir()}, "quad.obj")
    out["obj-cube"] = ({"cube.obj": CUBE_OBJ.encode(), "cube.mtl": CUBE_MTL.encode()}, "cube.obj")
    tris = [[0, 1, 2], [0, 2, 3]]
    floor = np.array([[-3, -1, -3], [3, -1, -3], [3, -1, 3], [-3, -1, 3]], np.float32)
    vertices = np.concatenate([QUAD, floor])
    faces = tris + [[4, 6, 5], [4, 7, 6]]
    out["ply-ascii"] = ({"mesh.ply": ply_text(vertices, faces, normals=np.tile([0, 0, 1.0], (8, 1))).encode()},
                        "mesh.ply")
    out["ply-binary"] = ({"mesh.ply": _binary_ply(vertices, faces)}, "mesh.ply")
    gltf = write_gltf(folder / "card.gltf", texture=quadrant_texture(), normals=np.tile([0, 0, 1.0], (4, 1)))
    out["gltf"] = ({"card.gltf": gltf.read_bytes()}, "card.gltf")
    out["glb"] = ({"card.glb": _glb(gltf)}, "card.glb")
    return out


# ------------------------------------------------------------------ mutations

def _is_text(name: str) -> bool:
    return name.endswith((".obj", ".mtl", ".gltf")) or name.endswith(".ply")


@st.composite
def mutation(draw, files: dict, main: str):
    """(file to change, kind, parameters)."""
    target = draw(st.sampled_from(sorted(files)))
    data = files[target]
    kinds = ["truncate", "overwrite", "insert", "delete-file"]
    if target.endswith((".obj", ".mtl")) or data.startswith(b"ply\nformat ascii"):
        kinds += ["token", "token", "token", "line-delete", "line-duplicate", "line-swap"]
    if data.startswith(b"ply"):
        kinds += ["ply-count", "ply-count"]
    if target.endswith(".gltf"):
        kinds += ["json", "json", "json"]
    if target.endswith(".glb"):
        kinds += ["glb-json", "glb-json", "glb-length"]
    kind = draw(st.sampled_from(kinds))
    size = len(data)
    if kind == "truncate":
        return (target, kind, draw(st.integers(0, max(size - 1, 0))))
    if kind == "overwrite":
        return (target, kind, tuple(draw(st.lists(st.tuples(st.integers(0, max(size - 1, 0)), st.integers(0, 255)),
                                                  min_size=1, max_size=6))))
    if kind == "insert":
        return (target, kind, draw(st.integers(0, size)), draw(st.binary(min_size=1, max_size=16)))
    if kind == "token":
        return (target, kind, tuple(draw(st.lists(st.tuples(st.integers(0, 10 ** 6), st.sampled_from(TOKENS)),
                                                  min_size=1, max_size=4))))
    if kind in ("line-delete", "line-duplicate", "line-swap"):
        return (target, kind, draw(st.integers(0, 10 ** 6)), draw(st.integers(0, 10 ** 6)))
    if kind == "ply-count":
        return (target, kind, draw(st.sampled_from(["vertex", "face"])),
                draw(st.one_of(st.integers(-2, 20), st.sampled_from([2 ** 31, 2 ** 32 + 1, 10 ** 12]))))
    if kind in ("json", "glb-json"):
        return (target, kind, tuple(draw(st.lists(st.tuples(st.integers(0, 10 ** 6), JSON_VALUES),
                                                  min_size=1, max_size=3))))
    if kind == "glb-length":
        return (target, kind, draw(st.integers(0, 11)), draw(st.integers(0, 2 ** 32 - 1)))
    return (target, kind)


def _json_leaves(node, path=()):
    """Every (path, value) of a JSON tree, containers included."""
    yield path, node
    if isinstance(node, dict):
        for key in sorted(node):
            yield from _json_leaves(node[key], path + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _json_leaves(value, path + (i,))


def _json_edit(document, edits):
    for pick, value in edits:
        leaves = [p for p, _ in _json_leaves(document) if p]
        if not leaves:
            break
        path = leaves[pick % len(leaves)]
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        if value is None and isinstance(parent, dict) and pick % 2:
            del parent[path[-1]]  # a missing field as well as a null one
        else:
            parent[path[-1]] = value
    return document


def apply(data: bytes, change) -> bytes | None:
    """The changed bytes of the target file; ``None`` removes it."""
    kind = change[1]
    if kind == "truncate":
        return data[:change[2]]
    if kind == "overwrite":
        out = bytearray(data)
        for position, value in change[2]:
            if out:
                out[position % len(out)] = value
        return bytes(out)
    if kind == "insert":
        return data[:change[2]] + change[3] + data[change[2]:]
    if kind == "delete-file":
        return None
    if kind == "token":
        lines = data.decode("latin-1").split("\n")
        for pick, token in change[2]:
            spots = [(i, j) for i, line in enumerate(lines) for j, _ in enumerate(line.split(" "))]
            i, j = spots[pick % len(spots)]
            words = lines[i].split(" ")
            words[j] = token
            lines[i] = " ".join(words)
        return "\n".join(lines).encode("latin-1", errors="replace")
    if kind.startswith("line-"):
        lines = data.split(b"\n")
        i, j = change[2] % len(lines), change[3] % len(lines)
        if kind == "line-delete":
            del lines[i]
        elif kind == "line-duplicate":
            lines.insert(j, lines[i])
        else:
            lines[i], lines[j] = lines[j], lines[i]
        return b"\n".join(lines)
    if kind == "ply-count":
        head, sep, body = data.partition(b"end_header\n")
        head = b"\n".join(f"element {change[2]} {change[3]}".encode() if line.startswith(f"element {change[2]} ".encode())
                          else line for line in head.split(b"\n"))
        return head + sep + body
    if kind == "json":
        return json.dumps(_json_edit(json.loads(data), change[2])).encode()
    if kind == "glb-json":
        length = struct.unpack_from("<I", data, 12)[0]
        document = _json_edit(json.loads(data[20:20 + length]), change[2])
        text = json.dumps(document).encode()
        text += b" " * (-len(text) % 4)
        rest = data[20 + length:]
        chunks = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
        return struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks
    if kind == "glb-length":
        out = bytearray(data)
        # one of the header's / first chunk's u32 fields: magic, version, length, chunk length, chunk type
        offsets = [0, 4, 8, 12, 16]
        struct.pack_into("<I", out, offsets[change[2] % len(offsets)], change[3])
        return bytes(out)
    raise AssertionError(kind)


def materialise(bases: Bases, name: str, change, folder: Path) -> Path:
    files, main = bases[name]
    for file, data in files.items():
        new = apply(data, change) if file == change[0] else data
        if new is not None:
            (folder / file).write_bytes(new)
    return folder / main


# ------------------------------------------------------------------ tests

def _draw_case(bases, data):
    name = data.draw(st.sampled_from(sorted(bases)), label="base")
    files, main = bases[name]
    return name, data.draw(mutation(files, main), label="change")


def _load_property(gt, bases, data) -> None:
    name, change = _draw_case(bases, data)
    with tempfile.TemporaryDirectory() as folder:
        path = materialise(bases, name, change, Path(folder))
        call_library(gt.load_scene, path, mirror_floor=True, what=f"load_scene of {name} after {change}")


def _render_property(capsys, bases, data) -> None:
    name, change = _draw_case(bases, data)
    with tempfile.TemporaryDirectory() as folder:
        path = materialise(bases, name, change, Path(folder))
        out = Path(folder) / "out"
        outcome = run_cli(capsys, ["render", path, "--mirror-floor", "--size", "8x6", "--cubemap-size", "2",
                                   "--samples", "1", "-q", "-o", out],
                          watched=[out], what=f"ssrtruth render of {name} after {change}")
        if outcome == "error":
            assert not out.exists() or not any(out.iterdir()), f"{name} after {change}: a failure wrote files"


@fuzz_settings(ci=150, thorough=4000)
@given(data=st.data())
def test_mutated_mesh_files_load_or_fail_in_one_line(gt, bases, data):
    _load_property(gt, bases, data)


@fuzz_settings(ci=40, thorough=800)
@given(data=st.data())
def test_render_of_mutated_mesh_files_succeeds_or_fails_in_one_line(gt, capsys, bases, data):
    _render_property(capsys, bases, data)


@pytest.mark.slow
@pytest.mark.fuzz
@fuzz_settings(ci=0, thorough=4000, profile="thorough")
@given(data=st.data())
def test_mutated_mesh_files_load_thorough(gt, bases, data):
    _load_property(gt, bases, data)


@pytest.mark.slow
@pytest.mark.fuzz
@fuzz_settings(ci=0, thorough=800, profile="thorough")
@given(data=st.data())
def test_render_of_mutated_mesh_files_thorough(gt, capsys, bases, data):
    _render_property(capsys, bases, data)


# ------------------------------------------------------------------ bugs found (minimal reproducers)
# Found by the fuzzers against the library of the day (a bare exception out of
# gt.load_scene, a traceback on the CLI); fixed while this file was written,
# kept as regression tests: each must now be one InputError line.

def _gltf_case(tmp_path, edit) -> Path:
    path = write_gltf(tmp_path / "card.gltf", texture=quadrant_texture(), normals=np.tile([0, 0, 1.0], (4, 1)))
    document = json.loads(path.read_text())
    edit(document)
    path.write_text(json.dumps(document))
    return path


def _one_line_input_error(gt, path) -> str:
    from ssrtruth.exceptions import InputError

    with pytest.raises(InputError) as caught:
        gt.load_scene(path, mirror_floor=True)
    assert "\n" not in str(caught.value)
    return str(caught.value)


def test_regression_gltf_base_colour_texture_not_an_object(gt, tmp_path):
    # was: AttributeError: 'numpy.ndarray' object has no attribute 'convert' (gt/meshes.py, _image_texture)
    path = _gltf_case(tmp_path, lambda d: d["materials"][0]["pbrMetallicRoughness"].update(baseColorTexture=[]))
    assert "card.gltf" in _one_line_input_error(gt, path)


def test_regression_gltf_scene_without_nodes(gt, tmp_path):
    # was: ValueError: No path from world->GLTF! (trimesh, through gt/meshes.py _read_parts)
    path = _gltf_case(tmp_path, lambda d: d["scenes"][0].update({"7odes": d["scenes"][0].pop("nodes")}))
    assert "card.gltf" in _one_line_input_error(gt, path)
