"""EXR files with named layers and ssrtruth metadata (OpenEXR 3.x).

Layers are ``name.channel`` (``color.R``, ``position.X``, ``depth.Z``,
``reflective.A``, ``shape.I``), readable in tev, Nuke or Blender. Metadata goes
into the header as ``ssrtruth:*`` string attributes (JSON for structured
values), plus the standard ``worldToCamera``/``worldToNDC`` matrices.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .buffers import Cubemap, GBuffer, Truth
from .camera import Camera
from .exceptions import InputError

__all__ = ["write_exr", "read_exr", "save_gbuffer", "load_gbuffer", "save_truth", "load_truth",
           "save_cubemap", "load_cubemap", "save_trace", "load_trace", "PREFIX"]

PREFIX = "ssrtruth:"


def write_exr(path: str | os.PathLike, channels: dict[str, np.ndarray], attributes: dict | None = None) -> None:
    """Write 2-D channels (float32 -> FLOAT, uint32 -> UINT) with ZIP compression.

    ``attributes`` values may be str, float, int or (4, 4) float32 arrays; keys
    without a namespace get the ``ssrtruth:`` prefix.
    """
    import OpenEXR

    if OpenEXR.global_thread_count() < (os.cpu_count() or 1):
        OpenEXR.set_global_thread_count(os.cpu_count() or 1)  # ZIP compression in parallel: 2x on 2 cores
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for key, value in (attributes or {}).items():
        if ":" not in key and key not in ("worldToCamera", "worldToNDC"):
            key = PREFIX + key
        header[key] = value
    shapes = {v.shape for v in channels.values()}
    if len(shapes) != 1:
        raise ValueError(f"write_exr: channels have different shapes {sorted(shapes)}")
    OpenEXR.File(header, dict(channels)).write(str(path))


def read_exr(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """Read every channel and the header; ``ssrtruth:`` attributes lose the prefix."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        file = OpenEXR.File(str(path), separate_channels=True)
        channels = {name: ch.pixels for name, ch in file.channels().items()}
        header = file.header()
    except Exception as exc:  # OpenEXR raises bare RuntimeError/IOError variants
        raise InputError(f"{path}: not a readable EXR file ({exc})") from None
    attributes = {k[len(PREFIX):] if k.startswith(PREFIX) else k: v for k, v in header.items()}
    return channels, attributes


def _common_attributes(camera: Camera, kind: str, metadata: dict) -> dict:
    attrs = {"kind": kind, "camera": camera.to_json(),
             "worldToCamera": camera.view_matrix.astype(np.float32),
             "worldToNDC": (camera.projection_matrix @ camera.view_matrix).astype(np.float32)}
    for key, value in metadata.items():
        attrs[key] = value if isinstance(value, str) else json.dumps(value)
    return attrs


def _check_kind(attributes: dict, kind: str, path) -> None:
    found = attributes.get("kind")
    if found != kind:
        raise InputError(f"{path}: not an ssrtruth {kind} EXR (kind {found!r})")


def _metadata(attributes: dict) -> dict:
    out = {}
    for key, value in attributes.items():
        if isinstance(value, str):
            try:
                out[key] = json.loads(value)
            except json.JSONDecodeError:
                out[key] = value
    return out


def save_gbuffer(path, gbuffer: GBuffer, *, metadata: dict | None = None) -> None:
    meta = dict(metadata or {})
    meta["shape_names"] = list(gbuffer.shape_names)
    write_exr(path, gbuffer.to_channels(), _common_attributes(gbuffer.camera, GBuffer.KIND, meta))


def load_gbuffer(path) -> tuple[GBuffer, dict]:
    """Read a G-buffer EXR; returns the G-buffer and its metadata dict."""
    channels, attributes = read_exr(path)
    _check_kind(attributes, GBuffer.KIND, path)
    meta = _metadata(attributes)
    camera = Camera.from_json(attributes["camera"])
    fields = GBuffer.decode_channels(channels, source=str(path))
    return GBuffer(camera=camera, shape_names=tuple(meta.get("shape_names", ())), **fields), meta


def save_truth(path, truth: Truth, camera: Camera, *, metadata: dict | None = None) -> None:
    write_exr(path, truth.to_channels(), _common_attributes(camera, Truth.KIND, metadata or {}))


def load_truth(path) -> tuple[Truth, dict]:
    channels, attributes = read_exr(path)
    _check_kind(attributes, Truth.KIND, path)
    return Truth(**Truth.decode_channels(channels, source=str(path))), _metadata(attributes)


def save_cubemap(path, cubemap: Cubemap, *, metadata: dict | None = None) -> None:
    meta = dict(metadata or {})
    meta.update(kind=Cubemap.KIND, probe=cubemap.probe.tolist(),
                proxy_min=cubemap.proxy_min.tolist(), proxy_max=cubemap.proxy_max.tolist(),
                face_order="px nx py ny pz nz (OpenGL), OpenGL texel layout")
    attrs = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in meta.items()}
    write_exr(path, cubemap.to_channels(), attrs)


def load_cubemap(path) -> tuple[Cubemap, dict]:
    channels, attributes = read_exr(path)
    _check_kind(attributes, Cubemap.KIND, path)
    meta = _metadata(attributes)
    try:
        probe, lo, hi = meta["probe"], meta["proxy_min"], meta["proxy_max"]
    except KeyError as exc:
        raise InputError(f"{path}: cubemap metadata lacks {exc}") from None
    faces = Cubemap.decode_faces(channels, source=str(path))
    return Cubemap(faces, probe, lo, hi), meta


def save_trace(path, trace, camera: Camera, *, extra_layers: dict | None = None, metadata: dict | None = None) -> None:
    """Write an SSR trace, plus ``extra_layers`` (name -> (H, W, 3) RGB image), e.g. composites."""
    meta = dict(metadata or {})
    meta.update(method=trace.method, params=trace.params.to_dict(), seconds=trace.seconds)
    channels = trace.to_channels()
    for name, image in (extra_layers or {}).items():
        for c, channel in enumerate("RGB"):
            channels[f"{name}.{channel}"] = np.ascontiguousarray(image[..., c], dtype=np.float32)
    write_exr(path, channels, _common_attributes(camera, trace.KIND, meta))


def load_trace(path):
    """Read an SSR trace EXR; returns ``(trace, metadata, channels)``."""
    from .ssr import Trace
    from .ssr_params import SSRParams

    channels, attributes = read_exr(path)
    _check_kind(attributes, Trace.KIND, path)
    meta = _metadata(attributes)
    try:
        params = SSRParams(**meta["params"])
        method = meta["method"]
    except (KeyError, TypeError) as exc:
        raise InputError(f"{path}: SSR metadata lacks or mangles {exc}") from None
    fields = Trace.decode_channels(channels, source=str(path))
    seconds = float(meta.get("seconds", 0.0))
    return Trace(method=method, params=params, seconds=seconds, **fields), meta, channels
