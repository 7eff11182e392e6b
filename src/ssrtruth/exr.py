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
        with _quiet_stderr():  # OpenEXR's C core prints its own complaints to fd 2
            file = OpenEXR.File(str(path), separate_channels=True)
            channels = {name: ch.pixels for name, ch in file.channels().items()}
            header = file.header()
    except Exception as exc:  # OpenEXR raises bare RuntimeError/IOError variants
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: not a readable EXR file ({first})") from None
    attributes = {k[len(PREFIX):] if k.startswith(PREFIX) else k: v for k, v in header.items()}
    return channels, attributes


class _quiet_stderr:
    """Point file descriptor 2 at /dev/null for the duration (C libraries' messages)."""

    def __enter__(self):
        import sys

        sys.stderr.flush()
        self.saved = os.dup(2)
        self.null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.null, 2)
        return self

    def __exit__(self, *exc):
        os.dup2(self.saved, 2)
        os.close(self.saved)
        os.close(self.null)
        return False


def _construct(cls, source, **fields):
    """Build a buffer type; shape or value errors become one-line InputErrors naming the file."""
    try:
        return cls(**fields)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{source}: {exc}") from None


def _check_finite(source, named: dict) -> None:
    for name, value in named.items():
        value = np.asarray(value)
        if value.dtype.kind == "f":
            bad = ~np.isfinite(value)
            if name == "hit_distance":
                bad &= ~np.isposinf(value)  # inf means "escaped"
            if name.endswith("_stderr"):
                bad &= ~np.isnan(value)  # NaN means "not estimated" (one Monte Carlo sample)
                bad |= value < 0
            if bad.any():
                raise InputError(f"{source}: layer {name!r} has {int(bad.sum())} NaN/Inf "
                                 f"{'or negative ' if name.endswith('_stderr') else ''}values")


def _camera(attributes, path) -> Camera:
    if "camera" not in attributes:
        raise InputError(f"{path}: no ssrtruth:camera attribute (not written by ssrtruth?)")
    return Camera.from_json(attributes["camera"])


def _common_attributes(camera: Camera, kind: str, metadata: dict) -> dict:
    # Imath's M44f multiplies row vectors (translation in the last row): the
    # transposes of our column-vector matrices. The camera looks down -Z (OpenGL).
    attrs = {"kind": kind, "camera": camera.to_json(),
             "worldToCamera": np.ascontiguousarray(camera.view_matrix.T, dtype=np.float32),
             "worldToNDC": np.ascontiguousarray((camera.projection_matrix @ camera.view_matrix).T, dtype=np.float32)}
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
    camera = _camera(attributes, path)
    fields = GBuffer.decode_channels(channels, source=str(path))
    _check_finite(path, fields)
    return _construct(GBuffer, path, camera=camera, shape_names=tuple(meta.get("shape_names", ())), **fields), meta


def save_truth(path, truth: Truth, camera: Camera, *, metadata: dict | None = None) -> None:
    write_exr(path, truth.to_channels(), _common_attributes(camera, Truth.KIND, metadata or {}))


def load_truth(path) -> tuple[Truth, dict]:
    channels, attributes = read_exr(path)
    _check_kind(attributes, Truth.KIND, path)
    fields = Truth.decode_channels(channels, source=str(path))
    _check_finite(path, fields)
    return _construct(Truth, path, **fields), _metadata(attributes)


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
    _check_finite(path, {"faces": faces, "probe": np.asarray(probe, dtype=float),
                         "proxy_min": np.asarray(lo, dtype=float), "proxy_max": np.asarray(hi, dtype=float)})
    return _construct(Cubemap, path, faces=faces, probe=probe, proxy_min=lo, proxy_max=hi), meta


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
    from .buffers import Trace
    from .ssr_params import SSRParams
    from .vocabulary import METHODS

    channels, attributes = read_exr(path)
    _check_kind(attributes, Trace.KIND, path)
    meta = _metadata(attributes)
    try:
        params = SSRParams(**meta["params"])
        method = meta["method"]
    except (KeyError, TypeError, InputError) as exc:
        raise InputError(f"{path}: SSR metadata lacks or mangles {exc}") from None
    if method not in METHODS:
        raise InputError(f"{path}: unknown SSR method {method!r} in its metadata")
    fields = Trace.decode_channels(channels, source=str(path))
    _check_finite(path, {k: v for k, v in fields.items() if k != "hit_pixel"})  # hit_pixel is NaN without a hit
    seconds = float(meta.get("seconds", 0.0))
    return _construct(Trace, path, method=method, params=params, seconds=seconds, **fields), meta, channels
