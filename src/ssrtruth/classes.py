"""SSR's outcome on every reflective pixel, and the class it makes with the
truth's category (:mod:`ssrtruth.categories`): the pair, its stable code and
its colour.

Every reflective pixel gets the truth's category (escaped, offscreen,
backface, occluded, visible) and SSR's outcome (correct, wrong, none); the
class is the pair (``docs/ARCHITECTURE.md``, "Failure classes").
:mod:`ssrtruth.errors` measures the reflection error per class.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import IntEnum

import numpy as np

from .buffers import GBuffer, Trace, Truth
from .categories import CATEGORY_COLORS, Category, CategoryTolerance, truth_categories
from .exceptions import InputError

__all__ = ["Outcome", "ErrorTolerance", "ClassMap", "classify", "class_code", "CLASS_CODES", "class_color",
           "OUTCOME_NAMES", "CATEGORY_NAMES"]


class Outcome(IntEnum):
    """SSR's outcome on a reflective pixel (stable codes)."""

    NONE = 0     #: no hit
    CORRECT = 1  #: its hit agrees with the truth's hit (pixels, depth, and the surface faces the same way)
    WRONG = 2    #: it reports a hit that does not agree: thickness / false intersection


CATEGORY_NAMES = {c: c.name.lower() for c in Category if c != Category.NOT_REFLECTIVE}
OUTCOME_NAMES = {o: o.name.lower() for o in Outcome}


def class_code(category, outcome):
    """Stable class code ``10 * category + outcome`` (0 for non-reflective pixels).

    11 escaped/correct is impossible; e.g. 41 = occluded & correct, 52 = visible & wrong.
    """
    return np.where(np.asarray(category) == Category.NOT_REFLECTIVE, 0,
                    10 * np.asarray(category, dtype=np.int32) + np.asarray(outcome, dtype=np.int32))


#: Every class code with its (category, outcome) names.
CLASS_CODES = {int(10 * c + o): (CATEGORY_NAMES[c], OUTCOME_NAMES[o]) for c in CATEGORY_NAMES for o in Outcome}


def class_color(code: int) -> tuple[int, int, int]:
    """One sRGB colour per class: the category's colour, full for correct, darkened
    for none, mixed with red for wrong; grey for non-reflective pixels."""
    if code == 0:
        return CATEGORY_COLORS[Category.NOT_REFLECTIVE]
    base = np.array(CATEGORY_COLORS[Category(code // 10)], dtype=np.float64)
    outcome = Outcome(code % 10)
    if outcome == Outcome.NONE:
        base = base * 0.45
    elif outcome == Outcome.WRONG:
        base = base * 0.4 + np.array([255.0, 0.0, 40.0]) * 0.6
    return tuple(int(round(v)) for v in base)


@dataclass(frozen=True)
class ErrorTolerance:
    """When an SSR hit counts as the truth's hit.

    Attributes
    ----------
    pixels : float
        Largest screen distance in pixels between SSR's hit point and the
        projection of the truth's hit. Default 2 (a one-pixel march lands
        within a pixel of the true crossing; one more for the bisection's
        last interval and silhouettes).
    depth_relative : float
        Largest difference of linear depth between the two hits, as a fraction
        of the truth's. Default 0.05.
    normal_cosine : float
        Smallest cosine between the G-buffer normal at SSR's hit pixel and the
        truth's hit normal: the surface SSR fetched must face the same way
        (on a thin slab the near side lies within the depth tolerance of the
        far side, or an edge face next to the hit). Default 0.5 (60 degrees).
    category : CategoryTolerance
        How the truth's categories are decided.
    """

    pixels: float = 2.0
    depth_relative: float = 0.05
    normal_cosine: float = 0.5
    category: CategoryTolerance = field(default_factory=CategoryTolerance)

    def __post_init__(self):
        if not self.pixels > 0:
            raise InputError(f"tolerance pixels {self.pixels}: must be > 0")
        if not 0 < self.depth_relative < 1:
            raise InputError(f"tolerance depth_relative {self.depth_relative}: must be in (0, 1)")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(eq=False)
class ClassMap:
    """Per-pixel classes. All (H, W) uint8; ``code`` as :func:`class_code`."""

    category: np.ndarray
    outcome: np.ndarray
    code: np.ndarray


def _check_same_view(gbuffer: GBuffer, truth: Truth, trace: Trace) -> None:
    shape = gbuffer.reflective.shape
    for name, value in (("truth", truth.hit), ("trace", trace.hit)):
        if value.shape != shape:
            raise InputError(f"{name}: size {value.shape[::-1]} differs from the G-buffer's {shape[::-1]}")


def classify(gbuffer: GBuffer, truth: Truth, trace: Trace, camera=None, *,
             tolerance: ErrorTolerance | None = None) -> ClassMap:
    """The class of every pixel: the truth's category and SSR's outcome.

    Parameters
    ----------
    gbuffer, truth, trace
        Of the same view.
    camera : Camera, optional
        Default: the G-buffer's.
    tolerance : ErrorTolerance, optional
    """
    tolerance = tolerance or ErrorTolerance()
    camera = camera or gbuffer.camera
    _check_same_view(gbuffer, truth, trace)
    category = truth_categories(gbuffer, truth, tolerance=tolerance.category)
    reflective = gbuffer.reflective
    outcome = np.full(category.shape, Outcome.NONE, dtype=np.uint8)
    ssr_hit = trace.hit & reflective
    # Where the truth's hit is on screen, SSR must land on its projection at its depth.
    with np.errstate(invalid="ignore", divide="ignore"):
        projected = camera.view_to_pixel(truth.hit_position.astype(np.float64))
    distance = np.linalg.norm(trace.hit_pixel.astype(np.float64) - projected[..., :2], axis=-1)
    truth_depth = -truth.hit_position[..., 2].astype(np.float64)
    ssr_depth = -trace.hit_position[..., 2].astype(np.float64)
    on_screen = (category != Category.ESCAPED) & (category != Category.OFFSCREEN) & truth.hit
    # The surface SSR fetched must face the same way as the one the truth hit:
    # on a thin slab (a table top) the near side sits within the depth
    # tolerance of the far side, but it is another surface with another colour.
    h, w = reflective.shape
    fetch_row = np.clip(np.floor(np.nan_to_num(trace.hit_pixel[..., 1])), 0, h - 1).astype(np.int64)
    fetch_col = np.clip(np.floor(np.nan_to_num(trace.hit_pixel[..., 0])), 0, w - 1).astype(np.int64)
    same_side = np.sum(gbuffer.normal[fetch_row, fetch_col] * truth.hit_normal, axis=-1) >= tolerance.normal_cosine
    agrees = on_screen & same_side & (distance <= tolerance.pixels) & \
        (np.abs(ssr_depth - truth_depth) <= tolerance.depth_relative * truth_depth)
    outcome[ssr_hit] = Outcome.WRONG
    outcome[ssr_hit & agrees] = Outcome.CORRECT
    outcome[~reflective] = Outcome.NONE
    return ClassMap(category=category, outcome=outcome, code=class_code(category, outcome).astype(np.uint8))
