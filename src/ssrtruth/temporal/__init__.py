"""ssrtruth.temporal — camera paths, motion vectors and temporal metrics (``ssrtruth path``).

Modules, by layer (docs/ARCHITECTURE.md):

- :mod:`~ssrtruth.temporal.camera_path` (layer 0, numpy only): keyframes, their
  smooth interpolation (Catmull-Rom, knots at the key times) and the generated orbit,
  dolly and pan paths, as one camera-to-world matrix per frame.
- :mod:`~ssrtruth.temporal.gltf_camera`: a glTF file's camera animation as a path.
- :mod:`~ssrtruth.temporal.motion` (layer 2): exact per-pixel motion vectors
  and the disocclusion mask from the truth's positions, and reprojection.
- :mod:`~ssrtruth.temporal.metrics` (layer 2): the temporal metrics of one
  frame against the previous one (outcome flips, motion-compensated temporal
  error, hit jumps) and their summary over a path.
- :mod:`~ssrtruth.temporal.accumulate` (layer 2): the temporally accumulated
  variant of the stochastic glossy trace (reprojected history, rejection,
  clamp, blend) and the pixels' age.
- :mod:`~ssrtruth.temporal.job` and :mod:`~ssrtruth.temporal.files` (layer 4):
  the path job (one scene load, every frame rendered, traced and scored), its
  files (per-frame EXRs, ``path.json``, ``metrics.csv``, plots, the video,
  ``path.html``) and ``bench path``.

Importing this package imports numpy only.
"""

from .camera_path import CameraPath, Keyframe, dolly_path, keyframe_path, load_keyframes, orbit_path, pan_path
from .gltf_camera import gltf_camera_path
from .motion import Motion, motion_vectors, reproject_pixels

__all__ = ["CameraPath", "Keyframe", "load_keyframes", "keyframe_path", "orbit_path", "dolly_path", "pan_path",
           "gltf_camera_path", "Motion", "motion_vectors", "reproject_pixels"]
