"""The bundled scenes load, and show what they were designed to show."""

from __future__ import annotations

import numpy as np
import pytest

from ssrtruth.exceptions import InputError
from tolerances import SCENES

SMALL = (160, 90)


def bundled(gt):
    return gt.bundled_scenes()


def test_catalogue_lists_six_scenes_with_a_default(gt):
    scenes = gt.bundled_scenes()
    assert set(scenes) == {"mirror-sphere", "cornell-mirror", "atrium", "table-room", "nave", "glossy-strips"}
    assert gt.default_scene_name() in scenes


@pytest.mark.parametrize("name", ["mirror-sphere", "cornell-mirror", "atrium", "table-room", "nave",
                                  "glossy-strips"])
def test_every_view_has_mirror_pixels_hits_and_escapes(render_cache, name):
    scene = render_cache.scene(name)
    assert len(scene.views) >= 2
    assert scene.default_view in scene.views
    assert len(set(scene.shape_names)) == len(scene.shape_names), "shape ids must be unique"
    for view in scene.views:
        gbuffer, truth = render_cache.views(name, view, size=SMALL)
        reflective = gbuffer.reflective
        # The catalogue promises a reflective surface on >= 15 % of every view.
        assert reflective.mean() >= 0.15, (view, reflective.mean())
        assert truth.hit[reflective].mean() > 0.05, view
        assert (~truth.hit[reflective]).sum() > 0, f"{view}: no mirror ray escapes to the sky"
        assert np.all(np.isfinite(gbuffer.color)) and np.all(np.isfinite(truth.reflection))
        assert gbuffer.color[gbuffer.valid].max() > 0.05, f"{view}: scene is not lit"


def offscreen_share(camera, truth, reflective):
    p = camera.view_to_pixel(truth.hit_position[truth.hit])
    z = truth.hit_position[truth.hit][:, 2]
    outside = (z >= 0) | (p[:, 0] < 0) | (p[:, 0] > camera.width) | (p[:, 1] < 0) | (p[:, 1] > camera.height)
    return outside.sum() / max(reflective.sum(), 1)


def test_atrium_floor_reflects_what_is_above_the_frame(render_cache):
    gbuffer, truth = render_cache.views("atrium", "nave", size=SMALL)
    assert offscreen_share(gbuffer.camera, truth, gbuffer.reflective) > 0.02


def test_table_underside_is_seen_only_in_the_floor(render_cache):
    scene = render_cache.scene("table-room")
    gbuffer, truth = render_cache.views("table-room", "table", size=(320, 180))
    table = scene.shape_names.index("table-top")
    on_table = truth.hit & (truth.hit_shape == table)
    normal_world = gbuffer.camera.view_to_world_directions(truth.hit_normal[on_table])
    underside = normal_world[:, 1] < -0.9
    assert underside.sum() > 20, "the floor should reflect the table's underside"
    # The camera never sees it: every G-buffer pixel of the table top faces up or sideways.
    seen = gbuffer.camera.view_to_world_directions(gbuffer.normal[gbuffer.shape_id == table])
    assert np.all(seen[:, 1] > -0.5)


def test_mirror_override_by_glob(gt, render_cache):
    scene = render_cache.scene("cornell-mirror")
    plain, _ = render_cache.views("cornell-mirror", size=SMALL)
    walls = [n for n in scene.shape_names if "wall" in n]
    assert walls
    mirrored, truth = gt.render_views(scene, size=SMALL, mirror=["*wall*"])
    ids = [scene.shape_names.index(n) for n in walls]
    on_walls = np.isin(mirrored.shape_id, ids)
    assert mirrored.reflective[on_walls].all()
    np.testing.assert_array_equal(mirrored.r0[on_walls], 1.0)
    assert mirrored.reflective.sum() > plain.reflective.sum()
    with pytest.raises(InputError, match="matches no shape"):
        gt.render_views(scene, size=SMALL, mirror=["no-such-*"])


def test_cubemap_defaults_sit_above_the_reflective_floor(gt):
    scene = gt.load_scene("table-room")
    cubemap = gt.render_cubemap(scene, resolution=16)
    assert cubemap.faces.shape == (6, 16, 16, 3)
    floor = scene.mitsuba.shapes()[scene.shape_names.index("floor")]
    floor_top = float(floor.bbox().max[1])
    assert floor_top < cubemap.probe[1] < cubemap.proxy_max[1]
    assert np.all(cubemap.proxy_min <= cubemap.probe) and np.all(cubemap.probe <= cubemap.proxy_max)
    assert cubemap.faces.max() > 0


@pytest.mark.parametrize("name", ["mirror-sphere", "cornell-mirror", "atrium", "table-room", "nave"])
def test_default_view_shows_every_failure_category(render_cache, name):
    from ssrtruth.categories import Category, truth_categories

    scene, gbuffer, truth, _ = render_cache(name)
    categories = truth_categories(gbuffer, truth)
    reflective = gbuffer.reflective.sum()
    shares = {c.name: np.sum(categories == c) / reflective for c in Category if c != Category.NOT_REFLECTIVE}
    assert min(shares.values()) >= SCENES.min_category_share, shares
