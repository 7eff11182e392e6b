"""The glossy truth: reflected radiance over the BSDF's specular lobe.

For every reflective pixel with roughness ``alpha > 0`` the lobe integral

    ``L_r = ∫ f_spec(ω_i, ω_o) L(hit(ω_i), -ω_i) cos θ_i dω_i``

is estimated by importance sampling the BSDF's own specular lobe through
Mitsuba (``bsdf.sample`` with a context restricted to the glossy and delta
reflection components: GGX visible normals for ``roughconductor`` and
``roughplastic``), ``L`` being the project's one shading function
(:meth:`ssrtruth.gt.render._Shader.radiance`) at each lobe ray's hit, or the
environment where it escapes.

What the truth stores (docs/ARCHITECTURE.md, "What ground truth means") is
the lobe's *mean incoming radiance*

    ``glossy = L_r / A``,  ``A = ∫ f_spec cos θ_i dω_i``

(``A`` the lobe's directional albedo), the quantity comparable with the mirror
reflection and with SSR's colour: the composite multiplies it by the same
Schlick ``F`` as the mirror truth's, so composite errors still come from the
reflection term alone, and as ``alpha -> 0`` it tends to the mirror ray's
radiance. It is estimated from the same samples as the ratio ``Σ w L / Σ w``
(``w = f cos / pdf``, the BSDF sample's weight), with the delta-method standard
error; ``L_r`` itself (the mean of ``w L``) and ``A`` come with it
(:class:`LobeIntegral`).

Samples: N per pixel from a rank-1 lattice (every 1-D projection stratified
into N strata) shifted per pixel by a seeded PCG32 (a Cranley-Patterson
rotation: each sample uniform, the set stratified), so renders are
deterministic. The standard error is computed from the samples' spread as if
they were independent, which overestimates the error of a stratified set.
Light at each lobe hit is shaded with ``ceil(samples / N)`` Monte Carlo light
samples (``samples`` of :class:`ssrtruth.gt.ShadingOptions`), so a glossy
pixel costs about as many light samples as a mirror pixel's hit; the spread
over lobe samples includes that shading noise.

Each lobe sample also gets the mirror truth's category (the rules of
:func:`ssrtruth.categories.truth_categories`, evaluated per sample in the
kernel): the shares of escaped, offscreen, backface, occluded and visible
samples among the pixel's valid samples (weight > 0).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

from ssrtruth.buffers import LOBE_CATEGORIES
from ssrtruth.categories import CategoryTolerance
from ssrtruth.exceptions import InputError

from .render import _KernelCamera, _ray_flags, _Shader, pixel_rays

__all__ = ["DEFAULT_GLOSSY_SAMPLES", "MAX_GLOSSY_SAMPLES", "LOBE_CATEGORIES", "check_glossy_samples",
           "LobeIntegral", "lobe_integral", "lattice_generator"]

#: Lobe samples per glossy pixel when none is given and the view has rough reflective surfaces (the
#: issue's benchmark count: 1280x720 at 64 samples is the speed target).
DEFAULT_GLOSSY_SAMPLES = 64
#: Largest lobe sample count accepted (as :data:`ssrtruth.gt.render.MAX_SAMPLES`).
MAX_GLOSSY_SAMPLES = 4096


def check_glossy_samples(glossy_samples) -> int:
    """``glossy_samples`` as an int, or :class:`InputError` naming the parameter."""
    if isinstance(glossy_samples, bool) or not isinstance(glossy_samples, (int, np.integer)) \
            or not 1 <= glossy_samples <= MAX_GLOSSY_SAMPLES:
        raise InputError.for_parameter("glossy_samples", glossy_samples,
                                       f"must be an integer between 1 and {MAX_GLOSSY_SAMPLES}")
    return int(glossy_samples)


@functools.lru_cache(maxsize=64)
def lattice_generator(count: int) -> int:
    """Generator ``g`` of the rank-1 lattice ``(k / N, k g / N mod 1)``, ``k < N = count``.

    The ``g`` (coprime with N) whose lattice has the largest smallest toroidal
    distance between points: the Fibonacci lattice where N is a Fibonacci
    number, a good 2-D point set for any N. Every 1-D projection of any such
    lattice puts exactly one point in each of the N strata.
    """
    if count <= 2:
        return 1
    k = np.arange(1, count, dtype=np.int64)
    u = k / count
    u = np.minimum(u, 1.0 - u)
    best, best_distance = 1, -1.0
    for g in range(1, count // 2 + 1):  # g and N - g give mirrored lattices
        if math.gcd(g, count) != 1:
            continue
        v = (k * g % count) / count
        v = np.minimum(v, 1.0 - v)
        distance = float(np.min(u * u + v * v))
        if distance > best_distance:
            best, best_distance = g, distance
    return best


@dataclass
class LobeIntegral:
    """The lobe integral of every glossy pixel, (H, W, ...) float32 images (0 off the mask).

    Attributes
    ----------
    mask : (H, W) bool
        The pixels integrated over the lobe: reflective, roughness > 0.
    reflection, reflection_stderr : (H, W, 3) float32
        The lobe's mean incoming radiance ``L_r / A`` (linear radiance) and its
        standard error (delta method of the ratio estimate); NaN where fewer
        than 2 samples make it unknown.
    radiance, radiance_stderr : (H, W, 3) float32
        ``L_r = ∫ f_spec L cos dω`` (the mean of ``w L``) and its standard error.
    albedo : (H, W, 3) float32
        ``A = ∫ f_spec cos dω``, the lobe's directional albedo (the mean of ``w``).
    shares : (H, W, 5) float32
        Share of the pixel's valid lobe samples in each of :data:`LOBE_CATEGORIES`.
    valid_samples : (H, W) uint32
        The pixel's valid lobe samples (weight > 0); 0 off the mask and where all fell below the horizon.
    samples : int
        Lobe samples per pixel.
    lobe_rays, hits : int
        Lobe rays traced (valid samples) and those that hit geometry.
    shadow_rays_per_hit : int
        Shading rays at each hit (as :class:`ssrtruth.gt.RenderStats` counts them).
    """

    mask: np.ndarray
    reflection: np.ndarray
    reflection_stderr: np.ndarray
    radiance: np.ndarray
    radiance_stderr: np.ndarray
    albedo: np.ndarray
    shares: np.ndarray
    samples: int
    valid_samples: np.ndarray | None = None
    lobe_rays: int = 0
    hits: int = 0
    shadow_rays_per_hit: int = 0


def _specular_context(mi):
    """A BSDF context that sees the specular (glossy and delta reflection) part only."""
    ctx = mi.BSDFContext()
    ctx.type_mask = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.DeltaReflection
    return ctx


def lobe_integral(scene, camera, materials, gbuffer, *, glossy_samples: int, shading,
                  tolerance: CategoryTolerance | None = None, camera_as_input: bool = False) -> LobeIntegral:
    """Estimate the lobe integral on every reflective pixel with roughness > 0.

    Parameters
    ----------
    scene : ssrtruth.gt.Scene
    camera : ssrtruth.camera.Camera
        The view's camera (as :func:`ssrtruth.gt.camera_for` gives it).
    materials : sequence of ssrtruth.gt.Material
        Per shape, with the mirror overrides applied.
    gbuffer : ssrtruth.buffers.GBuffer
        The view's G-buffer (its ``reflective``, ``roughness``, ``valid`` and
        ``linear_depth`` are read: which pixels, and the categories' depth rule).
    glossy_samples : int
        Lobe samples per pixel, 1-4096.
    shading : ssrtruth.gt.ShadingOptions
        The one shading function's options; its ``samples`` is spread over the
        lobe samples (``ceil(samples / glossy_samples)`` per hit), its ``seed``
        seeds the lattice shifts too.
    tolerance : CategoryTolerance, optional
        The categories' depth rule and facing cosine.
    camera_as_input : bool
        The camera's numbers as kernel inputs (``dr.opaque``), as
        :func:`ssrtruth.gt.render_views` takes them for camera paths: one
        compiled kernel serves every pose. The outputs are the same bit for bit.

    Returns
    -------
    LobeIntegral
    """
    import drjit as dr

    result = _integrate(scene, camera, materials, gbuffer, glossy_samples=glossy_samples, shading=shading,
                        tolerance=tolerance, camera_as_input=camera_as_input)
    # The images are numpy views of the gather kernel's outputs; the lobe kernel's buffers are free: hand
    # them back to the system.
    dr.flush_malloc_cache()
    return result


def _integrate(scene, camera, materials, gbuffer, *, glossy_samples, shading, tolerance,
               camera_as_input) -> LobeIntegral:
    """:func:`lobe_integral` up to the numpy images (its Dr.Jit state is freed when this returns)."""
    import drjit as dr
    import mitsuba as mi

    count = check_glossy_samples(glossy_samples)
    tolerance = tolerance or CategoryTolerance()
    h, w = camera.height, camera.width
    mask = np.asarray(gbuffer.reflective) & (np.asarray(gbuffer.roughness) > 0)
    index = np.flatnonzero(mask).astype(np.uint32)
    lanes = int(index.size)
    empty3 = np.zeros((h, w, 3), dtype=np.float32)
    if lanes == 0:
        return LobeIntegral(mask, empty3, empty3.copy(), empty3.copy(), empty3.copy(), empty3.copy(),
                            np.zeros((h, w, 5), dtype=np.float32), count, np.zeros((h, w), dtype=np.uint32))
    per_hit = max(1, math.ceil(shading.samples / count))
    shader = _Shader(scene, materials, replace(shading, samples=per_hit), lanes)
    zero3 = mi.Color3f(0.0)

    # A camera path's poses as kernel inputs (one compiled kernel), a single view's as literals.
    kernel = _KernelCamera(dr, mi.Float, camera) if camera_as_input else camera
    # The primary hits again, exactly as render_views traces them (same float operations). Tracing them
    # again costs under 1 % of the kernel (one coherent ray per lane against N lobe rays and their shading);
    # keeping the G-buffer kernel's hits would hold a SurfaceInteraction per pixel in memory instead.
    pixel = mi.UInt32(index)
    ray, dir_view, near_distance = pixel_rays(mi, kernel, pixel, w,
                                              eye=None if camera_as_input else camera.eye)
    si = scene.mitsuba.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=True)
    active = si.is_valid()
    bsdf = si.bsdf()
    ctx = _specular_context(mi)

    # G-buffer depth for the categories' occlusion rule (inf where the pixel saw nothing).
    stored_depth = mi.Float(np.where(gbuffer.valid, gbuffer.linear_depth, np.inf).astype(np.float32).ravel())
    generator = lattice_generator(count)
    # One PCG32 stream per pixel (its index), its state from the seed: a different seed, other shifts.
    initial = (0x853C49E6748FEA9B + 0x9E3779B97F4A7C15 * int(shading.seed)) % 2**64
    rng = mi.PCG32(lanes, mi.UInt64(initial), mi.UInt64(pixel))
    shift_u, shift_v = rng.next_float32(), rng.next_float32()
    inverse_count = dr.opaque(mi.Float, 1.0 / count)

    def body(state):
        (k, rng, sampler, mean_a, mean_b, m_aa, m_bb, m_ab, valid_n, hit_n, shares) = state
        # The lattice point k, shifted: u_k = frac(k/N + s_u), v_k = frac((k g mod N)/N + s_v).
        u = mi.Float(k) * inverse_count + shift_u
        v = mi.Float((k * dr.opaque(mi.UInt32, generator)) % dr.opaque(mi.UInt32, count)) * inverse_count + shift_v
        u, v = u - dr.floor(u), v - dr.floor(v)
        sample, weight = bsdf.sample(ctx, si, rng.next_float32(), mi.Point2f(u, v), active)
        ok = active & (sample.pdf > 0) & (dr.max(weight) > 0) & dr.all(dr.isfinite(weight))
        ray = si.spawn_ray(si.to_world(sample.wo))
        si2 = scene.mitsuba.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=False, active=ok)
        hit = ok & si2.is_valid()
        escaped = ok & ~si2.is_valid()
        radiance, _ = shader.radiance(si2, hit, coherent=False)
        radiance = dr.select(hit, radiance, shader.environment(ray.d, escaped))
        a = dr.select(ok, weight * radiance, zero3)
        b = dr.select(ok, weight, zero3)

        # Welford's update of the means and co-moments of (a, b), over all N samples (invalid ones are 0).
        k1 = k + 1
        scale = 1.0 / mi.Float(k1)
        da, db = a - mean_a, b - mean_b
        mean_a = mean_a + da * scale
        mean_b = mean_b + db * scale
        m_aa = m_aa + da * (a - mean_a)
        m_bb = m_bb + db * (b - mean_b)
        m_ab = m_ab + da * (b - mean_b)

        # The categories of truth_categories, per lobe sample.
        p = mi.Vector3f(*kernel.point_to_view(si2.p.x, si2.p.y, si2.p.z))
        gn_world = si2.n * dr.select(dr.dot(si2.n, -ray.d) >= 0, 1.0, -1.0)
        n = mi.Vector3f(*kernel.rotate_to_view(gn_world.x, gn_world.y, gn_world.z))
        hx, hy, _ = kernel.project(p.x, p.y, p.z)
        inside = hit & (p.z < -kernel.near) & (hx >= 0) & (hx < w) & (hy >= 0) & (hy < h) & (-p.z <= kernel.far)
        facing_away = dr.dot(n, p) > tolerance.facing_cosine * dr.norm(p)
        col = mi.UInt32(dr.clip(dr.floor(hx), 0, w - 1))
        row = mi.UInt32(dr.clip(dr.floor(hy), 0, h - 1))
        stored = dr.gather(mi.Float, stored_depth, row * w + col, inside)
        centre = mi.Vector3f(*kernel.ray_direction(mi.Float(col) + 0.5, mi.Float(row) + 0.5))
        t = dr.dot(n, p) / dr.dot(n, centre)
        plane = -t * centre.z
        # Edge-on planes never meet the pixel's ray: compare with the hit's own depth there.
        plane = dr.select(dr.isfinite(plane) & (t > 0), plane, -p.z)
        occluded = inside & ~facing_away & (stored < plane * (1.0 - tolerance.depth_relative))
        backface = inside & facing_away
        offscreen = hit & ~inside
        visible = inside & ~facing_away & ~occluded
        shares = [s + dr.select(flag, 1.0, 0.0) for s, flag in zip(shares, (escaped, offscreen, backface, occluded,
                                                                           visible))]
        valid_n = valid_n + dr.select(ok, 1, 0)
        hit_n = hit_n + dr.select(hit, 1, 0)
        return (k1, rng, sampler, mean_a, mean_b, m_aa, m_bb, m_ab, valid_n, hit_n, shares)

    state = (mi.UInt32(0), rng, shader.sampler, mi.Color3f(0.0), mi.Color3f(0.0), mi.Color3f(0.0),
             mi.Color3f(0.0), mi.Color3f(0.0), mi.UInt32(0), mi.UInt32(0), [mi.Float(0.0) for _ in range(5)])
    if shader.sampler is None:  # delta lights only: no shading sampler to carry through the loop
        state = state[:2] + (mi.UInt32(0),) + state[3:]
    result = _loop(dr, mi, state, count, body)
    (_, _, _, mean_a, mean_b, m_aa, m_bb, m_ab, valid_n, hit_n, shares) = result

    # Ratio R = mean(a) / mean(b); Var(R) ~ (Var a - 2 R Cov(a, b) + R^2 Var b) / (N mean(b)^2) (delta method).
    ratio = dr.select(mean_b > 0, mean_a / mean_b, 0.0)
    if count > 1:
        unbiased = dr.opaque(mi.Float, 1.0 / ((count - 1) * count))
        spread = dr.maximum(m_aa - 2.0 * ratio * m_ab + ratio * ratio * m_bb, 0.0) * unbiased
        ratio_stderr = dr.select(mean_b > 0, dr.sqrt(spread) / mean_b, 0.0)
        radiance_stderr = dr.sqrt(dr.maximum(m_aa, 0.0) * unbiased)
    else:
        ratio_stderr = radiance_stderr = dr.full(mi.Color3f, dr.nan, lanes)  # one sample: no spread
    valid_f = mi.Float(valid_n)
    share_values = [dr.select(valid_n > 0, s / valid_f, 0.0) for s in shares]
    stacked_shares = dr.ravel(mi.ArrayXf(share_values), order="F")
    compact = [dr.ravel(x, order="F") for x in (ratio, ratio_stderr, mean_a, radiance_stderr, mean_b)]
    dr.eval(*compact, stacked_shares, valid_n, hit_n)
    # A second, cheap kernel over the full image gathers the lanes into (H, W, C) images (0 off the mask),
    # whose numpy arrays are views of its memory: scattering the lanes into numpy images instead cost
    # 0.1-0.2 s at 1280x720. (Scatters into full-size targets split into one kernel per target, each
    # running the whole lobe loop again.)
    lane_of_pixel = np.full(h * w, lanes, dtype=np.uint32)
    lane_of_pixel[index] = np.arange(lanes, dtype=np.uint32)
    lane = mi.UInt32(lane_of_pixel)
    none = dr.opaque(mi.UInt32, lanes)  # a literal would compile these gathers again for every lane count

    def full(values, channels, kind=mi.Float):
        # Pixel-major channels: the image's element e is channel e % C of pixel e // C.
        element = dr.arange(mi.UInt32, h * w * channels)
        source = dr.gather(mi.UInt32, lane, element // channels)
        inside = source < none
        if channels == 1:
            return dr.gather(kind, values, source, inside)
        return dr.gather(kind, values, source * channels + element % channels, inside)

    outputs = [full(flat, 3) for flat in compact] + [full(stacked_shares, 5), full(valid_n, 1, mi.UInt32)]
    dr.eval(*outputs)
    dr.sync_thread()
    images = [flat.numpy().reshape(h, w, 3) for flat in outputs[:5]]
    valid_samples = outputs[6].numpy().reshape(h, w)
    lobe_rays = int(np.sum(valid_samples, dtype=np.int64))
    hits = int(np.sum(hit_n.numpy(), dtype=np.int64))
    return LobeIntegral(mask=mask, reflection=images[0], reflection_stderr=images[1], radiance=images[2],
                        radiance_stderr=images[3], albedo=images[4], shares=outputs[5].numpy().reshape(h, w, 5),
                        samples=count, valid_samples=valid_samples, lobe_rays=lobe_rays, hits=hits,
                        shadow_rays_per_hit=shader.shadow_rays_per_hit())


def _loop(dr, mi, state, count, body):
    """The N lobe samples in one symbolic loop (one kernel whatever N, as the shading samples)."""
    def cond(*values):
        return values[0] < dr.opaque(mi.UInt32, count)

    def step(*values):
        return body(values)

    labels = ("k", "rng", "sampler", "mean_a", "mean_b", "m_aa", "m_bb", "m_ab", "valid_n", "hit_n", "shares")
    return dr.while_loop(state, cond, step, labels=labels, label="ssrtruth glossy lobe samples")
