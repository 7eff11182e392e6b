"""Measure the accuracy figures that tests/test_accuracy.py bounds: `make accuracy-references`.

Usage::

    python tools/measure_accuracy.py               # check: measure, print old -> new, exit 1 if any moved
    python tools/measure_accuracy.py --overwrite   # measure, print old -> new, write the references
    make accuracy-references                       # the same check
    make accuracy-references OVERWRITE=1           # the same overwrite

Without ``--overwrite`` nothing is written: the tool measures every case,
prints the old -> new table against ``tests/accuracy_measured.json`` and exits
with status 1 when a value moved beyond its margin (either way), appeared or
disappeared, 0 otherwise. With ``--overwrite`` it prints the same table and
replaces the file atomically (a temporary name in the same folder, then a
rename). Regenerate only when an intended change moves the figures, and say
why in the commit; never edit the file by hand.

The cases (:func:`cases`): every bundled scene x view x SSR method at the
tests' size (320x180, cubemap 32^2); every view at its own film size for the
``screen`` method; one Monte Carlo case, a view lit by its sky (environment
lighting: sampled, so its radiance has a per-pixel standard error). All with
the default SSR parameters and error tolerance.

Every value carries its *kind*, which decides its bound (:func:`band`, the
margins are ``ACCURACY`` in tests/tolerances.py):

``geometry``
    the truth's category shares: depend on the geometry alone (one ray per
    pixel centre), so they only move by pixel rounding: a tight absolute band.
``outcome``
    SSR's outcome shares (correct share of visible, wrong share, the misses by
    reason): geometry only too, but they measure the march, so they keep the
    regression margins the tests have always had.
``radiance``
    reflection errors (relative margin) and recovered shares (a margin on a
    ratio of two errors, i.e. relative to SSR-alone's error).
``monte-carlo``
    a radiance value that changes with the sampler's seed: stored as the mean
    over several seeds with its standard error, bounded by a statistical test
    (``|new - old| <= k * combined standard error``: a z-test, as Mitsuba's
    render tests compare renders with their references; theirs per pixel
    with the reference's variance, ours on the figure with the spread over
    seeds).

The file (format 2) holds ``provenance`` (git commit and whether the tree was
dirty, ssrtruth / mitsuba / drjit / numpy versions, the Dr.Jit variant, date,
machine, command line, the default SSR parameters and error tolerance) and
``cases``, keyed ``scene/view/method/WxH`` (``.../lit-by-sky`` for the Monte
Carlo case), each with its settings and ``values``: metric path (as
:func:`ssrtruth.testing.metric_value` reads it) -> ``{"kind", "value"}``
(Monte Carlo: also ``sd``, ``stderr``, ``seeds``). A metric the metrics do not
have (yet) is stored as None.
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REFERENCES = ROOT / "tests" / "accuracy_measured.json"
if str(ROOT / "tests") not in sys.path:  # the margins live with every other tolerance
    sys.path.insert(0, str(ROOT / "tests"))

from tolerances import ACCURACY, AccuracyMargins

FORMAT = 2
#: The tests' size and cubemap resolution (tests/conftest.py: TEST_SIZE, TEST_CUBEMAP).
SIZE = (320, 180)
CUBEMAP = 32
#: The method measured at each view's own film size (the default budget is max(W, H) there).
FULL_SIZE_METHOD = "screen"
#: The Monte Carlo case: this view, lit by its environment (sampled), at SIZE.
MONTE_CARLO_VIEW = ("mirror-sphere", "front", "screen")
#: Seeds of the Monte Carlo case (ShadingOptions.seed 0 .. SEEDS - 1); the test renders seed 0.
SEEDS = 16

KINDS = ("geometry", "outcome", "radiance", "monte-carlo")
CATEGORIES = ("escaped", "offscreen", "backface", "occluded", "visible")
MISS_REASONS = ("none: budget", "none: offscreen", "none: end", "none: thickness")
VARIANTS = ("ssr", "ssr+cm", "ssr+pccm", "cm", "pccm", "ssr+bbr", "bbr")

#: Metric path -> kind. Paths are read with ssrtruth.testing.metric_value.
METRICS = {
    **{f"shares.category.{name}": "geometry" for name in CATEGORIES},
    "correct_share_of_visible": "outcome",
    "wrong_share": "outcome",
    **{f"shares.outcome.{name}": "outcome" for name in MISS_REASONS},
    **{f"recovered.{variant}.{category}": "radiance"
       for variant in ("ssr+cm", "ssr+pccm") for category in ("escaped", "offscreen")},
    **{f"recovered.ssr+bbr.{category}": "radiance" for category in ("offscreen", "backface", "occluded")},
    **{f"reflection_error.{variant}.all.mae": "radiance" for variant in VARIANTS},
}


# ---------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One measured configuration.

    Attributes
    ----------
    scene, view, method : str
        A bundled scene, one of its views, an SSR method.
    size : (int, int)
        ``(width, height)`` of the render.
    cubemap : int
        Cubemap resolution.
    lighting : str
        ``"scene"`` (the scene's own choice: exact lights) or ``"sky"`` (the
        environment lights the surfaces too: Monte Carlo).
    seeds : int
        Sampler seeds measured (``lighting="sky"``); 1 otherwise.
    samples : int or None
        Monte Carlo samples per shaded point (``lighting="sky"``: the default
        of :class:`ssrtruth.gt.ShadingOptions` when measured, kept so that a
        new default does not silently change the case); None otherwise.
    """

    scene: str
    view: str
    method: str
    size: tuple[int, int]
    cubemap: int = CUBEMAP
    lighting: str = "scene"
    seeds: int = 1
    samples: int | None = None

    @property
    def key(self) -> str:
        key = f"{self.scene}/{self.view}/{self.method}/{self.size[0]}x{self.size[1]}"
        return key + ("/lit-by-sky" if self.lighting == "sky" else "")

    @property
    def full_size(self) -> bool:
        """Not the tests' small size: the view's own film size."""
        return tuple(self.size) != SIZE

    def to_dict(self) -> dict:
        return {"scene": self.scene, "view": self.view, "method": self.method, "size": list(self.size),
                "cubemap": self.cubemap, "lighting": self.lighting, "seeds": self.seeds, "samples": self.samples}

    @classmethod
    def from_dict(cls, data: dict) -> Case:
        return cls(scene=data["scene"], view=data["view"], method=data["method"], size=tuple(data["size"]),
                   cubemap=data["cubemap"], lighting=data["lighting"], seeds=data["seeds"],
                   samples=data.get("samples"))

    def shading(self, seed: int = 0):
        """The :class:`ssrtruth.gt.ShadingOptions` of one render of this case."""
        from ssrtruth.gt import ShadingOptions

        if self.lighting == "sky":
            samples = {} if self.samples is None else {"samples": self.samples}
            return ShadingOptions(environment_lighting=True, seed=seed, **samples)
        return None


@functools.cache
def _scene(name: str):
    """A bundled scene, loaded once per process (listing the cases and measuring them both need it)."""
    from ssrtruth import gt

    return gt.load_scene(name)


def cases(seeds: int = SEEDS) -> list[Case]:
    """Every case the references hold (loads the bundled scenes)."""
    from ssrtruth.gt import ShadingOptions

    from ssrtruth import gt
    from ssrtruth.vocabulary import METHOD_NAMES

    out = []
    for name in gt.bundled_scenes():
        scene = _scene(name)
        for view in scene.views:
            out.extend(Case(name, view, method, SIZE) for method in METHOD_NAMES)
            camera = gt.camera_for(scene, view)
            out.append(Case(name, view, FULL_SIZE_METHOD, (camera.width, camera.height)))
    scene, view, method = MONTE_CARLO_VIEW
    out.append(Case(scene, view, method, SIZE, lighting="sky", seeds=seeds, samples=ShadingOptions().samples))
    return out


# ----------------------------------------------------------------- measuring
def metric_values(metrics) -> dict:
    """Every path of :data:`METRICS` in ``metrics`` (MethodMetrics or its dict); None where it has none."""
    from ssrtruth.testing import metric_value

    out = {}
    for path in METRICS:
        try:
            value = metric_value(metrics, path)
        except KeyError:  # the report side does not have this figure (yet)
            value = None
        out[path] = None if value is None else float(value)
    return out


def compare(gbuffer, truth, cubemap, method: str, shared: dict | None = None):
    """Trace and compare as the references were measured: default parameters and tolerance.

    FLIP and SSIM are skipped (``perceptual=False``): no bounded figure uses them.
    """
    from ssrtruth import errors, ssr

    result = ssr.trace(gbuffer, method=method)
    return errors.compare(gbuffer, truth, result, cubemap, shared=shared, perceptual=False)


def view_shared(scene, gbuffer, cubemap, case: "Case", seed: int) -> dict:
    """The ``shared`` dict of :func:`ssrtruth.errors.compare` for a view: its fallback layers, the BBR one
    from the default billboards captured as `run` captures them (once per view)."""
    from ssrtruth import fallback
    from ssrtruth.billboards import DEFAULT_RESOLUTION
    from ssrtruth.gt.billboards import capture_billboards, choose_billboards

    boards = capture_billboards(scene, choose_billboards(scene, probe=cubemap.probe), probe=cubemap.probe,
                                resolution=min(DEFAULT_RESOLUTION, max(case.size)), shading=case.shading(seed))
    cm, pccm = fallback.fallback_layers(gbuffer, cubemap)
    return {"fallbacks": (cm, pccm, fallback.bbr_fallback(gbuffer, cm, boards)[0])}


class _LastRender:
    """The last view rendered, with its ``shared`` dict for :func:`ssrtruth.errors.compare`:
    the cases of one view and size follow each other, and each method reuses the render."""

    def __init__(self):
        self.key, self.value = None, None

    def __call__(self, case: "Case", seed: int):
        from ssrtruth import gt

        key = (case.scene, case.view, tuple(case.size), case.cubemap, case.lighting, case.samples, seed)
        if key != self.key:
            self.key, self.value = None, None  # free the previous render first
            scene = _scene(case.scene)
            gbuffer, truth, cubemap = gt.render(scene, view=case.view, size=case.size, cubemap_size=case.cubemap,
                                                shading=case.shading(seed))
            self.key, self.value = key, (gbuffer, truth, cubemap, view_shared(scene, gbuffer, cubemap, case, seed))
        return self.value


def measure_case(case: Case, render: _LastRender | None = None) -> dict:
    """The record of one case: its settings and ``values`` (path -> ``{"kind", "value", ...}``)."""
    render = render or _LastRender()
    started = time.perf_counter()
    runs, reflective = [], None
    for seed in range(case.seeds):
        gbuffer, truth, cubemap, shared = render(case, seed)
        metrics, _, _ = compare(gbuffer, truth, cubemap, case.method, shared=shared)
        runs.append(metric_values(metrics))
        reflective = metrics.to_dict()["counts"]["reflective"]
        del gbuffer, truth, cubemap, metrics
    values = {}
    for path, kind in METRICS.items():
        draws = [run[path] for run in runs]
        first = draws[0]
        if len(runs) == 1 or first is None or all(s == first for s in draws):
            values[path] = {"kind": kind, "value": first}
            continue
        if kind != "radiance" or any(s is None for s in draws):
            # Only the sampled shading depends on the seed; geometry and SSR's
            # march do not: if they moved, the render is not what it claims.
            raise RuntimeError(f"{case.key}: {path} ({kind}) changes with the sampler's seed: {draws}")
        mean = math.fsum(draws) / len(draws)
        sd = math.sqrt(math.fsum((s - mean) ** 2 for s in draws) / (len(draws) - 1))
        values[path] = {"kind": "monte-carlo", "value": mean, "sd": sd, "stderr": sd / math.sqrt(len(draws)),
                        "seeds": len(draws)}
    # Reflective pixels: what a share's pixel-rounding margin is in pixels; seconds: what the case costs.
    return {**case.to_dict(), "reflective_pixels": reflective, "seconds": round(time.perf_counter() - started, 2),
            "values": values}


def measure(selected: list[Case] | None = None, *, log=sys.stderr) -> dict:
    """The ``cases`` of a references file: every case measured."""
    from ssrtruth import backend

    backend.init()
    render = _LastRender()
    out = {}
    for case in selected if selected is not None else cases():
        record = measure_case(case, render)
        out[case.key] = record
        print(f"{case.key}: {record['seconds']:.1f} s", file=log, flush=True)
    return out


# ------------------------------------------------------------------ provenance
def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", *args], check=False, cwd=ROOT, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.rstrip("\n") if done.returncode == 0 else None  # porcelain lines start with a space


def provenance(argv: list[str] | None = None) -> dict:
    """Where and how the values were measured (call after :func:`measure`: the variant is chosen then)."""
    from ssrtruth import backend
    from ssrtruth.classes import ErrorTolerance
    from ssrtruth.outputs import versions
    from ssrtruth.ssr_params import SSRParams

    status = _git("status", "--porcelain")
    changed = [line[3:] for line in status.splitlines()] if status else []
    argv = sys.argv if argv is None else argv
    return {
        "commit": _git("rev-parse", "HEAD"),
        "dirty": bool(changed) if status is not None else None,
        "changed": changed,
        "versions": versions(),
        "python": platform.python_version(),
        "variant": backend.variant(),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"host": platform.node(), "platform": platform.platform(), "processor": platform.machine(),
                    "cpus": os.cpu_count()},
        "command": shlex.join(["python", *argv]),
        "ssr_params": SSRParams().to_dict(),
        "error_tolerance": ErrorTolerance().to_dict(),
    }


# -------------------------------------------------------------------- bounds
@dataclass(frozen=True)
class Band:
    """How far a value may move from its reference.

    Outside ``[low, high]`` the value moved beyond its margin; the test
    enforces the sides in ``checks`` (``"both"``, ``"low"`` or ``"high"``),
    the other side only marks the reference as stale (``moved``).
    """

    low: float
    high: float
    checks: str
    rule: str

    def status(self, value: float) -> str:
        """``ok``, ``FAIL`` (the test fails) or ``moved`` (beyond the margin on the side the test allows)."""
        if self.low <= value <= self.high:
            return "ok"
        failed_low = value < self.low and self.checks in ("both", "low")
        failed_high = value > self.high and self.checks in ("both", "high")
        return "FAIL" if failed_low or failed_high else "moved"

    def bound(self, metric: str, why: str = ""):
        """The :class:`ssrtruth.testing.Bound` the test checks."""
        from ssrtruth.testing import Bound

        return Bound(metric, minimum=self.low if self.checks in ("both", "low") else None,
                     maximum=self.high if self.checks in ("both", "high") else None,
                     why=f"{why}; {self.rule}" if why else self.rule)


def band(metric: str, old: dict, new_stderr: float | None = None, margins: AccuracyMargins = ACCURACY) -> Band:
    """The band around the reference ``old`` (a value record with a non-None ``value``).

    Parameters
    ----------
    metric : str
        The metric path (a key of :data:`METRICS`).
    old : dict
        The reference's record: ``kind``, ``value`` (Monte Carlo: ``stderr``).
    new_stderr : float, optional
        Standard error of the value it is compared with (Monte Carlo only):
        the new mean's ``stderr`` (this tool), or ``sd`` for one render (the
        test). Default: the reference's ``sd``.
    margins : AccuracyMargins
    """
    value, kind = old["value"], old["kind"]
    if kind == "geometry":
        m = margins.geometry_abs
        return Band(value - m, value + m, "both", f"geometry: +-{m:g}")
    if kind == "monte-carlo":
        se = old.get("sd", 0.0) if new_stderr is None else new_stderr
        m = margins.monte_carlo_sigmas * math.hypot(old["stderr"], se)
        return Band(value - m, value + m, "both",
                    f"monte-carlo: |new - old| <= {margins.monte_carlo_sigmas:g} x {m / margins.monte_carlo_sigmas:.2g}"
                    " (combined standard error)")
    if metric == "correct_share_of_visible":
        m = margins.correct_margin
        return Band(value - m, value + m, "low", f"outcome: may drop {m:g}")
    if metric == "wrong_share":
        m = max(margins.wrong_margin, value * (margins.wrong_factor - 1.0))
        return Band(value - m, value + m, "high",
                    f"outcome: may rise max({margins.wrong_margin:g}, x{margins.wrong_factor:g})")
    if metric.startswith("shares.outcome."):
        m = margins.miss_margin
        return Band(value - m, value + m, "both", f"outcome: +-{m:g}")
    if metric.startswith("recovered."):
        m = margins.recovery_margin
        return Band(value - m, value + m, "low", f"radiance: may drop {m:g} (of SSR-alone's error)")
    if metric.startswith("reflection_error."):
        m = abs(value) * margins.error_relative
        return Band(value - m, value + m, "high", f"radiance: may rise x{1 + margins.error_relative:g}")
    raise KeyError(f"no bound rule for {metric!r} ({kind})")


# --------------------------------------------------------------------- files
def load(path: Path = REFERENCES) -> dict | None:
    """A references file as format 2 (format 1, a flat ``values`` table at 320x180, is converted); None if absent."""
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    if data.get("format") == FORMAT:
        return data
    # Format 1: "scene/view/method" -> {metric: value}, no kinds, no provenance.
    size, converted = tuple(data["size"]), {}
    for key, values in data.get("values", {}).items():
        scene, view, method = key.split("/")
        case = Case(scene, view, method, size, cubemap=data["cubemap"])
        converted[case.key] = {**case.to_dict(), "values": {
            metric: {"kind": METRICS.get(metric, "radiance"), "value": value} for metric, value in values.items()}}
    return {"format": 1, "provenance": None, "cases": converted}


def write(path: Path, data: dict) -> None:
    """Replace ``path`` atomically (a temporary file in the same folder, then a rename)."""
    from ssrtruth.atomic import OutputSet

    with OutputSet(path.parent, manifest=False) as out:
        out.path(path.name).write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


# --------------------------------------------------------------------- table
def _format(value) -> str:
    return "None" if value is None else f"{value:.4f}" if abs(value) >= 1e-3 or value == 0 else f"{value:.3e}"


def _format_delta(delta: float) -> str:
    return f"{delta:+.4f}" if abs(delta) >= 1e-3 or delta == 0 else f"{delta:+.1e}"


def compare_references(old: dict | None, new: dict) -> list[dict]:
    """One row per (case, metric) of either file: ``case``, ``metric``, ``kind``, ``old``, ``new``,
    ``status`` and ``rule``.

    ``status``: ``same`` (equal), ``ok`` (within the margin), ``FAIL`` (the
    test would fail), ``moved`` (beyond the margin where the test allows it:
    the reference is stale), ``new`` / ``gone`` (in one file only), ``undefined``
    (None on one side only).
    """
    old_cases = (old or {}).get("cases", {})
    rows = []
    for key in sorted(set(old_cases) | set(new)):
        before = old_cases.get(key, {}).get("values", {})
        after = new.get(key, {}).get("values", {})
        for metric in sorted(set(before) | set(after)):
            a, b = before.get(metric), after.get(metric)
            kind = (b or a)["kind"]
            row = {"case": key, "metric": metric, "kind": kind, "old": a and a["value"], "new": b and b["value"],
                   "rule": ""}
            if a is None or b is None:
                row["status"] = "new" if a is None else "gone"
            elif a["value"] is None or b["value"] is None:
                row["status"] = "same" if a["value"] is None and b["value"] is None else "undefined"
            elif a["value"] == b["value"] and a["kind"] == b["kind"]:
                row["status"] = "same"
            else:
                reference = a if a["kind"] == b["kind"] else {**a, "kind": b["kind"], "stderr": 0.0, "sd": 0.0}
                limits = band(metric, reference, new_stderr=b.get("stderr", 0.0))
                row["status"], row["rule"] = limits.status(b["value"]), limits.rule
            rows.append(row)
    return rows


def format_table(rows: list[dict], *, everything: bool = False) -> str:
    """The old -> new table (rows whose value changed; ``everything``: all rows) and a summary line."""
    shown = [r for r in rows if everything or r["status"] != "same"]
    lines = []
    if shown:
        width = max(len(r["case"]) for r in shown)
        mwidth = max(len(r["metric"]) for r in shown)
        lines.append(f"{'case':<{width}}  {'metric':<{mwidth}}  {'kind':<11}  {'old':>10}  {'new':>10}  "
                     f"{'new - old':>10}  status  bound")
        for r in shown:
            delta = r["new"] - r["old"] if r["old"] is not None and r["new"] is not None else None
            lines.append(f"{r['case']:<{width}}  {r['metric']:<{mwidth}}  {r['kind']:<11}  {_format(r['old']):>10}  "
                         f"{_format(r['new']):>10}  {'' if delta is None else _format_delta(delta):>10}  "
                         f"{r['status']:<6}  {r['rule']}")
    counts = {status: sum(r["status"] == status for r in rows)
              for status in ("same", "ok", "moved", "FAIL", "new", "gone", "undefined")}
    lines.append(f"{len(rows)} values: " + ", ".join(f"{n} {status}" for status, n in counts.items() if n))
    return "\n".join(lines)


def beyond(rows: list[dict]) -> list[dict]:
    """The rows that make a check fail: moved beyond the margin (either way), new, gone or newly undefined."""
    return [r for r in rows if r["status"] in ("FAIL", "moved", "new", "gone", "undefined")]


# ----------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Measure the accuracy references and compare them with tests/accuracy_measured.json.")
    parser.add_argument("--overwrite", action="store_true",
                        help="write the new references (atomically); without it nothing is written")
    parser.add_argument("--references", type=Path, default=REFERENCES,
                        help="the references file (default: %(default)s)")
    parser.add_argument("--all", action="store_true", help="show unchanged values in the table too")
    parser.add_argument("--seeds", type=int, default=SEEDS, help="seeds of the Monte Carlo case (default %(default)s)")
    args = parser.parse_args(argv)
    if args.seeds < 2:
        parser.error("--seeds: needs at least 2 for a standard error")

    from ssrtruth import backend

    backend.init()
    old = load(args.references)
    started = time.perf_counter()
    new = {"format": FORMAT, "cases": measure(cases(args.seeds))}
    new["provenance"] = provenance(None if argv is None else [sys.argv[0], *argv])
    rows = compare_references(old, new["cases"])
    print(f"{args.references}: {'no references yet' if old is None else 'format ' + str(old['format'])}"
          f" -> format {FORMAT}; measured in {time.perf_counter() - started:.0f} s")
    print(format_table(rows, everything=args.all))
    moved = beyond(rows)
    if args.overwrite:
        write(args.references, new)
        print(f"wrote {args.references} ({len(moved)} values moved beyond their margins, appeared or disappeared)")
        return 0
    if moved:
        print(f"check: {len(moved)} values moved beyond their margins, appeared or disappeared; nothing written "
              "(rerun with --overwrite, or `make accuracy-references OVERWRITE=1`, if the change is intended)")
        return 1
    print("check: every value within its margin; nothing written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
