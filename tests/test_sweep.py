"""ssrtruth sweep and sweep-report (issue 17): the spec, the truth cache, resume, failures, engines, the table.

The spec tests are numpy-only; the sweeps render tiny views (tolerances.SWEEP.size) of mirror-sphere.
"""

from __future__ import annotations

import json
import os
import textwrap
import time
from pathlib import Path

import pytest

from ssrtruth import sweep
from ssrtruth.exceptions import InputError
from tolerances import SWEEP

WIDTH, HEIGHT = SWEEP.size


def spec_text(*, cache: Path | None = None, extra_scene: str = "", grid: str | None = None,
              metrics: str = "") -> str:
    """Two views of mirror-sphere, two methods, two thicknesses: 8 cases."""
    cache_line = f"cache = {json.dumps(str(cache))}" if cache else ""
    grid = grid if grid is not None else "thickness = [0.1, 0.4]"
    return textwrap.dedent(f"""\
        [sweep]
        methods = ["screen", "dda"]
        sizes = ["{WIDTH}x{HEIGHT}"]
        cubemap_size = 16
        {cache_line}
        {metrics}

        [[scenes]]
        scene = "mirror-sphere"
        views = ["front", "low"]
        {extra_scene}

        [grid]
        {grid}
        """)


# -------------------------------------------------------------------------------------------- the spec

def error_of(text: str) -> str:
    with pytest.raises(InputError) as caught:
        sweep.parse_spec(text)
    return str(caught.value)


def error_of_path(folder: Path, text: str) -> str:
    with pytest.raises(InputError) as caught:
        sweep.parse_spec(text, path=folder / "spec.toml")
    return str(caught.value)


def test_spec_expands_lists_ranges_and_method_grids():
    text = spec_text(grid="thickness = [0.1, 0.4]\nmax_steps = {start = 16, stop = 64, step = 16}\n"
                          "[grid.dda]\nstride = {start = 1.0, stop = 2.0, num = 3}\n")
    spec = sweep.parse_spec(text)
    assert len(spec.views) == 2
    screen = [c for c in spec.cases if c.method == "screen"]
    dda = [c for c in spec.cases if c.method == "dda"]
    # 2 views x 2 thicknesses x 4 budgets (16, 32, 48, 64: the stop is inclusive); dda x 3 strides.
    assert len(screen) == 2 * 2 * 4 and len(dda) == 2 * 2 * 4 * 3
    assert sorted({c.params["max_steps"] for c in screen}) == [16, 32, 48, 64]
    assert sorted({c.params["stride"] for c in dda}) == [1.0, 1.5, 2.0]
    assert "stride" not in screen[0].params
    assert spec.grid_parameters == {"screen": ["max_steps", "thickness"], "dda": ["max_steps", "stride", "thickness"]}
    assert len({c.case_id for c in spec.cases}) == len(spec.cases)
    # The digest is of the parsed spec: a comment does not change it, a value does.
    assert sweep.parse_spec("# a comment\n" + text).digest == spec.digest
    assert sweep.parse_spec(text.replace("0.4", "0.5")).digest != spec.digest


def test_integer_ranges_by_count_stay_integers_and_glossy_blur_is_refused():
    spec = sweep.parse_spec(spec_text(grid="max_steps = {start = 16, stop = 64, num = 4}\n"))
    assert sorted({c.params["max_steps"] for c in spec.cases}) == [16, 32, 48, 64]
    assert all(isinstance(c.params["max_steps"], int) for c in spec.cases)
    assert "grid.glossy" in error_of(spec_text(grid='glossy = ["none", "blur"]\n'))


def test_a_grid_over_the_depth_layers_renders_them():
    plain = sweep.parse_spec(spec_text(grid="thickness = [0.1, 0.4]\n"))
    layered = sweep.parse_spec(spec_text(grid='thickness_mode = ["constant", "backface"]\nlayers = [1, 2]\n'))
    assert {v.layers for v in plain.views} == {1} and {v.layers for v in layered.views} == {2}
    # Another render, so another cache entry; the payload asks render_directory for the layers.
    assert {v.key for v in plain.views}.isdisjoint(v.key for v in layered.views)
    assert all(v.payload(Path("cache"))["layers"] == 2 for v in layered.views)


@pytest.mark.parametrize("text, expected", [
    ('[sweep]\nmethods = ["screen"]\ncolour = 1\n[[scenes]]\nscene = "atrium"\n',
     "line 3: sweep.colour: unknown key"),
    ('[sweep]\n[[scenes]]\nscene = "atrium"\n\n[grid]\nthickness = [0.1]\nthicknes = [0.2]\n',
     "line 7: grid.thicknes: unknown key"),
    ('[[scenes]]\nscene = "atrium"\nview = ["nave"]\n', "line 3: scenes[0].view: unknown key"),
    ('[[scenes]]\nscene = "atrium"\nviews = ["nave"]\n\n[[scenes]]\nscene = "nave"\nviews = []\n',
     "line 7: scenes[1].views: empty list"),
    ('[[scenes]]\nscene = "a.obj"\ncameras = [{ look_form = [0, 1, 2] }]\n',
     "line 3: scenes[0].cameras.look_form: unknown key"),
    ('[[scenes]]\nscene = "atrium"\n[grid.screen]\nstrid = [1]\n', "line 4: grid.screen.strid: unknown SSR parameter"),
    ('[[scenes]]\nscene = "atrium"\n[grid]\nthickness = []\n', "line 4: grid.thickness: empty list"),
    ('[[scenes]]\nscene = "atrium"\n[grid]\nmax_steps = {start = 64, stop = 16, step = 16}\n',
     "line 4: grid.max_steps: empty range"),
    ('[[scenes]]\nscene = "atrium"\n[grid]\nthickness = [0.1, -1.0]\n',
     "line 4: grid.thickness: must be a finite number >= 0"),
    ('[[scenes]]\nscene = "atrium"\n[grid.dda]\nstride = [1]\n', "grid.dda: unknown key: a method not in sweep.methods"),
    ('[sweep]\nmethods = []\n[[scenes]]\nscene = "atrium"\n', "line 2: sweep.methods: empty list"),
    ('[sweep]\nmethods = ["ssr"]\n[[scenes]]\nscene = "atrium"\n', "line 2: sweep.methods:"),
    ('[sweep]\nsizes = ["64by48"]\n[[scenes]]\nscene = "atrium"\n', "line 2: sweep.sizes: '64by48'"),
    ('[sweep]\nmetrics = ["speed"]\n[[scenes]]\nscene = "atrium"\n', "line 2: sweep.metrics: 'speed': unknown metric"),
    ('[sweep]\ngbuffer = ["vulkan"]\n[[scenes]]\nscene = "atrium"\n', "line 2: sweep.gbuffer: 'vulkan'"),
    ('[sweep]\n', "scenes: missing"),
    ('[[scenes]]\nscene = "atrium"\nviews = []\n', "line 3: scenes[0].views: empty list"),
    ('[[scenes]]\nscene = "atrium"\n[grid]\nmax_steps = {start = 1, stop = 4}\n',
     "grid.max_steps: a range needs start, stop and one of step or num"),
    ('[sweep\n', "sweep spec: "),
    ('[[scenes]]\nscene = "atrium"\npath = { frames = 4, orbit = 20, speed = 2 }\n',
     "line 3: scenes[0].path.speed: unknown key (expected one of frames, orbit, dolly, pan, keys, about)"),
    ('[[scenes]]\nscene = "atrium"\npath = { frames = 4 }\n',
     "line 3: scenes[0].path: give exactly one of orbit, dolly, pan or keys"),
    ('[[scenes]]\nscene = "atrium"\npath = { frames = 4, orbit = 20, pan = 5 }\n',
     "scenes[0].path: give exactly one of orbit, dolly, pan or keys (got orbit, pan)"),
    ('[[scenes]]\nscene = "atrium"\npath = { orbit = 20 }\n', "scenes[0].path.frames: missing"),
    ('[[scenes]]\nscene = "atrium"\npath = { frames = 0, orbit = 20 }\n',
     "line 3: scenes[0].path.frames: must be an integer between 1 and 3600"),
    ('[[scenes]]\nscene = "atrium"\npath = { frames = 4, dolly = nan }\n',
     "scenes[0].path.dolly: nan: must be a finite number"),
    ('[[scenes]]\nscene = "atrium"\npath = { frames = 4, dolly = 1, about = [0, 0, 0] }\n',
     "scenes[0].path.about: applies to orbit paths only"),
    ('[[scenes]]\nscene = "atrium"\npath = { frames = 4, orbit = 10, about = [0, 0] }\n',
     "scenes[0].path.about: [0, 0]: expected [X, Y, Z]"),
    ('[[scenes]]\nscene = "atrium"\npath = { frames = 4, keys = "no-such-keys.json" }\n',
     "line 3: scenes[0].path.keys: cannot read (No such file or directory)"),
    ('[[scenes]]\nscene = "atrium"\npath = []\n', "scenes[0].path: empty list"),
    ('[sweep]\nshading = "global"\n[[scenes]]\nscene = "atrium"\n',
     "line 2: sweep.shading: must be one of direct, path"),
    ('[sweep]\npath_depth = 3\n[[scenes]]\nscene = "atrium"\n',
     'line 2: sweep.path_depth: applies with shading = "path" only'),
    ('[sweep]\nshading = "path"\npath_depth = 1\n[[scenes]]\nscene = "atrium"\n',
     "line 3: sweep.path_depth: must be an integer between 2"),
])
def test_spec_errors_name_the_key_and_line(text, expected):
    message = error_of(text)
    assert message.startswith("sweep spec: ") and expected in message, message
    assert "\n" not in message


def test_camera_paths_are_views_one_per_frame(tmp_path):
    keys = tmp_path / "keys.json"
    keys.write_text(json.dumps({"keys": [{"time": 0, "position": [0, 1, 5], "target": [0, 0, 0]},
                                         {"time": 1, "position": [1, 1, 5], "target": [0, 0, 0], "fov": 40}]}))
    plain = sweep.parse_spec(spec_text())
    text = spec_text(extra_scene='path = [{ frames = 3, orbit = 20 }, { frames = 2, keys = "keys.json" }]')
    spec = sweep.parse_spec(text, path=tmp_path / "spec.toml")
    # 2 views x (3 + 2 frames); each frame is a truth of its own, labelled with its path and frame.
    assert len(spec.views) == 10 and len(spec.cases) == 40
    labels = [v.label for v in spec.views]
    assert labels[:5] == ["mirror-sphere/front/orbit20/frame01", "mirror-sphere/front/orbit20/frame02",
                          "mirror-sphere/front/orbit20/frame03", "mirror-sphere/front/keys/frame01",
                          "mirror-sphere/front/keys/frame02"]
    assert len({v.key for v in spec.views}) == 10 and len({c.case_id for c in spec.cases}) == 40
    assert [v.frame for v in spec.views[:5]] == [0, 1, 2, 0, 1]
    orbit, keyed = spec.views[0].path, spec.views[3].path
    assert orbit == {"kind": "orbit", "amount": 20.0, "frames": 3, "about": None}
    assert keyed["keys"] == str(keys.resolve()) and len(keyed["keys_digest"]) == 64
    # A view that is not a path frame keeps the key, case ids and spec digest it had before paths existed.
    assert plain.views[0].path is None and plain.views[0].frame is None
    assert [v.key for v in sweep.parse_spec(spec_text()).views] == [v.key for v in plain.views]
    # Path shading is a truth of its own; direct shading keeps the keys it had.
    shaded = sweep.parse_spec(spec_text().replace("cubemap_size = 16", 'cubemap_size = 16\nshading = "path"'))
    assert shaded.views[0].shading == {"mode": "path", "path_depth": 4}
    assert not {v.key for v in shaded.views} & {v.key for v in plain.views}
    # The keyframe file's content is part of the truth's key: an edited file is a new truth.
    keys.write_text(keys.read_text().replace('"fov": 40', '"fov": 45'))
    edited = sweep.parse_spec(text, path=tmp_path / "spec.toml")
    assert [v.key for v in edited.views[:3]] == [v.key for v in spec.views[:3]]
    assert edited.views[3].key != spec.views[3].key


def test_a_bad_keyframe_file_names_the_spec_key(tmp_path):
    (tmp_path / "one.json").write_text(json.dumps([{"time": 0, "position": [0, 1, 5], "target": [0, 0, 0]}]))
    message = error_of_path(tmp_path, '[[scenes]]\nscene = "atrium"\npath = { frames = 4, keys = "one.json" }\n')
    assert message.startswith("sweep spec: line 3: scenes[0].path.keys: ") and "at least 2" in message, message


def test_spec_metrics_keep_families_and_columns():
    spec = sweep.parse_spec(spec_text(metrics='metrics = ["wrong_share", "composite_mae"]'))
    assert spec.metrics == ("wrong_share", "composite_mae.ssr", "composite_mae.ssr+cm", "composite_mae.ssr+pccm",
                            "composite_mae.cm", "composite_mae.pccm")


def test_missing_spec_file_is_one_line(tmp_path):
    with pytest.raises(InputError, match=r"spec .*nope.toml: file not found"):
        sweep.load_spec(tmp_path / "nope.toml")


@pytest.mark.parametrize("argv, expected", [
    (["--workers", "0"], "ssrtruth: error: --workers 0: must be an integer between 1 and 1024"),
    (["--ray", ""], "ssrtruth: error: --ray: empty address"),
])
def test_bad_engine_options_are_one_line_before_any_file(tmp_path, capsys, argv, expected):
    from ssrtruth.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text(spec_text())
    assert main(["sweep", str(spec), "-o", str(tmp_path / "out"), *argv, "-q"]) == 2
    assert capsys.readouterr().err.strip() == expected
    assert not (tmp_path / "out").exists()


def test_unanswered_ray_address_is_refused_quickly_before_any_file(tmp_path, capsys):
    pytest.importorskip("ray")
    from ssrtruth.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text(spec_text())
    start = time.perf_counter()
    # Port 1 on the loopback: nothing listens there, the connection is refused at once.
    status = main(["sweep", str(spec), "-o", str(tmp_path / "out"), "--ray", "127.0.0.1:1", "-q"])
    assert status == 2
    assert time.perf_counter() - start < sweep.RAY_CONNECT_SECONDS + 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ssrtruth: error: --ray '127.0.0.1:1': no Ray cluster answers")
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------- the sweeps

def _metric_view(rows):
    """The rows without what differs between runs (timings, processes, whether the truth was rendered now)."""
    varying = {"pid", "host", "load_seconds", "trace_seconds", "compare_seconds", "cpu_seconds", "case_seconds",
               "kernel_seconds",
               "truth_rendered", "truth_seconds"}
    return sorted((tuple(sorted((k, v) for k, v in row.items() if k not in varying)) for row in rows), key=repr)


@pytest.fixture
def count_renders(monkeypatch):
    """Counts the truths rendered in this process (workers=1 runs every task here)."""
    from ssrtruth import jobs

    calls = []
    original = jobs.render_directory

    def counting(*args, **kwargs):
        chosen = args[1] if len(args) > 1 else kwargs.get("scene")
        calls.append(chosen.view if isinstance(chosen, jobs.LoadedView) else kwargs.get("view"))
        return original(*args, **kwargs)

    monkeypatch.setattr(jobs, "render_directory", counting)
    return calls


@pytest.mark.mitsuba
@pytest.mark.slow
def test_truth_rendered_once_per_view_and_reused_from_the_cache(tmp_path, count_renders):
    spec = sweep.parse_spec(spec_text(cache=tmp_path / "cache"))
    first = sweep.run_sweep(spec, tmp_path / "one", quiet=True)
    assert sorted(count_renders) == ["front", "low"]  # 8 cases, 2 views: 2 renders
    assert first.summary["truths_rendered"] == 2 and first.summary["ok"] == 8
    assert all(row["status"] == "ok" for row in first.rows)
    # Another sweep with the same cache (a new directory) renders nothing.
    second = sweep.run_sweep(spec, tmp_path / "two", quiet=True)
    assert len(count_renders) == 2
    assert second.summary["truths_cached"] == 2 and second.summary["truths_rendered"] == 0
    assert _metric_view(second.rows) == _metric_view(first.rows)
    # A cache entry is a render directory: what `ssrtruth render` writes, and its key's inputs.
    entries = sorted(p for p in (tmp_path / "cache").iterdir())
    assert len(entries) == 2 and not [p for p in entries if p.name.startswith(".")]
    for entry in entries:
        assert {"gbuffer.exr", "truth.exr", "cubemap.exr", "truth.json"} <= {p.name for p in entry.iterdir()}

    # The table: one row per case, every parameter, the metrics, timings and versions; CSV beside it.
    import pyarrow.csv
    import pyarrow.parquet

    table = pyarrow.parquet.read_table(tmp_path / "one" / "results.parquet")
    assert table.num_rows == 8
    names = set(table.column_names)
    assert {"param.thickness", "param.max_steps", "correct_share_of_visible", "composite_mae.ssr+pccm",
            "steps_p99", "trace_seconds", "compare_seconds", "truth_seconds", "version.mitsuba"} <= names
    assert pyarrow.csv.read_csv(tmp_path / "one" / "results.csv").num_rows == 8
    rows = table.to_pylist()
    assert sorted({r["param.thickness"] for r in rows}) == [0.1, 0.4]
    assert all(0 <= r["correct_share_of_visible"] <= 1 and r["steps_mean"] > 0 for r in rows)

    # The report: Pareto plots, the best setting per method and view, sensitivity to thickness.
    page = sweep.write_sweep_report(tmp_path / "one").read_text()
    assert page.count("data:image/png;base64,") >= 3 + 2  # 3 Pareto plots, thickness for screen and dda
    assert "Best setting per method and view" in page and "mirror-sphere/front" in page


@pytest.mark.mitsuba
@pytest.mark.slow
def test_resume_skips_finished_cases_and_redoes_killed_ones(tmp_path, monkeypatch):
    spec = sweep.parse_spec(spec_text(cache=tmp_path / "cache"))
    first = sweep.run_sweep(spec, tmp_path / "out", quiet=True)
    cases = tmp_path / "out" / "cases"
    killed, truncated = first.rows[0]["case_id"], first.rows[5]["case_id"]
    # A case killed mid-write leaves only its temporary; a torn copy leaves half a file.
    (cases / f"{killed}.json").rename(cases / f".{killed}.json.x1y2z3.tmp")
    (cases / f"{truncated}.json").write_text((cases / f"{truncated}.json").read_text()[:40])
    ran = []
    original = sweep.run_case
    monkeypatch.setattr(sweep, "run_case", lambda payload: ran.append(payload["case_id"]) or original(payload))
    with pytest.raises(InputError, match="holds a sweep already .*--resume"):
        sweep.run_sweep(spec, tmp_path / "out", quiet=True)
    again = sweep.run_sweep(spec, tmp_path / "out", resume=True, quiet=True)
    assert sorted(ran) == sorted([killed, truncated])
    assert again.summary["skipped"] == 6 and again.summary["ran"] == 2 and again.summary["ok"] == 8
    assert not list(cases.glob(".*.tmp"))
    assert _metric_view(again.rows) == _metric_view(first.rows)
    # A resume of this directory with another spec is refused, and says why.
    other = sweep.parse_spec(spec_text(cache=tmp_path / "cache", grid="thickness = [0.2]"))
    with pytest.raises(InputError, match="was made by another spec"):
        sweep.run_sweep(other, tmp_path / "out", resume=True, quiet=True)


@pytest.mark.mitsuba
@pytest.mark.slow
def test_a_scene_that_fails_to_load_is_a_row_and_the_sweep_goes_on(tmp_path):
    broken = tmp_path / "broken.xml"
    broken.write_text("<scene version='3.0.0'><shape type='nope'/></scene>")
    extra = (f'\n[[scenes]]\nscene = {json.dumps(str(broken))}\n'
             f'\n[[scenes]]\nscene = "no-such-file.xml"\n')
    spec = sweep.parse_spec(spec_text(cache=tmp_path / "cache", extra_scene=extra, grid="thickness = [0.2]"),
                            path=tmp_path / "spec.toml")
    result = sweep.run_sweep(spec, tmp_path / "out", quiet=True)
    assert result.summary["ok"] == 4 and result.summary["failed"] == 4  # 2 views + 2 bad scenes, x 2 methods
    failed = [r for r in result.rows if r["status"] == "failed"]
    assert {r["view_label"] for r in failed} == {f"{broken}/default", "no-such-file.xml/default"}
    assert all(r["error"] and "\n" not in r["error"] for r in failed)
    assert any("file not found" in r["error"] for r in failed)
    assert sorted(result.summary["views_failed"]) == sorted({r["view_label"] for r in failed})
    page = sweep.write_sweep_report(tmp_path / "out").read_text()
    assert "4 failed" in page and "no-such-file.xml/default" in page


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sweep-engines")
    spec = sweep.parse_spec(spec_text(cache=folder / "cache"))
    return spec, folder, sweep.run_sweep(spec, folder / "serial", quiet=True).rows


@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.xdist_group("sweep-engines")  # one worker makes serial_rows once for both
def test_two_workers_give_the_same_table_as_one(serial_rows):
    spec, folder, rows = serial_rows
    pooled = sweep.run_sweep(spec, folder / "pool", workers=2, quiet=True)
    assert pooled.summary["ok"] == 8
    # In worker processes (which of the two takes which case depends on their start-up: not asserted).
    assert os.getpid() not in {r["pid"] for r in pooled.rows}
    assert _metric_view(pooled.rows) == _metric_view(rows)  # SWEEP.engines_identical: to the bit


@pytest.mark.mitsuba
@pytest.mark.slow
@pytest.mark.xdist_group("sweep-engines")  # one worker makes serial_rows once for both
def test_ray_local_gives_the_same_table(serial_rows):
    pytest.importorskip("ray")
    spec, folder, rows = serial_rows
    result = sweep.run_sweep(spec, folder / "ray", workers=2, ray_address="local", quiet=True)
    assert result.summary["ok"] == 8
    assert _metric_view(result.rows) == _metric_view(rows)
    assert json.loads((folder / "ray" / "sweep.json").read_text())["engine"]["kind"] == "ray"


@pytest.mark.mitsuba
@pytest.mark.slow
def test_cli_sweep_and_report(tmp_path, capsys):
    from ssrtruth.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text(spec_text(cache=tmp_path / "cache", grid="thickness = [0.2]",
                              metrics='metrics = ["correct_share_of_visible", "wrong_share"]'))
    assert main(["sweep", str(spec), "-o", str(tmp_path / "out"), "-q"]) == 0
    out = capsys.readouterr()
    assert "4 of 4 cases ok" in out.err
    assert str(tmp_path / "out" / "results.parquet") in out.out
    columns = set(sweep.read_table(tmp_path / "out")[0])
    assert {"correct_share_of_visible", "wrong_share"} <= columns and "composite_mae.ssr" not in columns
    assert main(["sweep-report", str(tmp_path / "out"), "-q"]) == 0
    assert Path(capsys.readouterr().out.strip()).name == "sweep-report.html"
    # A directory holding a sweep, without --resume: one line, status 2.
    assert main(["sweep", str(spec), "-o", str(tmp_path / "out"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a sweep already" in err[0]


def test_the_shipped_example_spec_parses():
    spec = sweep.load_spec(Path(__file__).resolve().parent.parent / "examples" / "sweep.toml")
    # 3 views; screen 4 x 4, dda 4 x 4 x 3, hiz 4 x 4 x 2 settings.
    assert len(spec.views) == 3 and len(spec.cases) == 3 * (16 + 48 + 32)


RASTER_SPEC = f"""\
[sweep]
methods = ["screen"]
sizes = ["{WIDTH}x{HEIGHT}"]
cubemap_size = 16
gbuffer = ["mitsuba", "raster"]
depth_bits = [16, 24]

[[scenes]]
scene = "mirror-sphere"

[grid]
thickness = [0.2]
"""


@pytest.mark.mitsuba
@pytest.mark.slow
def test_raster_gbuffer_that_cannot_be_made_fails_its_cases_only(tmp_path, monkeypatch):
    from ssrtruth import jobs

    def no_gl(*args, **kwargs):
        raise RuntimeError("cannot create an EGL context")

    monkeypatch.setattr(jobs, "_raster_gbuffer", no_gl)  # a machine without GL
    result = sweep.run_sweep(sweep.parse_spec(RASTER_SPEC), tmp_path / "out", quiet=True)
    by_source = {(r["gbuffer"], r["depth_bits"]): r for r in result.rows}
    assert by_source[("mitsuba", None)]["status"] == "ok"
    for bits in (16, 24):
        row = by_source[("raster", bits)]
        assert row["status"] == "failed" and row["error"] == "RuntimeError: cannot create an EGL context"


@pytest.mark.mitsuba
@pytest.mark.gl
@pytest.mark.slow
def test_raster_gbuffer_cases(tmp_path):
    result = sweep.run_sweep(sweep.parse_spec(RASTER_SPEC), tmp_path / "out", quiet=True)
    assert [r["status"] for r in result.rows] == ["ok"] * 3
    cache = next((tmp_path / "out" / "cache").iterdir())
    assert (cache / "raster-16.exr").is_file() and (cache / "raster-24.exr").is_file()
    rows = {(r["gbuffer"], r["depth_bits"]): r for r in result.rows}
    # The same truth scores the three G-buffers over the same reflective pixels.
    assert len({r["reflective_pixels"] for r in rows.values()}) == 1


@pytest.mark.mitsuba
@pytest.mark.gl
@pytest.mark.slow
def test_raster_cases_of_a_layered_grid_get_the_rasterizers_layers(tmp_path):
    spec = RASTER_SPEC.replace('depth_bits = [16, 24]', 'depth_bits = [24]').replace(
        "thickness = [0.2]", 'thickness = [0.2]\nlayers = [1, 2]\nthickness_mode = ["constant", "backface"]')
    result = sweep.run_sweep(sweep.parse_spec(spec), tmp_path / "out", quiet=True)
    assert [r["status"] for r in result.rows] == ["ok"] * 8, [r["error"] for r in result.rows]
    from ssrtruth import exr

    cache = next((tmp_path / "out" / "cache").iterdir())
    raster, _ = exr.load_gbuffer(cache / "raster-24.exr")
    assert raster.has_back_depth and raster.has_second_layer  # rendered by the rasterizer for the grid


@pytest.mark.mitsuba
@pytest.mark.slow
def test_mesh_file_cameras_are_views(tmp_path):
    # A 10 m floor (made a mirror) and a 2 m wall standing on it.
    (tmp_path / "room.obj").write_text("v -5 0 -5\nv 5 0 -5\nv 5 0 5\nv -5 0 5\nv -1 0 -1\nv 1 0 -1\nv 1 2 -1\n"
                                       "v -1 2 -1\nf 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\n")
    (tmp_path / "spec.toml").write_text(textwrap.dedent(f"""\
        [sweep]
        sizes = ["{WIDTH}x{HEIGHT}"]
        cubemap_size = 16
        [[scenes]]
        scene = "room.obj"
        mirror_floor = true
        cameras = [{{ look_from = [0, 1.5, 6], look_at = [0, 0.5, 0], fov = 50 }}, {{ look_from = [3, 1, 5] }}]
        """))
    result = sweep.run_sweep(tmp_path / "spec.toml", tmp_path / "out", quiet=True)
    assert [r["view_label"] for r in result.rows] == ["room.obj/default/camera1", "room.obj/default/camera2"]
    assert [r["status"] for r in result.rows] == ["ok", "ok"] and result.summary["truths_rendered"] == 2
    # Two poses, two truths: the floor covers a different number of pixels in each.
    assert result.rows[0]["reflective_pixels"] != result.rows[1]["reflective_pixels"]


@pytest.mark.mitsuba
@pytest.mark.slow
def test_path_frames_are_the_frames_ssrtruth_path_renders(tmp_path):
    """A sweep's path frames are the same truths as `ssrtruth path`'s frames (same cameras, same G-buffers)."""
    from ssrtruth import exr
    from ssrtruth.temporal.job import run_path

    (tmp_path / "spec.toml").write_text(textwrap.dedent(f"""\
        [sweep]
        sizes = ["{WIDTH}x{HEIGHT}"]
        cubemap_size = 16
        [[scenes]]
        scene = "mirror-sphere"
        views = ["front"]
        path = {{ frames = 3, orbit = 30 }}
        """))
    result = sweep.run_sweep(tmp_path / "spec.toml", tmp_path / "out", quiet=True)
    assert [r["status"] for r in result.rows] == ["ok"] * 3 and result.summary["truths_rendered"] == 3
    assert [r["frame"] for r in result.rows] == [1, 2, 3]
    run_path("mirror-sphere", view="front", frames=3, orbit=30, size=(WIDTH, HEIGHT), cubemap_size=16,
             methods=["screen"], output=tmp_path / "path", video=False, progress=False)
    for row in result.rows:
        cached, cached_meta = exr.load_gbuffer(tmp_path / "out" / "cache" / row["truth_key"] / "gbuffer.exr")
        framed, framed_meta = exr.load_gbuffer(tmp_path / "path" / f"frame-{row['frame']:04d}" / "gbuffer.exr")
        assert cached_meta["camera"] == framed_meta["camera"]
        # Bit-identical: the path renders its frames with the camera as kernel inputs, the sweep with the
        # camera baked in, and the two give the same G-buffer (measured identical, mirror-sphere 64x48).
        assert (cached.depth == framed.depth).all() and (cached.reflective == framed.reflective).all()
    # The frames differ from each other: the orbit moves the camera.
    reflective = [r["reflective_pixels"] for r in result.rows]
    assert len(set(reflective)) > 1, reflective
