"""Which shapes reflect, how rough they are and their Fresnel R0.

Reflective surfaces come from the materials: BSDFs with a delta or glossy
reflection lobe (``bsdf.flags()``), their roughness from the BSDF's ``alpha``
and R0 from its index of refraction; ``mirror`` globs make any shape a perfect
mirror (R0 = 1, roughness 0), as the thesis did with its floor planes: a glob
matches shape names and BSDF (material) ids, so one matching a BSDF id makes
every shape with that BSDF a mirror.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass

import numpy as np

from ssrtruth.exceptions import InputError
from ssrtruth.optics import r0_from_conductor, r0_from_ior

__all__ = ["Material", "classify_bsdf", "shape_materials", "bsdf_id", "bsdf_kind", "DEFAULT_R0"]

#: R0 of an index of refraction of 1.5, used where a reflective BSDF exposes none.
DEFAULT_R0 = float(r0_from_ior(1.5))


@dataclass(frozen=True)
class Material:
    """Reflection properties of one shape."""

    reflective: bool
    roughness: float
    r0: tuple[float, float, float]
    bsdf: str
    source: str  # "bsdf", "mirror override" or "default R0 (no IOR in the BSDF)"


def _rgb(value) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64).ravel()
    if a.size == 0:
        return np.zeros(3)
    if a.size == 1:
        return np.repeat(a, 3)
    if a.size == 3:
        return a
    return np.repeat(a.mean(), 3)  # a texture: its mean


def _parameter(params, suffixes):
    for key in params.keys():
        leaf = key.split(".", 1)[-1] if key.startswith("brdf_") else key
        if leaf in suffixes:
            return params[key]
    return None


def classify_bsdf(bsdf) -> Material:
    """Reflection properties of a Mitsuba BSDF (``None`` gives a non-reflective one)."""
    import mitsuba as mi

    if bsdf is None:
        return Material(False, 0.0, (0.0, 0.0, 0.0), "none", "bsdf")
    kind = str(bsdf).split("[", 1)[0].strip()
    flags = bsdf.flags()
    delta = mi.has_flag(flags, mi.BSDFFlags.DeltaReflection)
    glossy = mi.has_flag(flags, mi.BSDFFlags.GlossyReflection)
    if not (delta or glossy):
        return Material(False, 0.0, (0.0, 0.0, 0.0), kind, "bsdf")
    params = mi.traverse(bsdf)
    alpha = _parameter(params, ("alpha", "alpha.value", "alpha_u.value", "alpha_u"))
    roughness = 0.0 if (delta or alpha is None) else float(_rgb(alpha).mean())
    specular = _parameter(params, ("specular_reflectance.value", "specular_reflectance"))
    scale = _rgb(specular) if specular is not None else np.ones(3)
    eta = _parameter(params, ("eta", "eta.value"))
    k = _parameter(params, ("k", "k.value"))
    source = "bsdf"
    if eta is not None and k is not None:
        r0 = r0_from_conductor(_rgb(eta), _rgb(k))
    elif eta is not None:
        r0 = r0_from_ior(_rgb(eta))
    else:
        r0 = np.full(3, DEFAULT_R0)
        source = "default R0 (no IOR in the BSDF)"
    r0 = np.clip(r0 * scale, 0.0, 1.0)
    return Material(True, roughness, tuple(float(v) for v in r0), kind, source)


MIRROR = Material(True, 0.0, (1.0, 1.0, 1.0), "mirror", "mirror override")


def bsdf_id(shape) -> str:
    """The id of a shape's BSDF (``""`` where it has none or the BSDF is unnamed)."""
    bsdf = shape.bsdf()
    return (bsdf.id() or "") if bsdf is not None else ""


def bsdf_kind(bsdf) -> str:
    """A BSDF's plugin class, the wrapped one for ``twosided`` (``"SmoothDiffuse"``, ``"RoughConductor"``)."""
    if bsdf is None:
        return "none"
    text = str(bsdf)
    kind = text.split("[", 1)[0].strip()
    if kind == "TwoSided":
        inner = re.search(r"brdf\[0\]\s*=\s*(\w+)\[", text)
        if inner:
            return inner.group(1)
    return kind


def _shown(items, limit: int = 12) -> str:
    return ", ".join(items[:limit]) + (" ..." if len(items) > limit else "")


def shape_materials(shapes, names, mirror=None) -> list[Material]:
    """Materials of every shape, with ``mirror`` overrides applied.

    Parameters
    ----------
    shapes : sequence of mitsuba.Shape
    names : sequence of str
        Their ids (same order).
    mirror : sequence of str, optional
        Shape names, BSDF (material) ids or ``fnmatch`` globs of either to
        turn into perfect mirrors: a pattern matching a BSDF id makes every
        shape with that BSDF a mirror.

    Raises
    ------
    InputError
        If a pattern matches no shape and no material; the message lists both.
    """
    patterns = list(mirror or ())
    materials = [bsdf_id(shape) for shape in shapes] if patterns else []
    overridden = set()
    for pattern in patterns:
        matches = [i for i, n in enumerate(names) if fnmatch.fnmatchcase(n, pattern)]
        matches += [i for i, m in enumerate(materials) if m and fnmatch.fnmatchcase(m, pattern)]
        if not matches:
            distinct = list(dict.fromkeys(m for m in materials if m))
            known = (f"materials: {_shown(distinct)}" if distinct else "the shapes' BSDFs have no ids")
            raise InputError.for_parameter("mirror", pattern, f"matches no shape (shapes: {_shown(list(names))}) "
                                                              f"and no material ({known})")
        overridden.update(matches)
    return [MIRROR if i in overridden else classify_bsdf(shape.bsdf()) for i, shape in enumerate(shapes)]
