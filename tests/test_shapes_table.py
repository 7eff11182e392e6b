"""The shapes of a scene (``ssrtruth scenes FILE``): names for unnamed shapes,
the shapes table, ``--mirror`` by material (BSDF id), ``--mirror-floor`` on
Mitsuba XML scenes (a whole floor shape, or a floor split out of one big mesh)
and scenes without shapes. Hand-written XML scenes in tmp dirs; the
conference room of ../shared/assets where marked ``assets``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ASSETS
from scene_files import write_scene

from ssrtruth.exceptions import InputError

pytestmark = pytest.mark.mitsuba

SENSOR = """
  <sensor type="perspective" id="front">
    <float name="fov" value="50"/><string name="fov_axis" value="y"/>
    <transform name="to_world"><lookat origin="{eye}" target="{target}" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="36"/></film>
  </sensor>
  <emitter type="point"><point name="position" x="2" y="4" z="3"/><rgb name="intensity" value="20"/></emitter>"""


def xml(folder: Path, body: str, *, name: str = "scene.xml", eye: str = "0,2,6", target: str = "0,0.5,0") -> Path:
    path = Path(folder) / name
    path.write_text(f'<scene version="3.0.0">{SENSOR.format(eye=eye, target=target)}{body}\n</scene>\n')
    return path


def write_ply(path: Path, vertices, faces) -> Path:
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x", "property float y",
             "property float z", f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(str(float(v)) for v in vertex) for vertex in vertices]
    lines += ["3 " + " ".join(str(int(k)) for k in face) for face in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


QUAD = ([(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)], [(0, 2, 1), (0, 3, 2)])


def room_ply(path: Path) -> Path:
    """One mesh: a 4 x 2 x 4 room without a ceiling (the floor's 2 triangles face up, the
    walls in) and a closed 1 x 1 x 1 block standing on the floor (12 triangles)."""
    vertices, faces = [], []

    def quad(corners):
        base = len(vertices)
        vertices.extend(corners)
        faces.extend([(base, base + 1, base + 2), (base, base + 2, base + 3)])

    quad([(-2, 0, -2), (-2, 0, 2), (2, 0, 2), (2, 0, -2)])       # floor, normal +y
    quad([(-2, 0, -2), (2, 0, -2), (2, 2, -2), (-2, 2, -2)])     # back wall, normal +z
    quad([(-2, 0, 2), (-2, 2, 2), (2, 2, 2), (2, 0, 2)])         # front wall, normal -z
    quad([(-2, 0, -2), (-2, 2, -2), (-2, 2, 2), (-2, 0, 2)])     # left wall, normal +x
    quad([(2, 0, -2), (2, 0, 2), (2, 2, 2), (2, 2, -2)])         # right wall, normal -x
    lo, hi = (-0.5, 0.0, -0.5), (0.5, 1.0, 0.5)                  # the block, faces outwards
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    quad([(x0, y1, z0), (x0, y1, z1), (x1, y1, z1), (x1, y1, z0)])  # top, +y (up, but not at the floor's level)
    quad([(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)])  # bottom, -y
    quad([(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)])  # +z
    quad([(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)])  # -z
    quad([(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)])  # +x
    quad([(x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0)])  # -x
    return write_ply(path, vertices, faces)


# ------------------------------------------------------------------ names


def test_unnamed_shapes_are_named_after_their_file_then_bsdf_then_kind(gt, tmp_path):
    write_ply(tmp_path / "tile.ply", *QUAD)
    path = xml(tmp_path, """
      <bsdf type="roughconductor" id="mat-metal"><float name="alpha" value="0.2"/></bsdf>
      <shape type="ply"><string name="filename" value="tile.ply"/></shape>
      <shape type="ply"><string name="filename" value="tile.ply"/><ref id="mat-metal"/></shape>
      <shape type="sphere"><point name="center" x="0" y="1" z="0"/><ref id="mat-metal"/></shape>
      <shape type="sphere"><point name="center" x="2" y="1" z="0"/><bsdf type="diffuse"/></shape>
      <shape type="ply" id="tile"><string name="filename" value="tile.ply"/></shape>""")
    scene = gt.load_scene(path)
    # The id "tile" keeps its name; the unnamed copies of tile.ply get suffixes, in file order.
    assert scene.shape_names == ("tile-2", "tile-3", "mat-metal", "sphere", "tile")
    assert gt.load_scene(path).shape_names == scene.shape_names  # stable across loads


# ------------------------------------------------------------------ the table


def test_shapes_table_rows(gt, tmp_path):
    path = xml(tmp_path, """
      <bsdf type="roughconductor" id="mat-metal"><float name="alpha" value="0.2"/></bsdf>
      <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="10"/>
        </transform><bsdf type="twosided" id="mat-floor"><bsdf type="diffuse"/></bsdf></shape>
      <shape type="sphere" id="ball"><point name="center" x="0" y="1" z="0"/><float name="radius" value="0.5"/>
        <ref id="mat-metal"/></shape>
      <shape type="cube" id="block"><transform name="to_world"><translate x="2" y="1"/></transform>
        <bsdf type="conductor"/></shape>""")
    rows = {row.name: row for row in gt.scene_shapes(gt.load_scene(path))}
    assert list(rows) == ["floor", "ball", "block"]
    floor, ball, block = rows["floor"], rows["ball"], rows["block"]
    assert (floor.material, floor.bsdf, floor.kind, floor.triangles) == ("mat-floor", "SmoothDiffuse", "mesh", 2)
    assert floor.area == pytest.approx(400.0, rel=1e-5) and not floor.reflective  # 20 x 20 units
    assert (ball.material, ball.kind, ball.triangles) == ("mat-metal", "sphere", None)
    assert ball.area == pytest.approx(np.pi, rel=1e-5)  # 4 pi 0.5^2
    assert ball.reflective and ball.roughness == pytest.approx(0.2)
    assert (block.material, block.bsdf, block.triangles) == ("", "SmoothConductor", 12)
    assert block.area == pytest.approx(24.0, rel=1e-5) and block.reflective and block.roughness == 0.0
    # Mirror overrides show in the table.
    rows = {row.name: row for row in gt.scene_shapes(gt.load_scene(path), mirror=["mat-floor"])}
    assert rows["floor"].reflective and rows["floor"].source == "mirror override"


def test_cli_scenes_file_prints_the_table(gt, tmp_path, capsys):
    from ssrtruth.cli import main

    path = write_scene(tmp_path)
    assert main(["scenes", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"scene ({path}): 2 shapes, 2 triangles; views: front (default)"
    assert lines[1].split() == ["shape", "material", "triangles", "area", "reflective"]
    assert lines[2].split() == ["floor", "(SmoothConductor)", "2", "400", "yes,", "roughness", "0"]
    assert lines[3].split() == ["ball", "(SmoothDiffuse)", "sphere", "8.042", "no"]
    assert len(lines) == 4
    assert main(["scenes", str(path), "--mirror", "ball"]) == 0
    assert capsys.readouterr().out.splitlines()[3].endswith("yes, roughness 0 (mirror override)")
    # Without SCENE: the bundled scenes, as before.
    assert main(["scenes", "--no-views"]) == 0
    out = capsys.readouterr().out
    assert "mirror-sphere" in out and "atrium" in out
    assert main(["scenes", "--mirror", "x"]) == 2
    assert capsys.readouterr().err == "ssrtruth: error: --mirror: needs a SCENE to list the shapes of\n"


# ------------------------------------------------------------------ --mirror by material


def test_mirror_glob_matches_bsdf_ids(gt, tmp_path):
    path = xml(tmp_path, """
      <bsdf type="diffuse" id="mat-red"><rgb name="reflectance" value="0.8,0.1,0.1"/></bsdf>
      <bsdf type="diffuse" id="wood"/>
      <shape type="sphere" id="a"><point name="center" x="-1" y="1" z="0"/><ref id="mat-red"/></shape>
      <shape type="sphere" id="b"><point name="center" x="1" y="1" z="0"/><ref id="mat-red"/></shape>
      <shape type="sphere" id="c"><point name="center" x="0" y="3" z="0"/><ref id="wood"/></shape>""")
    scene = gt.load_scene(path)
    materials = gt.shape_materials(scene.mitsuba.shapes(), scene.shape_names, ["mat-*"])
    assert [m.source for m in materials] == ["mirror override", "mirror override", "bsdf"]
    assert all(m.r0 == (1.0, 1.0, 1.0) for m in materials[:2]) and not materials[2].reflective
    with pytest.raises(InputError) as caught:
        gt.shape_materials(scene.mitsuba.shapes(), scene.shape_names, ["glass*"])
    assert str(caught.value) == ("mirror 'glass*': matches no shape (shapes: a, b, c) and no material "
                                 "(materials: mat-red, wood)")


def test_cli_mirror_matching_nothing_lists_shapes_and_materials(gt, tmp_path, capsys):
    from ssrtruth.cli import main

    code = main(["scenes", str(write_scene(tmp_path)), "--mirror", "nope*"])
    err = capsys.readouterr().err
    assert code == 2 and err == ("ssrtruth: error: --mirror 'nope*': matches no shape (shapes: floor, ball) and no "
                                 "material (the shapes' BSDFs have no ids)\n")


# ------------------------------------------------------------------ --mirror-floor on XML


def test_mirror_floor_on_xml_picks_the_floor_shape(gt, tmp_path):
    from scene_files import FLOOR_DIFFUSE

    scene = gt.load_scene(write_scene(tmp_path, floor=FLOOR_DIFFUSE), mirror_floor=True)
    assert scene.mirror == ("floor",) and scene.shape_names == ("floor", "ball")
    assert any(d.startswith("mirror: 'floor' is a perfect mirror") for d in scene.defaults)
    rows = {row.name: row for row in gt.scene_shapes(scene)}
    assert rows["floor"].reflective and rows["floor"].source == "mirror override" and not rows["ball"].reflective


def test_mirror_floor_splits_the_floor_out_of_one_big_mesh(gt, tmp_path):
    room_ply(tmp_path / "room.ply")
    path = xml(tmp_path, """
      <shape type="ply"><string name="filename" value="room.ply"/>
        <bsdf type="twosided" id="plaster"><bsdf type="diffuse"/></bsdf></shape>
      <emitter type="constant"><rgb name="radiance" value="0.3,0.5,0.9"/></emitter>""",
               eye="0,1.5,1.8", target="0,0,-1")
    plain = gt.load_scene(path)
    assert plain.shape_names == ("room",)  # the file's stem
    scene = gt.load_scene(path, mirror_floor=True)
    assert scene.shape_names == ("room", "floor") and scene.mirror == ("floor",)
    assert "split out of 'room'" in " ".join(scene.defaults)
    rows = {row.name: row for row in gt.scene_shapes(scene)}
    # The floor's 2 upward triangles (the block's top is up but above the floor's level).
    assert rows["floor"].triangles == 2 and rows["floor"].area == pytest.approx(16.0, rel=1e-5)
    assert rows["room"].triangles == 8 + 12
    assert rows["floor"].material == rows["room"].material == "plaster"  # the mesh's own BSDF, on both
    assert rows["floor"].reflective and not rows["room"].reflective
    assert list(scene.views) == ["front"]
    gbuffer, truth = gt.render_views(scene, size=(48, 27))
    on_floor = gbuffer.shape_id == scene.shape_names.index("floor")
    assert on_floor.mean() > 0.2 and np.array_equal(gbuffer.reflective, on_floor)
    assert truth.hit[on_floor].mean() > 0.3  # the walls and the block are seen in the mirror


def test_mirror_floor_without_a_floor_is_one_line(gt, tmp_path, capsys):
    from ssrtruth.cli import main

    path = xml(tmp_path, '<shape type="sphere" id="ball"><bsdf type="diffuse"/></shape>')
    code = main(["scenes", str(path), "--mirror-floor"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"ssrtruth: error: --mirror-floor: the Mitsuba scene {path} has no floor")
    with pytest.raises(InputError, match="has no floor"):
        gt.load_scene(path, mirror_floor=True)


def test_camera_options_stay_refused_on_xml(gt, tmp_path):
    from ssrtruth.gt.meshes import CameraChoice

    with pytest.raises(InputError) as caught:
        gt.load_scene(write_scene(tmp_path), camera=CameraChoice(fov=30))
    assert caught.value.parameter == "camera" and "applies to mesh files only" in str(caught.value)


# ------------------------------------------------------------------ no shapes


def test_scene_without_shapes_is_one_line_naming_the_file(gt, tmp_path, capsys):
    from ssrtruth.cli import main

    path = xml(tmp_path, "")
    with pytest.raises(InputError, match="contains no shapes"):
        gt.load_scene(path)
    for argv in (["scenes", str(path)], ["render", str(path), "-q", "-o", str(tmp_path / "out")]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2 and err == f"ssrtruth: error: scene {path}: contains no shapes\n", argv
    assert not (tmp_path / "out").exists()


EMPTY_PLY = ("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
             "element face 0\nproperty list uchar int vertex_indices\nend_header\n")


@pytest.mark.parametrize("name, text, problem", [
    ("bare.xml", '<scene version="3.0.0"/>\n', "contains no shapes"),
    ("points.obj", "v 0 0 0\nv 1 0 0\n", "contains no faces"),
    ("empty.ply", EMPTY_PLY, "contains no triangles"),
    ("empty.gltf", '{"asset": {"version": "2.0"}}\n', "contains no triangles"),
])
def test_files_without_shapes_are_one_line(gt, tmp_path, capsys, name, text, problem):
    from ssrtruth.cli import main

    (tmp_path / name).write_text(text)
    code = main(["scenes", str(tmp_path / name)])
    assert (code, capsys.readouterr().err) == (2, f"ssrtruth: error: scene {tmp_path / name}: {problem}\n")


# ------------------------------------------------------------------ third-party assets


@pytest.mark.assets
@pytest.mark.slow
def test_conference_room_xml_floor_split_out_of_the_one_mesh(gt, tmp_path, capsys):
    from ssrtruth.cli import main

    conference = ASSETS / "conference" / "conference.ply"
    if not conference.is_file():
        pytest.skip(f"third-party assets not found at {ASSETS}")
    path = xml(tmp_path, f"""
      <shape type="ply"><string name="filename" value="{conference}"/><bsdf type="diffuse"/></shape>""",
               name="conference.xml", eye="-600,400,300", target="0,100,300")
    scene = gt.load_scene(path, mirror_floor=True)
    assert scene.shape_names == ("conference", "floor") and scene.mirror == ("floor",)
    rows = {row.name: row for row in gt.scene_shapes(scene)}
    # The room's floor: 2 big triangles of the one mesh and 160 tiny faces of furniture feet on it, the
    # same faces as the mesh loader splits out of the PLY file (one implementation: meshes.find_floor).
    assert rows["floor"].triangles == 162
    with pytest.warns(UserWarning, match="degenerate"):
        from_file = gt.load_scene(conference, mirror_floor=True)
    floor = from_file.mitsuba.shapes()[from_file.shape_names.index("floor")]
    assert int(floor.face_count()) == 162
    assert rows["floor"].area == pytest.approx(float(floor.surface_area()[0]), rel=1e-5)
    assert rows["conference"].triangles + rows["floor"].triangles == 331_179  # Mitsuba keeps degenerate faces
    assert main(["scenes", str(path), "--mirror-floor"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"conference ({path}): 2 shapes, 331,179 triangles")
    assert out[3].split()[:3] == ["floor", "(SmoothDiffuse)", "162"]
