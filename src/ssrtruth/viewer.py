"""Per-pixel data of the report page's viewer, packed small (:func:`pack_viewer`).

The page's script (``templates/viewer.js``) reads it back: every array is a
little-endian typed array, compressed with zlib (``DecompressionStream("deflate")``
in the browser) and base64-encoded; an array shared by several methods (the
cubemap variants' errors) is stored once; arrays are named by their index.

Only reflective pixels carry values (``reflective``, row-major, marks them): the
others have no class but ``not reflective``, no hit and no error.
"""

from __future__ import annotations

import base64
import zlib

import numpy as np

from .vocabulary import VARIANTS

__all__ = ["pack_viewer", "unpack_array", "quantize_error", "ERROR_SIGNIFICANT_BITS", "NO_PIXEL"]

#: Significant bits (implicit one included) an error keeps in the page: rounded, a relative change of at
#: most 2**-12 (0.024 %), under half a unit of the 3 significant digits the page shows (0.05 % at
#: least); the float32's low mantissa byte is then 0 and not carried, and the next deflates well
#: (1280 x 720 atrium, 2 methods: 7.6 MB of base64 against 10.4 MB with 16 bits).
ERROR_SIGNIFICANT_BITS = 12
#: Pixel coordinate of "no pixel": SSR found no hit, or the truth's hit is not on screen.
NO_PIXEL = -1
#: zlib level of the packed arrays: level 1 is half level 6's time for 15 % more bytes (measured on a
#: 1280 x 720 atrium report: 0.48 s and 8.4 MB against 0.95 s and 7.3 MB).
_LEVEL = 1


class _Blobs:
    """Arrays packed on a thread pool (numpy and zlib let go of the GIL)."""

    def __init__(self, pool):
        self.items, self._pool = [], pool

    def add(self, make, *, planes=None) -> int:
        """Index of the array ``make()`` returns (flattened, stored little-endian). ``planes``: store the
        byte planes of these byte indices one after another instead of the values (the exponent bytes
        together, the mantissa bytes together, which deflates better), the others being zero."""
        self.items.append(self._pool.submit(_packed, make, planes))
        return len(self.items) - 1

    def finish(self) -> list:
        return [item.result() for item in self.items]


def _packed(make, planes) -> dict:
    data = np.ascontiguousarray(make()).ravel()
    data = data.astype(data.dtype.newbyteorder("<"), copy=False)
    if planes is not None:
        raw = np.ascontiguousarray(data.view(np.uint8).reshape(-1, data.dtype.itemsize)[:, list(planes)].T).tobytes()
    else:
        raw = data.tobytes()
    return {"dtype": data.dtype.name, "planes": None if planes is None else list(planes), "length": int(data.size),
            "data": _encode(raw)}


def _encode(raw: bytes) -> str:
    return base64.b64encode(zlib.compress(raw, _LEVEL)).decode("ascii")


def quantize_error(error: np.ndarray) -> np.ndarray:
    """Round float32 values to :data:`ERROR_SIGNIFICANT_BITS` significant bits (half up on the
    mantissa, so the low byte is 0; NaN and infinities kept, values that would round past the
    largest float32 kept as they are)."""
    values = np.ascontiguousarray(error, dtype=np.float32)
    bits = values.view(np.uint32)
    drop = np.uint32(24 - ERROR_SIGNIFICANT_BITS)
    with np.errstate(over="ignore"):
        rounded = ((bits + (np.uint32(1) << (drop - np.uint32(1)))) >> drop) << drop
    keep = np.isfinite(rounded.view(np.float32)) & np.isfinite(values)
    return np.where(keep, rounded, bits & ~np.uint32((1 << int(drop)) - 1)).view(np.float32)


def _pixels(points: np.ndarray, valid: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 2) int16 pixel (column, row) of screen points, :data:`NO_PIXEL` where not valid or off screen."""
    with np.errstate(invalid="ignore"):
        column, row = np.floor(points[:, 0]), np.floor(points[:, 1])
        inside = valid & np.isfinite(column) & np.isfinite(row) & (column >= 0) & (column < width) \
            & (row >= 0) & (row < height)
    out = np.full((points.shape[0], 2), NO_PIXEL, dtype=np.int16)
    out[inside, 0] = column[inside]
    out[inside, 1] = row[inside]
    return out


def pack_viewer(scored) -> dict:
    """The viewer's per-pixel data of a :class:`~ssrtruth.report.ScoredView`, JSON-ready.

    Parameters
    ----------
    scored : ScoredView
        Its G-buffer (``reflective``, ``camera``), truth (``hit``,
        ``hit_position``), each method's class map and error layers, and
        ``traces`` (method -> Trace: ``hit``, ``hit_pixel``, ``steps``) where
        it has them.

    Returns
    -------
    dict
        ``width``, ``height``, ``reflective`` (blob of an (H*W,) uint8 mask),
        ``truth_hit`` (blob of an (N, 2) int16 pixel of the truth hit's
        projection per reflective pixel, N of them, :data:`NO_PIXEL` off
        screen or escaped), ``methods``: method -> ``{"code": blob of (H*W,)
        uint8 class codes, "ssr_hit": (N, 2) int16 or None, "steps": (N,)
        uint16 (saturated) or None, "errors": {variant: (N,)
        float32 mean absolute reflection error, linear radiance, rounded by
        :func:`quantize_error`}}``, and ``blobs``: the packed arrays the
        indices above name (``dtype``, ``planes``: the byte planes stored,
        None for plain values, ``length``: values, ``data``: base64 of zlib).
    """
    from concurrent.futures import ThreadPoolExecutor

    height, width = scored.gbuffer.reflective.shape
    reflective = np.asarray(scored.gbuffer.reflective, dtype=bool)
    with ThreadPoolExecutor(max_workers=2) as pool:  # zlib lets go of the GIL
        blobs = _Blobs(pool)
        packed = _pack(scored, blobs, reflective, width, height)
        packed["blobs"] = blobs.finish()
    return packed


def _pack(scored, blobs, reflective, width, height) -> dict:
    gbuffer, truth = scored.gbuffer, scored.truth
    camera = gbuffer.camera
    flat = reflective.ravel()

    def truth_hit():
        with np.errstate(invalid="ignore", divide="ignore"):
            projected = camera.view_to_pixel(np.asarray(truth.hit_position)[reflective].astype(np.float64))
        return _pixels(projected[:, :2], np.asarray(truth.hit, bool)[reflective] & (projected[:, 2] <= 1.0),
                       width, height)

    methods, seen = {}, {}
    traces = getattr(scored, "traces", None) or {}
    for method, (_, classes, layers) in scored.results.items():
        entry = {"code": blobs.add(lambda classes=classes: np.asarray(classes.code, np.uint8)),
                 "ssr_hit": None, "steps": None}
        trace = traces.get(method)
        if trace is not None:
            entry["ssr_hit"] = blobs.add(lambda trace=trace: _pixels(
                np.asarray(trace.hit_pixel)[reflective].astype(np.float64), np.asarray(trace.hit, bool)[reflective],
                width, height), planes=(0, 1))
        if trace is not None and getattr(trace, "has_steps", True):  # an import may bring no steps
            entry["steps"] = blobs.add(lambda trace=trace: np.clip(
                np.asarray(trace.steps)[reflective], 0, np.iinfo(np.uint16).max).astype(np.uint16), planes=(0, 1))
        entry["errors"] = {}
        for name in VARIANTS:
            error = np.asarray(layers["error"][name])
            # Identical maps are packed once: the fallbacks alone (cm, pccm, bbr) under every method, and a BBR
            # variant that equals CM's (no billboards, or none met).
            same = next((index for entries in seen.values() for earlier, index in entries
                         if np.array_equal(earlier, error)), None)
            if same is None:
                same = blobs.add(lambda error=error: quantize_error(error.ravel()[flat]), planes=(1, 2, 3))
                seen.setdefault(name, []).append((error, same))
            entry["errors"][name] = same
        methods[method] = entry
    return {"width": int(width), "height": int(height), "no_pixel": NO_PIXEL,
            "reflective": blobs.add(lambda: flat.astype(np.uint8)), "truth_hit": blobs.add(truth_hit, planes=(0, 1)),
            "methods": methods}


def unpack_array(blob: dict) -> np.ndarray:
    """A packed array of :func:`pack_viewer` back (what the page's script does), flat."""
    dtype = np.dtype(blob["dtype"]).newbyteorder("<")
    raw = zlib.decompress(base64.b64decode(blob["data"]))
    if blob["planes"] is None:
        return np.frombuffer(raw, dtype)
    matrix = np.zeros((blob["length"], dtype.itemsize), np.uint8)
    matrix[:, blob["planes"]] = np.frombuffer(raw, np.uint8).reshape(len(blob["planes"]), -1).T
    return matrix.reshape(-1).view(dtype)
