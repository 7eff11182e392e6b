"""Plain numpy references of the glossy SSR modes (ssrtruth.ssr_params, "Glossy modes"), written from the
specification, not from the Dr.Jit kernels: the PCG hash in Python ints, the visible-normal sampler of
Heitz 2018 per pixel in float64, the colour pyramid by explicit block means, the trilinear fetch texel by
texel, and the resolve of the lobe rays."""

from __future__ import annotations

import math

import numpy as np


def pcg(value: int) -> int:
    """Jarzynski & Olano 2020, "Hash Functions for GPU Rendering", pcg_hash, in uint32 arithmetic."""
    state = (value * 747796405 + 2891336453) % 2 ** 32
    word = ((((state >> ((state >> 28) + 4)) ^ state) % 2 ** 32) * 277803737) % 2 ** 32
    return (word >> 22) ^ word


def generator(count: int) -> int:
    """The lattice generator: nearest K / phi coprime with K, searched outward (1 below K = 3)."""
    if count < 3:
        return 1
    target = count / ((1 + math.sqrt(5)) / 2)
    candidates = sorted((g for g in range(1, count) if math.gcd(g, count) == 1),
                        key=lambda g: (abs(g - round(target)), g))
    return candidates[0]


def uniforms(pixel: int, sample: int, count: int, seed: int) -> tuple[float, float]:
    key = pcg(pixel ^ pcg(seed))
    s1 = (key >> 8) / 2 ** 24
    s2 = (pcg(key) >> 8) / 2 ** 24
    g = generator(count)
    return (s1 + (sample + 0.5) / count) % 1.0, (s2 + (sample * g % count) / count) % 1.0


def basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Duff et al. 2017, listing 3."""
    sign = 1.0 if n[2] >= 0 else -1.0
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    return (np.array([1.0 + sign * n[0] ** 2 * a, sign * b, -sign * n[0]]),
            np.array([b, sign + n[1] ** 2 * a, -n[1]]))


def sample_vndf(wo: np.ndarray, alpha: float, u1: float, u2: float) -> np.ndarray:
    """Heitz 2018, listing 1 (local frame, z up)."""
    vh = np.array([alpha * wo[0], alpha * wo[1], max(wo[2], 1e-6)])
    vh /= np.linalg.norm(vh)
    lensq = vh[0] ** 2 + vh[1] ** 2
    t1 = np.array([-vh[1], vh[0], 0.0]) / math.sqrt(lensq) if lensq > 0 else np.array([1.0, 0.0, 0.0])
    t2 = np.cross(vh, t1)
    r, phi = math.sqrt(u1), 2 * math.pi * u2
    p1, p2 = r * math.cos(phi), r * math.sin(phi)
    s = 0.5 * (1 + vh[2])
    p2 = (1 - s) * math.sqrt(max(1 - p1 * p1, 0.0)) + s * p2
    nh = p1 * t1 + p2 * t2 + math.sqrt(max(0.0, 1 - p1 * p1 - p2 * p2)) * vh
    m = np.array([alpha * nh[0], alpha * nh[1], max(nh[2], 0.0)])
    return m / np.linalg.norm(m)


def smith_g1(w: np.ndarray, alpha: float) -> float:
    cos2 = w[2] ** 2
    tan2 = max(1 - cos2, 0.0) / max(cos2, 1e-30)
    return 2.0 / (1.0 + math.sqrt(1.0 + alpha * alpha * tan2))


def reference_visible_normals(gbuffer, pixels, *, sample: int, count: int, seed: int):
    """(n, 3) view-space microfacet normals and (n,) weights, one pixel at a time."""
    normals, weights = [], []
    for pixel in np.asarray(pixels, dtype=np.int64):
        p = gbuffer.position.reshape(-1, 3)[pixel].astype(np.float64)
        n = gbuffer.normal.reshape(-1, 3)[pixel].astype(np.float64)
        n /= np.linalg.norm(n)
        alpha = max(float(gbuffer.roughness.ravel()[pixel]), 1e-7)
        t, s = basis(n)
        wo_view = -p / np.linalg.norm(p)
        wo = np.array([wo_view @ t, wo_view @ s, wo_view @ n])
        u1, u2 = uniforms(int(pixel), sample, count, seed)
        m = sample_vndf(wo, alpha, u1, u2)
        wi = 2 * (wo @ m) * m - wo
        weights.append(smith_g1(wi, alpha) if (wi[2] > 0 and wo[2] > 0) else 0.0)
        normals.append(t * m[0] + s * m[1] + n * m[2])
    return np.array(normals), np.array(weights)


def reference_pyramid(color: np.ndarray, levels: int) -> list[np.ndarray]:
    """Level l texel (r, c): the mean of the pixels [r 2^l, (r+1) 2^l) x [c 2^l, (c+1) 2^l) that exist."""
    height, width = color.shape[:2]
    out = []
    for level in range(levels):
        size = 2 ** level
        rows, cols = -(-height // size), -(-width // size)
        texels = np.zeros((rows, cols, 3))
        for r in range(rows):
            for c in range(cols):
                texels[r, c] = color[r * size:(r + 1) * size, c * size:(c + 1) * size].reshape(-1, 3).mean(axis=0)
        out.append(texels)
    return out


def reference_fetch(pyramid, x: float, y: float, level: float) -> np.ndarray:
    top = len(pyramid) - 1
    level = min(max(level, 0.0), top)
    lower = min(math.floor(level), max(top - 1, 0))
    frac = level - lower
    colour = np.zeros(3)
    for chosen, weight in (((lower, 1.0),) if top == 0 else ((lower, 1 - frac), (lower + 1, frac))):
        texels = pyramid[chosen]
        u, v = x / 2 ** chosen - 0.5, y / 2 ** chosen - 0.5
        c0, r0 = math.floor(u), math.floor(v)
        fu, fv = u - c0, v - r0
        for dr, dc, w in ((0, 0, (1 - fu) * (1 - fv)), (0, 1, fu * (1 - fv)), (1, 0, (1 - fu) * fv),
                          (1, 1, fu * fv)):
            row = min(max(r0 + dr, 0), texels.shape[0] - 1)
            col = min(max(c0 + dc, 0), texels.shape[1] - 1)
            colour += weight * w * texels[row, col]
    return colour


def reference_cone_level(alpha: float, length: float, levels: int) -> float:
    """Uludag (GPU Pro 5): the cone's half-angle is half of acos(0.244^(1/(n+1))) for the Blinn-Phong
    exponent n = 2 / alpha^2 - 2; the footprint is the incircle of the isosceles triangle of height l and
    base a = 2 l tan(theta): r = a (sqrt(a^2 + 4 l^2) - a) / (4 l), his own expression."""
    if alpha == 0 or length == 0:
        return 0.0
    n = 2.0 / alpha ** 2 - 2.0
    theta = 0.5 * math.acos(0.244 ** (1.0 / (n + 1.0)))
    a = 2.0 * length * math.tan(theta)
    radius = a * (math.sqrt(a * a + 4.0 * length * length) - a) / (4.0 * length)
    return min(max(math.log2(max(2.0 * radius, 1.0)), 0.0), levels - 1)


def reference_resolve(rays, weights):
    """The lobe's resolve from K per-ray outputs (dicts of flat arrays over the pixels) and (K, n) weights:
    colour = sum(w f c) / sum(w f) over hits, confidence = sum(w f) / sum(w), found = sum(w f) > 0."""
    strength = np.array([np.where(r["hit"], w * r["confidence"], 0.0) for r, w in zip(rays, weights)])
    colour = sum(s[:, None] * r["color"] for s, r in zip(strength, rays))
    hit_weight = strength.sum(axis=0)
    total = np.asarray(weights).sum(axis=0)
    found = hit_weight > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        return (np.where(found[:, None], colour / hit_weight[:, None], 0.0),
                np.where(total > 0, hit_weight / total, 0.0), found)
