"""Ground truth from Mitsuba: G-buffer, exact mirror reflections, cubemap.

Everything is one sample at each pixel centre, traced as Dr.Jit wavefronts over
``scene.ray_intersect`` and shaded by one function, :func:`_shade`
(DESIGN.md, "What ground truth means"). Camera math (pixel rays, view space,
depth) is done by :class:`ssrtruth.camera.Camera` in numpy; the kernels only
trace and shade in world space.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ssrtruth.buffers import NO_SHAPE, Cubemap, GBuffer, Truth
from ssrtruth.camera import Camera, check_size
from ssrtruth.cube import texel_directions
from ssrtruth.exceptions import InputError
from ssrtruth.optics import composite, schlick_fresnel

from .materials import Material, shape_materials
from .scene import Scene, load_scene

__all__ = ["ShadingOptions", "RenderStats", "render", "render_views", "render_cubemap",
           "default_probe", "camera_for"]

Progress = Callable[[str], None]


@dataclass(frozen=True)
class ShadingOptions:
    """Options of the one shading function.

    Attributes
    ----------
    environment_lighting : bool, optional
        Environment emitters light surfaces (Monte Carlo); default: the scene's
        choice (:attr:`Scene.environment_lighting`).
    samples : int
        Monte Carlo samples per pixel for each non-delta emitter (area lights,
        environments). Point, spot and directional lights are exact.
    seed : int
        Seed of the sampler for those samples.
    """

    environment_lighting: bool | None = None
    samples: int = 16
    seed: int = 0

    def __post_init__(self):
        if not 1 <= int(self.samples) <= 4096:
            raise InputError(f"samples {self.samples}: must be between 1 and 4096")


@dataclass
class RenderStats:
    """Counts and timings of one :func:`render` call (for the benchmark)."""

    pixels: int = 0
    primary_rays: int = 0
    mirror_rays: int = 0
    cubemap_rays: int = 0
    shadow_rays: int = 0
    seconds_views: float = 0.0
    seconds_cubemap: float = 0.0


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
        self.emitters = []
        for emitter in self.scene.emitters():
            flags = emitter.flags()
            infinite = mi.has_flag(flags, mi.EmitterFlags.Infinite)
            if infinite and not env_lighting:
                continue
            delta = mi.has_flag(flags, mi.EmitterFlags.DeltaPosition) or \
                mi.has_flag(flags, mi.EmitterFlags.DeltaDirection)
            self.emitters.append((emitter, 1 if delta else int(options.samples), delta))
        self.stochastic = any(not delta for _, _, delta in self.emitters)
        self.options = options
        self.sampler = None
        if self.stochastic:
            self.sampler = mi.load_dict({"type": "independent"})
            self.sampler.seed(options.seed, wavefront)

        # Registry id of a shape pointer -> index into scene.shapes().
        shapes = self.scene.shapes()
        registry = [int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))[0]) for s in shapes]
        table = np.full(max(registry, default=0) + 1, 0xFFFFFFFF, dtype=np.uint32)
        table[registry] = np.arange(len(shapes), dtype=np.uint32)
        self.index_table = mi.UInt32(table)
        self.reflective_table = mi.UInt32(np.array([m.reflective for m in materials], dtype=np.uint32))

    def shadow_rays_per_hit(self) -> int:
        return sum(n for _, n, _ in self.emitters)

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

    def radiance(self, si, active):
        """Emission + direct light through the BSDF's diffuse part at ``si``, seen from ``si.wi``."""
        dr, mi = self.dr, self.mi
        result = dr.select(active, si.emitter(self.scene, active).eval(si, active), mi.Color3f(0.0))
        bsdf = si.bsdf()
        ctx = mi.BSDFContext()
        ctx.type_mask = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.DiffuseTransmission
        for emitter, samples, delta in self.emitters:
            for _ in range(samples):
                u = mi.Point2f(0.5) if delta else self.sampler.next_2d(active)
                ds, weight = emitter.sample_direction(si, u, active)
                lit = active & (ds.pdf > 0)
                lit &= ~self.scene.ray_test(si.spawn_ray_to(ds.p), lit)
                f = bsdf.eval(ctx, si, si.to_local(ds.d), lit)
                result += dr.select(lit, f * weight, mi.Color3f(0.0)) * (1.0 / samples)
        return result


def _facing(dr, si, towards):
    """Shading normal turned to the side of ``towards`` (decided by the geometric normal)."""
    sign = dr.select(dr.dot(si.n, towards) >= 0, 1.0, -1.0)
    return si.sh_frame.n * sign


# ---------------------------------------------------------------- public API
def camera_for(scene: Scene, view: str | None = None, size: tuple[int, int] | None = None) -> Camera:
    """The :class:`Camera` of a view, its far plane clipped to the scene's extent."""
    sensor = scene.sensor(view)
    if size is not None:
        size = check_size(*size, name="size")
    camera = Camera.from_sensor(sensor, size=size)
    bbox = scene.mitsuba.bbox()
    lo, hi = np.array(bbox.min, dtype=np.float64), np.array(bbox.max, dtype=np.float64)
    if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo):
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        extent = float(np.max(np.linalg.norm(corners - camera.eye, axis=1))) * 1.001
        if camera.near < extent < camera.far:
            camera = Camera(camera.width, camera.height, camera.fov_y, camera.near, extent,
                            camera.camera_to_world)
    return camera


def _as_scene(scene) -> Scene:
    return scene if isinstance(scene, Scene) else load_scene(scene)


def render_views(scene: Scene | str, *, view: str | None = None, size: tuple[int, int] | None = None,
                 mirror: Sequence[str] | None = None, shading: ShadingOptions | None = None,
                 stats: RenderStats | None = None) -> tuple[GBuffer, Truth]:
    """The G-buffer and the mirror-reflection truth of one view (see :func:`render`)."""
    import drjit as dr
    import mitsuba as mi

    scene = _as_scene(scene)
    shading = shading or ShadingOptions()
    camera = camera_for(scene, view, size)
    view_name = view or scene.default_view
    shapes = scene.mitsuba.shapes()
    materials = shape_materials(shapes, scene.shape_names, mirror)
    h, w = camera.height, camera.width
    n = w * h
    t0 = time.perf_counter()

    # Pixel rays from the camera (numpy, float64 -> float32 once).
    view_dirs = camera.view_ray_directions().reshape(n, 3).astype(np.float32)
    near_distance = (camera.near / -view_dirs[:, 2]).astype(np.float32)
    world_dirs = camera.view_to_world_directions(view_dirs).astype(np.float32)
    origins = (camera.eye + world_dirs * near_distance[:, None]).astype(np.float32)

    shader = _Shader(scene, materials, shading, n)
    ray = mi.Ray3f(_vector(mi, origins), _vector(mi, world_dirs))
    del origins
    far_distance = mi.Float(camera.far / -view_dirs[:, 2] - near_distance)

    si = scene.mitsuba.ray_intersect(ray)
    valid = si.is_valid() & (si.t <= far_distance)
    index = shader.shape_index(si, valid)
    reflective = shader.is_reflective(index, valid)
    color = dr.select(valid, shader.radiance(si, valid), shader.environment(ray.d, ~valid))
    normal = _facing(dr, si, -ray.d)
    albedo = dr.select(valid, si.bsdf().eval_diffuse_reflectance(si, valid), mi.Color3f(0.0))

    # The exact mirror ray, r = d - 2 (n.d) n with the shading normal.
    n_sh = si.sh_frame.n
    r = ray.d - 2.0 * dr.dot(n_sh, ray.d) * n_sh
    mirror_ray = si.spawn_ray(r)
    si2 = scene.mitsuba.ray_intersect(mirror_ray, reflective)
    hit = reflective & si2.is_valid()
    escaped = reflective & ~si2.is_valid()
    reflection = dr.select(hit, shader.radiance(si2, hit), shader.environment(mirror_ray.d, escaped))
    hit_index = shader.shape_index(si2, hit)
    hit_normal = _facing(dr, si2, -mirror_ray.d)
    outputs = [si.t, valid, index, reflective, color, normal, albedo,
               hit, reflection, si2.p, hit_normal, si2.t, hit_index]
    dr.eval(*outputs)
    dr.sync_thread()
    del ray, si, si2, mirror_ray, r, n_sh, far_distance

    # Back to numpy, one array at a time (each Dr.Jit buffer is released after).
    def take(value, vector=False):
        return _numpy3(value) if vector else value.numpy().copy()

    t_hit, valid_np, index_np, reflective_np = (take(v) for v in outputs[:4])
    color_np, normal_w, albedo_np = (take(v, True) for v in outputs[4:7])
    hit_np = take(outputs[7])
    reflection_np, hit_p_w, hit_n_w = (take(v, True) for v in outputs[8:11])
    hit_distance = take(outputs[11])
    hit_index_np = take(outputs[12])
    del outputs

    valid_np = valid_np.astype(bool)
    reflective_np = reflective_np.astype(bool) & valid_np
    hit_np = hit_np.astype(bool) & reflective_np
    distance = np.where(valid_np, near_distance + t_hit,
                        (camera.far / -view_dirs[:, 2])).astype(np.float32)
    position = (view_dirs * distance[:, None]).astype(np.float32)
    z = position[:, 2].astype(np.float64)
    depth = np.where(valid_np, camera.window_depth(z), 1.0).astype(np.float32)
    linear_depth = np.where(valid_np, -z, camera.far).astype(np.float32)
    normal_v = np.where(valid_np[:, None], camera.world_to_view_directions(normal_w), 0.0).astype(np.float32)
    shape_id = np.where(valid_np & (index_np != 0xFFFFFFFF), index_np.astype(np.int64), NO_SHAPE).astype(np.int32)
    albedo_np = np.where(valid_np[:, None], albedo_np, 0.0).astype(np.float32)

    roughness_table = np.array([m.roughness for m in materials] + [0.0], dtype=np.float32)
    r0_table = np.array([m.r0 for m in materials] + [(0.0, 0.0, 0.0)], dtype=np.float32)
    lookup = np.where(reflective_np, shape_id, len(materials))
    roughness = roughness_table[lookup]
    r0 = r0_table[lookup]

    hit_position = np.where(hit_np[:, None], camera.world_to_view(hit_p_w), 0.0).astype(np.float32)
    hit_normal_v = np.where(hit_np[:, None], camera.world_to_view_directions(hit_n_w), 0.0).astype(np.float32)
    hit_distance = np.where(hit_np, hit_distance, np.inf).astype(np.float32)
    hit_shape = np.where(hit_np & (hit_index_np != 0xFFFFFFFF), hit_index_np.astype(np.int64),
                         NO_SHAPE).astype(np.int32)
    reflection_np = np.where(reflective_np[:, None], reflection_np, 0.0).astype(np.float32)
    cos_theta = -np.sum(normal_v * view_dirs, axis=1)
    fresnel = np.where(reflective_np[:, None], schlick_fresnel(r0, cos_theta), 0.0).astype(np.float32)

    def image(a):
        return a.reshape((h, w) + a.shape[1:])

    gbuffer = GBuffer(camera=camera, color=image(color_np), position=image(position), normal=image(normal_v),
                      depth=image(depth), linear_depth=image(linear_depth), albedo=image(albedo_np),
                      reflective=image(reflective_np), roughness=image(roughness), r0=image(r0),
                      shape_id=image(shape_id), valid=image(valid_np), shape_names=scene.shape_names)
    truth = Truth(reflection=image(reflection_np), hit=image(hit_np), hit_position=image(hit_position),
                  hit_normal=image(hit_normal_v), hit_distance=image(hit_distance), hit_shape=image(hit_shape),
                  fresnel=image(fresnel),
                  composite=composite(gbuffer.color, image(reflection_np), image(fresnel), gbuffer.reflective))
    if not gbuffer.reflective.any() and not mirror:
        raise InputError(f"scene {scene.name!r} view {view_name!r}: no reflective surface in view "
                         "(make one a mirror with --mirror SHAPE_ID_OR_GLOB)")
    if not gbuffer.reflective.any():
        raise InputError(f"--mirror {' '.join(mirror)}: the mirrored shapes are not in view "
                         f"{view_name!r} of scene {scene.name!r}")
    if stats is not None:
        stats.pixels = n
        stats.primary_rays = n
        stats.mirror_rays = int(reflective_np.sum())
        stats.shadow_rays += (int(valid_np.sum()) + int(hit_np.sum())) * shader.shadow_rays_per_hit()
        stats.seconds_views = time.perf_counter() - t0
    return gbuffer, truth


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
    """Default cubemap probe and box proxy (DESIGN.md).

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
    si = scene.mitsuba.ray_intersect(ray)
    valid = si.is_valid()
    radiance = dr.select(valid, shader.radiance(si, valid), shader.environment(ray.d, ~valid))
    faces = _numpy3(radiance).reshape(6, n, n, 3)
    if stats is not None:
        stats.cubemap_rays = dirs.shape[0]
        stats.seconds_cubemap = time.perf_counter() - t0
    return Cubemap(faces, probe, lo, hi)


def render(scene: Scene | str, *, view: str | None = None, size: tuple[int, int] | None = None,
           mirror: Sequence[str] | None = None, probe=None, proxy=None, cubemap_size: int = 256,
           shading: ShadingOptions | None = None, progress: Progress | None = None,
           stats: RenderStats | None = None) -> tuple[GBuffer, Truth, Cubemap]:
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
    progress : callable(str), optional
        Called with a short message before each long step.

    Returns
    -------
    gbuffer : GBuffer
    truth : Truth
    cubemap : Cubemap

    Raises
    ------
    InputError
        Unknown view, bad size, a mirror glob matching nothing, no reflective
        surface in view.
    """
    say = progress or (lambda message: None)
    scene = _as_scene(scene)
    camera = camera_for(scene, view, size)
    say(f"tracing G-buffer and mirror rays ({camera.width}x{camera.height})")
    gbuffer, truth = render_views(scene, view=view, size=size, mirror=mirror, shading=shading, stats=stats)
    say(f"rendering cubemap ({cubemap_size}x{cubemap_size} x 6)")
    cubemap = render_cubemap(scene, probe=probe, proxy=proxy, resolution=cubemap_size, mirror=mirror,
                             shading=shading, stats=stats)
    return gbuffer, truth, cubemap
