"""Users' Mitsuba XML scenes: bitmap textures, twosided, roughconductor,
roughplastic, dielectric, two sensors (two views) and $param defaults load
through ssrtruth.gt.load_scene and render."""

from __future__ import annotations

import numpy as np
import pytest
from material_scene import BALL_ALPHA, FLOOR_ALPHA, write_material_scene

SIZE = (64, 48)


@pytest.fixture(scope="module")
def material_scene(gt, tmp_path_factory):
    return gt.load_scene(write_material_scene(tmp_path_factory.mktemp("xml")))


def test_both_sensors_are_views(material_scene):
    assert list(material_scene.views) == ["front", "side"]
    assert material_scene.default_view == "front"
    assert set(material_scene.shape_names) == {"floor", "ball", "glass", "block"}


def test_materials_classified_from_the_bsdfs(gt, material_scene):
    materials = dict(zip(material_scene.shape_names, gt.shape_materials(material_scene.mitsuba.shapes(),
                                                                         material_scene.shape_names)))
    assert materials["floor"].reflective and materials["floor"].roughness == pytest.approx(FLOOR_ALPHA)
    assert materials["ball"].reflective and materials["ball"].roughness == pytest.approx(BALL_ALPHA)
    assert materials["glass"].reflective and materials["glass"].roughness == 0.0  # delta reflection
    eta = 1.5 / 1.000277  # Mitsuba's default ext_ior is air's, not 1
    assert materials["glass"].r0 == pytest.approx([((eta - 1) / (eta + 1)) ** 2] * 3, rel=1e-5)
    assert not materials["block"].reflective


@pytest.mark.parametrize("view", ["front", "side"])
def test_each_view_renders_with_the_bsdf_roughness_in_the_gbuffer(gt, material_scene, view):
    gbuffer, truth, cubemap = gt.render(material_scene, view=view, size=SIZE, cubemap_size=16)
    assert gbuffer.color.shape == (SIZE[1], SIZE[0], 3) and cubemap.faces.shape[1] == 16
    names = material_scene.shape_names
    seen = {name: gbuffer.shape_id == names.index(name) for name in names}
    for name, alpha in (("floor", FLOOR_ALPHA), ("ball", BALL_ALPHA), ("glass", 0.0)):
        assert seen[name].any(), f"{name} not in view {view}"
        assert np.all(gbuffer.reflective[seen[name]])
        # Exactly the BSDF's alpha (float32 of the XML's decimal).
        np.testing.assert_array_equal(gbuffer.roughness[seen[name]], np.float32(alpha))
    assert not gbuffer.reflective[seen["block"]].any() and np.all(gbuffer.roughness[seen["block"]] == 0)
    # The bitmap texture on the twosided roughplastic ball: its albedo takes
    # both stripe colours (sRGB 230,200,40 and 20,40,200, linear 0.79,0.58,0.02
    # and 0.007,0.02,0.58).
    albedo = gbuffer.albedo[seen["ball"]]
    assert albedo[:, 0].max() > 0.5 and albedo[:, 2].max() > 0.4
    assert np.all(np.isfinite(truth.reflection[gbuffer.reflective]))
    assert truth.hit[gbuffer.reflective].any()


def test_views_differ(gt, material_scene):
    front = gt.camera_for(material_scene, "front", SIZE)
    side = gt.camera_for(material_scene, "side", SIZE)
    np.testing.assert_allclose(front.eye, [0, 2.5, 6], atol=1e-5)
    np.testing.assert_allclose(side.eye, [5, 2, 2], atol=1e-5)
    assert side.fov_y == pytest.approx(50.0, rel=1e-5)
