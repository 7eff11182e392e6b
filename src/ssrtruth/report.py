"""Pictures and the HTML page of a report: class maps, error heatmaps, panels,
class bar charts, and one self-contained HTML file that shows it all.

Pure functions: numpy arrays and metric dicts in, files (or PNG bytes) out, at
the paths the caller gives (the caller owns atomicity: write to a temporary
name, then rename). Matplotlib is imported inside the functions that plot, with
the non-interactive ``Agg`` backend, so importing this module stays cheap.

Colours come from :func:`ssrtruth.errors.class_color` (one colour per class,
shared with the EXR ``class`` channel's legend); radiance is tone-mapped with
:func:`ssrtruth.images.tonemap` only here, at the edge.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os
from numbers import Real

import numpy as np

from .errors import CATEGORY_NAMES, CLASS_CODES, OUTCOME_NAMES, class_color
from .images import tonemap
from .vocabulary import FALLBACK_VARIANTS, VARIANTS, variant_label

__all__ = ["ScoredView", "build_report", "class_legend_entries", "class_map_image", "save_class_map", "shared_error_scale",
           "save_error_heatmap", "save_panels", "class_bar_chart_png", "scene_summary", "write_html",
           "variant_label", "ERROR_LABEL", "NOT_REFLECTIVE_NAME", "MISSING", "GLOSSY_TRUTH_NOTE"]

#: Colour-bar label of every error heatmap.
ERROR_LABEL = "mean |reflection \u2212 truth| (linear radiance)"
#: Legend name of class code 0.
NOT_REFLECTIVE_NAME = "not reflective"
#: What a missing value (None, NaN) renders as.
MISSING = "\u2013"
#: Colour of non-reflective pixels in heatmaps (masked, neutral).
_MASKED_COLOR = "#d9d9d9"
_DEGREE = "\u00b0"
#: What the truth is on glossy surfaces, said on every report page with reflective surfaces.
GLOSSY_TRUTH_NOTE = ("The truth stays the exact mirror ray r = d \u2212 2 (n\u00b7d) n on every reflective "
                     "pixel, glossy ones included: a glossy surface's roughness is recorded (the BSDF's alpha) "
                     "but its blur is not integrated, neither in the truth nor in SSR, so both are compared "
                     "as perfect mirrors there.")
#: At most this many shapes are listed in the reflective-surfaces table.
_SHAPES_LISTED = 12


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _codes(classes) -> np.ndarray:
    """(H, W) integer class codes from a :class:`~ssrtruth.errors.ClassMap` or an array."""
    code = np.asarray(getattr(classes, "code", classes))
    if code.ndim != 2:
        raise ValueError(f"class map: expected an (H, W) array of class codes, got shape {code.shape}")
    return code.astype(np.int64)


def _class_name(code: int) -> str:
    if code == 0:
        return NOT_REFLECTIVE_NAME
    category, outcome = CLASS_CODES[code]
    return f"{category} / {outcome}"


def _rgb01(code: int) -> tuple[float, float, float]:
    return tuple(v / 255.0 for v in class_color(code))


def _percent(share: float) -> str:
    """A share in [0, 1] as a percentage; tiny non-zero shares are not rounded to zero."""
    p = 100.0 * share
    if 0 < p < 0.1:
        return "<0.1 %"
    return f"{p:.1f} %"


def _present_codes(code: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    values, counts = np.unique(code, return_counts=True)
    unknown = [int(v) for v in values if int(v) != 0 and int(v) not in CLASS_CODES]
    if unknown:
        raise ValueError(f"class map: unknown class codes {unknown} (see ssrtruth.errors.CLASS_CODES)")
    return values, counts


def class_legend_entries(classes) -> list[str]:
    """Legend lines of a class map, for the classes present only, by class code.

    Parameters
    ----------
    classes : ClassMap or (H, W) integer array
        A :class:`~ssrtruth.errors.ClassMap` (its ``code`` is used) or the codes
        themselves (``10 * category + outcome``, 0 for non-reflective pixels).

    Returns
    -------
    list of str
        ``"category / outcome (N px, P %)"`` per class present, ``P`` the share
        of all the image's pixels (the entries add up to 100 %); code 0 is
        ``"not reflective (N px, P %)"``.
    """
    code = _codes(classes)
    values, counts = _present_codes(code)
    total = code.size
    return [f"{_class_name(int(v))} ({int(n)} px, {_percent(n / total)})" for v, n in zip(values, counts)]


def class_map_image(classes) -> np.ndarray:
    """The class map as colours of :func:`~ssrtruth.errors.class_color`.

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
        :func:`ssrtruth.errors.compare`, possibly of several methods).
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
        Top of the fixed 0..vmax scale (pass one :func:`shared_error_scale`
        to every heatmap of a report); larger errors saturate, and the colour
        bar then has an arrow.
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
        bar.set_label(ERROR_LABEL)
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
        bar.set_label("mean |reflection \u2212 truth|", fontsize="small")
        fig.savefig(os.fspath(path), format="png", dpi=100)
    finally:
        plt.close(fig)


def _class_shares(metrics: dict | None) -> dict:
    """Class code -> share of reflective pixels from ``metrics["confusion"]``."""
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
        Method name -> metrics of :func:`ssrtruth.errors.compare` (uses
        ``confusion`` and ``counts["reflective"]``); a method whose metrics are
        None gets an empty bar.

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
    codes = [c for c in sorted(CLASS_CODES) if any(shares[m].get(c, 0.0) > 0 for m in methods)]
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


# ---------------------------------------------------------------- scene

def scene_summary(gbuffer, metadata: dict | None = None) -> dict:
    """What a report says about the scene besides the metrics.

    Parameters
    ----------
    gbuffer : GBuffer
        Its ``reflective``, ``roughness``, ``shape_id`` and ``shape_names``.
    metadata : dict, optional
        The ground truth's metadata (:func:`ssrtruth.outputs.ground_truth_metadata`):
        its ``defaults`` (what the loader chose because the file did not say)
        and ``mirror`` are passed on.

    Returns
    -------
    dict
        ``defaults`` (list of str, when the metadata has them), ``mirror``
        (list of str) and ``roughness``: ``reflective`` (pixels), ``mirror``
        and ``glossy`` (pixels with roughness 0 and > 0), ``glossy_share``
        (of reflective pixels, None without any), ``min`` / ``median`` /
        ``max`` (alpha over glossy pixels, None without any) and ``shapes``
        (the reflective shapes in view by pixels: ``shape``, ``pixels``,
        ``roughness``; at most 12).
    """
    reflective = np.asarray(gbuffer.reflective, dtype=bool)
    roughness = np.asarray(gbuffer.roughness, dtype=np.float64)
    glossy = reflective & (roughness > 0)
    values = roughness[glossy]
    total = int(np.count_nonzero(reflective))
    ids, counts = np.unique(np.asarray(gbuffer.shape_id)[reflective], return_counts=True)
    names = list(gbuffer.shape_names or ())
    shapes = []
    for shape, count in sorted(zip(ids.tolist(), counts.tolist()), key=lambda item: -item[1])[:_SHAPES_LISTED]:
        mask = reflective & (np.asarray(gbuffer.shape_id) == shape)
        shapes.append({"shape": names[shape] if 0 <= shape < len(names) else str(shape), "pixels": int(count),
                       "roughness": float(np.median(roughness[mask]))})
    summary = {
        "mirror": list((metadata or {}).get("mirror") or []),
        "roughness": {
            "reflective": total, "mirror": total - int(values.size), "glossy": int(values.size),
            "glossy_share": values.size / total if total else None,
            "min": float(values.min()) if values.size else None,
            "median": float(np.median(values)) if values.size else None,
            "max": float(values.max()) if values.size else None,
            "shapes": shapes,
        },
    }
    if metadata is not None and "defaults" in metadata:
        summary["defaults"] = [str(line) for line in metadata.get("defaults") or []]
    return summary


# ---------------------------------------------------------------- HTML

_MIME_SIGNATURES = ((b"\x89PNG\r\n\x1a\n", "image/png"), (b"\xff\xd8\xff", "image/jpeg"),
                    (b"GIF87a", "image/gif"), (b"GIF89a", "image/gif"))


def _data_uri(data: bytes, what: str) -> str:
    for signature, mime in _MIME_SIGNATURES:
        if data.startswith(signature):
            return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"
    raise ValueError(f"image {what!r}: not a PNG, JPEG or GIF file")


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and not math.isfinite(value))


def _text(value) -> str:
    """Any value as escaped text; None -> an en dash."""
    if _missing(value):
        return MISSING
    if isinstance(value, float):
        return html.escape(f"{value:.6g}")
    return html.escape(str(value))


def _number(value, fmt: str, suffix: str = "") -> str:
    if _missing(value) or not isinstance(value, Real):
        return MISSING if _missing(value) else html.escape(str(value))
    return html.escape(format(value, fmt) + suffix)


def _share(value) -> str:
    if _missing(value) or not isinstance(value, Real):
        return _text(value)
    return html.escape(_percent(float(value)))


def _seconds(value) -> str:
    if _missing(value) or not isinstance(value, Real):
        return _text(value)
    value = float(value)
    return html.escape(f"{value * 1e3:.3g} ms" if abs(value) < 1 else f"{value:.3g} s")


def _get(mapping, *keys):
    """``mapping[k0][k1]...`` or None where anything on the way is missing."""
    for key in keys:
        if not isinstance(mapping, dict):
            return None
        mapping = mapping.get(key)
    return mapping


def _table(header: list[str], rows: list[list[str]], *, caption: str | None = None, css: str = "") -> str:
    """An HTML table of already escaped cells; the first column is a row header."""
    out = [f'<table class="{css}">' if css else "<table>"]
    if caption:
        out.append(f"<caption>{html.escape(caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{h}</th>" for h in header) + "</tr></thead><tbody>")
    for row in rows:
        out.append("<tr>" + f'<th scope="row">{row[0]}</th>' + "".join(f"<td>{c}</td>" for c in row[1:]) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _header_section(report: dict) -> str:
    size = report.get("size")
    if isinstance(size, (list, tuple)) and len(size) == 2:
        size_text = f"{_text(size[0])} \u00d7 {_text(size[1])} px"
    else:
        size_text = _text(size)
    camera = report.get("camera") or {}
    if not isinstance(camera, dict):
        camera = {}
    versions = report.get("versions")
    if isinstance(versions, dict) and versions:
        versions_text = ", ".join(f"{html.escape(str(k))} {_text(v)}" for k, v in versions.items())
    else:
        versions_text = MISSING if isinstance(versions, dict) else _text(versions)
    rows = [
        ["scene", _text(report.get("scene"))],
        ["view", _text(report.get("view"))],
        ["size", size_text],
        ["camera", f"vertical fov {_number(camera.get('fov_y'), '.4g', _DEGREE)}, "
                   f"near {_number(camera.get('near'), '.4g')}, far {_number(camera.get('far'), '.4g')}"],
        ["versions", versions_text],
        ["created", _text(report.get("created"))],
    ]
    body = "\n".join(f'<tr><th scope="row">{k}</th><td>{v}</td></tr>' for k, v in rows)
    return (f"<header><h1>ssrtruth report: {_text(report.get('scene'))}</h1>\n"
            f'<table class="meta"><tbody>\n{body}\n</tbody></table></header>')


def _scene_section(report: dict) -> str:
    """The loader's defaults and the reflective surfaces' roughness, where the report has them."""
    has_defaults, roughness = "defaults" in report, report.get("roughness")
    if not has_defaults and not isinstance(roughness, dict) and "gbuffer_source" not in report:
        return ""
    out = ['<section class="scene"><h2>Scene</h2>']
    source = report.get("gbuffer_source")
    if isinstance(source, dict):
        out.append(f"<p class=\"note\">G-buffer traced by SSR: the rasterizer's ({_text(source.get('renderer', ''))}, "
                   f"{_text(source.get('depth_bits', ''))}-bit depth; {_text(source.get('note', ''))}).</p>")
    if has_defaults:
        defaults = report.get("defaults") or []
        out.append("<h3>Loader defaults</h3>")
        if defaults:
            out.append("<p>What the loader chose because the scene file does not say:</p>")
            out.append("<ul class=\"defaults\">" + "".join(f"<li>{_text(line)}</li>" for line in defaults) + "</ul>")
        else:
            out.append("<p>None: the scene file states its camera, lights and materials.</p>")
    mirror = report.get("mirror")
    if isinstance(mirror, (list, tuple)) and mirror:
        out.append(f"<p>Perfect mirrors by override: {', '.join(_text(m) for m in mirror)}.</p>")
    if isinstance(roughness, dict):
        total = roughness.get("reflective")
        glossy, mirrors = roughness.get("glossy"), roughness.get("mirror")
        share = roughness.get("glossy_share")
        mirror_share = None if _missing(share) or not isinstance(share, Real) else 1.0 - float(share)
        rows = [["reflective pixels", _text(total)],
                ["mirror (roughness 0)", f'{_text(mirrors)} <span class="share">({_share(mirror_share)})</span>'],
                ["glossy (roughness &gt; 0)", f'{_text(glossy)} <span class="share">({_share(share)})</span>'],
                ["glossy roughness \u03b1 min / median / max",
                 " / ".join(_number(roughness.get(k), ".3g") for k in ("min", "median", "max"))]]
        out.append(_table(["reflective surfaces", "value"], rows, caption="Reflective surfaces and roughness",
                          css="summary"))
        shapes = roughness.get("shapes") or []
        if shapes:
            rows = []
            for entry in shapes:
                entry = entry if isinstance(entry, dict) else {}
                alpha = entry.get("roughness")
                kind = MISSING if not isinstance(alpha, Real) else ("glossy" if alpha > 0 else "mirror")
                pixels = entry.get("pixels")
                part = pixels / total if isinstance(pixels, Real) and isinstance(total, Real) and total else None
                rows.append([_text(entry.get("shape")), f'{_text(pixels)} <span class="share">({_share(part)})</span>',
                             _number(alpha, ".3g"), html.escape(kind)])
            out.append(_table(["shape", "pixels (share of reflective)", "roughness \u03b1", "lobe"], rows,
                              caption="Reflective shapes in view", css="numbers"))
        emphasis = ' class="note glossy"' if isinstance(glossy, Real) and glossy > 0 else ' class="note"'
        out.append(f"<p{emphasis}>{html.escape(GLOSSY_TRUTH_NOTE)}</p>")
    out.append("</section>")
    return "\n".join(out)


def _variants(metrics: dict) -> list[str]:
    present = set(metrics.get("reflection_error") or {}) | set(metrics.get("composite") or {})
    return [v for v in VARIANTS if v in present] + sorted(present - set(VARIANTS))


def _parameters_line(metrics: dict) -> str:
    parts = []
    params = metrics.get("params")
    if isinstance(params, dict):
        parts.append(", ".join(f"{html.escape(str(k))} = {_text(v)}" for k, v in params.items()))
    for key in ("blend", "blur"):
        if key in metrics:
            parts.append(f"{key} = {_text(metrics[key])}")
    tolerance = metrics.get("tolerance")
    if isinstance(tolerance, dict):
        flat = []
        for k, v in tolerance.items():
            if isinstance(v, dict):
                flat += [f"{html.escape(str(k))}.{html.escape(str(k2))} = {_text(v2)}" for k2, v2 in v.items()]
            else:
                flat.append(f"{html.escape(str(k))} = {_text(v)}")
        parts.append("tolerance: " + ", ".join(flat))
    return f'<p class="params">{"; ".join(parts)}</p>' if parts else ""


def _method_section(method: str, metrics: dict | None) -> str:
    title = f'<section class="method"><h2>Method: {html.escape(str(method))}</h2>'
    if not isinstance(metrics, dict):
        return title + f"<p>No metrics ({MISSING}).</p></section>"
    out = [title, _parameters_line(metrics)]
    total = _get(metrics, "counts", "reflective")

    out.append(_table(["summary", "value"], [
        ["reflective pixels", _text(total)],
        ["correct share of visible", _share(metrics.get("correct_share_of_visible"))],
        ["wrong share (of reflective)", _share(metrics.get("wrong_share"))],
        ["steps mean / p99", f"{_number(_get(metrics, 'steps', 'mean'), '.1f')} / "
                             f"{_number(_get(metrics, 'steps', 'p99'), '.1f')}"],
        ["seconds (trace)", _seconds(metrics.get("seconds"))],
    ], caption="Summary", css="summary"))

    confusion = metrics.get("confusion") or {}
    outcomes = list(OUTCOME_NAMES.values())
    rows = []
    for category in CATEGORY_NAMES.values():
        row_counts = confusion.get(category) or {}
        cells = []
        for outcome in outcomes:
            count = row_counts.get(outcome)
            share = count / total if isinstance(count, Real) and total else None
            cells.append(f'{_text(count)} <span class="share">({_share(share)})</span>')
        row_total = sum(int(row_counts.get(o) or 0) for o in outcomes) if row_counts else None
        share = row_total / total if row_total is not None and total else None
        rows.append([html.escape(category)] + cells +
                    [f'{_text(row_total)} <span class="share">({_share(share)})</span>'])
    column_totals = []
    for outcome in outcomes:
        count = sum(int((confusion.get(c) or {}).get(outcome) or 0) for c in CATEGORY_NAMES.values())
        column_totals.append(f'{count} <span class="share">({_share(count / total if total else None)})</span>')
    rows.append(["all"] + column_totals + [_text(total)])
    out.append(_table(["truth category \\ SSR outcome"] + [html.escape(o) for o in outcomes] + ["all"], rows,
                      caption="Confusion: pixels (share of reflective pixels)", css="confusion"))

    categories = ["all"] + list(CATEGORY_NAMES.values())
    reflection = metrics.get("reflection_error") or {}
    rows = []
    for variant in _variants(metrics):
        entry = reflection.get(variant) or {}
        cells = []
        for category in categories:
            stats = entry.get("all") if category == "all" else _get(entry, "category", category)
            stats = stats or {}
            cells.append(f"{_number(stats.get('mae'), '.4g')} / {_number(stats.get('psnr'), '.1f', ' dB')}")
        rows.append([html.escape(variant_label(variant))] + cells)
    out.append(_table(["variant"] + [html.escape(c) for c in categories], rows,
                      caption="Reflection error per variant and truth category: MAE (linear radiance) / PSNR",
                      css="numbers"))

    recovered = metrics.get("recovered") or {}
    rows = [[html.escape(variant_label(v))] + [_share(_get(recovered, v, c)) for c in categories]
            for v in list(FALLBACK_VARIANTS) + sorted(set(recovered) - set(FALLBACK_VARIANTS)) if v in recovered]
    out.append(_table(["fallback"] + [html.escape(c) for c in categories], rows,
                      caption="Recovered: share of SSR-alone's absolute reflection error each fallback removes "
                              "(negative: it adds error)", css="numbers"))

    composite = metrics.get("composite") or {}
    rows = [[html.escape(variant_label(v)),
             _number(_get(composite, v, "psnr"), ".2f", " dB"),
             _number(_get(composite, v, "ssim"), ".4f"),
             _number(_get(composite, v, "flip"), ".4f")] for v in _variants(metrics)]
    out.append(_table(["variant", "PSNR", "SSIM", "FLIP (lower is better)"], rows,
                      caption="Composite against the truth's composite", css="numbers"))
    out.append("</section>")
    return "\n".join(out)


def _comparison_section(screen: dict, view: dict) -> str:
    """The thesis's screen-space vs view-space comparison, measured."""
    def diff(a, b, kind):
        if _missing(a) or _missing(b) or not isinstance(a, Real) or not isinstance(b, Real):
            return MISSING
        d = b - a
        if kind == "share":
            return html.escape(f"{100.0 * d:+.1f} pp")
        if kind == "seconds":
            return html.escape(f"{d * 1e3:+.3g} ms" if abs(d) < 1 else f"{d:+.3g} s")
        return html.escape(format(d, {"steps": "+.1f", "psnr": "+.2f", "flip": "+.4f"}[kind]))

    measures = [
        ("correct share of visible", ("correct_share_of_visible",), "share", "higher"),
        ("wrong share", ("wrong_share",), "share", "lower"),
        ("steps mean", ("steps", "mean"), "steps", "lower"),
        ("steps p99", ("steps", "p99"), "steps", "lower"),
        ("seconds (trace)", ("seconds",), "seconds", "lower"),
        ("composite PSNR, SSR + PCCM (dB)", ("composite", "ssr+pccm", "psnr"), "psnr", "higher"),
        ("composite FLIP, SSR + PCCM", ("composite", "ssr+pccm", "flip"), "flip", "lower"),
    ]
    formats = {"share": _share, "seconds": _seconds, "steps": lambda v: _number(v, ".1f"),
               "psnr": lambda v: _number(v, ".2f"), "flip": lambda v: _number(v, ".4f")}
    rows = []
    for label, keys, kind, better in measures:
        a, b = _get(screen, *keys), _get(view, *keys)
        rows.append([html.escape(label), formats[kind](a), formats[kind](b), diff(a, b, kind), better])
    return ('<section class="comparison"><h2>Screen-space vs view-space sampling</h2>\n' +
            _table(["measure", "screen", "view", "view \u2212 screen", "better"], rows,
                   caption="The thesis's comparison, measured on this view", css="numbers") + "</section>")


_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 1.5em auto;
       max-width: 1200px; padding: 0 1em; color: #222; background: #fff; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.8em 0 1.2em; font-size: 0.9em; }
caption { text-align: left; font-weight: 600; padding-bottom: 0.3em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; }
thead th { background: #f0f0f0; }
tbody th { text-align: left; font-weight: 500; background: #fafafa; }
td { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
table.meta td { text-align: left; white-space: normal; }
.share { color: #666; }
.params { font-size: 0.8em; color: #555; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; margin-top: 0.3em; }
h3 { font-size: 1em; } ul.defaults { font-size: 0.9em; } .note { font-size: 0.9em; }
.note.glossy { border-left: 3px solid #c80; padding-left: 0.6em; }
"""


def write_html(path, report: dict, images: dict) -> None:
    """Write one self-contained HTML page of a report (opens offline).

    Parameters
    ----------
    path : str or os.PathLike
        Written exactly there (UTF-8).
    report : dict
        ``scene``, ``view``, ``size`` ([width, height]), ``camera`` (dict with
        ``fov_y`` in degrees, ``near``, ``far``), ``versions`` (dict),
        ``created`` (ISO date string) and ``methods`` (method -> metrics of
        :func:`ssrtruth.errors.compare`). Any value may be None and renders
        as an en dash. Optional: ``defaults``, ``mirror`` and ``roughness``
        from :func:`scene_summary`, shown in a "Scene" section with
        :data:`GLOSSY_TRUTH_NOTE`.
    images : dict
        Caption -> path of a PNG (or JPEG/GIF) file; each is embedded as a
        base64 data URI, in the given order.

    Notes
    -----
    Every text from ``report`` and ``images`` is escaped with
    :func:`html.escape`; the page has no external CSS, script, font or image.
    The bar chart of classes per method comes from
    :func:`class_bar_chart_png`; the screen-vs-view table appears when both
    methods are present.
    """
    methods = report.get("methods") or {}
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>ssrtruth report: {_text(report.get('scene'))} / {_text(report.get('view'))}</title>",
             f"<style>{_STYLE}</style></head><body>", _header_section(report), _scene_section(report)]
    if not methods:
        parts.append(f"<p>No SSR method measured ({MISSING}).</p>")
    for method, metrics in methods.items():
        parts.append(_method_section(method, metrics))
    if methods:
        chart = _data_uri(class_bar_chart_png(methods), "class bar chart")
        parts.append('<section class="classes"><h2>Classes per method</h2><figure>'
                     f'<img src="{chart}" alt="stacked bars of class shares per method">'
                     "<figcaption>Share of reflective pixels per truth category / SSR outcome</figcaption>"
                     "</figure></section>")
    if isinstance(methods.get("screen"), dict) and isinstance(methods.get("view"), dict):
        parts.append(_comparison_section(methods["screen"], methods["view"]))
    if images:
        parts.append('<section class="images"><h2>Images</h2>')
        for caption, image_path in images.items():
            with open(image_path, "rb") as handle:
                uri = _data_uri(handle.read(), str(caption))
            text = html.escape(str(caption))
            parts.append(f'<figure><img src="{uri}" alt="{text}"><figcaption>{text}</figcaption></figure>')
        parts.append("</section>")
    parts.append("</body></html>\n")
    with open(path, "w", encoding="utf-8") as handle:
        handle.write("\n".join(parts))


class ScoredView:
    """What :func:`build_report` computed for a render directory: the report and,
    per method, the class map and the image layers its pictures and EXRs need."""

    def __init__(self, report: dict, results: dict, gbuffer, truth, exposure: float):
        self.report = report
        self.results = results  #: method -> (metrics, ClassMap, layers of :func:`ssrtruth.errors.compare`)
        self.gbuffer = gbuffer
        self.truth = truth
        self.exposure = exposure

    @property
    def methods(self) -> list:
        return list(self.results)


def build_report(inputs, *, tolerance=None, perceptual: bool = True) -> ScoredView:
    """Score every trace of a read-back render directory against its truth.

    Parameters
    ----------
    inputs : ssrtruth.jobs.RenderDirectory
    tolerance : ErrorTolerance, optional
    perceptual : bool
        Compute SSIM and FLIP (the slowest metrics).
    """
    import datetime

    from .errors import ErrorTolerance, compare
    from .outputs import versions

    tolerance = tolerance or ErrorTolerance()
    gbuffer, meta, truth, cubemap = inputs.gbuffer, inputs.metadata, inputs.truth, inputs.cubemap
    exposure = float(meta.get("preview_exposure") or 1.0)
    camera = gbuffer.camera
    results, shared = {}, {}
    for method, (trace, trace_meta) in inputs.traces.items():
        results[method] = compare(gbuffer, truth, trace, cubemap, tolerance=tolerance,
                                  blend_mode=trace_meta.get("blend", "fade"),
                                  blur=float(trace_meta.get("blur", 0.0)), exposure=exposure,
                                  shared=shared, perceptual=perceptual)
    report = {
        "scene": meta.get("scene"), "view": meta.get("view"), "scene_file": meta.get("scene_file"),
        "size": [camera.width, camera.height],
        "camera": {"fov_y": camera.fov_y, "near": camera.near, "far": camera.far,
                   "view_matrix": camera.view_matrix.tolist(), "projection_matrix": camera.projection_matrix.tolist()},
        "mirror": meta.get("mirror", []),
        "versions": versions(),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "methods": {m: r[0] for m, r in results.items()},
    }
    report.update(scene_summary(gbuffer, meta))
    if "gbuffer_source" in meta:
        report["gbuffer_source"] = meta["gbuffer_source"]
    report["error_scale"] = shared_error_scale(
        {f"{m}/{v}": r[2]["error"][v] for m, r in results.items() for v in VARIANTS}, gbuffer.reflective)
    return ScoredView(report, results, gbuffer, truth, exposure)
