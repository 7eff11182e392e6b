"""Measure the accuracy figures the tests bound: `make accuracy-references`.

Writes tests/accuracy_measured.json: for every bundled scene x view x SSR
method at the tests' size (320x180, cubemap 32^2, default parameters and
tolerances), the metrics that tests/test_accuracy.py bounds. The tests apply
their stated margins to these values; regenerate this file with this command
(never by hand) when an intended change moves them, and say why in the commit.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ssrtruth import errors, gt, ssr
from ssrtruth.vocabulary import METHOD_NAMES

SIZE = (320, 180)
CUBEMAP = 32
OUT = Path(__file__).resolve().parent.parent / "tests" / "accuracy_measured.json"
KEYS = ("correct_share_of_visible", "wrong_share", "recovered.ssr+cm.escaped", "recovered.ssr+pccm.escaped",
        "recovered.ssr+cm.offscreen", "recovered.ssr+pccm.offscreen")


def measure() -> dict:
    from ssrtruth.testing import metric_value

    out = {"size": list(SIZE), "cubemap": CUBEMAP, "values": {}}
    for name in gt.bundled_scenes():
        scene = gt.load_scene(name)
        for view in scene.views:
            gbuffer, truth, cubemap = gt.render(scene, view=view, size=SIZE, cubemap_size=CUBEMAP)
            shared = {}
            for method in METHOD_NAMES:
                result = ssr.trace(gbuffer, method=method)
                metrics, _, _ = errors.compare(gbuffer, truth, result, cubemap, shared=shared)
                values = {key: metric_value(metrics, key) for key in KEYS}
                out["values"][f"{name}/{view}/{method}"] = values
                print(f"{name}/{view}/{method}: " + ", ".join(
                    f"{k}={v:.4f}" if v is not None else f"{k}=None" for k, v in values.items()), file=sys.stderr)
    return out


if __name__ == "__main__":
    OUT.write_text(json.dumps(measure(), indent=1, sort_keys=True) + "\n")
    print(OUT)
