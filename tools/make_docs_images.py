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
    composite = figures.display_image(truth.composite, exposure=images.auto_exposure(truth.composite))
    figures.save_class_map(path, classes, title=f"{scene} / {view}: screen",
                           background=figures.dimmed_image(composite))
    return path


def method_class_maps(scene: str, view: str, size=(640, 360)) -> list[Path]:
    """One class map per SSR method (default options) on the same view, over the dimmed composite."""
    from ssrtruth import figures, ssr
    from ssrtruth.vocabulary import METHODS

    loaded = gt.load_scene(scene)
    gbuffer, truth = gt.render_views(loaded, view=view, size=size)
    background = figures.dimmed_image(figures.display_image(truth.composite,
                                                            exposure=images.auto_exposure(truth.composite)))
    paths = []
    for method in METHODS:
        classes = classify(gbuffer, truth, ssr.trace(gbuffer, method=method))
        path = OUT / f"{scene}-classes-{method}.png"
        figures.save_class_map(path, classes, title=f"{scene} / {view}: {method}", background=background)
        paths.append(path)
    return paths


def report_screenshot(scene: str, view: str, size=(1280, 720)) -> Path:
    """The first screen of the report page of `ssrtruth run SCENE` (both methods), in headless Chromium."""
    import subprocess
    import tempfile

    from ssrtruth import report, ssr
    from ssrtruth.jobs import RenderDirectory
    from ssrtruth.outputs import ground_truth_metadata, write_report

    loaded = gt.load_scene(scene)
    gbuffer, truth, cubemap = gt.render(loaded, view=view, size=size, cubemap_size=128)
    traces = {m: (ssr.trace(gbuffer, method=m), {}) for m in ("screen", "view")}
    inputs = RenderDirectory(directory=Path("."), gbuffer=gbuffer, truth=truth, cubemap=cubemap, traces=traces,
                             metadata=ground_truth_metadata(loaded, view, truth=truth))
    path = OUT / f"report-{scene}.png"
    with tempfile.TemporaryDirectory() as folder:
        page = write_report(folder, report.build_report(inputs, perceptual=False))
        subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={folder}/profile", "--hide-scrollbars", "--window-size=1320,1020",
                        "--virtual-time-budget=10000", f"--screenshot={path}", page.resolve().as_uri()],
                       check=True, capture_output=True, timeout=300)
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


def glossy_panel(scene: str = "glossy-strips", view: str = "strips", size=(480, 270)) -> Path:
    """The glossy truth's reflection next to what each glossy SSR mode reflects (screen march, SSR+PCCM),
    on the same rough floor: truth | none (mirror ray) | mip | stochastic (4 rays)."""
    from ssrtruth import fallback, ssr
    from ssrtruth.ssr_params import SSRParams

    loaded = gt.load_scene(scene)
    gbuffer, truth, cubemap = gt.render(loaded, view=view, size=size, cubemap_size=128)
    exposure = images.auto_exposure(truth.composite)
    rough = gbuffer.reflective & (gbuffer.roughness > 0)
    row = [np.where(rough[..., None], truth.reference, 0.0)]
    for mode in ("none", "mip", "stochastic"):
        trace = ssr.trace(gbuffer, method="screen", params=SSRParams(glossy=mode))
        resolved = fallback.resolve_variants(gbuffer, trace, cubemap, blend_mode="fade")
        row.append(np.where(rough[..., None], resolved.reflection["ssr+pccm"], 0.0))
    gap = np.ones((size[1], 6, 3))
    pieces = []
    for image in row:
        pieces += [images.tonemap(image, exposure=exposure), gap]
    path = OUT / f"{scene}-glossy-modes.png"
    images.save_png(path, np.concatenate(pieces[:-1], axis=1))
    return path


if __name__ == "__main__":
    print(glossy_panel(), file=sys.stderr)
    for scene, view in [("mirror-sphere", "front"), ("atrium", "nave"), ("table-room", "table")]:
        print(panel(scene, view), file=sys.stderr)
    print(class_map("atrium", "nave"), file=sys.stderr)
    for written in method_class_maps("atrium", "nave"):
        print(written, file=sys.stderr)
    print(report_screenshot("atrium", "nave"), file=sys.stderr)
    print(raster_panel("table-room", "table"), file=sys.stderr)
