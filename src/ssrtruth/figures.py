"""Pictures of a report: class maps, error heatmaps, panels and class bar charts.

Pure functions: numpy arrays and metrics in, files (or PNG bytes) out, at the
paths the caller gives (the caller owns atomicity: write to a temporary name,
then rename). The report's own pictures are arrays at the render's resolution
(:func:`display_image`, :func:`error_image`, :func:`class_overlay_image`,
:func:`panel_row`) encoded by :func:`png_bytes`: no figure, no matplotlib.
The figures with titles, legends and colour bars (:func:`save_class_map`,
:func:`save_error_heatmap`, :func:`class_bar_chart_png`) import matplotlib
inside, with the non-interactive ``Agg`` backend, so importing this module
stays cheap.

Colours come from :func:`ssrtruth.classes.class_color` (one colour per class,
shared with the EXR ``class`` channel's legend); radiance is tone-mapped with
:func:`ssrtruth.images.tonemap` only here, at the edge.
"""

from __future__ import annotations

import functools
import io
import math
import os
import struct
import zlib

import numpy as np

from .classes import CLASS_CODES, MISSES, OUTCOME_NAMES, Outcome, class_color
from .images import srgb_encode, to_uint8
from .metrics import MethodMetrics

__all__ = ["class_legend_entries", "class_legend", "class_map_image", "class_overlay_image", "dimmed_image",
           "display_image", "error_image", "error_scale_colors", "panel_row", "png_bytes", "save_class_map",
           "shared_error_scale", "save_error_heatmap", "save_panels", "class_bar_chart_png", "format_share",
           "outcome_label", "class_name", "ERROR_LABEL", "NOT_REFLECTIVE_NAME", "OUTCOME_ORDER", "PANEL_GAP",
           "LEGEND_TITLE"]

#: Colour-bar label of every error heatmap: what is shown and how the scale was set.
ERROR_LABEL = ("mean |reflection \u2212 truth|, linear radiance\n"
               "scale: 99th percentile of all maps, brighter saturates")
#: Legend name of class code 0.
NOT_REFLECTIVE_NAME = "not reflective"
#: SSR's outcomes in the order legends and tables show them: the hits, each
#: reason of ``none``, then ``none`` without a recorded reason.
OUTCOME_ORDER = (Outcome.CORRECT, Outcome.WRONG, *(o for o in MISSES if o != Outcome.NONE), Outcome.NONE)
#: Colour of non-reflective pixels in heatmaps (masked, neutral).
_MASKED_COLOR = "#d9d9d9"
_MASKED_RGB = (217, 217, 217)
#: White columns between the pictures of a panel row (:func:`panel_row`), pixels.
PANEL_GAP = 8
#: Title of every class legend: what the shares are of.
LEGEND_TITLE = "truth category / SSR outcome (share of reflective pixels)"
#: Linear levels of the display look-up table of :func:`display_image`: fine enough that it rounds to the
#: same 8-bit code as :func:`ssrtruth.images.tonemap` but where a value falls within 1/65535 of a
#: rounding boundary (the sRGB curve's steepest slope, 12.92, moves 0.05 of a code per level).
_DISPLAY_LEVELS = 65536
#: How much of the colour image's contrast a class map keeps under its classes (:func:`dimmed_image`).
_DIM_CONTRAST = 0.35
#: ... around this grey level (8-bit).
_DIM_LEVEL = 150


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _codes(classes) -> np.ndarray:
    """(H, W) integer class codes from a :class:`~ssrtruth.classes.ClassMap` or an array."""
    code = np.asarray(getattr(classes, "code", classes))
    if code.ndim != 2:
        raise ValueError(f"class map: expected an (H, W) array of class codes, got shape {code.shape}")
    return code if code.dtype == np.uint8 else code.astype(np.int64)


def outcome_label(outcome: Outcome) -> str:
    """How legends and tables name an outcome: its name (``"none: budget"``), and
    ``"none: reason not recorded"`` for :attr:`~ssrtruth.classes.Outcome.NONE`."""
    return "none: reason not recorded" if outcome == Outcome.NONE else OUTCOME_NAMES[Outcome(outcome)]


def class_name(code: int) -> str:
    """Legend name of a class code: ``"visible / none: budget"``, ``"not reflective"`` for 0."""
    return _class_name(code)


def _class_name(code: int) -> str:
    if code == 0:
        return NOT_REFLECTIVE_NAME
    return f"{CLASS_CODES[code][0]} / {outcome_label(Outcome(code % 10))}"


def _display_rank(code: int) -> tuple[int, int]:
    """Sort key of class codes: by category, then outcomes in :data:`OUTCOME_ORDER`; code 0 first."""
    return (code // 10, OUTCOME_ORDER.index(Outcome(code % 10))) if code else (0, -1)


def _rgb01(code: int) -> tuple[float, float, float]:
    return tuple(v / 255.0 for v in class_color(code))


def format_share(share: float) -> str:
    """A share in [0, 1] as a percentage with one decimal (``"12.3 %"``), as
    legends and the report's tables write it; tiny non-zero shares read
    ``"<0.1 %"`` instead of rounding to zero."""
    p = 100.0 * share
    if 0 < p < 0.1:
        return "<0.1 %"
    return f"{p:.1f} %"


def _present_codes(code: np.ndarray) -> tuple[list[int], list[int]]:
    """The class codes present and their pixel counts, in display order (:func:`_display_rank`)."""
    if code.size and (code.min() < 0 or code.max() > 255):
        unknown = sorted({int(v) for v in np.unique(code[(code < 0) | (code > 255)])})
        raise ValueError(f"class map: unknown class codes {unknown} (see ssrtruth.classes.CLASS_CODES)")
    counts = np.bincount(code.ravel().astype(np.intp, copy=False), minlength=256)  # a tenth of np.unique's time
    values = np.nonzero(counts)[0]
    unknown = [int(v) for v in values if int(v) != 0 and int(v) not in CLASS_CODES]
    if unknown:
        raise ValueError(f"class map: unknown class codes {unknown} (see ssrtruth.classes.CLASS_CODES)")
    pairs = sorted(((int(v), int(counts[v])) for v in values), key=lambda pair: _display_rank(pair[0]))
    return [v for v, _ in pairs], [n for _, n in pairs]


def class_legend_entries(classes) -> list[str]:
    """Legend lines of a class map, for the classes present only, by category and
    then outcome (:data:`OUTCOME_ORDER`: the reasons of ``none`` one by one).

    Parameters
    ----------
    classes : ClassMap or (H, W) integer array
        A :class:`~ssrtruth.classes.ClassMap` (its ``code`` is used) or the codes
        themselves (``10 * category + outcome``, 0 for non-reflective pixels).

    Returns
    -------
    list of str
        ``"category / outcome (N px, P %)"`` per class present, ``P`` the share
        of the reflective pixels (the report's one denominator: the entries but
        the first add up to 100 %), the outcome as :func:`outcome_label` names
        it (``"visible / none: budget"``); code 0 is ``"not reflective (N px)"``,
        first.
    """
    return [f"{name} ({pixels} px)" if share is None else f"{name} ({pixels} px, {format_share(share)})"
            for _, name, pixels, share in class_legend(classes)]


def class_legend(classes) -> list[tuple[int, str, int, float | None]]:
    """``(code, name, pixels, share)`` of the classes present, in legend order
    (:func:`class_legend_entries`); ``share`` of the reflective pixels, None for
    code 0 (not reflective)."""
    code = _codes(classes)
    values, counts = _present_codes(code)
    reflective = int(np.count_nonzero(code))
    return [(int(v), _class_name(int(v)), int(n), None if v == 0 else n / reflective)
            for v, n in zip(values, counts)]


def class_map_image(classes) -> np.ndarray:
    """The class map as colours of :func:`~ssrtruth.classes.class_color`.

    Parameters
    ----------
    classes : ClassMap or (H, W) integer array

    Returns
    -------
    (H, W, 3) uint8 sRGB array.
    """
    code = _codes(classes)
    _present_codes(code)
    lut = np.zeros((max(CLASS_CODES) + 1, 3), dtype=np.uint8)
    for c in (0, *CLASS_CODES):
        lut[c] = class_color(c)
    return np.take(lut, code, axis=0)


def _figure_size(width: int, height: int, *, inches: float) -> tuple[float, float]:
    aspect = height / max(width, 1)
    return inches, max(inches * aspect, 1.0)


def save_class_map(path, classes, *, title: str, background=None) -> None:
    """Save the class map as a PNG with a legend beside it.

    Parameters
    ----------
    path : str or os.PathLike
        Written exactly there, in PNG format whatever the suffix.
    classes : ClassMap or (H, W) integer array
        Class codes; see :func:`class_legend_entries`.
    title : str
        Figure title.
    background : (H, W, 3) uint8 array, optional
        Shown on the non-reflective pixels (:func:`class_overlay_image`), e.g.
        :func:`dimmed_image` of the composite; default: the legend's grey.

    Notes
    -----
    The legend lists only the classes present (:func:`class_legend_entries`),
    outside the image; pixels are drawn unfiltered (``interpolation="nearest"``).
    """
    plt = _pyplot()
    from matplotlib.patches import Patch

    code = _codes(classes)
    values, _ = _present_codes(code)
    entries = class_legend_entries(code)
    h, w = code.shape
    fig, ax = plt.subplots(figsize=_figure_size(w, h, inches=7.0))
    try:
        picture = class_map_image(code) if background is None else class_overlay_image(code, background)
        ax.imshow(_thin(picture, _display_stride(w)), interpolation="nearest")
        ax.set_axis_off()
        ax.set_title(title)
        handles = [Patch(facecolor=_rgb01(int(v)), edgecolor="black", linewidth=0.5, label=label)
                   for v, label in zip(values, entries)]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                  title=LEGEND_TITLE, fontsize="small",
                  title_fontsize="small", frameon=False)
        fig.savefig(os.fspath(path), format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def _check_error(error, reflective) -> tuple[np.ndarray, np.ndarray]:
    error = np.asarray(error, dtype=np.float64)
    reflective = np.asarray(reflective, dtype=bool)
    if error.ndim != 2:
        raise ValueError(f"error: expected an (H, W) array, got shape {error.shape}")
    if reflective.shape != error.shape:
        raise ValueError(f"reflective mask: shape {reflective.shape} differs from the error's {error.shape}")
    return error, reflective


def shared_error_scale(errors: dict, reflective) -> float:
    """One colour scale for all the error heatmaps of a report.

    Parameters
    ----------
    errors : dict
        Name -> (H, W) float error map (e.g. ``layers["error"]`` of
        :func:`ssrtruth.classes.compare`, possibly of several methods).
    reflective : (H, W) bool array
        Pixels that count.

    Returns
    -------
    float
        The 99th percentile of all the maps' finite values on reflective
        pixels, at least 1e-6 (also when there is none).
    """
    values = []
    for error in errors.values():
        error, mask = _check_error(error, reflective)
        chosen = error[mask]
        values.append(chosen[np.isfinite(chosen)])
    pooled = np.concatenate(values) if values else np.zeros(0)
    level = float(np.percentile(pooled, 99)) if pooled.size else 0.0
    return max(level, 1e-6)


def _display_stride(width: int, pixels: int = 800) -> int:
    """Pixel stride that brings an image near the figure's pixel width: matplotlib
    resamples every image it draws, which dominates the cost of large pictures."""
    return max(1, int(math.ceil(width / pixels)))


def _thin(array: np.ndarray, stride: int) -> np.ndarray:
    return array[::stride, ::stride] if stride > 1 else array


def _heatmap_axes(ax, error: np.ndarray, reflective: np.ndarray, vmax: float):
    """Draw a masked error map on ``ax``; returns the image for a colour bar."""
    plt = _pyplot()
    from matplotlib.colors import Normalize

    cmap = plt.get_cmap("magma").with_extremes(bad=_MASKED_COLOR)
    stride = _display_stride(error.shape[1])
    error, reflective = _thin(error, stride), _thin(reflective, stride)
    masked = np.ma.masked_array(error, mask=~reflective | ~np.isfinite(error))
    image = ax.imshow(masked, cmap=cmap, norm=Normalize(vmin=0.0, vmax=vmax), interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    return image


def _check_vmax(vmax) -> float:
    vmax = float(vmax)
    if not (math.isfinite(vmax) and vmax > 0):
        raise ValueError(f"vmax {vmax}: must be a finite number > 0 (see shared_error_scale)")
    return vmax


def _extend(error: np.ndarray, reflective: np.ndarray, vmax: float) -> str:
    return "max" if reflective.any() and np.nanmax(np.where(reflective, error, 0.0)) > vmax else "neither"


def save_error_heatmap(path, error, reflective, *, vmax: float, title: str) -> None:
    """Save a per-pixel reflection error map with a colour bar as a PNG.

    Parameters
    ----------
    path : str or os.PathLike
        Written exactly there, in PNG format whatever the suffix.
    error : (H, W) float array
        Mean absolute reflection error per pixel (linear radiance).
    reflective : (H, W) bool array
        Non-reflective pixels (and non-finite errors) are masked, light grey.
    vmax : float
        Top of the fixed linear 0..vmax scale (pass one
        :func:`shared_error_scale`, the 99th percentile of all maps, to every
        heatmap of a report, so a few bright pixels do not set it); larger
        errors saturate, and the colour bar then has an arrow. The bar's label
        (:data:`ERROR_LABEL`) says so.
    title : str
    """
    plt = _pyplot()
    error, reflective = _check_error(error, reflective)
    vmax = _check_vmax(vmax)
    h, w = error.shape
    fig, ax = plt.subplots(figsize=_figure_size(w, h, inches=7.0))
    try:
        image = _heatmap_axes(ax, error, reflective, vmax)
        ax.set_title(title)
        bar = fig.colorbar(image, ax=ax, extend=_extend(error, reflective, vmax), shrink=0.9)
        bar.set_label(ERROR_LABEL, fontsize="small")
        # bbox_inches="tight" instead of the constrained layout engine: same
        # picture, a third of the time.
        fig.savefig(os.fspath(path), format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def save_panels(path, *, truth, variants: dict, error, reflective, exposure: float, vmax: float) -> None:
    """Save one row of panels at the render's resolution as a PNG: truth | each
    variant | error heatmap, :data:`PANEL_GAP` white pixels apart (no titles: the
    report's page names them).

    Parameters
    ----------
    path : str or os.PathLike
        Written exactly there, in PNG format whatever the suffix.
    truth : (H, W, 3) float array
        The ground-truth composite (linear radiance).
    variants : dict
        Variant name -> (H, W, 3) float composite, in display order, usually
        ``ssr``, ``ssr+cm``, ``ssr+pccm``, ``ssr+bbr``.
    error : (H, W) float array
        Reflection error of the *first* variant (e.g. ``layers["error"]["ssr"]``).
    reflective : (H, W) bool array
    exposure : float
        Tone-map exposure shared by every panel (:func:`display_image`).
    vmax : float
        Top of the error heatmap's scale (:func:`error_image`).
    """
    truth = np.asarray(truth)
    if truth.ndim != 3 or truth.shape[2] != 3:
        raise ValueError(f"truth: expected an (H, W, 3) composite, got shape {truth.shape}")
    if not variants:
        raise ValueError("variants: at least one composite is needed")
    for name, picture in variants.items():
        if np.shape(picture) != truth.shape:
            raise ValueError(f"variant {name!r}: shape {np.shape(picture)} differs from the truth's {truth.shape}")
    error, reflective = _check_error(error, reflective)
    if error.shape != truth.shape[:2]:
        raise ValueError(f"error: shape {error.shape} differs from the truth's {truth.shape[:2]}")
    row = panel_row([display_image(truth, exposure=exposure),
                     *(display_image(v, exposure=exposure) for v in variants.values()),
                     error_image(error, reflective, vmax=vmax)])
    with open(os.fspath(path), "wb") as handle:
        handle.write(png_bytes(row))


# ------------------------------------------------ pictures as arrays (the report's fast path)

@functools.lru_cache(maxsize=1)
def _display_lut() -> np.ndarray:
    return to_uint8(srgb_encode(np.arange(_DISPLAY_LEVELS) / (_DISPLAY_LEVELS - 1)))


def display_image(radiance, *, exposure: float) -> np.ndarray:
    """Linear radiance as 8-bit display colours, as :func:`ssrtruth.images.tonemap`
    and :func:`~ssrtruth.images.to_uint8` make them (exposure, clip, sRGB), by a
    look-up table: a tenth of the time.

    Parameters
    ----------
    radiance : (H, W, 3) float array
    exposure : float

    Returns
    -------
    (H, W, 3) uint8 array; at most one code from ``to_uint8(tonemap(...))``
    (where a value lies within 1/65535 of a rounding boundary).
    """
    scaled = np.asarray(radiance, dtype=np.float32) * np.float32(exposure)
    np.nan_to_num(scaled, copy=False, nan=0.0, posinf=1.0, neginf=0.0)
    np.clip(scaled, 0.0, 1.0, out=scaled)
    scaled *= np.float32(_DISPLAY_LEVELS - 1)
    scaled += np.float32(0.5)
    return np.take(_display_lut(), scaled.astype(np.uint16))


#: Matplotlib's ``magma`` at its 256 levels, rounded to 8 bits, as hex RGB: the heatmaps' colours without
#: importing matplotlib (a third of a second); tests/test_report.py checks it against matplotlib's.
_MAGMA_HEX = (
    "00000401000501010601010802010902020b02020d03030f03031204041405041606051806051a07061c08071e090720"
    "0a08220b09240c09260d0a290e0b2b100b2d110c2f120d31130d34140e36150e38160f3b180f3d19103f1a10421c1044"
    "1d11471e114920114b21114e22115024125325125527125829115a2a115c2c115f2d11612f1163311165331067341069"
    "36106b38106c390f6e3b0f703d0f713f0f72400f74420f75440f764510774710784910784a10794c117a4e117b4f127b"
    "51127c52137c54137d56147d57157e59157e5a167e5c167f5d177f5f187f601880621980641a80651a80671b80681c81"
    "6a1c816b1d816d1d816e1e81701f81721f817320817521817621817822817922827b23827c23827e2482802582812581"
    "8326818426818627818827818928818b29818c29818e2a81902a81912b81932b80942c80962c80982d80992d809b2e7f"
    "9c2e7f9e2f7fa02f7fa1307ea3307ea5317ea6317da8327daa337dab337cad347cae347bb0357bb2357bb3367ab5367a"
    "b73779b83779ba3878bc3978bd3977bf3a77c03a76c23b75c43c75c53c74c73d73c83e73ca3e72cc3f71cd4071cf4070"
    "d0416fd2426fd3436ed5446dd6456cd8456cd9466bdb476adc4869de4968df4a68e04c67e24d66e34e65e44f64e55064"
    "e75263e85362e95462ea5661eb5760ec5860ed5a5fee5b5eef5d5ef05f5ef1605df2625df2645cf3655cf4675cf4695c"
    "f56b5cf66c5cf66e5cf7705cf7725cf8745cf8765cf9785df9795df97b5dfa7d5efa7f5efa815ffb835ffb8560fb8761"
    "fc8961fc8a62fc8c63fc8e64fc9065fd9266fd9467fd9668fd9869fd9a6afd9b6bfe9d6cfe9f6dfea16efea36ffea571"
    "fea772fea973feaa74feac76feae77feb078feb27afeb47bfeb67cfeb77efeb97ffebb81febd82febf84fec185fec287"
    "fec488fec68afec88cfeca8dfecc8ffecd90fecf92fed194fed395fed597fed799fed89afdda9cfddc9efddea0fde0a1"
    "fde2a3fde3a5fde5a7fde7a9fde9aafdebacfcecaefceeb0fcf0b2fcf2b4fcf4b6fcf6b8fcf7b9fcf9bbfcfbbdfcfdbf"
)


@functools.lru_cache(maxsize=1)
def _magma() -> np.ndarray:
    return np.frombuffer(bytes.fromhex("".join(_MAGMA_HEX)), np.uint8).reshape(256, 3)


def error_image(error, reflective, *, vmax: float) -> np.ndarray:
    """A reflection error map coloured with matplotlib's ``magma`` on the fixed
    linear scale 0..``vmax`` (larger errors saturate), at the map's resolution.

    Parameters
    ----------
    error : (H, W) float array
        Mean absolute reflection error per pixel (linear radiance).
    reflective : (H, W) bool array
        Non-reflective pixels (and non-finite errors) are light grey (217, 217, 217).
    vmax : float
        Top of the scale: one :func:`shared_error_scale` for every map of a report.

    Returns
    -------
    (H, W, 3) uint8 sRGB array; the colour of a value ``e`` is entry
    ``round(255 * clip(e / vmax, 0, 1))`` of the 256-entry colormap
    (:func:`error_scale_colors`).
    """
    error = np.asarray(error, dtype=np.float32)
    reflective = np.asarray(reflective, dtype=bool)
    if error.ndim != 2:
        raise ValueError(f"error: expected an (H, W) array, got shape {error.shape}")
    if reflective.shape != error.shape:
        raise ValueError(f"reflective mask: shape {reflective.shape} differs from the error's {error.shape}")
    vmax = _check_vmax(vmax)
    scaled = error * np.float32(255.0 / vmax)
    np.clip(scaled, 0.0, 255.0, out=scaled)
    scaled += np.float32(0.5)
    with np.errstate(invalid="ignore"):
        level = scaled.astype(np.uint16)
    level[~(reflective & np.isfinite(error))] = 256  # the grey entry
    return np.take(_heat_lut(), level, axis=0)  # a third of lut[level]'s time


@functools.lru_cache(maxsize=1)
def _heat_lut() -> np.ndarray:
    """The 256 magma colours, and the grey of masked pixels as entry 256."""
    return np.concatenate([_magma(), np.array([_MASKED_RGB], np.uint8)])


def error_scale_colors(count: int = 256) -> list[str]:
    """``#rrggbb`` of the error colormap at ``count`` evenly spaced levels from 0 to ``vmax``
    (256: every entry :func:`error_image` uses): the page's colour bar."""
    lut = _magma()[np.rint(np.linspace(0, 255, count)).astype(int)]
    return [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in lut.tolist()]


def dimmed_image(display: np.ndarray) -> np.ndarray:
    """An 8-bit colour image with its contrast cut to :data:`_DIM_CONTRAST` around a light grey:
    what a class map shows under its classes, so they stand out. (H, W, 3) uint8 in and out."""
    display = np.asarray(display, dtype=np.float32)
    return np.rint(display * _DIM_CONTRAST + _DIM_LEVEL * (1.0 - _DIM_CONTRAST)).astype(np.uint8)


def class_overlay_image(classes, background: np.ndarray) -> np.ndarray:
    """The class map over a colour image: class colours (:func:`~ssrtruth.classes.class_color`)
    on reflective pixels, ``background`` (e.g. :func:`dimmed_image` of the composite) elsewhere.

    Parameters
    ----------
    classes : ClassMap or (H, W) integer array
    background : (H, W, 3) uint8 array

    Returns
    -------
    (H, W, 3) uint8 sRGB array.
    """
    code = _codes(classes)
    background = np.asarray(background)
    if background.shape != code.shape + (3,):
        raise ValueError(f"background: shape {background.shape} differs from the class map's {code.shape + (3,)}")
    out = class_map_image(code)
    keep = code == 0
    out[keep] = background[keep]
    return out


def panel_row(pictures) -> np.ndarray:
    """(H, W, 3) uint8 pictures side by side, :data:`PANEL_GAP` white columns apart:
    picture ``k`` starts at column ``k * (W + PANEL_GAP)``."""
    pictures = [np.asarray(p, dtype=np.uint8) for p in pictures]
    if not pictures or any(p.shape != pictures[0].shape or p.ndim != 3 for p in pictures):
        raise ValueError("panel row: expected one or more (H, W, 3) pictures of one size")
    h, w, _ = pictures[0].shape
    out = np.full((h, len(pictures) * (w + PANEL_GAP) - PANEL_GAP, 3), 255, dtype=np.uint8)
    for k, picture in enumerate(pictures):
        out[:, k * (w + PANEL_GAP):k * (w + PANEL_GAP) + w] = picture
    return out


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bytes(image: np.ndarray) -> bytes:
    """An 8-bit grey or RGB image as PNG bytes, fast: every row with the PNG "up" filter
    (one vectorised difference) and zlib level 1.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 array

    Returns
    -------
    bytes
        A PNG file (any decoder reads it). Pillow's encoder at level 1 takes about 2.5 times as
        long for the same size (it tries five filters per row: measured on a 1280 x 720 composite,
        0.10 s against 0.04 s), and zlib here lets go of the GIL, so pictures encode in parallel.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise ValueError(f"image: expected an (H, W) or (H, W, 3) uint8 array, got {image.dtype} {image.shape}")
    h, w = image.shape[:2]
    if not (h and w):
        raise ValueError(f"image: size {w} x {h}: must be at least 1 x 1")
    rows = image.reshape(h, -1)
    filtered = np.empty((h, rows.shape[1] + 1), dtype=np.uint8)
    filtered[:, 0] = 2  # filter type "up": each byte minus the byte above it (mod 256)
    filtered[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])
    header = struct.pack(">IIBBBBB", w, h, 8, 2 if image.ndim == 3 else 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(filtered.tobytes(), 1))
            + _chunk(b"IEND", b""))


def _class_shares(metrics: MethodMetrics | dict | None) -> dict:
    """Class code -> share of reflective pixels from ``metrics["confusion"]``."""
    if isinstance(metrics, MethodMetrics):
        metrics = metrics.to_dict()
    if not metrics or not metrics.get("confusion"):
        return {}
    confusion = metrics["confusion"]
    total = (metrics.get("counts") or {}).get("reflective")
    if not total:
        total = sum(int(n or 0) for row in confusion.values() for n in row.values())
    out = {}
    for code, (category, outcome) in CLASS_CODES.items():
        count = (confusion.get(category) or {}).get(outcome) or 0
        out[code] = count / total if total else 0.0
    return out


def class_bar_chart_png(metrics_by_method: dict) -> bytes:
    """Stacked bars, one per method, of the shares of reflective pixels per class.

    Parameters
    ----------
    metrics_by_method : dict
        Method name -> :class:`~ssrtruth.metrics.MethodMetrics` of
        :func:`ssrtruth.classes.compare`, or its ``to_dict()`` as in
        ``report.json`` (uses ``confusion`` and ``counts["reflective"]``); a
        method whose metrics are None gets an empty bar.

    Returns
    -------
    bytes
        A PNG image. Classes with no pixel under any method are left out of
        the bars and the legend.
    """
    plt = _pyplot()
    from matplotlib.ticker import PercentFormatter

    methods = list(metrics_by_method)
    shares = {m: _class_shares(metrics_by_method[m]) for m in methods}
    codes = [c for c in sorted(CLASS_CODES, key=_display_rank) if any(shares[m].get(c, 0.0) > 0 for m in methods)]
    fig, ax = plt.subplots(figsize=(2.0 + 1.3 * max(len(methods), 1), 4.5))
    try:
        x = np.arange(len(methods))
        bottom = np.zeros(len(methods))
        for code in codes:
            heights = np.array([shares[m].get(code, 0.0) for m in methods])
            ax.bar(x, heights, bottom=bottom, width=0.6, color=_rgb01(code), edgecolor="white", linewidth=0.5,
                   label=_class_name(code))
            bottom += heights
        ax.set_xticks(x, methods)
        ax.set_xlim(-0.6, max(len(methods), 1) - 0.4)
        ax.set_ylim(0, 1)
        ax.yaxis.set_major_formatter(PercentFormatter(1.0))
        ax.set_ylabel("share of reflective pixels")
        ax.set_xlabel("SSR method")
        ax.set_title("classes per method")
        if codes:
            handles, labels = ax.get_legend_handles_labels()
            ax.legend(handles[::-1], labels[::-1], loc="upper left", bbox_to_anchor=(1.02, 1.0),
                      borderaxespad=0.0, fontsize="small", frameon=False,
                      title="truth category / SSR outcome", title_fontsize="small")
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    finally:
        plt.close(fig)
    return buffer.getvalue()
