"""Bad mesh files: one line on stderr naming the file and the problem, exit
status 2 and nothing written; what can go on (missing textures, degenerate
faces among good ones) is a warning."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mesh_builders import QUAD, ply_text, quadrant_texture, write_gltf

from ssrtruth.cli import main
from ssrtruth.exceptions import InputError


def cli_error(capsys, path, out, *extra) -> str:
    """Run ``ssrtruth render`` on a bad file; its one error line (asserts exit 2, nothing written)."""
    code = main(["render", str(path), "--mirror-floor", "--size", "32x18", "--cubemap-size", "4", "-q",
                 "-o", str(out), *extra])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("ssrtruth: error:")]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert not out.exists() or not any(out.iterdir())
    return lines[0]


@pytest.fixture(scope="module")
def binary_ply(tmp_path_factory):
    import trimesh

    path = tmp_path_factory.mktemp("ply") / "ball.ply"
    trimesh.creation.icosphere(subdivisions=2).export(path)  # binary little-endian
    return path.read_bytes()


@pytest.mark.parametrize("where, fragment", [("vertices", "its data is not as long as its header says"),
                                             ("faces", "its data is not as long as its header says"),
                                             ("header", "its header has no end_header line")])
def test_truncated_binary_ply(gt, capsys, tmp_path, binary_ply, where, fragment):
    end = binary_ply.index(b"end_header\n") + len(b"end_header\n")
    cut = {"vertices": end + 100, "faces": len(binary_ply) - 50, "header": end - 20}[where]
    (tmp_path / "cut.ply").write_bytes(binary_ply[:cut])
    line = cli_error(capsys, tmp_path / "cut.ply", tmp_path / "out")
    assert "cut.ply" in line and fragment in line


def test_not_a_ply_at_all(gt, capsys, tmp_path):
    (tmp_path / "fake.ply").write_bytes(b"solid cube\nfacet normal 0 0 1\n")
    assert "not a PLY file" in cli_error(capsys, tmp_path / "fake.ply", tmp_path / "out")


def test_gltf_whose_buffer_file_is_missing(gt, capsys, tmp_path):
    write_gltf(tmp_path / "card.gltf", separate_buffer=True)
    (tmp_path / "card.bin").unlink()
    line = cli_error(capsys, tmp_path / "card.gltf", tmp_path / "out")
    assert "card.gltf" in line and "buffer file card.bin not found" in line


def test_gltf_with_broken_json(gt, capsys, tmp_path):
    (tmp_path / "broken.gltf").write_text('{"asset": {"version": "2.0"}, ')
    assert "not a glTF file (invalid JSON" in cli_error(capsys, tmp_path / "broken.gltf", tmp_path / "out")


def test_gltf_whose_image_is_missing_warns_and_uses_the_factor(gt, tmp_path):
    path = write_gltf(tmp_path / "card.gltf", texture=quadrant_texture(), factor=(0.2, 0.4, 0.6, 1.0))
    document = json.loads(path.read_text())
    document["images"][0]["uri"] = "gone.png"
    path.write_text(json.dumps(document))
    with pytest.warns(UserWarning, match="texture gone.png not found; using the base-colour factor"):
        scene = gt.load_scene(path, mirror_floor=True)
    gbuffer, _ = gt.render_views(scene, size=(32, 18))
    card = gbuffer.shape_id == scene.shape_names.index("card")
    # trimesh keeps the factor as 8 bits (0.2 -> 51/255 exactly, 0.4 -> 102/255, 0.6 -> 153/255).
    np.testing.assert_allclose(gbuffer.albedo[card].mean(axis=0), [0.2, 0.4, 0.6], atol=2.5e-3)


def test_nan_vertices_in_a_ply(gt, capsys, tmp_path):
    vertices = QUAD.astype(np.float64).copy()
    vertices[2, 1] = np.nan
    (tmp_path / "nan.ply").write_text(ply_text(vertices, [[0, 1, 2], [0, 2, 3]]))
    line = cli_error(capsys, tmp_path / "nan.ply", tmp_path / "out")
    assert "nan.ply" in line and "NaN or infinite vertex positions (1 of 4 vertices, the first at index 2)" in line


def test_face_index_outside_the_vertices(gt, capsys, tmp_path):
    (tmp_path / "far.ply").write_text(ply_text(QUAD, [[0, 1, 2], [0, 2, 9]]))
    line = cli_error(capsys, tmp_path / "far.ply", tmp_path / "out")
    assert "far.ply" in line and "face indices outside its 4 vertices" in line


def test_degenerate_faces_are_dropped_with_a_warning(gt, tmp_path):
    vertices = np.vstack([QUAD, [[3, 0, 0], [4, 0, 0], [5, 0, 0]]])  # the last three on one line
    faces = [[0, 1, 2], [0, 2, 3], [4, 5, 6], [1, 1, 2]]
    (tmp_path / "some.ply").write_text(ply_text(vertices, faces))
    with pytest.warns(UserWarning, match=r"some\.ply: dropped 2 degenerate \(zero-area\) faces of 4"):
        scene = gt.load_scene(tmp_path / "some.ply")
    assert sum(int(shape.face_count()) for shape in scene.mitsuba.shapes()) == 2
    # The dropped faces' vertices are gone too: the bounds are the quad's.
    np.testing.assert_allclose(np.array(scene.mitsuba.bbox().max), [1, 1, 0], atol=1e-6)


def test_only_degenerate_faces_are_refused(gt, capsys, tmp_path):
    (tmp_path / "flat.ply").write_text(ply_text(QUAD, [[0, 1, 1], [2, 2, 2]]))
    line = cli_error(capsys, tmp_path / "flat.ply", tmp_path / "out")
    assert "flat.ply" in line and "every face is degenerate (zero area; 2 faces)" in line


def test_mirror_glob_matching_no_shape_of_a_mesh_file(gt, capsys, tmp_path):
    (tmp_path / "quad.ply").write_text(ply_text(QUAD, [[0, 1, 2], [0, 2, 3]]))
    line = cli_error(capsys, tmp_path / "quad.ply", tmp_path / "out", "--mirror", "wall-*")
    assert "--mirror 'wall-*'" in line and "matches no shape" in line and "quad" in line


def test_unknown_mesh_format(gt, capsys, tmp_path):
    (tmp_path / "model.stl").write_text("solid x\nendsolid x\n")
    line = cli_error(capsys, tmp_path / "model.stl", tmp_path / "out")
    assert "model.stl" in line and "unsupported format '.stl'" in line


def test_load_scene_raises_input_error_not_other_exceptions(gt, tmp_path, binary_ply):
    (tmp_path / "cut.ply").write_bytes(binary_ply[: len(binary_ply) // 2])
    with pytest.raises(InputError):
        gt.load_scene(tmp_path / "cut.ply")
