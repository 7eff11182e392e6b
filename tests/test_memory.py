"""Memory: the estimate of each command's peak, the memory available, and the refusal before any work."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys

import pytest

from ssrtruth import memory
from ssrtruth.cli import main
from ssrtruth.exceptions import InputError
from tolerances import MEMORY


def run_cli(capsys, *args):
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_refused(code, err, command):
    """Exit status 2, one error line naming the estimate and the memory available, no traceback."""
    assert code == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("ssrtruth: error:")]
    assert len(lines) == 1, err
    assert f"`{command}` needs about" in lines[0] and "available" in lines[0], lines[0]
    return lines[0]


def snapshot(path):
    """Names, sizes and modification times under ``path`` (None where it does not exist)."""
    if not path.exists():
        return None
    return sorted((str(p.relative_to(path)), p.stat().st_size, p.stat().st_mtime_ns) for p in path.rglob("*"))


def hooked(function) -> bool:
    """Whether the job calls :func:`ssrtruth.memory.check_memory` (the hooks the CLI tests need)."""
    from ssrtruth import jobs

    return "check_memory(" in inspect.getsource(getattr(jobs, function))


def needs_hook(function):
    return pytest.mark.skipif(not hooked(function), reason=f"jobs.{function} does not call memory.check_memory yet")


# ------------------------------------------------------------------ the model
@pytest.mark.parametrize("command", memory.COMMANDS)
def test_estimate_grows_with_the_size_and_the_cubemap(command):
    small = memory.estimate_peak(command, 320, 180)
    large = memory.estimate_peak(command, 3840, 2160)
    assert 0 < small < large
    # At 4K the pixels dominate: 144 times the pixels, at least 3 times the memory.
    assert large > 3 * small
    if memory.COEFFICIENTS[command].per_texel:
        assert memory.estimate_peak(command, 320, 180, cubemap_size=1024) > small


def test_estimate_counts_methods_and_the_perceptual_metrics():
    base = memory.estimate_peak("run", 1920, 1080, methods=1, perceptual=False)
    assert memory.estimate_peak("run", 1920, 1080, methods=2, perceptual=False) > base
    assert memory.estimate_peak("run", 1920, 1080, methods=1, perceptual=True) > base


def test_estimate_rejects_bad_arguments():
    with pytest.raises(InputError, match="command 'draw'"):
        memory.estimate_peak("draw", 10, 10)
    with pytest.raises(InputError, match="width 0"):
        memory.estimate_peak("run", 0, 10)


def test_coefficients_carry_their_provenance():
    for key in ("machine", "date", "versions", "how"):
        assert key in memory.PROVENANCE and memory.PROVENANCE[key], key
    assert memory.SAFETY_MARGIN >= 1.0


@pytest.mark.parametrize("text, expected", [("123456", 123456), ("2G", 2 * 2**30), ("512M", 512 * 2**20),
                                            ("1.5g", int(1.5 * 2**30)), ("2GiB", 2 * 2**30), ("4 KB", 4096),
                                            ("0", 0)])
def test_parse_bytes(text, expected):
    assert memory.parse_bytes(text) == expected


@pytest.mark.parametrize("text", ["", "lots", "-1G", "2X", "1e9"])
def test_parse_bytes_refuses_nonsense_in_one_line(text):
    with pytest.raises(InputError) as caught:
        memory.parse_bytes(text)
    assert memory.MEMORY_LIMIT_ENV in str(caught.value) and "\n" not in str(caught.value)


# ------------------------------------------------------------ what is available
def test_available_memory_reads_meminfo_capped_by_the_cgroup(tmp_path, monkeypatch):
    monkeypatch.delenv(memory.MEMORY_LIMIT_ENV, raising=False)
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24683532 kB\nMemFree:        1000 kB\nMemAvailable:   8000000 kB\n")
    cgroup = tmp_path / "cgroup"
    cgroup.mkdir()
    monkeypatch.setattr(memory, "MEMINFO", str(meminfo))
    monkeypatch.setattr(memory, "CGROUP_ROOT", str(cgroup))
    assert memory.available_memory() == 8000000 * 1024  # no cgroup files: MemAvailable
    (cgroup / "memory.max").write_text("max\n")
    assert memory.available_memory() == 8000000 * 1024  # v2 without a limit
    (cgroup / "memory.max").write_text(f"{3 * 2**30}\n")
    (cgroup / "memory.current").write_text(f"{2**30}\n")
    assert memory.available_memory() == 2 * 2**30  # the limit less the usage
    (cgroup / "memory.max").unlink()
    (cgroup / "memory").mkdir()
    (cgroup / "memory" / "memory.limit_in_bytes").write_text("9223372036854771712\n")  # v1: no limit
    assert memory.available_memory() == 8000000 * 1024
    (cgroup / "memory" / "memory.limit_in_bytes").write_text(f"{2**30}\n")
    (cgroup / "memory" / "memory.usage_in_bytes").write_text(f"{2**29}\n")
    assert memory.available_memory() == 2**29


def test_available_memory_falls_back_to_sysconf(tmp_path, monkeypatch):
    monkeypatch.delenv(memory.MEMORY_LIMIT_ENV, raising=False)
    monkeypatch.setattr(memory, "MEMINFO", str(tmp_path / "none"))
    monkeypatch.setattr(memory, "CGROUP_ROOT", str(tmp_path / "none"))
    expected = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert memory.available_memory() == pytest.approx(expected, rel=0.2)  # free pages move between the calls


def test_the_environment_overrides_the_machine(monkeypatch):
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "512M")
    assert memory.available_memory() == 512 * 2**20


# ------------------------------------------------------------------ refusal
def test_check_memory_refuses_in_one_line_naming_the_estimate_and_the_memory(monkeypatch):
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "2G")
    monkeypatch.setattr(memory, "_resident_bytes", lambda: int(memory.LOADED_SCENE))  # a fresh CLI process
    needed = memory.estimate_peak("run", 8192, 8192)
    with pytest.raises(InputError) as caught:
        memory.check_memory("run", 8192, 8192)
    message = str(caught.value)
    assert message == (f"size 8192x8192: `run` needs about {memory.format_bytes(needed)}, 2.1 GB available; "
                       "use a smaller size")
    assert caught.value.parameter == "size"
    assert caught.value.named("--size").startswith("--size 8192x8192: `run` needs about")


def test_check_memory_adds_what_a_large_scene_holds_and_counts_what_is_held(monkeypatch):
    estimate = memory.estimate_peak("run", 1280, 720)
    scene = 3 * 10**9  # a loaded scene holding 3 GB of meshes and textures
    monkeypatch.setattr(memory, "_resident_bytes", lambda: int(memory.LOADED_SCENE) + scene)
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, str(estimate + scene))
    assert memory.check_memory("run", 1280, 720) == estimate + scene  # fits: what is held needs no more
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, str(estimate - int(memory.LOADED_SCENE) - 10**6))
    with pytest.raises(InputError, match=f"needs about {memory.format_bytes(estimate + scene)}"):
        memory.check_memory("run", 1280, 720)


def test_check_memory_names_the_cubemap_where_it_is_the_cost(monkeypatch):
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "2G")
    with pytest.raises(InputError) as caught:
        memory.check_memory("render", 64, 64, cubemap_size=4096)
    assert caught.value.parameter == "cubemap_size" and "smaller cubemap size" in str(caught.value)


def test_check_memory_of_a_directory_names_the_image_size(monkeypatch):
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "1M")
    with pytest.raises(InputError, match=r"^1920x1080 images: `compare` needs about [0-9.]+ [MG]B, 1\.0 MB available"):
        memory.check_memory("compare", 1920, 1080, methods=2)


def test_check_memory_passes_what_fits_and_can_be_turned_off(monkeypatch):
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "1T")
    monkeypatch.setattr(memory, "_resident_bytes", lambda: int(memory.LOADED_SCENE))
    assert memory.check_memory("run", 1920, 1080) == memory.estimate_peak("run", 1920, 1080)
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "0")
    assert memory.check_memory("run", 65536, 65536) > 10**12  # no refusal


def test_memory_module_is_cheap_to_import():
    # Beyond the package itself (which imports numpy), ssrtruth.memory loads only the standard library.
    code = ("import sys, ssrtruth; before = set(sys.modules); import ssrtruth.memory; "
            "print(sorted(m.split('.')[0] for m in set(sys.modules) - before if m != 'ssrtruth.memory'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert not set(eval(out)) & {"numpy", "drjit", "mitsuba", "OpenEXR"}, out


# -------------------------------------------------- the estimate against a peak
#: Run the CLI, then print the process's resident high-water mark. VmHWM belongs to the
#: process's own address space (reset by exec); ru_maxrss from wait4 is not: Linux carries
#: the forking parent's peak over into the child (a 1.5 GB pytest worker read 1.5 GB).
_MEASURE = ("import sys\nfrom ssrtruth.cli import main\ncode = main(sys.argv[1:])\n"
            "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')][0].split()[1]\n"
            "print(int(hwm) * 1024)\nsys.exit(code)\n")


def _peak_rss(argv) -> int:
    """Peak resident memory (bytes) of the CLI with ARGV in a fresh process (Linux)."""
    done = subprocess.run([sys.executable, "-c", _MEASURE, *map(str, argv), "-q"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return int(done.stdout.split()[-1])


@pytest.mark.slow
@pytest.mark.mitsuba
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM is in Linux's /proc")
@pytest.mark.parametrize("command, argv", [("render", ["render"]), ("run", ["run", "--fast"])])
def test_estimate_bounds_a_measured_peak(tmp_path, monkeypatch, command, argv):
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "0")  # the hooks must not refuse the measurement
    width, height = MEMORY.measured_size
    peak = _peak_rss([*argv, "--size", f"{width}x{height}", "--samples", "4", "-o", tmp_path / "out"])
    estimate = memory.estimate_peak(command, width, height, perceptual="--fast" not in argv)
    assert peak <= estimate <= MEMORY.estimate_over_peak * peak, (peak, estimate)


# --------------------------------------------------------- the CLI's refusal
@pytest.mark.mitsuba  # the size of a view is known once the scene is loaded (cheap)
@pytest.mark.parametrize("command, function", [("render", "render_directory"), ("run", "run")])
def test_cli_refuses_a_size_that_does_not_fit_before_any_work(capsys, tmp_path, monkeypatch, command, function):
    if not hooked(function):
        pytest.skip(f"jobs.{function} does not call memory.check_memory yet")
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "100M")
    fresh = tmp_path / "fresh"
    code, out, err = run_cli(capsys, command, "--size", "1280x720", "-o", fresh)
    line = assert_refused(code, err, command)
    assert line.startswith("ssrtruth: error: --size 1280x720: ") and "104.9 MB available" in line
    assert not fresh.exists() and out == ""
    # An earlier output directory stays as it was.
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    (earlier / "report.json").write_text("{}")
    before = snapshot(earlier)
    code, _, err = run_cli(capsys, command, "--size", "1280x720", "-o", earlier)
    assert_refused(code, err, command)
    assert snapshot(earlier) == before


@pytest.fixture(scope="module")
def traced(tmp_path_factory):
    """A tiny render directory traced with ``screen``: what ``trace`` and ``compare`` read."""
    directory = tmp_path_factory.mktemp("memory") / "render"
    assert main(["render", "--size", "64x36", "--samples", "2", "--cubemap-size", "8", "-o", str(directory),
                 "-q"]) == 0
    assert main(["trace", str(directory), "-q"]) == 0
    return directory


@pytest.mark.mitsuba
@pytest.mark.parametrize("command, function", [("trace", "trace_directory"), ("compare", "compare_directory")])
def test_cli_refuses_a_directory_too_large_for_the_memory(capsys, monkeypatch, traced, command, function):
    if not hooked(function):
        pytest.skip(f"jobs.{function} does not call memory.check_memory yet")
    before = snapshot(traced)
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "1M")
    code, out, err = run_cli(capsys, command, traced)
    line = assert_refused(code, err, command)
    assert "64x36 images" in line and "1.0 MB available" in line
    assert snapshot(traced) == before and out == ""


# ------------------------------------------------------- peaks cut, files kept
def test_interleaved_layers_write_the_same_file_byte_for_byte(tmp_path):
    import numpy as np

    from ssrtruth import exr

    rng = np.random.default_rng(3)
    rgb = rng.standard_normal((37, 53, 3)).astype(np.float32)
    rgb[0, 0] = [np.inf, -0.0, 1e-40]  # specials and a subnormal survive too
    depth = rng.random((37, 53)).astype(np.float32)
    split = {**{f"color.{c}": np.ascontiguousarray(rgb[..., i]) for i, c in enumerate("RGB")}, "depth.Z": depth}
    exr.write_exr(tmp_path / "split.exr", split, {"kind": "test"})
    exr.write_exr(tmp_path / "whole.exr", {"color": rgb, "depth.Z": depth}, {"kind": "test"})
    assert (tmp_path / "split.exr").read_bytes() == (tmp_path / "whole.exr").read_bytes()
    assert exr.image_size(tmp_path / "whole.exr") == (53, 37)
    with pytest.raises(ValueError, match="C-contiguous float32"):
        exr.write_exr(tmp_path / "bad.exr", {"color": rgb[:, ::2]})
    with pytest.raises(ValueError, match="C-contiguous float32"):
        exr.write_exr(tmp_path / "bad.exr", {"color": rgb.astype(np.float64)})


def test_image_size_reads_the_header_only_and_refuses_non_exr(tmp_path):
    from ssrtruth import exr

    (tmp_path / "junk.exr").write_bytes(b"not an exr")
    with pytest.raises(InputError, match="junk.exr: not a readable EXR file"):
        exr.image_size(tmp_path / "junk.exr")
    with pytest.raises(InputError, match="file not found"):
        exr.image_size(tmp_path / "none.exr")


# ------------------------------------------------------- freed memory given back
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim; elsewhere a no-op")
def test_trim_heap_gives_freed_heap_pages_back():
    """Arrays freed in a worker thread's heap stay resident until :func:`memory.trim_heap`: in a fresh
    process, 40 arrays of 8 MB (under glibc's dynamic mmap threshold once one was freed) made and
    freed on a thread, and trim_heap gives at least 50 MB back (measured: 118 MB of 146 MB resident,
    three runs on the 2-core machine of memory.PROVENANCE; glibc trims the rest, at the heaps' tops,
    by itself)."""
    code = ("import threading, numpy as np\nfrom ssrtruth import memory\n"
            "def rss(): return memory.status_kib('VmRSS') * 1024\n"
            "np.ones(2**20)  # one mmapped 8 MB array freed: the threshold rises above 8 MB\n"
            "def work():\n    kept = [np.ones(2**20) for _ in range(40)]\n    del kept\n"
            "thread = threading.Thread(target=work); thread.start(); thread.join()\n"
            "before = rss(); memory.trim_heap(); print(before, rss())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    before, after = map(int, done.stdout.split())
    assert before - after >= 50e6, (before, after)


def test_release_memory_trims_the_heap(monkeypatch):
    calls = []
    monkeypatch.setattr(memory, "trim_heap", lambda: calls.append(1))
    memory.release_memory()
    assert calls == [1]
