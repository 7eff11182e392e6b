"""Reflection optics shared by the ground truth and every SSR variant.

The thesis prints the reflection vector and Schlick's R0 wrongly (see
``shared/notes/thesis.md``); these are the correct forms, in one place.
"""

from __future__ import annotations

import numpy as np

__all__ = ["reflect", "r0_from_ior", "r0_from_conductor", "schlick_fresnel", "composite"]


def reflect(direction: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Mirror ``direction`` about ``normal``: ``r = d - 2 (n . d) n``.

    Parameters
    ----------
    direction : (..., 3) array
        Incident direction, from the eye towards the surface.
    normal : (..., 3) array
        Unit surface normal (either orientation gives the same result).
    """
    direction = np.asarray(direction)
    normal = np.asarray(normal)
    return direction - 2.0 * np.sum(normal * direction, axis=-1, keepdims=True) * normal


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


def schlick_fresnel(r0: np.ndarray, cos_theta: np.ndarray) -> np.ndarray:
    """Schlick's approximation ``F = R0 + (1 - R0) (1 - cos theta)**5``.

    Parameters
    ----------
    r0 : (..., 3) or (...,) array
        Reflectance at normal incidence.
    cos_theta : (...,) array
        ``n . (-d)``, clamped to [0, 1] here.

    Returns
    -------
    (..., 3) or (...,) float32 array, broadcast of the inputs.
    """
    cos_theta = np.clip(np.asarray(cos_theta, dtype=np.float32), 0.0, 1.0)
    r0 = np.asarray(r0, dtype=np.float32)
    if r0.ndim == cos_theta.ndim + 1:
        cos_theta = cos_theta[..., None]
    return (r0 + (1.0 - r0) * (1.0 - cos_theta) ** 5).astype(np.float32)


def composite(base: np.ndarray, reflection: np.ndarray, fresnel: np.ndarray,
              reflective: np.ndarray) -> np.ndarray:
    """``(1 - F) base + F reflection`` on reflective pixels, ``base`` elsewhere.

    Parameters
    ----------
    base, reflection, fresnel : (H, W, 3) float32 arrays
    reflective : (H, W) bool array
    """
    mixed = (1.0 - fresnel) * base + fresnel * reflection
    return np.where(reflective[..., None], mixed, base).astype(np.float32)
