"""``ssrtruth export``: a small render in every convention, read back to ours; the glTF scene."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest

from ssrtruth import conventions, exr
from ssrtruth.atomic import read_manifest
from ssrtruth.conventions import CONVENTIONS
from ssrtruth.exceptions import InputError
from ssrtruth.export import export_directory, export_files, read_export

from tolerances import EXPORT

# One worker renders the module's small render once (`make test` runs --dist loadgroup).
pytestmark = [pytest.mark.mitsuba, pytest.mark.slow, pytest.mark.xdist_group("test_export.render")]

# Round-trip bounds: tests/tolerances.py EXPORT (how each was measured is there).
EPS32 = EXPORT.eps32
POSITION, NORMAL, LINEAR, WINDOW = EXPORT.position, EXPORT.normal, EXPORT.linear, EXPORT.window


@pytest.fixture(scope="module")
def render(tmp_path_factory):
    from ssrtruth.jobs import render_directory

    directory = tmp_path_factory.mktemp("render")
    render_directory(directory, "table-room", size=(64, 36), cubemap_size=8, samples=4)
    gbuffer, meta = exr.load_gbuffer(directory / "gbuffer.exr")
    return directory, gbuffer, meta


def _check_round_trip(fields, gbuffer, convention, depth_kind):
    camera = gbuffer.camera
    eye = float(np.linalg.norm(camera.eye))
    scale = np.linalg.norm(gbuffer.position, axis=-1) + eye
    error = np.abs(fields["position"] - gbuffer.position).max(axis=-1)
    assert np.all(error <= POSITION * EPS32 * scale), f"position off by {np.max(error / (EPS32 * scale)):.2f} eps"
    np.testing.assert_allclose(fields["normal"], gbuffer.normal, rtol=0, atol=NORMAL * EPS32)
    linear = gbuffer.linear_depth.astype(np.float64)
    n, f = camera.near, camera.far
    spread = linear ** 2 * (f - n) / (n * f) if depth_kind == "device" and not convention.reverse_z else 0.0
    assert np.all(np.abs(fields["linear_depth"] - linear) <= LINEAR * EPS32 * (linear + spread))
    np.testing.assert_allclose(fields["depth"], gbuffer.depth, rtol=0, atol=WINDOW * EPS32)
    for name in ("color", "albedo", "r0", "roughness", "reflective", "valid", "shape_id"):
        np.testing.assert_array_equal(fields[name], getattr(gbuffer, name), err_msg=name)
    assert fields["camera"] == camera


@pytest.mark.parametrize("name", CONVENTIONS)
def test_every_convention_reads_back_as_ours(name, render, tmp_path):
    directory, gbuffer, _ = render
    convention = CONVENTIONS[name]
    written = export_directory(directory, tmp_path, convention=name)
    assert [p.name for p in written] == list(export_files(name))
    assert set(read_manifest(tmp_path)["files"]) == set(export_files(name))
    fields, description = read_export(tmp_path / f"gbuffer-{name}.exr")
    assert (description["depth"]["kind"], description["normals"]["space"]) == (convention.depth, convention.normals)
    _check_round_trip(fields, gbuffer, convention, convention.depth)

    camera = gbuffer.camera
    stored = json.loads((tmp_path / "camera.json").read_text())
    assert stored == description
    assert stored["size"] == [64, 36] and stored["convention"] == name
    assert stored["near"] == pytest.approx(convention.unit_scale * camera.near)
    assert stored["far"] == pytest.approx(convention.unit_scale * camera.far)
    np.testing.assert_allclose(stored["matrices"]["view"], conventions.view_matrix(camera, name), rtol=1e-15)
    np.testing.assert_allclose(stored["matrices"]["projection"], conventions.projection_matrix(camera, name),
                               rtol=1e-15)
    # The tools' own layer names: Blender's ViewLayer.<Pass>.<Channel>, ours elsewhere.
    channels, _ = exr.read_exr(tmp_path / f"gbuffer-{name}.exr")
    expected_depth = "ViewLayer.Depth.Z" if name == "blender" else "depth.Z"
    assert expected_depth in channels
    assert ("ViewLayer.Normal.X" in channels) == (name == "blender")


@pytest.mark.parametrize("name,depth_kind,space", [("d3d", "linear", "world"), ("unreal", "device", "view"),
                                                    ("blender", "radial", "view"), ("vulkan", "radial", "world")])
def test_chosen_depth_and_space_read_back(name, depth_kind, space, render, tmp_path):
    directory, gbuffer, _ = render
    export_directory(directory, tmp_path, convention=name, depth=depth_kind, normals=space)
    fields, description = read_export(tmp_path / f"gbuffer-{name}.exr")
    assert (description["depth"]["kind"], description["normals"]["space"]) == (depth_kind, space)
    _check_round_trip(fields, gbuffer, CONVENTIONS[name], depth_kind)
    if name == "blender" and depth_kind == "radial":  # the distance to the eye, metres
        channels, _ = exr.read_exr(tmp_path / "gbuffer-blender.exr")
        radial = np.linalg.norm(gbuffer.position.astype(np.float64), axis=-1)
        np.testing.assert_allclose(channels["ViewLayer.Depth.Z"], radial, rtol=2 * EPS32)


def test_an_export_in_another_convention_replaces_the_first(render, tmp_path):
    directory, _, _ = render
    export_directory(directory, tmp_path, convention="unity")
    export_directory(directory, tmp_path, convention="d3d")
    assert not (tmp_path / "gbuffer-unity.exr").exists()  # camera.json now describes d3d
    assert set(read_manifest(tmp_path)["files"]) == set(export_files("d3d"))


def _glb_json(path):
    return _glb_json_bytes(path.read_bytes())


def test_the_glb_holds_the_scene_and_the_camera(render, tmp_path):
    import trimesh

    from ssrtruth.gt import load_scene, scene_shapes

    directory, gbuffer, meta = render
    export_directory(directory, tmp_path, convention="unreal")
    loaded = trimesh.load(tmp_path / "scene.glb", force="scene")
    shapes = scene_shapes(load_scene("table-room"))
    # table-room's shapes are all meshes (rectangles, cubes, PLY walls): Mitsuba's own face counts.
    assert all(row.triangles is not None for row in shapes)
    assert sum(len(mesh.faces) for mesh in loaded.geometry.values()) == sum(row.triangles for row in shapes)
    # Every triangle where the rasterizer draws it (the writer welds the corners into indexed vertices).
    from ssrtruth.gt.drawables import raster_scene

    unwelded = trimesh.load(tmp_path / "scene.glb", force="scene", process=False)
    for item in raster_scene(load_scene("table-room")).items:
        mesh = unwelded.geometry[item.name]
        np.testing.assert_array_equal(mesh.vertices[mesh.faces].reshape(-1, 3).astype(np.float32),
                                      item.corners[:, :3], err_msg=item.name)
    materials = {mesh.visual.material.name: mesh.visual.material for mesh in loaded.geometry.values()}
    assert set(materials) == set(gbuffer.shape_names)  # one material per shape, named after it
    tree = _glb_json(tmp_path / "scene.glb")
    by_name = {m["name"]: m for m in tree["materials"]}
    # The floor: polished planks (plastic, ior 1.5), a texture, roughness 0 (a delta lobe).
    floor = by_name["floor"]
    assert "baseColorTexture" in floor["pbrMetallicRoughness"] and floor["pbrMetallicRoughness"]["metallicFactor"] == 0
    assert floor["extensions"]["KHR_materials_ior"]["ior"] == pytest.approx(1.5, rel=1e-6)
    assert materials["floor"].baseColorTexture is not None
    # A diffuse wall: Mitsuba's reflectance as the base colour, unquantized (table-room.xml: 0.78, 0.75, 0.68).
    np.testing.assert_allclose(by_name["wall-back"]["pbrMetallicRoughness"]["baseColorFactor"],
                               [0.78, 0.75, 0.68, 1.0], rtol=1e-6)
    # The camera: the render's, down to its pose (glTF's column-major matrix; trimesh reads it back).
    camera = gbuffer.camera
    (entry,) = tree["cameras"]
    assert entry["perspective"]["yfov"] == pytest.approx(math.radians(camera.fov_y))
    assert entry["perspective"]["aspectRatio"] == pytest.approx(64 / 36)
    assert entry["perspective"]["znear"] == pytest.approx(camera.near)
    assert entry["perspective"]["zfar"] == pytest.approx(camera.far)
    (node,) = [node for node in tree["nodes"] if "camera" in node]
    np.testing.assert_array_equal(np.reshape(node["matrix"], (4, 4)).T, camera.camera_to_world)
    # trimesh rebuilds the pose through its scene graph: measured 3.6e-9 off on this view; 1e-7 bounds it.
    np.testing.assert_allclose(loaded.camera_transform, camera.camera_to_world, atol=1e-7)
    # Lights: table-room's two point lights and the sun.
    lights = tree["extensions"]["KHR_lights_punctual"]["lights"]
    assert sorted((light["name"], light["type"]) for light in lights) == [
        ("ceiling-lamp", "point"), ("fill-light", "point"), ("sun", "directional")]
    assert "KHR_lights_punctual" in tree["extensionsUsed"]


def test_bad_input_is_one_line_and_writes_nothing(render, tmp_path):
    directory, _, _ = render
    output = tmp_path / "out"
    with pytest.raises(InputError) as info:
        export_directory(directory, output, convention="metal")
    assert str(info.value) == ("convention 'metal': unknown convention (choose opengl, d3d, vulkan, reverse-z, "
                               "unreal, unity, blender)")
    with pytest.raises(InputError, match=r"^depth 'z': unknown depth kind"):
        export_directory(directory, output, convention="d3d", depth="z")
    with pytest.raises(InputError, match=r"^normals 'camera': unknown space"):
        export_directory(directory, output, convention="d3d", normals="camera")
    with pytest.raises(InputError, match=r"not a directory \(expected the output of `ssrtruth render`\)"):
        export_directory(tmp_path / "nowhere", output, convention="d3d")
    assert not output.exists()
    with pytest.raises(InputError, match="not an ssrtruth export"):
        read_export(directory / "gbuffer.exr")


SPOT_SCENE = """<scene version="3.0.0">
  <sensor type="perspective" id="front">
    <float name="fov" value="45"/><string name="fov_axis" value="y"/>
    <transform name="to_world"><lookat origin="0,2,6" target="0,0.5,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="18"/></film>
  </sensor>
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="10"/></transform>
    <bsdf type="conductor"><string name="material" value="none"/></bsdf></shape>
  <shape type="sphere" id="ball"><point name="center" x="0" y="1" z="0"/><float name="radius" value="0.8"/>
    <bsdf type="roughplastic"><float name="alpha" value="0.25"/></bsdf></shape>
  <shape type="rectangle" id="panel"><transform name="to_world"><translate y="3"/></transform>
    <emitter type="area"><rgb name="radiance" value="6,3,1.5"/></emitter></shape>
  <emitter type="spot" id="lamp">
    <transform name="to_world"><lookat origin="2,4,3" target="0,0,0" up="0,1,0"/></transform>
    <float name="cutoff_angle" value="30"/><float name="beam_width" value="20"/>
    <rgb name="intensity" value="20"/></emitter>
  <emitter type="constant" id="sky"><rgb name="radiance" value="0.3,0.5,0.9"/></emitter>
</scene>
"""


def test_the_glb_holds_metals_spheres_spot_and_area_lights(tmp_path):
    import trimesh

    from ssrtruth.gt import camera_for, load_scene
    from ssrtruth.gt.gltf import scene_glb
    from ssrtruth.gt.drawables import raster_scene

    path = tmp_path / "spot.xml"
    path.write_text(SPOT_SCENE)
    scene = load_scene(path)
    glb = scene_glb(scene, camera_for(scene, "front"), view="front")
    assert len(glb.warnings) == 2
    assert any("environment 'sky' is not exported" in line for line in glb.warnings)
    assert any("area light" in line and "emission only" in line for line in glb.warnings)
    loaded = trimesh.load(trimesh.util.wrap_as_stream(glb.data), file_type="glb", force="scene")
    # The sphere as the rasterizer tessellates it (its pole triangles dropped), the rectangles' two each.
    assert sum(len(mesh.faces) for mesh in loaded.geometry.values()) == raster_scene(scene).triangles == glb.triangles
    tree = _glb_json_bytes(glb.data)
    by_name = {m["name"]: m for m in tree["materials"]}
    # A perfect conductor: a metal whose base colour is its R0 (1).
    floor = by_name["floor"]["pbrMetallicRoughness"]
    assert floor["metallicFactor"] == 1.0 and floor["roughnessFactor"] == 0.0
    np.testing.assert_allclose(floor["baseColorFactor"], [1.0, 1.0, 1.0, 1.0], rtol=1e-6)
    # roughplastic alpha 0.25: glTF roughness sqrt(0.25) = 0.5 (glTF's alpha is roughness squared).
    assert by_name["ball"]["pbrMetallicRoughness"]["roughnessFactor"] == pytest.approx(0.5)
    # The area light's radiance as emission: strength 6, factor (1, 0.5, 0.25).
    panel = by_name["panel"]
    np.testing.assert_allclose(panel["emissiveFactor"], [1.0, 0.5, 0.25], rtol=1e-6)
    assert panel["extensions"]["KHR_materials_emissive_strength"]["emissiveStrength"] == pytest.approx(6.0)
    (light,) = tree["extensions"]["KHR_lights_punctual"]["lights"]
    assert light["type"] == "spot" and light["intensity"] == pytest.approx(20.0)
    assert light["spot"]["outerConeAngle"] == pytest.approx(math.radians(30))
    assert light["spot"]["innerConeAngle"] == pytest.approx(math.radians(20))
    (node,) = [n for n in tree["nodes"] if "extensions" in n]
    matrix = np.reshape(node["matrix"], (4, 4)).T
    np.testing.assert_allclose(matrix[:3, 3], [2.0, 4.0, 3.0], atol=1e-6)
    # A glTF spot shines down its local -Z: towards the XML's target.
    towards = -matrix[:3, 2]
    np.testing.assert_allclose(towards, -np.array([2.0, 4.0, 3.0]) / np.linalg.norm([2.0, 4.0, 3.0]), atol=1e-6)
    assert set(tree["extensionsUsed"]) == {"KHR_lights_punctual", "KHR_materials_ior",
                                           "KHR_materials_emissive_strength"}


def _glb_json_bytes(data):
    """The JSON chunk of a glTF binary, after checking its header (magic, version 2, total length)."""
    assert data[:4] == b"glTF" and struct.unpack("<I", data[4:8])[0] == 2
    assert struct.unpack("<I", data[8:12])[0] == len(data)
    length, kind = struct.unpack("<II", data[12:20])
    assert kind == 0x4E4F534A  # "JSON"
    return json.loads(data[20:20 + length])
