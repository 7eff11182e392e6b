"""`ssrtruth run` takes every option of `render` and `trace`, states them in the report, and warns when a
setting binds (:func:`ssrtruth.report.setting_warnings`, in the report and on stderr).

The warnings are checked on the hand-made wall of ``test_metrics_truthful`` (numpy only: a 16 x 12 wall
5 m in front of an identity camera, its bottom four rows reflective, columns 8-11 escaped), then through
the command line on the tiny scene of ``scene_files`` at 64 x 36 (a few seconds each).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scene_files import write_scene
from test_cli_errors import assert_one_line_error, run_cli
from test_metrics_truthful import H, W, make_trace, make_view

from ssrtruth import errors, report
from ssrtruth.buffers import Cubemap
from ssrtruth.vocabulary import EndReason


def cubemap_at(probe, bound=10.0):
    return Cubemap(faces=np.full((6, 2, 2, 3), 0.5, np.float32), probe=np.asarray(probe, np.float64),
                   proxy_min=-np.full(3, bound), proxy_max=np.full(3, bound))


def wall_metrics(reason, *, fallback=None, max_steps=None):
    """The wall's metrics with every reflective ray ended by ``reason`` (no hit)."""
    gbuffer, truth = make_view()
    metrics, _, _ = errors.compare(gbuffer, truth, make_trace(gbuffer, np.full((H, W), reason)), cubemap_at((0, 0, 0)),
                                   perceptual=False)
    params = dict(metrics.params, **({} if max_steps is None else {"max_steps": max_steps}))
    return gbuffer, dataclasses.replace(metrics, fallback=fallback, params=params)


# ----------------------------------------------------------------- the warnings, on synthetic inputs

def test_no_warning_when_no_setting_binds():
    gbuffer, metrics = wall_metrics(EndReason.OFFSCREEN, fallback="pccm")
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"screen": metrics}) == []


def test_the_step_budget_binds():
    gbuffer, metrics = wall_metrics(EndReason.BUDGET, max_steps=512)
    assert metrics.shares.outcome["none: budget"] == 1.0
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"screen": metrics}) == [
        "screen: the step budget (--max-steps 512) ended 100.0 % of rays on screen; raise it or use auto"]
    # With the auto budget (max(W, H) = 16 here) the advice is a larger number.
    gbuffer, metrics = wall_metrics(EndReason.BUDGET)
    assert metrics.params["max_steps"] == max(W, H)
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"view": metrics}) == [
        ("view: the step budget (--max-steps auto: 16, max(W, H)) ended 100.0 % of rays on screen; raise it with "
         "--max-steps N")]


def test_the_trace_alone_tells_the_budget():
    gbuffer, _ = make_view()
    reasons = np.full((H, W), EndReason.OFFSCREEN)
    reasons[8, :3] = EndReason.BUDGET  # 3 of the 64 reflective pixels
    trace = make_trace(gbuffer, reasons)
    assert report.trace_warnings(gbuffer, trace) == [
        ("screen: the step budget (--max-steps auto: 16, max(W, H)) ended 4.7 % of rays on screen; raise it with "
         "--max-steps N")]
    assert report.trace_warnings(gbuffer, make_trace(gbuffer, np.full((H, W), EndReason.END))) == []


def test_the_budget_warns_only_above_one_percent():
    gbuffer, metrics = wall_metrics(EndReason.BUDGET, max_steps=64)
    at_one = dataclasses.replace(metrics, shares=dataclasses.replace(
        metrics.shares, outcome=dict(metrics.shares.outcome, **{"none: budget": 0.01})))
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"screen": at_one}) == []
    above = dataclasses.replace(at_one, shares=dataclasses.replace(
        at_one.shares, outcome=dict(at_one.shares.outcome, **{"none: budget": 0.0101})))
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"screen": above}) == [
        "screen: the step budget (--max-steps 64) ended 1.0 % of rays on screen; raise it or use auto"]


def test_escaped_rays_without_a_fallback():
    gbuffer, metrics = wall_metrics(EndReason.OFFSCREEN, fallback="none")
    assert metrics.shares.category["escaped"] == 0.25  # columns 8-11 of 16
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"screen": metrics}) == [
        ("screen: --fallback none while 25.0 % of rays escape the scene: their reflection is black; use "
         "--fallback pccm or cm")]
    # Without escaped rays, no fallback is fine.
    gbuffer, truth = make_view()
    truth.hit[:, 8:12] = True
    truth.hit_position[:, 8:12] = (0.0, 0.0, 3.0)
    truth.hit_geometric_normal[:, 8:12] = (0.0, 0.0, 1.0)
    metrics, _, _ = errors.compare(gbuffer, truth, make_trace(gbuffer, np.full((H, W), EndReason.OFFSCREEN)),
                                   cubemap_at((0, 0, 0)), perceptual=False)
    assert metrics.shares.category["escaped"] == 0
    metrics = dataclasses.replace(metrics, fallback="none")
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"screen": metrics}) == []


def test_a_probe_outside_the_bounds():
    gbuffer, metrics = wall_metrics(EndReason.OFFSCREEN)
    assert report.setting_warnings(gbuffer, cubemap_at((0, 12.5, 0)), {"screen": metrics}) == [
        ("the cubemap probe (0, 12.5, 0) is outside the scene's bounds (-10, -10, -10) .. (10, 10, 10): the cubemap "
         "sees the scene from outside; move it with --probe X,Y,Z")]


def test_a_probe_under_the_reflective_surface():
    gbuffer, metrics = wall_metrics(EndReason.OFFSCREEN)
    gbuffer.shape_names = ("left", "right")
    # The wall is the plane z = -5 facing the camera (+z); z = -6 is behind it, inside the bounds.
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, -6)), {"screen": metrics}) == [
        f"the cubemap probe (0, 0, -6) is under the reflective surface {name!r} (1 behind its plane, away from the "
        "camera): the cubemap sees it from below; move it with --probe X,Y,Z" for name in ("left", "right")]
    # On the plane's camera side: no warning; a curved reflective surface is never "under".
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, -4)), {"screen": metrics}) == []
    bent = gbuffer.normal.copy()
    bent[8:, :, 0] = np.linspace(-0.5, 0.5, W)[None, :]
    bent /= np.linalg.norm(bent, axis=-1, keepdims=True)
    gbuffer.normal = bent.astype(np.float32)
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, -6)), {"screen": metrics}) == []


def test_a_scene_without_light():
    gbuffer, metrics = wall_metrics(EndReason.OFFSCREEN)
    gbuffer.color = np.zeros_like(gbuffer.color)
    gbuffer.color[0, 0] = 1.0  # an invalid pixel (the sky) does not count
    gbuffer.valid = gbuffer.valid.copy()
    gbuffer.valid[0, 0] = False
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"screen": metrics}) == [
        report.NO_LIGHT_WARNING]
    assert report.NO_LIGHT_WARNING == ("the scene has no light reaching the camera: every radiance is 0, errors "
                                       "read 0")
    gbuffer.color[5, 5] = 1e-5  # one lit pixel is light
    assert report.setting_warnings(gbuffer, cubemap_at((0, 0, 0)), {"screen": metrics}) == []


# ----------------------------------------------------------------- through the command line

#: Every render and trace option, none at its default.
OPTIONS = ["--max-steps", "6", "--thickness", "0.35", "--binary-steps", "3", "--view-step", "0.4",
           "--max-distance", "30", "--depth", "ndc", "--edge-fade", "0.05", "--blend", "binary", "--fallback", "none",
           "--blur", "0.5", "--cubemap-size", "6", "--probe", "0,-1,0", "--samples", "2"]


@pytest.fixture(scope="module")
def optioned_run(tmp_path_factory):
    import contextlib
    import io

    from ssrtruth.cli import main

    folder = tmp_path_factory.mktemp("options")
    out = folder / "out"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["run", str(write_scene(folder)), "--size", "64x36", "--fast", "-q", "-o", str(out), *OPTIONS])
    assert code == 0, stderr.getvalue()
    return out, stdout.getvalue(), stderr.getvalue()


@pytest.mark.mitsuba
def test_run_applies_and_states_every_option(optioned_run):
    from ssrtruth import exr

    out, stdout, _ = optioned_run
    data = json.loads((out / "report.json").read_text())
    assert data["cubemap"]["size"] == 6 and data["cubemap"]["probe"] == [0.0, -1.0, 0.0]
    assert data["shading"]["samples"] == 2
    for method in ("screen", "view"):
        metrics = data["methods"][method]
        assert {k: metrics["params"][k] for k in ("max_steps", "thickness", "binary_steps", "view_step",
                                                  "max_distance", "depth", "edge_fade")} == {
            "max_steps": 6, "thickness": 0.35, "binary_steps": 3, "view_step": 0.4, "max_distance": 30.0,
            "depth": "ndc", "edge_fade": 0.05}
        assert (metrics["fallback"], metrics["blend"], metrics["blur"]) == ("none", "binary", 0.5)
        trace, meta, _ = exr.load_trace(out / f"ssr-{method}.exr")
        assert trace.params.max_steps == 6 and meta["fallback"] == "none"
        assert int(trace.march_steps.max()) <= 6
    cubemap, _ = exr.load_cubemap(out / "cubemap.exr")
    assert cubemap.resolution == 6 and cubemap.probe.tolist() == [0.0, -1.0, 0.0]
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "fallback = none; blend = binary; blur = 0.5" in html
    assert "6 texels per face, probe (0, -1, 0)" in html
    assert stdout == f"report: {out / 'report.html'}\n"


@pytest.mark.mitsuba
def test_run_warns_on_stderr_and_in_the_report(optioned_run):
    out, _, stderr = optioned_run
    data = json.loads((out / "report.json").read_text())
    warnings = data["warnings"]
    # The probe is under the floor (y = 0) and below the scene's bounds; the budget of 6 steps and no
    # fallback bind for both methods.
    assert warnings[0].startswith("the cubemap probe (0, -1, 0) is outside the scene's bounds (-10, 0, -10) .. ")
    assert warnings[1].startswith("the cubemap probe (0, -1, 0) is under the reflective surface 'floor' (1 behind")
    for method in ("screen", "view"):
        assert any(w.startswith(f"{method}: the step budget (--max-steps 6) ended ") for w in warnings), warnings
        assert any(w.startswith(f"{method}: --fallback none while ") for w in warnings), warnings
    printed = [line for line in stderr.splitlines() if line.startswith("ssrtruth: warning: ")]
    assert printed == [f"ssrtruth: warning: {w}" for w in warnings]
    assert "[" not in stderr  # -q: no progress lines, the warnings still shown
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.index('class="warnings"') < html.index('<table class="meta">')


@pytest.mark.mitsuba
def test_a_scene_without_light_warns(capsys, tmp_path):
    dark = tmp_path / "dark.xml"
    text = write_scene(tmp_path).read_text()
    start = text.index("<emitter")
    dark.write_text(text[:start] + text[text.rindex("</emitter>") + len("</emitter>"):])
    assert "emitter" not in dark.read_text()
    code, _, err = run_cli(capsys, "run", dark, "--size", "32x18", "--cubemap-size", "4", "--fast", "-q",
                           "-o", tmp_path / "out")
    assert code == 0, err
    assert f"ssrtruth: warning: {report.NO_LIGHT_WARNING}" in err.splitlines()
    assert report.NO_LIGHT_WARNING in json.loads((tmp_path / "out" / "report.json").read_text())["warnings"]


@pytest.mark.parametrize("args, fragment", [
    (["--max-steps", "0"], "--max-steps 0: must be an integer between 1 and"),
    (["--thickness", "-1"], "--thickness -1.0: must be a finite number >= 0"),
    (["--binary-steps", "99"], "--binary-steps 99"),
    (["--edge-fade", "0.9"], "--edge-fade 0.9: must be between 0 and 0.5"),
    (["--blur", "nan"], "--blur nan: must be a finite number >= 0"),
    (["--cubemap-size", "0"], "--cubemap-size 0: must be an integer between 1 and 4096"),
    (["--probe", "1,2"], "--probe '1,2': expected X,Y,Z"),
    (["--probe", "-1,2"], "--probe '-1,2': expected X,Y,Z"),
    (["--probe", "0,nan,0"], "--probe '0,nan,0': expected X,Y,Z, three finite numbers"),
    (["--fallback", "sky"], "invalid choice: 'sky'"),
    (["--samples", "0"], "--samples 0"),
])
def test_run_refuses_bad_options_before_any_work(capsys, tmp_path, args, fragment):
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", write_scene(tmp_path), "--size", "32x18", "-o", out, *args)
    assert_one_line_error(code, err, fragment)
    assert not out.exists() or not any(out.iterdir())


def test_run_shares_the_option_definitions_of_render_and_trace():
    from ssrtruth.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices

    def options(name):
        return {action.dest: (action.option_strings, action.default, action.choices, action.help, action.metavar)
                for action in commands[name]._actions if action.option_strings}

    run, render, trace = options("run"), options("render"), options("trace")
    for dest in ("max_steps", "thickness", "binary_steps", "view_step", "max_distance", "depth", "edge_fade",
                 "fallback", "blend", "blur"):
        assert run[dest] == trace[dest], dest
    for dest in ("cubemap_size", "probe", "samples", "view", "size", "mirror", "mirror_floor", "look_from",
                 "look_at", "fov"):
        assert run[dest] == render[dest], dest


def test_the_run_job_takes_the_options_as_keyword_arguments():
    import inspect

    from ssrtruth.jobs import run

    parameters = inspect.signature(run).parameters
    for name, default in (("params", None), ("fallback", "pccm"), ("blend", "fade"), ("blur", 0.0),
                          ("cubemap_size", 256), ("probe", None), ("samples", None)):
        assert parameters[name].kind is inspect.Parameter.KEYWORD_ONLY and parameters[name].default == default
