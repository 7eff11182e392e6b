"""The few operations that differ between numpy and Dr.Jit arrays.

Math that must run both in numpy (tests, the error module) and inside Dr.Jit
kernels (ground truth, SSR) is written once with arithmetic operators and these
helpers, so there is one place for each formula.
"""

from __future__ import annotations

import numpy as np

__all__ = ["is_drjit", "clip", "select", "sqrt", "minimum", "dot"]


def is_drjit(*values) -> bool:
    return any(type(v).__module__.split(".", 1)[0] in ("drjit", "mitsuba") for v in values)


def clip(x, lo, hi):
    if is_drjit(x):
        import drjit as dr

        return dr.clip(x, lo, hi)
    return np.clip(x, lo, hi)


def select(mask, a, b):
    if is_drjit(mask, a, b):
        import drjit as dr

        return dr.select(mask, a, b)
    return np.where(mask, a, b)


def sqrt(x):
    if is_drjit(x):
        import drjit as dr

        return dr.sqrt(x)
    return np.sqrt(x)


def minimum(a, b):
    if is_drjit(a, b):
        import drjit as dr

        return dr.minimum(a, b)
    return np.minimum(a, b)


def dot(a, b):
    """Dot product over the last axis (kept, for broadcasting) or of Dr.Jit vectors."""
    if is_drjit(a, b):
        import drjit as dr

        return dr.dot(a, b)
    return np.sum(np.asarray(a) * np.asarray(b), axis=-1, keepdims=True)
