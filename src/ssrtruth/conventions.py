"""Engine conventions: our frame (OpenGL view space, window depth) in another engine's terms, and back.

A :class:`Convention` says how one engine or API stores a frame: the axes and
units of its world and view spaces, its NDC depth range (reversed or not), the
direction of y in its clip and texture spaces, which depth and normal space
its G-buffer holds by default, and the EXR layer names its tools use.
:data:`CONVENTIONS` holds them by name (``docs/conventions.md`` has the table).
The functions below convert our arrays into a convention *and back*, so that
``ssrtruth export`` writes a frame an engine can read and an engine's result
can be brought back to ours. Pure numpy; the projection math itself is
:mod:`ssrtruth.camera`'s, composed here with basis changes and clip-space
remaps.

Our side (``docs/ARCHITECTURE.md``): world space is the scene's (Mitsuba's;
written unchanged as glTF's right-handed, +Y up, metres: one scene unit is one
metre); view space is OpenGL's (right-handed, looking down -Z, +Y up);
``depth`` is window depth ``z_ndc * 0.5 + 0.5``; linear depth ``L = -z_view``;
pixel ``(row i, col j)`` is centred at ``x = j + 0.5, y = i + 0.5`` (pixels, y
down, row 0 at the top).

A convention's side, for a scene unit scale ``s`` (:attr:`Convention.unit_scale`)
and two 3x3 signed permutations, ``W`` (:attr:`Convention.world_basis`) and
``V`` (:attr:`Convention.view_basis`):

- world points ``p_c = s W p``, world directions ``d_c = W d``;
- view points ``q_c = s V q``, view directions ``m_c = V m``;
- view matrix (convention world -> convention view) ``[V R W^T | s V t]`` for
  our camera-to-world ``[R | t]`` (rigid: ``det(V R W^T) = +1`` whenever
  world and view share their handedness);
- projection ``P_c = C P_gl(s n, s f) V^-1`` with :func:`ssrtruth.camera.perspective_matrix`
  as ``P_gl`` and ``C`` the clip-space remap of :func:`clip_remap`;
- device depth (the depth-buffer value, in [0, 1] for every convention, the
  OpenGL one after its default ``glDepthRange(0, 1)``) is the same function of
  ``L`` for every non-reversed convention, ``d = f (L - n) / (L (f - n))``
  (OpenGL's ``z_ndc * 0.5 + 0.5`` and D3D's ``z_ndc`` agree), and
  ``d_rev = 1 - d = n (f - L) / (L (f - n))`` where depth is reversed;
- linear (planar) depth ``s L``; radial depth ``s |q|``.

Every matrix here acts on column vectors (``clip = P @ V @ [x, y, z, 1]``) and
is stored row by row (``m[i][j]`` is row ``i``, column ``j``); row-vector
engines (Unreal's ``FMatrix``, DirectXMath, HLSL ``mul(v, M)``) use the
transposes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera, perspective_matrix
from .exceptions import InputError

__all__ = ["Convention", "CONVENTIONS", "DEPTH_KINDS", "NORMAL_SPACES", "EXPORT_LAYERS",
           "check_convention", "check_depth_kind", "check_normal_space", "world_matrix", "view_matrix",
           "camera_to_world_matrix", "projection_matrix", "clip_remap", "positions_from_ours", "positions_to_ours",
           "normals_from_ours", "normals_to_ours", "depth_from_ours", "linear_depth_to_ours",
           "window_depth_to_ours", "pixels_from_ours", "pixels_to_ours", "uv_from_pixels", "uv_to_pixels",
           "ndc_from_pixels"]

#: Depth kinds an export can hold: the depth-buffer value, planar distance along
#: the view axis, or distance to the eye.
DEPTH_KINDS = ("device", "linear", "radial")
#: Spaces positions and normals can be given in.
NORMAL_SPACES = ("view", "world")

#: The G-buffer fields an export writes, with their channels (our layer names
#: are the fields' own; a convention renames some in :attr:`Convention.layers`).
#: ``position`` and ``normal`` are in the export's space, ``depth`` of its kind.
EXPORT_LAYERS = (("color", "RGB"), ("position", "XYZ"), ("normal", "XYZ"), ("depth", "Z"), ("albedo", "RGB"),
                 ("reflective", "A"), ("roughness", "Y"), ("r0", "RGB"), ("shape", "I"), ("valid", "A"))

def check_depth_kind(kind) -> str:
    """``kind`` if it is one of :data:`DEPTH_KINDS`; :class:`InputError` (parameter ``depth``) otherwise."""
    if not isinstance(kind, str) or kind not in DEPTH_KINDS:
        raise InputError.for_parameter("depth", kind, f"unknown depth kind (choose {', '.join(DEPTH_KINDS)})")
    return kind


def check_normal_space(space) -> str:
    """``space`` if it is one of :data:`NORMAL_SPACES`; :class:`InputError` (parameter ``normals``) otherwise."""
    if not isinstance(space, str) or space not in NORMAL_SPACES:
        raise InputError.for_parameter("normals", space, f"unknown space (choose {', '.join(NORMAL_SPACES)})")
    return space


_IDENTITY = ((1, 0, 0), (0, 1, 0), (0, 0, 1))
#: Left-handed view space looking down +Z (x right, y up): D3D's, and Unreal's shader view space.
_FLIP_Z = ((1, 0, 0), (0, 1, 0), (0, 0, -1))


@dataclass(frozen=True)
class Convention:
    """How one engine or API stores a frame.

    Attributes
    ----------
    name, summary : str
    handedness : {"right", "left"}
        Of the world space (checked against ``det(world_basis)``).
    up_axis : str
        The world axis that points up (``"+Y"``, ``"+Z"``): where ``world_basis``
        sends our (glTF's) +Y, checked.
    unit_scale : float
        Convention length units per scene unit (metre): 100 for centimetres.
    units : str
        The name of that unit.
    world_basis : 3x3 tuple of int
        Signed permutation ``W``: world directions ``d_c = W d`` (rows are the
        convention's axes in ours). It is the glTF importer's axis change of
        that engine, so the exported ``scene.glb``, once imported, sits where
        the camera and G-buffer say.
    view_basis : 3x3 tuple of int
        Signed permutation ``V`` from our (OpenGL) view space: ``m_c = V m``.
    ndc_z_range : (float, float)
        NDC z of the near and far planes' range, ``(-1, 1)`` or ``(0, 1)``.
    reverse_z : bool
        Near maps to device depth 1, far to 0.
    ndc_y_down : bool
        Clip/NDC y points down the image (Vulkan); otherwise up.
    texture_y_down : bool
        Texture ``v = 0`` is the image's top row (D3D, Vulkan, Unreal);
        otherwise its bottom row (OpenGL, Unity, Blender).
    depth : str
        Default depth kind, one of :data:`DEPTH_KINDS`.
    normals : str
        Default space of positions and normals, one of :data:`NORMAL_SPACES`.
    layers : tuple of (str, str)
        Field -> EXR layer name where the convention's tools have their own
        (Blender's ``ViewLayer.Depth``); the rest keep ours (the field's name).
    sources : tuple of str
        Where the convention's facts come from.
    """

    name: str
    summary: str
    handedness: str
    up_axis: str
    unit_scale: float
    units: str
    world_basis: tuple
    view_basis: tuple
    ndc_z_range: tuple
    reverse_z: bool
    ndc_y_down: bool
    texture_y_down: bool
    depth: str
    normals: str
    layers: tuple = ()
    sources: tuple = ()

    def __post_init__(self):
        for name in ("world_basis", "view_basis"):
            matrix = np.asarray(getattr(self, name), dtype=np.float64)
            if matrix.shape != (3, 3) or not np.array_equal(np.abs(matrix).sum(axis=0), np.ones(3)) \
                    or not np.array_equal(np.abs(matrix).sum(axis=1), np.ones(3)):
                raise ValueError(f"convention {self.name!r}: {name} must be a 3x3 signed permutation")
        det = round(float(np.linalg.det(self.world_matrix3)))
        if {"right": 1, "left": -1}.get(self.handedness) != det:
            raise ValueError(f"convention {self.name!r}: handedness {self.handedness!r} but det(world_basis) = {det}")
        if self.up_axis != _axis_name(self.world_matrix3 @ np.array([0.0, 1.0, 0.0])):
            raise ValueError(f"convention {self.name!r}: up axis {self.up_axis!r} disagrees with world_basis")
        if tuple(self.ndc_z_range) not in ((-1.0, 1.0), (0.0, 1.0)):
            raise ValueError(f"convention {self.name!r}: ndc_z_range must be (-1, 1) or (0, 1)")
        if self.reverse_z and tuple(self.ndc_z_range) != (0.0, 1.0):
            raise ValueError(f"convention {self.name!r}: reversed depth needs ndc_z_range (0, 1)")
        check_depth_kind(self.depth)
        check_normal_space(self.normals)
        if not (self.unit_scale > 0 and math.isfinite(self.unit_scale)):
            raise ValueError(f"convention {self.name!r}: unit_scale must be a positive number")

    @property
    def world_matrix3(self) -> np.ndarray:
        """``W`` as a (3, 3) float64 array."""
        return np.asarray(self.world_basis, dtype=np.float64)

    @property
    def view_matrix3(self) -> np.ndarray:
        """``V`` as a (3, 3) float64 array."""
        return np.asarray(self.view_basis, dtype=np.float64)

    @property
    def view_handedness(self) -> str:
        """``"right"`` or ``"left"``: of the view space (ours is right-handed)."""
        return "right" if np.linalg.det(self.view_matrix3) > 0 else "left"

    @property
    def view_forward(self) -> str:
        """The view-space axis the camera looks along (``"-Z"`` or ``"+Z"``)."""
        return _axis_name(self.view_matrix3 @ np.array([0.0, 0.0, -1.0]))

    @property
    def layer_names(self) -> dict:
        """Field -> EXR layer name for every field of :data:`EXPORT_LAYERS`."""
        names = dict(self.layers)
        return {field: names.get(field, field) for field, _ in EXPORT_LAYERS}

    def channel_names(self) -> dict:
        """Field -> list of EXR channel names (``layer.channel``)."""
        names = self.layer_names
        return {field: [f"{names[field]}.{c}" for c in channels] for field, channels in EXPORT_LAYERS}


def _axis_name(vector) -> str:
    index = int(np.argmax(np.abs(vector)))
    return ("+" if vector[index] > 0 else "-") + "XYZ"[index]


_BLENDER_LAYERS = (("color", "ViewLayer.Combined"), ("position", "ViewLayer.Position"),
                   ("normal", "ViewLayer.Normal"), ("depth", "ViewLayer.Depth"), ("albedo", "ViewLayer.DiffCol"))

#: Every convention, by name.
CONVENTIONS: dict[str, Convention] = {c.name: c for c in (
    Convention(
        "opengl", "ours: OpenGL view space, NDC z in [-1, 1], texture origin bottom-left",
        "right", "+Y", 1.0, "metres", _IDENTITY, _IDENTITY, (-1.0, 1.0), False, False, False, "device", "view",
        sources=("OpenGL 4.6 core spec 13.8 (clip to window z: z_w = z_ndc (f - n)/2 + (n + f)/2, glDepthRange 0..1); "
                 "8.5 (texture origin: the first row given to glTexImage2D is t = 0, the bottom)",)),
    Convention(
        "d3d", "Direct3D: left-handed view space looking down +Z, NDC z in [0, 1], texture origin top-left",
        "right", "+Y", 1.0, "metres", _IDENTITY, _FLIP_Z, (0.0, 1.0), False, False, True, "device", "view",
        sources=("DirectXMath XMMatrixPerspectiveFovLH (z_ndc = f/(f-n) - n f/((f-n) z), 0 at near, 1 at far)",
                 "D3D11 'Coordinate systems': texture (0, 0) is the top-left texel; NDC y up, viewport y down")),
    Convention(
        "vulkan", "Vulkan: OpenGL view space, NDC z in [0, 1], clip y down, texture origin top-left",
        "right", "+Y", 1.0, "metres", _IDENTITY, _IDENTITY, (0.0, 1.0), False, True, True, "device", "view",
        sources=("Vulkan spec 'Coordinate transformations': z_ndc in [0, 1] (no depthClipNegativeOneToOne), "
                 "framebuffer y down (viewport with positive height), texture (0, 0) top-left",)),
    Convention(
        "reverse-z", "Direct3D with reversed float depth: 1 at the near plane, 0 at the far one "
                     "(Unreal, Unity HDRP, FidelityFX)",
        "right", "+Y", 1.0, "metres", _IDENTITY, _FLIP_Z, (0.0, 1.0), True, False, True, "device", "view",
        sources=("FidelityFX SSSR ffx_sssr.h: FFX_SSSR_INVERTED_DEPTH_RANGE, depth 1 at the near plane; "
                 "the min-depth pyramid of a reversed buffer is a max pyramid",
                 "Unreal FReversedZPerspectiveMatrix: M[2][2] = n/(n-f), M[3][2] = -f n/(n-f) (finite far)")),
    Convention(
        "unreal", "Unreal: left-handed, Z up, centimetres; world-space normals; SceneDepth (planar, cm); "
                  "reversed device depth",
        "left", "+Z", 100.0, "centimetres", ((1, 0, 0), (0, 0, 1), (0, 1, 0)), _FLIP_Z, (0.0, 1.0), True, False,
        True, "linear", "world",
        sources=("Epic's glTF exporter GLTFCoreUtilities.cpp ConvertVector: glTF (X, Y, Z) <-> Unreal (X, Z, Y), "
                 "lengths x 100 (glTF metres, Unreal centimetres); Cesium for Unreal cesiumVectorToUnrealVector "
                 "does the same",
                 "Unreal view space (FViewMatrices, ViewRotationMatrix): x right, y up, z forward, left-handed",
                 "Unreal FReversedZPerspectiveMatrix; we give its finite-far form (Unreal's default is far at "
                 "infinity: d = n / z)")),
    Convention(
        "unity", "Unity: left-handed world, Y up, metres; camera space as OpenGL's (looking down -Z); "
                 "reversed device depth (HDRP); world-space normals; texture origin bottom-left",
        "left", "+Y", 1.0, "metres", ((-1, 0, 0), (0, 1, 0), (0, 0, 1)), _IDENTITY, (0.0, 1.0), True, False, False,
        "device", "world",
        sources=("Unity glTFast (com.unity.cloud.gltfast): glTF (x, y, z) -> Unity (-x, y, z); UniGLTF negates z "
                 "instead (a half turn about Y from ours)",
                 "Unity Camera.worldToCameraMatrix: 'camera space matches OpenGL convention: camera's forward is "
                 "the negative Z axis'",
                 "Unity 'Platform-specific rendering differences': reversed Z on D3D11/12, Vulkan, Metal; UVs "
                 "OpenGL-like (v = 0 at the bottom)")),
    Convention(
        "blender", "Blender: right-handed, Z up, metres; camera looks down its local -Z; Cycles Depth is planar "
                   "camera Z; world-space normals; layer names ViewLayer.*",
        "right", "+Z", 1.0, "metres", ((1, 0, 0), (0, 0, -1), (0, 1, 0)), _IDENTITY, (-1.0, 1.0), False, False,
        False, "linear", "world", layers=_BLENDER_LAYERS,
        sources=("Blender glTF importer io_import_scene_gltf2 (convert.py): glTF (x, y, z) -> Blender (x, -z, y)",
                 "Cycles render passes: Depth is the distance from the camera plane (planar Z), Normal and "
                 "Position are world space; multilayer EXR names ViewLayer.<Pass>.<Channel>")),
)}


def check_convention(name) -> Convention:
    """The :class:`Convention` called ``name`` (or ``name`` itself when it is one).

    Raises
    ------
    InputError
        Parameter ``convention``, listing the known ones.
    """
    if isinstance(name, Convention):
        return name
    if not isinstance(name, str) or name not in CONVENTIONS:
        raise InputError.for_parameter("convention", name, f"unknown convention (choose {', '.join(CONVENTIONS)})")
    return CONVENTIONS[name]


# ------------------------------------------------------------------ matrices
def _homogeneous(matrix3: np.ndarray, scale: float = 1.0) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = scale * matrix3
    return out


def world_matrix(convention) -> np.ndarray:
    """Our (glTF's) world -> the convention's world: ``diag(s W, 1)``, (4, 4) float64.

    Apply it to ``scene.glb``'s coordinates to get the engine's after its
    importer's axis change.
    """
    c = check_convention(convention)
    return _homogeneous(c.world_matrix3, c.unit_scale)


def view_matrix(camera: Camera, convention) -> np.ndarray:
    """The convention's world -> view matrix of ``camera``, (4, 4) float64.

    ``[V R W^T | s V t]`` where ``[R | t]`` is our camera-to-world: for a
    convention world point ``p_c = s W p``, ``view_matrix @ p_c = s V (R^T (p - t))``,
    the convention's view-space point. The rotation part is orthonormal.
    """
    c = check_convention(convention)
    rotation, translation = camera.camera_to_world[:3, :3], camera.camera_to_world[:3, 3]
    world_to_view = rotation.T
    out = np.eye(4)
    out[:3, :3] = c.view_matrix3 @ world_to_view @ c.world_matrix3.T
    out[:3, 3] = -c.unit_scale * (c.view_matrix3 @ world_to_view @ translation)
    return out


def camera_to_world_matrix(camera: Camera, convention) -> np.ndarray:
    """The inverse of :func:`view_matrix`: the convention's view -> world, (4, 4) float64.

    ``[W R V^T | s W t]``; its last column is the eye in the convention's world.
    """
    c = check_convention(convention)
    rotation, translation = camera.camera_to_world[:3, :3], camera.camera_to_world[:3, 3]
    out = np.eye(4)
    out[:3, :3] = c.world_matrix3 @ rotation @ c.view_matrix3.T
    out[:3, 3] = c.unit_scale * (c.world_matrix3 @ translation)
    return out


def clip_remap(convention) -> np.ndarray:
    """The (4, 4) matrix ``C`` taking OpenGL clip coordinates to the convention's.

    Rows: ``x' = x``; ``y' = -y`` where clip y points down (Vulkan), else
    ``y' = y``; ``z' = z`` for NDC z in [-1, 1], ``z' = (z + w) / 2`` for
    [0, 1], ``z' = (w - z) / 2`` for reversed [0, 1]; ``w' = w``. Since
    ``z_ndc' = z'/w'``, these map OpenGL's ``z_ndc`` in [-1, 1] onto the
    convention's range: ``(z_ndc + 1)/2`` or ``(1 - z_ndc)/2``.
    """
    c = check_convention(convention)
    out = np.eye(4)
    if c.ndc_y_down:
        out[1, 1] = -1.0
    if tuple(c.ndc_z_range) == (0.0, 1.0):
        out[2] = [0.0, 0.0, -0.5, 0.5] if c.reverse_z else [0.0, 0.0, 0.5, 0.5]
    return out


def projection_matrix(camera: Camera, convention) -> np.ndarray:
    """The convention's view -> clip matrix of ``camera``, (4, 4) float64.

    ``C P_gl V^-1`` with ``P_gl`` :func:`ssrtruth.camera.perspective_matrix` at
    near ``s n`` and far ``s f`` (the convention's units), ``V`` the view basis
    and ``C`` :func:`clip_remap`. For D3D (``V = diag(1, 1, -1)``, z in [0, 1])
    this is ``XMMatrixPerspectiveFovLH``: row 2 ``[0, 0, f/(f-n), -n f/(f-n)]``,
    row 3 ``[0, 0, 1, 0]``; reversed, row 2 is ``[0, 0, -n/(f-n), n f/(f-n)]``.
    The far plane is the scene's (finite), also for Unreal, whose own default
    puts it at infinity.
    """
    c = check_convention(convention)
    gl = perspective_matrix(fov_y=camera.fov_y, aspect=camera.aspect, near=c.unit_scale * camera.near,
                            far=c.unit_scale * camera.far)
    return clip_remap(c) @ gl @ _homogeneous(c.view_matrix3.T)  # V is orthogonal: V^-1 = V^T


# ------------------------------------------------------ positions and normals
def _vectors(values, name: str) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-1:] != (3,):
        raise ValueError(f"{name}: shape {values.shape}, expected (..., 3)")
    return values


def positions_from_ours(positions, camera: Camera, convention, *, space: str = "view") -> np.ndarray:
    """Our view-space points -> the convention's view (``s V q``) or world (``s W (R q + t)``) space.

    Parameters
    ----------
    positions : (..., 3) array_like
        OpenGL view space, scene units.
    camera : Camera
    convention : str or Convention
    space : {"view", "world"}

    Returns
    -------
    (..., 3) float64 array
        The convention's units.
    """
    c = check_convention(convention)
    q = _vectors(positions, "positions")
    if check_normal_space(space) == "view":
        return c.unit_scale * (q @ c.view_matrix3.T)
    return c.unit_scale * (camera.view_to_world(q) @ c.world_matrix3.T)


def positions_to_ours(positions, camera: Camera, convention, *, space: str = "view") -> np.ndarray:
    """The inverse of :func:`positions_from_ours`: ``V^T q_c / s``, or our view space of ``W^T p_c / s``."""
    c = check_convention(convention)
    p = _vectors(positions, "positions") / c.unit_scale
    if check_normal_space(space) == "view":
        return p @ c.view_matrix3
    return camera.world_to_view(p @ c.world_matrix3)


def normals_from_ours(normals, camera: Camera, convention, *, space: str = "view") -> np.ndarray:
    """Our view-space normals -> the convention's view (``V m``) or world (``W R m``) space, (..., 3) float64.

    Rotations and axis changes only (no scale): unit normals stay unit, zeros
    (background) stay zero.
    """
    c = check_convention(convention)
    m = _vectors(normals, "normals")
    if check_normal_space(space) == "view":
        return m @ c.view_matrix3.T
    return camera.view_to_world_directions(m) @ c.world_matrix3.T


def normals_to_ours(normals, camera: Camera, convention, *, space: str = "view") -> np.ndarray:
    """The inverse of :func:`normals_from_ours`: ``V^T m_c`` or ``R^T W^T m_c``."""
    c = check_convention(convention)
    m = _vectors(normals, "normals")
    if check_normal_space(space) == "view":
        return m @ c.view_matrix3
    return camera.world_to_view_directions(m @ c.world_matrix3)


# ---------------------------------------------------------------------- depth
def _ray_forward(camera: Camera, px, py) -> np.ndarray:
    """``-z`` of the unit view ray through screen points (pixel centres by default): planar / radial."""
    if px is None and py is None:
        directions = camera.view_ray_directions()
    else:
        directions = camera.view_ray_directions(px, py)
    return -directions[..., 2]


def depth_from_ours(linear_depth, camera: Camera, convention, *, kind: str | None = None, px=None,
                    py=None) -> np.ndarray:
    """Our linear depth ``L = -z_view`` -> the convention's depth of ``kind``.

    - ``device``: the depth-buffer value, ``d = f (L - n) / (L (f - n))``
      (:meth:`Camera.window_depth`, the same for OpenGL, D3D and Vulkan), or
      ``1 - d = n (f - L) / (L (f - n))`` where the convention reverses depth
      (scale-free: ``n``, ``f`` and ``L`` scale alike);
    - ``linear``: ``s L``, planar (as Cycles' Depth and Unreal's SceneDepth);
    - ``radial``: ``s L / c`` with ``c = -z`` of the unit ray through the
      pixel (``s |q|`` for a point ``q`` on that ray).

    Parameters
    ----------
    linear_depth : array_like
        Scene units, > 0.
    kind : str, optional
        One of :data:`DEPTH_KINDS`; default the convention's.
    px, py : array_like, optional
        Our screen coordinates (pixels, y down) of each value, for ``radial``;
        default: every pixel centre (then ``linear_depth`` is (H, W)).

    Returns
    -------
    float64 array like ``linear_depth``
    """
    c = check_convention(convention)
    kind = check_depth_kind(kind or c.depth)
    linear = np.asarray(linear_depth, dtype=np.float64)
    if kind == "linear":
        return c.unit_scale * linear
    if kind == "radial":
        return c.unit_scale * linear / _ray_forward(camera, px, py)
    with np.errstate(divide="ignore", invalid="ignore"):
        if c.reverse_z:  # directly, not as 1 - d: reversed depth keeps its precision near 0 (far away)
            n, f = camera.near, camera.far
            return n * (f - linear) / (linear * (f - n))
        return camera.window_depth(-linear)


def linear_depth_to_ours(depth, camera: Camera, convention, *, kind: str | None = None, px=None,
                         py=None) -> np.ndarray:
    """The inverse of :func:`depth_from_ours`: our linear depth ``L`` (scene units) of a convention's depth.

    - ``device``: ``L = n f / (f - d (f - n))`` (:meth:`Camera.linear_depth`),
      reversed ``L = n f / (n + d (f - n))``;
    - ``linear``: ``L = D / s``;
    - ``radial``: ``L = c D / s`` (``c`` as in :func:`depth_from_ours`).
    """
    c = check_convention(convention)
    kind = check_depth_kind(kind or c.depth)
    value = np.asarray(depth, dtype=np.float64)
    if kind == "linear":
        return value / c.unit_scale
    if kind == "radial":
        return value * _ray_forward(camera, px, py) / c.unit_scale
    if c.reverse_z:
        n, f = camera.near, camera.far
        with np.errstate(divide="ignore"):
            return n * f / (n + value * (f - n))
    return camera.linear_depth(value)


def window_depth_to_ours(depth, camera: Camera, convention, *, kind: str | None = None, px=None,
                         py=None) -> np.ndarray:
    """Our window depth (``z_ndc * 0.5 + 0.5``, [0, 1]) of a convention's depth: :meth:`Camera.window_depth`
    of ``-`` :func:`linear_depth_to_ours`."""
    linear = linear_depth_to_ours(depth, camera, convention, kind=kind, px=px, py=py)
    with np.errstate(divide="ignore", invalid="ignore"):
        return camera.window_depth(-linear)


# --------------------------------------------------------- screen coordinates
def pixels_from_ours(px, py, camera: Camera, convention):
    """Our screen pixels (x right, y down from the top) -> the convention's: ``(x, y)`` where its texture
    y points down, ``(x, H - y)`` where it points up (y from the bottom). Pixel centres stay at ``+ 0.5``."""
    c = check_convention(convention)
    px, py = np.asarray(px, dtype=np.float64), np.asarray(py, dtype=np.float64)
    return px, (py if c.texture_y_down else camera.height - py)


def pixels_to_ours(x, y, camera: Camera, convention):
    """The inverse of :func:`pixels_from_ours` (the same flip)."""
    return pixels_from_ours(x, y, camera, convention)


def uv_from_pixels(px, py, camera: Camera, convention):
    """Our screen pixels -> the convention's texture coordinates.

    ``u = x / W``; ``v = y / H`` where texture y points down, ``v = 1 - y / H``
    where it points up. Texel ``(row i, col j)`` (row 0 the top) has its centre
    at ``u = (j + 0.5) / W`` and ``v = (i + 0.5) / H`` or ``1 - (i + 0.5) / H``
    (the usual half-texel centres of every API).
    """
    x, y = pixels_from_ours(px, py, camera, convention)
    return x / camera.width, y / camera.height


def uv_to_pixels(u, v, camera: Camera, convention):
    """The inverse of :func:`uv_from_pixels`: our screen pixels ``(x, y)`` (y down from the top)."""
    x = np.asarray(u, dtype=np.float64) * camera.width
    y = np.asarray(v, dtype=np.float64) * camera.height
    return pixels_to_ours(x, y, camera, convention)


def ndc_from_pixels(px, py, camera: Camera, convention):
    """Our screen pixels -> the convention's NDC ``(x, y)`` in [-1, 1]: ``x = 2 px / W - 1``;
    ``y = 1 - 2 py / H`` (NDC y up) or ``2 py / H - 1`` (Vulkan, y down)."""
    c = check_convention(convention)
    px, py = np.asarray(px, dtype=np.float64), np.asarray(py, dtype=np.float64)
    y = 2.0 * py / camera.height - 1.0
    return 2.0 * px / camera.width - 1.0, (y if c.ndc_y_down else -y)
