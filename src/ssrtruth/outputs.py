"""Writing a render's outputs: named-layer EXRs and preview PNGs, all or nothing."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import images
from .atomic import OutputSet, prepare_output_dir
from .buffers import Cubemap, GBuffer, Truth
from .exr import save_cubemap, save_gbuffer, save_truth

__all__ = ["write_ground_truth", "versions", "GROUND_TRUTH_FILES"]

#: What ``ssrtruth render`` writes, file -> what it holds.
GROUND_TRUTH_FILES = {
    "gbuffer.exr": "G-buffer layers color, position, normal, depth, linear_depth, albedo, reflective, "
                   "roughness, r0, shape, valid; camera and scene metadata",
    "truth.exr": "mirror-ray truth layers truth (reflected radiance), hit, hit_position, hit_normal, "
                 "hit_distance, hit_shape, fresnel, composite",
    "cubemap.exr": "six cubemap faces px nx py ny pz nz (OpenGL order), probe and proxy box",
    "color.png": "G-buffer colour (base shading), tone-mapped",
    "normal.png": "view-space normals as n * 0.5 + 0.5",
    "depth.png": "linear depth, near white",
    "reflective.png": "reflective-pixel mask",
    "truth.png": "exact reflection on reflective pixels",
    "composite.png": "ground-truth composite (1 - F) base + F reflection",
    "cubemap.png": "cubemap unfolded as a cross",
}


def versions() -> dict:
    """Versions of ssrtruth and of the stack, for metadata and reports."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for package in ("ssrtruth", "mitsuba", "drjit", "numpy", "OpenEXR"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "unknown"
    from . import backend

    out["variant"] = backend.variant() or "none"
    return out


def write_ground_truth(directory: str | os.PathLike, gbuffer: GBuffer, truth: Truth, cubemap: Cubemap, *,
                       metadata: dict | None = None) -> list[Path]:
    """Write ``gbuffer.exr``, ``truth.exr``, ``cubemap.exr`` and previews into ``directory``.

    Files appear only once all of them were written (see :class:`OutputSet`).
    Preview PNGs share one exposure, taken from the ground-truth composite.

    Returns
    -------
    list of Path
        The files written, in order.
    """
    out_dir = prepare_output_dir(directory)
    meta = dict(metadata or {})
    meta.setdefault("versions", versions())
    exposure = images.auto_exposure(truth.composite)
    meta["preview_exposure"] = exposure
    with OutputSet(out_dir) as out:
        save_gbuffer(out.path("gbuffer.exr"), gbuffer, metadata=meta)
        save_truth(out.path("truth.exr"), truth, gbuffer.camera, metadata=meta)
        save_cubemap(out.path("cubemap.exr"), cubemap, metadata=meta)
        previews = {
            "color.png": images.tonemap(gbuffer.color, exposure=exposure),
            "normal.png": images.normal_image(gbuffer.normal, gbuffer.valid),
            "depth.png": images.depth_image(gbuffer.linear_depth, gbuffer.valid),
            "reflective.png": images.mask_image(gbuffer.reflective),
            "truth.png": images.tonemap(truth.reflection, exposure=exposure),
            "composite.png": images.tonemap(truth.composite, exposure=exposure),
            "cubemap.png": images.tonemap(images.cube_cross(cubemap), exposure=exposure),
        }
        for name, picture in previews.items():
            images.save_png(out.path(name), np.asarray(picture))
    return out.written
