"""The data that flows through ssrtruth: G-buffer, ground truth, SSR trace, cubemap.

All images are numpy arrays ``(H, W, C)`` float32 (masks bool, ids int32),
row 0 at the top, one sample at each pixel centre. Positions and normals are in
OpenGL view space (see :mod:`ssrtruth.camera`). Each type knows the EXR layers
it is stored as (:data:`GBuffer.LAYERS` ...); :mod:`ssrtruth.exr` writes them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .camera import Camera
from .exceptions import InputError

if TYPE_CHECKING:  # the parameters of a trace; no import at run time
    from .ssr_params import SSRParams

__all__ = ["GBuffer", "Truth", "Trace", "Cubemap", "CUBE_FACES", "NO_SHAPE", "Layer"]

#: Shape id of pixels whose ray hit nothing.
NO_SHAPE = -1

#: Cubemap faces in OpenGL order (GL_TEXTURE_CUBE_MAP_POSITIVE_X + i).
CUBE_FACES = ("px", "nx", "py", "ny", "pz", "nz")


@dataclass(frozen=True)
class Layer:
    """How one field is stored in an EXR file.

    ``name.channel`` for each channel, e.g. ``color.R``; ``kind`` is
    ``"float"`` (float32), ``"mask"`` (bool stored as float32 0/1, so viewers
    show it) or ``"id"`` (int32 stored bit-exactly as UINT).
    """

    field: str
    name: str
    channels: str
    kind: str = "float"

    def channel_names(self) -> list[str]:
        return [f"{self.name}.{c}" for c in self.channels]


def _encode(layer: Layer, value: np.ndarray, *, interleaved: bool = False) -> dict[str, np.ndarray]:
    if layer.kind == "mask":
        value = value.astype(np.float32)
    elif layer.kind == "id":
        value = np.ascontiguousarray(value, dtype=np.int32).view(np.uint32)
    else:
        value = np.asarray(value, dtype=np.float32)
    names = layer.channel_names()
    if value.ndim == 2:
        return {names[0]: np.ascontiguousarray(value)}
    if interleaved and layer.channels == "RGB":
        # OpenEXR's binding writes an (H, W, 3) array named "x" as x.R, x.G, x.B from the array itself
        # (the same file, byte for byte): no per-channel copy, 12 bytes per pixel saved per layer.
        return {layer.name: np.ascontiguousarray(value)}
    return {n: np.ascontiguousarray(value[..., i]) for i, n in enumerate(names)}


def _decode(layer: Layer, channels: dict[str, np.ndarray], source: str) -> np.ndarray:
    names = layer.channel_names()
    missing = [n for n in names if n not in channels]
    if missing:
        raise InputError(f"{source}: missing EXR layer {layer.name!r} (channels {', '.join(missing)})")
    planes = [channels[n] for n in names]
    if layer.kind == "id":
        return np.ascontiguousarray(planes[0], dtype=np.uint32).view(np.int32)
    if layer.kind == "mask":
        return planes[0].astype(np.float32) > 0.5
    value = planes[0] if len(planes) == 1 else np.stack(planes, axis=-1)
    return np.ascontiguousarray(value, dtype=np.float32)


class _Layered:
    """Mixin: conversion of the image fields to and from EXR channels."""

    LAYERS: ClassVar[tuple[Layer, ...]] = ()
    KIND: ClassVar[str] = ""

    def to_channels(self, *, interleaved: bool = False) -> dict[str, np.ndarray]:
        """EXR channel name -> (H, W) array (float32, or uint32 for ids).

        With ``interleaved``, each RGB layer is one (H, W, 3) float32 array named
        after the layer (``"color"``), which :func:`ssrtruth.exr.write_exr` writes
        as ``color.R``/``.G``/``.B`` without copying the channels apart.
        """
        out: dict[str, np.ndarray] = {}
        for layer in self.LAYERS:
            out.update(_encode(layer, getattr(self, layer.field), interleaved=interleaved))
        return out

    @classmethod
    def decode_channels(cls, channels: dict[str, np.ndarray], *, source: str) -> dict[str, np.ndarray]:
        return {layer.field: _decode(layer, channels, source) for layer in cls.LAYERS}

    def _check_shapes(self, height: int, width: int) -> None:
        for layer in self.LAYERS:
            value = getattr(self, layer.field)
            expected = (height, width) if len(layer.channels) == 1 else (height, width, len(layer.channels))
            if value.shape != expected:
                raise ValueError(f"{type(self).__name__}.{layer.field}: shape {value.shape}, expected {expected}")


@dataclass(eq=False)
class GBuffer(_Layered):
    """What a deferred renderer stores, from one ray per pixel centre.

    Attributes
    ----------
    camera : Camera
    color : (H, W, 3) float32
        Linear radiance of the primary hit; on reflective surfaces their base
        (non-specular) part only; the environment where the ray escapes.
    position : (H, W, 3) float32
        View-space position (background: the far-plane point of the pixel ray).
    normal : (H, W, 3) float32
        View-space unit shading normal, turned towards the camera (0 on background).
    depth : (H, W) float32
        Window depth in [0, 1] (background: 1).
    linear_depth : (H, W) float32
        ``-z_view`` in scene units (background: ``far``).
    albedo : (H, W, 3) float32
        Diffuse reflectance of the BSDF.
    reflective : (H, W) bool
        The surface has a mirror (delta) or glossy reflection lobe, or was made a
        mirror by an override.
    roughness : (H, W) float32
        The BSDF's roughness ``alpha`` (0 for delta lobes and non-reflective pixels).
    r0 : (H, W, 3) float32
        Fresnel reflectance at normal incidence.
    shape_id : (H, W) int32
        Index into ``shape_names``; :data:`NO_SHAPE` on background.
    valid : (H, W) bool
        The primary ray hit geometry between the near and far planes.
    shape_names : tuple of str
        Shape ids of the scene, indexed by ``shape_id``.
    color_stderr : (H, W, 3) float32
        Standard error of ``color`` (linear radiance, per channel) where its
        shading is Monte Carlo (area lights, lighting environments): the
        spread of the per-sample estimates over the root of their count. 0
        where the colour is exact (delta lights only, emission, background);
        NaN where it could not be estimated (one sample). Default (None):
        zeros, for sources without Monte Carlo noise (the rasterizer).
    """

    camera: Camera
    color: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    depth: np.ndarray
    linear_depth: np.ndarray
    albedo: np.ndarray
    reflective: np.ndarray
    roughness: np.ndarray
    r0: np.ndarray
    shape_id: np.ndarray
    valid: np.ndarray
    shape_names: tuple[str, ...] = field(default=())
    color_stderr: np.ndarray | None = None

    KIND: ClassVar[str] = "gbuffer"
    LAYERS: ClassVar[tuple[Layer, ...]] = (
        Layer("color", "color", "RGB"),
        Layer("color_stderr", "color_stderr", "RGB"),
        Layer("position", "position", "XYZ"),
        Layer("normal", "normal", "XYZ"),
        Layer("depth", "depth", "Z"),
        Layer("linear_depth", "linear_depth", "Z"),
        Layer("albedo", "albedo", "RGB"),
        Layer("reflective", "reflective", "A", "mask"),
        Layer("roughness", "roughness", "Y"),
        Layer("r0", "r0", "RGB"),
        Layer("shape_id", "shape", "I", "id"),
        Layer("valid", "valid", "A", "mask"),
    )

    def __post_init__(self):
        if self.color_stderr is None:
            self.color_stderr = np.zeros_like(self.color, dtype=np.float32)
        self._check_shapes(self.camera.height, self.camera.width)

    @property
    def height(self) -> int:
        return self.camera.height

    @property
    def width(self) -> int:
        return self.camera.width


@dataclass(eq=False)
class Truth(_Layered):
    """The exact mirror reflection of every reflective pixel.

    Attributes
    ----------
    reflection : (H, W, 3) float32
        Radiance arriving along the mirror ray ``r = d - 2 (n.d) n``: the shading
        of the point it hits seen from ``-r``, or the environment where it
        escapes; 0 on non-reflective pixels.
    hit : (H, W) bool
        The mirror ray hit geometry (False where it escaped or the pixel is not
        reflective).
    hit_position : (H, W, 3) float32
        View-space position of the mirror ray's hit (0 where no hit).
    hit_normal : (H, W, 3) float32
        View-space shading normal at the hit, turned towards the reflecting point.
    hit_geometric_normal : (H, W, 3) float32
        View-space geometric (face) normal at the hit, turned towards the
        reflecting point: the side of the surface the mirror ray arrived on,
        which decides whether the camera can see that point (0 where no hit).
    hit_distance : (H, W) float32
        Distance from the reflecting point to the hit (inf where no hit).
    hit_shape : (H, W) int32
        Shape index of the hit, :data:`NO_SHAPE` where no hit.
    fresnel : (H, W, 3) float32
        Schlick ``F`` with ``cos theta = n . (-d)`` (0 on non-reflective pixels).
    composite : (H, W, 3) float32
        ``(1 - F) base + F reflection`` (``base`` = G-buffer colour).
    reflection_stderr : (H, W, 3) float32
        Standard error of ``reflection`` (per channel, same units) where the
        hit's shading is Monte Carlo, as :attr:`GBuffer.color_stderr`: 0 where
        it is exact (escaped rays, delta lights only, non-reflective pixels),
        NaN where it could not be estimated (one sample). Default (None): zeros.
    """

    reflection: np.ndarray
    hit: np.ndarray
    hit_position: np.ndarray
    hit_normal: np.ndarray
    hit_geometric_normal: np.ndarray
    hit_distance: np.ndarray
    hit_shape: np.ndarray
    fresnel: np.ndarray
    composite: np.ndarray
    reflection_stderr: np.ndarray | None = None

    KIND: ClassVar[str] = "truth"
    LAYERS: ClassVar[tuple[Layer, ...]] = (
        Layer("reflection", "truth", "RGB"),
        Layer("reflection_stderr", "truth_stderr", "RGB"),
        Layer("hit", "hit", "A", "mask"),
        Layer("hit_position", "hit_position", "XYZ"),
        Layer("hit_normal", "hit_normal", "XYZ"),
        Layer("hit_geometric_normal", "hit_geometric_normal", "XYZ"),
        Layer("hit_distance", "hit_distance", "Z"),
        Layer("hit_shape", "hit_shape", "I", "id"),
        Layer("fresnel", "fresnel", "RGB"),
        Layer("composite", "composite", "RGB"),
    )

    def __post_init__(self):
        if self.reflection_stderr is None:
            self.reflection_stderr = np.zeros_like(self.reflection, dtype=np.float32)
        self._check_shapes(*self.hit.shape)

    def escaped(self, gbuffer: GBuffer) -> np.ndarray:
        """(H, W) bool: reflective pixels whose mirror ray left the scene."""
        return gbuffer.reflective & ~self.hit


@dataclass(eq=False)
class Trace(_Layered):
    """What an SSR method found for every pixel (the Dr.Jit kernels, the GLSL pass, or an import).

    Attributes
    ----------
    method : str
    params : ssrtruth.ssr_params.SSRParams
        With ``None`` defaults resolved for the camera.
    hit : (H, W) bool
    hit_pixel : (H, W, 2) float32
        Screen coordinates (pixels, x then y) of the hit; NaN without a hit.
    hit_position : (H, W, 3) float32
        View-space point of the ray at the hit; 0 without one.
    march_steps, refine_steps : (H, W) int32
        Depth-buffer samples of the march and of the refinement (the step that
        only found the march's end, budget, distance or screen edge, is not
        counted).
    color : (H, W, 3) float32
        G-buffer colour at the hit pixel (the reflection SSR sees); 0 without a hit.
    confidence : (H, W) float32
        Screen-edge fade in [0, 1]; 0 without a hit.
    end_reason : (H, W) int32
        Why the march ended, a :class:`ssrtruth.vocabulary.EndReason` code
        (0 on pixels that were not traced).
    """

    method: str
    params: SSRParams
    hit: np.ndarray
    hit_pixel: np.ndarray
    hit_position: np.ndarray
    march_steps: np.ndarray
    refine_steps: np.ndarray
    color: np.ndarray
    confidence: np.ndarray
    end_reason: np.ndarray
    seconds: float = field(default=0.0)

    KIND: ClassVar[str] = "ssr"
    LAYERS: ClassVar[tuple[Layer, ...]] = (
        Layer("color", "ssr", "RGB"),
        Layer("hit", "hit", "A", "mask"),
        Layer("hit_pixel", "hit_pixel", "XY"),
        Layer("hit_position", "hit_position", "XYZ"),
        Layer("march_steps", "steps", "I", "id"),
        Layer("refine_steps", "refine_steps", "I", "id"),
        Layer("confidence", "confidence", "Y"),
        Layer("end_reason", "end_reason", "I", "id"),
    )

    def __post_init__(self):
        self._check_shapes(*self.hit.shape)

    @property
    def steps(self) -> np.ndarray:
        """March plus refinement steps per pixel."""
        return self.march_steps + self.refine_steps


@dataclass(eq=False)
class Cubemap:
    """Six faces rendered from a probe, with the box proxy for parallax correction.

    Attributes
    ----------
    faces : (6, N, N, 3) float32
        Radiance in OpenGL face order :data:`CUBE_FACES` and OpenGL texel
        layout: texel ``(row t, col s)`` of face ``+X`` looks along
        ``(1, -(2 t' - 1), -(2 s' - 1))`` with ``s' = (s + .5) / N``,
        ``t' = (t + .5) / N`` (as ``samplerCube`` reads it; faces look mirrored
        when shown as pictures).
    probe : (3,) float64
        World-space capture point.
    proxy_min, proxy_max : (3,) float64
        World-space box proxy used for parallax correction.
    """

    faces: np.ndarray
    probe: np.ndarray
    proxy_min: np.ndarray
    proxy_max: np.ndarray

    KIND: ClassVar[str] = "cubemap"

    def __post_init__(self):
        f = self.faces
        if f.ndim != 4 or f.shape[0] != 6 or f.shape[1] != f.shape[2] or f.shape[3] != 3:
            raise ValueError(f"Cubemap.faces: shape {f.shape}, expected (6, N, N, 3)")
        self.probe = np.asarray(self.probe, dtype=np.float64).reshape(3)
        self.proxy_min = np.asarray(self.proxy_min, dtype=np.float64).reshape(3)
        self.proxy_max = np.asarray(self.proxy_max, dtype=np.float64).reshape(3)

    @property
    def resolution(self) -> int:
        return int(self.faces.shape[1])

    def to_channels(self, *, interleaved: bool = False) -> dict[str, np.ndarray]:
        """EXR channels ``<face>.R/G/B``; with ``interleaved``, one (N, N, 3) array per face
        (see :meth:`GBuffer.to_channels`)."""
        out = {}
        for i, face in enumerate(CUBE_FACES):
            if interleaved:
                out[face] = np.ascontiguousarray(self.faces[i], dtype=np.float32)
                continue
            for c, channel in enumerate("RGB"):
                out[f"{face}.{channel}"] = np.ascontiguousarray(self.faces[i, ..., c], dtype=np.float32)
        return out

    @staticmethod
    def decode_faces(channels: dict[str, np.ndarray], *, source: str) -> np.ndarray:
        planes = []
        for face in CUBE_FACES:
            names = [f"{face}.{c}" for c in "RGB"]
            missing = [n for n in names if n not in channels]
            if missing:
                raise InputError(f"{source}: missing EXR layer {face!r} (channels {', '.join(missing)})")
            planes.append(np.stack([channels[n] for n in names], axis=-1))
        return np.ascontiguousarray(np.stack(planes), dtype=np.float32)
