"""Benchmarks: commands that print figures (never timed tests)."""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path

from .memory import status_kib

__all__ = ["BENCHES", "RUN_STAGES", "bench", "bench_gt", "bench_ssr", "bench_run", "bench_scenes", "bench_raster",
           "rss_bytes", "reset_peak_rss", "peak_rss_bytes", "bench_glossy_truth"]

#: What ``ssrtruth bench WHAT`` measures.
BENCHES = {
    "gt": "G-buffer + truth + cubemap",
    "ssr": "the SSR kernels",
    "run": "the whole `ssrtruth run`",
    "scenes": "a large mesh file (default the conference room of the shared assets)",
    "raster": "the moderngl pipeline's passes",
    "sweep": "a 48-case sweep at 640x360: truth per view, trace + compare per case, 1/2 workers and Ray",
    "path": "seconds per frame of a camera path at 1280x720: truth + G-buffer + trace of screen and view",
}


def bench(what: str, *, scene: str | None = None, size=None, cubemap_size: int = 256, repeat: int = 5) -> int:
    """Run one benchmark of :data:`BENCHES` with its defaults where ``scene``/``size`` are None.

    Defaults: atrium at 1920x1080; ``raster`` times atrium and table-room;
    ``run`` the default bundled scene at 1280x720; ``scenes`` the shared
    assets' conference room.
    """
    if what not in BENCHES:
        raise ValueError(f"bench {what!r}: unknown (choose {', '.join(BENCHES)})")
    _check_count("repeat", repeat)
    if what == "run":
        return bench_run(scene=scene, size=size or (1280, 720), repeat=min(repeat, 3))
    if what == "path":
        from .temporal.job import bench_path

        return bench_path(scene=scene or "atrium", size=size or (1280, 720), frames=min(max(repeat, 3), 10))
    if what == "sweep":
        from .sweep import bench_sweep

        return bench_sweep(scene=scene or "atrium", size=size or (640, 360))
    size = size or (1920, 1080)
    if what == "scenes":
        return bench_scenes(path=scene, size=size)
    if what == "raster":
        return bench_raster(scenes=(scene,) if scene else ("atrium", "table-room"), size=size, frames=repeat)
    if what == "ssr":
        return bench_ssr(scene=scene or "atrium", size=size, repeat=repeat)
    return bench_gt(scene=scene or "atrium", size=size, cubemap_size=cubemap_size, repeat=repeat)


def _check_count(name: str, value) -> None:
    """Refuse a repeat or frame count below 1 (it used to become 1 silently)."""
    import numbers

    from .exceptions import InputError

    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise InputError.for_parameter(name, value, "must be an integer >= 1")


def rss_bytes() -> int:
    """Resident memory now (Linux)."""
    return status_kib("VmRSS") * 1024


def peak_rss_bytes() -> int:
    """Peak resident memory since the last :func:`reset_peak_rss` (Linux)."""
    return status_kib("VmHWM") * 1024


def reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS counter (``echo 5 > /proc/self/clear_refs``)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores"


def bench_gt(*, scene: str = "atrium", size=(1920, 1080), cubemap_size: int = 256, repeat: int = 5) -> int:
    """Time G-buffer + mirror truth + cubemap and print rays/s and peak memory."""
    _check_count("repeat", repeat)
    from . import backend
    from .gt import RenderStats, load_scene, render

    t0 = time.perf_counter()
    loaded = load_scene(scene)
    load_s = time.perf_counter() - t0
    width, height = size
    cache = Path.home() / ".drjit"
    cache_files = len(list(cache.glob("*"))) if cache.is_dir() else 0

    def once():
        stats = RenderStats()
        start = time.perf_counter()
        render(loaded, size=size, cubemap_size=cubemap_size, stats=stats)
        return time.perf_counter() - start, stats

    cold_s, stats = once()
    warm, peaks = [], []
    import drjit as dr

    for _ in range(repeat):
        # Return Dr.Jit's cached blocks to the system, so the peak counts every
        # allocation of the run rather than reusing the previous run's memory.
        dr.flush_malloc_cache()
        reset_peak_rss()
        base = rss_bytes()
        seconds, stats = once()
        warm.append(seconds)
        peaks.append(peak_rss_bytes() - base)
    warm_s = statistics.median(warm)
    traced = stats.primary_rays + stats.mirror_rays + stats.cubemap_rays
    pixels = width * height
    peak = max(peaks)
    print(f"ssrtruth bench gt: scene {loaded.name}, view {loaded.default_view}, {width}x{height}, "
          f"cubemap {cubemap_size}^2 x 6")
    print(f"machine            {_machine()}, variant {backend.variant()}")
    print(f"scene load         {load_s:.3f} s (Dr.Jit kernel cache had {cache_files} files)")
    print(f"cold               {cold_s:.3f} s (first render in this process, kernels compiled or from cache)")
    print(f"warm               {warm_s:.3f} s median of {len(warm)} (min {min(warm):.3f}, max {max(warm):.3f})")
    print(f"  views            {stats.seconds_views:.3f} s, cubemap {stats.seconds_cubemap:.3f} s (last run)")
    print(f"rays               {stats.primary_rays} primary + {stats.mirror_rays} mirror + "
          f"{stats.cubemap_rays} cubemap = {traced} traced, + {stats.shadow_rays} shadow")
    print(f"throughput         {traced / warm_s / 1e6:.1f} Mrays/s traced, "
          f"{(traced + stats.shadow_rays) / warm_s / 1e6:.1f} Mrays/s with shadow rays")
    print(f"peak memory        {peak / 2**20:.0f} MiB above the loaded scene = {peak / pixels:.0f} bytes/pixel")
    print(f"targets            warm <= 0.5 s: {'met' if warm_s <= 0.5 else 'MISSED'}; "
          f"<= 300 bytes/pixel: {'met' if peak / pixels <= 300 else 'MISSED'}")
    bench_glossy_truth(repeat=min(repeat, 3))
    return 0


#: The glossy truth's benchmark (issue 14): scene, size, lobe sample counts, and the throughput target.
GLOSSY_BENCH = {"scene": "glossy-strips", "size": (1280, 720), "samples": (16, 32, 64), "target_mrays": 20.0}


def bench_glossy_truth(*, scene: str | None = None, size=None, samples=None, repeat: int = 3) -> dict:
    """Time the glossy truth (the lobe integral after the G-buffer) and print rays/s per lobe sample count.

    Rays are counted as :func:`bench_gt` counts them: each lobe ray traced plus, per lobe ray that hit, its
    shading rays (one shadow ray per delta light, and per light sample one per non-delta emitter plus one
    BSDF ray). Seconds are the lobe integral's alone (``RenderStats.seconds_glossy``, median of
    ``repeat`` after a first run that compiles the kernel). Returns ``{N: (seconds, Mrays/s)}``.
    """
    from .gt import RenderStats, load_scene, render_views

    scene = scene or GLOSSY_BENCH["scene"]
    size = size or GLOSSY_BENCH["size"]
    samples = samples or GLOSSY_BENCH["samples"]
    loaded = load_scene(scene)
    figures = {}
    print(f"glossy truth       scene {loaded.name}, view {loaded.default_view}, {size[0]}x{size[1]}")
    for count in samples:
        times = []
        for _ in range(repeat + 1):  # the first compiles (or loads) the kernel: not timed
            stats = RenderStats()
            render_views(loaded, size=size, stats=stats, glossy_samples=count)
            times.append(stats.seconds_glossy)
        seconds = statistics.median(times[1:])
        rays = stats.glossy_rays + stats.glossy_shadow_rays
        figures[count] = (seconds, rays / seconds / 1e6)
        print(f"  {count:4d} samples    {seconds:.3f} s median of {repeat}, {stats.glossy_pixels} rough pixels, "
              f"{stats.glossy_rays} lobe + {stats.glossy_shadow_rays} shadow rays = {figures[count][1]:.1f} Mrays/s")
    first, last = samples[0], samples[-1]
    ratio = figures[last][0] / figures[first][0]
    target = GLOSSY_BENCH["target_mrays"]
    print(f"  linearity        time({last}) / time({first}) = {ratio:.2f} (linear: {last / first:.2f})")
    print(f"  target           >= {target:.0f} Mrays/s at {last} samples: "
          f"{'met' if figures[last][1] >= target else 'MISSED'}")
    return figures


def _reason_shares(trace, rays) -> str:
    """``hit 0.412, budget 0.000, ...``: the share of ``rays`` (a mask) ended by
    each :class:`~ssrtruth.vocabulary.EndReason`, in code order."""
    import numpy as np

    from .vocabulary import EndReason

    counts = np.bincount(trace.end_reason[rays], minlength=len(EndReason))
    total = max(1, int(rays.sum()))
    return ", ".join(f"{reason.name.lower()} {counts[reason] / total:.3f}"
                     for reason in EndReason if reason != EndReason.NOT_TRACED)


#: Each method's main cost parameter and the values ``bench ssr`` sweeps for its
#: error-versus-cost table (None: the default).
COST_SWEEPS = {
    "screen": ("max_steps", (64, 128, 256, 512, None)),
    "view": ("view_step", (0.2, 0.1, 0.05, None)),
    "dda": ("stride", (8.0, 4.0, 2.0, 1.0)),
    "hiz": ("max_steps", (32, 64, 128, None)),
    "linear": ("linear_steps", (8, 16, 32, 64)),
}


def _shares(gbuffer, truth, result) -> tuple[float | None, float]:
    """(correct share of visible pixels, wrong share of reflective pixels) of a trace."""
    import numpy as np

    from .categories import Category
    from .classes import Outcome, classify

    classes = classify(gbuffer, truth, result)
    reflective = gbuffer.reflective
    visible = reflective & (classes.category == Category.VISIBLE)
    correct = float(np.mean(classes.outcome[visible] == Outcome.CORRECT)) if visible.any() else None
    wrong = float(np.mean(classes.outcome[reflective] == Outcome.WRONG)) if reflective.any() else 0.0
    return correct, wrong


def bench_ssr(*, scene: str = "atrium", size=(1920, 1080), repeat: int = 5) -> int:
    """Time the SSR kernels on a scene's default view and score them; print step statistics,
    the share of rays each :class:`~ssrtruth.vocabulary.EndReason` ended, the correct share of
    visible pixels and the wrong share of reflective pixels per method, an error-versus-cost
    table over each method's main parameter (:data:`COST_SWEEPS`), and the methods issue's
    targets (``hiz`` >= 4x fewer steps per ray than ``screen`` at a correct share within 1
    point; ``dda`` within 10 % of ``screen``'s steps at equal correctness).

    The last part times the ``screen`` march at three sizes with the old fixed
    budget of 512 steps and the default ``max(W, H)`` (the thesis's), which
    grows with the screen; the budget share shows where 512 binds.
    """
    _check_count("repeat", repeat)
    import dataclasses

    import numpy as np

    from . import backend
    from .gt import load_scene, render_views
    from .ssr import trace
    from .ssr_params import SSRParams
    from .vocabulary import EndReason, METHODS

    loaded = load_scene(scene)
    width, height = size
    gbuffer, truth = render_views(loaded, size=size)
    reflective = gbuffer.reflective
    rays = int(reflective.sum())
    print(f"ssrtruth bench ssr: scene {loaded.name}, view {loaded.default_view}, {width}x{height}, "
          f"{rays} reflective pixels (rays), default budget max(W, H) = {max(width, height)} steps")
    print(f"machine            {_machine()}, variant {backend.variant()}")
    warm_times, scored = {}, {}
    for method in METHODS:
        start = time.perf_counter()
        result = trace(gbuffer, method=method)
        cold = time.perf_counter() - start
        runs = [trace(gbuffer, method=method).seconds for _ in range(repeat)]
        warm = statistics.median(runs)
        warm_times[method] = warm
        steps = result.steps[reflective]
        correct, wrong = _shares(gbuffer, truth, result)
        scored[method] = (float(steps.mean()), correct, wrong)
        print(f"{method:7s} warm {warm:.3f} s (cold {cold:.3f} s incl. checks and compile), "
              f"hits {result.hit[reflective].mean():.3f} of rays")
        print(f"        steps/ray mean {steps.mean():.1f}, p50 {np.percentile(steps, 50):.0f}, "
              f"p99 {np.percentile(steps, 99):.0f}, max {steps.max()} "
              f"(march {result.march_steps[reflective].mean():.1f} + "
              f"refine {result.refine_steps[reflective].mean():.1f})")
        print(f"        ended by   {_reason_shares(result, reflective)} (share of rays)")
        print(f"        correct {_share_text(correct)} of visible, wrong {wrong:.4f} of reflective")
        print(f"        {steps.sum() / warm / 1e9:.3f} G steps/s")
    if {"screen", "view"} <= set(warm_times):
        ratio = warm_times["view"] / warm_times["screen"]
        print(f"view/screen time   {ratio:.2f}x (the thesis measured screen-space sampling 2.1-2.5x faster)")
    print("error versus cost  each method's main parameter swept: steps per ray (mean), correct share of "
          "visible, wrong share of reflective, warm seconds")
    defaults = SSRParams()
    for method, (parameter, values) in COST_SWEEPS.items():
        if method not in METHODS:
            continue
        for value in values:
            params = dataclasses.replace(defaults, **{parameter: value})
            result = trace(gbuffer, method=method, params=params)
            seconds = statistics.median([trace(gbuffer, method=method, params=params).seconds
                                         for _ in range(min(repeat, 2))])
            correct, wrong = _shares(gbuffer, truth, result)
            shown = "default" if value is None else value
            print(f"  {method:7s} {parameter} {str(shown):<8s} {result.steps[reflective].mean():8.1f} steps, "
                  f"correct {_share_text(correct)}, wrong {wrong:.4f}, {seconds:.3f} s")
    _print_method_targets(scored)
    print("screen scaling     time per pixel relative to 1280x720, the old fixed budget of 512 steps against "
          "the default max(W, H) (the thesis's); budget: share of rays it ended")
    budgets = (("512 (old fixed)", 512), ("max(W,H) (default)", None))  # label, SSRParams.max_steps
    base = {}
    for scaled in ((1280, 720), (1920, 1080), (3840, 2160)):
        g, _ = render_views(loaded, size=scaled)
        for row, (label, max_steps) in enumerate(budgets):
            params = SSRParams(max_steps=max_steps)
            result = trace(g, method="screen", params=params)
            seconds = statistics.median([trace(g, method="screen", params=params).seconds
                                         for _ in range(min(repeat, 3))])
            per_pixel = seconds / (scaled[0] * scaled[1])
            base.setdefault(label, per_pixel)
            ended = float(np.mean(result.end_reason[g.reflective] == EndReason.BUDGET))
            size_label = f"{scaled[0]}x{scaled[1]}" if row == 0 else ""
            print(f"  {size_label:<10s} {label:<19s} {seconds:7.3f} s, {per_pixel / base[label]:.2f}x per pixel, "
                  f"budget {ended:.3f} ({result.params.max_steps} steps)")
        del g
    return 0


def _share_text(share: float | None) -> str:
    return "n/a" if share is None else f"{share:.4f}"


def _print_method_targets(scored: dict) -> None:
    """The methods issue's targets against ``screen``, met or MISSED, from (steps, correct, wrong) per method."""
    if "screen" not in scored:
        return
    steps, correct, _ = scored["screen"]
    if "hiz" in scored and correct is not None and scored["hiz"][1] is not None:
        ratio = steps / max(scored["hiz"][0], 1e-9)
        gap = (correct - scored["hiz"][1]) * 100
        met = ratio >= 4 and gap <= 1
        print(f"target hiz         {ratio:.1f}x fewer steps per ray than screen, correct share {gap:+.2f} points "
              f"below: {'met' if met else 'MISSED'} (>= 4x at <= 1 point)")
    if "dda" in scored and correct is not None and scored["dda"][1] is not None:
        change = (scored["dda"][0] / steps - 1) * 100
        gap = (correct - scored["dda"][1]) * 100
        met = abs(change) <= 10 and gap <= 0.1
        print(f"target dda         {change:+.1f} % steps per ray against screen, correct share {gap:+.2f} points "
              f"below: {'met' if met else 'MISSED'} (within 10 % at equal correctness, 0.1 point)")


#: The stages of ``ssrtruth run`` that :func:`bench_run` times: (label, module, function,
#: depth in the printed tree, how a call's label is made more precise). Each is timed where
#: :func:`ssrtruth.jobs.run` calls it (the jobs import these functions when they run, so a
#: wrapper put on the module attribute sees every call), inclusive of what it calls. Labels
#: ending in ``*`` are called both before the comparison and inside it (also counted there);
#: ``EXR``/``PNG`` writes are inside the writing stages.
RUN_STAGES = (
    ("load scene and view", "ssrtruth.jobs", "load_view", 0, None),
    ("render (Mitsuba)", "ssrtruth.gt", "render", 0, None),
    ("write ground truth", "ssrtruth.outputs", "write_ground_truth", 0, None),
    ("capture billboards", "ssrtruth.gt.billboards", "capture_billboards", 0, None),
    ("fallback layers *", "ssrtruth.fallback", "fallback_layers", 0, None),
    ("billboard lookup *", "ssrtruth.fallback", "bbr_fallback", 0, None),
    ("trace", "ssrtruth.ssr", "trace", 0, "method"),
    ("resolve variants *", "ssrtruth.fallback", "resolve_variants", 0, None),
    ("write trace", "ssrtruth.outputs", "write_trace", 0, "trace"),
    ("build report", "ssrtruth.report", "build_report", 0, None),
    ("compare", "ssrtruth.errors", "compare", 1, "trace"),
    ("SSIM + FLIP", "ssrtruth.errors", "_composite_metrics", 2, None),  # PSNR: in each estimate (compare)
    ("write report", "ssrtruth.outputs", "write_report", 0, None),
    ("figures + page", "ssrtruth.report", "write_pages", 1, None),
    ("EXR writes (all)", "ssrtruth.exr", "write_exr", 0, None),
    ("PNG writes (all)", "ssrtruth.images", "save_png", 0, None),
)


def _call_label(label: str, how, args, kwargs) -> str:
    """``trace screen``: the stage's label with the SSR method of the call, where it has one."""
    if how == "method":
        return f"{label} {kwargs.get('method', args[1] if len(args) > 1 else 'screen')}"
    if how == "trace":
        trace = next((a for a in args if hasattr(a, "method") and hasattr(a, "end_reason")), None)
        return f"{label} {trace.method}" if trace is not None else label
    return label


def _timed_stages(stages=RUN_STAGES):
    """A context manager that times every call of ``stages`` (wall seconds, inclusive).

    Yields a dict ``label -> [seconds, calls, depth, cpu seconds]`` filled as the calls end, in
    the order they first began (cpu: of the whole process, every thread, meanwhile).
    """
    import contextlib
    import functools
    import importlib
    import threading

    @contextlib.contextmanager
    def timing():
        seconds, lock, patched = {}, threading.Lock(), []

        def wrap(function, label, depth, how):
            @functools.wraps(function)
            def timed(*args, **kwargs):
                name = _call_label(label, how, args, kwargs)
                with lock:
                    seconds.setdefault(name, [0.0, 0, depth, 0.0])
                start, cpu = time.perf_counter(), time.process_time()
                try:
                    return function(*args, **kwargs)
                finally:
                    with lock:
                        entry = seconds[name]
                        entry[0] += time.perf_counter() - start
                        entry[1] += 1
                        entry[3] += time.process_time() - cpu
            return timed

        try:
            for label, module_name, function_name, depth, how in stages:
                module = importlib.import_module(module_name)
                original = getattr(module, function_name, None)
                if original is None:  # a stage the code no longer has: not timed
                    continue
                patched.append((module, function_name, original))
                setattr(module, function_name, wrap(original, label, depth, how))
            yield seconds
        finally:
            for module, function_name, original in reversed(patched):
                setattr(module, function_name, original)

    return timing()


def bench_run(*, scene: str | None = None, size=(1280, 720), repeat: int = 2) -> int:
    """Time `ssrtruth run` (render, trace both methods, compare, report) and `compare` alone,
    and print where a warm run's time goes, stage by stage (:data:`RUN_STAGES`), with all
    metrics and with ``--fast`` (no SSIM, no FLIP), against the target of 5 s warm."""
    _check_count("repeat", repeat)
    import subprocess
    import sys
    import tempfile

    from .jobs import compare_directory, run

    width, height = size
    with tempfile.TemporaryDirectory() as folder:
        # Cold: a fresh process, as a user's first command (imports, scene load,
        # kernels from Dr.Jit's disk cache or compiled).
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "ssrtruth", "run", *([scene] if scene else []), "--size",
                        f"{width}x{height}", "-q", "-o", f"{folder}/cold"], check=True, capture_output=True)
        cold = time.perf_counter() - start
        run(scene, size=size, output=f"{folder}/warm")  # warm-up in this process
        timings, stages = {}, {}
        for label, perceptual in (("full", True), ("fast", False)):
            runs, compares = [], []
            for _ in range(repeat):
                start = time.perf_counter()
                run(scene, size=size, output=f"{folder}/warm", perceptual=perceptual)
                runs.append(time.perf_counter() - start)
                start = time.perf_counter()
                compare_directory(f"{folder}/warm", perceptual=perceptual)
                compares.append(time.perf_counter() - start)
            with _timed_stages() as seconds:  # one more run, timed by stage
                start = time.perf_counter()
                run(scene, size=size, output=f"{folder}/warm", perceptual=perceptual)
                total = time.perf_counter() - start
            timings[label] = (statistics.median(runs), statistics.median(compares))
            stages[label] = (total, dict(seconds))
    print(f"ssrtruth bench run: scene {scene or 'default'}, {width}x{height}, methods screen and view")
    print(f"machine            {_machine()}, load average {_load_average()}")
    print(f"run cold           {cold:.2f} s (new process)   target <= 20 s: {'met' if cold <= 20 else 'MISSED'}")
    for label, (run_s, compare_s) in timings.items():
        what = "all metrics" if label == "full" else "--fast: no SSIM, no FLIP"
        print(f"run warm ({label})  {run_s:.2f} s median of {repeat}, compare alone {compare_s:.2f} s ({what})   "
              f"target <= 5 s: {'met' if run_s <= 5 else 'MISSED'}")
    for label, (total, seconds) in stages.items():
        print(f"where the time goes, one warm run ({label}): {total:.2f} s; each stage inclusive of the ones "
              f"indented under it; wall, share of the run, CPU of every thread meanwhile, calls")
        for name, (spent, calls, depth, cpu) in seconds.items():
            print(f"  {'  ' * depth}{name:<{34 - 2 * depth}s} {spent:6.2f} s {100 * spent / total:5.1f} %  "
                  f"cpu {cpu:6.2f} s  ({calls})")
        top = sum(spent for name, (spent, _, depth, _) in seconds.items()
                  if depth == 0 and not name.startswith(("EXR", "PNG")) and not name.endswith("*"))
        print(f"  {'other (checks, logging, publish)':<34s} {total - top:6.2f} s")
        print("  (* also inside compare; EXR and PNG writes are inside the write stages)")
    full_run, fast_run = timings["full"][0], timings["fast"][0]
    print(_verdict(full_run, fast_run, stages["full"][1]))
    return 0


def _load_average() -> str:
    try:
        return " ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "unknown"


def _verdict(full_run: float, fast_run: float, seconds: dict) -> str:
    """The line on the 5 s target: met, or MISSED with the stage that keeps it out of reach."""
    if full_run <= 5:
        return f"target             <= 5 s warm with all metrics: met ({full_run:.2f} s)"
    perceptual = sum(v[0] for k, v in seconds.items() if k.startswith("SSIM + FLIP"))
    biggest = max(((k, v[0]) for k, v in seconds.items()
                   if v[2] == 0 and not k.startswith(("EXR", "PNG")) and not k.endswith("*")),
                  key=lambda item: item[1], default=("nothing", 0.0))
    return (f"target             <= 5 s warm with all metrics: MISSED ({full_run:.2f} s); the image metrics "
            f"(FLIP, SSIM) alone take {perceptual:.2f} s, the largest stage is {biggest[0]} ({biggest[1]:.2f} s); "
            f"--fast: {'met' if fast_run <= 5 else 'MISSED'} ({fast_run:.2f} s)")


def bench_scenes(*, path: str | None = None, size=(1920, 1080)) -> int:
    """Load time, acceleration-structure build and `ssrtruth run` on a large mesh file."""
    import tempfile

    import drjit as dr

    from .gt import load_scene, render_views
    from .jobs import run

    path = path or str(Path(__file__).resolve().parents[2].parent / "shared" / "assets" / "conference" /
                       "conference.ply")
    if not Path(path).is_file():
        print(f"ssrtruth bench scenes: {path} not found (pass --scene PATH)")
        return 2
    reset_peak_rss()
    base = rss_bytes()
    start = time.perf_counter()
    scene = load_scene(path, mirror_floor=True)  # parse, build mi.Mesh shapes, Mitsuba/Embree BVH
    load = time.perf_counter() - start
    triangles = sum(int(s.face_count()) for s in scene.mitsuba.shapes() if hasattr(s, "face_count"))
    start = time.perf_counter()
    render_views(scene, size=(64, 36))  # first trace: kernels and any lazy acceleration-structure work
    dr.sync_thread()
    first = time.perf_counter() - start
    width, height = size
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        run(path, size=size, output=folder, mirror_floor=True)
        seconds = time.perf_counter() - start
    peak = peak_rss_bytes() - base
    print(f"ssrtruth bench scenes: {Path(path).name}, {triangles} triangles")
    print(f"machine            {_machine()}")
    print(f"load + BVH         {load:.2f} s (parse, meshes, Mitsuba scene with its acceleration structure)")
    print(f"first trace        {first:.2f} s (64x36, kernels compiled or cached)")
    print(f"ssrtruth run       {seconds:.2f} s at {width}x{height} (render, both methods, compare, report)")
    print(f"peak memory        {peak / 2**20:.0f} MiB above the start")
    return 0


def bench_raster(*, scenes=("atrium", "table-room"), size=(1920, 1080), frames: int = 5) -> int:
    """Frame time by pass of the moderngl pipeline, screen vs view, and the GLSL
    SSR pass next to the Dr.Jit kernel on the same (rasterized) G-buffer."""
    _check_count("frames", frames)
    from . import backend
    from .gt import load_scene, render_cubemap
    from .raster import create_context
    from .raster.pipeline import pipeline
    from .ssr import trace
    from .vocabulary import METHODS

    methods = [name for name, method in METHODS.items() if method.glsl_shader]
    backend.init()
    ctx = create_context()
    print(f"machine: {_machine()}; Dr.Jit variant {backend.variant()}")
    for name in scenes:
        loaded = load_scene(name)
        cubemap = render_cubemap(loaded, resolution=128)
        result = pipeline(loaded, None, size, methods=methods, frames=frames, cubemap=cubemap, ctx=ctx)
        summary = result.summary()
        print(f"\n{name} {size[0]}x{size[1]}, {frames} frames; renderer: {result.renderer}; timed with {result.clock}")
        print(f"  {'pass':<18}{'median ms':>11}{'p90 ms':>10}")
        for pass_name, figures in summary["passes"].items():
            print(f"  {pass_name:<18}{figures['median_ms']:>11.1f}{figures['p90_ms']:>10.1f}")
        for method, figures in summary["frames"].items():
            print(f"  frame ({method}): {figures['frame_ms']:.1f} ms, {figures['fps']:.2f} fps")
        print(f"  shadow maps: {result.shadow_map_ms:.1f} ms, once per scene (static lights; not in the frame time)")
        passes = summary["passes"]
        if {"screen", "view"} <= set(methods):
            screen, view = passes["ssr-screen"]["median_ms"], passes["ssr-view"]["median_ms"]
            print(f"  SSR pass view / screen: {view / screen:.2f}x (the thesis measured screen 2.1-2.5x faster)")
        gbuffer = result.gbuffer
        for method in methods:
            trace(gbuffer, method=method)  # compile
            seconds = statistics.median(trace(gbuffer, method=method).seconds for _ in range(3))
            glsl = passes[f"ssr-{method}"]["median_ms"]
            steps = result.traces[method].steps[gbuffer.reflective].mean()
            print(f"  {method}: GLSL pass {glsl:.1f} ms, Dr.Jit kernel {seconds * 1e3:.1f} ms on the same G-buffer "
                  f"({steps:.1f} steps per reflective pixel)")
    ctx.release()
    return 0
