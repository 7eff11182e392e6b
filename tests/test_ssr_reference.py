"""The numpy SSR references (tests/ssr_reference.py) on hand-made G-buffers whose
answers are known analytically: a level camera over a floor (``y = -1``,
reflective) facing a wall (``z = -6``), optionally with a pillar in front of
the wall, and single pixels given hand-made normals.

Screen-space samples sit ``k + SCREEN_PHASE`` pixels (major axis) from the
ray's origin; march samples within ``min_hit_distance`` (2 px) of it count as
in front; background pixels (``valid`` False) have scene depth ``+inf``. A
miss's ``march_steps`` counts the samples that read depth, not the step that
only found the end; its ``end_reason`` says which end (budget, s_end, the
screen's edge, or any of them while behind a rejected surface). The default
budget is ``max(W, H)`` = 64 steps here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ssr_reference import reference_pccm_direction, reference_trace
from ssrtruth.buffers import GBuffer
from ssrtruth.camera import Camera
from ssrtruth.ssr_params import NEAR_CLIP_MARGIN, SCREEN_PHASE, SSRParams
from ssrtruth.vocabulary import EndReason

W, H = 64, 36
FLOOR_Y, WALL_Z = -1.0, -6.0
PILLAR_Z, PILLAR_HALF = -4.0, 0.5
FLOOR, WALL, PILLAR, MIRROR = 0, 1, 2, 3
#: The reasons a march ends without a hit.
MISS_REASONS = (EndReason.BUDGET, EndReason.OFFSCREEN, EndReason.END, EndReason.THICKNESS)


def make_scene(*, wall_z=WALL_Z, mirror_x=None, pillar=False, near=0.1, far=100.0):
    """G-buffer seen by a level camera at the origin: the floor ``y = -1``, a
    wall ``z = wall_z``, optionally a mirror wall ``x = mirror_x`` on the right
    and a pillar ``z = -4, |x| <= 0.5`` standing on the floor. The floor is
    reflective, or the mirror where there is one. Colour = (column, row, shape)
    so that a fetched colour names its pixel. Returns (gbuffer, shape)."""
    camera = Camera(W, H, 60.0, near, far, np.eye(4))
    d = camera.view_ray_directions()
    with np.errstate(divide="ignore"):
        # the room is convex: the first plane the pixel ray heads for is the one seen
        candidates = [(FLOOR, np.where(d[..., 1] < 0, FLOOR_Y / d[..., 1], np.inf), (0.0, 1.0, 0.0)),
                      (WALL, wall_z / d[..., 2], (0.0, 0.0, 1.0))]
        if mirror_x is not None:
            t_mirror = np.where(d[..., 0] > 0, mirror_x / d[..., 0], np.inf)
            candidates.append((MIRROR, t_mirror, (-1.0, 0.0, 0.0)))
    t = np.full((H, W), np.inf)
    shape = np.zeros((H, W), np.int64)
    normal = np.zeros((H, W, 3))
    for ident, t_plane, n in candidates:
        nearer = t_plane < t
        t = np.where(nearer, t_plane, t)
        shape[nearer] = ident
        normal[nearer] = n
    if pillar:
        t_pillar = PILLAR_Z / d[..., 2]
        on_pillar = (np.abs(t_pillar * d[..., 0]) <= PILLAR_HALF) & (t_pillar < t)
        t = np.where(on_pillar, t_pillar, t)
        shape[on_pillar] = PILLAR
        normal[on_pillar] = (0.0, 0.0, 1.0)
    position = d * t[..., None]
    rows, cols = np.mgrid[0:H, 0:W]
    colour = np.stack([cols, rows, shape], axis=-1)
    z = position[..., 2]
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    gbuffer = GBuffer(
        camera=camera, color=f32(colour), position=f32(position), normal=f32(normal),
        depth=f32(camera.window_depth(z)), linear_depth=f32(-z),
        albedo=np.zeros((H, W, 3), np.float32),
        reflective=shape == (FLOOR if mirror_x is None else MIRROR),
        roughness=np.zeros((H, W), np.float32), r0=np.zeros((H, W, 3), np.float32),
        shape_id=shape.astype(np.int32), valid=np.ones((H, W), bool),
    )
    return gbuffer, shape


def only_pixel(gbuffer, i, j, normal=None, position=None):
    """Make (i, j) the only reflective pixel, with an optional new normal / position."""
    gbuffer.reflective = np.zeros((H, W), bool)
    gbuffer.reflective[i, j] = True
    if normal is not None:
        gbuffer.normal[i, j] = np.asarray(normal) / np.linalg.norm(normal)
    if position is not None:
        gbuffer.position[i, j] = position
    return gbuffer


def normal_for(P, R):
    """A unit normal that reflects the view direction at P into R."""
    V = P / np.linalg.norm(P)
    n = V - R / np.linalg.norm(R)
    return n / np.linalg.norm(n)


def floor_mirror_truth(gbuffer):
    """Rays, analytic wall hits and their distances for every floor pixel."""
    P = gbuffer.position.astype(np.float64)
    V = P / np.linalg.norm(P, axis=-1, keepdims=True)
    R = V * [1.0, -1.0, 1.0]  # the floor normal is +Y
    t = (WALL_Z - P[..., 2]) / R[..., 2]
    return P, R, P + t[..., None] * R, t


def pixel_distance(camera, P, Q):
    """Screen distance in pixels between the projections of view-space points."""
    return np.linalg.norm(camera.view_to_pixel(Q)[..., :2] - camera.view_to_pixel(P)[..., :2], axis=-1)


def ray_depth_at_screen_y(camera, P, R, y):
    """Linear depth of the point of the ray ``P + t R`` that projects onto screen
    row coordinate ``y`` (closed form of ``camera.project``'s y: Y / -Z = a)."""
    a = (1.0 - 2.0 * y / camera.height) * camera.tan_half_fov_y
    t = (-a * P[..., 2] - P[..., 1]) / (R[..., 1] + a * R[..., 2])
    return -(P[..., 2] + t * R[..., 2])


def segment_end_steps(camera, P, R, L):
    """The screen march's step count for a ray that neither hits nor leaves the
    screen: the samples with s = (k + SCREEN_PHASE) / D <= 1 (the step past
    s = 1 only finds the end and is not counted)."""
    D = np.abs(camera.view_to_pixel(P + L * R)[..., :2] - camera.view_to_pixel(P)[..., :2]).max(axis=-1)
    return np.floor(D - SCREEN_PHASE).astype(np.int64)


def wall_contact(gbuffer, shape):
    """Floor pixels whose ray meets the wall less than 1 px above its origin (the
    top floor row, 0.61 px) and the rest (2.61 px and more, 2 px apart: the
    mirror image of the floor rows). The 2 px guard matters to the first only."""
    P, _, truth, _ = floor_mirror_truth(gbuffer)
    floor = shape == FLOOR
    crossing = pixel_distance(gbuffer.camera, P, truth)
    contact = floor & (crossing < 1.0)
    reached = floor & ~contact
    assert contact.sum() == W and np.all(crossing[reached] > 2.5) and reached.sum() > 700
    return contact, reached, crossing


def check_reported_hits(gbuffer, result, R):
    """Properties every hit has, whatever the scene."""
    hit = result["hit"]
    P = gbuffer.position.astype(np.float64)
    # the hit point lies on the ray ...
    offset = result["hit_position"] - P
    along = np.sum(offset * R, axis=-1, keepdims=True)
    np.testing.assert_allclose((offset - along * R)[hit], 0.0, atol=1e-9)
    assert np.all(along[hit] > 0)
    # ... projects onto the reported screen point ...
    projected = gbuffer.camera.view_to_pixel(result["hit_position"])
    np.testing.assert_allclose(projected[hit][:, :2], result["hit_pixel"][hit], atol=1e-7)
    # ... whose pixel gives the colour
    np.testing.assert_array_equal(result["color"][hit][:, :2], np.floor(result["hit_pixel"][hit]))
    # no hit: NaN screen point, zero position / colour / confidence
    assert np.all(np.isnan(result["hit_pixel"][~hit]))
    assert np.all(result["hit_position"][~hit] == 0) and np.all(result["color"][~hit] == 0)
    assert np.all(result["confidence"][~hit] == 0)
    # non-reflective pixels are untouched
    off = ~gbuffer.reflective
    assert not hit[off].any()
    assert np.all(result["march_steps"][off] == 0) and np.all(result["refine_steps"][off] == 0)
    # every hit ends HIT, every traced miss one of the four miss reasons, the rest 0
    reason = result["end_reason"]
    assert np.all(reason[hit] == EndReason.HIT) and np.all(reason[off] == EndReason.NOT_TRACED)
    assert np.all(np.isin(reason[gbuffer.reflective & ~hit], MISS_REASONS))


@pytest.fixture(scope="module")
def scene():
    return make_scene()


@pytest.fixture(scope="module")
def screen_result(scene):
    return reference_trace(scene[0], method="screen", params=SSRParams())


def test_result_layout(scene, screen_result):
    r = screen_result
    assert set(r) == {"hit", "hit_pixel", "hit_position", "march_steps", "refine_steps", "color",
                      "confidence", "end_reason", "second"}
    assert r["second"].shape == (H, W) and not r["second"].any()  # one layer: no second-layer hit
    assert r["hit"].shape == (H, W) and r["hit"].dtype == bool
    assert r["hit_pixel"].shape == (H, W, 2) and r["hit_pixel"].dtype == np.float64
    assert r["hit_position"].shape == (H, W, 3) and r["color"].shape == (H, W, 3)
    assert np.issubdtype(r["march_steps"].dtype, np.integer)
    assert np.issubdtype(r["refine_steps"].dtype, np.integer)
    assert r["confidence"].shape == (H, W)
    assert r["end_reason"].shape == (H, W) and np.issubdtype(r["end_reason"].dtype, np.integer)


def test_screen_floor_reflects_wall_where_the_ray_meets_it(scene, screen_result):
    gbuffer, shape = scene
    camera = gbuffer.camera
    r = screen_result
    P, R, truth, _ = floor_mirror_truth(gbuffer)
    floor = shape == FLOOR
    contact, reached, crossing = wall_contact(gbuffer, shape)
    # the mirror image of the floor: every floor ray that meets the wall beyond
    # the 2 px guard reaches it
    assert np.array_equal(r["hit"], reached)
    check_reported_hits(gbuffer, r, R)
    # fronto-parallel wall: the stored depth is exact, 8 bisections of one pixel
    # put the hit within ~1/256 px of the analytic intersection
    truth_pixel = camera.view_to_pixel(truth)[..., :2]
    np.testing.assert_allclose(r["hit_pixel"][reached], truth_pixel[reached], atol=0.01)
    np.testing.assert_allclose(r["hit_position"][reached], truth[reached], atol=0.005)
    np.testing.assert_allclose(r["color"][reached][:, 2], WALL)
    # one pixel a step from 1 + 1/3 px: k is the first sample past the crossing
    np.testing.assert_array_equal(r["march_steps"][reached], np.ceil(crossing[reached] - SCREEN_PHASE))
    # one refinement per ray, none rejected
    assert np.all(r["refine_steps"][reached] == 8)
    # the top row: its first sample (4/3 px, inside the guard) is already behind
    # the wall but counts as in front; the second (7/3 px) starts a search whose
    # midpoints are all behind the wall too, so it ends just past 4/3 px, where
    # the ray is 0.45 m behind the wall (stored depths there <= 6 m): rejected ...
    start_y = camera.view_to_pixel(P)[..., 1]
    behind = ray_depth_at_screen_y(camera, P, R, start_y - (1 + SCREEN_PHASE)) - (-WALL_Z)
    assert np.all(behind[contact] > SSRParams().thickness + 0.2)
    assert np.all(r["refine_steps"][contact] == 8)
    # ... and the march goes on behind the wall, without refining again, to the
    # end of its segment (the far end projects on-screen), where it ends still
    # behind the wall the search rejected
    end = camera.view_to_pixel(P + camera.far * R)
    assert np.all((end[..., 0] > 0) & (end[..., 0] < W) & (end[..., 1] > 0) & (end[..., 1] < H))
    np.testing.assert_array_equal(r["march_steps"][contact],
                                  segment_end_steps(camera, P, R, camera.far)[contact])
    assert np.all(r["end_reason"][contact] == EndReason.THICKNESS)
    assert np.all(r["end_reason"][reached] == EndReason.HIT)
    # without the guard the top row hits the wall at its first sample (the
    # behaviour before min_hit_distance), where the ray meets it
    unguarded = reference_trace(gbuffer, method="screen", params=SSRParams(min_hit_distance=0))
    assert np.array_equal(unguarded["hit"], floor)
    np.testing.assert_allclose(unguarded["hit_pixel"][contact], truth_pixel[contact], atol=0.01)
    assert np.all(unguarded["march_steps"][contact] == 1)
    assert np.all(unguarded["color"][contact][:, 2] == WALL)
    for key in r:
        np.testing.assert_array_equal(unguarded[key][reached], r[key][reached])


def test_view_floor_reflects_wall_where_the_ray_meets_it(scene):
    gbuffer, shape = scene
    camera = gbuffer.camera
    params = SSRParams()
    step = params.resolved(camera).view_step
    assert step == pytest.approx(100.0 / 256)
    r = reference_trace(gbuffer, method="view", params=params)
    P, R, truth, t = floor_mirror_truth(gbuffer)
    contact, reached, _ = wall_contact(gbuffer, shape)
    check_reported_hits(gbuffer, r, R)
    assert np.array_equal(r["hit"], reached)
    np.testing.assert_allclose(r["hit_position"][reached], truth[reached], atol=0.005)
    assert np.all(r["color"][reached][:, 2] == WALL)
    # metric steps, the wall fronto-parallel: k is the first step past the wall
    np.testing.assert_array_equal(r["march_steps"][reached], np.ceil(t[reached] / step))
    assert np.all(r["refine_steps"][reached] == 8)
    # the top row (0.47 m from the wall): its first samples behind the wall lie
    # within 2 px of the origin and count as in front; at the first one outside
    # the guard, the one before was already more than `thickness` behind the
    # wall (stored depths there <= 6 m): the search rejects ...
    ks = np.arange(1, 12)
    samples = P[..., None, :] + (ks * step)[:, None] * R[..., None, :]
    outside = pixel_distance(camera, P[..., None, :], samples) >= params.min_hit_distance
    first_out = np.argmax(outside, axis=-1)  # index of k = first_out + 1
    assert np.all(outside[contact].any(axis=-1)) and np.all(first_out[contact] >= 1)
    before = np.take_along_axis(samples[..., 2], (first_out - 1)[..., None], axis=-1)[..., 0]
    assert np.all(-before[contact] - (-WALL_Z) > params.thickness)
    assert np.all(r["refine_steps"][contact] == 8)
    # ... and the march runs on behind the wall until the default budget,
    # max(W, H) = 64 steps (25 m), runs out, still behind the wall: thickness
    assert camera.far / step > max(W, H)
    assert np.all(r["march_steps"][contact] == max(W, H))
    assert np.all(r["end_reason"][contact] == EndReason.THICKNESS)
    assert np.all(r["end_reason"][reached] == EndReason.HIT)
    # with a budget past 256 it runs to s > L = far (256 steps of exactly
    # far / 256; the far end projects on-screen), still behind the wall
    end = camera.view_to_pixel(P + camera.far * R)
    assert np.all((end[..., 0] > 0) & (end[..., 0] < W) & (end[..., 1] > 0) & (end[..., 1] < H))
    long = reference_trace(gbuffer, method="view", params=SSRParams(max_steps=512))
    assert np.all(long["march_steps"][contact] == 256)
    assert np.all(long["end_reason"][contact] == EndReason.THICKNESS)
    for key in r:
        np.testing.assert_array_equal(long[key][reached], r[key][reached])


def test_min_hit_distance_keeps_short_view_steps_off_the_floor(scene):
    gbuffer, shape = scene
    camera = gbuffer.camera
    P, R, truth, t = floor_mirror_truth(gbuffer)
    floor = shape == FLOOR
    contact, reached, _ = wall_contact(gbuffer, shape)
    step = 0.05
    # a step shorter than the floor's pixel footprint: every ray's first sample
    # lies within 2 px (in fact 1 px) of its origin
    assert np.all(pixel_distance(camera, P, P + step * R)[floor] < 1.0)
    # no guard (the behaviour before min_hit_distance): the first sample is on
    # the ray's own pixel row, whose stored depth is nearer than the ray, and
    # the bisection lands on the floor at k = 1
    bare = reference_trace(gbuffer, method="view", params=SSRParams(view_step=step, min_hit_distance=0))
    check_reported_hits(gbuffer, bare, R)
    own = floor & bare["hit"] & (np.linalg.norm(bare["hit_position"] - P, axis=-1) < 0.1)
    assert own.sum() > floor.sum() / 2
    assert np.all(bare["march_steps"][own] == 1) and np.all(bare["refine_steps"][own] == 8)
    np.testing.assert_allclose(bare["hit_position"][own][:, 1], FLOOR_Y, atol=1e-3)
    assert np.all(bare["color"][own][:, 2] == FLOOR)
    # the default 2 px guard: no ray hits the floor, all reach the wall (given
    # the budget: up to 6 m / 0.05 m = 120 steps, more than max(W, H) = 64)
    fine = reference_trace(gbuffer, method="view", params=SSRParams(view_step=step, max_steps=512))
    check_reported_hits(gbuffer, fine, R)
    assert np.array_equal(fine["hit"], reached) and (own & reached).sum() > floor.sum() / 3
    np.testing.assert_allclose(fine["hit_position"][reached], truth[reached], atol=0.005)
    assert np.all(fine["color"][reached][:, 2] == WALL)
    np.testing.assert_array_equal(fine["march_steps"][reached], np.ceil(t[reached] / step))
    assert np.all(fine["refine_steps"][reached] == 8)


def test_min_hit_distance_guards_a_grazing_floor_ray():
    """A floor pixel given a normal that sends its ray away from the camera,
    rising 0.1 m a metre (a quarter of its mirror direction's slope): it runs
    straight up the screen, sample k at y0 - (k + 1/3)."""
    gbuffer, _ = make_scene()
    camera = gbuffer.camera
    i, j = 30, 32
    P = gbuffer.position[i, j].astype(np.float64)
    only_pixel(gbuffer, i, j, normal=normal_for(P, np.array([0.0, 0.1, -1.0])))
    N = gbuffer.normal[i, j].astype(np.float64)
    V = P / np.linalg.norm(P)
    R = V - 2 * np.dot(N, V) * N
    R /= np.linalg.norm(R)
    x0, y0, _ = camera.project(*P)
    scene_depth = gbuffer.linear_depth.astype(np.float64)
    # k = 1 (4/3 px, inside the guard) reads row 29 and is behind its stored depth ...
    y1 = y0 - (1 + SCREEN_PHASE)
    assert math.floor(y1) == i - 1 and ray_depth_at_screen_y(camera, P, R, y1) > scene_depth[i - 1, j]
    # ... k = 2 (7/3 px) reads row 28 and is in front of it
    y2 = y0 - (2 + SCREEN_PHASE)
    assert math.floor(y2) == i - 2 and ray_depth_at_screen_y(camera, P, R, y2) < scene_depth[i - 2, j]
    wall = P + (WALL_Z - P[2]) / R[2] * R
    crossing = y0 - camera.project(*wall)[1]
    assert crossing > 5
    # no guard: the ray hits the floor it starts from at k = 1, the bisection
    # between 1/3 and 4/3 px finding where it went behind row 29's depth
    bare = reference_trace(gbuffer, method="screen", params=SSRParams(min_hit_distance=0))
    assert bare["hit"][i, j] and bare["march_steps"][i, j] == 1 and bare["refine_steps"][i, j] == 8
    assert bare["color"][i, j, 2] == FLOOR and bare["color"][i, j, 1] == i - 1
    d = math.hypot(*(bare["hit_pixel"][i, j] - (x0, y0)))
    assert SCREEN_PHASE < d <= 1 + SCREEN_PHASE
    # the default 2 px guard skips k = 1; from k = 2 on the ray is in front of
    # the floor, and it hits the wall where it meets it
    guarded = reference_trace(gbuffer, method="screen", params=SSRParams())
    assert guarded["hit"][i, j] and guarded["color"][i, j, 2] == WALL
    np.testing.assert_allclose(guarded["hit_position"][i, j], wall, atol=0.005)
    assert guarded["march_steps"][i, j] == math.ceil(crossing - SCREEN_PHASE)
    assert guarded["refine_steps"][i, j] == 8
    for r in (bare, guarded):
        check_reported_hits(gbuffer, r, R)


@pytest.mark.parametrize("guard, n", [(0.0, 1), (1.5, 2), (2.0, 2), (2.2, 2), (3.0, 3)])
def test_min_hit_distance_tests_march_samples_only(guard, n):
    """A ray lying in the floor plane, straight away from the camera: at or
    above a row centre it is behind that row's stored depth (the floor's depth
    at the centre), below it in front. Every march sample (k + 1/3 px up) is above
    a centre, so the first one outside the guard, k = max(1, ceil(guard - 1/3)),
    starts a search that finds the row centre k px up: the ray hits the floor
    there even when that is inside the guard (2.2 px: refinement samples are not
    tested for it)."""
    gbuffer, _ = make_scene()
    camera = gbuffer.camera
    i, j = 30, 32
    P = gbuffer.position[i, j].astype(np.float64)
    only_pixel(gbuffer, i, j, normal=normal_for(P, np.array([0.0, 0.0, -1.0])))
    assert n == max(1, math.ceil(guard - SCREEN_PHASE))
    r = reference_trace(gbuffer, method="screen", params=SSRParams(min_hit_distance=guard))
    x0, y0, _ = camera.project(*P)
    assert r["hit"][i, j] and r["march_steps"][i, j] == n and r["refine_steps"][i, j] == 8
    assert r["color"][i, j, 2] == FLOOR and tuple(r["color"][i, j, :2]) == (j, i - n)
    # the last interval, 1/256 px, ends at or just past the row centre
    up = y0 - r["hit_pixel"][i, j, 1]
    assert n - 1e-4 <= up <= n + 2.0 ** -8 + 1e-4
    np.testing.assert_allclose(r["hit_position"][i, j, 1], FLOOR_Y, atol=1e-5)
    np.testing.assert_allclose(-r["hit_position"][i, j, 2], gbuffer.linear_depth[i - n, j], rtol=2e-3)
    if guard > n:
        assert math.hypot(*(r["hit_pixel"][i, j] - (x0, y0))) < guard


def test_binary_steps_zero_hits_at_the_first_sample_behind(scene, screen_result):
    gbuffer, shape = scene
    camera = gbuffer.camera
    floor = shape == FLOOR
    P, R, truth, _ = floor_mirror_truth(gbuffer)
    contact, reached, _ = wall_contact(gbuffer, shape)
    start_y = camera.view_to_pixel(P)[..., 1]
    end_steps = segment_end_steps(camera, P, R, camera.far)
    # one pixel step overshoots the wall by 0.2..0.5 m in depth: without
    # bisection nothing is within the default thickness (the thesis's reason
    # for the binary search); every ray marches on behind the wall to the end
    # of its segment ...
    strict = reference_trace(gbuffer, method="screen", params=SSRParams(binary_steps=0))
    assert not strict["hit"].any() and np.all(strict["refine_steps"] == 0)
    np.testing.assert_array_equal(strict["march_steps"][floor], end_steps[floor])
    assert np.all(strict["end_reason"][floor] == EndReason.THICKNESS)  # still behind the wall there
    assert np.all(end_steps[reached] > screen_result["march_steps"][reached])
    # ... with a loose one, every ray that meets the wall beyond the guard hits
    # at its first sample behind it; the top row's first sample outside the
    # guard (7/3 px) is more than 1 m behind the wall: rejected there too
    coarse = reference_trace(gbuffer, method="screen", params=SSRParams(binary_steps=0, thickness=1.0))
    assert np.array_equal(coarse["hit"], reached)
    behind = ray_depth_at_screen_y(camera, P, R, start_y - (2 + SCREEN_PHASE)) - (-WALL_Z)
    assert np.all(behind[contact] > 1.0)
    assert np.all(coarse["refine_steps"] == 0)
    np.testing.assert_array_equal(coarse["march_steps"], screen_result["march_steps"])
    check_reported_hits(gbuffer, coarse, R)
    # the rays run straight up the screen from pixel centres, one whole pixel a
    # step from 1 + 1/3 px
    travelled = start_y - coarse["hit_pixel"][..., 1]
    np.testing.assert_allclose(travelled[reached], coarse["march_steps"][reached] + SCREEN_PHASE, atol=1e-6)
    # the hit lies past the true intersection, by less than one step
    truth_y = camera.view_to_pixel(truth)[..., 1]
    error = (truth_y - coarse["hit_pixel"][..., 1])[reached]
    assert np.all(error > -1e-9) and np.all(error < 1.0 + 1e-9)
    refined = np.abs(truth_y - screen_result["hit_pixel"][..., 1])[reached]
    assert error.mean() > 0.2 and error.mean() > 20 * refined.mean()


def test_max_steps_stops_the_march(scene, screen_result):
    gbuffer, shape = scene
    r = reference_trace(gbuffer, method="screen", params=SSRParams(max_steps=3))
    floor = shape == FLOOR
    short = floor & (screen_result["march_steps"] <= 3)
    long = floor & (screen_result["march_steps"] > 3)
    assert short.any() and long.any()
    assert r["hit"][short].all() and not r["hit"][long].any()
    assert np.all(r["end_reason"][short] == EndReason.HIT)
    # the rays that hit later (in front of the wall for 3 steps, on screen)
    # stop at the budget after exactly 3 samples: the 4th step only found it
    unfinished = long & screen_result["hit"]
    assert unfinished.sum() > 500
    assert np.all(r["march_steps"][unfinished] == 3) and np.all(r["refine_steps"][unfinished] == 0)
    assert np.all(r["end_reason"][unfinished] == EndReason.BUDGET)
    # the top row's search (k = 2) was rejected and its ray is still behind the
    # wall when the budget runs out: thickness, not budget
    assert np.all(r["end_reason"][long & ~screen_result["hit"]] == EndReason.THICKNESS)
    assert np.all(r["march_steps"][long] == 3)
    np.testing.assert_array_equal(r["hit_pixel"][short], screen_result["hit_pixel"][short])
    check_reported_hits(gbuffer, r, floor_mirror_truth(gbuffer)[1])


def random_rays_scene(seed=3):
    """The pillar room with every pixel of the floor, the pillar and the mirror
    reflective, each given a normal that sends its ray in a random direction
    (uniform on the sphere: away from the camera and towards it, across and
    off the screen). Returns (gbuffer, R) with R the (H, W, 3) ray directions."""
    gbuffer, shape = make_scene(wall_z=-10.0, mirror_x=2.0, pillar=True)
    gbuffer.reflective = shape != WALL
    rng = np.random.default_rng(seed)
    R = rng.normal(size=(H, W, 3))
    R /= np.linalg.norm(R, axis=-1, keepdims=True)
    P = gbuffer.position.astype(np.float64)
    for i, j in zip(*np.nonzero(gbuffer.reflective)):
        gbuffer.normal[i, j] = normal_for(P[i, j], R[i, j])
    # the reflection of the stored (float32) normal, as the march computes it
    N = gbuffer.normal.astype(np.float64)
    V = P / np.linalg.norm(P, axis=-1, keepdims=True)
    R = V - 2.0 * np.sum(N * V, axis=-1, keepdims=True) * N
    return gbuffer, R / np.linalg.norm(R, axis=-1, keepdims=True)


@pytest.mark.parametrize("method", ["screen", "view"])
@pytest.mark.parametrize("max_steps", [1, 3, 10, None])
def test_march_steps_never_exceed_the_budget(method, max_steps):
    """Whatever the ray, ``march_steps <= max_steps``; a ray that ran out of
    budget took exactly ``max_steps`` samples; every search is a whole one."""
    gbuffer, R = random_rays_scene()
    params = SSRParams(max_steps=max_steps)
    budget = params.resolved(gbuffer.camera).max_steps
    r = reference_trace(gbuffer, method=method, params=params)
    check_reported_hits(gbuffer, r, R)
    traced = gbuffer.reflective
    reason, k, b = r["end_reason"], r["march_steps"], r["refine_steps"]
    assert np.all(k <= budget)
    assert np.all(k[reason == EndReason.BUDGET] == budget)
    assert np.all(reason[traced] != EndReason.NOT_TRACED)
    # refinements come in whole searches; a thickness miss and a hit each
    # ended after at least one
    assert np.all(b % params.binary_steps == 0)
    assert np.all(b[(reason == EndReason.THICKNESS) | (reason == EndReason.HIT)] > 0)
    # every reason happens here (the rays towards the camera give `end`) once
    # the budget lets rays get that far; a short one binds
    seen = set(np.unique(reason[traced]))
    if max_steps is None or max_steps >= 10:
        assert {EndReason.HIT, EndReason.OFFSCREEN, EndReason.END, EndReason.THICKNESS} <= seen
    if max_steps is not None and max_steps <= 10:
        assert EndReason.BUDGET in seen
    if method == "screen" and max_steps is None:
        # one pixel a step from a pixel centre, a screen-space ray leaves the
        # screen or reaches s = 1 within max(W, H) steps: the default budget
        # never ends it
        assert EndReason.BUDGET not in seen


def test_max_distance_ends_the_march(scene):
    gbuffer, shape = scene
    r = reference_trace(gbuffer, method="view", params=SSRParams(max_distance=2.0, view_step=0.3))
    _, _, _, t = floor_mirror_truth(gbuffer)
    floor = shape == FLOOR
    far_hits = floor & (t > 2.0)
    near_hits = floor & (t < 1.6) & (gbuffer.position[..., 2] > -5.0)
    assert far_hits.any() and near_hits.any()
    assert not r["hit"][far_hits].any()
    # steps at 0.3, 0.6, ... 1.8 are sampled (6); 2.1 > L stops the march, in
    # front of everything: the ray reached its end
    assert np.all(r["march_steps"][far_hits] == 6) and np.all(r["refine_steps"][far_hits] == 0)
    assert np.all(r["end_reason"][far_hits] == EndReason.END)
    assert r["hit"][near_hits].all() and np.all(r["end_reason"][near_hits] == EndReason.HIT)
    # screen: the segment ends at X(2 m), on screen and in front of the wall,
    # after the samples with s <= 1
    P, R, _, _ = floor_mirror_truth(gbuffer)
    camera = gbuffer.camera
    end = camera.view_to_pixel(P + 2.0 * R)
    assert np.all((end[..., 0] > 0) & (end[..., 0] < W) & (end[..., 1] > 0) & (end[..., 1] < H))
    screen = reference_trace(gbuffer, method="screen", params=SSRParams(max_distance=2.0))
    assert not screen["hit"][far_hits].any() and np.all(screen["end_reason"][far_hits] == EndReason.END)
    np.testing.assert_array_equal(screen["march_steps"][far_hits],
                                  segment_end_steps(camera, P, R, 2.0)[far_hits])
    # a ray hits where its first sample past the wall (k = ceil(crossing - 1/3),
    # as without max_distance) is one of its samples; the others end in front of
    # the wall, reason end, those that meet it within 2 m included (their
    # crossing lies in the last partial step before s = 1); the top row behind
    # the wall its search was rejected at, or in front (inside the guard) where
    # its segment is too short for a second sample and no search ran
    contact, reached, crossing = wall_contact(gbuffer, shape)
    sampled = np.ceil(crossing - SCREEN_PHASE) <= segment_end_steps(camera, P, R, 2.0)
    assert np.array_equal(screen["hit"], reached & sampled) and (near_hits & ~sampled).any()
    miss = floor & ~screen["hit"]
    assert np.all(screen["end_reason"][miss & ~contact] == EndReason.END)
    searched = screen["refine_steps"] > 0
    assert (contact & searched).any() and (contact & ~searched).any()
    np.testing.assert_array_equal(screen["end_reason"][contact],
                                  np.where(searched, EndReason.THICKNESS, EndReason.END)[contact])
    for result in (r, screen):
        check_reported_hits(gbuffer, result, R)


def test_ray_leaving_the_screen_stops_without_hit():
    gbuffer, _ = make_scene()
    camera = gbuffer.camera
    i, j = 30, 40  # a floor pixel; its ray goes right, up and slightly towards the
    # camera: always in front of the floor and the wall, it leaves at the right edge
    P = gbuffer.position[i, j].astype(np.float64)
    only_pixel(gbuffer, i, j, normal=normal_for(P, np.array([1.0, 0.3, 0.3])))
    N = gbuffer.normal[i, j].astype(np.float64)
    V = P / np.linalg.norm(P)
    R = V - 2 * np.dot(N, V) * N
    R /= np.linalg.norm(R)
    screen = reference_trace(gbuffer, method="screen", params=SSRParams())
    assert not screen["hit"].any() and screen["refine_steps"][i, j] == 0
    # one pixel a step along x (the major axis), sample k at x = 40.5 + k + 1/3:
    # x >= W first at k = 24, which only finds the edge: 23 samples
    x0 = camera.project(*P)[0]
    assert x0 == pytest.approx(j + 0.5)
    assert screen["march_steps"][i, j] == math.ceil(W - x0 - SCREEN_PHASE) - 1 == 23
    assert screen["end_reason"][i, j] == EndReason.OFFSCREEN
    view = reference_trace(gbuffer, method="view", params=SSRParams(view_step=0.1))
    assert not view["hit"].any() and view["refine_steps"][i, j] == 0
    # x >= W once P.x + s R.x >= -(P.z + s R.z) tan(fov/2) aspect
    ta = camera.tan_half_fov_y * camera.aspect
    s_edge = (-P[2] * ta - P[0]) / (R[0] + R[2] * ta)
    assert s_edge < (-NEAR_CLIP_MARGIN * camera.near - P[2]) / R[2]  # before the near-plane cut
    assert 0 < camera.project(*(P + s_edge * R))[1] < H  # and not through the top first
    assert view["march_steps"][i, j] == math.ceil(s_edge / 0.1) - 1
    assert view["end_reason"][i, j] == EndReason.OFFSCREEN
    for r in (screen, view):
        check_reported_hits(gbuffer, r, R)


def test_ray_towards_the_camera_is_cut_at_the_near_plane():
    gbuffer, _ = make_scene()
    i, j = 5, 20  # a wall pixel made a mirror facing the eye: the ray returns along the pixel ray
    P = gbuffer.position[i, j].astype(np.float64)
    V = P / np.linalg.norm(P)
    only_pixel(gbuffer, i, j, normal=-V)
    params = SSRParams(view_step=0.25)
    R = -V
    L = (-NEAR_CLIP_MARGIN * 0.1 - P[2]) / R[2]
    view = reference_trace(gbuffer, method="view", params=params)
    assert not view["hit"].any()
    # samples at 0.25, 0.5, ... <= L; the next is past the shortened end
    assert view["march_steps"][i, j] == math.floor(L / 0.25)
    assert view["end_reason"][i, j] == EndReason.END
    # screen: the segment projects to (nearly) one point, D = 1e-6, the first
    # step already has s > 1: no sample at all
    screen = reference_trace(gbuffer, method="screen", params=params)
    assert not screen["hit"].any() and screen["march_steps"][i, j] == 0
    assert screen["end_reason"][i, j] == EndReason.END


def test_ray_starting_inside_the_near_margin_gets_no_steps():
    gbuffer, _ = make_scene()
    i, j = 18, 32
    P = np.array([0.0, 0.0, -1.005 * 0.1])
    only_pixel(gbuffer, i, j, normal=(0.0, 0.0, 1.0), position=P)  # R = +Z: L < 0
    for method in ("screen", "view"):
        r = reference_trace(gbuffer, method=method, params=SSRParams())
        assert not r["hit"].any() and r["march_steps"][i, j] == 0 and r["refine_steps"][i, j] == 0
        # L <= 0 ends the ray at once: reason end
        assert r["end_reason"][i, j] == EndReason.END
        assert np.all(r["end_reason"][~gbuffer.reflective] == EndReason.NOT_TRACED)


def make_pillar_ray():
    """One pixel of a mirror on the right (x = 2) whose reflected ray runs left
    along a pixel row, passes 1 m and more behind the pillar (z = -4,
    |x| <= 0.5) in screen space, misses it in 3D and meets the back wall
    (z = -10) beside it. A vertical mirror and a level camera keep the ray on
    its row, at pixel centres for ``screen``."""
    gbuffer, shape = make_scene(wall_z=-10.0, mirror_x=2.0, pillar=True)
    camera = gbuffer.camera
    x, y, _ = camera.project(2.0, 0.05, -3.0)
    i, j = int(y), int(x)
    assert shape[i, j] == MIRROR
    only_pixel(gbuffer, i, j)
    P = gbuffer.position[i, j].astype(np.float64)
    R = P / np.linalg.norm(P) * [-1.0, 1.0, 1.0]
    # the analytic scene: misses the pillar, passes behind it, meets the wall
    at_pillar = P + (PILLAR_Z - P[2]) / R[2] * R
    assert abs(at_pillar[0]) > PILLAR_HALF
    for z in (-5.1, -7.0):
        behind = P + (z - P[2]) / R[2] * R
        bx, by, _ = camera.project(*behind)
        assert shape[int(by), int(bx)] == PILLAR
    wall = P + (-10.0 - P[2]) / R[2] * R
    wx, wy, _ = camera.project(*wall)
    assert shape[int(wy), int(wx)] == WALL and int(wy) == i
    return gbuffer, shape, (i, j), R, wall


@pytest.fixture(scope="module")
def pillar_ray():
    return make_pillar_ray()


@pytest.mark.parametrize("method", ["screen", "view"])
def test_thickness_rejects_what_the_ray_passes_behind(pillar_ray, method):
    gbuffer, shape, (i, j), R, wall = pillar_ray
    step = None  # the default, far / 256 = 0.39 m
    thin = reference_trace(gbuffer, method=method, params=SSRParams(thickness=0.2, view_step=step))
    assert thin["hit"][i, j]
    check_reported_hits(gbuffer, thin, R)
    np.testing.assert_allclose(thin["hit_position"][i, j], wall, atol=0.01)
    assert thin["color"][i, j, 2] == WALL
    # two searches: one rejected where the ray went behind the pillar (no more
    # while it stays behind it), one accepted at the wall once back in front
    assert thin["refine_steps"][i, j] == 16
    # a thickness above the 1.05 m gap at the pillar's edge takes the pillar as the reflector
    thick = reference_trace(gbuffer, method=method, params=SSRParams(thickness=3.0, view_step=step))
    assert thick["hit"][i, j] and thick["refine_steps"][i, j] == 8
    assert thick["color"][i, j, 2] == PILLAR
    assert thick["hit_position"][i, j, 2] < PILLAR_Z - 0.2
    # the thin march went on sampling behind the pillar without refining there
    assert thin["march_steps"][i, j] - thick["march_steps"][i, j] >= 3


def test_max_steps_default_and_none(pillar_ray):
    gbuffer, shape, (i, j), R, wall = pillar_ray
    camera = gbuffer.camera
    P = gbuffer.position[i, j].astype(np.float64)
    t_wall = np.linalg.norm(wall - P)
    # the default is the thesis's budget, max(W, H), as None
    assert SSRParams().max_steps is None
    assert SSRParams().resolved(camera).max_steps == max(W, H) == 64
    assert SSRParams(max_steps=None).resolved(camera).max_steps == max(W, H)

    def ray_at(t):
        """Shape under the ray's point at t metres, and whether it is behind it."""
        x, y, _ = camera.project(*(P + t * R))
        row, col = math.floor(y), math.floor(x)
        return shape[row, col], -(P[2] + t * R[2]) > gbuffer.linear_depth[row, col]

    # 0.05 m steps need ~170 to reach the wall: the default budget runs out
    # after exactly 64 samples, at 3.2 m, behind the pillar whose search was
    # rejected: the reason is thickness, not budget
    assert max(W, H) < t_wall / 0.05 < 512
    assert ray_at(64 * 0.05) == (PILLAR, True)
    r = reference_trace(gbuffer, method="view", params=SSRParams(view_step=0.05))
    assert not r["hit"].any() and r["march_steps"][i, j] == max(W, H) and r["refine_steps"][i, j] == 8
    assert r["end_reason"][i, j] == EndReason.THICKNESS
    # the old fixed budget, 512, does not run out: the ray hits the wall at the
    # first step past it, after the search rejected behind the pillar
    r = reference_trace(gbuffer, method="view", params=SSRParams(view_step=0.05, max_steps=512))
    assert r["hit"][i, j] and r["refine_steps"][i, j] == 16 and r["end_reason"][i, j] == EndReason.HIT
    np.testing.assert_allclose(r["hit_position"][i, j], wall, atol=0.01)
    assert r["march_steps"][i, j] == math.ceil(t_wall / 0.05)
    # 0.01 m steps: a budget of 200 (2 m) runs out in front of everything,
    # before the pillar: budget, no search
    assert ray_at(200 * 0.01) == (WALL, False)
    r = reference_trace(gbuffer, method="view", params=SSRParams(view_step=0.01, max_steps=200))
    assert not r["hit"].any() and r["march_steps"][i, j] == 200 and r["refine_steps"][i, j] == 0
    assert r["end_reason"][i, j] == EndReason.BUDGET
    # ... and 512 (5.12 m) behind the pillar: thickness
    assert t_wall / 0.01 > 512 and ray_at(512 * 0.01) == (PILLAR, True)
    r = reference_trace(gbuffer, method="view", params=SSRParams(view_step=0.01, max_steps=512))
    assert not r["hit"].any() and r["march_steps"][i, j] == 512
    assert r["end_reason"][i, j] == EndReason.THICKNESS


@pytest.mark.parametrize("method", ["screen", "view"])
def test_thickness_is_the_reason_only_while_behind(pillar_ray, method):
    """The pillar ray ends THICKNESS where it ends behind a surface whose search
    was rejected, and by its own end where it is back in front by then."""
    gbuffer, shape, (i, j), R, wall = pillar_ray
    camera = gbuffer.camera
    P = gbuffer.position[i, j].astype(np.float64)

    def ray_at(t):
        x, y, _ = camera.project(*(P + t * R))
        row, col = math.floor(y), math.floor(x)
        return shape[row, col], -(P[2] + t * R[2]) > gbuffer.linear_depth[row, col]

    # thickness 0 rejects every search: one behind the pillar, one behind the
    # wall, and the march ends (screen: s > 1; view: the 64-step budget) behind
    # the wall
    zero = reference_trace(gbuffer, method=method, params=SSRParams(thickness=0.0))
    check_reported_hits(gbuffer, zero, R)
    assert not zero["hit"].any() and zero["refine_steps"][i, j] == 16
    assert zero["end_reason"][i, j] == EndReason.THICKNESS
    # a ray 4 m long ends behind the pillar, after one rejected search
    assert ray_at(4.0) == (PILLAR, True)
    short = reference_trace(gbuffer, method=method, params=SSRParams(max_distance=4.0))
    assert not short["hit"].any() and short["refine_steps"][i, j] == 8
    assert short["end_reason"][i, j] == EndReason.THICKNESS
    # a ray 7 m long is back in front, over the wall, for its last metre, more
    # than a step of either march (1.5 px; far / 256 = 0.39 m): the same
    # rejected search, but it reached its end
    assert all(ray_at(t) == (WALL, False) for t in np.linspace(6.0, 7.0, 21))
    assert pixel_distance(camera, P + 6.0 * R, P + 7.0 * R) > 1.0 > SSRParams().resolved(camera).view_step
    longer = reference_trace(gbuffer, method=method, params=SSRParams(max_distance=7.0))
    assert not longer["hit"].any() and longer["refine_steps"][i, j] == 8
    assert longer["end_reason"][i, j] == EndReason.END
    for r in (short, longer):
        check_reported_hits(gbuffer, r, R)


@pytest.mark.parametrize("method", ["screen", "view"])
def test_ndc_depth_is_too_loose_at_a_distance(pillar_ray, method):
    gbuffer, shape, (i, j), R, wall = pillar_ray
    linear = reference_trace(gbuffer, method=method, params=SSRParams())
    ndc = reference_trace(gbuffer, method=method, params=SSRParams(depth="ndc"))
    check_reported_hits(gbuffer, ndc, R)
    assert linear["color"][i, j, 2] == WALL
    # 0.2 in window depth is tens of metres at 4 m from a 0.1 m near plane
    assert ndc["hit"][i, j] and ndc["color"][i, j, 2] == PILLAR
    assert ndc["refine_steps"][i, j] == 8
    assert not np.allclose(ndc["hit_position"][i, j], linear["hit_position"][i, j], atol=0.5)


def test_ndc_matches_linear_on_a_fronto_parallel_wall(scene, screen_result):
    # constant window depth on the wall: both compare against the same surface
    gbuffer, shape = scene
    camera = gbuffer.camera
    ndc = reference_trace(gbuffer, method="screen", params=SSRParams(depth="ndc"))
    contact, reached, _ = wall_contact(gbuffer, shape)
    P, R, _, _ = floor_mirror_truth(gbuffer)
    check_reported_hits(gbuffer, ndc, R)
    assert ndc["hit"][reached].all()
    np.testing.assert_allclose(ndc["hit_pixel"][reached], screen_result["hit_pixel"][reached], atol=0.01)
    np.testing.assert_array_equal(ndc["march_steps"][reached], screen_result["march_steps"][reached])
    # except on the top row: the search that linear depth rejects (0.45 m behind
    # the wall) is 1e-3 behind in window depth: accepted, 1/256 px past the
    # first (guarded) sample's 4/3 px, on the wall but not where the ray meets it
    assert ndc["hit"][contact].all() and not screen_result["hit"][contact].any()
    assert np.all(ndc["march_steps"][contact] == 2) and np.all(ndc["refine_steps"][contact] == 8)
    start_y = camera.view_to_pixel(P)[..., 1]
    np.testing.assert_allclose(ndc["hit_pixel"][contact][:, 1],
                               (start_y - (1 + SCREEN_PHASE + 2.0 ** -8))[contact], atol=1e-6)
    assert np.all(ndc["color"][contact][:, 2] == WALL)


@pytest.mark.parametrize("method, depth", [("screen", "linear"), ("screen", "ndc"), ("view", "linear")])
def test_background_is_never_hit(method, depth):
    """The floor scene with its wall marked background (valid False) but its
    stored depths left as they were: the rays that hit the wall while it is
    valid run over it, never behind anything, to the ends of their segments
    (``view``: of the default budget, max(W, H) = 64 steps of far / 256)."""
    gbuffer, shape = make_scene()
    camera = gbuffer.camera
    params = SSRParams(depth=depth)
    P, R, _, _ = floor_mirror_truth(gbuffer)
    floor = shape == FLOOR
    _, reached, _ = wall_contact(gbuffer, shape)
    valid = reference_trace(gbuffer, method=method, params=params)
    assert valid["hit"][reached].all() and np.all(valid["color"][valid["hit"]][:, 2] == WALL)
    gbuffer.valid = shape != WALL
    r = reference_trace(gbuffer, method=method, params=params)
    check_reported_hits(gbuffer, r, R)
    assert not r["hit"].any() and np.all(r["refine_steps"] == 0)
    # both ends of every segment project on-screen, so does all of it
    end = camera.view_to_pixel(P + camera.far * R)
    assert np.all((end[..., 0] > 0) & (end[..., 0] < W) & (end[..., 1] > 0) & (end[..., 1] < H))
    if method == "screen":
        np.testing.assert_array_equal(r["march_steps"][floor],
                                      segment_end_steps(camera, P, R, camera.far)[floor])
        assert np.all(r["end_reason"][floor] == EndReason.END)
    else:
        assert np.all(r["march_steps"][floor] == max(W, H))
        assert np.all(r["end_reason"][floor] == EndReason.BUDGET)
        # with a budget past 256 steps: s > L = far after 256 samples
        long = reference_trace(gbuffer, method=method, params=SSRParams(depth=depth, max_steps=512))
        assert np.all(long["march_steps"][floor] == 256) and np.all(long["end_reason"][floor] == EndReason.END)


@pytest.mark.parametrize("method", ["screen", "view"])
def test_background_does_not_occlude(method):
    """The pillar ray with the pillar marked background: no search where the
    ray passes behind it, and even a thickness that took the pillar as the
    reflector finds the wall."""
    gbuffer, shape, (i, j), R, wall = make_pillar_ray()
    results = {}
    for pillar_valid in (True, False):
        gbuffer.valid = np.ones((H, W), bool) if pillar_valid else shape != PILLAR
        for thickness in (0.2, 3.0):
            r = reference_trace(gbuffer, method=method, params=SSRParams(thickness=thickness))
            check_reported_hits(gbuffer, r, R)
            assert r["hit"][i, j]
            results[pillar_valid, thickness] = r
    # valid: a rejected search behind the pillar, or the pillar as the reflector
    assert results[True, 0.2]["refine_steps"][i, j] == 16 and results[True, 0.2]["color"][i, j, 2] == WALL
    assert results[True, 3.0]["color"][i, j, 2] == PILLAR
    # background: one search, at the wall, whatever the thickness
    for thickness in (0.2, 3.0):
        r = results[False, thickness]
        assert r["refine_steps"][i, j] == 8 and r["color"][i, j, 2] == WALL
        np.testing.assert_allclose(r["hit_position"][i, j], wall, atol=0.01)
        np.testing.assert_array_equal(r["hit_pixel"][i, j], results[True, 0.2]["hit_pixel"][i, j])
        assert r["march_steps"][i, j] == results[True, 0.2]["march_steps"][i, j]


def test_edge_fade_confidence(scene, screen_result):
    gbuffer, shape = scene
    r = screen_result
    hit = r["hit"]
    x, y = r["hit_pixel"][..., 0], r["hit_pixel"][..., 1]
    e = np.minimum.reduce([x, W - x, y, H - y])
    expected = np.minimum(1.0, e / (0.1 * min(W, H)))
    np.testing.assert_allclose(r["confidence"][hit], expected[hit], rtol=1e-12)
    # the floor's mirror image reaches the left and right borders
    near_edge = hit & (e < 0.1 * min(W, H))
    assert near_edge.sum() > 20 and np.all(r["confidence"][near_edge] < 1)
    assert np.any(r["confidence"][hit] == 1.0)
    assert np.all(r["confidence"][hit] > 0)
    flat = reference_trace(gbuffer, method="screen", params=SSRParams(edge_fade=0.0))
    assert np.all(flat["confidence"][hit] == 1.0) and np.all(flat["confidence"][~hit] == 0.0)


# ------------------------------------------------------------------- PCCM
BOX_MIN, BOX_MAX = np.array([-1.0, -2.0, -3.0]), np.array([1.0, 2.0, 3.0])


def test_pccm_from_the_probe_is_the_plain_lookup():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(50, 3))
    probe = np.array([0.2, -0.5, 1.0])
    out = reference_pccm_direction(np.broadcast_to(probe, d.shape), d, probe, BOX_MIN, BOX_MAX)
    np.testing.assert_allclose(out, d / np.linalg.norm(d, axis=-1, keepdims=True), atol=1e-12)


def test_pccm_exit_points():
    probe = np.zeros(3)
    cases = [
        # position, direction, exit point
        ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
        ((0.5, 0.0, 0.0), (0.0, 0.0, 1.0), (0.5, 0.0, 3.0)),
        ((0.5, 0.0, 0.0), (0.0, 0.0, -2.0), (0.5, 0.0, -3.0)),
        ((0.0, 0.0, 0.0), (1.0, 4.0, 0.0), (0.5, 2.0, 0.0)),  # the y slab is left first
        ((0.0, 1.0, 2.0), (-1.0, -1.0, -1.0), (-1.0, 0.0, 1.0)),
    ]
    p, d, exit_point = (np.array(c, dtype=np.float64) for c in zip(*cases))
    out = reference_pccm_direction(p, d, probe, BOX_MIN, BOX_MAX)
    expected = exit_point / np.linalg.norm(exit_point, axis=-1, keepdims=True)
    np.testing.assert_allclose(out, expected, atol=1e-12)
    # the exit point does not depend on where the probe is, the direction does
    probe = np.array([0.0, 0.0, -1.0])
    out = reference_pccm_direction(p, d, probe, BOX_MIN, BOX_MAX)
    expected = (exit_point - probe) / np.linalg.norm(exit_point - probe, axis=-1, keepdims=True)
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_pccm_outside_the_box_is_the_plain_lookup():
    p = np.array([[5.0, 0.0, 0.0], [0.0, -2.5, 0.0], [5.0, 0.0, 0.0]])
    d = np.array([[-1.0, 0.0, 0.0], [0.0, 2.0, 0.1], [1.0, 1.0, 0.0]])  # towards, into, away
    out = reference_pccm_direction(p, d, np.zeros(3), BOX_MIN, BOX_MAX)
    np.testing.assert_array_equal(out, d)


def test_pccm_broadcasts_over_images():
    rng = np.random.default_rng(2)
    p = rng.uniform(-0.9, 0.9, size=(4, 5, 3)) * BOX_MAX
    d = rng.normal(size=(4, 5, 3))
    out = reference_pccm_direction(p, d, np.array([0.1, 0.2, 0.3]), BOX_MIN, BOX_MAX)
    assert out.shape == (4, 5, 3)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-12)
    # the exit point, probe + |exit - probe| * out, lies on the box and on the ray
    for a in range(4):
        for b in range(5):
            q = p[a, b]
            t = np.min(np.where(d[a, b] > 0, BOX_MAX - q, BOX_MIN - q) / d[a, b])
            exit_point = q + t * d[a, b]
            v = exit_point - np.array([0.1, 0.2, 0.3])
            np.testing.assert_allclose(out[a, b], v / np.linalg.norm(v), atol=1e-12)
            assert np.isclose(np.max(np.abs(exit_point) / BOX_MAX), 1.0)
