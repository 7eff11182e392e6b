"""Sweeps: scenes x views x sizes x methods x SSR parameters as one job (``ssrtruth sweep``),
with each view's truth rendered once and cached, every case's row written atomically, a
``--resume`` that skips finished cases, local process pools or Ray, one Parquet/CSV table and
an HTML page of error-versus-cost plots (``ssrtruth sweep-report``).

The work splits in two stages:

1. :func:`prepare_view`, once per (scene, view, size, samples, cubemap size, mirrors, camera):
   renders the G-buffer, truth and cubemap into the truth cache
   (``<cache>/<key>/``, the files ``ssrtruth render`` writes; ``key`` a digest of the scene
   file(s), the view, the options and the versions), and the rasterizer's G-buffers the cases
   ask for. A cached truth is never rendered again.
2. :func:`run_case`, once per case: reads the cached view (kept in memory by each worker for
   the cases after it), traces one method with one :class:`~ssrtruth.ssr_params.SSRParams`,
   scores it with :func:`ssrtruth.errors.compare` and returns a flat row.

Both are plain functions of JSON-like payloads returning dicts, so the same functions run in
this process (``workers=1``), in a ``spawn`` process pool (Dr.Jit's LLVM thread pool is not
fork-safe; each worker imports Mitsuba and sets its variant itself) and as Ray tasks.

Layer 4 (edge): it calls :mod:`ssrtruth.jobs` (the render), :mod:`ssrtruth.exr`,
:mod:`ssrtruth.ssr` and :mod:`ssrtruth.errors`; pyarrow, tqdm, Ray, matplotlib and Jinja2 are
imported inside the functions that need them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import logging
import math
import os
import re
import socket
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

from .exceptions import InputError

__all__ = ["SweepSpec", "ViewSpec", "CaseSpec", "SweepResult", "load_spec", "parse_spec", "run_sweep",
           "prepare_view", "run_case", "read_table", "write_sweep_report", "bench_sweep", "METRICS",
           "SPEC_KEYS", "RESULT_FILES"]

log = logging.getLogger("ssrtruth")

#: What a sweep directory holds, file -> what it is.
RESULT_FILES = {
    "sweep.json": "the spec (text and hash), the engine, the versions and the summary: cases done, failed, "
                  "skipped by --resume, truths rendered and reused, stage times, the failures",
    "results.parquet": "one row per case: every parameter, metric, timing and version (pyarrow)",
    "results.csv": "the same table as CSV",
    "cases/<id>.json": "one case's row, written atomically when it finishes (what --resume reads)",
    "cache/<key>/": "a view's gbuffer.exr, truth.exr, cubemap.exr (as `ssrtruth render` writes them), "
                    "truth.json (its key's inputs and render time) and raster-<bits>.exr G-buffers",
    "sweep-report.html": "`ssrtruth sweep-report`: Pareto plots, best settings, sensitivity per parameter",
}

#: The keys a spec may have, table -> keys (``grid`` also takes a sub-table per method).
SPEC_KEYS = {
    "": ("sweep", "scenes", "grid"),
    "sweep": ("methods", "sizes", "samples", "shading", "path_depth", "cubemap_size", "gbuffer", "depth_bits",
              "metrics", "perceptual", "cache"),
    "scenes": ("scene", "views", "cameras", "path", "mirror", "mirror_floor"),
    "cameras": ("look_from", "look_at", "fov"),
    "path": ("frames", "orbit", "dolly", "pan", "keys", "about"),
    "range": ("start", "stop", "step", "num"),
}

#: G-buffer sources a case can trace (as ``ssrtruth run --gbuffer``).
GBUFFER_SOURCES = ("mitsuba", "raster")
#: Depth-buffer precisions of the raster G-buffer.
DEPTH_BITS = (16, 24, 32)
#: A Ray address must answer a TCP connection within this many seconds.
RAY_CONNECT_SECONDS = 5.0
#: Views each worker keeps in memory (G-buffer, truth, cubemap and compare's per-view work).
VIEWS_KEPT = 2
#: Thread-count variables of the numeric libraries, set for pool workers (each gets its share of the cores).
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Most cases one task runs (:func:`run_cases`).
CASES_PER_TASK = 8


def _variant_metrics(name: str, description: str, read) -> dict:
    return {f"{name}.{variant}": (description + f" ({variant})", read(variant))
            for variant in ("ssr", "ssr+cm", "ssr+pccm", "cm", "pccm")}


def _metric_table() -> dict:
    """Metric column -> (description, function of MethodMetrics). Families of columns share a prefix."""
    table = {
        "correct_share_of_visible": ("share of the visible-truth pixels SSR got right",
                                     lambda m: m.correct_share_of_visible),
        "wrong_share": ("share of the reflective pixels with a wrong SSR hit", lambda m: m.wrong_share),
        "none_share": ("share of the reflective pixels where SSR found no hit",
                       lambda m: m.shares.outcome.get("none")),
        "steps_mean": ("march + refinement steps per ray, mean", lambda m: m.steps.mean),
        "steps_p50": ("steps per ray, median", lambda m: m.steps.p50),
        "steps_p99": ("steps per ray, 99th percentile", lambda m: m.steps.p99),
        "steps_max": ("steps per ray, most", lambda m: m.steps.max),
        "kernel_seconds": ("the trace kernel's wall time", lambda m: m.seconds),
        "reflective_pixels": ("reflective pixels of the view", lambda m: m.counts.reflective),
    }
    for outcome in ("correct", "wrong", "none: budget", "none: offscreen", "none: end", "none: thickness"):
        table[f"outcome_share.{outcome}"] = (f"share of the reflective pixels with outcome {outcome!r}",
                                             (lambda o: lambda m: m.shares.outcome.get(o))(outcome))
    table.update(_variant_metrics("composite_mae", "mean |displayed composite - displayed truth composite|",
                                  lambda v: lambda m: m.reflection_error[v].all.display_composite_mae))
    table.update(_variant_metrics("fresnel_mae", "mean F |reflection - truth| (linear radiance)",
                                  lambda v: lambda m: m.reflection_error[v].all.fresnel_mae))
    table.update(_variant_metrics("reflection_mae", "mean |reflection - truth| (linear radiance)",
                                  lambda v: lambda m: m.reflection_error[v].all.mae))
    table.update(_variant_metrics("composite_psnr", "PSNR of the displayed composite, dB",
                                  lambda v: lambda m: m.composite[v].psnr))
    table.update(_variant_metrics("composite_ssim", "SSIM of the displayed composite (perceptual = true)",
                                  lambda v: lambda m: m.composite[v].ssim))
    table.update(_variant_metrics("composite_flip", "FLIP of the displayed composite (perceptual = true)",
                                  lambda v: lambda m: m.composite[v].flip))
    for variant in ("ssr+cm", "ssr+pccm", "cm", "pccm"):
        table[f"recovered.{variant}"] = (f"share of SSR-alone's reflection error {variant} removes",
                                         (lambda v: lambda m: m.recovered[v].get("all"))(variant))
    return table


#: Metric columns a spec's ``metrics`` may name (a family name, e.g. ``composite_mae``, keeps all its columns).
METRICS = _metric_table()
_METRIC_FAMILIES = sorted({name.split(".")[0] for name in METRICS})


# ----------------------------------------------------------------------------------------------- the spec

@dataclass(frozen=True)
class ViewSpec:
    """One truth of the sweep: what :func:`prepare_view` renders (or finds in the cache)."""

    key: str
    scene: str
    view: str | None
    size: tuple[int, int]
    samples: int | None
    cubemap_size: int
    mirror: tuple[str, ...] = ()
    mirror_floor: bool = False
    camera: dict | None = None
    label: str = ""
    layers: int = 1  #: 2: the G-buffer's depth layers too (a grid over thickness_mode or layers reads them)
    path: dict | None = None  #: the camera path this view is a frame of (:func:`_paths`), or None
    frame: int | None = None  #: the frame of ``path``, 0-based
    shading: dict | None = None  #: ``{"mode": "path", "path_depth": D}`` (``--shading path``); None: direct

    def payload(self, cache: Path, depth_bits=()) -> dict:
        return {"key": self.key, "cache": str(cache), "scene": self.scene, "view": self.view,
                "size": list(self.size), "samples": self.samples, "cubemap_size": self.cubemap_size,
                "mirror": list(self.mirror), "mirror_floor": self.mirror_floor, "camera": self.camera,
                "depth_bits": sorted(set(depth_bits)), "layers": self.layers, "path": self.path,
                "frame": self.frame, "shading": self.shading}


@dataclass(frozen=True)
class CaseSpec:
    """One case: a view, a G-buffer source, a method and the grid's parameter values."""

    case_id: str
    view: ViewSpec
    gbuffer: str
    depth_bits: int | None
    method: str
    params: dict


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated spec (:func:`parse_spec`)."""

    text: str
    path: Path | None
    digest: str
    views: tuple[ViewSpec, ...]
    cases: tuple[CaseSpec, ...]
    metrics: tuple[str, ...]
    perceptual: bool
    cache: Path | None
    grid_parameters: dict = field(default_factory=dict)  #: method -> names of the parameters that vary


def _line_of(text: str, key: str, table: str | None = None, occurrence: int = 0) -> int | None:
    """The 1-based line where ``key`` is set in the TOML ``text`` (after the ``occurrence``-th header of
    ``table`` when given: ``[[scenes]]`` tables repeat); tomllib does not keep lines, so the text is scanned."""
    lines = text.splitlines()
    start = 0
    if table:
        header = re.compile(r"^\s*\[\[?\s*" + re.escape(table) + r"\s*\]\]?\s*(#.*)?$")
        headers = [number for number, line in enumerate(lines) if header.match(line)]
        if headers:
            start = headers[min(occurrence, len(headers) - 1)]
    pattern = re.compile(r"(^|[{,\s])(\"|')?" + re.escape(key) + r"(\"|')?\s*=")
    table_header = re.compile(r"^\s*\[\[?\s*(\"|')?" + re.escape(key) + r"(\"|')?\s*\]\]?")
    for number in list(range(start, len(lines))) + list(range(0, start)):
        if pattern.search(lines[number]) or table_header.match(lines[number]):
            return number + 1
    return None


class _Spec:
    """Parsing state: the text (for line numbers) and the spec's folder (for relative paths)."""

    def __init__(self, text: str, base: Path):
        self.text, self.base = text, base

    def error(self, key: str, problem: str, table: str | None = None) -> InputError:
        occurrence = 0
        indexed = re.match(r"^(\w+)\[(\d+)\]", key)  # scenes[2].views: the third [[scenes]] table
        if indexed:
            table, occurrence = indexed.group(1), int(indexed.group(2))
        line = _line_of(self.text, key.split(".")[-1].split("[")[0], table, occurrence)
        where = f"line {line}: " if line else ""
        return InputError(f"sweep spec: {where}{key}: {problem}")

    def unknown(self, data: dict, table: str, where: str | None = None, allowed=None) -> None:
        allowed = SPEC_KEYS[table] if allowed is None else allowed
        for key in data:
            if key not in allowed:
                name = f"{where}.{key}" if where else key
                raise self.error(name, f"unknown key (expected one of {', '.join(allowed)})", where)

    def nonempty_list(self, value, key: str, table: str | None = None) -> list:
        if not isinstance(value, list):
            value = [value]
        if not value:
            raise self.error(key, "empty list: give at least one value", table)
        return value


def _expand_values(spec: _Spec, name: str, value, table: str) -> list:
    """A grid entry: a list, a range table ``{start, stop, step}`` / ``{start, stop, num}`` (stop inclusive),
    or a single value; empty results are refused."""
    if isinstance(value, dict):
        spec.unknown(value, "range", table)
        if "start" not in value or "stop" not in value or ("step" in value) == ("num" in value):
            raise spec.error(name, "a range needs start, stop and one of step or num", table)
        start, stop = value["start"], value["stop"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (start, stop)):
            raise spec.error(name, "range start and stop must be numbers", table)
        if "num" in value:
            num = value["num"]
            if isinstance(num, bool) or not isinstance(num, int) or num < 1:
                raise spec.error(name, f"range num {num!r}: must be an integer >= 1", table)
            values = [start + (stop - start) * k / max(num - 1, 1) for k in range(num)] if num > 1 else [start]
        else:
            step = value["step"]
            if isinstance(step, bool) or not isinstance(step, (int, float)) or step == 0:
                raise spec.error(name, f"range step {step!r}: must be a non-zero number", table)
            count = math.floor((stop - start) / step + 1e-9) + 1
            if count < 1:
                raise spec.error(name, f"empty range: no value from {start} to {stop} in steps of {step}", table)
            values = [start + k * step for k in range(count)]
        if all(isinstance(v, int) for v in (start, stop, value.get("step", 0))) and \
                all(float(v).is_integer() for v in values):
            return [int(round(v)) for v in values]  # {start = 16, stop = 64, num = 4}: 16, 32, 48, 64
        return [round(float(v), 12) for v in values]
    values = spec.nonempty_list(value, name, table)
    for v in values:
        if isinstance(v, (dict, list)):
            raise spec.error(name, f"{v!r}: grid values must be numbers, booleans or strings", table)
    return values


def _parameter_grid(spec: _Spec, grid: dict, methods: list[str]) -> dict[str, list[dict]]:
    """Method -> its list of parameter dicts (the product of the shared grid and the method's own)."""
    from .ssr_params import SSRParams

    fields = [f.name for f in dataclasses.fields(SSRParams)]
    shared = {}
    own = {method: {} for method in methods}
    for key, value in grid.items():
        if key in own:
            if not isinstance(value, dict):
                raise spec.error(f"grid.{key}", "a method's grid must be a table ([grid." + key + "])", "grid")
            for name, entry in value.items():
                if name not in fields:
                    raise spec.error(f"grid.{key}.{name}", f"unknown SSR parameter (expected one of "
                                     f"{', '.join(fields)})", f"grid.{key}")
                own[key][name] = _expand_values(spec, f"grid.{key}.{name}", entry, f"grid.{key}")
        elif key in fields:
            shared[key] = _expand_values(spec, f"grid.{key}", value, "grid")
        else:
            from .vocabulary import METHOD_NAMES

            hint = (f"a method not in sweep.methods ({', '.join(methods)})" if key in METHOD_NAMES
                    else f"not an SSR parameter ({', '.join(fields)}) nor a method of sweep.methods")
            raise spec.error(f"grid.{key}", f"unknown key: {hint}", "grid")
    out = {}
    for method in methods:
        axes = {**shared, **own[method]}
        names = sorted(axes)
        combos = [dict(zip(names, values)) for values in itertools.product(*(axes[n] for n in names))] or [{}]
        for combo in combos:
            if combo.get("glossy") == "blur":  # that mode is the resolve's blur, which a sweep does not take
                raise spec.error("grid.glossy", "'blur' is the distance blur of `trace --blur`, which sweeps do "
                                 "not take: use none, mip or stochastic", "grid")
            try:
                SSRParams(**combo)
            except (InputError, TypeError, ValueError) as exc:
                name = getattr(exc, "parameter", None) or next(iter(combo), "grid")
                table = f"grid.{method}" if name in own[method] else "grid"
                raise spec.error(f"{table}.{name}", getattr(exc, "problem", None) or str(exc), table) from None
        out[method] = combos
    return out


def _scene_file(scene: str, base: Path) -> tuple[str, Path | None]:
    """The scene as load_scene takes it (a bundled name, or an absolute path) and its file, if any."""
    from importlib import resources

    from .gt import bundled_scenes

    bundled = bundled_scenes()
    if scene in bundled:
        return scene, Path(str(resources.files("ssrtruth.scenes").joinpath(bundled[scene].file)))
    path = Path(scene).expanduser()
    if not path.is_absolute():
        path = base / path
    return str(path), path


def _scene_digest(path: Path | None) -> str:
    """Digest of a scene file and of the files an XML scene references (``filename="..."``); a file that
    cannot be read contributes its path (its view then fails to load, and says why)."""
    digest = hashlib.sha256()
    if path is None:
        return "none"
    try:
        data = path.read_bytes()
    except OSError as exc:
        digest.update(f"unreadable {path}: {exc.strerror}".encode())
        return digest.hexdigest()
    digest.update(data)
    if path.suffix.lower() == ".xml":
        for name in sorted(set(re.findall(rb'filename\s*=\s*"([^"]+)"', data))):
            referenced = path.parent / name.decode(errors="replace")
            try:
                digest.update(name + hashlib.sha256(referenced.read_bytes()).digest())
            except OSError:
                digest.update(name + b" missing")
    return digest.hexdigest()


def _stack_versions() -> dict:
    """Versions that change a truth or a trace (without importing Mitsuba)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for package in ("ssrtruth", "mitsuba", "drjit", "numpy"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "unknown"
    out["device"] = os.environ.get("SSRTRUTH_DEVICE", "")
    return out


def _digest(value) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()


def _check_size_text(spec: _Spec, text) -> tuple[int, int]:
    from .camera import check_size

    parts = str(text).lower().split("x") if isinstance(text, str) else []
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise spec.error("sweep.sizes", f"{text!r}: expected \"WIDTHxHEIGHT\", e.g. \"640x360\"", "sweep")
    try:
        return check_size(int(parts[0]), int(parts[1]), name="size")
    except InputError as exc:
        raise spec.error("sweep.sizes", str(exc), "sweep") from None


def _check_int(spec: _Spec, value, key: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise spec.error(key, f"{value!r}: must be an integer between {low} and {high}", "sweep")
    return value


def _metric_names(spec: _Spec, metrics) -> tuple[str, ...]:
    if metrics is None:
        return tuple(METRICS)
    chosen = []
    for name in spec.nonempty_list(metrics, "sweep.metrics", "sweep"):
        if name in METRICS:
            chosen.append(name)
        elif name in _METRIC_FAMILIES:
            chosen.extend(column for column in METRICS if column.split(".")[0] == name)
        else:
            raise spec.error("sweep.metrics", f"{name!r}: unknown metric (expected columns or families of "
                             f"{', '.join(_METRIC_FAMILIES)})", "sweep")
    return tuple(dict.fromkeys(chosen))


def _cameras(spec: _Spec, entry: dict, index: int) -> list[dict | None]:
    cameras = entry.get("cameras")
    if cameras is None:
        return [None]
    out = []
    for camera in spec.nonempty_list(cameras, f"scenes[{index}].cameras", "scenes"):
        if not isinstance(camera, dict):
            raise spec.error(f"scenes[{index}].cameras", "each camera is a table {look_from, look_at, fov}",
                             "scenes")
        spec.unknown(camera, "cameras", f"scenes[{index}].cameras")
        checked = {}
        for key in ("look_from", "look_at"):
            if key in camera:
                value = camera[key]
                if (not isinstance(value, list) or len(value) != 3
                        or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)):
                    raise spec.error(f"scenes[{index}].cameras.{key}", f"{value!r}: expected [X, Y, Z]", "scenes")
                checked[key] = [float(v) for v in value]
        if "fov" in camera:
            fov = camera["fov"]
            if isinstance(fov, bool) or not isinstance(fov, (int, float)) or not 0 < fov < 180:
                raise spec.error(f"scenes[{index}].cameras.fov", f"{fov!r}: must be between 0 and 180 degrees",
                                 "scenes")
            checked["fov"] = float(fov)
        out.append(checked)
    return out


def _paths(spec: _Spec, entry: dict, index: int) -> list[dict | None]:
    """The camera paths of a ``[[scenes]]`` table (``path = {frames = N, orbit = DEG}`` or a list of them):
    each a dict with ``kind``, ``amount`` (degrees or metres; None for keys), ``frames``, ``about`` and, for
    keys, the file's absolute path and SHA-256 (so an edited file is a new truth). Checked here, without the
    scene: what needs it (the orbit centre's hit, a dolly through the target) fails that view at render time."""
    from .temporal.camera_path import check_frames, load_keyframes
    from .temporal.gltf_camera import GLTF_SUFFIXES, gltf_camera_path

    paths = entry.get("path")
    if paths is None:
        return [None]
    where = f"scenes[{index}].path"
    out = []
    for path in spec.nonempty_list(paths, where, "scenes"):
        if not isinstance(path, dict):
            raise spec.error(where, "each path is a table {frames, orbit | dolly | pan | keys, about}", "scenes")
        spec.unknown(path, "path", where)
        kinds = [kind for kind in ("orbit", "dolly", "pan", "keys") if kind in path]
        if len(kinds) != 1:
            raise spec.error(where, "give exactly one of orbit, dolly, pan or keys"
                             + (f" (got {', '.join(kinds)})" if kinds else ""), "scenes")
        kind = kinds[0]
        if "frames" not in path:
            raise spec.error(f"{where}.frames", "missing: the number of frames of the path", "scenes")
        try:
            frames = check_frames(path["frames"])
        except InputError as exc:
            raise spec.error(f"{where}.frames", exc.problem or str(exc), "scenes") from None
        checked = {"kind": kind, "amount": None, "frames": frames, "about": None}
        if kind == "keys":
            keys = path["keys"]
            if not isinstance(keys, str) or not keys:
                raise spec.error(f"{where}.keys", f"{keys!r}: must be a keyframe file (.json, .gltf or .glb)",
                                 "scenes")
            keys_path = (spec.base / Path(keys).expanduser()).resolve()
            try:  # read now: a bad file fails the spec, not a worker
                if keys_path.suffix.lower() in GLTF_SUFFIXES:
                    gltf_camera_path(keys_path, frames=frames)
                else:
                    load_keyframes(keys_path)
            except InputError as exc:
                raise spec.error(f"{where}.keys", exc.problem or str(exc), "scenes") from None
            checked.update(keys=str(keys_path), keys_digest=hashlib.sha256(keys_path.read_bytes()).hexdigest())
        else:
            amount = path[kind]
            if isinstance(amount, bool) or not isinstance(amount, (int, float)) or not math.isfinite(amount):
                raise spec.error(f"{where}.{kind}", f"{amount!r}: must be a finite number", "scenes")
            checked["amount"] = float(amount)
        if "about" in path:
            about = path["about"]
            if kind != "orbit":
                raise spec.error(f"{where}.about", "applies to orbit paths only", "scenes")
            if (not isinstance(about, list) or len(about) != 3
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                               for v in about)):
                raise spec.error(f"{where}.about", f"{about!r}: expected [X, Y, Z]", "scenes")
            checked["about"] = [float(v) for v in about]
        out.append(checked)
    return out


def _shading(spec: _Spec, sweep: dict) -> dict | None:
    """``[sweep] shading`` / ``path_depth``: None for direct shading (the default), else ``{"mode": "path",
    "path_depth": D}`` (``ssrtruth render --shading path --path-depth D``)."""
    from .gt.render import DEFAULT_PATH_DEPTH, check_path_depth, check_shading

    try:
        mode = check_shading(sweep.get("shading", "direct"))
    except InputError as exc:
        raise spec.error("sweep.shading", exc.problem or str(exc), "sweep") from None
    if "path_depth" in sweep and mode != "path":
        raise spec.error("sweep.path_depth", "applies with shading = \"path\" only", "sweep")
    if mode == "direct":
        return None
    try:
        depth = check_path_depth(sweep.get("path_depth", DEFAULT_PATH_DEPTH))
    except InputError as exc:
        raise spec.error("sweep.path_depth", exc.problem or str(exc), "sweep") from None
    return {"mode": "path", "path_depth": depth}


def _path_label(path: dict, frame: int) -> str:
    """``orbit30/frame03`` (frames counted from 1, as ``ssrtruth path``'s ``frame-0003`` folders)."""
    motion = "keys" if path["kind"] == "keys" else f"{path['kind']}{path['amount']:g}"
    return f"{motion}/frame{frame + 1:0{max(2, len(str(path['frames'])))}d}"


def parse_spec(text: str, *, path: str | os.PathLike | None = None) -> SweepSpec:
    """Parse and validate a sweep spec (TOML text; see ``examples/sweep.toml``).

    Parameters
    ----------
    text : str
        The spec.
    path : path, optional
        Where it was read from: relative scene files and ``cache`` are relative to its folder
        (default: the working directory).

    Returns
    -------
    SweepSpec

    Raises
    ------
    InputError
        Bad TOML, an unknown key (named with its line), an empty list or range, a value out of
        range (named as the spec names it).
    """
    try:
        import tomllib
    except ImportError:  # Python 3.10: the same parser, as a package
        import tomli as tomllib

    from .vocabulary import check_methods

    base = Path(path).resolve().parent if path is not None else Path.cwd()
    spec = _Spec(text, base)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"sweep spec: {exc}") from None
    spec.unknown(data, "")
    sweep = data.get("sweep", {})
    if not isinstance(sweep, dict):
        raise spec.error("sweep", "must be a table [sweep]")
    spec.unknown(sweep, "sweep", "sweep")
    try:
        methods = check_methods(spec.nonempty_list(sweep.get("methods", ["screen"]), "sweep.methods", "sweep"))
    except InputError as exc:
        raise spec.error("sweep.methods", getattr(exc, "problem", None) or str(exc), "sweep") from None
    sizes = [_check_size_text(spec, s) for s in spec.nonempty_list(sweep.get("sizes", ["640x360"]),
                                                                   "sweep.sizes", "sweep")]
    samples = sweep.get("samples")
    if samples is not None:
        _check_int(spec, samples, "sweep.samples", 1, 4096)
    cubemap_size = _check_int(spec, sweep.get("cubemap_size", 128), "sweep.cubemap_size", 1, 4096)
    shading = _shading(spec, sweep)
    sources = spec.nonempty_list(sweep.get("gbuffer", ["mitsuba"]), "sweep.gbuffer", "sweep")
    for source in sources:
        if source not in GBUFFER_SOURCES:
            raise spec.error("sweep.gbuffer", f"{source!r}: must be {' or '.join(GBUFFER_SOURCES)}", "sweep")
    bits = spec.nonempty_list(sweep.get("depth_bits", [24]), "sweep.depth_bits", "sweep")
    for value in bits:
        if value not in DEPTH_BITS or isinstance(value, bool):
            raise spec.error("sweep.depth_bits", f"{value!r}: must be one of 16, 24, 32", "sweep")
    perceptual = sweep.get("perceptual", False)
    if not isinstance(perceptual, bool):
        raise spec.error("sweep.perceptual", f"{perceptual!r}: must be true or false", "sweep")
    cache = sweep.get("cache")
    if cache is not None and (not isinstance(cache, str) or not cache):
        raise spec.error("sweep.cache", f"{cache!r}: must be a folder path", "sweep")
    cache_path = None if cache is None else (base / Path(cache).expanduser())
    metrics = _metric_names(spec, sweep.get("metrics"))

    scenes = data.get("scenes")
    if scenes is None:
        raise spec.error("scenes", "missing: add at least one [[scenes]] table with scene = \"NAME_OR_FILE\"")
    if not isinstance(scenes, list) or not all(isinstance(s, dict) for s in scenes):
        raise spec.error("scenes", "must be an array of tables [[scenes]]")
    if not scenes:
        raise spec.error("scenes", "empty list: give at least one scene")
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise spec.error("grid", "must be a table [grid]")
    per_method = _parameter_grid(spec, grid, methods)
    # A setting that reads the G-buffer's depth layers (back-face depth, second layer) needs them rendered.
    layers = 2 if any(p.get("thickness_mode") == "backface" or p.get("layers") == 2
                      for settings in per_method.values() for p in settings) else 1

    versions = _stack_versions()
    views: dict[str, ViewSpec] = {}
    for index, entry in enumerate(scenes):
        spec.unknown(entry, "scenes", f"scenes[{index}]")
        if not isinstance(entry.get("scene"), str) or not entry["scene"]:
            raise spec.error(f"scenes[{index}].scene", "missing or not a string: a bundled name or a file",
                             "scenes")
        scene, scene_path = _scene_file(entry["scene"], base)
        view_names = entry.get("views")
        view_names = [None] if view_names is None else spec.nonempty_list(view_names, f"scenes[{index}].views",
                                                                          "scenes")
        for view in view_names:
            if view is not None and (not isinstance(view, str) or not view):
                raise spec.error(f"scenes[{index}].views", f"{view!r}: a view is a sensor id (a string)", "scenes")
        mirror = entry.get("mirror", [])
        mirror = [mirror] if isinstance(mirror, str) else mirror
        if not isinstance(mirror, list) or not all(isinstance(m, str) for m in mirror):
            raise spec.error(f"scenes[{index}].mirror", "must be a list of shape ids or globs", "scenes")
        mirror_floor = entry.get("mirror_floor", False)
        if not isinstance(mirror_floor, bool):
            raise spec.error(f"scenes[{index}].mirror_floor", f"{mirror_floor!r}: must be true or false", "scenes")
        digest = _scene_digest(scene_path)
        # A camera path's frames are views of their own (each a truth); without a path, one frame: None.
        frames = [(camera_path, frame) for camera_path in _paths(spec, entry, index)
                  for frame in (range(camera_path["frames"]) if camera_path else [None])]
        for view, (number, camera), (camera_path, frame), size in itertools.product(
                view_names, enumerate(_cameras(spec, entry, index)), frames, sizes):
            inputs = {"scene_digest": digest, "scene": entry["scene"], "view": view, "size": list(size),
                      "samples": samples, "cubemap_size": cubemap_size, "mirror": sorted(mirror),
                      "mirror_floor": mirror_floor, "camera": camera, "versions": versions}
            if layers != 1:  # keys of renders without the layers stay what they were
                inputs["layers"] = layers
            if camera_path is not None:  # likewise for views that are not frames of a path
                inputs.update(path=camera_path, frame=frame)
            if shading is not None:  # and for direct shading
                inputs["shading"] = shading
            # Truths carry the default billboards (billboards.exr) since the BBR variants: a cache made
            # before them, without billboards, is not reused as if it had them.
            inputs["billboards"] = "default"
            key = _digest(inputs)[:20]
            label = (f"{entry['scene']}/{view or 'default'}" + (f"/camera{number + 1}" if camera else "")
                     + (f"/{_path_label(camera_path, frame)}" if camera_path else ""))
            views.setdefault(key, ViewSpec(key=key, scene=scene, view=view, size=size, samples=samples,
                                           cubemap_size=cubemap_size, mirror=tuple(mirror),
                                           mirror_floor=mirror_floor, camera=camera, label=label,
                                           layers=layers, path=camera_path, frame=frame, shading=shading))
    cases = []
    for view in views.values():
        for source in sources:
            for depth_bits in (bits if source == "raster" else [None]):
                for method in methods:
                    for params in per_method[method]:
                        identity = {"view": view.key, "gbuffer": source, "depth_bits": depth_bits,
                                    "method": method, "params": params, "perceptual": perceptual}
                        cases.append(CaseSpec(case_id=_digest(identity)[:16], view=view, gbuffer=source,
                                              depth_bits=depth_bits, method=method, params=params))
    varying = {m: sorted(n for n in {k for c in combos for k in c} if len({json.dumps(c.get(n)) for c in combos}) > 1)
               for m, combos in per_method.items()}
    # Views that are not path frames hash as they did before paths existed (resume stays possible).
    canonical = {"views": [{k: v for k, v in dataclasses.asdict(view).items()
                            if v is not None or k not in ("path", "frame", "shading")} for view in views.values()],
                 "cases": [c.case_id for c in cases],
                 "metrics": list(metrics), "cache": None if cache_path is None else str(cache_path)}
    return SweepSpec(text=text, path=None if path is None else Path(path), digest=_digest(canonical)[:16],
                     views=tuple(views.values()), cases=tuple(cases), metrics=metrics, perceptual=perceptual,
                     cache=cache_path, grid_parameters=varying)


def load_spec(path: str | os.PathLike) -> SweepSpec:
    """Read and parse a spec file (:func:`parse_spec`)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError.for_parameter("spec", path, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError.for_parameter("spec", path, f"cannot read it ({getattr(exc, 'strerror', None) or exc})") \
            from None
    return parse_spec(text, path=path)


# ------------------------------------------------------------------------------------------ the tasks

def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, (InputError, OSError)) else f"{type(exc).__name__}: {text}"


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary in the same folder and a rename (all or nothing)."""
    import tempfile

    from .atomic import _umask

    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as f:
            f.write(data)
        os.chmod(temporary, 0o666 & ~_umask())  # mkstemp's 0600 would hide the results from the other users
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _quiet_worker() -> None:
    """A worker logs warnings only (the driver shows the progress)."""
    logging.getLogger("ssrtruth").setLevel(logging.WARNING)


def _worker_init() -> None:
    """Pool worker start: import Mitsuba and set the variant in this process's main thread (the variant is
    per thread, and a first scene loaded off the main thread can miss plugins). Dr.Jit keeps its own
    thread pool per worker: ``drjit.set_thread_count(1)`` deadlocks the render (seen with drjit 1.5.0), so
    the workers share the cores rather than split them."""
    _quiet_worker()
    from . import backend

    backend.init()


def prepare_view(payload: dict) -> dict:
    """Stage 1 of a sweep: make sure a view's truth (and the raster G-buffers its cases need) are in the cache.

    Parameters
    ----------
    payload : dict
        :meth:`ViewSpec.payload`: ``key``, ``cache`` (folder), ``scene``, ``view``, ``size``,
        ``samples``, ``cubemap_size``, ``mirror``, ``mirror_floor``, ``camera`` and ``depth_bits``
        (raster G-buffers wanted).

    Returns
    -------
    dict
        ``key``, ``rendered`` (True: rendered now; False: found in the cache), ``truth_seconds``
        (the render's wall time, when it was made), ``error`` (one line, or None: a scene that fails to
        load), ``raster`` (depth bits -> error line or None).
    """
    from . import jobs

    folder = Path(payload["cache"]) / payload["key"]
    result = {"key": payload["key"], "rendered": False, "truth_seconds": None, "error": None, "raster": {},
              "host": socket.gethostname(), "pid": os.getpid()}
    record = folder / "truth.json"
    chosen = None  # the loaded scene and view, once: the truth and the raster G-buffers share it
    try:
        if record.is_file():
            result["truth_seconds"] = json.loads(record.read_text()).get("truth_seconds")
        else:
            import shutil

            # Host and process in the name: workers of a cluster may share the cache's file system.
            staging = folder.parent / f".{folder.name}.{socket.gethostname()}.{os.getpid()}.tmp"
            shutil.rmtree(staging, ignore_errors=True)
            staging.mkdir(parents=True)
            start = time.perf_counter()
            try:
                chosen = _chosen_view(payload)
                shading = payload.get("shading") or {"mode": "direct", "path_depth": None}
                jobs.render_directory(staging, chosen, mirror=payload["mirror"] or None,
                                      cubemap_size=payload["cubemap_size"], samples=payload["samples"],
                                      layers=payload.get("layers", 1), shading=shading["mode"],
                                      path_depth=shading["path_depth"])
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
            seconds = time.perf_counter() - start
            inputs = {k: payload[k] for k in ("scene", "view", "size", "samples", "cubemap_size", "mirror",
                                              "mirror_floor", "camera")}
            if payload.get("path"):
                inputs.update(path=payload["path"], frame=payload["frame"])
            if payload.get("shading"):
                inputs["shading"] = payload["shading"]
            (staging / "truth.json").write_text(json.dumps({"key": payload["key"], "inputs": inputs,
                                                            "truth_seconds": seconds,
                                                            "versions": _stack_versions()}, indent=1))
            try:
                os.rename(staging, folder)  # atomic: a cache entry is complete or absent
            except OSError:  # another worker published the same truth first: keep theirs
                shutil.rmtree(staging, ignore_errors=True)
            result.update(rendered=True, truth_seconds=seconds)
    except Exception as exc:  # a scene that fails to load or render: the sweep goes on without it
        result["error"] = _one_line(exc)
        return result
    for bits in payload.get("depth_bits", []):
        target = folder / f"raster-{bits}.exr"
        if target.is_file():
            result["raster"][str(bits)] = None
            continue
        try:
            chosen = chosen or _chosen_view(payload)
            _render_raster_gbuffer(payload, folder, target, bits, chosen)
            result["raster"][str(bits)] = None
        except Exception as exc:  # no GL here, a shader that fails: its cases fail and say why
            result["raster"][str(bits)] = _one_line(exc)
    return result


def _camera_choice(camera: dict | None):
    if not camera:
        return None
    from .gt.meshes import CameraChoice

    return CameraChoice(look_from=tuple(camera["look_from"]) if "look_from" in camera else None,
                        look_at=tuple(camera["look_at"]) if "look_at" in camera else None, fov=camera.get("fov"))


def _chosen_view(payload: dict):
    """The payload's scene loaded and its view chosen (:class:`ssrtruth.jobs.LoadedView`); for a frame of a
    camera path, the scene with that frame's camera as its only view, as ``ssrtruth path`` renders it."""
    from . import jobs

    chosen = jobs.load_view(payload["scene"], view=payload["view"], size=tuple(payload["size"]),
                            camera=_camera_choice(payload.get("camera")), mirror_floor=payload["mirror_floor"])
    path = payload.get("path")
    if not path:
        return chosen
    from .gt import camera_for
    from .temporal.job import FRAME_VIEW, _build_path, _path_base_camera, frame_scene

    motion = dict.fromkeys(("orbit", "dolly", "pan", "keys"))
    if path["kind"] == "keys":
        from .temporal.camera_path import load_keyframes
        from .temporal.gltf_camera import GLTF_SUFFIXES, gltf_camera_path

        keys = Path(path["keys"])
        if hashlib.sha256(keys.read_bytes()).hexdigest() != path["keys_digest"]:
            raise InputError.for_parameter("keys", keys, "changed since the spec was read: run the sweep again")
        motion["keys"] = (gltf_camera_path(keys, frames=path["frames"]) if keys.suffix.lower() in GLTF_SUFFIXES
                          else load_keyframes(keys))
    else:
        motion[path["kind"]] = path["amount"]
    camera_path = _build_path(path["kind"], chosen, frames=path["frames"], about=path["about"], **motion)
    camera = camera_path.camera(payload["frame"], _path_base_camera(chosen))
    scene = frame_scene(chosen.scene, camera, size=chosen.camera.size)
    return jobs.LoadedView(scene=scene, view=FRAME_VIEW, camera=camera_for(scene, FRAME_VIEW, chosen.camera.size))


def _render_raster_gbuffer(payload: dict, folder: Path, target: Path, bits: int, chosen) -> None:
    """The rasterizer's G-buffer of the cached view (``ssrtruth run --gbuffer raster``'s), saved atomically."""
    from . import exr, jobs

    exact, meta = exr.load_gbuffer(folder / "gbuffer.exr")
    cubemap, _ = exr.load_cubemap(folder / "cubemap.exr")
    from .ssr_params import SSRParams

    # A grid over thickness_mode or layers reads the depth layers: the rasterizer renders its own.
    layers = SSRParams(thickness_mode="backface", layers=2) if payload.get("layers", 1) == 2 else None
    gbuffer, source = jobs._raster_gbuffer(chosen, tuple(payload["size"]), exact, cubemap,
                                           mirror=payload["mirror"] or None, depth_bits=bits, params=layers)
    staging = folder / f".raster-{bits}.{socket.gethostname()}.{os.getpid()}.exr"
    try:
        exr.save_gbuffer(staging, gbuffer, metadata=dict(meta, gbuffer_source=source))
        os.replace(staging, target)
    except BaseException:
        staging.unlink(missing_ok=True)
        raise


#: This worker's loaded views: cache folder + G-buffer source -> (gbuffer, truth, cubemap, meta, shared,
#: billboards).
_VIEWS: OrderedDict = OrderedDict()


def _loaded_view(folder: Path, gbuffer_source: str, depth_bits: int | None):
    from . import exr, jobs

    key = (str(folder), gbuffer_source, depth_bits)
    if key in _VIEWS:
        _VIEWS.move_to_end(key)
        return _VIEWS[key], 0.0
    start = time.perf_counter()
    exact, meta = exr.load_gbuffer(folder / "gbuffer.exr")
    truth, _ = exr.load_truth(folder / "truth.exr")
    cubemap, _ = exr.load_cubemap(folder / "cubemap.exr")
    gbuffer = exact
    if gbuffer_source == "raster":
        gbuffer, raster_meta = exr.load_gbuffer(folder / f"raster-{depth_bits}.exr")
        meta = dict(meta, gbuffer_source=raster_meta.get("gbuffer_source"))
    billboards = jobs._load_billboards(folder, meta)  # the BBR variants' quads (None: BBR is CM)
    view = (gbuffer, truth, cubemap, meta, {}, billboards)  # {}: compare's per-view work, shared by its cases
    _VIEWS[key] = view
    while len(_VIEWS) > VIEWS_KEPT:
        _VIEWS.popitem(last=False)
    return view, time.perf_counter() - start


def run_case(payload: dict) -> dict:
    """Stage 2 of a sweep: trace one case and score it against its view's cached truth.

    Parameters
    ----------
    payload : dict
        ``case_id``, ``cache`` (the view's cache folder), ``gbuffer`` (source), ``depth_bits``,
        ``method``, ``params`` (SSRParams fields), ``perceptual`` and ``row`` (the columns known
        before the work: scene, view, size ...).

    Returns
    -------
    dict
        The case's row: ``row``'s columns, ``status`` (``"ok"`` or ``"failed"``), ``error``,
        ``param.<name>`` (every resolved SSR parameter), every column of :data:`METRICS`,
        ``load_seconds``, ``trace_seconds``, ``compare_seconds``, ``case_seconds``, host, pid and
        versions.
    """
    start = time.perf_counter()
    row = dict(payload["row"], status="ok", error=None, host=socket.gethostname(), pid=os.getpid())
    try:
        from .errors import compare
        from .ssr import trace
        from .ssr_params import SSRParams

        (gbuffer, truth, cubemap, meta, shared, billboards), load_seconds = _loaded_view(Path(payload["cache"]),
                                                                             payload["gbuffer"],
                                                                             payload["depth_bits"])
        params = SSRParams(**payload["params"])
        t0, cpu0 = time.perf_counter(), time.process_time()
        result = trace(gbuffer, method=payload["method"], params=params)
        t1 = time.perf_counter()
        metrics, _, _ = compare(gbuffer, truth, result, cubemap, exposure=float(meta.get("preview_exposure") or 1.0),
                                shared=shared, perceptual=payload["perceptual"], billboards=billboards)
        t2, cpu2 = time.perf_counter(), time.process_time()
        for name, value in metrics.params.items():
            row[f"param.{name}"] = value
        for name, (_, read) in METRICS.items():
            row[name] = read(metrics)
        # CPU seconds of every thread of the process: what the case costs, whatever else shares the cores.
        row.update(load_seconds=load_seconds, trace_seconds=t1 - t0, compare_seconds=t2 - t1,
                   cpu_seconds=cpu2 - cpu0)
    except Exception as exc:
        row.update(status="failed", error=_one_line(exc))
    row["case_seconds"] = time.perf_counter() - start
    from . import backend

    row.update({f"version.{k}": v for k, v in _stack_versions().items() if k != "device"})
    row["version.variant"] = backend.variant() or "none"
    return row


def run_cases(payloads: list[dict]) -> list[dict]:
    """:func:`run_case` of consecutive cases (one task): cases of one view stay on one worker, which then
    reads the view and does compare's per-view work once for all of them."""
    return [run_case(payload) for payload in payloads]


def _chunks(payloads: list[dict], workers: int) -> list[list[dict]]:
    """Consecutive runs of cases of the same view, about four tasks per worker and at most
    :data:`CASES_PER_TASK` cases each (a killed task loses no more than that)."""
    size = 1 if workers == 1 else max(1, min(CASES_PER_TASK, math.ceil(len(payloads) / (4 * workers))))
    out = []
    for _, group in itertools.groupby(payloads, key=lambda p: p["cache"]):
        group = list(group)
        out.extend(group[i:i + size] for i in range(0, len(group), size))
    return out


# ---------------------------------------------------------------------------------------- the engines

class _SerialEngine:
    """Runs the tasks one after the other in this process."""

    name = "serial"

    def map(self, function, payloads):
        _init_here()
        for payload in payloads:
            yield function(payload)

    def close(self):
        _VIEWS.clear()  # the views this process kept for its cases: not past the sweep


def _init_here() -> None:
    from . import backend

    backend.init()


class _PoolEngine:
    """A ``spawn`` process pool of ``workers`` processes (each sets its Mitsuba variant itself)."""

    name = "processes"

    def __init__(self, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # The workers' BLAS / OpenMP pools share the cores, as Ray's OMP_NUM_THREADS does for its workers:
        # spawned children read the environment, and OpenBLAS's idle threads spin (the user's own values stay).
        threads = str(max(1, (os.cpu_count() or 1) // workers))
        self.environment = {name: os.environ.get(name) for name in _THREAD_VARIABLES}
        for name in _THREAD_VARIABLES:
            os.environ.setdefault(name, threads)
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_worker_init)

    def map(self, function, payloads):
        from concurrent.futures import as_completed

        futures = [self.pool.submit(function, payload) for payload in payloads]
        for future in as_completed(futures):
            yield future.result()

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)
        for name, value in self.environment.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _probe_address(address: str) -> None:
    """Refuse a Ray address that does not accept a TCP connection within :data:`RAY_CONNECT_SECONDS`
    (``ray.init`` alone can wait far longer)."""
    target = address.split("://", 1)[-1]
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        raise InputError.for_parameter("ray", address, "expected HOST:PORT, ray://HOST:PORT, auto or local")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=RAY_CONNECT_SECONDS):
            pass
    except OSError as exc:
        raise InputError.for_parameter("ray", address, f"no Ray cluster answers there within "
                                       f"{RAY_CONNECT_SECONDS:g} s ({exc.strerror or exc})") from None


class _RayEngine:
    """Ray tasks: ``ray.init(address=...)`` (``local``: a Ray instance on this machine with ``workers``
    CPUs); one CPU per task, and one GPU where the cluster has GPUs."""

    name = "ray"

    def __init__(self, address: str, workers: int):
        import ray

        self.ray = ray
        options = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        try:
            if address == "local":
                ray.init(num_cpus=workers, **options)
            else:
                ray.init(address=address, **options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise InputError.for_parameter("ray", address, f"cannot connect ({_one_line(exc)})") from None
        gpus = ray.cluster_resources().get("GPU", 0)
        # A task that holds a GPU runs only on a GPU node, one at a time: ask for one only where the
        # tasks will use it (SSRTRUTH_DEVICE=gpu: Mitsuba's CUDA variant); the LLVM variant runs anywhere.
        wants_gpu = os.environ.get("SSRTRUTH_DEVICE", "").lower() == "gpu"
        self.options = {"num_cpus": 1, "num_gpus": 1 if (gpus and wants_gpu) else 0}

    def map(self, function, payloads):
        ray = self.ray
        remote = ray.remote(**self.options)(_ray_task)
        pending = [remote.remote(function.__name__, payload) for payload in payloads]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)

    def close(self):
        self.ray.shutdown()


def _ray_task(name: str, payload: dict) -> dict:
    """A Ray task: the same functions as the pool's, after this worker set its variant (main thread)."""
    _quiet_worker()
    _init_here()
    return {"prepare_view": prepare_view, "run_cases": run_cases}[name](payload)


def _check_engine(workers: int, ray_address: str | None) -> None:
    """The engine's options, refused before anything is written (a Ray address that does not answer too)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 1024:
        raise InputError.for_parameter("workers", workers, "must be an integer between 1 and 1024")
    if ray_address is None:
        return
    if not ray_address:
        raise InputError.for_parameter("ray", ray_address, "empty address")
    try:
        import ray  # noqa: F401
    except ImportError:
        raise InputError.for_parameter("ray", ray_address, "Ray is not installed (pip install 'ssrtruth[ray]')") \
            from None
    if ray_address not in ("local", "auto"):
        _probe_address(ray_address)


def _engine(workers: int, ray_address: str | None):
    _check_engine(workers, ray_address)
    if ray_address is not None:
        return _RayEngine(ray_address, workers)
    return _SerialEngine() if workers == 1 else _PoolEngine(workers)


# ------------------------------------------------------------------------------------------ the sweep

@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    directory : Path
    rows : list of dict
        Every case's row, in the spec's order.
    summary : dict
        ``sweep.json``'s ``summary``: counts, truths rendered and reused, stage times, failures.
    written : list of Path
    """

    directory: Path
    rows: list
    summary: dict
    written: list


def _case_file(directory: Path, case_id: str) -> Path:
    return directory / "cases" / f"{case_id}.json"


def _finished(path: Path) -> dict | None:
    """A finished case's row, or None (absent, unreadable: a killed write leaves no file, only a temporary)."""
    try:
        row = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return row if isinstance(row, dict) and row.get("status") == "ok" else None


def _check_directory(directory: Path, spec: SweepSpec, resume: bool) -> None:
    from .atomic import prepare_output_dir

    prepare_output_dir(directory, create=False)  # created once the engine is up (a Ray that fails leaves nothing)
    record = directory / "sweep.json"
    if not record.is_file():
        return
    try:
        previous = json.loads(record.read_text())
    except (OSError, ValueError):
        raise InputError.for_parameter("output", directory, "its sweep.json is unreadable: use another "
                                       "directory") from None
    if not resume:
        raise InputError.for_parameter("output", directory, "holds a sweep already (sweep.json): pass --resume "
                                       "to finish it, or choose another directory")
    if previous.get("spec_digest") != spec.digest:
        raise InputError.for_parameter("output", directory, f"was made by another spec (digest "
                                       f"{previous.get('spec_digest')}, this one {spec.digest}): --resume "
                                       "continues only the same sweep; use another directory")


def _base_row(case: CaseSpec) -> dict:
    view = case.view
    return {"case_id": case.case_id, "scene": view.label.split("/")[0], "scene_file": view.scene,
            "view": view.view, "view_label": view.label, "frame": None if view.frame is None else view.frame + 1,
            "width": view.size[0], "height": view.size[1],
            "samples": view.samples, "cubemap_size": view.cubemap_size, "truth_key": view.key,
            "gbuffer": case.gbuffer, "depth_bits": case.depth_bits, "method": case.method,
            "grid": json.dumps(case.params, sort_keys=True)}


def _progress(total: int, done: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="case", desc="sweep", disable=quiet, file=sys.stderr,
                dynamic_ncols=True, smoothing=0.1)


def run_sweep(spec: SweepSpec | str | os.PathLike, output: str | os.PathLike, *, workers: int = 1,
              ray_address: str | None = None, resume: bool = False, quiet: bool = False) -> SweepResult:
    """Run a sweep (``ssrtruth sweep``): truths once per view, then every case; write the table.

    Parameters
    ----------
    spec : SweepSpec or path
        A parsed spec or its file.
    output : path
        The sweep directory (created); see :data:`RESULT_FILES`.
    workers : int
        1: every task in this process; N > 1: a ``spawn`` pool of N processes; with
        ``ray_address`` ``"local"``: the CPUs of a Ray instance started here.
    ray_address : str, optional
        ``HOST:PORT`` / ``ray://HOST:PORT`` of a Ray cluster (refused within
        :data:`RAY_CONNECT_SECONDS` when nothing answers), ``auto`` or ``local``.
    resume : bool
        Continue the sweep of ``output`` (made by the same spec): finished cases are kept, the
        others (never finished, failed, or killed mid-write) run.
    quiet : bool
        No progress bar.

    Returns
    -------
    SweepResult
    """
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    if os.fspath(output) == "":
        raise InputError.for_parameter("output", "", "empty path (give a directory, e.g. -o sweep-out)")
    directory = Path(output).resolve()  # absolute: workers (Ray's on other nodes too) read the cache by path
    _check_engine(workers, ray_address)
    _check_directory(directory, spec, resume)
    engine = _engine(workers, ray_address)
    try:
        from .atomic import prepare_output_dir

        prepare_output_dir(directory, create=True)
    except BaseException:
        engine.close()
        raise
    cache = (spec.cache or directory / "cache").resolve()
    (directory / "cases").mkdir(parents=True, exist_ok=True)
    for leftover in (directory / "cases").glob(".*.tmp"):  # writes a killed sweep never finished
        leftover.unlink(missing_ok=True)
    started = time.perf_counter()
    rows: dict[str, dict] = {}
    for case in spec.cases:
        row = _finished(_case_file(directory, case.case_id))
        if row is not None:
            rows[case.case_id] = row
    skipped = len(rows)
    todo = [case for case in spec.cases if case.case_id not in rows]
    record = {"spec_digest": spec.digest, "spec": spec.text, "spec_file": str(spec.path) if spec.path else None,
              "engine": {"kind": engine.name, "workers": workers, "ray": ray_address},
              "grid_parameters": spec.grid_parameters, "metrics": list(spec.metrics), "cache": str(cache),
              "versions": _stack_versions(), "state": "running"}
    _write_atomic(directory / "sweep.json", json.dumps(record, indent=1).encode())
    log.info(f"sweep {spec.digest}: {len(spec.cases)} cases over {len(spec.views)} views; {skipped} finished "
             f"already, {len(todo)} to run ({engine.name}, {workers} worker(s))")
    try:
        wanted = {}
        for case in todo:
            wanted.setdefault(case.view.key, (case.view, set()))
            if case.gbuffer == "raster":
                wanted[case.view.key][1].add(case.depth_bits)
        t0 = time.perf_counter()
        prepared = {}
        for result in engine.map(prepare_view, [view.payload(cache, bits) for view, bits in wanted.values()]):
            prepared[result["key"]] = result
            view = wanted[result["key"]][0]
            if result["error"]:
                log.warning(f"{view.label} {view.size[0]}x{view.size[1]}: {result['error']}")
            else:
                log.info(f"truth of {view.label} {view.size[0]}x{view.size[1]}: "
                         + (f"rendered in {result['truth_seconds']:.2f} s" if result["rendered"] else "cached"))
        truth_stage = time.perf_counter() - t0
        payloads, failed_now = [], []
        for case in todo:
            ready = prepared[case.view.key]
            row = dict(_base_row(case), truth_seconds=ready["truth_seconds"], truth_rendered=ready["rendered"])
            error = ready["error"] or (ready["raster"].get(str(case.depth_bits)) if case.gbuffer == "raster"
                                       else None)
            if error:
                failed_now.append(dict(row, status="failed", error=error, case_seconds=0.0))
                continue
            payloads.append({"case_id": case.case_id, "cache": str(Path(cache) / case.view.key),
                             "gbuffer": case.gbuffer, "depth_bits": case.depth_bits, "method": case.method,
                             "params": case.params, "perceptual": spec.perceptual, "row": row})
        t1 = time.perf_counter()
        with _progress(len(spec.cases), skipped, quiet) as bar:
            for row in failed_now:
                _write_atomic(_case_file(directory, row["case_id"]), json.dumps(row).encode())
                rows[row["case_id"]] = row
                bar.update(1)
            for chunk in engine.map(run_cases, _chunks(payloads, 1 if engine.name == "serial" else workers)):
                for row in chunk:
                    _write_atomic(_case_file(directory, row["case_id"]),
                                  json.dumps(row, default=_json_default).encode())
                    rows[row["case_id"]] = row
                    bar.update(1)
        case_stage = time.perf_counter() - t1
    finally:
        engine.close()
    ordered = [rows[case.case_id] for case in spec.cases if case.case_id in rows]
    failures = [{"case_id": r["case_id"], "view": r.get("view_label"), "method": r.get("method"),
                 "error": r.get("error")} for r in ordered if r.get("status") != "ok"]
    summary = {"cases": len(spec.cases), "ok": sum(r.get("status") == "ok" for r in ordered),
               "failed": len(failures), "skipped": skipped, "ran": len(todo),
               "views": len(spec.views),
               "truths_rendered": sum(1 for p in prepared.values() if p["rendered"]),
               "truths_cached": sum(1 for p in prepared.values() if not p["rendered"] and not p["error"]),
               "views_failed": sorted(wanted[k][0].label for k, p in prepared.items() if p["error"]),
               "truth_stage_seconds": truth_stage, "case_stage_seconds": case_stage,
               "seconds": time.perf_counter() - started, "failures": failures}
    written = _write_table(directory, ordered, spec.metrics)
    record.update(state="done", summary=summary)
    _write_atomic(directory / "sweep.json", json.dumps(record, indent=1, default=_json_default).encode())
    log.info(f"done: {summary['ok']} cases ok, {summary['failed']} failed, {skipped} kept from before; "
             f"{summary['truths_rendered']} truths rendered, {summary['truths_cached']} cached")
    return SweepResult(directory=directory, rows=ordered, summary=summary,
                       written=[directory / "sweep.json", *written])


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, set)):
        return list(value)
    raise TypeError(f"not JSON: {type(value).__name__}")


#: Columns every table has, first; then param.* and the metrics kept, then timings and versions.
_LEADING = ("case_id", "status", "error", "scene", "view", "view_label", "frame", "width", "height", "gbuffer",
            "depth_bits", "method", "grid")
_TRAILING = ("truth_seconds", "truth_rendered", "load_seconds", "trace_seconds", "compare_seconds", "cpu_seconds",
             "case_seconds",
             "samples", "cubemap_size", "scene_file", "truth_key", "host", "pid")


def _columns(rows: list[dict], metrics) -> list[str]:
    present = {key for row in rows for key in row}
    params = sorted(k for k in present if k.startswith("param."))
    versions = sorted(k for k in present if k.startswith("version."))
    return [c for c in (*_LEADING, *params, *metrics, *_TRAILING, *versions) if c in present or c in metrics]


def _arrow_table(rows: list[dict], metrics):
    """One pyarrow table: a column per key, numbers as float64/int64 (bool kept), anything else as text."""
    import pyarrow as pa

    arrays, names = [], []
    for column in _columns(rows, metrics):
        values = [row.get(column) for row in rows]
        present = [v for v in values if v is not None]
        if present and all(isinstance(v, bool) for v in present):
            array = pa.array(values, type=pa.bool_())
        elif present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            array = pa.array(values, type=pa.int64())
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
            array = pa.array([None if v is None else float(v) for v in values], type=pa.float64())
        else:
            array = pa.array([None if v is None else str(v) for v in values], type=pa.string())
        arrays.append(array)
        names.append(column)
    return pa.table(arrays, names=names)


def _write_table(directory: Path, rows: list[dict], metrics) -> list[Path]:
    import io

    import pyarrow.csv as csv
    import pyarrow.parquet as parquet

    table = _arrow_table(rows, metrics)
    buffer = io.BytesIO()
    parquet.write_table(table, buffer)
    _write_atomic(directory / "results.parquet", buffer.getvalue())
    buffer = io.BytesIO()
    csv.write_csv(table, buffer)
    _write_atomic(directory / "results.csv", buffer.getvalue())
    return [directory / "results.parquet", directory / "results.csv"]


def read_table(directory: str | os.PathLike) -> list[dict]:
    """A sweep directory's ``results.parquet`` as a list of row dicts."""
    import pyarrow.parquet as parquet

    path = Path(directory) / "results.parquet"
    if not path.is_file():
        raise InputError.for_parameter("directory", directory, "no results.parquet (expected the output of "
                                       "`ssrtruth sweep`)")
    return parquet.read_table(path).to_pylist()


# ------------------------------------------------------------------------------------------ the report

def _pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both coordinates (lower is better), by cost."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def _error_column(rows: list[dict]) -> tuple[str, str]:
    """The error the report plots: SSR+PCCM's displayed composite MAE where kept, else 1 - correct share."""
    for column, label in (("composite_mae.ssr+pccm", "composite error, SSR+PCCM (display MAE)"),
                          ("composite_mae.ssr", "composite error, SSR alone (display MAE)")):
        if any(r.get(column) is not None for r in rows):
            return column, label
    return "miss_share", "1 - correct share of visible"


def _value(row: dict, column: str):
    if column == "miss_share":
        share = row.get("correct_share_of_visible")
        return None if share is None else 1.0 - share
    value = row.get(column)
    return None if value is None or (isinstance(value, float) and not math.isfinite(value)) else value


def _figure_png(figure) -> str:
    import base64
    import io

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=96, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(figure)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode()


def _pareto_plot(rows: list[dict], cost: str, cost_label: str, error: str, error_label: str) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.4, 4.0))
    drawn = False
    for index, method in enumerate(sorted({r["method"] for r in rows})):
        # One point per setting: its mean over the views (and sizes) it ran on.
        settings: dict = {}
        for r in rows:
            if r["method"] == method and _value(r, cost) is not None and _value(r, error) is not None:
                settings.setdefault((r.get("grid"), r.get("gbuffer"), r.get("depth_bits")), []).append(r)
        points = [(sum(_value(r, cost) for r in group) / len(group), sum(_value(r, error) for r in group) / len(group))
                  for group in settings.values()]
        if not points:
            continue
        colour = f"C{index}"
        axes.scatter([p[0] for p in points], [p[1] for p in points], s=14, alpha=0.45, color=colour, label=method)
        front = [points[i] for i in _pareto(points)]
        axes.plot([p[0] for p in front], [p[1] for p in front], "-o", color=colour, markersize=4, linewidth=1.2)
        drawn = True
    if not drawn:
        plt.close(figure)
        return None
    axes.set_xlabel(cost_label)
    axes.set_ylabel(error_label)
    axes.set_title("one point per setting, its mean over the views; line: the Pareto front", fontsize=9)
    axes.grid(alpha=0.3)
    axes.legend()
    return _figure_png(figure)


def _sensitivity_plot(rows: list[dict], method: str, parameter: str, error: str, error_label: str) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    column = f"param.{parameter}"
    chosen = [r for r in rows if r["method"] == method and r.get(column) is not None
              and _value(r, error) is not None]
    values = sorted({r[column] for r in chosen}, key=lambda v: (isinstance(v, str), v))
    if len(values) < 2:
        return None
    figure, (left, right) = plt.subplots(1, 2, figsize=(8.0, 3.0))
    numeric = all(isinstance(v, (int, float)) for v in values)
    positions = values if numeric else list(range(len(values)))
    for index, view in enumerate(sorted({r["view_label"] + f" {r['width']}x{r['height']}" for r in chosen})):
        mine = [r for r in chosen if r["view_label"] + f" {r['width']}x{r['height']}" == view]
        for axes, column_y in ((left, error), (right, "steps_mean")):
            means = []
            for v in values:
                ys = [_value(r, column_y) for r in mine if r[column] == v and _value(r, column_y) is not None]
                means.append(sum(ys) / len(ys) if ys else math.nan)
            axes.plot(positions, means, "-o", markersize=3, color=f"C{index}", label=view)
    for axes, label in ((left, error_label), (right, "steps per ray, mean")):
        axes.set_xlabel(parameter)
        axes.set_ylabel(label, fontsize=8)
        axes.grid(alpha=0.3)
        if not numeric:
            axes.set_xticks(positions, [str(v) for v in values])
    left.legend(fontsize=7)
    figure.suptitle(f"{method}: {parameter} (mean over the other parameters)", fontsize=9)
    return _figure_png(figure)


def write_sweep_report(directory: str | os.PathLike) -> Path:
    """Write ``sweep-report.html`` into a sweep directory (``ssrtruth sweep-report``): Pareto plots of
    the error against steps per ray and time, the best setting per method and view, a sensitivity plot
    per varying parameter and method, and the failed cases.

    Returns
    -------
    Path
        The page.
    """
    import jinja2

    directory = Path(directory)
    rows = read_table(directory)
    try:
        record = json.loads((directory / "sweep.json").read_text())
    except (OSError, ValueError):
        record = {}
    ok = [r for r in rows if r.get("status") == "ok"]
    failed = [r for r in rows if r.get("status") != "ok"]
    error, error_label = _error_column(ok)
    plots = []
    for cost, label in (("steps_mean", "steps per ray (mean)"), ("case_seconds", "seconds per case "
                                                                  "(load + trace + compare)"),
                        ("trace_seconds", "trace seconds")):
        png = _pareto_plot(ok, cost, label, error, error_label)
        if png:
            plots.append({"title": f"{error_label} against {label}", "png": png})
    best = []
    # One best setting per view, size, G-buffer source (and depth bits) and method: a raster row and a
    # Mitsuba row of the same setting are different cases, not rivals.
    def source_of(r):
        return r.get("gbuffer") if r.get("depth_bits") is None else f"{r.get('gbuffer')}-{r.get('depth_bits')}"

    for (view, size, source, method) in sorted({(r["view_label"], f"{r['width']}x{r['height']}", str(source_of(r)),
                                                 r["method"]) for r in ok}):
        mine = [r for r in ok if r["view_label"] == view and f"{r['width']}x{r['height']}" == size
                and str(source_of(r)) == source and r["method"] == method and _value(r, error) is not None]
        if not mine:
            continue
        top = min(mine, key=lambda r: (_value(r, error), _value(r, "steps_mean") or 0))
        best.append({"view": view, "size": size, "method": method, "gbuffer": top.get("gbuffer"),
                     "setting": top.get("grid"), "error": _value(top, error),
                     "correct": top.get("correct_share_of_visible"), "wrong": top.get("wrong_share"),
                     "steps": top.get("steps_mean"), "seconds": top.get("case_seconds"), "cases": len(mine)})
    sensitivity = []
    grid_parameters = record.get("grid_parameters") or {}
    for method in sorted({r["method"] for r in ok}):
        names = grid_parameters.get(method) or sorted({k for r in ok for k in json.loads(r.get("grid") or "{}")})
        for parameter in names:
            png = _sensitivity_plot(ok, method, parameter, error, error_label)
            if png:
                sensitivity.append({"method": method, "parameter": parameter, "png": png})
    environment = jinja2.Environment(loader=jinja2.PackageLoader("ssrtruth", "templates"),
                                     autoescape=jinja2.select_autoescape(["html", "j2"]))
    environment.filters["number"] = lambda v, fmt="{:.4g}": "\u2013" if v is None else fmt.format(v)
    html = environment.get_template("sweep-report.html.j2").render(
        summary=record.get("summary") or {}, spec=record.get("spec"), engine=record.get("engine") or {},
        versions=record.get("versions") or {}, rows=len(rows), ok=len(ok), failed=failed, plots=plots, best=best,
        sensitivity=sensitivity, error_label=error_label, directory=str(directory))
    path = directory / "sweep-report.html"
    _write_atomic(path, html.encode())
    return path


# ------------------------------------------------------------------------------------------ the bench

BENCH_SPEC = """\
# bench sweep: 2 views x 2 methods x 12 thickness/budget settings = 48 cases
[sweep]
methods = ["screen", "dda"]
sizes = ["{size}"]
cubemap_size = 128
metrics = ["correct_share_of_visible", "wrong_share", "composite_mae", "steps_mean", "steps_p99"]

[[scenes]]
scene = "{scene}"
views = {views}

[grid]
thickness = [0.1, 0.2, 0.4]
max_steps = [32, 64, 128, 256]
"""


def bench_sweep(*, scene: str = "atrium", size=(640, 360), workers=(1, 2), ray: bool = True) -> int:
    """``ssrtruth bench sweep``: the 48-case sweep of :data:`BENCH_SPEC` on two views of ``scene``,
    once per engine (the truths rendered by the first, cached for the others); prints the per-view truth
    cost, the trace + compare cost per case against the 0.5 s target, cases per second and the speed-up
    of 2 workers and of Ray on this machine."""
    from .gt import load_scene

    views = list(load_scene(scene).views)[:2]
    text = BENCH_SPEC.format(size=f"{size[0]}x{size[1]}", scene=scene, views=json.dumps(views))
    print(f"bench sweep: {scene} views {', '.join(views)} at {size[0]}x{size[1]}, 2 methods x 12 settings; "
          f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f} (other processes slow every figure)")
    runs = []
    logger = logging.getLogger("ssrtruth")
    level = logger.level
    logger.setLevel(logging.WARNING)  # the figures, not every render's progress
    try:
        _bench_runs(runs, text, size, workers, ray)
    finally:
        logger.setLevel(level)
    base = runs[0][1].summary["case_stage_seconds"]
    for label, result in runs[1:]:
        print(f"speed-up of {label} over {runs[0][0]}: {base / result.summary['case_stage_seconds']:.2f}x")
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


def _bench_runs(runs: list, text: str, size, workers, ray: bool) -> None:
    """The bench's sweeps, one per engine, each appended to ``runs`` as (label, SweepResult) and printed."""
    import statistics
    import tempfile

    with tempfile.TemporaryDirectory(prefix="ssrtruth-bench-sweep-") as folder:
        # One truth cache for every engine: the first run renders, the others reuse.
        spec = parse_spec(text.replace("[sweep]", f"[sweep]\ncache = {json.dumps(str(Path(folder) / 'cache'))}"))
        engines = [(f"{n} worker(s)", n, None) for n in workers]
        try:
            import ray as _ray  # noqa: F401

            if ray:
                engines.append(("Ray local", max(workers), "local"))
        except ImportError:
            print("ray: not installed (pip install 'ssrtruth[ray]'): no Ray figure")
        for label, count, address in engines:
            result = run_sweep(spec, Path(folder) / f"out-{len(runs)}", workers=count, ray_address=address,
                               quiet=True)
            runs.append((label, result))
            summary = result.summary
            ok = [r for r in result.rows if r["status"] == "ok"]
            per_case = [r["trace_seconds"] + r["compare_seconds"] for r in ok]
            if len(runs) == 1:
                truths = sorted({(r["view_label"], r["truth_seconds"]) for r in ok})
                for view, seconds in truths:
                    print(f"truth {view} {size[0]}x{size[1]}: {seconds:.2f} s, rendered once, reused by "
                          f"{sum(r['view_label'] == view for r in ok)} cases")
                mean = statistics.fmean(per_case)
                print(f"trace + compare per case: mean {mean:.3f} s, median {statistics.median(per_case):.3f} s, "
                      f"max {max(per_case):.3f} s (target <= 0.5 s: {'met' if mean <= 0.5 else 'MISSED'}); "
                      f"trace mean {statistics.fmean(r['trace_seconds'] for r in ok):.3f} s, compare mean "
                      f"{statistics.fmean(r['compare_seconds'] for r in ok):.3f} s; CPU (all threads) mean "
                      f"{statistics.fmean(r['cpu_seconds'] for r in ok):.3f} s; reading a view's EXRs "
                      f"{max(r['load_seconds'] for r in ok):.2f} s, once per view and worker")
            print(f"{label}: {summary['ok']}/{summary['cases']} cases in {summary['case_stage_seconds']:.1f} s "
                  f"({summary['ok'] / max(summary['case_stage_seconds'], 1e-9):.2f} cases/s, worker start-up "
                  f"included); truth stage {summary['truth_stage_seconds']:.1f} s "
                  f"({summary['truths_rendered']} rendered, {summary['truths_cached']} cached)")
