"""The real-time side: the same SSR in GLSL through moderngl, as a game runs it.

A headless OpenGL 4.3+ context (EGL: Mesa's llvmpipe on the CPU, the GPU where
there is one) renders a rasterized G-buffer of a loaded scene, runs the
``screen`` and ``view`` SSR marches of :mod:`ssrtruth.ssr_params` as fragment
passes, and composites them with the ground truth's cubemap as a
``samplerCube`` fallback. With ``SSRParams.thickness_mode="backface"`` or
``layers=2`` the G-buffer pass also renders the back-face depth (a pass with
front faces culled) and the second layer (a depth peel), which the marches
read as the Dr.Jit kernels read ``GBuffer``'s layers. GLSL sources are package data
(``raster/shaders/*.glsl``), loaded by name and cached per context.

Conventions: GL's bottom-up rows are flipped when data enters or leaves a
texture (:mod:`ssrtruth.raster.textures`), nowhere else; shaders work in GL
texel coordinates, except the SSR pass, which marches in the project's pixel
coordinates (x right, y down, as :meth:`ssrtruth.camera.Camera.project`) so that
it runs the same arithmetic as the Dr.Jit kernels.
"""

from .context import RasterError, create_context, renderer

__all__ = ["RasterError", "create_context", "renderer"]
