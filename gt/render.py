"""Ground truth from Mitsuba: G-buffer, exact mirror reflections, cubemap.

Everything is one sample at each pixel centre, traced as Dr.Jit wavefronts over
``scene.ray_intersect`` and shaded by one function, :meth:`_Shader.radiance`
(docs/ARCHITECTURE.md, "What ground truth means"). Camera math (pixel rays, view space,
depth) is done by :class:`ssrtruth.camera.Camera` in numpy; the kernels only
trace and shade in world space.

Delta lights (point, spot, directional) shade exactly. Area lights and lighting
environments are Monte Carlo: N seeded samples per shaded point, each a
direction from every such emitter and one from the BSDF's diffuse lobe,
combined by multiple importance sampling (the power heuristic, as Mitsuba's
``direct`` integrator); each radiance comes with the standard error of its
estimate (``GBuffer.color_stderr``, ``Truth.reflection_stderr``).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from ssrtruth.buffers import NO_SHAPE, Cubemap, GBuffer, Truth
from ssrtruth.camera import Camera, check_size, farthest_corner_distance
from ssrtruth.cube import texel_directions
from ssrtruth.exceptions import InputError
from ssrtruth.optics import composite, schlick_fresnel

from .materials import Material, shape_materials
from .scene import Scene, load_scene
from .sensor import camera_from_sensor

_log = logging.getLogger("ssrtruth")

__all__ = ["ShadingOptions", "DEFAULT_SAMPLES", "check_samples", "SHADING_MODES", "DEFAULT_PATH_DEPTH",
           "MAX_PATH_DEPTH", "RenderStats", "render", "render_views", "render_cubemap", "default_probe", "camera_for"]

#: Default Monte Carlo sample count (``ShadingOptions.samples``, ``--samples``), measured on the
#: bundled scenes with their point lights made spherical area lights (r = 0.15 m, same power;
#: 320x180, 2 shared cores). The noise floor (sqrt(2/pi) times the truth's mean standard error on
#: reflective pixels) over the screen method's mean absolute error on visible/correct pixels is, at
#: 256 samples, 0.009 / 0.17 / 0.10 / 0.13 / 0.06 (mirror-sphere, cornell-mirror, atrium,
#: table-room, nave; 0.02-0.29 at 64); with the fetched G-buffer colour's noise on those same
#: pixels, against their noise-free error, 0.05 / 0.27 / 0.09 / 0.23 / 0.08. Under a tenth
#: everywhere takes 1024 samples (about 2048 for the second measure): 4-8x the time of 256, which
#: already takes 1-4.5 min for a 1080p area-lit bundled scene on 2 cores (45 s at 64 for the
#: atrium). Correct SSR reflections of diffuse surfaces err only by the hit pixel's offset (under
#: 0.002 on cornell-mirror and table-room), so noise is large beside them. Lit by the environment,
#: the floor stays at 0.09-0.59 of that error at 256 samples.
DEFAULT_SAMPLES = 256
#: Largest sample count accepted (a 4096-sample 1080p render takes hours on 2 cores).
MAX_SAMPLES = 4096


def check_samples(samples) -> int:
    """``samples`` as an int, or :class:`InputError` naming the parameter."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or not 1 <= samples <= MAX_SAMPLES:
        raise InputError.for_parameter("samples", samples, f"must be an integer between 1 and {MAX_SAMPLES}")
    return int(samples)


#: The one shading function's modes (``ShadingOptions.shading``, ``--shading``): ``direct`` (emission and
#: direct light through the non-specular part) and ``path`` (emission and everything Mitsuba's path tracer
#: brings through the non-specular part: direct and indirect light).
SHADING_MODES = ("direct", "path")
#: Default longest light path of ``path`` shading, in segments from the viewer of the shaded point
#: (Mitsuba's ``max_depth`` convention: 2 is direct light only, 3 adds one indirect bounce). 4 (two
#: indirect bounces) lit 99 % of the pixels that direct light leaves black in tests/test_gt_shading.py's
#: room lit through a window (depth 3: 73 %), at most 5 more rays per path sample (``2 D - 3``).
DEFAULT_PATH_DEPTH = 4
#: Longest accepted (each segment beyond the second traces two more rays per sample).
MAX_PATH_DEPTH = 64


def check_path_depth(path_depth) -> int:
    """``path_depth`` as an int (2-64), or :class:`InputError` naming the parameter."""
    if isinstance(path_depth, bool) or not isinstance(path_depth, (int, np.integer)) \
            or not 2 <= path_depth <= MAX_PATH_DEPTH:
        raise InputError.for_parameter("path_depth", path_depth, f"must be an integer between 2 (direct light "
                                       f"only) and {MAX_PATH_DEPTH}")
    return int(path_depth)


def check_shading(shading) -> str:
    """``shading`` if one of :data:`SHADING_MODES`, else :class:`InputError` naming the parameter."""
    if shading not in SHADING_MODES:
        raise InputError.for_parameter("shading", shading, f"must be one of {', '.join(SHADING_MODES)}")
    return shading


@dataclass(frozen=True)
class ShadingOptions:
    """Options of the one shading function.

    Attributes
    ----------
    environment_lighting : bool, optional
        Environment emitters light surfaces (Monte Carlo); default: the scene's
        choice (:attr:`Scene.environment_lighting`).
    samples : int
        Monte Carlo samples per shaded point, 1-4096: each sample is one
        direction drawn from every non-delta emitter (area lights,
        environments) plus one drawn from the BSDF's diffuse lobe, combined by
        multiple importance sampling. Point, spot and directional lights are
        exact (one deterministic shadow ray each). The standard error of the
        estimate is computed from the samples' spread, so it needs 2 or more.
    seed : int
        Seed of the sampler for those samples (renders are deterministic).
    mis : bool
        Combine emitter and BSDF sampling with the power heuristic (default).
        False samples the emitters only (the estimator before MIS; kept to
        measure what MIS gains).
    shading : {"direct", "path"}
        ``direct`` (default): emission plus direct light through the BSDF's
        non-specular part. ``path``: plus the indirect light through that
        part: each of the ``samples`` also draws a direction from the
        non-specular lobe and adds what Mitsuba's ``path`` integrator returns
        along it (``max_depth = path_depth - 1``, emission at its first hit
        hidden: that light is the direct term's; Russian roulette off), so
        the estimate stays Monte Carlo with its standard error even where
        only delta lights shine. Every emitter lights, as in the path tracer:
        the environment too (``environment_lighting`` False is refused).
    path_depth : int
        ``path`` shading's longest light path in segments from the viewer of
        the shaded point (Mitsuba's ``max_depth`` convention), 2-64: 2 is
        direct light only, 3 adds one indirect bounce. Default
        :data:`DEFAULT_PATH_DEPTH`.
    """

    environment_lighting: bool | None = None
    samples: int = DEFAULT_SAMPLES
    seed: int = 0
    mis: bool = True
    shading: str = "direct"
    path_depth: int = DEFAULT_PATH_DEPTH

    def __post_init__(self):
        check_samples(self.samples)
        check_shading(self.shading)
        check_path_depth(self.path_depth)
        if self.shading == "path" and self.environment_lighting is False:
            raise InputError.for_parameter("environment_lighting", False, "path shading lights with every "
                                           "emitter, the environment included")


@dataclass
class RenderStats:
    """Counts and timings of one :func:`render` call (for the benchmark)."""

    pixels: int = 0
    primary_rays: int = 0
    mirror_rays: int = 0
    cubemap_rays: int = 0
    #: Upper bound of the shading rays: per shaded hit, one shadow ray per delta light, and per sample one
    #: shadow ray per non-delta emitter plus one BSDF ray (lights facing away trace none).
    shadow_rays: int = 0
    #: The glossy truth (:mod:`ssrtruth.gt.glossy`): its pixels, lobe samples per pixel, lobe rays traced,
    #: their shading rays (counted as ``shadow_rays`` counts them, and included there) and seconds.
    glossy_pixels: int = 0
    glossy_samples: int = 0
    glossy_rays: int = 0
    glossy_shadow_rays: int = 0
    seconds_views: float = 0.0
    seconds_cubemap: float = 0.0
    seconds_glossy: float = 0.0


# --------------------------------------------------------------------- kernels
def _vector(mi, array: np.ndarray):
    """(N, 3) numpy -> mi.Vector3f."""
    a = np.ascontiguousarray(array, dtype=np.float32)
    return mi.Vector3f(a[:, 0], a[:, 1], a[:, 2])


def _numpy3(value) -> np.ndarray:
    """mi 3-vector -> (N, 3) float32 numpy."""
    return np.ascontiguousarray(value.numpy().T, dtype=np.float32)


class _Shader:
    """The shading function ``radiance(x, wo)`` and per-shape lookups for one scene."""

    def __init__(self, scene: Scene, materials: Sequence[Material], options: ShadingOptions, wavefront: int):
        import drjit as dr
        import mitsuba as mi

        self.mi, self.dr = mi, dr
        self.scene = scene.mitsuba
        env_lighting = scene.environment_lighting if options.environment_lighting is None \
            else options.environment_lighting
        # Path shading lights with every emitter, as Mitsuba's path tracer (which it calls) does.
        self.indirect = options.shading == "path" and options.path_depth > 2
        env_lighting = env_lighting or options.shading == "path"
        self.delta_emitters, self.stochastic_emitters = [], []
        for emitter in self.scene.emitters():
            delta = _is_delta(mi, emitter)
            # Environments (envmap, constant) light surfaces only when asked. A
            # directional light is flagged Infinite too, but it is a delta light
            # (a sun): it always lights, exactly, with shadow rays.
            environment = mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite) and not delta
            if environment and not env_lighting:
                continue
            (self.delta_emitters if delta else self.stochastic_emitters).append(emitter)
        # BSDF-sampled rays that escape see the environment only where it lights.
        env = self.scene.environment()
        self.environment_lights = bool(env_lighting) and env is not None and not _is_delta(mi, env)
        self.stochastic = bool(self.stochastic_emitters)
        self.options = options
        self.sampler = None
        if self.stochastic or self.indirect:
            self.sampler = mi.load_dict({"type": "independent"})
            self.sampler.seed(options.seed, wavefront)
        self.path_integrator = None
        if self.indirect:
            # Segments after the first (x -> y): max_depth counts from y's ray; Russian roulette would start
            # at rr_depth, never reached. Emitters stay visible: hide_emitters would not only drop y's own
            # emission (the direct term's, subtracted in _indirect_sample) but let the first ray pass
            # through area lights to what lies behind them (Mitsuba 3.9).
            self.path_integrator = mi.load_dict({"type": "path", "max_depth": options.path_depth - 1,
                                                 "rr_depth": options.path_depth, "hide_emitters": False})

        # Registry id of a shape pointer -> index into scene.shapes().
        shapes = self.scene.shapes()
        # Without area lights no hit emits: the emission lookup (a call on every hit's emitter pointer, all
        # null) is left out of the kernels, its zero added exactly as before.
        self.shape_emitters = any(shape.is_emitter() for shape in shapes)
        registry = shape_registry_ids(shapes)
        table = np.full(max(registry, default=0) + 1, 0xFFFFFFFF, dtype=np.uint32)
        table[registry] = np.arange(len(shapes), dtype=np.uint32)
        self.index_table = mi.UInt32(table)
        self.reflective_table = mi.UInt32(np.array([m.reflective for m in materials], dtype=np.uint32))
        self.roughness_table = mi.Float(np.array([m.roughness for m in materials], dtype=np.float32))
        r0 = np.array([m.r0 for m in materials], dtype=np.float32).reshape(-1, 3)
        self.r0_tables = [mi.Float(np.ascontiguousarray(r0[:, c])) for c in range(3)]

    def shadow_rays_per_hit(self) -> int:
        """Shading rays per shaded hit: delta lights' shadow rays, and per sample the emitters' plus a BSDF ray
        (and with path shading at most ``2 path_depth - 3`` more: the indirect ray, then a light sample and a
        continuation at each later vertex)."""
        per_sample = len(self.stochastic_emitters) + (1 if self.options.mis and self.stochastic else 0)
        if self.indirect:
            per_sample += 2 * self.options.path_depth - 3
        return len(self.delta_emitters) + self.options.samples * per_sample

    def shape_index(self, si, active):
        dr, mi = self.dr, self.mi
        registry = dr.reinterpret_array(mi.UInt32, si.shape)
        return dr.gather(mi.UInt32, self.index_table, registry, active)

    def is_reflective(self, index, active):
        dr, mi = self.dr, self.mi
        ok = active & (index != 0xFFFFFFFF)
        return ok & (dr.gather(mi.UInt32, self.reflective_table, index, ok) != 0)

    def environment(self, direction, active):
        """Radiance arriving from the environment along ``direction`` (world)."""
        dr, mi = self.dr, self.mi
        env = self.scene.environment()
        if env is None:
            return mi.Color3f(0.0)
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = -direction
        return dr.select(active, env.eval(si, active), mi.Color3f(0.0))

    def radiance(self, si, active, *, coherent: bool = True):
        """Emission + direct (with path shading, and indirect) light through the BSDF's diffuse part at ``si``,
        seen from ``si.wi``.

        ``coherent`` tells Embree whether the delta lights' shadow rays of neighbouring lanes travel together
        or not; the answers are the same but for rays grazing an edge, the speed is not. Primary hits and the mirror truth's reflected hits
        keep the hint (mostly planar mirrors: neighbours stay together; no change measured on atrium); the
        glossy truth's lobe hits drop it: with it, its kernel took 4.15 s instead of 3.53 s (glossy-strips,
        1280x720, 64 samples, the two alternating in one process).

        Returns
        -------
        value : mi.Color3f
            The estimate (linear radiance), 0 where not ``active``.
        stderr : mi.Color3f
            Standard error of ``value`` per channel, ``sqrt(s^2 / N)`` with
            ``s^2`` the unbiased variance of the N per-sample estimates: 0 where
            only delta lights shine or not ``active``, NaN where it cannot be
            estimated (one sample).
        """
        dr, mi = self.dr, self.mi
        zero = mi.Color3f(0.0)
        # A new array, not ``zero``: the += below updates it in place.
        result = dr.select(active, si.emitter(self.scene, active).eval(si, active), zero) if self.shape_emitters \
            else mi.Color3f(0.0)
        bsdf = si.bsdf()
        ctx = _diffuse_context(mi)
        for emitter in self.delta_emitters:
            ds, weight = emitter.sample_direction(si, mi.Point2f(0.5), active)
            contribution = bsdf.eval(ctx, si, si.to_local(ds.d), active & (ds.pdf > 0)) * weight
            # Shadow rays only where the light would contribute (faces it, inside a spot's cone).
            lit = active & (ds.pdf > 0) & (dr.max(contribution) > 0)
            lit &= ~self.scene.ray_test(si.spawn_ray_to(ds.p), coherent=coherent, active=lit)
            result += dr.select(lit, contribution, zero)
        if not (self.stochastic or self.indirect):
            return result, dr.zeros(mi.Color3f, dr.width(active))  # exact: no standard error

        # The N samples run in one symbolic loop (one kernel whatever N), and
        # their mean and spread are accumulated with Welford's update: the
        # naive sum of squares minus the squared sum cancels catastrophically
        # in float32 when the spread is small against the mean.
        count = self.options.samples

        def body(sampler, k, mean, m2):
            z = self._one_sample(si, bsdf, ctx, sampler, active) if self.stochastic else mi.Color3f(0.0)
            if self.indirect:
                z = z + self._indirect_sample(si, bsdf, ctx, sampler, active)
            k = k + 1
            d = z - mean
            mean = mean + d / mi.Float(k)
            m2 = m2 + d * (z - mean)
            return sampler, k, mean, m2

        state = (self.sampler, mi.UInt32(0), mi.Color3f(0.0), mi.Color3f(0.0))
        _, _, mean, m2 = dr.while_loop(state, lambda sampler, k, mean, m2: k < dr.opaque(mi.UInt32, count), body,
                                       labels=("sampler", "k", "mean", "m2"), label="ssrtruth shading samples")
        if count > 1:
            # Opaque, like the loop's count: a literal would recompile the fused render kernel for every N.
            stderr = dr.sqrt(dr.maximum(m2, 0.0) * dr.opaque(mi.Float, 1.0 / ((count - 1) * count)))
        else:
            stderr = mi.Color3f(dr.nan)
        return result + dr.select(active, mean, zero), dr.select(active, stderr, zero)

    def _one_sample(self, si, bsdf, ctx, sampler, active):
        """One sample of the non-delta lighting: a direction from every such emitter and, with MIS,
        one from the BSDF's diffuse lobe, weighted by the power heuristic as Mitsuba's ``direct`` and
        ``path`` integrators weigh them (Veach's thesis, 1997, chapter 9). Each emitter and the BSDF draw the
        same number of samples, so the weights need no sample-count fractions."""
        dr, mi = self.dr, self.mi
        mis = self.options.mis
        zero = mi.Color3f(0.0)
        z = mi.Color3f(0.0)
        for emitter in self.stochastic_emitters:
            ds, weight = emitter.sample_direction(si, sampler.next_2d(active), active)
            wo = si.to_local(ds.d)
            ok = active & (ds.pdf > 0)
            contribution = bsdf.eval(ctx, si, wo, ok) * weight
            if mis:
                contribution *= _power_heuristic(dr, ds.pdf, bsdf.pdf(ctx, si, wo, ok))
            lit = ok & (dr.max(contribution) > 0)
            lit &= ~self.scene.ray_test(si.spawn_ray_to(ds.p), coherent=False, active=lit)
            z += dr.select(lit, contribution, zero)
        if mis:
            sample, weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
            ok = active & (sample.pdf > 0) & (dr.max(weight) > 0)
            ray = si.spawn_ray(si.to_world(sample.wo))
            hit = self.scene.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=False, active=ok)
            # An escaped ray's "emitter" is the environment, which lights only when asked.
            emitter = hit.emitter(self.scene, ok)
            seen = ok & (emitter != None)  # a Dr.Jit pointer array, compared lane by lane
            if not self.environment_lights:
                seen &= hit.is_valid()
            radiance = emitter.eval(hit, seen)
            # Density of the emitter strategy for the same direction (per emitter: each draws its own samples).
            pdf_emitter = emitter.pdf_direction(si, mi.DirectionSample3f(self.scene, hit, si), seen)
            z += dr.select(seen, weight * radiance * _power_heuristic(dr, sample.pdf, pdf_emitter), zero)
        return z

    def _indirect_sample(self, si, bsdf, ctx, sampler, active):
        """One sample of the indirect light through the diffuse lobe: a BSDF-sampled direction and the
        radiance Mitsuba's path integrator brings back along it, less the emission it meets first (an area
        light's or the environment's: the direct term's, which the integrator adds with weight 1 at its
        first vertex)."""
        dr, mi = self.dr, self.mi
        sample, weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
        ok = active & (sample.pdf > 0) & (dr.max(weight) > 0)
        ray = si.spawn_ray(si.to_world(sample.wo))
        first = self.scene.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=False, active=ok)
        emitter = first.emitter(self.scene, ok)  # the environment where the ray escapes
        seen = ok & (emitter != None)
        emitted = dr.select(seen, emitter.eval(first, seen), mi.Color3f(0.0))
        incoming, _, _ = self.path_integrator.sample(self.scene, sampler, ray, None, ok)
        return dr.select(ok, weight * (mi.Color3f(incoming) - emitted), mi.Color3f(0.0))


def shape_registry_ids(shapes) -> list[int]:
    """Each Mitsuba shape's registry id: what ``dr.reinterpret_array(mi.UInt32, si.shape)`` reads in a kernel."""
    import drjit as dr
    import mitsuba as mi

    return [int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0]) for shape in shapes]


def pixel_rays(mi, kernel, pixel, width: int, *, eye=None):
    """The pixel-centre rays of ``pixel`` (flat indices, ``mi.UInt32``) from the near plane (geometry nearer
    than it is clipped, as in GL): ``(ray, view-space direction, distance from the eye to the near plane)``.

    ``kernel`` is the camera or its :class:`_KernelCamera`; ``eye`` the camera's eye as literals (None: the
    kernel camera's inputs). The G-buffer kernel and the glossy truth trace the same rays with it.
    """
    px = mi.Float(pixel % width) + 0.5
    py = mi.Float(pixel // width) + 0.5
    dir_view = mi.Vector3f(*kernel.ray_direction(px, py))
    world_dir = mi.Vector3f(*kernel.rotate_to_world(dir_view.x, dir_view.y, dir_view.z))
    near_distance = kernel.near / -dir_view.z
    eye = mi.Point3f(*(kernel.eye if eye is None else (float(v) for v in eye)))
    return mi.Ray3f(eye + world_dir * near_distance, world_dir), dir_view, near_distance


def _is_delta(mi, emitter) -> bool:
    """Point, spot, directional: light from one point or direction, shaded exactly."""
    flags = emitter.flags()
    return mi.has_flag(flags, mi.EmitterFlags.DeltaPosition) or mi.has_flag(flags, mi.EmitterFlags.DeltaDirection)


def _diffuse_context(mi):
    """A BSDF context that sees the non-specular (diffuse) part only: specular lobes are the truth's job."""
    ctx = mi.BSDFContext()
    ctx.type_mask = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.DiffuseTransmission
    return ctx


def _power_heuristic(dr, pdf_a, pdf_b):
    """Power-heuristic (exponent 2) weight of strategy a against b at equal sample counts:
    ``a^2 / (a^2 + b^2)``, 0 where undefined (both densities 0, or infinite)."""
    a, b = dr.square(pdf_a), dr.square(pdf_b)
    w = a / (a + b)
    return dr.select(dr.isfinite(w), w, 0.0)


def _ray_flags(mi):
    """What shading needs: UVs (textures), dP/dUV and the shading frame; no normal derivatives."""
    return mi.RayFlags.Minimal | mi.RayFlags.UV | mi.RayFlags.dPdUV | mi.RayFlags.ShadingFrame


def _facing(dr, si, towards):
    """Shading normal turned to the side of ``towards`` (decided by the geometric normal)."""
    sign = dr.select(dr.dot(si.n, towards) >= 0, 1.0, -1.0)
    return si.sh_frame.n * sign


class _KernelCamera:
    """:class:`Camera`'s kernel-side formulas with the camera's numbers as opaque Dr.Jit scalars.

    Python floats are baked into a Dr.Jit kernel as literals, so each new camera pose compiled the whole
    G-buffer and truth kernel again (2-2.5 s on 2 cores, a camera path's every frame); opaque scalars are
    inputs of the kernel, so one compiled kernel serves every pose. Each constant is formed in float64 as
    :class:`Camera`'s formulas form it and rounded once, as the literal was.
    """

    def __init__(self, dr, Float, camera: Camera):
        def opaque(value):
            return dr.opaque(Float, float(value))

        self.width, self.height = camera.width, camera.height
        m = camera.camera_to_world
        self._rotation = [[opaque(m[i, j]) for j in range(3)] for i in range(3)]
        self.eye = [opaque(v) for v in m[:3, 3]]
        self.near, self.far = opaque(camera.near), opaque(camera.far)
        tan_half = math.tan(math.radians(camera.fov_y) / 2.0)
        self._tan_x, self._tan_y = opaque(tan_half * (camera.width / camera.height)), opaque(tan_half)
        n, f = camera.near, camera.far
        self._depth_a, self._depth_b = opaque((f + n) / (f - n)), opaque(2.0 * f * n / (f - n))
        focal = 1.0 / camera.tan_half_fov_y
        self._focal_x, self._focal_y = opaque(focal / camera.aspect), opaque(focal)
        self._sqrt = dr.sqrt

    def ray_direction(self, px, py):
        """As :func:`ssrtruth.camera.pixel_ray_directions`."""
        dx = (px * (2.0 / self.width) - 1.0) * self._tan_x
        dy = (1.0 - py * (2.0 / self.height)) * self._tan_y
        inverse_length = 1.0 / self._sqrt(dx * dx + dy * dy + 1.0)
        return dx * inverse_length, dy * inverse_length, -inverse_length

    def rotate_to_world(self, x, y, z):
        m = self._rotation
        return tuple(m[i][0] * x + m[i][1] * y + m[i][2] * z for i in range(3))

    def rotate_to_view(self, x, y, z):
        m = self._rotation
        return tuple(m[0][i] * x + m[1][i] * y + m[2][i] * z for i in range(3))

    def point_to_view(self, x, y, z):
        e = self.eye
        return self.rotate_to_view(x - e[0], y - e[1], z - e[2])

    def project(self, x, y, z):
        """As :meth:`ssrtruth.camera.Camera.project`."""
        inverse_w = 1.0 / -z
        px = (x * self._focal_x * inverse_w * 0.5 + 0.5) * self.width
        py = (0.5 - y * self._focal_y * inverse_w * 0.5) * self.height
        return px, py, self.window_depth(z)

    def window_depth(self, z_view):
        return (self._depth_a + self._depth_b / z_view) * 0.5 + 0.5


# ---------------------------------------------------------------- public API
def camera_for(scene: Scene, view: str | None = None, size: tuple[int, int] | None = None) -> Camera:
    """The :class:`Camera` of a view, its far plane clipped to the scene's extent."""
    sensor = scene.sensor(view)
    if size is not None:
        size = check_size(*size, name="size")
    camera = camera_from_sensor(sensor, size=size, source=getattr(scene, "source", None))
    bbox = scene.mitsuba.bbox()
    lo, hi = np.array(bbox.min, dtype=np.float64), np.array(bbox.max, dtype=np.float64)
    if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo):
        extent = farthest_corner_distance(camera.eye, bounds_min=lo, bounds_max=hi) * 1.001
        if camera.near < extent < camera.far:
            camera = Camera(camera.width, camera.height, camera.fov_y, camera.near, extent,
                            camera.camera_to_world)
    return camera


class _Globs(tuple):
    """Shape ids or globs, shown space-separated and unquoted, as a command line lists them."""

    def __str__(self) -> str:
        return " ".join(self)


def _as_scene(scene) -> Scene:
    return scene if isinstance(scene, Scene) else load_scene(scene)


def render_views(scene: Scene | str, *, view: str | None = None, size: tuple[int, int] | None = None,
                 mirror: Sequence[str] | None = None, shading: ShadingOptions | None = None,
                 stats: RenderStats | None = None, glossy_samples: int | None = None,
                 glossy: bool = True, camera_as_input: bool = False) -> tuple[GBuffer, Truth]:
    """The G-buffer and the truth of one view (see :func:`render`).

    One Dr.Jit kernel computes every output from the pixel index: pixel rays
    and view-space quantities through the :class:`Camera` formulas, hits and
    shading through Mitsuba. 3-vectors are raveled pixel-major (``x0 y0 z0
    x1 ...``) so that the numpy images are views of Dr.Jit's memory, not copies.
    Where rough reflective pixels are in view (and ``glossy``), a second kernel
    integrates their lobes (:func:`ssrtruth.gt.glossy.lobe_integral`) and the
    truth gets its glossy layers (:func:`render`, ``glossy_samples``).
    With ``camera_as_input`` the camera's numbers are kernel inputs (``dr.opaque``),
    so that a camera path's every pose reuses one compiled kernel; otherwise they
    are literals Dr.Jit folds (a faster kernel, compiled once per view). The
    outputs are the same bit for bit.
    """
    import drjit as dr
    import mitsuba as mi

    scene = _as_scene(scene)
    shading = shading or ShadingOptions()
    if glossy_samples is not None:
        from .glossy import check_glossy_samples

        glossy_samples = check_glossy_samples(glossy_samples)
    camera = camera_for(scene, view, size)
    view_name = view or scene.default_view
    mirror = list(mirror or ()) + list(scene.mirror)
    materials = shape_materials(scene.mitsuba.shapes(), scene.shape_names, mirror)
    h, w = camera.height, camera.width
    n = w * h
    t0 = time.perf_counter()
    shader = _Shader(scene, materials, shading, n)
    zero3 = mi.Color3f(0.0)

    # Camera paths pass the camera's numbers as kernel inputs: one compiled kernel serves every pose. A
    # single render bakes them in as literals, which Dr.Jit folds: measured 0.79 against 0.96 s warm at
    # 1920x1080 on atrium (2 cores), one compile per view (cached on disk across runs).
    kernel = _KernelCamera(dr, mi.Float, camera) if camera_as_input else camera
    ray, dir_view, near_distance = pixel_rays(mi, kernel, dr.arange(mi.UInt32, n), w,
                                              eye=None if camera_as_input else camera.eye)

    si = scene.mitsuba.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=True)
    valid = si.is_valid() & (si.t <= kernel.far / -dir_view.z - near_distance)
    distance = dr.select(valid, near_distance + si.t, kernel.far / -dir_view.z)
    position = dir_view * distance
    depth = dr.select(valid, kernel.window_depth(position.z), 1.0)
    linear_depth = dr.select(valid, -position.z, kernel.far)
    n_world = _facing(dr, si, -ray.d)
    normal = dr.select(valid, mi.Vector3f(*kernel.rotate_to_view(n_world.x, n_world.y, n_world.z)), zero3)
    index = shader.shape_index(si, valid)
    known = valid & (index != 0xFFFFFFFF)
    shape_id = dr.select(known, mi.Int32(index), NO_SHAPE)
    reflective = shader.is_reflective(index, valid)
    color, color_stderr = shader.radiance(si, valid)
    color = dr.select(valid, color, shader.environment(ray.d, ~valid))  # the environment is exact: stderr 0
    albedo = dr.select(valid, si.bsdf().eval_diffuse_reflectance(si, valid), zero3)
    roughness = dr.gather(mi.Float, shader.roughness_table, index, reflective)
    r0 = mi.Color3f(*(dr.gather(mi.Float, table, index, reflective) for table in shader.r0_tables))

    # The exact mirror ray, r = d - 2 (n.d) n with the shading normal.
    n_sh = si.sh_frame.n
    mirror_ray = si.spawn_ray(ray.d - 2.0 * dr.dot(n_sh, ray.d) * n_sh)
    si2 = scene.mitsuba.ray_intersect(mirror_ray, ray_flags=_ray_flags(mi), coherent=True, active=reflective)
    hit = reflective & si2.is_valid()
    escaped = reflective & ~si2.is_valid()
    reflection, reflection_stderr = shader.radiance(si2, hit)
    reflection = dr.select(hit, reflection, shader.environment(mirror_ray.d, escaped))
    hit_position = dr.select(hit, mi.Vector3f(*kernel.point_to_view(si2.p.x, si2.p.y, si2.p.z)), zero3)
    hn_world = _facing(dr, si2, -mirror_ray.d)
    hit_normal = dr.select(hit, mi.Vector3f(*kernel.rotate_to_view(hn_world.x, hn_world.y, hn_world.z)), zero3)
    # The face's own normal decides which side the mirror ray hit (shading normals bend on smooth meshes).
    gn_world = si2.n * dr.select(dr.dot(si2.n, -mirror_ray.d) >= 0, 1.0, -1.0)
    hit_geometric_normal = dr.select(hit, mi.Vector3f(*kernel.rotate_to_view(gn_world.x, gn_world.y, gn_world.z)),
                                     zero3)
    hit_distance = dr.select(hit, si2.t, dr.inf)
    hit_index = shader.shape_index(si2, hit)
    hit_shape = dr.select(hit & (hit_index != 0xFFFFFFFF), mi.Int32(hit_index), NO_SHAPE)
    fresnel = dr.select(reflective, schlick_fresnel(r0, -dr.dot(normal, dir_view)), zero3)
    mixed = composite(color, reflection, fresnel, reflective)

    vectors = {"color": color, "color_stderr": color_stderr, "position": position, "normal": normal,
               "albedo": albedo, "r0": r0, "reflection": reflection, "reflection_stderr": reflection_stderr,
               "hit_position": hit_position, "hit_normal": hit_normal, "hit_geometric_normal": hit_geometric_normal,
               "fresnel": fresnel, "composite": mixed}
    flat = {key: dr.ravel(value, order='F') for key, value in vectors.items()}
    scalars = {"depth": depth, "linear_depth": linear_depth, "roughness": roughness, "shape_id": shape_id,
               "valid": valid, "reflective": reflective, "hit": hit, "hit_distance": hit_distance,
               "hit_shape": hit_shape}
    dr.eval(*flat.values(), *scalars.values())
    dr.sync_thread()
    out = {key: value.numpy().reshape(h, w, 3) for key, value in flat.items()}
    out.update({key: value.numpy().reshape(h, w) for key, value in scalars.items()})
    rays_per_hit = shader.shadow_rays_per_hit()
    del flat, scalars, vectors, si, si2, ray, mirror_ray, hit_geometric_normal, shader  # the sampler's state too
    # The numpy images are views of the evaluated outputs; the kernel's other
    # buffers are free now: hand Dr.Jit's cached blocks back to the system.
    dr.flush_malloc_cache()

    gbuffer = GBuffer(camera=camera, color=out["color"], position=out["position"], normal=out["normal"],
                      depth=out["depth"], linear_depth=out["linear_depth"], albedo=out["albedo"],
                      reflective=out["reflective"], roughness=out["roughness"], r0=out["r0"],
                      shape_id=out["shape_id"], valid=out["valid"], shape_names=scene.shape_names,
                      color_stderr=out["color_stderr"])
    truth = Truth(reflection=out["reflection"], hit=out["hit"], hit_position=out["hit_position"],
                  hit_normal=out["hit_normal"], hit_geometric_normal=out["hit_geometric_normal"],
                  hit_distance=out["hit_distance"], hit_shape=out["hit_shape"], fresnel=out["fresnel"],
                  composite=out["composite"], reflection_stderr=out["reflection_stderr"])
    reflective_count = int(np.count_nonzero(gbuffer.reflective))
    if reflective_count == 0 and not mirror:
        raise InputError.for_parameter("mirror", None, f"scene {scene.name!r} view {view_name!r} has no reflective "
                                       "surface in view; name shapes (ids or globs) to make perfect mirrors")
    if reflective_count == 0:
        raise InputError.for_parameter("mirror", _Globs(mirror), "the mirrored shapes are not in view "
                                       f"{view_name!r} of scene {scene.name!r}")
    if stats is not None:
        stats.pixels = stats.primary_rays = n
        stats.mirror_rays = reflective_count
        hits = int(np.count_nonzero(gbuffer.valid)) + int(np.count_nonzero(truth.hit))
        stats.shadow_rays += hits * rays_per_hit
        stats.seconds_views = time.perf_counter() - t0
    if glossy:
        truth = _glossy_truth(scene, camera, materials, gbuffer, truth, glossy_samples, shading, stats,
                              camera_as_input=camera_as_input)
    return gbuffer, truth


def _glossy_truth(scene, camera, materials, gbuffer: GBuffer, truth: Truth, glossy_samples, shading, stats, *,
                  camera_as_input: bool = False):
    """``truth`` with its glossy layers where rough reflective pixels are in view, else ``truth`` itself.

    On mirror pixels the glossy layers repeat the mirror ray's reflection and standard error, and the
    lobe shares are its category (one sample, share 1), as on the rare rough pixels none of whose lobe
    samples was valid (all below the horizon); the composite changes on the other rough pixels only.
    """
    from ssrtruth.categories import truth_categories

    from .glossy import DEFAULT_GLOSSY_SAMPLES, lobe_integral

    rough = gbuffer.reflective & (gbuffer.roughness > 0)
    if not rough.any():
        if glossy_samples is not None:
            _log.warning(f"glossy samples {glossy_samples}: no rough reflective surface in view; "
                         "the truth is the mirror ray")
        return truth
    count = DEFAULT_GLOSSY_SAMPLES if glossy_samples is None else glossy_samples
    alphas = gbuffer.roughness[rough]
    _log.info(f"glossy truth: {int(rough.sum())} rough reflective pixels (alpha {alphas.min():.3g}-"
              f"{alphas.max():.3g}), {count} lobe samples each")
    t0 = time.perf_counter()
    lobe = lobe_integral(scene, camera, materials, gbuffer, glossy_samples=count, shading=shading,
                         camera_as_input=camera_as_input)
    # A lobe without one valid sample (all below the horizon: grazing views) keeps the mirror ray.
    rough &= lobe.valid_samples > 0
    # Flat pixel indices: gathers and scatters of the rough pixels only, not selects over the whole image.
    where = np.flatnonzero(rough)
    glossy, glossy_stderr = truth.reflection.copy(), truth.reflection_stderr.copy()
    glossy.reshape(-1, 3)[where] = lobe.reflection.reshape(-1, 3)[where]
    glossy_stderr.reshape(-1, 3)[where] = lobe.reflection_stderr.reshape(-1, 3)[where]
    # The mirror ray's category (share 1) where the lobe is not used; 0 off the reflective pixels.
    shares = np.zeros(lobe.shares.shape, dtype=np.float32)
    if (gbuffer.reflective & ~rough).any():
        categories = truth_categories(gbuffer, truth)
        shares[...] = categories[..., None] == np.arange(1, 6, dtype=np.uint8)
    shares.reshape(-1, 5)[where] = lobe.shares.reshape(-1, 5)[where]
    composite_image = truth.composite.copy()
    # Only the rough pixels change: the mirror pixels keep the kernel's values bit for bit.
    composite_image.reshape(-1, 3)[where] = composite(gbuffer.color.reshape(-1, 3)[where],
                                                      glossy.reshape(-1, 3)[where],
                                                      truth.fresnel.reshape(-1, 3)[where], True)
    if stats is not None:
        stats.glossy_pixels = int(lobe.mask.sum())
        stats.glossy_samples = count
        stats.glossy_rays = lobe.lobe_rays
        stats.glossy_shadow_rays = lobe.hits * lobe.shadow_rays_per_hit
        stats.shadow_rays += stats.glossy_shadow_rays
        stats.seconds_glossy = time.perf_counter() - t0
    return replace(truth, composite=composite_image, glossy=glossy, glossy_stderr=glossy_stderr,
                   lobe_shares=shares)


def _shape_area_normal(mi, shape, samples: int = 4096) -> tuple[np.ndarray, float]:
    """Area-weighted mean normal (unnormalised, times area) of a shape, by uniform sampling."""
    k = int(math.sqrt(samples))
    u = (np.arange(k) + 0.5) / k
    uu, vv = np.meshgrid(u, u)
    ps = shape.sample_position(0.0, mi.Point2f(uu.ravel().astype(np.float32), vv.ravel().astype(np.float32)))
    normals = _numpy3(ps.n).astype(np.float64)
    area = float(shape.surface_area()[0])
    return normals.mean(axis=0) * area, area


def default_probe(scene: Scene, materials: Sequence[Material]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Default cubemap probe and box proxy (README.md, the cubemap section).

    The probe is the centre of the reflective shapes' bounds, lifted along their
    area-weighted mean normal halfway to the scene's bounds; the proxy is the
    scene's bounds. Without reflective shapes, the scene's centre.

    Returns
    -------
    probe, proxy_min, proxy_max : (3,) float64 arrays, world space.
    """
    import mitsuba as mi

    bbox = scene.mitsuba.bbox()
    lo, hi = np.array(bbox.min, dtype=np.float64), np.array(bbox.max, dtype=np.float64)
    shapes = scene.mitsuba.shapes()
    reflective = [s for s, m in zip(shapes, materials) if m.reflective]
    if not reflective:
        return (lo + hi) / 2, lo, hi
    r_lo = np.min([np.array(s.bbox().min, dtype=np.float64) for s in reflective], axis=0)
    r_hi = np.max([np.array(s.bbox().max, dtype=np.float64) for s in reflective], axis=0)
    centre = (r_lo + r_hi) / 2
    weighted = np.zeros(3)
    for s in reflective:
        wn, _ = _shape_area_normal(mi, s)
        weighted += wn
    norm = np.linalg.norm(weighted)
    if norm < 1e-6 * max(1.0, sum(float(s.surface_area()[0]) for s in reflective)):
        return centre, lo, hi  # closed reflective shapes: no preferred side
    normal = weighted / norm
    # Distance from the centre along the normal to the scene's bounds.
    with np.errstate(divide="ignore", invalid="ignore"):
        t_planes = np.where(normal > 0, (hi - centre) / normal, np.where(normal < 0, (lo - centre) / normal, np.inf))
    reach = float(np.min(t_planes))
    lift = 0.5 * reach if np.isfinite(reach) and reach > 0 else 0.0
    return centre + normal * lift, lo, hi


def render_cubemap(scene: Scene | str, *, probe=None, proxy=None, resolution: int = 256,
                   mirror: Sequence[str] | None = None, shading: ShadingOptions | None = None,
                   stats: RenderStats | None = None) -> Cubemap:
    """Six faces seen from ``probe`` with the same shading as the G-buffer.

    Parameters
    ----------
    probe : (3,) array, optional
        World-space capture point; default :func:`default_probe`.
    proxy : ((3,), (3,)), optional
        ``(min, max)`` of the box proxy; default: the scene's bounds.
    resolution : int
        Face size in texels, 1-4096.
    """
    import drjit as dr
    import mitsuba as mi

    scene = _as_scene(scene)
    if not 1 <= int(resolution) <= 4096 or int(resolution) != resolution:
        raise InputError(f"cubemap resolution {resolution}: must be an integer between 1 and 4096")
    shading = shading or ShadingOptions()
    mirror = list(mirror or ()) + list(scene.mirror)
    materials = shape_materials(scene.mitsuba.shapes(), scene.shape_names, mirror)
    default_p, lo, hi = default_probe(scene, materials)
    probe = default_p if probe is None else np.asarray(probe, dtype=np.float64).reshape(3)
    if proxy is not None:
        lo, hi = (np.asarray(v, dtype=np.float64).reshape(3) for v in proxy)
        if not np.all(hi > lo):
            raise InputError(f"cubemap proxy {lo.tolist()} .. {hi.tolist()}: max must exceed min on every axis")
    if not np.all(np.isfinite(probe)):
        raise InputError(f"cubemap probe {probe.tolist()}: must be finite")
    t0 = time.perf_counter()
    n = int(resolution)
    dirs = texel_directions(n).reshape(-1, 3)
    shader = _Shader(scene, materials, shading, dirs.shape[0])
    ray = mi.Ray3f(mi.Point3f(*(float(v) for v in probe)), _vector(mi, dirs))
    si = scene.mitsuba.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=True)
    valid = si.is_valid()
    radiance, _ = shader.radiance(si, valid)  # the cubemap is a fallback SSR reads, not a truth: no stderr
    radiance = dr.select(valid, radiance, shader.environment(ray.d, ~valid))
    faces = _numpy3(radiance).reshape(6, n, n, 3)
    del ray, si, valid, radiance, shader
    dr.flush_malloc_cache()  # faces are a numpy copy: the Dr.Jit buffers are free
    if stats is not None:
        stats.cubemap_rays = dirs.shape[0]
        stats.seconds_cubemap = time.perf_counter() - t0
    return Cubemap(faces, probe, lo, hi)


def render(scene: Scene | str, *, view: str | None = None, size: tuple[int, int] | None = None,
           mirror: Sequence[str] | None = None, probe=None, proxy=None, cubemap_size: int = 256,
           shading: ShadingOptions | None = None, stats: RenderStats | None = None,
           glossy_samples: int | None = None, glossy: bool = True) -> tuple[GBuffer, Truth, Cubemap]:
    """Render the ground truth of one view.

    Parameters
    ----------
    scene : Scene or str
        A loaded :class:`Scene`, a bundled scene name or a Mitsuba XML path.
    view : str, optional
        Sensor id; default: the scene's default view.
    size : (int, int), optional
        ``(width, height)``; default: the sensor's film size. The vertical
        field of view is kept when the aspect changes.
    mirror : sequence of str, optional
        Shape ids or globs that become perfect mirrors.
    probe, proxy, cubemap_size
        See :func:`render_cubemap`.
    shading : ShadingOptions, optional
    glossy_samples : int, optional
        Lobe samples per rough reflective pixel (roughness > 0), 1-4096, of
        the glossy truth (:mod:`ssrtruth.gt.glossy`): the truth's ``glossy``,
        ``glossy_stderr`` and ``lobe_shares`` layers, and a composite that uses
        ``glossy`` on those pixels. Default:
        :data:`ssrtruth.gt.glossy.DEFAULT_GLOSSY_SAMPLES` where such pixels are
        in view (logged), none where there are none (a count given for a view
        without them is a logged warning). Mirror pixels keep the exact ray.
    glossy : bool
        False: the mirror ray only, even on rough surfaces (no glossy layers).

    Progress is logged (``logging``, logger ``ssrtruth``) before each long step.

    Returns
    -------
    gbuffer : GBuffer
    truth : Truth
    cubemap : Cubemap

    Raises
    ------
    InputError
        Unknown view, bad size, a mirror glob matching nothing, no reflective
        surface in view, ``glossy_samples`` outside 1-4096.
    """
    scene = _as_scene(scene)
    camera = camera_for(scene, view, size)
    _log.info(f"tracing G-buffer and mirror rays ({camera.width}x{camera.height})")
    gbuffer, truth = render_views(scene, view=view, size=size, mirror=mirror, shading=shading, stats=stats,
                                  glossy_samples=glossy_samples, glossy=glossy)
    _log.info(f"rendering cubemap ({cubemap_size}x{cubemap_size} x 6)")
    cubemap = render_cubemap(scene, probe=probe, proxy=proxy, resolution=cubemap_size, mirror=mirror,
                             shading=shading, stats=stats)
    return gbuffer, truth, cubemap
