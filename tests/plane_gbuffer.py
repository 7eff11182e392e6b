"""The exact G-buffer of a plane seen by a camera, for the temporal tests (tests/test_path.py,
tests/test_accumulate.py): no renderer, so motion vectors and reprojection have analytic answers."""

from __future__ import annotations

import numpy as np

from ssrtruth.buffers import GBuffer
from ssrtruth.camera import Camera


def plane_gbuffer(camera: Camera, *, height: float = 0.0, normal=(0.0, 1.0, 0.0), roughness: float = 0.0) -> GBuffer:
    """The G-buffer of the plane ``normal . x = height`` (world; default y = ``height``), exactly, from the
    camera's pixel rays (float32); every plane pixel reflective with ``roughness``, colour 0.5, R0 0.04."""
    plane_normal = np.asarray(normal, dtype=np.float64)
    directions = camera.view_ray_directions()
    world_dir = camera.view_to_world_directions(directions)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (height - camera.eye @ plane_normal) / (world_dir @ plane_normal)
        view_point = directions * t[..., None]  # inf * 0 on rays parallel to the plane: NaN, not valid
    valid = np.isfinite(t) & (t > 0) & (-view_point[..., 2] < camera.far) & (-view_point[..., 2] > camera.near)
    far_point = directions * (camera.far / -directions[..., 2])[..., None]
    position = np.where(valid[..., None], view_point, far_point)
    normal = np.broadcast_to(camera.world_to_view_directions(plane_normal), position.shape)
    normal = np.where(valid[..., None], normal, 0.0)
    linear = -position[..., 2]
    h, w = valid.shape
    zeros3 = np.zeros((h, w, 3), np.float32)
    return GBuffer(camera=camera, color=zeros3 + 0.5, position=position.astype(np.float32),
                   normal=normal.astype(np.float32), depth=camera.window_depth(-linear).astype(np.float32),
                   linear_depth=linear.astype(np.float32), albedo=zeros3, reflective=valid.copy(),
                   roughness=np.where(valid, roughness, 0.0).astype(np.float32), r0=zeros3 + 0.04,
                   shape_id=np.zeros((h, w), np.int32), valid=valid)
