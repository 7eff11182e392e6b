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
from .categories import Category, CategoryTolerance, truth_categories
from .exceptions import InputError
from .vocabulary import EndReason

__all__ = ["Outcome", "MISSES", "ErrorTolerance", "ClassMap", "classify", "class_code", "CLASS_CODES", "class_color",
           "CLASS_COLORS", "NOT_REFLECTIVE_COLOR", "OUTCOME_NAMES", "CATEGORY_NAMES"]


class Outcome(IntEnum):
    """SSR's outcome on a reflective pixel (stable codes).

    ``none`` (no hit) is split by why the march ended
    (:class:`ssrtruth.vocabulary.EndReason`); plain :attr:`NONE` is a miss
    whose trace records no reason (an imported result without one).
    """

    NONE = 0       #: no hit, reason not recorded
    CORRECT = 1    #: its hit is the truth's hit, where the G-buffer holds it (visible; or occluded, in layer 2)
    WRONG = 2      #: it reports a hit that is not the truth's: thickness / false intersection
    BUDGET = 3     #: no hit: the step budget ran out on screen
    OFFSCREEN = 4  #: no hit: the ray left the screen
    END = 5        #: no hit: the ray reached its maximum distance (or the near plane)
    THICKNESS = 6  #: no hit: it ended behind a surface thicker than the thickness: passed behind everything

    @property
    def is_miss(self) -> bool:
        """No hit (``none``, for whatever reason)."""
        return self not in (Outcome.CORRECT, Outcome.WRONG)


#: The outcomes that are ``none``, by reason, in code order.
MISSES = tuple(o for o in Outcome if o.is_miss)
#: Outcome of a miss by the march's :class:`~ssrtruth.vocabulary.EndReason` code.
_MISS_BY_END_REASON = {int(EndReason.BUDGET): Outcome.BUDGET, int(EndReason.OFFSCREEN): Outcome.OFFSCREEN,
                       int(EndReason.END): Outcome.END, int(EndReason.THICKNESS): Outcome.THICKNESS}

CATEGORY_NAMES = {c: c.name.lower() for c in Category if c != Category.NOT_REFLECTIVE}
#: ``none`` split by reason reads ``none: budget`` ... in tables, legends and report.json.
#: The miss without a recorded reason is ``none: unknown``, so that plain ``none``
#: can name every miss together in the report's totals.
OUTCOME_NAMES = {o: ("none: " + ("unknown" if o == Outcome.NONE else o.name.lower()) if o.is_miss
                     else o.name.lower()) for o in Outcome}


def class_code(category, outcome):
    """Stable class code ``10 * category + outcome`` (0 for non-reflective pixels).

    11 escaped/correct is impossible; e.g. 41 = occluded & correct, 52 = visible & wrong.
    """
    return np.where(np.asarray(category) == Category.NOT_REFLECTIVE, 0,
                    10 * np.asarray(category, dtype=np.int32) + np.asarray(outcome, dtype=np.int32))


#: Every class code with its (category, outcome) names.
CLASS_CODES = {int(10 * c + o): (CATEGORY_NAMES[c], OUTCOME_NAMES[o]) for c in CATEGORY_NAMES for o in Outcome}


def class_color(code: int) -> tuple[int, int, int]:
    """One sRGB colour per class (:data:`CLASS_COLORS`): the hue says SSR's
    outcome, the lightness the truth's category; mid grey for non-reflective
    pixels (code 0)."""
    if code == 0:
        return NOT_REFLECTIVE_COLOR
    return CLASS_COLORS[Category(code // 10)][Outcome(code % 10)]


#: Legend colour of non-reflective pixels (class maps show the dimmed colour image there).
NOT_REFLECTIVE_COLOR = (128, 128, 128)
#: Class colours, truth category -> SSR outcome -> sRGB. Made in CIE LCh(ab): the outcome sets the hue
#: (correct 140 deg green, wrong 25 red, none: budget 85 ochre, none: offscreen 265 blue, none: end 310
#: violet, none: thickness 195 teal, none: unknown 55 brown, each with its own chroma) and the category
#: the lightness L* (escaped 84, offscreen 70, visible 56, occluded 41, backface 28), the chroma reduced
#: until the colour is in the sRGB gamut. Any two classes :func:`classify` can produce (correct only on
#: visible pixels, and occluded ones with a second layer) and mid grey are at least 9.8 CIEDE2000 apart
#: (tests/test_report.py measures it).
CLASS_COLORS = {
    Category.ESCAPED: {Outcome.CORRECT: (139, 230, 134), Outcome.WRONG: (255, 195, 192),
                       Outcome.BUDGET: (255, 202, 70), Outcome.OFFSCREEN: (177, 213, 255),
                       Outcome.END: (227, 198, 255), Outcome.THICKNESS: (45, 232, 230),
                       Outcome.NONE: (243, 201, 179)},
    Category.OFFSCREEN: {Outcome.CORRECT: (100, 191, 98), Outcome.WRONG: (255, 136, 135),
                         Outcome.BUDGET: (212, 164, 24), Outcome.OFFSCREEN: (82, 178, 255),
                         Outcome.END: (196, 151, 248), Outcome.THICKNESS: (0, 191, 189),
                         Outcome.NONE: (202, 163, 142)},
    Category.BACKFACE: {Outcome.CORRECT: (0, 78, 14), Outcome.WRONG: (138, 0, 32), Outcome.BUDGET: (84, 63, 0),
                        Outcome.OFFSCREEN: (0, 70, 111), Outcome.END: (82, 46, 132),
                        Outcome.THICKNESS: (0, 75, 74), Outcome.NONE: (90, 59, 41)},
    Category.OCCLUDED: {Outcome.CORRECT: (0, 113, 25), Outcome.WRONG: (196, 0, 50), Outcome.BUDGET: (122, 92, 0),
                        Outcome.OFFSCREEN: (0, 102, 158), Outcome.END: (117, 77, 166),
                        Outcome.THICKNESS: (0, 109, 108), Outcome.NONE: (123, 89, 70)},
    Category.VISIBLE: {Outcome.CORRECT: (60, 152, 63), Outcome.WRONG: (245, 66, 84), Outcome.BUDGET: (168, 129, 0),
                       Outcome.OFFSCREEN: (0, 141, 217), Outcome.END: (157, 115, 208),
                       Outcome.THICKNESS: (0, 150, 149), Outcome.NONE: (164, 126, 106)},
}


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
    normal_cosine : float
        Smallest cosine between the G-buffer normal at SSR's hit pixel and the
        truth's hit normal: the surface SSR fetched must face the same way
        (on a thin slab the near side lies within the depth tolerance of the
        far side, or an edge face next to the hit). Default 0.5 (60 degrees).
    category : CategoryTolerance
        How the truth's categories are decided; its ``depth_relative`` is
        also the largest relative depth difference between SSR's hit and the
        truth's (one depth tolerance for both decisions).
    """

    pixels: float = 2.0
    normal_cosine: float = 0.5
    category: CategoryTolerance = field(default_factory=CategoryTolerance)

    def __post_init__(self):
        if not self.pixels > 0:
            raise InputError(f"tolerance pixels {self.pixels}: must be > 0")
        if not -1 <= self.normal_cosine <= 1:
            raise InputError(f"tolerance normal_cosine {self.normal_cosine}: must be in [-1, 1]")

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
             tolerance: ErrorTolerance | None = None, categories: np.ndarray | None = None) -> ClassMap:
    """The class of every pixel: the truth's category and SSR's outcome.

    SSR is ``correct`` where the G-buffer holds the answer and its hit
    agrees with the truth's: within ``tolerance.pixels`` of the truth hit's
    projection, at a linear depth within ``tolerance.category.depth_relative``
    of the truth hit's (the tolerance the category uses), on a G-buffer
    surface facing the truth hit's way. Both hits are points on surfaces, so
    their depths are compared directly; a tangent plane extrapolated over two
    pixels would misjudge curved surfaces seen at grazing angles. Any other hit is
    ``wrong``; a miss is ``none``, split by the march's end reason.

    The G-buffer holds the answer where the truth's category is ``visible``
    (a method cannot be right elsewhere) and, for a trace that tested a
    second depth layer (``trace.params.layers == 2``) on a G-buffer that has
    one, also where the category is ``occluded`` and the second layer at SSR's
    hit pixel is the truth's point: valid, at the truth hit's depth within the
    same tolerance and facing its way. That hit is ``occluded`` and
    ``correct`` (class 41): the first layer hides the point and the second
    shows it, as the second layer is for.

    Parameters
    ----------
    gbuffer, truth, trace
        Of the same view.
    camera : Camera, optional
        Default: the G-buffer's.
    tolerance : ErrorTolerance, optional
    categories : (H, W) uint8 array, optional
        :func:`ssrtruth.categories.truth_categories` of the view with
        ``tolerance.category``, where computed already: they do not depend
        on the trace, so the methods of one view can share them.
    """
    tolerance = tolerance or ErrorTolerance()
    camera = camera or gbuffer.camera
    _check_same_view(gbuffer, truth, trace)
    category = truth_categories(gbuffer, truth, tolerance=tolerance.category) if categories is None else categories
    reflective = gbuffer.reflective
    # On the reflective pixels only (compact, row-major): the outcome is NONE elsewhere.
    index = np.flatnonzero(reflective)
    height, width = reflective.shape

    def take(image):
        image = np.asarray(image)
        return np.take(image.reshape(height * width, -1) if image.ndim == 3 else image.ravel(), index, axis=0)

    ssr_hit = take(trace.hit)
    truth_position = take(truth.hit_position)
    ssr_position = take(trace.hit_position)
    hit_pixel = take(trace.hit_pixel)
    # Where the truth's hit is on screen, SSR must land on its projection at its depth.
    with np.errstate(invalid="ignore", divide="ignore"):
        projected = camera.view_to_pixel(truth_position.astype(np.float64))
    distance = np.linalg.norm(hit_pixel.astype(np.float64) - projected[..., :2], axis=-1)
    ssr_depth = -ssr_position[..., 2].astype(np.float64)
    truth_depth = -truth_position[..., 2].astype(np.float64)
    visible = (take(category) == Category.VISIBLE) & take(truth.hit)
    x, y = np.nan_to_num(hit_pixel[..., 0]), np.nan_to_num(hit_pixel[..., 1])
    # The surface SSR fetched must face the same way as the one the truth hit:
    # on a thin slab (a table top) the near side sits within the depth
    # tolerance of the far side, but it is another surface with another colour.
    fetch_row = np.clip(np.floor(y), 0, height - 1).astype(np.int64)
    fetch_col = np.clip(np.floor(x), 0, width - 1).astype(np.int64)
    same_side = np.sum(gbuffer.normal[fetch_row, fetch_col] * take(truth.hit_normal), axis=-1) >= \
        tolerance.normal_cosine
    same_depth = np.abs(ssr_depth - truth_depth) <= tolerance.category.depth_relative * truth_depth
    lands = (distance <= tolerance.pixels) & same_depth
    agrees = visible & same_side & lands
    if getattr(trace.params, "layers", 1) == 2 and gbuffer.has_second_layer:
        # Occluded points the second layer holds at the hit pixel: that layer's surface must be the truth's.
        occluded = (take(category) == Category.OCCLUDED) & take(truth.hit)
        second_depth = gbuffer.second_depth[fetch_row, fetch_col].astype(np.float64)
        held = (gbuffer.second_valid[fetch_row, fetch_col]
                & (np.abs(second_depth - truth_depth) <= tolerance.category.depth_relative * truth_depth)
                & (np.sum(gbuffer.second_normal[fetch_row, fetch_col] * take(truth.hit_normal), axis=-1)
                   >= tolerance.normal_cosine))
        agrees |= occluded & held & lands
    end_reason = take(trace.end_reason)
    reflective_outcome = np.full(index.size, Outcome.NONE, dtype=np.uint8)
    for reason, miss in _MISS_BY_END_REASON.items():
        reflective_outcome[~ssr_hit & (end_reason == reason)] = miss
    reflective_outcome[ssr_hit] = Outcome.WRONG
    reflective_outcome[ssr_hit & agrees] = Outcome.CORRECT
    outcome = np.full(category.shape, Outcome.NONE, dtype=np.uint8)
    outcome.ravel()[index] = reflective_outcome
    return ClassMap(category=category, outcome=outcome, code=class_code(category, outcome).astype(np.uint8))
