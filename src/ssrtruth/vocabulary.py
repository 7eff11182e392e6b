"""The project's words, defined once: SSR methods, fallbacks, blends and the
reflection variants every report compares.

Each entry says its name (what the CLI, EXR metadata and ``report.json`` use),
its display label, its file suffix and what it is made of. Everything else
reads these tables: the CLI's choices, the kernels' dispatch, the raster
pipeline's shader variants, the report's rows and the bench's loops. Adding an
SSR method means one kernel module, one specification (in
:mod:`ssrtruth.ssr_params`) and one :class:`Method` entry in :data:`METHODS`
(see ``docs/ARCHITECTURE.md``, "Adding an SSR method").

The ``check_*`` functions are the one validator of each word; they raise
:class:`~ssrtruth.exceptions.InputError` naming the parameter (``method``,
``fallback`` ...), which the CLI renames to its flag.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Callable, Iterable, Mapping

from .exceptions import InputError

__all__ = ["Method", "Fallback", "Blend", "Variant", "EndReason", "END_REASON_NAMES", "METHODS", "FALLBACKS", "BLENDS",
           "VARIANTS",
           "METHOD_NAMES", "FALLBACK_NAMES", "BLEND_NAMES", "VARIANT_NAMES", "FALLBACK_VARIANTS",
           "check_method", "check_methods", "check_fallback", "check_blend", "check_variant",
           "variant_with_fallback", "variant_label"]


@dataclass(frozen=True)
class Method:
    """An SSR method: a march over the G-buffer.

    Attributes
    ----------
    name : str
        Identifier (CLI, file names ``ssr-<name>.exr``, report keys).
    label : str
        Display name in reports and benches.
    summary : str
        One line: what it is and where it comes from.
    kernel : str
        ``"module:function"`` of the Dr.Jit kernel, imported on first use;
        called as ``function(gbuffer, params, method=name)`` and returning the
        full-size outputs (see :mod:`ssrtruth.kernels`).
    glsl_shader : str or None
        Fragment shader (package data ``raster/shaders/<name>.glsl``) of the
        GLSL pass; None where the raster pipeline has none.
    glsl_defines : tuple of (str, int)
        Compile-time defines that select this method in ``glsl_shader``.
    """

    name: str
    label: str
    summary: str
    kernel: str
    glsl_shader: str | None = None
    glsl_defines: tuple[tuple[str, int], ...] = field(default=())

    def load_kernel(self) -> Callable:
        """The Dr.Jit kernel function (imports Dr.Jit)."""
        module, _, function = self.kernel.partition(":")
        return getattr(importlib.import_module(module), function)


@dataclass(frozen=True)
class Fallback:
    """What the reflection shows where SSR finds nothing.

    ``code`` is the integer the composite shader reads (``fallback`` uniform).
    """

    name: str
    label: str
    summary: str
    code: int


@dataclass(frozen=True)
class Blend:
    """How SSR and the fallback are combined (the thesis's three modes).

    ``code`` is the integer the composite shader reads (``blend_mode`` uniform).
    """

    name: str
    summary: str
    code: int


@dataclass(frozen=True)
class Variant:
    """A reflection layer the report scores: SSR alone, SSR with a fallback, or a fallback alone.

    Attributes
    ----------
    name : str
        ``"ssr"``, ``"ssr+cm"`` ... (report keys).
    label : str
        ``"SSR"``, ``"SSR + CM"`` ... (tables, panels, figures).
    uses_ssr : bool
        Whether the SSR hit colour is part of the layer.
    fallback : str
        A :data:`FALLBACKS` name (``"none"`` for SSR alone).
    """

    name: str
    label: str
    uses_ssr: bool
    fallback: str

    @property
    def file_suffix(self) -> str:
        """The name as it appears in file and EXR layer names (``"ssr-pccm"``): no ``+``."""
        return self.name.replace("+", "-")


class EndReason(IntEnum):
    """Why an SSR march ended (stable codes: the ``end_reason.I`` EXR layer, the GLSL pass).

    A ray that found no hit ended for one of the last four reasons; the
    report splits SSR's outcome ``none`` by them.
    """

    NOT_TRACED = 0  #: not a reflective pixel
    HIT = 1         #: the march found a hit
    BUDGET = 2      #: ``max_steps`` march steps taken, still on screen
    OFFSCREEN = 3   #: the ray left the screen (the frustum's sides)
    END = 4         #: the ray reached its end: ``max_distance``, or the near plane for rays towards the camera
    THICKNESS = 5   #: it ended (any of the above) while behind a surface thicker than ``thickness``


#: Names of the reasons a march ends without a hit, in :class:`EndReason` order.
END_REASON_NAMES = {reason: reason.name.lower() for reason in EndReason if reason > EndReason.HIT}


def _table(entries: Iterable) -> dict:
    return {entry.name: entry for entry in entries}


#: Every SSR method, in report order.
METHODS: Mapping[str, Method] = _table([
    Method("screen", "screen", "the thesis's screen-space march: one pixel a step, perspective-correct depth, "
           "bisection", kernel="ssrtruth.kernels.thesis:march", glsl_shader="ssr_fragment",
           glsl_defines=(("SSR_METHOD_SCREEN", 1),)),
    Method("view", "view", "the thesis's view-space march: a fixed metric step, bisection",
           kernel="ssrtruth.kernels.thesis:march", glsl_shader="ssr_fragment",
           glsl_defines=(("SSR_METHOD_VIEW", 1),)),
    # dda (McGuire & Mara 2014)
    Method("dda", "DDA", "McGuire & Mara 2014's perspective-correct DDA: contiguous pixels (stride, jitter), "
           "a thick-ray depth-range test, bisection above one pixel a step",
           kernel="ssrtruth.kernels.dda:march", glsl_shader="dda_fragment", glsl_defines=(("SSR_METHOD_DDA", 1),)),
    # hiz (FidelityFX SSSR, Uludag 2014)
    Method("hiz", "Hi-Z", "hierarchical traversal of a min-depth pyramid (AMD FidelityFX SSSR, Uludag 2014): "
           "descend and ascend per cell crossing, exact cell and depth-plane crossings, thickness at mip 0",
           kernel="ssrtruth.kernels.hiz:march", glsl_shader="hiz_fragment", glsl_defines=(("SSR_METHOD_HIZ", 1),)),
    # linear (Bevy, h3r2tic)
    Method("linear", "linear", "Bevy's depth raymarch (bevy_pbr raymarch.wgsl, after h3r2tic): linear steps over "
           "the screen-space ray, bisection, one secant step, bilinear and nearest depth, constant thickness",
           kernel="ssrtruth.kernels.linear:march", glsl_shader="linear_fragment",
           glsl_defines=(("SSR_METHOD_LINEAR", 1),)),
])

#: Fallbacks, in order of their shader codes.
FALLBACKS: Mapping[str, Fallback] = _table([
    Fallback("none", "none", "black where SSR finds nothing", 0),
    Fallback("cm", "CM", "a cubemap rendered at the probe, looked up along the reflected direction", 1),
    Fallback("pccm", "PCCM", "the cubemap looked up towards the reflected ray's exit from the box proxy "
             "(parallax-corrected, Lagarde and Zanuttini 2012)", 2),
    # The GLSL composite reads code 3 with the billboards jobs.raster captures (raster/composite.py).
    Fallback("bbr", "BBR", "billboard reflections (the thesis's BBR): the reflected ray against textured, "
             "depth-carrying quads of selected objects facing the probe, then the cubemap (CM) where it hits none", 3),
])

#: Blend modes, in order of their shader codes.
BLENDS: Mapping[str, Blend] = _table([
    Blend("add", "SSR plus the fallback (too bright where both contribute)", 0),
    Blend("binary", "SSR where it hit, the fallback elsewhere", 1),
    Blend("fade", "c SSR + (1 - c) fallback with SSR's screen-edge confidence c", 2),
])

#: The reflection variants every report compares, in order.
VARIANTS: Mapping[str, Variant] = _table([
    Variant("ssr", "SSR", True, "none"),
    Variant("ssr+cm", "SSR + CM", True, "cm"),
    Variant("ssr+pccm", "SSR + PCCM", True, "pccm"),
    Variant("ssr+bbr", "SSR + BBR", True, "bbr"),
    Variant("cm", "CM", False, "cm"),
    Variant("pccm", "PCCM", False, "pccm"),
    Variant("bbr", "BBR", False, "bbr"),
])

METHOD_NAMES = tuple(METHODS)
FALLBACK_NAMES = tuple(FALLBACKS)
BLEND_NAMES = tuple(BLENDS)
VARIANT_NAMES = tuple(VARIANTS)
#: Variants that contain a fallback: the rows of the report's "recovered" table.
FALLBACK_VARIANTS = tuple(name for name, v in VARIANTS.items() if v.fallback != "none")


def _check(parameter: str, value, table: Mapping, what: str) -> str:
    if not isinstance(value, str) or value not in table:
        raise InputError.for_parameter(parameter, value, f"unknown {what} (choose {', '.join(table)})")
    return value


def check_method(name: str) -> Method:
    """The :class:`Method` called ``name``; :class:`InputError` (parameter ``method``) if there is none."""
    return METHODS[_check("method", name, METHODS, "SSR method")]


def check_methods(names: Iterable[str] | str) -> list[str]:
    """Validated method names, in the given order, duplicates dropped.

    ``names`` may be a sequence or one comma-separated string (``"screen,view"``).
    At least one is required.
    """
    raw = names
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    chosen = list(dict.fromkeys(names))
    for name in chosen:
        check_method(name)
    if not chosen:
        raise InputError.for_parameter("method", raw if isinstance(raw, str) else "", "give at least one method")
    return chosen


def check_fallback(name: str) -> Fallback:
    """The :class:`Fallback` called ``name``; :class:`InputError` (parameter ``fallback``) otherwise."""
    return FALLBACKS[_check("fallback", name, FALLBACKS, "fallback")]


def check_blend(name: str) -> Blend:
    """The :class:`Blend` called ``name``; :class:`InputError` (parameter ``blend``) otherwise."""
    return BLENDS[_check("blend", name, BLENDS, "blend mode")]


def check_variant(name: str) -> Variant:
    """The :class:`Variant` called ``name``; :class:`InputError` (parameter ``variant``) otherwise."""
    return VARIANTS[_check("variant", name, VARIANTS, "reflection variant")]


def variant_with_fallback(fallback: str) -> Variant:
    """The SSR variant that falls back to ``fallback`` (``"pccm"`` -> ``ssr+pccm``, ``"none"`` -> ``ssr``)."""
    check_fallback(fallback)
    return next(v for v in VARIANTS.values() if v.uses_ssr and v.fallback == fallback)


def variant_label(name: str) -> str:
    """Display label of a variant name (``"ssr+pccm"`` -> ``"SSR + PCCM"``); unknown names unchanged."""
    variant = VARIANTS.get(name)
    return variant.label if variant else name
