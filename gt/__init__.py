"""ssrtruth.gt — the Mitsuba side: scenes, G-buffer, exact mirror truth, cubemaps."""

from .materials import Material, classify_bsdf, shape_materials
from .render import (DEFAULT_SAMPLES, RenderStats, ShadingOptions, camera_for, check_samples, default_probe, render,
                     render_cubemap, render_views)
from .scene import Scene, ShapeRow, bundled_scenes, default_scene_name, load_scene, scene_shapes, shape_names

__all__ = ["render", "render_views", "render_cubemap", "default_probe", "camera_for", "ShadingOptions",
           "RenderStats", "DEFAULT_SAMPLES", "check_samples", "load_scene", "bundled_scenes", "default_scene_name", "Scene", "Material",
           "classify_bsdf", "shape_materials", "ShapeRow", "scene_shapes", "shape_names"]
