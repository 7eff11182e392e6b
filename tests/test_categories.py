"""Ground-truth categories on hand-made buffers whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from ssrtruth.buffers import GBuffer, Truth
from ssrtruth.camera import Camera
from ssrtruth.categories import Category, CategoryTolerance, truth_categories


def make_buffers(camera, depth_value=5.0):
    h, w = camera.height, camera.width
    position = camera.view_ray_directions() * (depth_value / -camera.view_ray_directions()[..., 2:3])
    zeros3 = np.zeros((h, w, 3), np.float32)
    gbuffer = GBuffer(camera=camera, color=zeros3, position=position.astype(np.float32), normal=zeros3,
                      depth=camera.window_depth(position[..., 2]).astype(np.float32),
                      linear_depth=np.full((h, w), depth_value, np.float32), albedo=zeros3,
                      reflective=np.ones((h, w), bool), roughness=np.zeros((h, w), np.float32), r0=zeros3,
                      shape_id=np.zeros((h, w), np.int32), valid=np.ones((h, w), bool))
    truth = Truth(reflection=zeros3.copy(), hit=np.zeros((h, w), bool), hit_position=zeros3.copy(),
                  hit_normal=zeros3.copy(), hit_geometric_normal=zeros3.copy(),
                  hit_distance=np.full((h, w), np.inf, np.float32),
                  hit_shape=np.full((h, w), -1, np.int32), fresnel=zeros3.copy(), composite=zeros3.copy())
    return gbuffer, truth


def test_each_category_on_known_geometry():
    camera = Camera(8, 4, 60.0, 0.1, 100.0, np.eye(4))
    gbuffer, truth = make_buffers(camera, depth_value=5.0)
    target = gbuffer.position[2, 4].astype(np.float64)  # what pixel (2, 4) shows, 5 m away
    towards_camera = -target / np.linalg.norm(target)

    def put(pixel, position, normal):
        truth.hit[pixel] = True
        truth.hit_position[pixel] = position
        truth.hit_normal[pixel] = normal
        truth.hit_geometric_normal[pixel] = normal

    put((0, 1), [0.0, 0.0, 3.0], [0.0, 0.0, 1.0])                     # behind the camera
    put((0, 2), [50.0, 0.0, -5.0], [0.0, 0.0, 1.0])                   # far outside the frustum
    put((0, 3), target, -towards_camera)                               # faces away
    put((0, 4), target * 1.5, towards_camera)                          # behind what pixel (2, 4) shows
    put((0, 5), target, towards_camera)                                # exactly what it shows
    put((0, 6), target * 1.01, towards_camera)                         # within the 2 % depth tolerance
    gbuffer.reflective[3, 7] = False
    categories = truth_categories(gbuffer, truth)
    assert categories[0, 0] == Category.ESCAPED
    assert categories[0, 1] == Category.OFFSCREEN
    assert categories[0, 2] == Category.OFFSCREEN
    assert categories[0, 3] == Category.BACKFACE
    assert categories[0, 4] == Category.OCCLUDED
    assert categories[0, 5] == Category.VISIBLE
    assert categories[0, 6] == Category.VISIBLE
    assert categories[3, 7] == Category.NOT_REFLECTIVE
    strict = truth_categories(gbuffer, truth, tolerance=CategoryTolerance(depth_relative=0.0))
    assert strict[0, 6] == Category.OCCLUDED


def test_bad_tolerance():
    with pytest.raises(ValueError, match="depth_relative"):
        CategoryTolerance(depth_relative=-0.1)


def test_pixel_rounding_on_a_sloped_surface_is_not_occlusion():
    # A floor 1 m below the eye seen at a grazing angle: its depth changes by
    # several per cent across one pixel. A hit 0.45 px from its pixel's centre
    # is what that pixel shows (the centre ray meets the same plane), though
    # the stored depth is more than 2 % nearer than the hit's own depth (the hit
    # lies 0.45 px above the centre, towards the horizon).
    camera = Camera(64, 36, 40.0, 0.1, 1000.0, np.eye(4))
    gbuffer, truth = make_buffers(camera)
    directions = camera.view_ray_directions()
    floor_y = -1.0
    with np.errstate(divide="ignore"):
        t = np.where(directions[..., 1] < 0, floor_y / directions[..., 1], np.inf)
    on_floor = np.isfinite(t)
    gbuffer.linear_depth[:] = np.where(on_floor, -t * directions[..., 2], camera.far).astype(np.float32)
    gbuffer.valid[:] = on_floor
    row, col = 19, 32  # just below the horizon: a steep depth gradient
    ray = camera.view_ray_directions(np.array(col + 0.5), np.array(row + 0.5 - 0.45))
    hit = ray * (floor_y / ray[1])
    truth.hit[row, col] = True
    truth.hit_position[row, col] = hit
    truth.hit_geometric_normal[row, col] = truth.hit_normal[row, col] = (0.0, 1.0, 0.0)
    stored = float(gbuffer.linear_depth[row, col])
    assert stored < 0.98 * -hit[2], "the construction must put the hit > 2 % behind the stored depth"
    assert truth_categories(gbuffer, truth)[row, col] == Category.VISIBLE


def test_facing_comes_from_the_geometric_normal():
    # Smooth shading bends the shading normal away from the camera near a
    # silhouette while the triangle itself faces the camera: not a back face.
    camera = Camera(8, 4, 60.0, 0.1, 100.0, np.eye(4))
    gbuffer, truth = make_buffers(camera, depth_value=5.0)
    target = gbuffer.position[2, 4].astype(np.float64)
    towards_camera = -target / np.linalg.norm(target)
    bent = np.cross(towards_camera, [0.0, 1.0, 0.0])
    bent = 0.2 * -towards_camera + bent / np.linalg.norm(bent)
    truth.hit[0, 1] = truth.hit[0, 2] = True
    truth.hit_position[0, 1] = truth.hit_position[0, 2] = target
    truth.hit_normal[0, 1] = truth.hit_normal[0, 2] = bent / np.linalg.norm(bent)
    truth.hit_geometric_normal[0, 1] = towards_camera
    truth.hit_geometric_normal[0, 2] = -towards_camera
    categories = truth_categories(gbuffer, truth)
    assert categories[0, 1] == Category.VISIBLE
    assert categories[0, 2] == Category.BACKFACE
