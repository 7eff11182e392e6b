"""The truthful numbers of the error module on a hand-made view whose answers are known:
the oracles, the noise floor, the display transform, masked PSNR and ``none`` by reason.

Numpy only (no Mitsuba, no Dr.Jit): a 16 x 12 wall 5 m in front of the camera,
two shapes (left and right half), its bottom four rows reflective, each of
their mirror hits put on a chosen wall pixel by hand.

Tolerances: values computed here in float64 from the same float32 buffers
agree with the module's to ``REL`` (float64 sums of a few hundred values;
measured differences below 1e-12); equalities that are exact by construction
(oracle errors of 0, pixel counts) are tested exactly.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ssrtruth import errors
from ssrtruth.buffers import Cubemap, GBuffer, Trace, Truth
from ssrtruth.camera import Camera
from ssrtruth.classes import MISSES, OUTCOME_NAMES
from ssrtruth.images import tonemap
from ssrtruth.metrics import NONE_TOTAL, MethodMetrics
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import EndReason

W, H = 16, 12
#: Relative tolerance of float64 recomputations (see the module docstring).
REL = 1e-9
#: The reflective rows, and the G-buffer rows their mirror hits land on.
REFLECTIVE_ROWS = range(8, 12)
EXPOSURE = 0.8


def make_view(seed: int = 0):
    """G-buffer and truth of the wall; each reflective pixel's hit kind by column:

    - columns 0-5: visible, the hit on the wall pixel 7 rows up (truth = its colour: oracle error 0);
    - column 6: visible, the hit on pixel (row - 7, 7) (shape 0) but the truth is the colour of
      (row - 7, 8) and the hit's shape is 1: the 3 x 3 oracle finds the neighbour, the nearest does not;
    - column 7: visible, the hit on pixel (row - 7, 7) with shape 5 (no pixel has it): the 3 x 3
      oracle falls back to the nearest;
    - columns 8-11: escaped; columns 12-15: off-screen (behind the camera).
    """
    rng = np.random.default_rng(seed)
    camera = Camera(W, H, 60.0, 0.1, 100.0, np.eye(4))
    directions = camera.view_ray_directions()
    position = directions * (5.0 / -directions[..., 2:3])
    cols = np.broadcast_to(np.arange(W), (H, W))
    zeros3 = np.zeros((H, W, 3), np.float32)
    reflective = np.zeros((H, W), bool)
    reflective[list(REFLECTIVE_ROWS)] = True
    gbuffer = GBuffer(camera=camera, color=rng.uniform(0.0, 3.0, (H, W, 3)).astype(np.float32),
                      position=position.astype(np.float32), normal=np.broadcast_to([0, 0, 1], (H, W, 3)).astype(
                          np.float32), depth=camera.window_depth(position[..., 2]).astype(np.float32),
                      linear_depth=np.full((H, W), 5.0, np.float32), albedo=zeros3, reflective=reflective,
                      roughness=np.zeros((H, W), np.float32), r0=np.full((H, W, 3), 0.04, np.float32),
                      shape_id=(cols >= 8).astype(np.int32), valid=np.ones((H, W), bool))
    truth = Truth(reflection=zeros3.copy(), hit=np.zeros((H, W), bool), hit_position=zeros3.copy(),
                  hit_normal=zeros3.copy(), hit_geometric_normal=zeros3.copy(),
                  hit_distance=np.full((H, W), np.inf, np.float32), hit_shape=np.full((H, W), -1, np.int32),
                  fresnel=np.full((H, W, 3), 0.25, np.float32), composite=zeros3.copy())
    for row in REFLECTIVE_ROWS:
        for col in range(W):
            if col >= 8:
                if col >= 12:
                    truth.hit[row, col] = True
                    truth.hit_position[row, col] = (0.0, 0.0, 3.0)  # behind the camera
                    truth.hit_geometric_normal[row, col] = (0.0, 0.0, 1.0)
                truth.reflection[row, col] = rng.uniform(0.0, 3.0, 3)
                continue
            target = (row - 7, 7 if col >= 6 else col)
            truth.hit[row, col] = True
            truth.hit_position[row, col] = gbuffer.position[target]
            truth.hit_normal[row, col] = truth.hit_geometric_normal[row, col] = (0.0, 0.0, 1.0)
            truth.hit_shape[row, col] = gbuffer.shape_id[target]
            truth.reflection[row, col] = gbuffer.color[target]
        truth.hit_shape[row, 6] = 1
        truth.reflection[row, 6] = gbuffer.color[row - 7, 8]
        truth.hit_shape[row, 7] = 5
    f = truth.fresnel
    truth.composite = np.where(reflective[..., None], (1 - f) * gbuffer.color + f * truth.reflection,
                               gbuffer.color).astype(np.float32)
    return gbuffer, truth


def make_trace(gbuffer, reasons):
    """No hit anywhere; ``reasons`` (H, W) EndReason codes on the reflective pixels."""
    zeros3 = np.zeros((H, W, 3), np.float32)
    return Trace(method="screen", params=SSRParams().resolved(gbuffer.camera), hit=np.zeros((H, W), bool),
                 hit_pixel=np.full((H, W, 2), np.nan, np.float32), hit_position=zeros3,
                 march_steps=np.ones((H, W), np.int32), refine_steps=np.zeros((H, W), np.int32), color=zeros3,
                 confidence=np.zeros((H, W), np.float32),
                 end_reason=np.where(gbuffer.reflective, reasons, EndReason.NOT_TRACED).astype(np.int32))


#: Every reason a march ends without a hit, and NOT_TRACED for a miss without a recorded reason.
REASONS = (EndReason.BUDGET, EndReason.OFFSCREEN, EndReason.END, EndReason.THICKNESS, EndReason.NOT_TRACED)


def make_reasons():
    """The reasons in turn along the image's diagonals."""
    return np.array(REASONS)[(np.arange(H)[:, None] + np.arange(W)[None, :]) % len(REASONS)]


@pytest.fixture(scope="module")
def compared():
    gbuffer, truth = make_view()
    cubemap = Cubemap(faces=np.full((6, 2, 2, 3), 0.5, np.float32), probe=np.zeros(3), proxy_min=-np.ones(3) * 10,
                      proxy_max=np.ones(3) * 10)
    metrics, classes, layers = errors.compare(gbuffer, truth, make_trace(gbuffer, make_reasons()), cubemap,
                                              exposure=EXPOSURE, perceptual=False)
    return gbuffer, truth, metrics, classes, layers


def columns(*cols):
    mask = np.zeros((H, W), bool)
    mask[list(REFLECTIVE_ROWS), min(cols):max(cols) + 1] = True
    return mask


# ----------------------------------------------------------------- the oracles

def test_oracle_is_the_colour_at_the_hits_own_pixel():
    gbuffer, truth = make_view()
    nearest = errors.oracle_reflection(gbuffer, truth)
    assert np.array_equal(nearest.defined, columns(0, 7))
    exact = columns(0, 5)
    assert np.array_equal(nearest.reflection[exact], truth.reflection[exact])  # error exactly 0
    rows = np.arange(H)[:, None].repeat(W, 1)
    assert np.array_equal(nearest.row[exact], rows[exact] - 7)
    # Column 6: the hit's pixel shows shape 0, not the truth's shape-1 colour.
    assert np.all(nearest.reflection[columns(6)] == gbuffer.color[1:5, 7])
    assert np.all(nearest.reflection[~nearest.defined] == 0)


def test_oracle_3x3_finds_the_neighbour_of_the_hits_shape():
    gbuffer, truth = make_view()
    nearest = errors.oracle_reflection(gbuffer, truth)
    wide = errors.oracle_reflection(gbuffer, truth, neighbourhood=3)
    assert np.array_equal(wide.defined, nearest.defined)
    picked = columns(6)
    assert np.array_equal(wide.reflection[picked], truth.reflection[picked])  # the neighbour at column 8
    assert np.all(wide.col[picked] == 8) and np.all(nearest.col[picked] == 7)
    assert np.all(errors.pixel_error(nearest.reflection, truth.reflection)[picked] > 0)
    # Column 7: no pixel has shape 5: the nearest pixel.
    assert np.array_equal(wide.reflection[columns(7)], nearest.reflection[columns(7)])
    # Columns 0-5: the centre is exact, and wins.
    assert np.array_equal(wide.reflection[columns(0, 5)], truth.reflection[columns(0, 5)])


def test_oracle_rejects_bad_arguments():
    gbuffer, truth = make_view()
    with pytest.raises(ValueError, match="neighbourhood 2: must be 1 or 3"):
        errors.oracle_reflection(gbuffer, truth, neighbourhood=2)
    with pytest.raises(ValueError, match=r"mask: shape \(12, 15\), expected \(12, 16\)"):
        errors.oracle_reflection(gbuffer, truth, mask=np.ones((H, W - 1), bool))


def test_oracle_rows_of_the_report(compared):
    gbuffer, truth, metrics, _, _ = compared
    oracle, wide = metrics.reflection_error["oracle"], metrics.reflection_error["oracle-3x3"]
    # Defined on the 4 x 8 visible pixels only; escaped and off-screen have no oracle.
    assert oracle.all.pixels == wide.all.pixels == 32 == metrics.counts.category["visible"]
    for category in ("escaped", "offscreen"):
        assert metrics.counts.category[category] == 16
        for stats in (oracle.category[category], wide.category[category]):
            assert stats.pixels == 0 and stats.mae is None and stats.display_mae is None
        assert all(cell.pixels == 0 for cell in oracle.cells[category].values())
    expected = float(np.abs(gbuffer.color[1:5, 7].astype(np.float64) - truth.reflection[columns(6)]).mean())
    assert oracle.category["visible"].mae == pytest.approx(expected / 8, rel=REL)  # one column of eight
    assert wide.category["visible"].mae == pytest.approx(0.0, abs=1e-12)
    assert wide.category["visible"].psnr is None  # no error at all
    assert sum(cell.pixels for cell in oracle.cells["visible"].values()) == 32


# ----------------------------------------------------------------- none by reason

def test_none_by_reason_adds_up_to_the_misses(compared):
    gbuffer, _, metrics, classes, _ = compared
    reflective = int(gbuffer.reflective.sum())
    misses = [OUTCOME_NAMES[o] for o in MISSES]
    outcome = metrics.counts.outcome
    assert sum(outcome[name] for name in OUTCOME_NAMES.values()) == reflective
    assert outcome[NONE_TOTAL] == sum(outcome[name] for name in misses) == reflective  # SSR hit nothing
    assert outcome["correct"] == outcome["wrong"] == 0
    for reason, name in ((EndReason.BUDGET, "none: budget"), (EndReason.NOT_TRACED, "none: unknown")):
        assert outcome[name] == int(np.sum(gbuffer.reflective & (make_reasons() == reason)))
    assert metrics.shares.outcome[NONE_TOTAL] == pytest.approx(1.0)
    for name, row in metrics.confusion.items():
        assert set(row) == set(OUTCOME_NAMES.values())
        assert sum(row.values()) == metrics.counts.category[name]
    for name in misses:
        assert sum(row[name] for row in metrics.confusion.values()) == outcome[name]
    assert set(np.unique(classes.outcome[gbuffer.reflective])) == {int(o) for o in MISSES}
    assert metrics.correct_share_of_visible == 0.0 and metrics.wrong_share == 0.0


# ----------------------------------------------------------------- display transform, Fresnel, PSNR

def test_display_and_fresnel_errors_equal_a_direct_computation(compared):
    _, truth, metrics, _, layers = compared
    assert metrics.display_transform.to_dict() == {"exposure": EXPOSURE, "encoding": "sRGB", "clip": [0.0, 1.0]}
    for variant in ("ssr", "ssr+pccm"):
        for category, mask in (("visible", columns(0, 7)), ("escaped", columns(8, 11))):
            stats = metrics.reflection_error[variant].category[category]
            reflection = layers["reflection"][variant][mask]
            shown = np.abs(tonemap(reflection, exposure=EXPOSURE) - tonemap(truth.reflection[mask], exposure=EXPOSURE))
            assert stats.display_mae == pytest.approx(shown.mean(), rel=REL)
            shown = np.abs(tonemap(layers["composite"][variant][mask], exposure=EXPOSURE)
                           - tonemap(truth.composite[mask], exposure=EXPOSURE))
            assert stats.display_composite_mae == pytest.approx(shown.mean(), rel=REL)
            difference = np.abs(reflection.astype(np.float64) - truth.reflection[mask])
            assert stats.fresnel_mae == pytest.approx((truth.fresnel[mask] * difference).mean(), rel=REL)
            assert stats.mae == pytest.approx(difference.mean(), rel=REL)
    cell = metrics.reflection_error["oracle-3x3"].cells["visible"]
    assert all(stats.display_mae == 0.0 for stats in cell.values() if stats.pixels)


def test_composite_psnr_is_over_the_reflective_pixels(compared):
    from skimage.metrics import peak_signal_noise_ratio

    gbuffer, truth, metrics, _, layers = compared
    reflective = gbuffer.reflective
    reference = tonemap(truth.composite, exposure=EXPOSURE)
    for variant, image in metrics.composite.items():
        test = tonemap(layers["composite"][variant], exposure=EXPOSURE)
        masked = peak_signal_noise_ratio(reference[reflective], test[reflective], data_range=1.0)
        assert image.psnr == pytest.approx(masked, rel=REL)
        # The whole frame would read higher: two thirds of it are equal.
        assert peak_signal_noise_ratio(reference, test, data_range=1.0) > image.psnr + 4.0
        assert image.ssim is None and image.flip is None  # perceptual=False


# ----------------------------------------------------------------- noise floor

def test_noise_floor_is_the_mean_absolute_normal_deviate():
    gbuffer, truth = make_view()
    truth.reflection_stderr = np.full((H, W, 3), 0.3, np.float32)
    gbuffer.color_stderr = np.zeros((H, W, 3), np.float32)
    gbuffer.color_stderr[1:5] = 0.4  # the rows the hits land on
    floor = errors.noise_floor(gbuffer, truth, errors.oracle_reflection(gbuffer, truth))
    scale = math.sqrt(2.0 / math.pi)
    assert np.allclose(floor[columns(0, 7)], 0.5 * scale, rtol=1e-6)  # sqrt(0.3^2 + 0.4^2)
    assert np.allclose(floor[columns(8, 15)], 0.3 * scale, rtol=1e-6)  # the truth's own noise: no oracle
    assert np.all(floor[~gbuffer.reflective] == 0)


def test_noise_floor_per_category_and_unknown_where_nan():
    gbuffer, truth = make_view()
    truth.reflection_stderr = np.full((H, W, 3), 0.3, np.float32)
    truth.reflection_stderr[8, 8] = np.nan  # one escaped pixel with a single sample
    cubemap = Cubemap(faces=np.zeros((6, 2, 2, 3), np.float32), probe=np.zeros(3), proxy_min=-np.ones(3),
                      proxy_max=np.ones(3))
    metrics, _, _ = errors.compare(gbuffer, truth, make_trace(gbuffer, make_reasons()), cubemap, perceptual=False)
    scale = math.sqrt(2.0 / math.pi)
    floor = metrics.noise_floor
    assert floor.category["visible"] == pytest.approx(0.3 * scale, rel=1e-6)
    assert floor.category["offscreen"] == pytest.approx(0.3 * scale, rel=1e-6)
    assert floor.category["escaped"] is None and floor.all is None
    assert floor.category["occluded"] is None  # no pixels
    assert floor.cells["visible"]["none: budget"] == pytest.approx(0.3 * scale, rel=1e-6)


def test_method_metrics_round_trip_with_the_new_fields(compared):
    metrics = compared[2]
    data = json.loads(json.dumps(metrics.to_dict(), allow_nan=False))
    assert MethodMetrics.from_dict(data) == metrics
    assert list(data["reflection_error"])[-2:] == list(errors.ORACLES)
    assert list(data["counts"]["outcome"])[-1] == NONE_TOTAL
    assert data["noise_floor"]["category"]["visible"] == 0.0  # deterministic shading
    del data["reflection_error"]["oracle"]["all"]["display_mae"]
    with pytest.raises(ValueError, match="error statistics: missing 'display_mae'"):
        MethodMetrics.from_dict(data)
