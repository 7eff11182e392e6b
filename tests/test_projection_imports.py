"""The core modules import no heavy dependency: those load on first use, inside functions."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("mitsuba", "drjit", "moderngl", "matplotlib", "OpenEXR", "flip_evaluator", "skimage", "trimesh")
CORE = ("ssrtruth", "ssrtruth.camera", "ssrtruth.buffers", "ssrtruth.vocabulary", "ssrtruth.fallback",
        "ssrtruth.errors", "ssrtruth.categories", "ssrtruth.exr", "ssrtruth.cli", "ssrtruth.images",
        "ssrtruth.raster.textures", "ssrtruth.conventions", "ssrtruth.export", "ssrtruth.memory")


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_no_heavy_dependency(module):
    # A fresh interpreter: this one has imported them all already.
    code = f"import sys, {module}; print(' '.join(sorted(set({HEAVY!r}) & set(sys.modules))))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "", f"import {module} loads {result.stdout.strip()}"
