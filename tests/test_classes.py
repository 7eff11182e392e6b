"""SSR's outcome against the truth's category: classes that cannot contradict each other."""

from __future__ import annotations

import numpy as np
import pytest

from ssrtruth.categories import Category
from ssrtruth.classes import MISSES, OUTCOME_NAMES, Outcome, classify
from ssrtruth.vocabulary import EndReason


@pytest.fixture(scope="module")
def classified(gt, render_cache):
    """Classes of every SSR method on every bundled view at the tests' size."""
    from ssrtruth import ssr
    from ssrtruth.vocabulary import METHOD_NAMES

    out = {}
    for scene in gt.bundled_scenes():
        for view in render_cache.scene(scene).views:
            gbuffer, truth = render_cache.views(scene, view)
            for method in METHOD_NAMES:
                trace = ssr.trace(gbuffer, method=method)
                out[scene, view, method] = (gbuffer, truth, trace, classify(gbuffer, truth, trace))
    return out


def test_correct_only_where_the_gbuffer_holds_the_answer(classified):
    # DESIGN: `correct` implies category `visible`, on every bundled scene and view.
    for key, (gbuffer, _, _, classes) in classified.items():
        correct = classes.outcome == Outcome.CORRECT
        outside = correct & (classes.category != Category.VISIBLE)
        assert not outside.any(), f"{key}: {int(outside.sum())} correct pixels outside 'visible'"
        assert correct.any(), f"{key}: no correct pixel at all (the test would be vacuous)"


def test_every_miss_has_its_march_reason(classified):
    reason_of = {Outcome.BUDGET: EndReason.BUDGET, Outcome.OFFSCREEN: EndReason.OFFSCREEN,
                 Outcome.END: EndReason.END, Outcome.THICKNESS: EndReason.THICKNESS}
    for key, (gbuffer, _, trace, classes) in classified.items():
        reflective = gbuffer.reflective
        misses = reflective & ~trace.hit
        assert np.all(np.isin(classes.outcome[misses], [int(o) for o in reason_of])), key
        for outcome, reason in reason_of.items():
            cell = reflective & (classes.outcome == outcome)
            assert np.all(trace.end_reason[cell] == reason), (key, OUTCOME_NAMES[outcome])
        # Hits are correct or wrong, never a miss.
        assert not np.any(np.isin(classes.outcome[reflective & trace.hit], [int(o) for o in MISSES])), key


def test_mirror_sphere_wrong_share(classified):
    # The audit: with correct implying visible (the back faces of the
    # spheres' silhouettes no longer count as correct) mirror-sphere's front
    # view reads about 2.5 % wrong hits at 320x180, not 0.8 %. Measured
    # 2.50 % (2026-12-15, llvm_ad_rgb, the tests' 320x180 render).
    gbuffer, _, trace, classes = classified["mirror-sphere", "front", "screen"]
    reflective = gbuffer.reflective
    wrong = np.count_nonzero(reflective & (classes.outcome == Outcome.WRONG)) / np.count_nonzero(reflective)
    assert 0.02 <= wrong <= 0.03
