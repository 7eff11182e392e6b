"""ssrtruth: ray-traced ground truth for screen-space reflections.

The core (camera, buffers, optics, EXR IO) imports only numpy; the Mitsuba side
lives in :mod:`ssrtruth.gt` and is imported on first use.
"""

from __future__ import annotations

from .buffers import CUBE_FACES, NO_SHAPE, Cubemap, GBuffer, Truth
from .camera import Camera
from .exceptions import BackendError, InputError

__version__ = "0.1.0"

__all__ = ["Camera", "GBuffer", "Truth", "Cubemap", "CUBE_FACES", "NO_SHAPE", "InputError", "BackendError",
           "render_to", "__version__"]


def render_to(output, scene, *, view=None, size=None, mirror=None, cubemap_size=256, probe=None):
    """Render a view's ground truth and write it to ``output`` (``ssrtruth render``).

    Returns ``(gbuffer, truth, cubemap, written_paths)``; see
    :func:`ssrtruth.gt.render` for the parameters.
    """
    from .gt import load_scene, render
    from .outputs import ground_truth_metadata, write_ground_truth

    loaded = scene if not isinstance(scene, str) else load_scene(scene)
    view = view or loaded.default_view
    gbuffer, truth, cubemap = render(loaded, view=view, size=size, mirror=mirror, probe=probe,
                                     cubemap_size=cubemap_size)
    written = write_ground_truth(output, gbuffer, truth, cubemap,
                                 metadata=ground_truth_metadata(loaded, view, mirror=mirror, truth=truth))
    return gbuffer, truth, cubemap, written
