"""``ssrtruth path --glossy stochastic --accumulate`` on rendered frames (issue 16, item 4): a rough-gold floor
(tests/glossy_scene.py), one lobe ray per pixel so that the per-frame noise is large."""

from __future__ import annotations

import json

import numpy as np
import pytest

from glossy_scene import write_glossy_scene
from ssrtruth.exr import read_exr
from ssrtruth.ssr_params import SSRParams
from ssrtruth.temporal.accumulate import AccumulationParams
from ssrtruth.temporal.job import run_path
from tolerances import ACCUMULATE

pytestmark = [pytest.mark.mitsuba, pytest.mark.slow]

SIZE = (96, 64)
SSR_VARIANTS = ("ssr", "ssr+cm", "ssr+pccm")


def _run(tmp_path, *, orbit: float, frames: int):
    scene = write_glossy_scene(tmp_path, 0.2)
    return run_path(str(scene), frames=frames, orbit=orbit, size=SIZE, cubemap_size=8, output=tmp_path / "out",
                    progress=False, methods=("screen",), glossy_samples=64, video=False,
                    params=SSRParams(glossy="stochastic", glossy_rays=1), accumulate=AccumulationParams())


def test_a_static_camera_accumulates_every_frame_and_steadies_the_noise(tmp_path):
    result = _run(tmp_path, orbit=0.0, frames=4)
    plain = {row.frame: row for row in result.rows if row.method == "screen"}
    accumulated = {row.frame: row for row in result.rows if row.method == "screen-accumulated"}
    assert sorted(plain) == sorted(accumulated) == [1, 2, 3, 4]
    # Frame 1 has no history: the accumulated variant is the frame's trace itself.
    assert accumulated[1].error == plain[1].error and accumulated[1].history_reset == accumulated[1].reflective
    for frame in (2, 3, 4):
        mine, theirs = accumulated[frame], plain[frame]
        assert mine.accumulated_of == "screen" and mine.history_reset == 0 and mine.mean_history == frame
        for variant in SSR_VARIANTS:
            # A new seed every frame: the per-frame trace flickers on the rough floor; the average moves by
            # 1/n of that.
            assert theirs.temporal_error[variant] > 0
            assert mine.temporal_error[variant] < ACCUMULATE.static_temporal_ratio * theirs.temporal_error[variant], \
                (frame, variant)
        assert mine.temporal_error["cm"] == theirs.temporal_error["cm"] == 0.0  # no SSR in it
    summary = result.summary["screen-accumulated"]
    assert summary["accumulated_of"] == "screen" and summary["history_reset_rate"] == 0.0
    # Averaging seeds moves the colour towards the truth: measured 0.84 (4 frames of 1 ray).
    assert summary["error_ratio"]["ssr+pccm"] < 1.0
    assert summary["error_ratio"]["cm"] == 1.0
    out = result.directory
    channels, header = read_exr(out / "frame-0002" / "accumulated-screen.exr")
    assert header["kind"] == "accumulated"
    reflective = channels["confidence.A"] > 0
    assert reflective.any()
    np.testing.assert_array_equal(channels["history.I"][reflective], 2)
    np.testing.assert_array_equal(channels["reset.A"], 0.0)
    document = json.loads((out / "path.json").read_text())
    assert document["settings"]["accumulate"]["alpha"] == 0.1
    assert "screen-accumulated" in document["summary"]
    assert "Temporal accumulation" in (out / "path.html").read_text()
    assert sum(",screen-accumulated," in line for line in (out / "metrics.csv").read_text().splitlines()) == 4


def test_a_moving_camera_restarts_the_history_where_points_come_into_view(tmp_path):
    result = _run(tmp_path, orbit=12.0, frames=3)
    later = [row for row in result.rows if row.method == "screen-accumulated" and row.frame > 1]
    # Every disoccluded pixel starts over, and more do (footprints reaching off the floor or the screen):
    # measured 170 and 157 resets of 2333 and 2310 reflective pixels, 82 and 73 of them disoccluded.
    assert all(row.history_reset >= row.disoccluded > 0 for row in later)
    assert all(row.history_reset < 0.5 * row.reflective for row in later)  # most of the floor is still seen
    assert all(row.fresh == row.reflective and row.fresh_error for row in later)  # under 4 frames: all fresh
    assert result.summary["screen-accumulated"]["fresh_error_excess"]["ssr+pccm"] is not None
