"""Users' mesh files: OBJ + MTL (negative indices), PLY; defaults for camera,
lights and a mirror floor. Tests on the third-party assets in ../shared/assets
skip where that folder is absent."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ASSETS
from tolerances import MESHES

from ssrtruth.exceptions import InputError

CORNELL = ASSETS / "cornell-box"


def needs_assets(test):
    """Marked ``assets`` (``make test-fast`` leaves it out); skipped where the assets are absent."""
    skip = pytest.mark.skipif(not CORNELL.is_dir(), reason=f"third-party assets not found at {ASSETS}")
    return pytest.mark.assets(skip(test))

OBJ = """mtllib box.mtl
v 0 0 0
v 1 0 0
v 1 0 1
v 0 0 1
g floor
usemtl shiny
f -4 -3 -2 -1
v 0 0 0
v 0 1 0
v 1 1 0
vt 0 0
g wall
usemtl red
f -3/1 -2/1 -1/1
"""
MTL = """newmtl shiny
Kd 0.5 0.5 0.5
Ks 0.9 0.9 0.9
Ns 1000
illum 5
newmtl red
Kd 0.8 0.1 0.1
Ks 0 0 0
"""


def test_obj_negative_indices_count_back_from_the_vertices_read_so_far(tmp_path):
    from ssrtruth.gt.obj import read_obj

    (tmp_path / "box.obj").write_text(OBJ)
    (tmp_path / "box.mtl").write_text(MTL)
    objects, materials = read_obj(tmp_path / "box.obj")
    assert [o.name for o in objects] == ["shiny", "red"]
    floor, wall = objects
    np.testing.assert_array_equal(floor.vertices, [[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]])
    assert floor.faces.shape == (2, 3)  # the quad fanned into two triangles
    np.testing.assert_array_equal(wall.vertices, [[0, 0, 0], [0, 1, 0], [1, 1, 0]])  # the wall's own vertices
    assert materials["shiny"].illum == 5 and materials["red"].kd == (0.8, 0.1, 0.1)


def test_obj_vertices_split_where_texcoords_or_normals_differ(tmp_path):
    from ssrtruth.gt.obj import read_obj

    (tmp_path / "edge.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvt 0.5 0.5\n"
                                       "vn 0 0 1\nvn 0 1 0\nf 1/1/1 2/2/1 3/3/1\nf 1/4/2 -3/2/-1 4/3/2\n")
    (edge,), _ = read_obj(tmp_path / "edge.obj")
    # Positions 1 and 2 are shared, but with another normal (and UV): six vertices.
    assert len(edge.vertices) == 6
    file_normals = np.array([[0, 0, 1], [0, 1, 0]])
    np.testing.assert_array_equal(edge.normals[edge.faces[0]], file_normals[[0, 0, 0]])
    np.testing.assert_array_equal(edge.normals[edge.faces[1]], file_normals[[1, 1, 1]])
    np.testing.assert_array_equal(edge.texcoords[edge.faces[1]], [[0.5, 0.5], [1, 0], [0, 1]])
    np.testing.assert_array_equal(edge.vertices[edge.faces[1]], [[0, 0, 0], [1, 0, 0], [0, 0, 1]])


def test_mtl_maps_to_a_diffuse_base_and_a_reflective_lobe():
    from ssrtruth.gt.meshes import _bsdf_from_mtl
    from ssrtruth.gt.obj import ObjMaterial

    assert _bsdf_from_mtl(ObjMaterial("d", kd=(0.5, 0.5, 0.5)))["type"] == "diffuse"
    assert _bsdf_from_mtl(ObjMaterial("m", kd=(0.01,) * 3, ks=(0.95,) * 3, illum=5))["type"] == "conductor"
    glossy = _bsdf_from_mtl(ObjMaterial("g", kd=(0.5,) * 3, ks=(0.2,) * 3, ns=98.0, illum=2))
    assert glossy["type"] == "roughplastic" and glossy["alpha"] == pytest.approx(np.sqrt(2 / 100))


@pytest.mark.parametrize("text, fragment", [("v 0 0\n", "expected 3 numbers"), ("v 0 0 0\nf 1 2 3\n", "out of range"),
                                            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n", "out of range"),
                                            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//0 2//0 3//0\n", "out of range"),
                                            ("v 0 0 0\n", "no faces"), ("v 0 0 0\nv 1 0 0\nv x 0 0\n", "numbers")])
def test_broken_obj_files(tmp_path, text, fragment):
    from ssrtruth.gt.obj import read_obj

    (tmp_path / "bad.obj").write_text(text)
    with pytest.raises(InputError, match=fragment):
        read_obj(tmp_path / "bad.obj")


def test_obj_with_nan_vertices_is_refused(gt, tmp_path):
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="NaN or infinite vertex"):
        gt.load_scene(tmp_path / "nan.obj")


def test_missing_mtl_warns_and_uses_grey(gt, tmp_path):
    (tmp_path / "lone.obj").write_text("mtllib nowhere.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.warns(UserWarning, match="nowhere.mtl not found"):
        scene = gt.load_scene(tmp_path / "lone.obj")
    assert scene.default_view == "auto" and any(d.startswith("camera:") for d in scene.defaults)


@needs_assets
def test_cornell_box_obj_loads_with_its_objects_and_mtl_colours(gt):
    scene = gt.load_scene(CORNELL / "CornellBox-Original.obj", mirror_floor=True)
    assert set(scene.shape_names) >= {"floor", "ceiling", "backWall", "leftWall", "rightWall", "tallBox",
                                      "shortBox", "light"}
    assert scene.mirror == ("floor",)
    # Every vertex of McGuire's box lies within its 2-unit extent (trimesh scrambles these negative indices).
    bbox = scene.mitsuba.bbox()
    np.testing.assert_allclose(np.array(bbox.min), [-1.05, 0.0, -1.05], atol=0.06)
    np.testing.assert_allclose(np.array(bbox.max), [1.05, 1.99, 1.0], atol=0.06)
    gbuffer, truth = gt.render_views(scene, size=(160, 90))
    left = scene.shape_names.index("leftWall")
    albedo = gbuffer.albedo[gbuffer.shape_id == left]
    np.testing.assert_allclose(albedo.mean(axis=0), [0.63, 0.065, 0.05], atol=1e-3)  # MTL Kd, linear
    assert gbuffer.reflective.mean() > 0.01 and truth.hit[gbuffer.reflective].mean() > 0.9  # a closed box


@needs_assets
def test_cornell_mirror_box_reflects_through_its_mtl_mirror(gt):
    scene = gt.load_scene(CORNELL / "CornellBox-Mirror.obj")
    gbuffer, _ = gt.render_views(scene, size=(160, 90))
    tall = scene.shape_names.index("tallBox")
    assert gbuffer.reflective[gbuffer.shape_id == tall].all()
    np.testing.assert_allclose(gbuffer.r0[gbuffer.shape_id == tall], 0.95, atol=1e-3)


@needs_assets
@pytest.mark.parametrize("relative", ["stanford-bunny/bun_zipper.ply", "teapot/teapot.obj"])
def test_model_on_an_added_mirror_floor(gt, relative):
    scene = gt.load_scene(ASSETS / relative, mirror_floor=True)
    assert scene.mirror == ("floor",), "a closed model's own base must not become the floor"
    assert any(d.startswith("camera: framing the bounds") for d in scene.defaults), "an object is seen from outside"
    gbuffer, truth = gt.render_views(scene, size=(160, 90))
    model = [i for i, n in enumerate(scene.shape_names) if n != "floor"]
    # Measured at 160x90 (default camera): see MESHES.
    assert gbuffer.reflective.mean() > MESHES.model_reflective_share
    # The model seen in the mirror.
    assert np.isin(truth.hit_shape[gbuffer.reflective], model).mean() > MESHES.model_in_mirror_share


@needs_assets
@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.parametrize("box", ["CornellBox-Original", "CornellBox-Mirror", "CornellBox-Glossy-Floor"])
def test_cornell_boxes_through_ssrtruth_run(tmp_path, box):
    import json

    from ssrtruth.cli import main

    out = tmp_path / box
    assert main(["run", str(CORNELL / f"{box}.obj"), "--mirror-floor", "--size", "64x36", "--fast", "-q",
                 "-o", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["methods"]["screen"]["counts"]["reflective"] > 0
    assert (out / "report.html").is_file()


@needs_assets
@pytest.mark.slow
def test_conference_room_ply_without_normals_loads(gt):
    conference = ASSETS / "conference" / "conference.ply"
    with pytest.warns(UserWarning, match="dropped 53627 degenerate .zero-area. faces of 331179"):
        scene = gt.load_scene(conference, mirror_floor=True)
    triangles = sum(int(s.face_count()) for s in scene.mitsuba.shapes())  # the floor is split out of the room
    # The file has 331,179 faces, 53,627 of them with zero area (counted with
    # trimesh's area_faces); those are dropped, every other one kept.
    assert triangles == 331_179 - 53_627
    assert scene.mirror
    # No normals in the file: flat shading (no vertex normals), not trimesh's computed ones.
    assert not any(shape.has_vertex_normals() for shape in scene.mitsuba.shapes())


def test_camera_options_for_mesh_files(gt, tmp_path, capsys):
    from ssrtruth.gt.meshes import CameraChoice

    from ssrtruth.cli import main

    (tmp_path / "tri.obj").write_text("v -1 0 -1\nv 1 0 -1\nv 0 0 1\nf 1 2 3\nv 0 0.2 0\nv 0.3 0.6 0\nv 0 0.6 0.3\n"
                                      "f 4 5 6\n")
    scene = gt.load_scene(tmp_path / "tri.obj", camera=CameraChoice(look_from=(0, 3, 4), look_at=(0, 0, 0), fov=30))
    camera = gt.camera_for(scene)
    np.testing.assert_allclose(camera.eye, [0, 3, 4], atol=1e-5)
    assert camera.fov_y == pytest.approx(30.0, rel=1e-5)
    with pytest.raises(InputError, match="equals the point looked at"):
        gt.load_scene(tmp_path / "tri.obj", camera=CameraChoice(look_from=(1, 1, 1), look_at=(1, 1, 1)))
    code = main(["render", str(tmp_path / "tri.obj"), "--fov", "200", "-o", str(tmp_path / "out")])
    assert code == 2 and "--fov 200" in capsys.readouterr().err
    # Mitsuba XML scenes keep their own sensors: the camera options are refused there (--mirror-floor
    # works on them: tests/test_shapes_table.py).
    from scene_files import write_scene

    code = main(["render", str(write_scene(tmp_path)), "--fov", "30", "-o", str(tmp_path / "out2")])
    assert code == 2 and "--look-from/--look-at/--fov: applies to mesh files only" in capsys.readouterr().err


TINY_PLY = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")


def test_truncated_and_corrupt_files_are_one_line_errors(gt, tmp_path, capsys):
    from ssrtruth.cli import main

    (tmp_path / "tiny.ply").write_text(TINY_PLY)
    assert main(["render", str(tmp_path / "tiny.ply"), "--mirror-floor", "--size", "32x18", "--cubemap-size", "4",
                 "-q", "-o", str(tmp_path / "ok")]) == 0
    capsys.readouterr()
    (tmp_path / "cut.ply").write_text(TINY_PLY[: TINY_PLY.index("0 1 0")])
    (tmp_path / "junk.glb").write_bytes(bytes(range(200)))
    # A PLY cut inside its vertices reads as a mesh without faces (trimesh);
    # random bytes are not a GLB at all.
    for name, fragment in (("cut.ply", "contains no triangles"), ("junk.glb", "cannot be read as GLB")):
        code = main(["render", str(tmp_path / name), "--mirror-floor", "-q", "-o", str(tmp_path / "out")])
        err = capsys.readouterr().err
        assert code == 2 and fragment in err and err.count("\n") == 1, err
        assert not (tmp_path / "out").exists()


@needs_assets
@pytest.mark.slow
def test_conference_room_camera_is_inside_and_sees_lit_front_faces(gt):
    import mitsuba as mi

    scene = gt.load_scene(ASSETS / "conference" / "conference.ply", mirror_floor=True)
    camera_lines = [d for d in scene.defaults if d.startswith("camera:")]
    assert len(camera_lines) == 1 and camera_lines[0].startswith("camera: inside the closed room")
    # The mirror is the room's own floor (split out of the one object), not a plane under it.
    assert scene.mirror == ("floor",) and "split out of the file's object" in " ".join(scene.defaults)
    gbuffer, truth = gt.render_views(scene, size=(96, 54))
    camera = gbuffer.camera
    bbox = scene.mitsuba.bbox()
    assert np.all(camera.eye > np.array(bbox.min)) and np.all(camera.eye < np.array(bbox.max))
    # Trace every pixel's ray again and look at the file's winding: a front face
    # is hit from the side its geometric normal points to.
    directions = camera.view_to_world_directions(camera.view_ray_directions()).reshape(-1, 3).astype(np.float32)
    ray = mi.Ray3f(mi.Point3f(*(float(v) for v in camera.eye)),
                   mi.Vector3f(directions[:, 0], directions[:, 1], directions[:, 2]))
    si = scene.mitsuba.ray_intersect(ray)
    front = (si.is_valid().numpy() & (np.sum(si.n.numpy().T * directions, axis=1) < 0)).reshape(gbuffer.valid.shape)
    lit = gbuffer.valid & (gbuffer.color.max(axis=2) > 1e-3)
    # Measured at 96x54: see MESHES.
    assert (front & lit).mean() > MESHES.conference_lit_front_share
    # A closed room: the mirror floor is in view and its rays come back.
    assert gbuffer.reflective.mean() > 0.05 and truth.hit[gbuffer.reflective].mean() > 0.99


def box_obj(size=(4.0, 2.0, 3.0), *, inward: bool) -> str:
    """A closed box as one OBJ object, its faces wound outwards (an object) or inwards (a room)."""
    sx, sy, sz = size
    corners = [(x, y, z) for x in (0, sx) for y in (0, sy) for z in (0, sz)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]  # outward
    lines = [f"v {x} {y} {z}" for x, y, z in corners]
    for quad in quads:
        order = quad[::-1] if inward else quad
        lines.append("f " + " ".join(str(k + 1) for k in order))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("inward", [False, True])
def test_closed_box_is_a_room_only_when_its_faces_point_in(gt, tmp_path, inward):
    from ssrtruth.gt.meshes import _checked_objects, _closed_room, _Part
    from ssrtruth.gt.obj import read_obj

    (tmp_path / "box.obj").write_text(box_obj(inward=inward))
    (box,), _ = read_obj(tmp_path / "box.obj")
    objects = _checked_objects(tmp_path / "box.obj", [_Part("box", box.vertices, box.faces, {"type": "diffuse"})])
    assert _closed_room(objects, np.zeros(3), np.array([4.0, 2.0, 3.0])) == inward
    scene = gt.load_scene(tmp_path / "box.obj", mirror_floor=True)
    eye = gt.camera_for(scene).eye
    inside = bool(np.all(eye > 0) and np.all(eye < [4, 2, 3]))
    assert inside == inward
    if inward:  # the room's own floor becomes the mirror, and it is in view
        assert scene.mirror == ("floor",) and "split out" in " ".join(scene.defaults)
        gbuffer, truth = gt.render_views(scene, size=(48, 27))
        assert gbuffer.reflective.mean() > 0.1 and truth.hit[gbuffer.reflective].all()
    else:  # an object: a plane is added under it
        assert any(d.startswith("floor: added") for d in scene.defaults)


@pytest.mark.parametrize("files, fragment", [
    ({"bad.gltf": '{"asset": {"version": "2.0"}, "buffers": true}'},
     "not a valid glTF file (its 'buffers' is not an array)"),
    ({"bad.obj": "mtllib bad.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m\nf 1 2 3\n", "bad.mtl": "newmtl m\nKd junk\n"},
     "bad.mtl: line 2: expected 1 numbers"),
])
def test_malformed_values_are_one_line_errors(gt, tmp_path, capsys, files, fragment):
    """Found by tests/test_fuzz_meshes.py: a JSON value of the wrong type, a colour that is no number."""
    from ssrtruth.cli import main

    for name, text in files.items():
        (tmp_path / name).write_text(text)
    scene = tmp_path / next(iter(files))
    code = main(["render", str(scene), "-q", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and err.count("\n") == 1, err
