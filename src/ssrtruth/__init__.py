"""ssrtruth: ray-traced ground truth for screen-space reflections.

The core (camera, buffers, optics, EXR IO) imports only numpy; the Mitsuba side
lives in :mod:`ssrtruth.gt` and is imported on first use. The jobs the CLI runs
(render a directory, trace, compare, raster, run) are the functions of
:mod:`ssrtruth.jobs`; ``docs/ARCHITECTURE.md`` maps the modules.
"""

from __future__ import annotations

from .buffers import CUBE_FACES, NO_SHAPE, Cubemap, GBuffer, Trace, Truth
from .camera import Camera
from .exceptions import BackendError, InputError

__version__ = "0.1.0"

__all__ = ["Camera", "GBuffer", "Truth", "Trace", "Cubemap", "CUBE_FACES", "NO_SHAPE", "InputError", "BackendError",
           "score", "__version__"]


def score(directory, name: str, *, hit, hit_pixel=None, hit_uv=None, convention: str = "opengl",
          depth_kind: str | None = None, normal_space: str | None = None, methods=None, perceptual: bool = True,
          **arrays):
    """Score an external SSR result, given as numpy arrays, against a render directory's truth, beside the
    built-in methods traced there, and write the report (``ssrtruth compare DIR --ssr NAME=FILE``).

    Parameters
    ----------
    directory : path
        Of ``ssrtruth render`` (and ``trace``).
    name : str
        The result's name in the report (letters, digits, ``_``).
    hit : (H, W) bool or float array
        Where the SSR found a hit (> 0.5).
    hit_pixel, hit_uv : (H, W, 2) float array
        Exactly one: the hit's screen position in ``convention``'s pixels or
        texture coordinates (:mod:`ssrtruth.external` states both).
    convention : str
        One of :data:`ssrtruth.conventions.CONVENTIONS`.
    depth_kind, normal_space : str, optional
        Of ``hit_depth``/``depth`` and ``normal``; default the convention's.
    methods : sequence of str, optional
        Built-in methods to score beside it (default: every one traced there).
    perceptual : bool
        Compute SSIM and FLIP.
    **arrays
        Optional ``hit_depth``, ``color``, ``confidence``, ``steps``,
        ``depth``, ``normal`` (:data:`ssrtruth.external.RESULT_LAYERS`).

    Returns
    -------
    ssrtruth.metrics.Report
        ``report.methods[name]`` holds its metrics; the report's warnings
        hold the self-checks' findings.
    """
    from .jobs import compare_directory

    result = {"hit": hit, **arrays}
    if hit_pixel is not None:
        result["hit_pixel"] = hit_pixel
    if hit_uv is not None:
        result["hit_uv"] = hit_uv
    _, report = compare_directory(directory, methods, imports={name: result}, convention=convention,
                                  depth_kind=depth_kind, normal_space=normal_space, perceptual=perceptual)
    return report
