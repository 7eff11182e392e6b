"""Regenerate the README pictures: `make docs-images`."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ssrtruth import gt, images
from ssrtruth.classes import classify

OUT = Path(__file__).resolve().parent.parent / "docs" / "images"


def panel(scene: str, view: str, size=(480, 270)) -> Path:
    loaded = gt.load_scene(scene)
    gbuffer, truth = gt.render_views(loaded, view=view, size=size)
    exposure = images.auto_exposure(truth.composite)
    gap = np.ones((size[1], 6, 3))
    row = np.concatenate([images.tonemap(gbuffer.color, exposure=exposure), gap,
                          images.tonemap(truth.reflection, exposure=exposure), gap,
                          images.tonemap(truth.composite, exposure=exposure)], axis=1)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{scene}-{view}.png"
    images.save_png(path, row)
    return path


def class_map(scene: str, view: str, size=(640, 360)) -> Path:
    from ssrtruth import figures, ssr

    loaded = gt.load_scene(scene)
    gbuffer, truth = gt.render_views(loaded, view=view, size=size)
    classes = classify(gbuffer, truth, ssr.trace(gbuffer, method="screen"))
    path = OUT / f"{scene}-classes.png"
    figures.save_class_map(path, classes, title=f"{scene} / {view}: screen")
    return path


def raster_panel(scene: str, view: str, size=(480, 270)) -> Path:
    """Mitsuba's truth composite next to the moderngl pipeline's SSR+PCCM composite."""
    from ssrtruth.raster.pipeline import pipeline

    loaded = gt.load_scene(scene)
    gbuffer, truth, cubemap = gt.render(loaded, view=view, size=size, cubemap_size=128)
    result = pipeline(loaded, view, size, methods=["screen"], cubemap=cubemap)
    exposure = images.auto_exposure(truth.composite)
    gap = np.ones((size[1], 6, 3))
    row = np.concatenate([images.tonemap(truth.composite, exposure=exposure), gap,
                          images.tonemap(result.composites["screen"], exposure=exposure)], axis=1)
    path = OUT / f"raster-{scene}-{view}.png"
    images.save_png(path, row)
    return path


if __name__ == "__main__":
    for scene, view in [("mirror-sphere", "front"), ("atrium", "nave"), ("table-room", "table")]:
        print(panel(scene, view), file=sys.stderr)
    print(class_map("atrium", "nave"), file=sys.stderr)
    print(raster_panel("table-room", "table"), file=sys.stderr)
