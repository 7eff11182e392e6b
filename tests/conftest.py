"""Shared fixtures: small renders of the bundled scenes, cached per session,
and a folder where failing tests leave their images for inspection."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

ROOT = Path(__file__).resolve().parent.parent
ARTIFACTS = Path(os.environ.get("SSRTRUTH_TEST_ARTIFACTS", ROOT / "test-artifacts"))
ASSETS = ROOT.parent / "shared" / "assets"

#: Small size for scene tests: big enough for every failure class to occur,
#: small enough that the suite stays well under a few minutes on 2 cores.
TEST_SIZE = (320, 180)


@pytest.fixture(scope="session")
def gt():
    from ssrtruth import backend
    from ssrtruth import gt as module

    backend.init()
    return module


@pytest.fixture(scope="session")
def render_cache(gt):
    cache = {}

    def get(scene: str, view: str | None = None, size=TEST_SIZE, mirror=None):
        key = (scene, view, size, tuple(mirror or ()))
        if key not in cache:
            loaded = gt.load_scene(scene)
            cache[key] = (loaded,) + gt.render(loaded, view=view, size=size, mirror=mirror, cubemap_size=32)
        return cache[key]

    return get


def save_failure_images(name: str, **images: np.ndarray) -> Path:
    """Write images (linear radiance, masks or scalar maps) under test-artifacts/NAME/."""
    from ssrtruth import images as im

    folder = ARTIFACTS / name
    folder.mkdir(parents=True, exist_ok=True)
    for key, value in images.items():
        value = np.asarray(value)
        if value.dtype == bool:
            picture = value.astype(np.float64)
        elif value.ndim == 3:
            picture = im.tonemap(value, exposure=im.auto_exposure(value))
        else:
            finite = np.isfinite(value)
            hi = float(np.max(np.abs(value[finite]))) if finite.any() else 1.0
            picture = np.where(finite, np.abs(value) / (hi or 1.0), 1.0)
        im.save_png(folder / f"{key}.png", picture)
    return folder


@pytest.fixture(scope="session")
def _gl_session():
    from ssrtruth.raster import RasterError, create_context

    try:
        ctx = create_context()
    except RasterError as exc:  # the only reason a raster test may skip
        pytest.skip(f"no GL context can be created here: {exc}")
    yield ctx
    ctx.release()


@pytest.fixture
def gl_context(_gl_session):
    """A headless GL context (EGL); the test fails on any GL error it leaves
    behind, as moderngl's own test suite does."""
    ctx = _gl_session
    ctx.error  # clear errors of earlier tests (reading resets the flag)
    yield ctx
    error = ctx.error
    assert error == "GL_NO_ERROR", f"GL error after the test: {error}"
