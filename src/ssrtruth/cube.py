"""Cubemap texel geometry in OpenGL's convention (one place for it).

Face ``i`` is ``GL_TEXTURE_CUBE_MAP_POSITIVE_X + i`` (+X -X +Y -Y +Z -Z). Texel
``(row t, col s)`` of an ``N x N`` face has ``sc = 2 (s + .5) / N - 1`` and
``tc = 2 (t + .5) / N - 1``; its direction follows the OpenGL specification's
major-axis table (section "Cube Map Texture Selection").
"""

from __future__ import annotations

import numpy as np

__all__ = ["texel_directions", "direction_to_texel"]


def _face_direction(face: int, sc, tc):
    one = np.ones_like(sc)
    return {
        0: (one, -tc, -sc),
        1: (-one, -tc, sc),
        2: (sc, one, tc),
        3: (sc, -one, -tc),
        4: (sc, -tc, one),
        5: (-sc, -tc, -one),
    }[face]


def texel_directions(resolution: int) -> np.ndarray:
    """Unit world-space directions through every texel centre.

    Returns
    -------
    (6, N, N, 3) float64 array.
    """
    n = int(resolution)
    centres = (np.arange(n, dtype=np.float64) + 0.5) / n * 2.0 - 1.0
    sc, tc = np.meshgrid(centres, centres)  # sc varies along columns, tc along rows
    out = np.empty((6, n, n, 3))
    for face in range(6):
        out[face] = np.stack(_face_direction(face, sc, tc), axis=-1)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def direction_to_texel(directions: np.ndarray, resolution: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest texel of (..., 3) directions, as ``samplerCube`` selects it.

    Returns
    -------
    face, row, col : (...) int arrays.
    """
    d = np.asarray(directions, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    # Ties resolve in the order z, y, x as in common GL implementations.
    use_x = (ax > ay) & (ax > az)
    use_y = ~use_x & (ay > az)
    face = np.where(use_x, np.where(x > 0, 0, 1), np.where(use_y, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    ma = np.where(use_x, ax, np.where(use_y, ay, az))
    sc = np.select([face == 0, face == 1, face == 2, face == 3, face == 4], [-z, z, x, x, x], -x)
    tc = np.select([face == 0, face == 1, face == 2, face == 3, face == 4], [-y, -y, z, -z, -y], -y)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (sc / ma + 1.0) * 0.5
        t = (tc / ma + 1.0) * 0.5
    n = int(resolution)
    col = np.clip(np.floor(s * n), 0, n - 1).astype(np.int64)
    row = np.clip(np.floor(t * n), 0, n - 1).astype(np.int64)
    return face, row, col
