"""Reflection optics shared by the ground truth and every SSR variant.

The thesis this project grew from prints the reflection vector and Schlick's
R0 wrongly (``docs/ARCHITECTURE.md``, "What ground truth means"); these are
the correct forms, in one place.
"""

from __future__ import annotations

import numpy as np

from ._array import clip, dot, is_drjit, select

__all__ = ["reflect", "r0_from_ior", "r0_from_conductor", "schlick_fresnel", "composite"]


def reflect(direction, normal):
    """Mirror ``direction`` about ``normal``: ``r = d - 2 (n . d) n``.

    Works on numpy arrays and inside Dr.Jit kernels.

    Parameters
    ----------
    direction : (..., 3) array or Dr.Jit vector
        Incident direction, from the eye towards the surface.
    normal : (..., 3) array or Dr.Jit vector
        Unit surface normal (either orientation gives the same result).
    """
    if not is_drjit(direction, normal):
        direction, normal = np.asarray(direction), np.asarray(normal)
    return direction - 2.0 * dot(normal, direction) * normal


def r0_from_ior(n1, n2=1.0):
    """Reflectance at normal incidence, ``R0 = ((n1 - n2) / (n1 + n2))**2``."""
    n1 = np.asarray(n1, dtype=np.float64)
    return ((n1 - n2) / (n1 + n2)) ** 2


def r0_from_conductor(eta, k):
    """Normal-incidence reflectance of a conductor with complex IOR ``eta + i k``.

    ``((eta - 1)**2 + k**2) / ((eta + 1)**2 + k**2)``; Mitsuba's ``material="none"``
    (eta 0, k 1) gives 1, a perfect mirror.
    """
    eta = np.asarray(eta, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    return ((eta - 1.0) ** 2 + k**2) / ((eta + 1.0) ** 2 + k**2)


def schlick_fresnel(r0, cos_theta):
    """Schlick's approximation ``F = R0 + (1 - R0) (1 - cos theta)**5``.

    Works on numpy arrays and inside Dr.Jit kernels.

    Parameters
    ----------
    r0 : (..., 3) or (...,) array, or a Dr.Jit colour
        Reflectance at normal incidence.
    cos_theta : (...,) array
        ``n . (-d)``; clamped to [0, 1].

    Returns
    -------
    Array broadcast of the inputs (float32 for numpy input).
    """
    if not is_drjit(r0, cos_theta):
        r0 = np.asarray(r0, dtype=np.float32)
        cos_theta = np.asarray(cos_theta, dtype=np.float32)
        if r0.ndim == cos_theta.ndim + 1:
            cos_theta = cos_theta[..., None]
    m = 1.0 - clip(cos_theta, 0.0, 1.0)
    m2 = m * m
    return r0 + (1.0 - r0) * (m2 * m2 * m)


def composite(base, reflection, fresnel, reflective):
    """``(1 - F) base + F reflection`` on reflective pixels, ``base`` elsewhere.

    Parameters
    ----------
    base, reflection, fresnel : (H, W, 3) float32 arrays (or Dr.Jit colours)
    reflective : (H, W) bool array (or Dr.Jit mask)
    """
    if not is_drjit(base, reflection, fresnel, reflective):
        reflective = np.asarray(reflective)[..., None]
    return select(reflective, (1.0 - fresnel) * base + fresnel * reflection, base)
