"""``ssrtruth export``: a render directory's frame in an engine's conventions, and the way back.

:func:`export_directory` writes, all or nothing, into the output directory:

- ``gbuffer-<convention>.exr``: the G-buffer's layers (:data:`ssrtruth.conventions.EXPORT_LAYERS`)
  with positions and normals in the convention's view or world space and
  units, depth of the chosen kind, under the convention's layer names; the
  header holds the render's camera (as every ssrtruth EXR) and, as
  ``ssrtruth:convention``, the content of ``camera.json``;
- ``camera.json``: size, fov, near/far, the view, projection and
  camera-to-world matrices in the convention (their layout stated), its
  depth range and texture origin, what each layer holds;
- ``scene.glb``: the scene as glTF binary (:func:`ssrtruth.gt.gltf.scene_glb`):
  meshes, materials, the view's camera and the lights.

:func:`read_export` reads an exported G-buffer back and converts it to ours
(OpenGL view space, window depth), which is how an engine's own files in a
convention come back in (:mod:`ssrtruth.conventions` does the arithmetic).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numpy as np

from . import conventions
from .exceptions import InputError

__all__ = ["EXPORT_KIND", "CAMERA_FORMAT", "EXPORT_NAMES", "export_files", "export_stale", "export_directory", "camera_description",
           "read_export"]

log = logging.getLogger("ssrtruth")

#: ``ssrtruth:kind`` of an exported G-buffer.
EXPORT_KIND = "gbuffer-export"
#: ``format`` of ``camera.json``.
CAMERA_FORMAT = "ssrtruth-camera/1"
#: Every file name an export may write, in any convention (the names of :func:`export_files`).
EXPORT_NAMES = (*(f"gbuffer-{name}.exr" for name in conventions.CONVENTIONS), "camera.json", "scene.glb")

_MATRIX_LAYOUT = ("row-major nested lists (m[i][j]: row i, column j) acting on column vectors: "
                  "clip = projection @ view @ [x, y, z, 1]; row-vector engines (Unreal FMatrix, DirectXMath, "
                  "HLSL mul(v, M)) use the transposes")


def export_files(convention) -> dict:
    """What ``ssrtruth export --convention NAME`` writes, file -> what it holds."""
    c = conventions.check_convention(convention)
    names = c.layer_names
    layers = ", ".join(f"{names[field]} ({field})" if names[field] != field else field
                       for field, _ in conventions.EXPORT_LAYERS)
    return {
        f"gbuffer-{c.name}.exr": f"G-buffer layers {layers} in the {c.name} convention (positions and normals "
                                 "in its view or world space and units, depth device, linear or radial); the "
                                 "render's camera and camera.json's content in the header",
        "camera.json": "size, fov, near/far, view, projection and camera-to-world matrices in the convention "
                       "(layout stated), depth range, texture origin, the layers' meaning",
        "scene.glb": "the scene as glTF binary: meshes, base colours and textures, roughness/metalness, the "
                     "view's camera, the lights as KHR_lights_punctual",
    }


def export_stale(convention) -> list[str]:
    """The export files of the other conventions: ``camera.json`` and ``scene.glb`` are shared, so an
    export replaces the G-buffers exported earlier in another convention (they no longer match them)."""
    c = conventions.check_convention(convention)
    return [f"gbuffer-{name}.exr" for name in conventions.CONVENTIONS if name != c.name]


# ---------------------------------------------------------------- camera.json
def camera_description(camera, convention, *, depth: str | None = None, normals: str | None = None) -> dict:
    """The content of ``camera.json``: the camera and the frame's layout in ``convention``.

    Parameters
    ----------
    camera : ssrtruth.camera.Camera
    convention : str or Convention
    depth : str, optional
        Depth kind of the exported layer (default: the convention's).
    normals : str, optional
        Space of the exported positions and normals (default: the convention's).

    Returns
    -------
    dict
        JSON-serialisable.
    """
    import math

    c = conventions.check_convention(convention)
    depth = conventions.check_depth_kind(depth or c.depth)
    normals = conventions.check_normal_space(normals or c.normals)
    names = c.channel_names()
    s = c.unit_scale
    view = conventions.view_matrix(camera, c)
    projection = conventions.projection_matrix(camera, c)
    fov_x = math.degrees(2.0 * math.atan(camera.tan_half_fov_y * camera.aspect))
    device = ("depth-buffer value in [0, 1]: " + ("1 at the near plane, 0 at the far one (reversed)" if c.reverse_z
                                                  else "0 at the near plane, 1 at the far one"))
    depth_meaning = {"device": device,
                     "linear": f"planar distance along the view axis, {c.units} (-z of OpenGL view space)",
                     "radial": f"distance from the eye, {c.units}"}[depth]
    return {
        "format": CAMERA_FORMAT,
        "convention": c.name,
        "summary": c.summary,
        "size": [camera.width, camera.height],
        "fov_y_degrees": float(camera.fov_y),
        "fov_x_degrees": fov_x,
        "near": s * camera.near,
        "far": s * camera.far,
        "units": c.units,
        "world": {"handedness": c.handedness, "up": c.up_axis,
                  "from_gltf": conventions.world_matrix(c).tolist(),
                  "note": "scene.glb holds the scene's own coordinates (glTF: right-handed, +Y up, metres); "
                          "from_gltf is this engine's glTF importer axis change and unit scale"},
        "view_space": {"handedness": c.view_handedness, "forward": c.view_forward, "up": "+Y", "right": "+X"},
        "ndc": {"z_range": list(c.ndc_z_range), "reverse_z": c.reverse_z, "y": "down" if c.ndc_y_down else "up"},
        "texture": {"origin": "top-left" if c.texture_y_down else "bottom-left",
                    "v": "down" if c.texture_y_down else "up",
                    "texel_centre": ("texel (row i, col j), row 0 the image's top, is centred at u = (j + 0.5) / W, "
                                     + ("v = (i + 0.5) / H" if c.texture_y_down else "v = 1 - (i + 0.5) / H")),
                    "rows": "EXR rows are stored top row first, as in every EXR; a v-up engine flips them on "
                            "upload as it does for any image"},
        "matrices": {"layout": _MATRIX_LAYOUT, "view": view.tolist(), "projection": projection.tolist(),
                     "view_projection": (projection @ view).tolist(),
                     "camera_to_world": conventions.camera_to_world_matrix(camera, c).tolist()},
        "depth": {"kind": depth, "channel": names["depth"][0], "meaning": depth_meaning,
                  "background": "the far plane's value (where valid is 0)"},
        "normals": {"space": normals, "channels": names["normal"], "positions": names["position"],
                    "meaning": f"unit shading normals turned towards the camera and points ({c.units}) in the "
                               f"{'convention view' if normals == 'view' else 'world'} space; 0 normals on "
                               "the background"},
        "layers": {field: names[field] for field, _ in conventions.EXPORT_LAYERS},
        "ids": "shape.I indexes shape_names (-1 as 0xFFFFFFFF: background)",
        "sources": list(c.sources),
    }


# ---------------------------------------------------------------------- export
def _export_channels(gbuffer, c, *, depth: str, normals: str) -> dict:
    """Channel name -> (H, W) array of the exported G-buffer."""
    camera = gbuffer.camera
    names = c.channel_names()
    fields = {
        "color": gbuffer.color, "albedo": gbuffer.albedo, "r0": gbuffer.r0, "roughness": gbuffer.roughness,
        "position": conventions.positions_from_ours(gbuffer.position, camera, c, space=normals),
        "normal": conventions.normals_from_ours(gbuffer.normal, camera, c, space=normals),
        "depth": conventions.depth_from_ours(gbuffer.linear_depth, camera, c, kind=depth),
        "reflective": gbuffer.reflective, "valid": gbuffer.valid,
    }
    channels = {}
    for field, _ in conventions.EXPORT_LAYERS:
        if field == "shape":
            channels[names[field][0]] = np.ascontiguousarray(gbuffer.shape_id, dtype=np.int32).view(np.uint32)
            continue
        value = np.asarray(fields[field], dtype=np.float32)
        if value.ndim == 2:
            channels[names[field][0]] = np.ascontiguousarray(value)
        else:
            for i, channel in enumerate(names[field]):
                channels[channel] = np.ascontiguousarray(value[..., i])
    return channels


def _load_scene_of(directory: Path, meta: dict, gbuffer):
    """The render's scene, reloaded from its metadata; its shapes must be the G-buffer's."""
    from .gt import load_scene

    source = meta.get("scene_file")
    name = source if isinstance(source, str) and Path(source).is_file() else meta.get("scene")
    if not isinstance(name, str) or not name:
        raise InputError(f"{directory / 'gbuffer.exr'}: metadata names no scene to export as scene.glb")
    mirror_floor = any("--mirror-floor" in str(line) for line in meta.get("defaults", []))
    scene = load_scene(name, mirror_floor=mirror_floor)
    if tuple(scene.shape_names) != tuple(gbuffer.shape_names):
        raise InputError(f"{directory / 'gbuffer.exr'}: the scene {name} no longer has the render's shapes "
                         "(it changed since the render; render it again)")
    mirror = [m for m in meta.get("mirror", []) if m not in scene.mirror]
    return scene, mirror


def export_directory(directory: str | os.PathLike, output: str | os.PathLike, *, convention: str,
                     depth: str | None = None, normals: str | None = None) -> list[Path]:
    """Write a render directory's G-buffer, camera and scene in an engine's conventions (``ssrtruth export``).

    Parameters
    ----------
    directory : path
        Output of :func:`ssrtruth.jobs.render_directory` (``gbuffer.exr`` and its metadata).
    output : path
        Where the files go (created); may be ``directory`` itself.
    convention : str
        A name of :data:`ssrtruth.conventions.CONVENTIONS`.
    depth : {"device", "linear", "radial"}, optional
        Depth kind of the exported layer; default the convention's.
    normals : {"view", "world"}, optional
        Space of the exported positions and normals; default the convention's.

    Returns
    -------
    list of Path
        The files written (:func:`export_files`), published together; the
        other conventions' G-buffers in ``output`` are removed
        (:func:`export_stale`).

    Raises
    ------
    InputError
        An unknown convention, depth kind or space (one line listing the
        known ones), a directory that is not a render, a scene that changed.
    """
    from . import exr
    from .atomic import OutputSet, check_published, prepare_output_dir

    c = conventions.check_convention(convention)
    depth = conventions.check_depth_kind(depth if depth is not None else c.depth)
    normals = conventions.check_normal_space(normals if normals is not None else c.normals)
    from .jobs import _check_directory

    directory = _check_directory(directory)
    prepare_output_dir(output, create=False)  # fail before the work, not after
    log.info(f"reading {directory}")
    gbuffer, meta = exr.load_gbuffer(directory / "gbuffer.exr")
    check_published(directory, ["gbuffer.exr"])
    camera = gbuffer.camera
    scene, mirror = _load_scene_of(directory, meta, gbuffer)
    from .gt.gltf import scene_glb

    view = str(meta.get("view") or scene.default_view)
    log.info(f"converting {scene.name!r} view {view!r} to the {c.name} convention "
             f"(depth {depth}, positions and normals in {normals} space)")
    glb = scene_glb(scene, camera, view=view, mirror=mirror)
    for line in glb.warnings:
        log.warning(line)
    description = camera_description(camera, c, depth=depth, normals=normals)
    header = {key: meta[key] for key in ("scene", "scene_file", "view", "mirror", "shading", "versions")
              if key in meta}
    header.update(shape_names=list(gbuffer.shape_names), convention=description)
    with OutputSet(prepare_output_dir(output), command="export", stale=export_stale(c)) as out:
        exr.write_exr(out.path(f"gbuffer-{c.name}.exr"), _export_channels(gbuffer, c, depth=depth, normals=normals),
                      exr.common_attributes(camera, EXPORT_KIND, header))
        out.path("camera.json").write_text(json.dumps(description, indent=1) + "\n")
        out.path("scene.glb").write_bytes(glb.data)
    log.info(f"wrote {len(out.written)} files: {glb.triangles} triangles, {glb.materials} materials, "
             f"{glb.lights} lights")
    return out.written


# ------------------------------------------------------------------- read back
def read_export(path: str | os.PathLike) -> tuple[dict, dict]:
    """Read an exported G-buffer and convert it back to ours.

    Parameters
    ----------
    path : path
        A ``gbuffer-<convention>.exr`` written by :func:`export_directory`.

    Returns
    -------
    fields : dict
        ``camera`` (:class:`~ssrtruth.camera.Camera`), ``color``, ``albedo``,
        ``r0`` (H, W, 3) and ``roughness`` (H, W) float32 as written;
        ``position``, ``normal`` (H, W, 3) float64 in OpenGL view space;
        ``depth`` (window depth) and ``linear_depth`` (scene units), (H, W)
        float64; ``reflective``, ``valid`` (H, W) bool; ``shape_id`` (H, W) int32.
    description : dict
        The header's ``camera.json`` content (convention, depth kind, space).

    Raises
    ------
    InputError
        Not an export, a missing layer, an unknown convention: one line naming the file.
    """
    from . import exr
    from .camera import Camera

    channels, attributes = exr.read_exr(path)
    if attributes.get("kind") != EXPORT_KIND:
        raise InputError(f"{path}: not an ssrtruth export (kind {attributes.get('kind')!r})")
    try:
        camera = Camera.from_json(attributes["camera"])
        description = json.loads(attributes["convention"])
        c = conventions.check_convention(description["convention"])
        depth = conventions.check_depth_kind(description["depth"]["kind"])
        normals = conventions.check_normal_space(description["normals"]["space"])
    except (KeyError, TypeError, ValueError) as exc:  # InputError is a ValueError
        raise InputError(f"{path}: camera or convention metadata missing or malformed ({exc})") from None
    names = c.channel_names()
    missing = [name for channel_list in names.values() for name in channel_list if name not in channels]
    if missing:
        raise InputError(f"{path}: missing EXR channels {', '.join(missing[:4])}")

    def field(name):
        planes = [channels[n] for n in names[name]]
        return planes[0] if len(planes) == 1 else np.stack(planes, axis=-1)

    linear = conventions.linear_depth_to_ours(field("depth"), camera, c, kind=depth)
    out = {
        "camera": camera, "color": field("color"), "albedo": field("albedo"), "r0": field("r0"),
        "roughness": field("roughness"),
        "position": conventions.positions_to_ours(field("position"), camera, c, space=normals),
        "normal": conventions.normals_to_ours(field("normal"), camera, c, space=normals),
        "linear_depth": linear, "depth": camera.window_depth(-linear),
        "reflective": field("reflective") > 0.5, "valid": field("valid") > 0.5,
        "shape_id": np.ascontiguousarray(field("shape"), dtype=np.uint32).view(np.int32),
    }
    return out, description
