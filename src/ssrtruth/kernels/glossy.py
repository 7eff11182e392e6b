"""Dr.Jit kernels of the glossy SSR modes (``SSRParams.glossy``): the GGX
visible-normal sampler of ``stochastic`` and the cone-footprint colour fetch of
``mip``. Specified in :mod:`ssrtruth.ssr_params` ("Glossy modes"); mirrored by
``tests/ssr_reference_glossy.py``. The driver is :mod:`ssrtruth.glossy_ssr`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pcg_hash", "pcg_hash_int", "unit_float", "lattice_generator", "visible_normals", "colour_pyramid", "mip_fetch",
           "cone_angle", "footprint_diameter"]

#: 2^-24: a uint32's top 24 bits as a float in [0, 1).
_TO_UNIT = 1.0 / (1 << 24)


def pcg_hash(value):
    """Jarzynski & Olano's PCG hash of uint32 values (numpy ``uint32`` or Dr.Jit ``UInt32``; wraps the same)."""
    state = value * 747796405 + 2891336453
    word = ((state >> ((state >> 28) + 4)) ^ state) * 277803737
    return (word >> 22) ^ word


def pcg_hash_int(value: int) -> int:
    """:func:`pcg_hash` of one Python int (uint32 arithmetic, no numpy overflow warnings)."""
    state = (value * 747796405 + 2891336453) & 0xFFFFFFFF
    word = (((state >> ((state >> 28) + 4)) ^ state) * 277803737) & 0xFFFFFFFF
    return (word >> 22) ^ word


def unit_float(bits, Float=None):
    """A uint32's top 24 bits as a float in [0, 1): exact in float32."""
    if Float is None:
        return (bits >> 8).astype(np.float32) * np.float32(_TO_UNIT)
    return Float(bits >> 8) * _TO_UNIT


def lattice_generator(count: int) -> int:
    """Generator ``g`` of the rank-1 lattice ``(k / K, frac(k g / K))`` of ``K = count`` points: the integer
    nearest ``K / golden ratio`` coprime with ``K`` (Fibonacci lattices for Fibonacci ``K``), 1 for ``K < 3``."""
    if count < 3:
        return 1
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    start = max(1, round(count / phi))
    for offset in range(count):
        for g in (start - offset, start + offset):
            if 1 <= g < count and math.gcd(g, count) == 1:
                return g
    return 1


def cone_angle(alpha) -> np.ndarray:
    """Half-angle (radians) of the reflection cone of GGX ``alpha`` (numpy), as Uludag's cone tracer
    (GPU Pro 5, "Hi-Z Screen-Space Cone-Traced Reflections"): half the lobe's opening
    ``acos(0.244 ** (1 / (n + 1)))`` of the Blinn-Phong exponent ``n = 2 / alpha^2 - 2`` (Walter et al.'s
    equivalence), written ``0.5 acos(exp(ln 0.244 * alpha^2 / (2 - alpha^2)))``, alpha clamped to [0, 1]:
    0 at ``alpha = 0``, 38 degrees at ``alpha = 1``."""
    a2 = np.square(np.clip(np.asarray(alpha, dtype=np.float64), 0.0, 1.0))
    return 0.5 * np.arccos(np.clip(np.exp(math.log(0.244) * a2 / (2.0 - a2)), -1.0, 1.0))


def footprint_diameter(length, theta) -> np.ndarray:
    """Diameter (pixels) of the circle inscribed in the cone's isosceles triangle of height ``length``
    (the screen distance from the pixel to its hit) and half-angle ``theta``, Uludag's footprint:
    ``2 r`` with ``r = l t (sqrt(1 + t^2) - t)``, ``t = tan(theta)`` (his ``a (sqrt(a^2 + 4 l^2) - a) / (4 l)``
    with ``a = 2 l t``, written without the division)."""
    t = np.tan(np.asarray(theta, dtype=np.float64))
    return 2.0 * np.asarray(length, dtype=np.float64) * t * (np.sqrt(1.0 + t * t) - t)


def visible_normals(gbuffer, pixels: np.ndarray, *, sample: int, count: int, seed: int):
    """Sample sample ``sample`` of ``count`` GGX visible normals (Heitz 2018) at ``pixels`` (Dr.Jit).

    Per pixel the ``count`` samples are a rank-1 lattice (:func:`lattice_generator`)
    shifted by a hash of the pixel and ``seed`` (a Cranley-Patterson rotation:
    stratified over the lobe, deterministic). The view direction is the
    G-buffer position's reverse; the lobe is about the shading normal with
    the pixel's ``roughness`` (GGX alpha, isotropic).

    Parameters
    ----------
    gbuffer : GBuffer
    pixels : (n,) uint32
        Row-major indices of the pixels to sample.
    sample, count, seed : int

    Returns
    -------
    normal : (n, 3) float32 numpy array
        The microfacet normal, view space (the reflected direction is the view
        ray mirrored about it).
    weight : (n,) float32 numpy array
        ``G1(wi)`` (Smith, GGX), the visible-normal sample's weight without
        Fresnel; 0 where the reflected direction is below the surface.
    """
    import drjit as dr

    from ssrtruth.backend import array_module

    xp = array_module()
    Float, UInt32, Array3f = xp.Float, xp.UInt32, xp.Array3f
    index = UInt32(pixels.astype(np.uint32))
    p = dr.gather(Array3f, Float(gbuffer.position.ravel()), index)
    n = dr.normalize(dr.gather(Array3f, Float(gbuffer.normal.ravel()), index))
    alpha = dr.maximum(dr.gather(Float, Float(gbuffer.roughness.ravel()), index), 1e-7)
    # Frisvad's basis, as revised by Duff et al. 2017 (no singularity at n.z = -1).
    sign = dr.select(n.z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n.z)
    b = n.x * n.y * a
    t = Array3f(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x)
    s = Array3f(b, sign + n.y * n.y * a, -n.y)
    wo_world = -dr.normalize(p)
    wo = Array3f(dr.dot(wo_world, t), dr.dot(wo_world, s), dr.dot(wo_world, n))
    # The sample's two uniforms: lattice point `sample` shifted by the pixel's hash.
    g = lattice_generator(count)
    # Opaque: a literal would compile this kernel again for every seed (with `path --accumulate`, every frame).
    key = pcg_hash(index ^ dr.opaque(UInt32, pcg_hash_int(int(seed) & 0xFFFFFFFF)))
    shift1 = unit_float(key, Float)
    shift2 = unit_float(pcg_hash(key), Float)
    u1 = shift1 + (sample + 0.5) / count
    u1 = u1 - dr.floor(u1)
    u2 = shift2 + ((sample * g) % count) / count
    u2 = u2 - dr.floor(u2)
    # Heitz 2018, "Sampling the GGX Distribution of Visible Normals", listing 1.
    vh = dr.normalize(Array3f(alpha * wo.x, alpha * wo.y, dr.maximum(wo.z, 1e-6)))
    lensq = vh.x * vh.x + vh.y * vh.y
    inv = dr.rsqrt(dr.maximum(lensq, 1e-30))
    t1 = dr.select(lensq > 0, Array3f(-vh.y * inv, vh.x * inv, 0.0), Array3f(1.0, 0.0, 0.0))
    t2 = dr.cross(vh, t1)
    r = dr.sqrt(u1)
    phi = 2.0 * math.pi * u2
    p1 = r * dr.cos(phi)
    p2 = r * dr.sin(phi)
    blend = 0.5 * (1.0 + vh.z)
    p2 = (1.0 - blend) * dr.sqrt(dr.maximum(1.0 - p1 * p1, 0.0)) + blend * p2
    nh = t1 * p1 + t2 * p2 + vh * dr.sqrt(dr.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))
    m = dr.normalize(Array3f(alpha * nh.x, alpha * nh.y, dr.maximum(nh.z, 0.0)))
    wi = 2.0 * dr.dot(wo, m) * m - wo
    # Smith G1 of GGX for the reflected direction: 2 / (1 + sqrt(1 + alpha^2 tan^2)).
    cos2 = wi.z * wi.z
    tan2 = dr.maximum(1.0 - cos2, 0.0) / dr.maximum(cos2, 1e-30)
    g1 = 2.0 / (1.0 + dr.sqrt(1.0 + alpha * alpha * tan2))
    weight = dr.select((wi.z > 0) & (wo.z > 0), g1, 0.0)
    normal = t * m.x + s * m.y + n * m.z
    dr.eval(normal, weight)
    return (np.stack([np.asarray(normal.x), np.asarray(normal.y), np.asarray(normal.z)], axis=-1)
            .astype(np.float32), np.asarray(weight, dtype=np.float32))


def colour_pyramid(color: np.ndarray, *, levels: int) -> list[np.ndarray]:
    """The mean-colour pyramid of ``mip`` (numpy): level ``l`` has ``ceil(H / 2^l) x ceil(W / 2^l)``
    texels, texel ``(r, c)`` the mean of the pixels ``[r 2^l, (r+1) 2^l) x [c 2^l, (c+1) 2^l)`` that
    exist (the hiz pyramid's footprint, :mod:`ssrtruth.kernels.pyramid`).

    Returns
    -------
    list of (h_l, w_l, 3) float32 arrays
    """
    color = np.asarray(color, dtype=np.float64)
    sums, counts = [color], [np.ones(color.shape[:2])]
    for _ in range(1, levels):
        h, w = counts[-1].shape
        padded_sum = np.zeros((h + h % 2, w + w % 2, 3))
        padded_sum[:h, :w] = sums[-1]
        padded_count = np.zeros((h + h % 2, w + w % 2))
        padded_count[:h, :w] = counts[-1]
        sums.append(padded_sum.reshape(padded_sum.shape[0] // 2, 2, padded_sum.shape[1] // 2, 2, 3).sum(axis=(1, 3)))
        counts.append(padded_count.reshape(padded_count.shape[0] // 2, 2, -1, 2).sum(axis=(1, 3)))
    return [(s / c[..., None]).astype(np.float32) for s, c in zip(sums, counts)]


def mip_fetch(pyramid: list[np.ndarray], x: np.ndarray, y: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Trilinear fetch of a :func:`colour_pyramid` (Dr.Jit): at screen point ``(x, y)`` (pixels) and
    fractional ``level`` (clamped to the pyramid), bilinear within the two nearest levels (texel ``(r, c)``
    of level ``l`` centred at ``((c + 0.5) 2^l, (r + 0.5) 2^l)``, clamped at the edges), linear between.

    Returns
    -------
    (n, 3) float32 numpy array
    """
    import drjit as dr

    from ssrtruth.backend import array_module

    xp = array_module()
    Float, UInt32, Array3f = xp.Float, xp.UInt32, xp.Array3f
    offsets = np.concatenate([[0], np.cumsum([lv.shape[0] * lv.shape[1] for lv in pyramid])[:-1]])
    values = Float(np.concatenate([lv.reshape(-1, 3) for lv in pyramid]).astype(np.float32).ravel())
    top = len(pyramid) - 1
    level = dr.clip(Float(np.asarray(level, np.float32)), 0.0, float(top))
    x, y = Float(np.asarray(x, np.float32)), Float(np.asarray(y, np.float32))
    lower = dr.minimum(dr.floor(level), float(max(top - 1, 0)))
    frac = level - lower
    colour = Array3f(0.0)
    for step in (0, 1):
        chosen = UInt32(dr.minimum(lower + step, float(top)))
        weight = dr.select(Float(step) == 0, 1.0 - frac, frac)
        if top == 0:
            weight = Float(1.0) if step == 0 else Float(0.0)
        scale = dr.exp2(-Float(chosen))
        widths = UInt32(dr.gather(UInt32, UInt32(np.array([lv.shape[1] for lv in pyramid], np.uint32)), chosen))
        heights = UInt32(dr.gather(UInt32, UInt32(np.array([lv.shape[0] for lv in pyramid], np.uint32)), chosen))
        base = dr.gather(UInt32, UInt32(offsets.astype(np.uint32)), chosen)
        u = x * scale - 0.5
        v = y * scale - 0.5
        c0 = dr.floor(u)
        r0 = dr.floor(v)
        fu, fv = u - c0, v - r0
        for dr_, dc, w in ((0, 0, (1 - fu) * (1 - fv)), (0, 1, fu * (1 - fv)), (1, 0, (1 - fu) * fv),
                           (1, 1, fu * fv)):
            col = UInt32(dr.clip(c0 + dc, 0.0, Float(widths - 1)))
            row = UInt32(dr.clip(r0 + dr_, 0.0, Float(heights - 1)))
            texel = dr.gather(Array3f, values, base + row * widths + col)
            colour += texel * (w * weight)
    dr.eval(colour)
    return np.stack([np.asarray(colour.x), np.asarray(colour.y), np.asarray(colour.z)], axis=-1).astype(np.float32)
