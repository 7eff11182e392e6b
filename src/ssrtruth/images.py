"""Preview images: explicit tone map and sRGB encoding, at the edge only.

Radiance stays linear everywhere in the pipeline; these functions make 8-bit
pictures of it for people.
"""

from __future__ import annotations

import numpy as np

from .buffers import Cubemap
from .cube import direction_to_texel

__all__ = ["srgb_encode", "srgb_decode", "tonemap", "auto_exposure", "to_uint8", "save_png", "normal_image",
           "depth_image", "mask_image", "cube_cross"]


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The IEC 61966-2-1 sRGB transfer function: encoded values of linear ones.

    Parameters
    ----------
    linear : array_like
        Linear values; clipped to [0, 1].

    Returns
    -------
    float64 array, same shape, in [0, 1]
    """
    x = np.asarray(linear, dtype=np.float64)
    x = np.clip(x, 0.0, 1.0, out=x if x is not linear else None)  # in place when converted
    # The power (the costly part) only where it is used: the same operations on the same values
    # as np.where(x <= 0.0031308, 12.92 x, 1.055 x^(1/2.4) - 0.055), NaN staying NaN.
    high = x > 0.0031308
    out = np.multiply(x, 12.92)
    np.power(x, 1.0 / 2.4, out=out, where=high)
    np.multiply(out, 1.055, out=out, where=high)
    np.subtract(out, 0.055, out=out, where=high)
    return out


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """The inverse of :func:`srgb_encode` (IEC 61966-2-1): linear values of encoded ones.

    Parameters
    ----------
    encoded : array_like
        sRGB-encoded values in [0, 1], e.g. 8-bit colour texels divided by 255.

    Returns
    -------
    float64 array, same shape, in [0, 1]
    """
    x = np.asarray(encoded, dtype=np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


#: Pixels brighter than this multiple of the 90th percentile of the lit pixels'
#: luminance are taken for emitters (light spheres, their mirror images, the
#: sun) and do not set the exposure. Within the brightest tenth of diffusely lit
#: surfaces luminance varies by a factor of about 2 to 3 (falloff, cosine);
#: emitters sit one to three decades above. The 90th percentile, not the median,
#: is the reference so that a lit region beside large shadowed ones (a spot's
#: pool, a sunny patch) still counts as surface; emitters covering more than a
#: tenth of the picture set the exposure themselves.
EMITTER_RATIO = 8.0
EMITTER_REFERENCE_PERCENTILE = 90.0


def auto_exposure(radiance: np.ndarray, *, valid: np.ndarray | None = None, percentile: float = 99.0,
                  emitter_ratio: float = EMITTER_RATIO) -> float:
    """Scale that maps the given percentile of the surfaces' luminance to 1 (1 for a black image).

    The level is taken over the pixels that are surfaces lit by the scene:
    with ``valid`` (the G-buffer's mask) the sky and background are left out;
    of what remains, emitters are left out too (luminance above
    ``emitter_ratio`` times the 90th percentile of the non-black pixels, see
    :data:`EMITTER_RATIO`), so two bright light spheres do not make the picture
    nearly black: they clip white instead. Non-finite values never count.

    Parameters
    ----------
    radiance : (H, W, 3) array
        Linear radiance.
    valid : (H, W) bool array, optional
        Pixels that hold a surface (``GBuffer.valid``); default: every pixel.
    percentile : float
        Percentile of the kept luminances mapped to 1.
    emitter_ratio : float
        Luminance above ``emitter_ratio`` times the reference level counts as an emitter.
    """
    lum = radiance[..., 0] * 0.2126 + radiance[..., 1] * 0.7152 + radiance[..., 2] * 0.0722
    keep = np.isfinite(lum)
    if valid is not None:
        keep &= np.broadcast_to(np.asarray(valid, dtype=bool), lum.shape)
    values = lum[keep]
    lit = values[values > 0]
    if lit.size == 0:
        return 1.0
    reference = float(np.percentile(lit, EMITTER_REFERENCE_PERCENTILE))
    surfaces = values[values <= emitter_ratio * reference]  # black pixels count, as surfaces in shadow
    level = float(np.percentile(surfaces, percentile)) if surfaces.size else reference
    return 1.0 / level if level > 0 else 1.0


def tonemap(radiance: np.ndarray, *, exposure: float = 1.0) -> np.ndarray:
    """Linear radiance -> display values in [0, 1]: exposure, clip, sRGB.

    NaN counts as 0, +inf as 1 and -inf as 0 before the exposure.
    """
    radiance = np.asarray(radiance)
    scaled = radiance * exposure
    if not np.isfinite(scaled).all():  # rare: only then the copy that replaces non-finite values
        scaled = np.nan_to_num(radiance, nan=0.0, posinf=1.0, neginf=0.0) * exposure
    return srgb_encode(scaled)


def to_uint8(display: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(display) * 255.0), 0, 255).astype(np.uint8)


def save_png(path, display: np.ndarray) -> None:
    """Save an (H, W), (H, W, 3) display image with values in [0, 1]."""
    from PIL import Image

    # Level 1: previews are written often and read rarely; a third of level 6's time.
    Image.fromarray(to_uint8(display)).save(str(path), format="PNG", compress_level=1)


def normal_image(normal: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """View-space normals as colours ``n * 0.5 + 0.5`` (background black)."""
    return np.where(valid[..., None], normal * 0.5 + 0.5, 0.0)


def depth_image(linear_depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Linear depth, near white to far black, over the valid pixels' range."""
    if not valid.any():
        return np.zeros(linear_depth.shape)
    lo, hi = float(linear_depth[valid].min()), float(linear_depth[valid].max())
    scaled = 1.0 - (linear_depth - lo) / max(hi - lo, 1e-12)
    return np.where(valid, np.clip(scaled, 0.0, 1.0), 0.0)


def mask_image(mask: np.ndarray) -> np.ndarray:
    return mask.astype(np.float64)


def cube_cross(cubemap: Cubemap) -> np.ndarray:
    """The six faces unfolded as a cross (3N x 4N x 3), as seen from the probe.

    Middle row, left to right: -X, -Z, +X, +Z, with +Y above and -Y below -Z
    (OpenGL's forward). Each cell is resampled by direction through
    :func:`ssrtruth.cube.direction_to_texel`, so the picture looks natural
    although OpenGL stores the faces mirrored.
    """
    n = cubemap.resolution
    x, y, z = np.eye(3)
    cells = {  # (row, col): (forward, right, up)
        (1, 0): (-x, -z, y), (1, 1): (-z, x, y), (1, 2): (x, z, y), (1, 3): (z, -x, y),
        (0, 1): (y, x, z), (2, 1): (-y, x, -z),
    }
    a = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    right_amount, up_amount = np.meshgrid(a, -a)
    out = np.zeros((3 * n, 4 * n, 3), dtype=np.float32)
    for (row, col), (forward, right, up) in cells.items():
        d = forward + right_amount[..., None] * right + up_amount[..., None] * up
        face, t, s = direction_to_texel(d, n)
        out[row * n:(row + 1) * n, col * n:(col + 1) * n] = cubemap.faces[face, t, s]
    return out
