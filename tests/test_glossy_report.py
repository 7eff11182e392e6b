"""The report's glossy section (issue 14, item 3): glossy SSR modes scored against the glossy truth by
roughness bin, the lobe's categories, FLIP, and the stochastic mode's bias/noise split, on the bundled
glossy-strips scene (rough aluminium strips, alpha 0.02-0.5)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from ssrtruth import exr
from ssrtruth.glossy_metrics import ROUGHNESS_BINS, GlossyMetrics, glossy_metrics, noise_split
from ssrtruth.metrics import Report

from tolerances import GLOSSY_REPORT

pytestmark = [pytest.mark.mitsuba, pytest.mark.xdist_group("test_glossy_report.render")]


@pytest.fixture(scope="module")
def glossy_render(tmp_path_factory):
    from ssrtruth.jobs import render_directory

    directory = tmp_path_factory.mktemp("glossy")
    render_directory(directory, "glossy-strips", size=(96, 54), cubemap_size=16, samples=4,
                     glossy_samples=GLOSSY_REPORT.lobe_samples)
    return directory


@pytest.fixture(scope="module")
def scored(glossy_render, tmp_path_factory):
    """Reports of the same render traced with each glossy mode."""
    from ssrtruth.jobs import compare_directory, trace_directory
    from ssrtruth.ssr_params import SSRParams

    out = {}
    for mode in ("none", "mip", "stochastic"):
        directory = tmp_path_factory.mktemp(mode)
        shutil.copytree(glossy_render, directory, dirs_exist_ok=True)
        trace_directory(directory, method="screen", params=SSRParams(glossy=mode))
        compare_directory(directory, perceptual=True)
        out[mode] = (directory, json.loads((directory / "report.json").read_text()))
    return out


def test_every_mode_gets_a_glossy_section_by_roughness(scored):
    for mode, (directory, report) in scored.items():
        glossy = report["methods"]["screen"]["glossy"]
        assert glossy["mode"] == mode
        gbuffer, _ = exr.load_gbuffer(directory / "gbuffer.exr")
        rough = gbuffer.reflective & (gbuffer.roughness > 0)
        assert glossy["pixels"] == int(rough.sum()) > 0
        assert sum(b["pixels"] for b in glossy["bins"]) == glossy["pixels"]
        # The strips are alpha 0.02, 0.05, 0.1, 0.2, 0.35, 0.5 (float32): bins (0, 0.05] (two strips),
        # (0.05, 0.15], (0.15, 0.3], (0.3, 0.6] have pixels, > 0.6 none (left out).
        assert [b["label"] for b in glossy["bins"]] == ["0-0.05", "0.05-0.15", "0.15-0.3", "0.3-0.6"]
        for entry in glossy["bins"]:
            assert sum(entry["lobe_shares"].values()) == pytest.approx(1.0, abs=GLOSSY_REPORT.share_sum)
            assert entry["flip"] is not None and 0 <= entry["flip"] <= 1
        # Rougher lobes reach the sky more often (the room is open on one side).
        escaped = [b["lobe_shares"]["escaped"] for b in glossy["bins"]]
        assert escaped[-1] > escaped[0]
        page = (directory / "report.html").read_text()
        assert "glossy-bins" in page
        # The scene section says the truth is the glossy truth here, not the mirror ray.
        import markupsafe

        from ssrtruth.report import GLOSSY_TRUTH_NOTE
        assert markupsafe.escape(GLOSSY_TRUTH_NOTE) in page and report["shading"]["glossy_samples"] == GLOSSY_REPORT.lobe_samples
        # report.json reads back with its glossy section.
        assert Report.from_dict(report).methods["screen"].glossy.pixels == glossy["pixels"]


def test_glossy_modes_beat_the_mirror_ray_on_rough_pixels(scored):
    # Measured 2026-12-17 at 160x90 (16 lobe samples, 4 light samples): ssr+pccm MAE 0.172 (none),
    # 0.156 (mip), 0.151 (stochastic, 4 rays).
    error = {mode: report["methods"]["screen"]["glossy"]["reflection_error"]["ssr+pccm"]
             for mode, (_, report) in scored.items()}
    assert error["mip"] < error["none"] and error["stochastic"] < error["none"], error


def test_the_stochastic_split_adds_up(scored):
    _, report = scored["stochastic"]
    split = report["methods"]["screen"]["glossy"]["noise"]
    assert split["seeds"] == 4 and split["variant"] == "ssr+pccm"
    assert split["variance"] > 0 and split["bias_squared"] > 0
    # One seed's mean squared error is, in expectation, bias^2 + the variance over seeds + the truth's own.
    total = split["bias_squared"] + split["variance"] + split["truth_variance"]
    assert abs(split["mean_squared_error"] - total) <= GLOSSY_REPORT.split_relative * total
    for mode in ("none", "mip"):
        assert scored[mode][1]["methods"]["screen"]["glossy"]["noise"] is None


def test_no_section_without_the_glossy_truth(tmp_path):
    from ssrtruth.jobs import run

    _, report = run("mirror-sphere", size=(48, 27), output=tmp_path / "out", perceptual=False, cubemap_size=8,
                    samples=1)
    assert report.methods["screen"].glossy is None
    assert "glossy" not in json.loads((tmp_path / "out" / "report.json").read_text())["methods"]["screen"]


def test_the_metrics_on_hand_made_arrays():
    """Known answers: two bins, a reflection off by 0.1 in one and exact in the other; three seeds of
    0.1, 0.2, 0.3 above the truth give bias 0.2 and variance 0.01."""
    from types import SimpleNamespace

    # The float32 roughness 0.05 sits on an edge: it belongs to (0, 0.05], as a cut-off of 0.05 keeps it.
    roughness = np.array([[0.02, 0.05, 0.4, 0.0]], np.float32)
    gbuffer = SimpleNamespace(roughness=roughness, reflective=np.array([[True, True, True, False]]))
    reference = np.zeros((1, 4, 3), np.float32)
    truth = SimpleNamespace(has_glossy=True, glossy=reference, glossy_stderr=np.full((1, 4, 3), 0.01, np.float32),
                            lobe_shares=np.tile(np.array([0, 0, 0, 0, 1], np.float32), (1, 4, 1)))
    layer = np.zeros((1, 4, 3), np.float32)
    layer[0, :2] = 0.1
    metrics = glossy_metrics(gbuffer, truth, {"ssr": layer})
    assert isinstance(metrics, GlossyMetrics) and metrics.pixels == 3
    assert [(b.low, b.high, b.pixels) for b in metrics.bins] == [(0.0, 0.05, 2), (0.3, 0.6, 1)]
    assert metrics.bins[0].reflection_error["ssr"] == pytest.approx(0.1)
    assert metrics.bins[1].reflection_error["ssr"] == 0.0
    assert metrics.reflection_error["ssr"] == pytest.approx(0.2 / 3)
    assert metrics.bins[0].lobe_shares["visible"] == 1.0 and metrics.bins[0].truth_stderr == pytest.approx(0.01)
    assert ROUGHNESS_BINS[-1] == float("inf")
    seeded = [np.full((1, 4, 3), value, np.float32) for value in (0.1, 0.2, 0.3)]
    split = noise_split(gbuffer, truth, seeded, variant="ssr")
    # (0.2)^2 of the seeds' mean, less variance / 3 and the truth's 1e-4.
    assert split.bias_squared == pytest.approx(0.04 - 0.01 / 3 - 1e-4) and split.variance == pytest.approx(0.01)
    assert split.mean_squared_error == pytest.approx(0.01) and split.truth_variance == pytest.approx(1e-4)
    assert GlossyMetrics.from_dict(metrics.to_dict()) == metrics
