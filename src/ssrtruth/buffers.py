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

__all__ = ["GBuffer", "Truth", "Trace", "Cubemap", "CUBE_FACES", "NO_SHAPE", "Layer", "LOBE_CATEGORIES"]

#: Shape id of pixels whose ray hit nothing.
NO_SHAPE = -1

#: The truth categories of the glossy truth's lobe shares, in channel order (``lobe.escaped`` ...), the
#: :class:`ssrtruth.categories.Category` codes 1-5.
LOBE_CATEGORIES = ("escaped", "offscreen", "backface", "occluded", "visible")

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
    #: Groups of optional layers: each written when present, read when the file has any of its
    #: channels (older files load without), and present all or none.
    OPTIONAL_GROUPS: ClassVar[tuple[tuple[Layer, ...], ...]] = ()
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
        for group in self.OPTIONAL_GROUPS:
            for layer in group:
                value = getattr(self, layer.field)
                if value is not None:
                    out.update(_encode(layer, value, interleaved=interleaved))
        return out

    @classmethod
    def decode_channels(cls, channels: dict[str, np.ndarray], *, source: str) -> dict[str, np.ndarray]:
        fields = {layer.field: _decode(layer, channels, source) for layer in cls.LAYERS}
        for group in cls.OPTIONAL_GROUPS:
            if any(name in channels for layer in group for name in layer.channel_names()):
                # Some channel of the group is there: the whole group must be (_decode names what is missing).
                fields.update({layer.field: _decode(layer, channels, source) for layer in group})
        return fields

    def _check_shapes(self, height: int, width: int) -> None:
        """Every layer's shape, and each optional group present all or none."""
        name = type(self).__name__
        for group in self.OPTIONAL_GROUPS:
            present = [layer.field for layer in group if getattr(self, layer.field) is not None]
            if present and len(present) != len(group):
                missing = [layer.field for layer in group if layer.field not in present]
                raise ValueError(f"{name}: {', '.join(present)} given without {', '.join(missing)} (all or none)")
        optional = [layer for group in self.OPTIONAL_GROUPS for layer in group
                    if getattr(self, layer.field) is not None]
        for layer in (*self.LAYERS, *optional):
            value = getattr(self, layer.field)
            expected = (height, width) if len(layer.channels) == 1 else (height, width, len(layer.channels))
            if value.shape != expected:
                raise ValueError(f"{name}.{layer.field}: shape {value.shape}, expected {expected}")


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
    back_depth : (H, W) float32, optional
        Linear depth (``-z_view``, scene units) of the nearest back face behind
        the visible surface along the pixel ray (what a back-face depth pass
        holds, Babylon.js/three.js): per-pixel thickness is ``back_depth -
        linear_depth``; +inf where there is none (background, open surfaces).
        EXR layer ``back_depth.Z``. None: not rendered (``layers`` of
        :func:`ssrtruth.gt.layers.add_layers`; older files).
    second_depth : (H, W) float32, optional
        Linear depth of the second layer: the nearest front-facing surface
        behind the visible one along the pixel ray (a depth peel with back
        faces culled; McGuire & Mara's second layer); +inf where there is none.
        EXR ``layer2_depth.Z``. With ``second_normal``, ``second_color`` and
        ``second_valid`` (all or none).
    second_normal : (H, W, 3) float32, optional
        View-space unit shading normal of the second layer, turned towards the
        camera (0 where none). EXR ``layer2_normal.X/Y/Z``.
    second_color : (H, W, 3) float32, optional
        The one shading function at the second layer's point, as ``color``
        (base part on reflective surfaces; 0 where none). EXR ``layer2_color.R/G/B``.
    second_valid : (H, W) bool, optional
        The pixel has a second layer. EXR ``layer2_valid.A``.
    motion : (H, W, 2) float32, optional
        Screen-space motion to the previous frame of a camera path, as engines
        write it for TAA: current minus previous position of each pixel's
        point, pixels (x right, y down); exact, from the truth's positions
        (:func:`ssrtruth.temporal.motion_vectors`). EXR ``motion.X/Y``. With
        ``disoccluded`` (both or none). None: not a frame of a path.
    disoccluded : (H, W) bool, optional
        The previous frame did not see the pixel's point (its history is not
        valid). EXR ``disoccluded.A``.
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
    # --- depth layers (issue 13: per-pixel thickness, second layer) ---
    back_depth: np.ndarray | None = None
    second_depth: np.ndarray | None = None
    second_normal: np.ndarray | None = None
    second_color: np.ndarray | None = None
    second_valid: np.ndarray | None = None
    # --- camera paths (issue 16: motion vectors) ---
    motion: np.ndarray | None = None
    disoccluded: np.ndarray | None = None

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
    #: Optional depth layers, each group written when present and read when the file has it (older files
    #: load without): the back-face depth alone, and the second layer's four fields (all or none).
    BACK_LAYERS: ClassVar[tuple[Layer, ...]] = (Layer("back_depth", "back_depth", "Z"),)
    SECOND_LAYERS: ClassVar[tuple[Layer, ...]] = (
        Layer("second_depth", "layer2_depth", "Z"),
        Layer("second_normal", "layer2_normal", "XYZ"),
        Layer("second_color", "layer2_color", "RGB"),
        Layer("second_valid", "layer2_valid", "A", "mask"),
    )
    #: Motion to the previous frame (camera paths' frames only).
    MOTION_LAYERS: ClassVar[tuple[Layer, ...]] = (
        Layer("motion", "motion", "XY"),
        Layer("disoccluded", "disoccluded", "A", "mask"),
    )
    OPTIONAL_GROUPS: ClassVar[tuple[tuple[Layer, ...], ...]] = (BACK_LAYERS, SECOND_LAYERS, MOTION_LAYERS)

    def __post_init__(self):
        if self.color_stderr is None:
            self.color_stderr = np.zeros_like(self.color, dtype=np.float32)
        self._check_shapes(self.camera.height, self.camera.width)

    @property
    def has_back_depth(self) -> bool:
        """The G-buffer holds :attr:`back_depth` (per-pixel thickness)."""
        return self.back_depth is not None

    @property
    def has_second_layer(self) -> bool:
        """The G-buffer holds the second depth layer (:attr:`second_depth` ...)."""
        return self.second_depth is not None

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
    glossy : (H, W, 3) float32, optional
        The reference reflection with the glossy truth (:mod:`ssrtruth.gt.glossy`):
        on rough reflective pixels (roughness > 0) the lobe's mean incoming
        radiance ``∫ f_spec L cos dω / ∫ f_spec cos dω`` (BSDF-sampled, with
        ``L`` the one shading function at each lobe ray's hit); on mirror
        pixels ``reflection`` itself; 0 on non-reflective pixels. None: no
        glossy truth (a mirror-only render, or a directory from before it).
    glossy_stderr : (H, W, 3) float32, optional
        Standard error of ``glossy`` (lobe and shading noise together; the
        mirror pixels' ``reflection_stderr``). With ``glossy``.
    lobe_shares : (H, W, 5) float32, optional
        Share of each pixel's lobe samples in each truth category, in the order
        of :data:`LOBE_CATEGORIES` (escaped, offscreen, backface, occluded,
        visible); a mirror pixel's one ray gives its category share 1 (so does
        a rough pixel none of whose lobe samples was valid, which keeps the
        mirror ray); rows sum to 1 on reflective pixels, 0 elsewhere. With
        ``glossy``.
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
    glossy: np.ndarray | None = None
    glossy_stderr: np.ndarray | None = None
    lobe_shares: np.ndarray | None = None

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
    #: The glossy truth's layers: written when present, read when the file has them (older files load
    #: without), all three or none. ``lobe.escaped`` ... ``lobe.visible``: one channel per category.
    OPTIONAL_LAYERS: ClassVar[tuple[Layer, ...]] = (
        Layer("glossy", "glossy", "RGB"),
        Layer("glossy_stderr", "glossy_stderr", "RGB"),
        Layer("lobe_shares", "lobe", LOBE_CATEGORIES),
    )
    OPTIONAL_GROUPS: ClassVar[tuple[tuple[Layer, ...], ...]] = (OPTIONAL_LAYERS,)

    def __post_init__(self):
        if self.reflection_stderr is None:
            self.reflection_stderr = np.zeros_like(self.reflection, dtype=np.float32)
        self._check_shapes(*self.hit.shape)

    @property
    def has_glossy(self) -> bool:
        """The truth holds the glossy layers (:attr:`glossy`)."""
        return self.glossy is not None

    @property
    def reference(self) -> np.ndarray:
        """(H, W, 3) float32: the reflection SSR is judged against: :attr:`glossy` where present, else
        :attr:`reflection` (they are equal on mirror pixels)."""
        return self.reflection if self.glossy is None else self.glossy

    @property
    def reference_stderr(self) -> np.ndarray:
        """(H, W, 3) float32: the standard error of :attr:`reference`."""
        return self.reflection_stderr if self.glossy_stderr is None else self.glossy_stderr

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
