"""Temporal metrics: what SSR's flicker, jumps and distance dependence cost against a per-frame truth.

Each frame ``t >= 1`` is compared with frame ``t - 1`` through the exact
motion vectors (:mod:`ssrtruth.temporal.motion`). The *compared pixels* of a
method are the reflective pixels of frame ``t`` that are not disoccluded and
whose reprojected pixel (the previous frame's pixel holding ``centre -
motion``) was reflective too. On them (README, "Temporal metrics", has a
worked example):

- **outcome flip rate**: the share whose SSR outcome (``correct``, ``wrong``,
  ``none: <reason>``) differs from the outcome at the reprojected pixel; the
  *class* flip rate counts a change of category or outcome, and the truth's
  own *category change rate* says how much of that the geometry explains,
  and the *steady flip rate* is the flip rate over the compared pixels whose
  truth category did not change (SSR's own flicker);
- **temporal error** of the composite of each variant: the mean over the
  compared pixels (whose bilinear footprint in the previous frame is
  reflective as well) and the RGB channels of
  ``|(S_t - S'_{t-1}) - (G_t - G'_{t-1})|``, ``S`` the variant's composite,
  ``G`` the truth's, ``'`` the previous frame bilinearly sampled at the
  reprojected point: SSR's frame-to-frame change minus the truth's own,
  linear radiance;
- **hit jump rate**: among compared pixels where SSR hit in both frames and
  the truth's mirror ray hit in both, the share where SSR's hit point, both
  frames' taken to world space and projected by the current camera, moved by
  more than ``jump_pixels`` while the truth's moved by at most that;
- **correct share of visible**, per frame: correct pixels over pixels whose
  truth category is ``visible``; against the camera distance on a dolly path
  it is the distance dependence (:func:`distance_dependence`);
- **error** of each variant, per frame: the mean over the reflective pixels
  and RGB of ``|R - T|``, ``R`` the variant's reflection layer and ``T`` the
  truth's reference (:attr:`ssrtruth.buffers.Truth.reference`: the glossy
  truth on rough pixels), linear radiance, as the report's reflection error;
  the **fresh error** the same over the *fresh* reflective pixels, those whose
  point came into view fewer than
  :data:`~ssrtruth.temporal.accumulate.FRESH_FRAMES` frames ago
  (:func:`~ssrtruth.temporal.accumulate.advance_age`): where an accumulated
  variant lags (its history just started over) or ghosts;
- for an **accumulated** variant (:mod:`ssrtruth.temporal.accumulate`): the
  pixels whose history was reset (and of those, rejected by the depth test),
  clamped, and the mean history length.

Totals over a path weigh every frame by its compared pixels.
Layer 2: arrays in, numbers out.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..categories import Category
from ..classes import Outcome
from .motion import Footprint, Motion, reproject_pixels, screen_points

__all__ = ["MethodFrame", "FrameState", "FrameMetrics", "frame_metrics", "first_frame_metrics", "path_summary",
           "distance_dependence", "DEFAULT_JUMP_PIXELS"]

#: Hit jump threshold in pixels: the class map's own tolerance for a correct hit
#: (:attr:`ssrtruth.classes.ErrorTolerance.pixels`), so a jump is a move a class could see.
DEFAULT_JUMP_PIXELS = 2.0


@dataclass(eq=False)
class MethodFrame:
    """What one method's trace of a frame leaves for the next frame's metrics.

    Attributes
    ----------
    outcome, code : (H, W) uint8
        :class:`ssrtruth.classes.ClassMap` outcome and class code.
    hit : (H, W) bool
    hit_world : (H, W, 3) float64
        SSR's hit point in world space (0 without a hit).
    composites : dict of variant -> (H, W, 3) float32
    """

    outcome: np.ndarray
    code: np.ndarray
    hit: np.ndarray
    hit_world: np.ndarray
    composites: dict
    #: variant -> (H, W, 3) float32 reflection layer (the per-frame error; None: not measured)
    reflections: dict | None = None
    #: the per-frame method an accumulated variant accumulates (None: not accumulated)
    accumulated_of: str | None = None
    #: its :class:`ssrtruth.temporal.accumulate.Accumulated` (reset, depth_rejected, clamped, history)
    accumulation: object | None = None


@dataclass(eq=False)
class FrameState:
    """One frame, as the temporal metrics need it."""

    gbuffer: object  # GBuffer
    truth: object    # Truth
    category: np.ndarray  #: (H, W) uint8 truth categories
    truth_hit_world: np.ndarray  #: (H, W, 3) float64
    methods: dict = field(default_factory=dict)  #: method -> MethodFrame
    #: (H, W) int32 frames since each pixel's point came into view (None: no fresh error)
    age: np.ndarray | None = None

    @classmethod
    def of(cls, gbuffer, truth, category, *, age=None) -> "FrameState":
        camera = gbuffer.camera
        return cls(gbuffer=gbuffer, truth=truth, category=category,
                   truth_hit_world=camera.view_to_world(truth.hit_position.astype(np.float64)), age=age)


@dataclass
class FrameMetrics:
    """The metrics of one method on one frame (a row of ``metrics.csv``).

    ``frame`` counts from 1, as the ``frame-NNNN`` folders. Counts are pixels;
    rates are shares of ``compared`` (None on frame 1, or
    with nothing to compare); ``temporal_error`` maps a variant to its
    motion-compensated temporal error (linear radiance, mean over channels),
    ``truth_change`` is the truth composite's own mean absolute change;
    ``error`` and ``fresh_error`` map a variant to its reflection error over
    the reflective and the ``fresh`` pixels; the ``history_*`` counts,
    ``clamped`` and ``mean_history`` describe an accumulated variant (None
    for the others).
    """

    frame: int
    time: float
    method: str
    camera_distance: float | None
    reflective: int
    visible: int
    correct: int
    correct_share_of_visible: float | None
    disoccluded: int = 0
    compared: int = 0
    flips: int = 0
    flip_rate: float | None = None
    class_flips: int = 0
    class_flip_rate: float | None = None
    category_changes: int = 0
    category_change_rate: float | None = None
    steady: int = 0
    steady_flips: int = 0
    steady_flip_rate: float | None = None
    error_pixels: int = 0
    temporal_error: dict = field(default_factory=dict)
    truth_change: float | None = None
    jump_pixels_compared: int = 0
    jumps: int = 0
    hit_jump_rate: float | None = None
    mean_ssr_jump: float | None = None
    mean_truth_jump: float | None = None
    error: dict = field(default_factory=dict)
    fresh: int = 0
    fresh_error: dict = field(default_factory=dict)
    accumulated_of: str | None = None
    history_reset: int | None = None
    history_depth_rejected: int | None = None
    clamped: int | None = None
    mean_history: float | None = None

    def to_row(self) -> dict:
        """A flat dict: ``temporal_error``, ``error`` and ``fresh_error`` spread into ``<name>_<variant>``
        columns."""
        row = asdict(self)
        for name in ("temporal_error", "error", "fresh_error"):
            for variant, value in row.pop(name).items():
                row[f"{name}_{variant.replace('+', '_')}"] = value
        return row


def _share(count: int, total: int) -> float | None:
    return count / total if total else None


def _mean_error(reflection: np.ndarray, reference: np.ndarray, index: np.ndarray) -> float | None:
    """Mean over the flat pixels ``index`` and RGB of ``|reflection - reference|`` (None without pixels)."""
    if index.size == 0:
        return None
    mine = np.take(reflection.reshape(-1, 3), index, axis=0).astype(np.float64)
    return float(np.abs(mine - reference).mean())


def first_frame_metrics(state: FrameState, *, frame: int, time: float, distance: float | None) -> dict:
    """Per method: the single-frame figures (no previous frame)."""
    from .accumulate import FRESH_FRAMES

    out = {}
    reflective = state.gbuffer.reflective
    visible = reflective & (state.category == Category.VISIBLE)
    reflective_index = np.flatnonzero(reflective)
    fresh_index = (np.flatnonzero(reflective & (state.age < FRESH_FRAMES)) if state.age is not None
                   else np.zeros(0, np.int64))
    reference = None
    for method, current in state.methods.items():
        # Of the visible pixels: a second layer makes occluded pixels correct too (class 41), not of this share.
        correct = int(np.count_nonzero(visible & (current.outcome == Outcome.CORRECT)))
        metrics = FrameMetrics(frame=frame, time=time, method=method, camera_distance=distance,
                               reflective=int(reflective.sum()), visible=int(visible.sum()), correct=correct,
                               correct_share_of_visible=_share(correct, int(visible.sum())))
        if current.reflections is not None:
            if reference is None:  # the truth at the reflective pixels, once for every method
                truth = np.asarray(state.truth.reference).reshape(-1, 3)
                reference = np.take(truth, reflective_index, axis=0).astype(np.float64)
                fresh_reference = np.take(truth, fresh_index, axis=0).astype(np.float64)
            metrics.error = {variant: _mean_error(layer, reference, reflective_index)
                             for variant, layer in current.reflections.items()}
            if state.age is not None:
                metrics.fresh = int(fresh_index.size)
                metrics.fresh_error = {variant: _mean_error(layer, fresh_reference, fresh_index)
                                       for variant, layer in current.reflections.items()}
        metrics.accumulated_of = current.accumulated_of
        accumulation = current.accumulation
        if accumulation is not None:
            metrics.history_reset = int(np.count_nonzero(accumulation.reset & reflective))
            metrics.history_depth_rejected = int(np.count_nonzero(accumulation.depth_rejected & reflective))
            metrics.clamped = int(np.count_nonzero(accumulation.clamped & reflective))
            lengths = accumulation.history.length[reflective]
            metrics.mean_history = float(lengths.mean()) if lengths.size else None
        out[method] = metrics
    return out


def frame_metrics(current: FrameState, previous: FrameState, motion: Motion, *, frame: int, time: float,
                  distance: float | None, jump_pixels: float = DEFAULT_JUMP_PIXELS) -> dict:
    """The metrics of every method of ``current`` against ``previous`` (see the module's docstring).

    Computed on the compared pixels only (compact arrays; one :class:`~ssrtruth.temporal.motion.Footprint`
    shared by every image of the frame).

    Returns
    -------
    dict of method -> FrameMetrics
    """
    out = first_frame_metrics(current, frame=frame, time=time, distance=distance)
    camera = current.gbuffer.camera
    height, width = current.gbuffer.reflective.shape
    points = reproject_pixels(motion).reshape(-1, 2)
    reflective = current.gbuffer.reflective.ravel()
    candidates = np.flatnonzero(reflective & ~motion.disoccluded.ravel() & np.isfinite(points).all(axis=1))
    p = points[candidates]
    on_screen = (p[:, 0] >= 0) & (p[:, 0] < width) & (p[:, 1] >= 0) & (p[:, 1] < height)
    candidates, p = candidates[on_screen], p[on_screen]
    footprint = Footprint.of(p, width, height)
    keep = footprint.nearest_of(previous.gbuffer.reflective)
    index = candidates[keep]  # the compared pixels, flat indices of the current frame
    footprint = Footprint.of(p[keep], width, height)
    n = int(index.size)
    disoccluded = int(np.count_nonzero(reflective & motion.disoccluded.ravel()))

    def now(image):
        return image.reshape(-1, image.shape[2])[index] if image.ndim == 3 else image.ravel()[index]

    same_category = footprint.nearest_of(previous.category) == now(current.category)
    category_changes = int(n - np.count_nonzero(same_category))
    steady = n - category_changes
    # The bilinear footprint must lie on reflective pixels (the composite elsewhere is another surface's).
    error_mask = footprint.complete(previous.gbuffer.reflective)
    error_footprint = footprint.subset(error_mask)
    error_index = index[error_mask]

    def now_error(image):
        return image.reshape(-1, image.shape[2])[error_index]

    truth_delta = now_error(current.truth.composite) - error_footprint.bilinear(previous.truth.composite)
    truth_change = float(np.abs(truth_delta).mean(dtype=np.float64)) if error_mask.any() else None
    # Both hits projected by the current camera: how far the hit point moved on today's screen.
    both_truth = now(current.truth.hit) & footprint.nearest_of(previous.truth.hit)
    truth_jump = np.linalg.norm(screen_points(camera, now(current.truth_hit_world))[:, :2]
                                - screen_points(camera, footprint.nearest_of(previous.truth_hit_world))[:, :2],
                                axis=-1)
    for method, mine in current.methods.items():
        before = previous.methods[method]
        metrics = out[method]
        flipped = footprint.nearest_of(before.outcome) != now(mine.outcome)
        flips = int(np.count_nonzero(flipped))
        steady_flips = int(np.count_nonzero(flipped & same_category))
        class_flips = int(np.count_nonzero(footprint.nearest_of(before.code) != now(mine.code)))
        errors = {}
        for variant, composite in mine.composites.items():
            delta = now_error(composite) - error_footprint.bilinear(before.composites[variant])
            errors[variant] = float(np.abs(delta - truth_delta).mean(dtype=np.float64)) if error_mask.any() else None
        both = both_truth & now(mine.hit) & footprint.nearest_of(before.hit)
        ssr_jump = np.linalg.norm(screen_points(camera, now(mine.hit_world))[:, :2]
                                  - screen_points(camera, footprint.nearest_of(before.hit_world))[:, :2], axis=-1)
        jumps = int(np.count_nonzero(both & (ssr_jump > jump_pixels) & (truth_jump <= jump_pixels)))
        m = int(both.sum())
        metrics.disoccluded = disoccluded
        metrics.compared = n
        metrics.flips, metrics.flip_rate = flips, _share(flips, n)
        metrics.class_flips, metrics.class_flip_rate = class_flips, _share(class_flips, n)
        metrics.category_changes, metrics.category_change_rate = category_changes, _share(category_changes, n)
        metrics.steady, metrics.steady_flips = steady, steady_flips
        metrics.steady_flip_rate = _share(steady_flips, steady)
        metrics.error_pixels = int(error_mask.sum())
        metrics.temporal_error = errors
        metrics.truth_change = truth_change
        metrics.jump_pixels_compared = m
        metrics.jumps, metrics.hit_jump_rate = jumps, _share(jumps, m)
        metrics.mean_ssr_jump = float(ssr_jump[both].mean()) if m else None
        metrics.mean_truth_jump = float(truth_jump[both].mean()) if m else None
    return out


def distance_dependence(distances, shares) -> dict:
    """How the correct share of visible pixels changes with the camera distance.

    Returns
    -------
    dict
        ``spearman``: the rank correlation of share and distance over the
        frames, ties at their average rank (None with fewer than 3 frames or
        a constant series of either);
        ``monotone``: ``"increasing"``, ``"decreasing"``, ``"constant"`` or
        ``"no"``, the shares in order of distance; ``points``: the
        (distance, share) pairs sorted by distance.
    """
    # By distance alone (a stable sort): frames at one distance keep their order along the path.
    pairs = sorted(((float(d), float(s)) for d, s in zip(distances, shares)
                    if d is not None and s is not None and np.isfinite(d)), key=lambda pair: pair[0])
    out = {"points": pairs, "spearman": None, "monotone": "no"}
    if len(pairs) < 2:
        return out
    values = np.array([s for _, s in pairs])
    steps = np.diff(values)
    if np.all(steps == 0):
        out["monotone"] = "constant"
    elif np.all(steps >= 0):
        out["monotone"] = "increasing"
    elif np.all(steps <= 0):
        out["monotone"] = "decreasing"
    if len(pairs) >= 3 and np.ptp(values) > 0 and np.ptp([d for d, _ in pairs]) > 0:
        from scipy.stats import spearmanr  # tied values get their average rank

        out["spearman"] = float(spearmanr([d for d, _ in pairs], values).statistic)
    return out


def path_summary(rows: list, *, distances_matter: bool) -> dict:
    """Per method, the path's totals: pixel-weighted rates and errors over frames 2 .. N.

    Parameters
    ----------
    rows : list of FrameMetrics
    distances_matter : bool
        Add :func:`distance_dependence` (dolly paths).
    """
    summary = {}
    for method in dict.fromkeys(r.method for r in rows):
        mine = [r for r in rows if r.method == method]
        later = [r for r in mine if r.frame > 1]
        compared = sum(r.compared for r in later)
        jumps_compared = sum(r.jump_pixels_compared for r in later)
        error_pixels = sum(r.error_pixels for r in later)
        variants = list(dict.fromkeys(v for r in later for v in r.temporal_error))
        temporal = {}
        for variant in variants:
            weighted = [(r.temporal_error[variant], r.error_pixels) for r in later
                        if r.temporal_error.get(variant) is not None]
            total = sum(w for _, w in weighted)
            temporal[variant] = sum(v * w for v, w in weighted) / total if total else None
        visible = sum(r.visible for r in mine)
        entry = {
            "frames": len(mine),
            "compared": compared,
            "flip_rate": _share(sum(r.flips for r in later), compared),
            "class_flip_rate": _share(sum(r.class_flips for r in later), compared),
            "category_change_rate": _share(sum(r.category_changes for r in later), compared),
            "steady_flip_rate": _share(sum(r.steady_flips for r in later), sum(r.steady for r in later)),
            "temporal_error": temporal,
            "error_pixels": error_pixels,
            "hit_jump_rate": _share(sum(r.jumps for r in later), jumps_compared),
            "jump_pixels_compared": jumps_compared,
            "correct_share_of_visible": _share(sum(r.correct for r in mine), visible),
        }
        if distances_matter:
            entry["distance_dependence"] = distance_dependence([r.camera_distance for r in mine],
                                                               [r.correct_share_of_visible for r in mine])
        entry["error"] = _weighted(mine, "error", "reflective")
        entry["fresh"] = sum(r.fresh for r in mine)
        entry["fresh_error"] = _weighted(mine, "fresh_error", "fresh")
        of = next((r.accumulated_of for r in mine if r.accumulated_of is not None), None)
        if of is not None:
            reflective = sum(r.reflective for r in later)
            entry["accumulated_of"] = of
            entry["history_reset_rate"] = _share(sum(r.history_reset or 0 for r in later), reflective)
            entry["depth_rejected_rate"] = _share(sum(r.history_depth_rejected or 0 for r in later), reflective)
            entry["clamped_rate"] = _share(sum(r.clamped or 0 for r in later), reflective)
            weighted = [(r.mean_history, r.reflective) for r in mine if r.mean_history is not None]
            total = sum(w for _, w in weighted)
            entry["mean_history"] = sum(v * w for v, w in weighted) / total if total else None
        summary[method] = entry
    # An accumulated variant against the per-frame trace it accumulates: error ratio and the lag (fresh pixels).
    for entry in summary.values():
        base = summary.get(entry.get("accumulated_of"))
        if base is None:
            continue
        entry["error_ratio"] = {variant: _ratio(value, base["error"].get(variant))
                                for variant, value in entry["error"].items()}
        entry["fresh_error_excess"] = {variant: _difference(value, base["fresh_error"].get(variant))
                                       for variant, value in entry["fresh_error"].items()}
        entry["temporal_error_ratio"] = {variant: _ratio(value, base["temporal_error"].get(variant))
                                         for variant, value in entry["temporal_error"].items()}
    return summary


def _weighted(rows: list, name: str, pixels: str) -> dict:
    """Variant -> the frames' ``name`` dicts averaged with the weights ``pixels`` (a count field)."""
    out = {}
    for variant in dict.fromkeys(v for r in rows for v in getattr(r, name)):
        weighted = [(getattr(r, name)[variant], getattr(r, pixels)) for r in rows
                    if getattr(r, name).get(variant) is not None]
        total = sum(w for _, w in weighted)
        out[variant] = sum(v * w for v, w in weighted) / total if total else None
    return out


def _ratio(value, base):
    return None if value is None or not base else value / base


def _difference(value, base):
    return None if value is None or base is None else value - base
