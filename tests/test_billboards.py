"""Billboard reflections (BBR), numpy only: the selection rule, the quad that faces the probe, the lookup
(alpha test, depth order), the BBR variants of a hand-made view and the billboards' EXR file."""

from __future__ import annotations

import numpy as np
import pytest

from ssrtruth import fallback
from ssrtruth.billboards import (Billboards, BillboardParams, default_billboards, lookup, quad_facing,
                                 select_billboards, texel_centres)
from ssrtruth.buffers import Cubemap, GBuffer, Trace
from ssrtruth.camera import Camera
from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import FALLBACK_VARIANTS, VARIANTS
from tolerances import BILLBOARDS

# A room: a mirror floor 10 x 10 m, four walls, a ceiling, a table on the floor, a cup on the table, a
# lamp just under the ceiling (far from the floor) and a stool at the far corner.
ROOM = {
    "floor": ([-5, 0, -5], [5, 0, 5], True),
    "wall-a": ([-5, 0, -5], [5, 3, -5], False),
    "wall-b": ([-5, 0, 5], [5, 3, 5], False),
    "ceiling": ([-5, 3, -5], [5, 3, 5], False),
    "table": ([-1, 0, -1], [1, 0.8, 1], False),
    "cup": ([0, 0.8, 0], [0.1, 0.9, 0.1], False),
    "stool": ([4, 0, 4], [4.5, 0.5, 4.5], False),
    "lamp": ([-0.2, 2.9, -0.2], [0.2, 2.95, 0.2], False),
}


def _room():
    names = list(ROOM)
    lo = np.array([ROOM[n][0] for n in names], float)
    hi = np.array([ROOM[n][1] for n in names], float)
    return names, lo, hi, [ROOM[n][2] for n in names]


def test_default_selection_takes_objects_near_the_mirror_largest_from_the_probe_first():
    names, lo, hi, reflective = _room()
    chosen = default_billboards(names, lo, hi, reflective, probe=[0, 1.5, 0])
    # Walls and ceiling are room-sized (diagonal >= half the floor's 14.1 m), the lamp is 2.9 m above
    # the floor (more than 0.2 x 14.1 = 2.83 m): left out. The table (2.98 m across, 1.1 m from the probe)
    # looks larger than the cup (0.17 m, 0.6 m) and the stool (0.87 m, 6.3 m).
    assert chosen == ["table", "cup", "stool"]
    assert default_billboards(names, lo, hi, reflective, probe=[0, 1.5, 0], count=1) == ["table"]
    assert default_billboards(names, lo, hi, [False] * len(names)) == []


def test_patterns_select_by_name_or_glob_in_scene_order_and_none_selects_nothing():
    names, lo, hi, reflective = _room()
    assert select_billboards(["st*", "table"], names, lo, hi, reflective) == ["table", "stool"]
    assert select_billboards("cup,lamp", names, lo, hi, reflective) == ["cup", "lamp"]
    assert select_billboards("wall-*", names, lo, hi, reflective) == ["wall-a", "wall-b"]  # asked for: taken
    assert select_billboards("none", names, lo, hi, reflective) == []
    assert select_billboards(None, names, lo, hi, reflective) == default_billboards(names, lo, hi, reflective)


@pytest.mark.parametrize("pattern, problem", [("chair*", "matches no non-reflective shape"),
                                              ("floor", "matches reflective shapes only"), (",", "give shape")])
def test_patterns_that_match_nothing_are_one_line_errors_naming_the_parameter(pattern, problem):
    names, lo, hi, reflective = _room()
    with pytest.raises(InputError) as caught:
        select_billboards(pattern, names, lo, hi, reflective)
    assert caught.value.parameter == "billboards"
    assert problem in str(caught.value) and "\n" not in str(caught.value)


@pytest.mark.parametrize("probe", [[3.0, 4.0, -2.0], [0.0, 10.0, 0.0], [-7.0, 0.5, 1.0]])
def test_the_quad_faces_the_probe_and_covers_the_boxs_projection(probe):
    lo, hi = np.array([1.0, 0.0, -1.0]), np.array([1.5, 2.0, 0.2])
    quad = quad_facing(lo, hi, probe)
    centre = (lo + hi) / 2
    towards = (np.asarray(probe) - centre) / np.linalg.norm(np.asarray(probe) - centre)
    np.testing.assert_allclose(quad.normal, towards, atol=1e-12)
    frame = np.stack([quad.u, quad.v, quad.normal])
    np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.cross(quad.u, quad.v), quad.normal, atol=1e-12)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - centre
    a, b, depth = corners @ quad.u, corners @ quad.v, corners @ quad.normal
    # Every corner projects inside the quad and one touches each edge pair (tight), within float64 noise.
    assert np.all(np.abs(a) <= quad.half_u + 1e-12) and np.all(np.abs(b) <= quad.half_v + 1e-12)
    assert np.isclose(np.abs(a).max(), quad.half_u) and np.isclose(np.abs(b).max(), quad.half_v)
    assert np.isclose(np.abs(depth).max(), quad.depth)
    centres = texel_centres(quad, 4)
    assert centres.shape == (4, 4, 3)
    np.testing.assert_allclose((centres - centre) @ quad.normal, 0.0, atol=1e-12)  # on the plane
    assert ((centres[0, 0] - centre) @ quad.v) > 0 > ((centres[0, 0] - centre) @ quad.u)  # row 0 top, col 0 -u


def _board(centre, normal, color, *, offset=0.0, alpha=None, size=1.0, resolution=4):
    quad = quad_facing(np.asarray(centre) - size / 2, np.asarray(centre) + size / 2, np.asarray(centre) + normal)
    alpha = np.ones((resolution, resolution)) if alpha is None else alpha
    return dict(centre=quad.centre, u=quad.u, v=quad.v, normal=quad.normal, half_size=(quad.half_u, quad.half_v),
                depth=quad.depth, color=np.broadcast_to(np.float32(color), (resolution, resolution, 3)),
                alpha=alpha, offset=np.full((resolution, resolution), offset))


def _billboards(*boards):
    return Billboards(shapes=[f"b{k}" for k in range(len(boards))],
                      **{key: np.stack([b[key] for b in boards]) for key in boards[0]}, probe=np.zeros(3))


def test_lookup_alpha_tests_and_orders_overlapping_quads_by_the_texels_depth():
    # Two quads facing +Z at z = -2 (green) and z = -3 (red); rays from the origin along -Z.
    # With no depth offsets the green quad is nearer. A red offset of +1.5 puts red's surface 1.5 m in
    # front of its plane (z = -1.5): red wins, though its plane is farther.
    near, far = _board([0, 0, -2], [0, 0, 1], [0, 1, 0]), _board([0, 0, -3], [0, 0, 1], [1, 0, 0])
    rays = np.array([[0.1, 0.1, -1.0], [2.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    origin = np.zeros((3, 3))
    color, hit, distance, index = lookup(origin, rays, _billboards(near, far))
    np.testing.assert_array_equal(hit, [True, False, False])  # off the quads; away from them
    np.testing.assert_array_equal(color[0], [0, 1, 0])
    assert index[0] == 0 and np.isclose(distance[0], 2 / abs(rays[0, 2]))
    far_ahead = dict(far, offset=np.full((4, 4), 1.5))
    color, _, distance, index = lookup(origin, rays, _billboards(near, far_ahead))
    np.testing.assert_array_equal(color[0], [1, 0, 0])
    assert index[0] == 1 and np.isclose(distance[0], 1.5 / abs(rays[0, 2]))
    # The alpha test: the texel under the ray (row 1, column 2 of 4 at (0.1, 0.1)) uncovered in green's
    # texture lets the ray through to red.
    alpha = np.ones((4, 4))
    alpha[1, 2] = 0.0
    color, _, _, index = lookup(origin, rays, _billboards(dict(near, alpha=alpha), far))
    assert index[0] == 1 and np.all(color[0] == [1, 0, 0])
    with pytest.raises(InputError):
        BillboardParams(alpha_threshold=0)
    # A captured surface behind the ray's origin (red's plane at z = -3 with an offset of +3.5: its surface at
    # z = +0.5, behind the origin looking down -Z) is ordered by red's plane crossing (3 m): green, at 2 m, wins.
    behind = dict(far, offset=np.full((4, 4), 3.5))
    color, hit, distance, index = lookup(origin, rays, _billboards(near, behind))
    assert hit[0] and index[0] == 0 and np.all(color[0] == [0, 1, 0]) and distance[0] > 0


def _floor_view(width=48, height=32):
    """A camera at the origin looking down -Z, 1.5 m above a mirror floor (y = -1.5) filling the lower half."""
    camera = Camera(width, height, 60.0, 0.1, 100.0, np.eye(4))
    directions = camera.view_ray_directions()
    down = directions[..., 1] < -1e-3
    t = np.where(down, -1.5 / np.where(down, directions[..., 1], -1.0), 50.0)
    position = (directions * t[..., None]).astype(np.float32)
    normal = np.broadcast_to(np.float32([0, 1, 0]), (height, width, 3)).copy()
    color = np.full((height, width, 3), 0.05, np.float32)
    gbuffer = GBuffer(camera=camera, color=color, position=position, normal=normal,
                      depth=camera.window_depth(position[..., 2].astype(np.float64)).astype(np.float32),
                      linear_depth=-position[..., 2], albedo=np.zeros((height, width, 3), np.float32),
                      reflective=down, roughness=np.zeros((height, width), np.float32),
                      r0=np.full((height, width, 3), 0.5, np.float32), shape_id=np.zeros((height, width), np.int32),
                      valid=np.ones((height, width), bool))
    zeros = np.zeros((height, width), np.int32)
    trace = Trace(method="screen", params=SSRParams().resolved(camera), hit=np.zeros((height, width), bool),
                  hit_pixel=np.full((height, width, 2), np.nan, np.float32),
                  hit_position=np.zeros((height, width, 3), np.float32), march_steps=zeros, refine_steps=zeros,
                  color=np.zeros((height, width, 3), np.float32), confidence=np.zeros((height, width), np.float32),
                  end_reason=np.where(down, 3, 0).astype(np.int32))
    cubemap = Cubemap(faces=np.full((6, 2, 2, 3), 0.3, np.float32), probe=[0, 0, -4], proxy_min=[-10, -1.5, -20],
                      proxy_max=[10, 5, 5])
    return gbuffer, trace, cubemap


def test_ssr_bbr_shows_a_billboard_that_ssr_and_the_cubemap_miss():
    # Hand-made: an object the camera does not see (SSR has no hit anywhere) stands 4 m ahead on the
    # floor; its billboard is green, 2 m wide, facing the camera. Every floor pixel whose mirror ray
    # crosses the quad must show green in ssr+bbr and bbr, the cubemap's grey in ssr+cm; every other
    # pixel the cubemap's grey in all of them.
    gbuffer, trace, cubemap = _floor_view()
    board = _billboards(_board([0, -0.5, -4], [0, 0, 1], [0.1, 0.9, 0.2], size=2.0))
    resolved = fallback.resolve_variants(gbuffer, trace, cubemap, billboards=board)
    assert set(resolved.reflection) == set(VARIANTS) and {"ssr+bbr", "bbr"} <= set(FALLBACK_VARIANTS)
    # Independent reference: the mirror ray r = d - 2 (n.d) n from the floor point meets the plane z = -4
    # inside |x| <= 1, -1.5 <= y <= 0.5.
    p = gbuffer.position.astype(np.float64)
    d = p / np.linalg.norm(p, axis=-1, keepdims=True)
    r = d * [1, -1, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-4 - p[..., 2]) / r[..., 2]
    q = p + t[..., None] * r
    crosses = gbuffer.reflective & (t > 0) & (np.abs(q[..., 0]) <= 1) & (q[..., 1] >= -1.5) & (q[..., 1] <= 0.5)
    # The texture is uniform and fully covered, so only the quad's edges decide: pixels within 1 cm of
    # an edge (float32 positions) are not asserted either way.
    inner = crosses & (np.abs(q[..., 0]) <= 0.99) & (q[..., 1] >= -1.49) & (q[..., 1] <= 0.49)
    outer = gbuffer.reflective & ~crosses
    assert inner.sum() >= BILLBOARDS.hand_made_pixels_at_least
    green, grey = np.float32([0.1, 0.9, 0.2]), np.float32(0.3)
    for variant in ("ssr+bbr", "bbr"):
        np.testing.assert_allclose(resolved.reflection[variant][inner], np.broadcast_to(green, (inner.sum(), 3)),
                                   atol=BILLBOARDS.exact_lookup)
        np.testing.assert_allclose(resolved.reflection[variant][outer], grey, atol=BILLBOARDS.exact_lookup)
    np.testing.assert_allclose(resolved.reflection["ssr+cm"][inner], grey, atol=BILLBOARDS.exact_lookup)
    # The composite is (1 - F) base + F reflection with the truth's F, as every variant.
    f = resolved.fresnel[inner]
    np.testing.assert_allclose(resolved.composite["ssr+bbr"][inner], (1 - f) * 0.05 + f * green, rtol=1e-5)


def test_without_billboards_the_bbr_variants_equal_the_cubemap_ones():
    gbuffer, trace, cubemap = _floor_view()
    resolved = fallback.resolve_variants(gbuffer, trace, cubemap)
    np.testing.assert_array_equal(resolved.reflection["bbr"], resolved.reflection["cm"])
    np.testing.assert_array_equal(resolved.composite["ssr+bbr"], resolved.composite["ssr+cm"])
    layer, hit = fallback.bbr_fallback(gbuffer, np.zeros_like(gbuffer.color), None)
    assert not hit.any() and not layer.any()


def test_billboards_exr_round_trips(tmp_path):
    from ssrtruth import exr

    boards = _billboards(_board([0, 0, -2], [0, 0, 1], [0, 1, 0], offset=0.25),
                         _board([1, 2, 3], [1, 1, 0], [1, 0.5, 0]))
    exr.save_billboards(tmp_path / "billboards.exr", boards, metadata={"scene": "x", "view": "v"})
    loaded, meta = exr.load_billboards(tmp_path / "billboards.exr")
    assert loaded.shapes == boards.shapes and meta["scene"] == "x"
    for key in ("centre", "u", "v", "normal", "half_size", "depth", "color", "alpha", "offset", "probe"):
        np.testing.assert_array_equal(getattr(loaded, key), getattr(boards, key))
    exr.write_exr(tmp_path / "other.exr", {"a.Z": np.zeros((2, 2), np.float32)}, {"kind": "cubemap"})
    with pytest.raises(InputError, match="not an ssrtruth billboards EXR"):
        exr.load_billboards(tmp_path / "other.exr")
