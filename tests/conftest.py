"""Shared fixtures: small renders of the bundled scenes, made once per session
and shared between xdist workers, a folder where failing tests leave their
images for inspection, and the markers that sort the tests by cost.

Markers (registered in pyproject.toml; ``make test-fast`` deselects all four):

``mitsuba``
    Loads Mitsuba / Dr.Jit: every test that uses the ``gt`` fixture (and so
    ``render_cache`` and every fixture built on them) gets it here; tests that
    reach Mitsuba another way (a CLI render, ``ssrtruth.ssr.trace``) carry it
    in their file, or get it from :data:`MARKS_BY_FIXTURE` below.
``gl``
    Creates an OpenGL context: every test that uses ``gl_context``.
``assets``
    Reads the third-party models in ``../shared/assets`` (skips without them).
``slow``
    Takes a second or more on its own (measured on the project's 2-core
    machine): whole ``ssrtruth run`` pipelines, large third-party meshes.

A test that imports Mitsuba or Dr.Jit without the ``mitsuba`` marker fails
(at teardown; see :func:`pytest_runtest_makereport`), so that the fast subset
stays numpy-only; so does a run whose collection alone imports them while it
selects no ``mitsuba`` test (see :func:`pytest_collection_finish`).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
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
#: Cubemap resolution of ``render_cache`` (tests/accuracy_measured.json was measured with it).
TEST_CUBEMAP = 32

# ----------------------------------------------------------------- markers

#: Modules that make a test a ``mitsuba`` test.
HEAVY_MODULES = ("mitsuba", "drjit")

#: Markers implied by a fixture a test uses (directly or through other fixtures).
#: ``run_dir`` (tests/test_errors.py) is a whole ``ssrtruth run``.
MARKS_BY_FIXTURE = {
    "gt": ("mitsuba",),
    "render_cache": ("mitsuba",),
    "gl_context": ("gl",),
    "_gl_session": ("gl",),
    "run_dir": ("mitsuba", "slow"),
    "rendered_dir": ("mitsuba",),
}

#: Module-scoped fixtures that are expensive to build: the tests that use one
#: run on one xdist worker (``--dist loadgroup``), so it is built once.
GROUP_BY_FIXTURE = ("run_dir", "rendered_dir", "run", "glossy")


def _heavy_loaded() -> frozenset:
    return frozenset(name for name in HEAVY_MODULES if name in sys.modules)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        wanted = set()
        for fixture, marks in MARKS_BY_FIXTURE.items():
            if fixture in names:
                wanted.update(marks)
        for mark in sorted(wanted):
            if item.get_closest_marker(mark) is None:
                item.add_marker(getattr(pytest.mark, mark))
        if item.get_closest_marker("assets") is not None and not ASSETS.is_dir():
            item.add_marker(pytest.mark.skip(reason=f"third-party assets not found at {ASSETS}"))
        if item.get_closest_marker("xdist_group") is None:
            for fixture in GROUP_BY_FIXTURE:
                if fixture in names:
                    item.add_marker(pytest.mark.xdist_group(f"{item.path.stem}.{fixture}"))
                    break


_HEAVY_BEFORE = pytest.StashKey[frozenset]()


def pytest_collection_finish(session):
    loaded = _heavy_loaded()
    if loaded and session.items and not any(item.get_closest_marker("mitsuba") for item in session.items):
        raise pytest.UsageError(
            f"collecting the tests imported {', '.join(sorted(loaded))}, but no selected test is marked "
            "mitsuba: move that import into the tests that need it, so that `make test-fast` stays numpy-only")


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    item.stash[_HEAVY_BEFORE] = _heavy_loaded()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    if call.when != "teardown":
        return
    report = outcome.get_result()
    new = _heavy_loaded() - item.stash.get(_HEAVY_BEFORE, frozenset())
    if new and report.passed and item.get_closest_marker("mitsuba") is None:
        report.outcome = "failed"
        report.longrepr = (f"{item.nodeid} imported {', '.join(sorted(new))} but is not marked mitsuba: "
                           "mark it (@pytest.mark.mitsuba, or MARKS_BY_FIXTURE in tests/conftest.py), "
                           "so that `make test-fast` does not run it")


# ----------------------------------------------------------------- renders


@pytest.fixture(scope="session")
def gt():
    from ssrtruth import backend
    from ssrtruth import gt as module

    backend.init()
    return module


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock on ``path`` between processes (xdist workers); none where fcntl is missing."""
    try:
        import fcntl
    except ImportError:  # not POSIX: two workers may both render a view (the results are the same)
        yield
        return
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


class RenderCache:
    """Renders of scenes, each made once per session.

    ``cache(scene, view=None, size=TEST_SIZE, mirror=None, cubemap_size=TEST_CUBEMAP)``
    returns ``(loaded, gbuffer, truth, cubemap)`` as ``gt.load_scene`` and
    ``gt.render(loaded, view=..., size=..., mirror=..., cubemap_size=...)``
    would; ``cache.views(...)`` the ``(gbuffer, truth)`` of ``gt.render_views``;
    ``cache.scene(name)`` the loaded scene (one per process, shared by every
    entry: tests must not change it, nor the arrays they are given).

    ``view=None`` is the scene's default view, so both spellings share one
    render. Under xdist the workers share the renders through pickles in the
    session's common temporary folder (written under a lock, published by
    atomic rename); within a process they are kept in memory.
    """

    def __init__(self, gt, folder: Path | None):
        self._gt = gt
        self._folder = folder
        self._scenes = {}
        self._memory = {}
        import drjit
        import mitsuba

        self._versions = (mitsuba.__version__, drjit.__version__)

    def scene(self, name: str):
        if name not in self._scenes:
            self._scenes[name] = self._gt.load_scene(name)
        return self._scenes[name]

    def _get(self, key: tuple, make):
        if key in self._memory:
            return self._memory[key]
        if self._folder is None:
            value = make()
        else:
            digest = hashlib.sha1(repr(key + self._versions).encode()).hexdigest()[:16]
            path = self._folder / f"{key[0]}-{key[1]}-{digest}.pickle"
            with _locked(path.with_suffix(".lock")):
                if path.is_file():
                    value = pickle.loads(path.read_bytes())
                else:
                    value = make()
                    temporary = path.with_suffix(f".{os.getpid()}.tmp")
                    temporary.write_bytes(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
                    os.replace(temporary, path)
        self._memory[key] = value
        return value

    def views(self, scene: str, view: str | None = None, size=TEST_SIZE, mirror=None):
        loaded = self.scene(scene)
        view = view or loaded.default_view
        size = tuple(size)
        mirror = tuple(mirror or ())
        return self._get((scene, view, "views", size, mirror),
                         lambda: self._gt.render_views(loaded, view=view, size=size, mirror=list(mirror) or None))

    def cubemap(self, scene: str, resolution: int = TEST_CUBEMAP, mirror=None):
        loaded = self.scene(scene)
        mirror = tuple(mirror or ())
        return self._get((scene, "cubemap", resolution, mirror),
                         lambda: self._gt.render_cubemap(loaded, resolution=resolution, mirror=list(mirror) or None))

    def __call__(self, scene: str, view: str | None = None, size=TEST_SIZE, mirror=None,
                 cubemap_size: int = TEST_CUBEMAP):
        gbuffer, truth = self.views(scene, view, size, mirror)
        return (self.scene(scene), gbuffer, truth, self.cubemap(scene, cubemap_size, mirror))


@pytest.fixture(scope="session")
def render_cache(gt, tmp_path_factory):
    """A :class:`RenderCache`: ``render_cache(scene, view=None, size=TEST_SIZE, mirror=None)``."""
    folder = None
    if os.environ.get("PYTEST_XDIST_WORKER"):
        # The workers' temporary folders are siblings in this session's own folder.
        folder = tmp_path_factory.getbasetemp().parent / "render-cache"
        folder.mkdir(exist_ok=True)
    return RenderCache(gt, folder)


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


# ----------------------------------------------------------------- GL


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
    """A headless GL context (EGL), current for the test; the test fails on any
    GL error it leaves behind, as moderngl's own test suite does.

    Current explicitly: a standalone context becomes current when it is made,
    so after a test that ran ``ssrtruth raster`` (its own context) GL calls on
    the session's context would reach the other one. Module-scoped fixtures
    that release GL objects at teardown enter the context themselves.
    """
    ctx = _gl_session
    with ctx:
        ctx.error  # clear errors of earlier tests (reading resets the flag)
        yield ctx
        error = ctx.error
    assert error == "GL_NO_ERROR", f"GL error after the test: {error}"


# ----------------------------------------------------------------- browser

@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """A headless Chromium session per test module (:func:`browser_support.open_browser`); tests that use it
    carry ``browser_support.BROWSER_MARKS`` (they skip without Chromium)."""
    from browser_support import open_browser

    driver = open_browser(tmp_path_factory.mktemp("chromium-profile"))
    try:
        yield driver
    finally:
        driver.quit()
