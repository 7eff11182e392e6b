"""Measure the peak memory of every command and fit the model :mod:`ssrtruth.memory` uses.

Usage::

    python tools/measure_memory.py                       # default sizes, every command
    python tools/measure_memory.py --sizes 320x180,1280x720 --commands run,run-fast
    python tools/measure_memory.py --max-pixels 8.3e6     # allow 3840x2160 (run --fast only, see below)

Each case is a fresh ``python -m ssrtruth ...`` subprocess on the default
bundled scene; its peak resident set size is the ``ru_maxrss`` that
``os.wait4`` returns for that one child (Linux: kibibytes). ``render`` runs
first at each size into a scratch directory; ``trace`` and ``compare`` read
that directory (``trace`` once per method, as ``run`` does); ``run`` and ``run
--fast`` render again into their own directories.

For each command the tool fits ``peak = base + bytes_per_pixel * pixels`` by
least squares over the sizes measured, and prints the table, the fit, the
largest relative residual and the GB per megapixel at the largest size (the
issue's target: ``run`` at <= 1.2 GB/MP, peak over pixels). The cubemap term
(``6 N^2`` texels) is measured once, with ``--cubemap-sizes``, at the
smallest image size. Copy the fitted numbers into ``src/ssrtruth/memory.py``
(``COEFFICIENTS``) with the provenance line the tool prints.

``--samples`` (default 16) only shortens the Monte Carlo shading: the samples
run in one symbolic Dr.Jit loop, so the peak does not depend on them (the tool
checks one case at the default 256 with ``--check-samples``).

``--glossy`` measures what the glossy truth adds (``Coefficients.glossy_pixel``):
``render`` and ``run`` of the bundled ``glossy-strips`` scene at each size,
once as it is (its floor's six rough strips: the glossy truth at its default
64 lobe samples) and once with those strips made perfect mirrors (``--mirror
'strip-*'``: the same geometry, the mirror truth only), and fits the difference
per pixel of the image.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ssrtruth.cli import parse_size

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SIZES = "320x180,640x360,1280x720,1920x1080,2560x1440"
COMMANDS = ("render", "trace", "compare", "compare-fast", "run", "run-fast")


def measure(argv: list[str]) -> tuple[int, float, int]:
    """Run ``python -m ssrtruth ARGV`` in a fresh process: (peak RSS bytes, seconds, exit status)."""
    t0 = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-m", "ssrtruth", *argv, "-q"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, cwd=ROOT)
    # wait4 gives this child's own rusage (RUSAGE_CHILDREN would keep the largest child so far).
    _, status, usage = os.wait4(process.pid, 0)
    seconds = time.perf_counter() - t0
    code = os.waitstatus_to_exitcode(status)
    stderr = process.stderr.read().decode(errors="replace")
    process.stderr.close()
    process.returncode = code
    if code != 0:
        print(f"  ! {' '.join(argv)} exited {code}: {stderr.strip().splitlines()[-1:] or ''}", file=sys.stderr)
    return usage.ru_maxrss * 1024, seconds, code


def fit(points: list[tuple[int, int]]) -> tuple[float, float]:
    """``peak = base + per_pixel * pixels`` over (pixels, peak) points, least squares on the
    *relative* residuals (weights 1 / peak^2): the small sizes, where the base dominates, count as
    much as the large ones (a plain fit leaves them tens of percent off when the growth is not
    quite linear)."""
    if len(points) == 1:
        return float(points[0][1]), 0.0
    weights = [1.0 / v ** 2 for _, v in points]
    sw = sum(weights)
    mx = sum(w * p for w, (p, _) in zip(weights, points)) / sw
    my = sum(w * v for w, (_, v) in zip(weights, points)) / sw
    sxx = sum(w * (p - mx) ** 2 for w, (p, _) in zip(weights, points))
    sxy = sum(w * (p - mx) * (v - my) for w, (p, v) in zip(weights, points))
    slope = sxy / sxx if sxx else 0.0
    return my - slope * mx, slope


def _versions() -> str:
    from importlib.metadata import version

    parts = []
    for name in ("ssrtruth", "mitsuba", "drjit", "numpy", "OpenEXR"):
        try:
            parts.append(f"{name} {version(name)}")
        except Exception:
            parts.append(f"{name} ?")
    return ", ".join(parts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default=DEFAULT_SIZES, help=f"comma-separated WxH (default {DEFAULT_SIZES})")
    parser.add_argument("--commands", default=",".join(COMMANDS), help="comma-separated subset of "
                        f"{', '.join(COMMANDS)} (default all)")
    parser.add_argument("--samples", type=int, default=16, help="Monte Carlo samples (default 16; see above)")
    parser.add_argument("--cubemap-sizes", default="", help="comma-separated cubemap sizes measured with "
                        "`render` at the smallest size (default none)")
    parser.add_argument("--max-pixels", type=float, default=4.0e6,
                        help="skip sizes above this many pixels (default 4e6: keeps the largest case under "
                             "~12 GB on the measured code)")
    parser.add_argument("--check-samples", action="store_true", help="also run `render` at the smallest size "
                        "with the default 256 samples, to show the peak does not depend on them")
    parser.add_argument("--glossy", action="store_true", help="also measure the glossy truth's memory (render and "
                        "run of glossy-strips with and without its rough strips; see above)")
    parser.add_argument("--keep", help="keep the scratch directories under this folder")
    args = parser.parse_args(argv)

    sizes = [parse_size(s) for s in args.sizes.split(",") if s]
    sizes = [s for s in sizes if s[0] * s[1] <= args.max_pixels]
    commands = [c for c in args.commands.split(",") if c]
    unknown = set(commands) - set(COMMANDS)
    if unknown:
        parser.error(f"unknown command(s) {', '.join(sorted(unknown))}")
    scratch = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="ssrtruth-memory-"))
    scratch.mkdir(parents=True, exist_ok=True)
    samples = ["--samples", str(args.samples)]
    results: dict[str, list[tuple[int, int, int, float]]] = {c: [] for c in commands}
    glossy_results: dict[str, list[tuple[int, int]]] = {"render": [], "run": []}
    print(f"# {_versions()}; {platform.node()}, {os.cpu_count()} cores; {datetime.date.today()}")
    print(f"{'command':<13} {'size':>10} {'MP':>6} {'peak MiB':>9} {'GB/MP':>6} {'s':>6}")
    try:
        for w, h in sizes:
            size = f"{w}x{h}"
            pixels = w * h
            rendered = scratch / f"render-{size}"
            need_render = any(c in commands for c in ("render", "trace", "compare", "compare-fast"))

            def row(command, argv):
                peak, seconds, code = measure(argv)
                if code == 0:
                    results[command].append((w, h, peak, seconds))
                print(f"{command:<13} {size:>10} {pixels / 1e6:>6.2f} {peak / 2**20:>9.0f} "
                      f"{peak / pixels * 1e6 / 1e9:>6.2f} {seconds:>6.1f}" + ("" if code == 0 else "  FAILED"),
                      flush=True)

            if need_render:
                rendered.mkdir(exist_ok=True)
                if "render" in commands:
                    row("render", ["render", "--size", size, *samples, "-o", str(rendered)])
                else:
                    measure(["render", "--size", size, *samples, "-o", str(rendered)])
                for method in ("screen", "view"):
                    if "trace" in commands and method == "screen":
                        row("trace", ["trace", str(rendered), "--method", method])
                    else:
                        measure(["trace", str(rendered), "--method", method])
                if "compare" in commands:
                    row("compare", ["compare", str(rendered)])
                if "compare-fast" in commands:
                    row("compare-fast", ["compare", str(rendered), "--fast"])
            for command, extra in (("run", []), ("run-fast", ["--fast"])):
                if command in commands:
                    out = scratch / f"{command}-{size}"
                    out.mkdir(exist_ok=True)
                    row(command, ["run", "--size", size, *samples, *extra, "-o", str(out)])
                    if not args.keep:
                        shutil.rmtree(out, ignore_errors=True)
            if not args.keep:
                shutil.rmtree(rendered, ignore_errors=True)
            if args.glossy:
                for command in ("render", "run"):
                    peaks = []
                    for extra in ([], ["--mirror", "strip-*"]):
                        out = scratch / f"glossy-{command}-{size}{'-mirror' if extra else ''}"
                        out.mkdir(exist_ok=True)
                        peak, seconds, code = measure([command, "glossy-strips", "--size", size, *samples, *extra,
                                                       "-o", str(out)])
                        peaks.append(peak if code == 0 else None)
                        if not args.keep:
                            shutil.rmtree(out, ignore_errors=True)
                    if None not in peaks:
                        glossy_results[command].append((pixels, peaks[0] - peaks[1]))
                        print(f"{command + ' glossy':<13} {size:>10} {pixels / 1e6:>6.2f} {peaks[0] / 2**20:>9.0f} "
                              f"(mirror strips {peaks[1] / 2**20:.0f} MiB: the glossy truth adds "
                              f"{(peaks[0] - peaks[1]) / 2**20:.0f} MiB)", flush=True)

        w0, h0 = sizes[0]
        cube_points = []
        for n in [int(c) for c in args.cubemap_sizes.split(",") if c]:
            out = scratch / f"cube-{n}"
            out.mkdir(exist_ok=True)
            peak, seconds, code = measure(["render", "--size", f"{w0}x{h0}", *samples, "--cubemap-size", str(n),
                                           "-o", str(out)])
            cube_points.append((6 * n * n, peak))
            print(f"render cube {n:>4} at {w0}x{h0}: {peak / 2**20:.0f} MiB, {seconds:.1f} s")
        if args.check_samples:
            out = scratch / "samples-256"
            out.mkdir(exist_ok=True)
            peak, seconds, _ = measure(["render", "--size", f"{w0}x{h0}", "-o", str(out)])
            print(f"render at {w0}x{h0} with 256 samples: {peak / 2**20:.0f} MiB, {seconds:.1f} s")
    finally:
        if not args.keep:
            shutil.rmtree(scratch, ignore_errors=True)

    print("\n# fit: peak = base + bytes_per_pixel * pixels")
    print(f"{'command':<13} {'base MiB':>9} {'B/pixel':>8} {'max resid':>9} {'GB/MP at largest':>17}")
    for command, rows in results.items():
        if not rows:
            continue
        points = [(w * h, peak) for w, h, peak, _ in rows]
        base, slope = fit(points)
        resid = max(abs(base + slope * p - v) / v for p, v in points)
        w, h, peak, _ = max(rows, key=lambda r: r[0] * r[1])
        print(f"{command:<13} {base / 2**20:>9.0f} {slope:>8.0f} {resid:>8.1%} {peak / (w * h) * 1e6 / 1e9:>17.2f}")
    for command, points in glossy_results.items():
        if len(points) >= 2:
            base, slope = fit(points)
            largest = max(points)
            print(f"glossy truth, {command}: {base / 2**20:.0f} MiB + {slope:.0f} bytes per pixel (largest size "
                  f"{largest[1] / largest[0]:.0f} B/px); Coefficients.glossy_pixel")
    if len(cube_points) >= 2:
        base, slope = fit(cube_points)
        print(f"cubemap term: {slope:.0f} bytes per cubemap texel (6 N^2), at {w0}x{h0}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
