"""Textures and file normals of users' mesh files: OBJ ``vt`` + MTL ``map_Kd``,
glTF base-colour textures and factors, PLY and glTF vertex normals. Files are
written into tmp_path by tests/mesh_builders.py."""

from __future__ import annotations

import numpy as np
import pytest
from mesh_builders import (
    QUAD,
    ply_text,
    png_bytes,
    quadrant_texture,
    write_gltf,
    write_textured_obj,
)
from tolerances import MESHES

SIZE = (32, 32)
#: Pixels (row, col) at the centres of the quad's four quadrants seen from
#: (0, 0, 3) with a 60 degree fov at 32x32: world (+-0.5, +-0.5, 0) projects to
#: pixel 16 +- 16 * 0.5 / (3 tan 30 deg) = 16 +- 4.6.
QUADRANTS = {"top-left": (11, 11), "top-right": (11, 20), "bottom-left": (20, 11), "bottom-right": (20, 20)}
TEXEL = {"top-left": (1, 0, 0), "top-right": (0, 1, 0), "bottom-left": (0, 0, 1), "bottom-right": (1, 1, 1)}


@pytest.fixture
def front_camera():
    from ssrtruth.gt.meshes import CameraChoice

    return CameraChoice(look_from=(0, 0, 3), look_at=(0, 0, 0), fov=60)


def render_albedo(gt, path, camera):
    scene = gt.load_scene(path, camera=camera)
    gbuffer, _ = gt.render_views(scene, size=SIZE, mirror=["*"])
    return scene, gbuffer


def test_obj_map_kd_matches_mitsubas_own_obj_loader(gt, tmp_path, front_camera):
    obj = write_textured_obj(tmp_path, texture=quadrant_texture())
    _, gbuffer = render_albedo(gt, obj, front_camera)
    on_quad = gbuffer.valid
    assert on_quad.mean() > 0.3
    albedo = gbuffer.albedo[on_quad]
    assert albedo.std(axis=0).min() > 0.2, "a textured surface's albedo must vary"
    for quadrant, (row, col) in QUADRANTS.items():
        np.testing.assert_allclose(gbuffer.albedo[row, col], TEXEL[quadrant], atol=1e-3, err_msg=quadrant)
    # The same file through Mitsuba's own OBJ loader (it reads positive indices
    # and UVs, not MTL): the texture must land on the same pixels.
    xml = tmp_path / "native.xml"
    xml.write_text(f"""<scene version="3.0.0">
  <sensor type="perspective" id="front"><float name="fov" value="60"/><string name="fov_axis" value="y"/>
    <transform name="to_world"><lookat origin="0,0,3" target="0,0,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{SIZE[0]}"/><integer name="height" value="{SIZE[1]}"/></film>
  </sensor>
  <shape type="obj" id="card"><string name="filename" value="{obj}"/>
    <bsdf type="diffuse"><texture type="bitmap" name="reflectance">
      <string name="filename" value="{tmp_path / 'quadrants.png'}"/></texture></bsdf></shape>
</scene>""")
    native = gt.load_scene(xml)
    reference, _ = gt.render_views(native, size=SIZE, mirror=["*"])
    np.testing.assert_array_equal(reference.valid, gbuffer.valid)
    # float32 rounding of the two paths (MESHES.native_obj_albedo_abs: how it was measured).
    np.testing.assert_allclose(gbuffer.albedo, reference.albedo, atol=MESHES.native_obj_albedo_abs)


def test_missing_texture_warns_with_the_file_and_uses_kd(gt, tmp_path, front_camera):
    obj = write_textured_obj(tmp_path, texture=None, texture_name="lost.png", kd=(0.5, 0.25, 0.1))
    with pytest.warns(UserWarning, match=r"texture lost\.png \(material 'card'\) not found; using its Kd "
                                         r"\[0\.5, 0\.25, 0\.1\]"):
        _, gbuffer = render_albedo(gt, obj, front_camera)
    np.testing.assert_allclose(gbuffer.albedo[gbuffer.valid], np.broadcast_to([0.5, 0.25, 0.1], (
        int(gbuffer.valid.sum()), 3)), atol=1e-6)


def test_unreadable_texture_warns_and_uses_kd(gt, tmp_path, front_camera):
    obj = write_textured_obj(tmp_path, texture=None, texture_name="broken.png")
    (tmp_path / "broken.png").write_bytes(b"not an image at all")
    with pytest.warns(UserWarning, match=r"texture broken\.png .* cannot be read"):
        _, gbuffer = render_albedo(gt, obj, front_camera)
    np.testing.assert_allclose(gbuffer.albedo[gbuffer.valid].mean(axis=0), [0.5, 0.5, 0.5], atol=1e-6)


def test_gltf_base_colour_texture_times_factor_in_gltf_orientation(gt, tmp_path, front_camera):
    factor = (1.0, 0.5, 0.25, 1.0)
    path = write_gltf(tmp_path / "card.gltf", texture=quadrant_texture(), factor=factor)
    scene, gbuffer = render_albedo(gt, path, front_camera)
    assert scene.shape_names == ("card",)  # the glTF node's name
    assert gbuffer.albedo[gbuffer.valid].std(axis=0).max() > 0.2
    for quadrant, (row, col) in QUADRANTS.items():
        # glTF's UV (0, 0) is the image's top-left texel; the factor scales the
        # linear colour. trimesh keeps baseColorFactor as 8 bits (0.5 comes
        # back as 128/255, 0.0020 off): half a step of 1/255 more than that.
        expected = np.multiply(TEXEL[quadrant], factor[:3])
        np.testing.assert_allclose(gbuffer.albedo[row, col], expected, atol=2.5e-3, err_msg=quadrant)


def test_glb_built_with_trimesh_keeps_its_texture(gt, tmp_path, front_camera):
    import trimesh
    from mesh_builders import QUAD_UV_OBJ
    from PIL import Image

    material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(quadrant_texture()),
                                                   metallicFactor=0.0, roughnessFactor=1.0)
    mesh = trimesh.Trimesh(QUAD, [[0, 1, 2], [0, 2, 3]], process=False,
                           visual=trimesh.visual.TextureVisuals(uv=QUAD_UV_OBJ, material=material))
    mesh.export(tmp_path / "card.glb")
    _, gbuffer = render_albedo(gt, tmp_path / "card.glb", front_camera)
    for quadrant, (row, col) in QUADRANTS.items():
        np.testing.assert_allclose(gbuffer.albedo[row, col], TEXEL[quadrant], atol=1e-3, err_msg=quadrant)


# ------------------------------------------------------------------ normals
#: A cap: the quad's vertex normals lean outwards as on a sphere of radius 2.
CAP_NORMALS = QUAD + np.array([0, 0, 2.0], np.float32)
CAP_NORMALS /= np.linalg.norm(CAP_NORMALS, axis=1, keepdims=True)


def normal_spread(gbuffer) -> float:
    """Largest per-axis range of the G-buffer's view-space normals on the surface."""
    return float(np.ptp(gbuffer.normal[gbuffer.valid], axis=0).max())


@pytest.mark.parametrize("kind", ["ply", "gltf"])
def test_file_normals_shade_smooth_and_their_absence_flat(gt, tmp_path, front_camera, kind):
    faces = [[0, 1, 2], [0, 2, 3]]
    paths = {}
    for label, normals in (("smooth", CAP_NORMALS), ("flat", None)):
        if kind == "ply":
            paths[label] = tmp_path / f"{label}.ply"
            paths[label].write_text(ply_text(QUAD, faces, normals))
        else:
            paths[label] = write_gltf(tmp_path / f"{label}.gltf", normals=normals)
    scene, smooth = render_albedo(gt, paths["smooth"], front_camera)
    assert scene.mitsuba.shapes()[0].has_vertex_normals()
    _, flat = render_albedo(gt, paths["flat"], front_camera)
    # Seen pixels span about +-0.9 of the quad: interpolated normals reach
    # x, y of about +-0.3 (0.9 / sqrt(0.9^2 + 4)); a flat quad has one normal.
    assert normal_spread(smooth) > 0.3
    assert normal_spread(flat) < 1e-5
    np.testing.assert_allclose(flat.normal[flat.valid].mean(axis=0), [0, 0, 1], atol=1e-5)
    # The normal at the centre pixel is the file's, interpolated: nearly +Z.
    centre = smooth.normal[16, 16]
    assert centre[2] > 0.99


def test_png_bytes_round_trip():
    import io

    from PIL import Image

    image = quadrant_texture(4)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(png_bytes(image)))), image)
