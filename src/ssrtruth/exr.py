"""EXR files with named layers and ssrtruth metadata (OpenEXR 3.x).

Layers are ``name.channel`` (``color.R``, ``position.X``, ``depth.Z``,
``reflective.A``, ``shape.I``), readable in tev, Nuke or Blender. Metadata goes
into the header as ``ssrtruth:*`` string attributes (JSON for structured
values), plus the standard ``worldToCamera``/``worldToNDC`` matrices.

Headers hold only what is the same on every rerun (no timings, no dates), so
the same render or trace twice gives byte-identical files. A trace's wall time
goes to a JSON sidecar beside its EXR (:func:`trace_timing_path`), which
:func:`load_trace` reads back when it is there.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .buffers import Cubemap, GBuffer, Truth
from .camera import Camera
from .exceptions import InputError

__all__ = ["write_exr", "read_exr", "image_size", "save_gbuffer", "load_gbuffer", "save_truth", "load_truth",
           "save_cubemap", "load_cubemap", "save_billboards", "load_billboards", "save_trace", "load_trace",
           "trace_timing_path", "common_attributes", "PREFIX", "VOLATILE_KEYS"]

PREFIX = "ssrtruth:"

#: Metadata that changes from one run to the next; never written into an EXR header.
VOLATILE_KEYS = ("seconds", "created", "timings", "date")


def write_exr(path: str | os.PathLike, channels: dict[str, np.ndarray], attributes: dict | None = None) -> None:
    """Write 2-D channels (float32 -> FLOAT, uint32 -> UINT) with ZIP compression.

    A C-contiguous (H, W, 3) float32 value named ``"x"`` is written as the
    channels ``x.R``, ``x.G``, ``x.B`` straight from the interleaved array
    (OpenEXR's binding splits it; the file is the one the three planes give,
    byte for byte, without their copies). ``attributes`` values may be str,
    float, int or (4, 4) float32 arrays; keys without a namespace get the
    ``ssrtruth:`` prefix.
    """
    import OpenEXR

    if OpenEXR.global_thread_count() < (os.cpu_count() or 1):
        OpenEXR.set_global_thread_count(os.cpu_count() or 1)  # ZIP compression in parallel: 2x on 2 cores
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for key, value in (attributes or {}).items():
        if ":" not in key and key not in ("worldToCamera", "worldToNDC"):
            key = PREFIX + key
        header[key] = value
    for name, value in channels.items():
        if value.ndim == 3 and not (value.shape[2] == 3 and value.dtype == np.float32
                                    and value.flags["C_CONTIGUOUS"]):
            raise ValueError(f"write_exr: channel {name!r} is {value.dtype} {value.shape}; an interleaved layer "
                             "must be C-contiguous float32 (H, W, 3)")
    shapes = {v.shape[:2] for v in channels.values()}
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
        with _quiet_output():  # OpenEXR prints its own complaints on fds 1 and 2
            file = OpenEXR.File(str(path), separate_channels=True)
            channels = {name: ch.pixels for name, ch in file.channels().items()}
            header = file.header()
    except Exception as exc:  # OpenEXR raises bare RuntimeError/IOError variants
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: not a readable EXR file ({first})") from None
    attributes = {k[len(PREFIX):] if k.startswith(PREFIX) else k: v for k, v in header.items()}
    return channels, attributes


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """``(width, height)`` of an EXR file from its header alone (no pixels read: cheap at any size).

    Raises
    ------
    InputError
        The file is missing or not a readable EXR file.
    """
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        with _quiet_output():
            header = OpenEXR.File(str(path), header_only=True).header()
        (x0, y0), (x1, y1) = header["dataWindow"]
        return int(x1) - int(x0) + 1, int(y1) - int(y0) + 1
    except Exception as exc:  # OpenEXR raises bare RuntimeError/IOError variants
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: not a readable EXR file ({first})") from None


class _quiet_output:
    """Point file descriptors 1 and 2 at /dev/null for the duration: OpenEXR's
    C++ library and its binding print warnings about corrupt files on both, and
    the error we raise already names the file."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        self.null = os.open(os.devnull, os.O_WRONLY)
        self.saved = {fd: os.dup(fd) for fd in (1, 2)}
        for fd in self.saved:
            os.dup2(self.null, fd)
        return self

    def __exit__(self, *exc):
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        for fd, saved in self.saved.items():
            os.dup2(saved, fd)
            os.close(saved)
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
            if name in ("hit_distance", "back_depth", "second_depth"):
                bad &= ~np.isposinf(value)  # inf means "escaped" / "no such layer at the pixel"
            if name.endswith("_stderr"):
                bad &= ~np.isnan(value)  # NaN means "not estimated" (one Monte Carlo sample)
                bad |= value < 0
            if bad.any():
                raise InputError(f"{source}: layer {name!r} has {int(bad.sum())} NaN/Inf "
                                 f"{'or negative ' if name.endswith('_stderr') else ''}values")


def _camera(attributes, path) -> Camera:
    if "camera" not in attributes:
        raise InputError(f"{path}: no ssrtruth:camera attribute (not written by ssrtruth?)")
    text = attributes["camera"]
    if not isinstance(text, (str, bytes)):
        raise InputError(f"{path}: ssrtruth:camera attribute is a {type(text).__name__}, not JSON text")
    try:
        return Camera.from_json(text)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as exc:
        raise InputError(f"{path}: camera metadata: missing or malformed field ({exc})") from None


def _vector3(meta: dict, key: str, path) -> list:
    """A cubemap metadata point: three finite numbers, else a one-line InputError."""
    value = meta.get(key)
    try:
        array = np.asarray(value, dtype=np.float64)
    except (ValueError, TypeError):
        array = None
    if array is None or array.shape != (3,):
        raise InputError(f"{path}: cubemap metadata {key!r} is not three numbers ({value!r:.60})")
    return array.tolist()


def common_attributes(camera: Camera, kind: str, metadata: dict) -> dict:
    """The header of any ssrtruth EXR: ``kind``, the camera (JSON and the standard
    ``worldToCamera``/``worldToNDC``) and ``metadata`` (non-strings as JSON), run-to-run
    varying keys (:data:`VOLATILE_KEYS`) left out. Pass it as :func:`write_exr`'s attributes."""
    # Imath's M44f multiplies row vectors (translation in the last row): the
    # transposes of our column-vector matrices. The camera looks down -Z (OpenGL).
    attrs = {"kind": kind, "camera": camera.to_json(),
             "worldToCamera": np.ascontiguousarray(camera.view_matrix.T, dtype=np.float32),
             "worldToNDC": np.ascontiguousarray((camera.projection_matrix @ camera.view_matrix).T, dtype=np.float32)}
    for key, value in metadata.items():
        if key in VOLATILE_KEYS:
            continue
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


def _shape_names(meta: dict, path) -> tuple:
    names = meta.get("shape_names", [])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputError(f"{path}: metadata 'shape_names' is not a list of names ({str(names)[:60]!r})")
    return tuple(names)


def _check_exposure(meta: dict, path) -> None:
    if "preview_exposure" not in meta:
        return
    value = meta["preview_exposure"]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise InputError(f"{path}: metadata 'preview_exposure' is not a positive number ({str(value)[:60]!r})")


def save_gbuffer(path, gbuffer: GBuffer, *, metadata: dict | None = None) -> None:
    meta = dict(metadata or {})
    meta["shape_names"] = list(gbuffer.shape_names)
    write_exr(path, gbuffer.to_channels(interleaved=True), common_attributes(gbuffer.camera, GBuffer.KIND, meta))


def load_gbuffer(path) -> tuple[GBuffer, dict]:
    """Read a G-buffer EXR; returns the G-buffer and its metadata dict."""
    channels, attributes = read_exr(path)
    _check_kind(attributes, GBuffer.KIND, path)
    meta = _metadata(attributes)
    camera = _camera(attributes, path)
    fields = GBuffer.decode_channels(channels, source=str(path))
    _check_finite(path, fields)
    shape_names = _shape_names(meta, path)
    _check_exposure(meta, path)
    return _construct(GBuffer, path, camera=camera, shape_names=shape_names, **fields), meta


def save_truth(path, truth: Truth, camera: Camera, *, metadata: dict | None = None, shape_names=None) -> None:
    """Write a truth EXR; ``shape_names`` (the G-buffer's) index its ``hit_shape`` layer."""
    meta = dict(metadata or {})
    if shape_names is not None:
        meta["shape_names"] = list(shape_names)
    write_exr(path, truth.to_channels(interleaved=True), common_attributes(camera, Truth.KIND, meta))


def load_truth(path) -> tuple[Truth, dict]:
    channels, attributes = read_exr(path)
    _check_kind(attributes, Truth.KIND, path)
    fields = Truth.decode_channels(channels, source=str(path))
    _check_finite(path, fields)
    return _construct(Truth, path, **fields), _metadata(attributes)


def save_cubemap(path, cubemap: Cubemap, *, metadata: dict | None = None, camera: Camera | None = None,
                 shape_names=None) -> None:
    """Write a cubemap EXR: faces, probe and proxy box; with ``camera``, the view's camera and
    ``worldToCamera``/``worldToNDC`` too (the render's camera, not the probe's)."""
    meta = dict(metadata or {})
    if shape_names is not None:
        meta["shape_names"] = list(shape_names)
    meta.update(probe=cubemap.probe.tolist(),
                proxy_min=cubemap.proxy_min.tolist(), proxy_max=cubemap.proxy_max.tolist(),
                face_order="px nx py ny pz nz (OpenGL), OpenGL texel layout")
    if camera is not None:
        attrs = common_attributes(camera, Cubemap.KIND, meta)
    else:
        meta["kind"] = Cubemap.KIND
        attrs = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in meta.items() if k not in VOLATILE_KEYS}
    write_exr(path, cubemap.to_channels(interleaved=True), attrs)


def load_cubemap(path) -> tuple[Cubemap, dict]:
    """Read a cubemap EXR; returns the cubemap and its metadata dict.

    The header's ``camera`` (the view's, for people and tools) is left out of
    the metadata: ``jobs.trace`` compares the cubemap's metadata with a
    G-buffer reference that holds only scene and view.
    """
    channels, attributes = read_exr(path)
    _check_kind(attributes, Cubemap.KIND, path)
    meta = _metadata(attributes)
    try:
        meta["probe"], meta["proxy_min"], meta["proxy_max"]
    except KeyError as exc:
        raise InputError(f"{path}: cubemap metadata lacks {exc}") from None
    probe, lo, hi = (_vector3(meta, key, path) for key in ("probe", "proxy_min", "proxy_max"))
    faces = Cubemap.decode_faces(channels, source=str(path))
    _check_finite(path, {"faces": faces, "probe": np.asarray(probe, dtype=float),
                         "proxy_min": np.asarray(lo, dtype=float), "proxy_max": np.asarray(hi, dtype=float)})
    return _construct(Cubemap, path, faces=faces, probe=probe, proxy_min=lo, proxy_max=hi), meta


def save_billboards(path, billboards, *, metadata: dict | None = None, camera: Camera | None = None,
                    shape_names=None) -> None:
    """Write ``billboards.exr``: the K billboards' textures stacked top to bottom, (K N, N) texels,
    as layers ``color.R/G/B`` (linear radiance), ``alpha.A`` (coverage) and ``offset.Z`` (signed
    distance from the quad's plane along its normal, metres); the header's ``quads`` holds each
    quad's shape, centre, u, v, normal, half_size and depth (world space), ``probe`` the point they face."""
    from .billboards import Billboards

    k, n = len(billboards), billboards.resolution
    meta = dict(metadata or {})
    if shape_names is not None:
        meta["shape_names"] = list(shape_names)
    meta.update(quads=billboards.quads_json(), probe=billboards.probe.tolist(), billboard_resolution=n,
                layout="billboard k holds texel rows k*N .. k*N+N-1; row 0 of each at its quad's +v edge, "
                       "column 0 at its -u edge")
    channels = {"color": np.ascontiguousarray(billboards.color.reshape(k * n, n, 3), dtype=np.float32),
                "alpha.A": np.ascontiguousarray(billboards.alpha.reshape(k * n, n), dtype=np.float32),
                "offset.Z": np.ascontiguousarray(billboards.offset.reshape(k * n, n), dtype=np.float32)}
    if camera is not None:
        attrs = common_attributes(camera, Billboards.KIND, meta)
    else:
        meta["kind"] = Billboards.KIND
        attrs = {key: (v if isinstance(v, str) else json.dumps(v)) for key, v in meta.items()
                 if key not in VOLATILE_KEYS}
    write_exr(path, channels, attrs)


def load_billboards(path):
    """Read ``billboards.exr`` (:func:`save_billboards`); returns ``(Billboards, metadata)``.

    Raises
    ------
    InputError
        Not a billboards EXR, a layer or the ``quads`` metadata missing or malformed, values not finite.
    """
    from .billboards import Billboards

    channels, attributes = read_exr(path)
    _check_kind(attributes, Billboards.KIND, path)
    meta = _metadata(attributes)
    quads = meta.get("quads")
    if not isinstance(quads, list) or not quads or not all(isinstance(q, dict) for q in quads):
        raise InputError(f"{path}: billboard metadata 'quads' is not a list of quads")
    try:
        color = np.stack([channels[f"color.{c}"] for c in "RGB"], axis=-1)
        alpha, offset = channels["alpha.A"], channels["offset.Z"]
    except KeyError as exc:
        raise InputError(f"{path}: billboard layer {exc} missing") from None
    k = len(quads)
    rows, n = alpha.shape
    if rows != k * n:
        raise InputError(f"{path}: {rows}x{n} texels do not hold {k} square billboards of {n} texels")
    try:
        fields = {key: [q[key] for q in quads] for key in ("centre", "u", "v", "normal", "half_size", "depth")}
        shapes = [str(q["shape"]) for q in quads]
        arrays = {key: np.asarray(value, dtype=np.float64) for key, value in fields.items()}
    except KeyError as exc:
        raise InputError(f"{path}: billboard metadata lacks {exc}") from None
    except (ValueError, TypeError):
        raise InputError(f"{path}: billboard metadata 'quads' holds values that are not numbers") from None
    probe = _vector3(meta, "probe", path)
    _check_finite(path, {"color": color, "alpha": alpha, "offset": offset, **arrays})
    return _construct(Billboards, path, shapes=shapes, color=color.reshape(k, n, n, 3), alpha=alpha.reshape(k, n, n),
                      offset=offset.reshape(k, n, n), probe=probe, **fields), meta


def trace_timing_path(path) -> Path:
    """The JSON sidecar holding the wall time of the trace in ``path`` (``ssr-M.exr`` -> ``ssr-M-timing.json``)."""
    path = Path(path)
    return path.with_name(path.stem + "-timing.json")


def save_trace(path, trace, camera: Camera, *, extra_layers: dict | None = None, metadata: dict | None = None,
               shape_names=None) -> None:
    """Write an SSR trace, plus ``extra_layers`` (name -> (H, W, 3) RGB image), e.g. composites.

    ``trace.seconds`` is not written (it differs on every run); callers that keep it write
    :func:`trace_timing_path` beside the EXR."""
    meta = dict(metadata or {})
    if shape_names is not None:
        meta["shape_names"] = list(shape_names)
    meta.update(method=trace.method, params=trace.params.to_dict())
    channels = trace.to_channels(interleaved=True)
    for name, image in (extra_layers or {}).items():
        channels[name] = np.ascontiguousarray(image, dtype=np.float32)  # written as name.R/G/B, no copy
    write_exr(path, channels, common_attributes(camera, trace.KIND, meta))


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
    if not isinstance(method, str) or method not in METHODS:
        raise InputError(f"{path}: unknown SSR method {method!r} in its metadata")
    fields = Trace.decode_channels(channels, source=str(path))
    _check_finite(path, {k: v for k, v in fields.items() if k != "hit_pixel"})  # hit_pixel is NaN without a hit
    try:
        seconds = float(meta.get("seconds", 0.0))  # files written before timings left the header
    except (TypeError, ValueError):
        raise InputError(f"{path}: metadata 'seconds' is not a number") from None
    timing = trace_timing_path(path)
    if timing.is_file():
        try:
            seconds = float(json.loads(timing.read_text())["seconds"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{timing}: not a readable trace timing ({type(exc).__name__}: {exc})") from None
    return _construct(Trace, path, method=method, params=params, seconds=seconds, **fields), meta, channels
