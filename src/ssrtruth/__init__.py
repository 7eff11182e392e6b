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
           "__version__"]
