"""Temporal accumulation of the stochastic glossy trace (issue 16, item 4): numpy on synthetic buffers.

The rendered path with ``--accumulate`` is in test_accumulate_render.py.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plane_gbuffer import plane_gbuffer
from ssrtruth.buffers import GBuffer, Trace, Truth
from ssrtruth.camera import Camera, camera_to_world_matrix
from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import SSRParams
from ssrtruth.temporal.accumulate import (AccumulationParams, FRESH_FRAMES, accumulate, accumulated_name,
                                          advance_age)
from ssrtruth.temporal.metrics import FrameState, MethodFrame, first_frame_metrics, path_summary
from ssrtruth.temporal.motion import Motion, motion_vectors, screen_points
from tolerances import ACCUMULATE

SIZE = (96, 64)


def _camera(eye, target) -> Camera:
    return Camera(SIZE[0], SIZE[1], 50.0, 0.05, 50.0, camera_to_world_matrix(eye=eye, up=(0, 1, 0), target=target))


def _plane_gbuffer(camera: Camera) -> GBuffer:
    """The floor y = 0, every floor pixel reflective with roughness 0.3 (a stochastic trace's surface)."""
    return plane_gbuffer(camera, roughness=0.3)


def _trace(gbuffer: GBuffer, color: np.ndarray, confidence: float | np.ndarray = 1.0) -> Trace:
    """A trace that hit everywhere on the reflective pixels with ``color`` (H, W, 3)."""
    h, w = gbuffer.reflective.shape
    hit = gbuffer.reflective.copy()
    return Trace(method="screen", params=SSRParams(glossy="stochastic"), hit=hit,
                 hit_pixel=np.zeros((h, w, 2), np.float32), hit_position=np.zeros((h, w, 3), np.float32),
                 march_steps=np.zeros((h, w), np.int32), refine_steps=np.zeros((h, w), np.int32),
                 color=np.asarray(color, np.float32),
                 confidence=np.broadcast_to(np.asarray(confidence, np.float32), (h, w)).copy(),
                 end_reason=np.zeros((h, w), np.int32))


def _static():
    camera = _camera((0.0, 1.5, 4.0), (0.0, 0.0, 0.0))
    gbuffer = _plane_gbuffer(camera)
    return gbuffer, motion_vectors(gbuffer, gbuffer)


# ------------------------------------------------------------------ the moving average
def test_a_static_camera_is_the_running_mean_then_an_ema_of_the_expected_variance():
    gbuffer, motion = _static()
    np.testing.assert_array_equal(motion.vector, 0.0)  # two identical cameras: exactly no motion
    assert not motion.disoccluded[gbuffer.reflective].any()
    params = AccumulationParams(alpha=0.1)
    assert params.max_history == 10
    rng = np.random.default_rng(7)
    mean, sigma = 0.6, 0.2
    frames = 60
    history, estimates = None, []
    variance = []
    for frame in range(frames):
        estimate = (mean + sigma * rng.standard_normal(gbuffer.color.shape)).astype(np.float32)
        estimates.append(estimate)
        done = accumulate(gbuffer, _trace(gbuffer, estimate), motion if history else None, history, params=params)
        history = done.history
        values = done.trace.color[gbuffer.reflective].astype(np.float64)
        variance.append(values.var())
        if frame < params.max_history:
            # Weights 1, 1/2, ... 1/10: the plain mean of the frames so far (float32 lerps).
            expected = np.mean(estimates, axis=0)[gbuffer.reflective]
            np.testing.assert_allclose(values, expected, rtol=0, atol=ACCUMULATE.running_mean)
        assert not done.reset[gbuffer.reflective].any() or frame == 0
    assert done.history.length[gbuffer.reflective].max() == params.max_history
    # Variance over the pixels (independent draws): sigma^2 / n while n <= N = 1 / alpha, then the EMA's
    # v_inf + (sigma^2 / N - v_inf) (1 - alpha)^(2 (t - N)), v_inf = alpha / (2 - alpha) sigma^2.
    alpha, n = params.alpha, params.max_history
    v_inf = alpha / (2 - alpha) * sigma ** 2
    for t in (1, 5, 10, 20, 60):
        expected = sigma ** 2 / t if t <= n else v_inf + (sigma ** 2 / n - v_inf) * (1 - alpha) ** (2 * (t - n))
        assert abs(variance[t - 1] / expected - 1) <= ACCUMULATE.variance_relative, (t, variance[t - 1], expected)
    # And the mean stays the estimates' mean.
    assert abs(done.trace.color[gbuffer.reflective].mean() - mean) <= ACCUMULATE.mean_absolute


def test_alpha_one_is_the_frame_itself_and_confidence_is_averaged_premultiplied():
    gbuffer, motion = _static()
    first = accumulate(gbuffer, _trace(gbuffer, np.full(gbuffer.color.shape, 2.0), 0.5), None, None)
    # Frame 2: confidence 1, colour 1. Premultiplied average: rgb (1 + 1) / 2 = 1, c (0.5 + 1) / 2 = 0.75.
    second = accumulate(gbuffer, _trace(gbuffer, np.ones(gbuffer.color.shape), 1.0), motion, first.history)
    where = gbuffer.reflective
    np.testing.assert_allclose(second.trace.confidence[where], 0.75, rtol=1e-6)
    np.testing.assert_allclose(second.trace.color[where], 1.0 / 0.75, rtol=1e-6)
    assert not second.trace.hit[~where].any() and second.trace.hit[where].all()
    plain = accumulate(gbuffer, _trace(gbuffer, np.ones(gbuffer.color.shape), 1.0), motion, first.history,
                       params=AccumulationParams(alpha=1.0))
    np.testing.assert_array_equal(plain.trace.color[where], 1.0)
    np.testing.assert_array_equal(plain.trace.confidence[where], 1.0)


def test_a_disoccluded_pixel_starts_over_and_the_others_keep_their_history():
    gbuffer, motion = _static()
    first = accumulate(gbuffer, _trace(gbuffer, np.zeros(gbuffer.color.shape)), None, None)
    assert first.reset[gbuffer.reflective].all()
    gone = np.zeros_like(motion.disoccluded)
    gone[40:50, 10:30] = True
    moved = Motion(vector=motion.vector, disoccluded=gone)
    second = accumulate(gbuffer, _trace(gbuffer, np.ones(gbuffer.color.shape)), moved, first.history)
    fresh = gone & gbuffer.reflective
    kept = ~gone & gbuffer.reflective
    assert fresh.sum() == 200 and kept.any()
    np.testing.assert_array_equal(second.trace.color[fresh], 1.0)  # the current frame, exactly
    np.testing.assert_array_equal(second.history.length[fresh], 1)
    np.testing.assert_array_equal(second.reset, fresh)
    np.testing.assert_array_equal(second.trace.color[kept], 0.5)  # the mean of 0 and 1
    np.testing.assert_array_equal(second.history.length[kept], 2)


def test_history_whose_depth_moved_is_rejected_by_the_depth_test():
    gbuffer, motion = _static()
    params = AccumulationParams(depth_relative=0.05)
    first = accumulate(gbuffer, _trace(gbuffer, np.zeros(gbuffer.color.shape)), None, None, params=params)
    moved = first.history.linear_depth.copy()
    moved[20:30, :] *= 1.08  # 8 % deeper: over the 5 % threshold
    moved[30:40, :] *= 1.03  # 3 %: kept
    history = dataclasses.replace(first.history, linear_depth=moved)
    second = accumulate(gbuffer, _trace(gbuffer, np.ones(gbuffer.color.shape)), motion, history, params=params)
    reflective = gbuffer.reflective
    band = np.zeros_like(reflective)
    band[20:30, :] = True
    assert (band & reflective).sum() > 500
    # The rows next to the band read it through their bilinear footprint only at weight 0 (static: centres).
    np.testing.assert_array_equal(second.depth_rejected, band & reflective)
    np.testing.assert_array_equal(second.reset, band & reflective)
    np.testing.assert_array_equal(second.trace.color[band & reflective], 1.0)
    np.testing.assert_array_equal(second.trace.color[~band & reflective], 0.5)


def test_the_neighbourhood_clamp_bounds_the_history_by_the_current_frame():
    gbuffer, motion = _static()
    first = accumulate(gbuffer, _trace(gbuffer, np.full(gbuffer.color.shape, 10.0)), None, None)
    current = np.ones(gbuffer.color.shape, np.float32)
    current[30, 40] = 3.0  # the neighbourhood of (30, 40)'s neighbours reaches 3
    unclamped = accumulate(gbuffer, _trace(gbuffer, current), motion, first.history)
    clamped = accumulate(gbuffer, _trace(gbuffer, current), motion, first.history,
                         params=AccumulationParams(clamp=True))
    where = gbuffer.reflective
    assert where[30, 40] and unclamped.trace.color[50, 60, 0] == pytest.approx(5.5)  # (10 + 1) / 2
    assert not unclamped.clamped.any() and clamped.clamped[where].all()
    # History 10 clamped to the 3x3 maximum: 1 away from the bright pixel, 3 next to it.
    assert clamped.trace.color[50, 60, 0] == 1.0
    assert clamped.trace.color[31, 41, 0] == 2.0  # (3 + 1) / 2
    assert clamped.trace.color[30, 40, 0] == 3.0


# ------------------------------------------------------------------ reprojection
def test_reprojecting_a_constant_and_a_ramp_under_a_pure_pan_is_exact_away_from_the_edges():
    eye = np.array([0.0, 1.5, 4.0])
    before = _camera(eye, eye + np.array([0.0, -0.6, -1.0]))
    turn = math.radians(2.0)
    ahead = np.array([-math.sin(turn), -0.6, -math.cos(turn)])
    after = _camera(eye, eye + ahead)
    previous, gbuffer = _plane_gbuffer(before), _plane_gbuffer(after)
    motion = motion_vectors(gbuffer, previous)
    # The previous frame's signal: a constant colour 0.7, and a ramp in the previous screen's x and y.
    h, w = SIZE[1], SIZE[0]
    y, x = np.mgrid[0:h, 0:w] + 0.5
    ramp = np.stack([0.01 * x + 0.02 * y + 0.1, np.full((h, w), 0.7), 0.3 - 0.002 * x], axis=-1)
    first = accumulate(previous, _trace(previous, ramp), None, None)
    # This frame sees nothing (confidence 0): the result is the reprojected history times 1 - w, its colour
    # the history's colour exactly.
    current = _trace(gbuffer, np.zeros(gbuffer.color.shape), 0.0)
    second = accumulate(gbuffer, current, motion, first.history)
    kept = gbuffer.reflective & ~second.reset
    # Only the edge that came into view (and footprints reaching off the floor) starts over: measured 94.6 %
    # of the floor kept.
    assert kept.sum() >= 0.85 * gbuffer.reflective.sum()
    # A constant comes back as itself, up to the float32 rounding of the four bilinear weights' sum.
    np.testing.assert_allclose(second.trace.color[kept][:, 1], 0.7, rtol=ACCUMULATE.constant_reprojection, atol=0)
    # Where the pixel's point was on the previous screen: its world point projected by the previous camera.
    world = after.view_to_world(gbuffer.position.astype(np.float64))
    then = screen_points(before, world)[..., :2]
    expected = np.stack([0.01 * then[..., 0] + 0.02 * then[..., 1] + 0.1, 0.3 - 0.002 * then[..., 0]], axis=-1)
    np.testing.assert_allclose(second.trace.color[kept][:, [0, 2]], expected[kept], rtol=0,
                               atol=ACCUMULATE.ramp_reprojection)
    # The pan moved the image by ~2 degrees: about 3 px at this fov, so the history really was moved.
    assert np.nanmedian(np.abs(motion.vector[kept][:, 0])) > 2.0


def test_age_counts_frames_since_a_point_came_into_view():
    gbuffer, motion = _static()
    age = advance_age(None, None, gbuffer.valid)
    np.testing.assert_array_equal(age, 0)
    for expected in (1, 2, 3):
        age = advance_age(age, motion, gbuffer.valid)
        np.testing.assert_array_equal(age[gbuffer.valid], expected)
    gone = np.zeros_like(motion.disoccluded)
    gone[5:9, 5:9] = True
    age = advance_age(age, Motion(vector=motion.vector, disoccluded=gone), gbuffer.valid)
    assert np.all(age[gone & gbuffer.valid] == 0) and np.all(age[~gone & gbuffer.valid] == 4)


# ------------------------------------------------------------------ metrics
def test_errors_fresh_errors_and_the_accumulated_summary_are_measured_against_the_reference():
    gbuffer, _ = _static()
    h, w = gbuffer.reflective.shape
    reference = np.full((h, w, 3), 0.5, np.float32)
    truth = Truth(reflection=reference * 0, hit=gbuffer.reflective.copy(), hit_position=gbuffer.position,
                  hit_normal=gbuffer.normal, hit_geometric_normal=gbuffer.normal,
                  hit_distance=np.ones((h, w), np.float32), hit_shape=np.zeros((h, w), np.int32),
                  fresnel=reference * 0, composite=reference, glossy=reference, glossy_stderr=reference * 0,
                  lobe_shares=np.zeros((h, w, 5), np.float32))
    age = np.full((h, w), FRESH_FRAMES, np.int32)
    age[:, : w // 2] = 0  # the left half is fresh
    state = FrameState.of(gbuffer, truth, np.zeros((h, w), np.uint8), age=age)
    outcome = np.zeros((h, w), np.uint8)
    frame_layer = np.full((h, w, 3), 0.9, np.float32)  # error 0.4 everywhere
    # Error 0.3 on the fresh pixels, 0.1 on the settled ones.
    acc_layer = np.repeat(np.where(age[..., None] == 0, 0.8, 0.6), 3, axis=-1).astype(np.float32)
    for name, layer, of in (("screen", frame_layer, None), (accumulated_name("screen"), acc_layer, "screen")):
        state.methods[name] = MethodFrame(outcome=outcome, code=outcome, hit=gbuffer.reflective,
                                          hit_world=np.zeros((h, w, 3)), composites={"ssr": layer},
                                          reflections={"ssr": layer}, accumulated_of=of)
    rows = first_frame_metrics(state, frame=1, time=0.0, distance=None)
    reflective = gbuffer.reflective
    fresh = reflective & (age < FRESH_FRAMES)
    plain, accumulated = rows["screen"], rows["screen-accumulated"]
    assert plain.fresh == accumulated.fresh == int(fresh.sum()) > 0
    assert plain.error["ssr"] == pytest.approx(0.4, rel=1e-6)
    assert plain.fresh_error["ssr"] == pytest.approx(0.4, rel=1e-6)
    share = fresh.sum() / reflective.sum()
    assert accumulated.error["ssr"] == pytest.approx(0.3 * share + 0.1 * (1 - share), rel=1e-5)
    assert accumulated.fresh_error["ssr"] == pytest.approx(0.3, rel=1e-5)
    assert accumulated.to_row()["error_ssr"] == accumulated.error["ssr"]
    summary = path_summary(list(rows.values()), distances_matter=False)
    entry = summary["screen-accumulated"]
    assert entry["accumulated_of"] == "screen"
    assert entry["error_ratio"]["ssr"] == pytest.approx(accumulated.error["ssr"] / 0.4, rel=1e-6)
    assert entry["fresh_error_excess"]["ssr"] == pytest.approx(0.3 - 0.4, abs=1e-6)
    assert "accumulated_of" not in summary["screen"]


@pytest.mark.parametrize("options, parameter", [
    ({"alpha": 0.0}, "accumulate_alpha"), ({"alpha": 1.5}, "accumulate_alpha"),
    ({"alpha": float("nan")}, "accumulate_alpha"), ({"alpha": True}, "accumulate_alpha"),
    ({"depth_relative": 0.0}, "accumulate_depth"), ({"depth_relative": float("inf")}, "accumulate_depth"),
    ({"clamp": 1}, "accumulate_clamp"),
])
def test_bad_accumulation_parameters_name_the_parameter(options, parameter):
    with pytest.raises(InputError) as caught:
        AccumulationParams(**options)
    assert caught.value.parameter == parameter and "\n" not in str(caught.value)


@pytest.mark.parametrize("arguments, expected", [
    (["--accumulate"], "--accumulate: accumulates the stochastic glossy trace"),
    (["--glossy", "stochastic", "--accumulate-alpha", "0.2"], "--accumulate-alpha: applies with --accumulate only"),
    (["--glossy", "stochastic", "--accumulate", "--accumulate-alpha", "0"], "--accumulate-alpha 0.0: must be"),
])
def test_cli_bad_accumulation_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, arguments, expected):
    from ssrtruth.cli import main

    out = tmp_path / "out"
    code = main(["path", "atrium", "--frames", "3", "--orbit", "5", "-o", str(out), *arguments])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1 and expected in error[0], error
    assert not out.exists()
