"""Pictures of a report: class maps, error heatmaps, panels and class bar charts.

Pure functions: numpy arrays and metrics in, files (or PNG bytes) out, at the
paths the caller gives (the caller owns atomicity: write to a temporary name,
then rename). Matplotlib is imported inside the functions that plot, with the
non-interactive ``Agg`` backend, so importing this module stays cheap.

Colours come from :func:`ssrtruth.classes.class_color` (one colour per class,
shared with the EXR ``class`` channel's legend); radiance is tone-mapped with
:func:`ssrtruth.images.tonemap` only here, at the edge.
"""

from __future__ import annotations

import io
import math
import os

import numpy as np

from .classes import CLASS_CODES, MISSES, OUTCOME_NAMES, Outcome, class_color
from .images import tonemap
from .metrics import MethodMetrics
from .vocabulary import variant_label

__all__ = ["class_legend_entries", "class_map_image", "save_class_map", "shared_error_scale", "save_error_heatmap",
           "save_panels", "class_bar_chart_png", "format_share", "outcome_label", "ERROR_LABEL", "NOT_REFLECTIVE_NAME",
           "OUTCOME_ORDER"]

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
    return code.astype(np.int64)


def outcome_label(outcome: Outcome) -> str:
    """How legends and tables name an outcome: its name (``"none: budget"``), and
    ``"none: reason not recorded"`` for :attr:`~ssrtruth.classes.Outcome.NONE`."""
    return "none: reason not recorded" if outcome == Outcome.NONE else OUTCOME_NAMES[Outcome(outcome)]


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
    values, counts = np.unique(code, return_counts=True)
    unknown = [int(v) for v in values if int(v) != 0 and int(v) not in CLASS_CODES]
    if unknown:
        raise ValueError(f"class map: unknown class codes {unknown} (see ssrtruth.classes.CLASS_CODES)")
    pairs = sorted(zip(values.tolist(), counts.tolist()), key=lambda pair: _display_rank(pair[0]))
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
        of all the image's pixels (the entries add up to 100 %), the outcome as
        :func:`outcome_label` names it (``"visible / none: budget"``); code 0
        is ``"not reflective (N px, P %)"``, first.
    """
    code = _codes(classes)
    values, counts = _present_codes(code)
    total = code.size
    return [f"{_class_name(int(v))} ({int(n)} px, {format_share(n / total)})" for v, n in zip(values, counts)]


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
    return lut[code]


def _figure_size(width: int, height: int, *, inches: float) -> tuple[float, float]:
    aspect = height / max(width, 1)
    return inches, max(inches * aspect, 1.0)


def save_class_map(path, classes, *, title: str) -> None:
    """Save the class map as a PNG with a legend beside it.

    Parameters
    ----------
    path : str or os.PathLike
        Written exactly there, in PNG format whatever the suffix.
    classes : ClassMap or (H, W) integer array
        Class codes; see :func:`class_legend_entries`.
    title : str
        Figure title.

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
        ax.imshow(_thin(class_map_image(code), _display_stride(w)), interpolation="nearest")
        ax.set_axis_off()
        ax.set_title(title)
        handles = [Patch(facecolor=_rgb01(int(v)), edgecolor="black", linewidth=0.5, label=label)
                   for v, label in zip(values, entries)]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                  title="truth category / SSR outcome (share of image)", fontsize="small",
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
    """Save one row of panels as a PNG: truth | each variant | error heatmap.

    Parameters
    ----------
    path : str or os.PathLike
        Written exactly there, in PNG format whatever the suffix.
    truth : (H, W, 3) float array
        The ground-truth composite (linear radiance).
    variants : dict
        Variant name -> (H, W, 3) float composite, in display order, usually
        ``ssr``, ``ssr+cm``, ``ssr+pccm``.
    error : (H, W) float array
        Reflection error of the *first* variant (e.g. ``layers["error"]["ssr"]``).
    reflective : (H, W) bool array
    exposure : float
        Tone-map exposure shared by every panel (:func:`ssrtruth.images.tonemap`).
    vmax : float
        Top of the error heatmap's scale.
    """
    plt = _pyplot()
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
    vmax = _check_vmax(vmax)
    h, w = error.shape
    pictures = [("truth", truth)] + [(variant_label(k), v) for k, v in variants.items()]
    columns = len(pictures) + 1
    panel = 3.2
    fig, axes = plt.subplots(1, columns, figsize=(panel * columns + 0.8, panel * h / w + 0.8),
                             layout="constrained")
    try:
        for ax, (name, picture) in zip(axes, pictures):
            picture = _thin(np.asarray(picture), _display_stride(w, 400))
            ax.imshow(np.clip(tonemap(picture, exposure=exposure), 0.0, 1.0), interpolation="nearest")
            ax.set_title(name)
            ax.set_xticks([])
            ax.set_yticks([])
        first = next(iter(variants))
        image = _heatmap_axes(axes[-1], error, reflective, vmax)
        axes[-1].set_title(f"error of {variant_label(first)}")
        bar = fig.colorbar(image, ax=axes[-1], extend=_extend(error, reflective, vmax), shrink=0.85)
        bar.set_label("mean |reflection \u2212 truth|, linear;\n99th-percentile scale, brighter saturates",
                      fontsize="small")
        fig.savefig(os.fspath(path), format="png", dpi=100)
    finally:
        plt.close(fig)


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
