"""How much memory a command needs, how much the machine has, and a refusal before the work.

Layer 0 (docs/ARCHITECTURE.md): standard library only, no numpy, cheap to
import, so a job can call :func:`check_memory` right after validating its
arguments and before it loads anything heavy.

The estimate is a linear model per command fitted to measured peaks
(``tools/measure_memory.py``: peak resident set size of a fresh process per
case, on the default bundled scene)::

    peak = base + bytes_per_pixel * W * H + bytes_per_texel * 6 * N^2

with ``N`` the cubemap face size, plus the glossy truth's ``GLOSSY_BASE +
glossy_pixel * W * H`` where the view has rough reflective surfaces, times a
safety margin. The numbers are
:data:`COEFFICIENTS`, with their provenance in :data:`PROVENANCE`.

The memory available is ``MemAvailable`` of ``/proc/meminfo`` (what the
kernel can hand out without swapping), capped by the control group's limit
less its usage where one is set (cgroup v2 ``memory.max`` /
``memory.current``, or v1 ``memory.limit_in_bytes`` / ``memory.usage_in_bytes``);
elsewhere the physical pages ``os.sysconf`` reports available.

The environment variable ``SSRTRUTH_MEMORY_LIMIT`` overrides that with a
number of bytes, optionally with a binary suffix (``K``, ``M``, ``G``, ``T``;
``2G`` is 2 GiB), to simulate a small machine or to tell the tool how much it
may use; ``SSRTRUTH_MEMORY_LIMIT=0`` turns the check off.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from .exceptions import InputError

__all__ = ["COEFFICIENTS", "PROVENANCE", "SAFETY_MARGIN", "GLOSSY_BASE", "MEMORY_LIMIT_ENV", "LOADED_SCENE", "READING", "Coefficients",
           "COMMANDS", "estimate_peak", "available_memory", "parse_bytes", "format_bytes", "check_memory",
           "release_memory", "trim_heap"]

#: Environment variable that overrides :func:`available_memory` (bytes, or ``2G``-style; 0: no check).
MEMORY_LIMIT_ENV = "SSRTRUTH_MEMORY_LIMIT"


@dataclass(frozen=True)
class Coefficients:
    """One command's fitted memory model, in bytes.

    ``peak = base + pixel_bytes * W * H + texel_bytes * 6 * N^2``, where
    ``pixel_bytes`` is ``per_pixel`` (measured with 2 SSR methods, FLIP and
    SSIM off) plus ``per_method_pixel`` for each method beyond 2 (less for
    fewer), ``perceptual_pixel`` where FLIP and SSIM run, ``raster_pixel``
    for ``run --gbuffer raster`` and ``glossy_pixel`` (with :data:`GLOSSY_BASE`)
    where the glossy truth is rendered. ``held`` is what the process holds where
    the job calls :func:`check_memory` (the default scene loaded), part of the peak.
    """

    base: float
    per_pixel: float
    held: float
    per_texel: float = 0.0
    per_method_pixel: float = 0.0
    perceptual_pixel: float = 0.0
    raster_pixel: float = 0.0
    glossy_pixel: float = 0.0


#: Multiplies every estimate. The fits' largest residual is 4.9 % (run, 320x180 to 2560x1440),
#: and peak RSS moves by a few percent from run to run with the allocator and the thread
#: timing of the metrics; 1.25 keeps every measured peak under its estimate. A scene's own
#: memory (meshes, textures) is added by :func:`check_memory` from the resident size once the
#: scene is loaded.
SAFETY_MARGIN = 1.25

#: Commands with a model (``run`` covers ``run --fast`` through ``perceptual=False``).
COMMANDS = ("render", "trace", "compare", "run", "raster")

#: Resident memory where the jobs call :func:`check_memory` (``Coefficients.held``): with the
#: default bundled scene loaded (Mitsuba and Dr.Jit imported) 141 MiB, measured by sampling VmRSS
#: through `run` (1280x720); reading a directory (numpy, OpenEXR) 39 MiB.
LOADED_SCENE = 148e6
READING = 41e6

#: What the glossy truth adds beside ``Coefficients.glossy_pixel`` (its kernel's code and fixed buffers):
#: `render` of glossy-strips added 11 and 22 MiB at 320x180 in two measurements (`run` 5 and 7 MiB).
GLOSSY_BASE = 30e6

#: The fitted models: tools/measure_memory.py, see :data:`PROVENANCE`. Each ``base`` excludes
#: the default cubemap (256^2 x 6 texels at ``per_texel``), which the fit saw in every case.
COEFFICIENTS: dict[str, Coefficients] = {
    # Fit within 1.4 %; the PNG previews (ssrtruth.outputs) make the peak, beside the Dr.Jit outputs.
    # The glossy truth (tools/measure_memory.py --glossy: glossy-strips with its rough strips against the same
    # strips as mirrors, 42 % of the pixels rough, 64 lobe samples): +11-22 / 43 / 44 / 131 MiB at 320x180 /
    # 640x360 / 1280x720 / 1920x1080 (the tool's fit: 16 MiB + 124 B/px over the two small sizes; from one
    # process to the next the allocator's blocks move the difference by 10-20 MiB); GLOSSY_BASE + 80 B/px
    # bounds every measurement. Its 3 truth layers (glossy, glossy_stderr, lobe shares: 44 B/px) live
    # through the outputs, where the render's peak is.
    "render": Coefficients(base=168e6, per_pixel=251.0, held=LOADED_SCENE, per_texel=160.0, glossy_pixel=80.0),
    # Within 2.6 %. trace and compare read the cubemap: 36 bytes per texel (its planes and the
    # stacked faces; not measured).
    "trace": Coefficients(base=149e6, per_pixel=386.0, held=READING, per_texel=36.0),
    # compare --fast fitted at 909 B/px (2.1 %) and FLIP + SSIM at 49 B/px more (958 B/px, 0.7 %), 320x180
    # to 2560x1440; each SSR method beyond the first holds 234 B/px (`run --fast` at 1920x1080 with one
    # method and with two: 1640 and 2102 MiB, on the code of 13:00). The base is the fit's with FLIP and
    # SSIM (their imports: 23 MiB more than --fast's), so that one base bounds both.
    "compare": Coefficients(base=66e6, per_pixel=909.0, held=READING, per_texel=36.0, per_method_pixel=234.0,
                            perceptual_pixel=49.0),
    # run --fast fitted at 957 B/px (3.4 %, 320x180 to 2560x1440); FLIP and SSIM add 24 B/px (run: 981 B/px,
    # 4.9 %). Measured peaks: 1.08 GB/MP for `run` at 1920x1080 (2129 MiB), 1.25 at 1280x720 (the base
    # weighs more), 0.99 at 2560x1440. The base is the fit's with FLIP and SSIM, as compare's.
    # The glossy truth, as render's: +5-7 / 28 / 70 / 113 MiB; GLOSSY_BASE + 80 B/px bounds them.
    "run": Coefficients(base=130e6, per_pixel=957.0, held=LOADED_SCENE, per_texel=160.0, per_method_pixel=234.0,
                        perceptual_pixel=24.0, raster_pixel=200.0, glossy_pixel=80.0),
    # Not measured (needs OpenGL): the rasterizer renders its G-buffer, cubemap and traces and
    # writes them, a subset of what `run --fast` held before the compare's cuts of 2026-12-17 afternoon
    # (which the rasterizer does not run), so that model (1277 B/px) bounds it.
    "raster": Coefficients(base=137e6, per_pixel=1277.0, held=LOADED_SCENE, per_texel=160.0),
}

#: Where :data:`COEFFICIENTS` come from.
PROVENANCE = {
    "machine": "2-core x86-64 VM (AVX-512), 23 GB RAM, no swap; Dr.Jit LLVM backend (CPU)",
    "date": "2026-12-17",
    "versions": "ssrtruth 0.1.0, mitsuba 3.9.1, drjit 1.5.0, numpy 2.4.6, OpenEXR 3.5.3",
    "how": ("tools/measure_memory.py: ru_maxrss of one fresh `python -m ssrtruth` process per case (os.wait4), "
            "default bundled scene (mirror-sphere), --samples 16, least squares on relative residuals per "
            "command; render on the code of 2026-12-17 10:45 at 320x180, 1280x720, 1920x1080, trace on that "
            "of 10:19 at 320x180 to 2560x1440; compare and run on that of 13:45 (per-pixel errors in blocks, "
            "sums in the workers, oracles kept where defined, the C heap trimmed between stages) at 320x180, "
            "1280x720, 1920x1080, 2560x1440; the cubemap term from `render` at 320x180 with --cubemap-size 64, 256, 512, 1024; "
            "per_method_pixel from `run --fast` at 1920x1080 with one and two methods; each base less the "
            "default 256^2 cubemap; glossy_pixel (render, run) from `render` and `run` of glossy-strips against "
            "the same with --mirror 'strip-*' (tools/measure_memory.py --glossy) at 320x180, 640x360, 1280x720 "
            "and 1920x1080, --samples 16, on the code of 2026-12-17 15:30"),
    "scope": ("CPU (LLVM) only: with SSRTRUTH_DEVICE=gpu Dr.Jit's buffers live on the GPU and host memory "
              "is lower; the Monte Carlo sample count does not change the peak (one symbolic loop)"),
}


def estimate_peak(command: str, width: int, height: int, *, cubemap_size: int = 256, methods: int = 2,
                  perceptual: bool = True, gbuffer_source: str = "mitsuba", glossy: bool = False) -> int:
    """Estimated peak resident memory of a command at a size, in bytes (safety margin included).

    Parameters
    ----------
    command : {"render", "trace", "compare", "run", "raster"}
    width, height : int
        Image size in pixels.
    cubemap_size : int
        Cubemap face size in texels (``render``, ``run``, ``raster``).
    methods : int
        SSR methods traced or compared (``compare``, ``run``).
    perceptual : bool
        FLIP and SSIM are computed (``compare``, ``run``; ``--fast`` is False).
    gbuffer_source : {"mitsuba", "raster"}
        ``run --gbuffer``.
    glossy : bool
        The glossy truth is rendered (the view has rough reflective
        surfaces): ``GLOSSY_BASE + glossy_pixel`` per pixel more (``render``,
        ``run``; measured where 42 % of the pixels are rough).

    Returns
    -------
    int
        Bytes.
    """
    if command not in COEFFICIENTS:
        raise InputError.for_parameter("command", command, f"must be one of {', '.join(COMMANDS)}")
    for name, value in (("width", width), ("height", height), ("cubemap_size", cubemap_size),
                        ("methods", methods)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "methods" else 1):
            raise InputError.for_parameter(name, value, "must be a positive integer")
    c = COEFFICIENTS[command]
    pixels = width * height
    per_pixel = max(c.per_pixel + c.per_method_pixel * (methods - 2), c.per_pixel / 2) if c.per_method_pixel \
        else c.per_pixel
    if perceptual:
        per_pixel += c.perceptual_pixel
    if gbuffer_source == "raster":
        per_pixel += c.raster_pixel
    peak = c.base + per_pixel * pixels + c.per_texel * 6 * cubemap_size ** 2
    if glossy and c.glossy_pixel:
        peak += GLOSSY_BASE + c.glossy_pixel * pixels
    return int(peak * SAFETY_MARGIN)


_SUFFIXES = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def parse_bytes(text: str) -> int:
    """``"2G"`` -> 2 GiB, ``"512M"``, ``"1.5G"``, ``"123456"``, ``"2GB"``/``"2GiB"``: a byte count.

    Raises
    ------
    InputError
        Not a non-negative number with an optional K/M/G/T suffix.
    """
    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([kKmMgGtT]?)(?:i?[bB])?\s*", str(text))
    if not match:
        raise InputError(f"{MEMORY_LIMIT_ENV}={text!r}: expected a byte count such as 8000000000, 512M or 2G")
    return int(float(match.group(1)) * _SUFFIXES[match.group(2).upper()])


def format_bytes(count: float) -> str:
    """Bytes as people read them: ``41.2 GB`` (decimal units, as ``free -h`` does not, but disks do)."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if count >= size:
            return f"{count / size:.1f} {unit}"
    return f"{count / 1e3:.0f} kB"


def _read_int(path: str) -> int | None:
    try:
        with open(path) as f:
            text = f.read().strip()
    except OSError:
        return None
    if not text or text == "max":
        return None
    try:
        return int(text)
    except ValueError:
        return None


def _meminfo_available() -> int | None:
    try:
        with open(MEMINFO) as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


#: Where the control group's memory files are (a module constant, so that tests can point it elsewhere).
CGROUP_ROOT = "/sys/fs/cgroup"
#: Meminfo file read by :func:`available_memory` (likewise).
MEMINFO = "/proc/meminfo"


def _cgroup_headroom() -> int | None:
    """The control group's limit less its usage, where a limit is set (v2, then v1)."""
    for limit_name, usage_name in (("memory.max", "memory.current"),
                                   ("memory/memory.limit_in_bytes", "memory/memory.usage_in_bytes")):
        limit = _read_int(os.path.join(CGROUP_ROOT, limit_name))
        # v1 says "no limit" with a huge number (PAGE_COUNTER_MAX pages); anything past 2^60 is that.
        if limit is None or limit >= 2**60:
            continue
        usage = _read_int(os.path.join(CGROUP_ROOT, usage_name)) or 0
        return max(limit - usage, 0)
    return None


def _sysconf_available() -> int | None:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def status_kib(field: str) -> int:
    """A field of ``/proc/self/status`` in KiB (``VmRSS``, ``VmHWM``); 0 where unknown (not Linux)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _resident_bytes() -> int:
    """This process's resident set size now (``VmRSS``; 0 where unknown)."""
    return status_kib("VmRSS") * 1024


def available_memory() -> int | None:
    """Bytes this process can still allocate without swapping, or None where unknown.

    ``SSRTRUTH_MEMORY_LIMIT`` (bytes or ``2G``-style) replaces the measurement;
    otherwise ``MemAvailable`` capped by the cgroup headroom, else ``os.sysconf``.
    """
    override = os.environ.get(MEMORY_LIMIT_ENV, "").strip()
    if override:
        return parse_bytes(override)
    found = [v for v in (_meminfo_available(), _cgroup_headroom()) if v is not None]
    if found:
        return min(found)
    return _sysconf_available()


class _Size(tuple):
    """``(width, height)`` shown as ``WxH``, as ``--size`` takes it."""

    def __str__(self) -> str:
        return f"{self[0]}x{self[1]}"


def check_memory(command: str, width: int, height: int, **options) -> int:
    """Refuse a command that would not fit in memory, before any work.

    ``options`` are those of :func:`estimate_peak`. The need is the estimate
    plus what this process holds beyond the model's ``held`` (call it once the
    scene is loaded: its meshes and textures count); it is refused where the
    need less what the process already holds exceeds :func:`available_memory`.
    Nothing is refused where the available memory is unknown or
    ``SSRTRUTH_MEMORY_LIMIT=0``.

    Returns
    -------
    int
        The estimate, in bytes.

    Raises
    ------
    InputError
        One line naming the estimate and the memory available. For ``render``,
        ``run`` and ``raster`` it is about the ``size`` parameter (or
        ``cubemap_size`` where the cubemap needs more than the image), e.g.
        ``size 8192x8192: `run` needs about 80.2 GB, 22.1 GB available; use a
        smaller size`` (the CLI names the flag: ``--size 8192x8192: ...``);
        ``trace`` and ``compare`` read their size from a directory, so theirs
        names the image size.
    """
    # What the process holds beyond the model's (a large scene's meshes and textures) comes on
    # top of the estimate; what it holds already needs no new memory.
    estimate = estimate_peak(command, width, height, **options)
    held, resident = COEFFICIENTS[command].held, _resident_bytes()
    needed = estimate + max(resident - held, 0)
    available = available_memory()
    if not available or estimate - min(resident, held) <= available:
        return int(needed)
    what = f"`{command}` needs about {format_bytes(needed)}, {format_bytes(available)} available"
    if command in ("trace", "compare"):
        raise InputError(f"{width}x{height} images: {what}; free memory or render a smaller size")
    cubemap_size = options.get("cubemap_size", 256)
    coefficients = COEFFICIENTS[command]
    if coefficients.per_texel * 6 * cubemap_size ** 2 > coefficients.per_pixel * width * height:
        raise InputError.for_parameter("cubemap_size", cubemap_size, f"{what}; use a smaller cubemap size")
    raise InputError.for_parameter("size", _Size((width, height)), f"{what}; use a smaller size")


def release_memory() -> None:
    """Hand freed memory back to the system between the stages of a job.

    Collects garbage (arrays kept alive by reference cycles); where Dr.Jit
    is loaded, flushes its allocation cache (Dr.Jit keeps freed blocks for
    re-use, so buffers dropped after the render, numpy views of its memory,
    and the SSR kernels' inputs would otherwise stay resident through
    ``compare``); then :func:`trim_heap`. Imports nothing heavy.
    """
    import gc
    import sys

    gc.collect()
    drjit = sys.modules.get("drjit")
    if drjit is not None:
        drjit.flush_malloc_cache()
    trim_heap()


_LIBC = []


def trim_heap() -> None:
    """Give the C heap's free pages back to the system (glibc ``malloc_trim(0)``; elsewhere nothing).

    glibc serves arrays under its dynamic mmap threshold (up to 32 MiB: a
    1080p image's arrays) from its heaps, one per thread that allocates, and
    keeps their pages once freed; the worker threads of :mod:`ssrtruth.errors`
    and the report leave hundreds of megabytes so. Measured on `run --fast`
    at 1920x1080: peak 2691 MiB without trimming, 2183 MiB trimming every 50 ms.
    A call costs milliseconds; a page given back costs a page fault when used
    again, so call it between stages, not in loops.
    """
    if not _LIBC:
        import ctypes

        try:  # the symbols the process has loaded: glibc's where it runs on glibc
            _LIBC.append(ctypes.CDLL(None).malloc_trim)
        except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to trim
            _LIBC.append(None)
    if _LIBC[0] is not None:
        _LIBC[0](0)
