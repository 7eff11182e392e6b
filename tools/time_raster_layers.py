"""A/B timing of each GLSL march pass with and without the layer options, alternating, on one G-buffer."""
# Usage: .venv/bin/python tools/time_raster_layers.py atrium 1280x720 3 screen,view,dda,hiz,linear
import sys, time, statistics
from ssrtruth import gt
from ssrtruth.gt.drawables import raster_scene
from ssrtruth.raster import create_context
from ssrtruth.raster.gbuffer import GBufferPass
from ssrtruth.raster.pyramid import pyramid_pass
from ssrtruth.raster.ssr import ssr_pass
from ssrtruth.ssr_params import SSRParams
scene, size, reps = sys.argv[1], tuple(int(v) for v in sys.argv[2].split("x")), int(sys.argv[3])
ctx = create_context()
loaded = gt.load_scene(scene)
camera = gt.camera_for(loaded, None, size)
gp = GBufferPass(ctx, raster_scene(loaded))
def timed(f):
    ctx.finish(); t = time.perf_counter(); f(); ctx.finish(); return (time.perf_counter() - t) * 1e3
# G-buffer passes: default vs both layers
g = {"default": [], "layers": []}
for _ in range(reps):
    g["default"].append(timed(lambda: gp.render(camera)))
    g["layers"].append(timed(lambda: gp.render(camera, back_depth=True, second_layer=True)))
print(f"{scene} {size}: G-buffer (geometry+layers+resolves) default {statistics.median(g['default']):.0f} ms, with both layers {statistics.median(g['layers']):.0f} ms", flush=True)
textures = gp.render(camera, back_depth=True, second_layer=True)
configs = {"default": SSRParams(), "backface": SSRParams(thickness_mode="backface"), "layers2": SSRParams(layers=2),
           "both": SSRParams(thickness_mode="backface", layers=2)}
levels = SSRParams().resolved(camera).hiz_levels
pyr = pyramid_pass(ctx, textures, levels=levels)
for method in sys.argv[4].split(","):
    out = {k: [] for k in configs}
    for k, p in configs.items():
        ssr_pass(ctx, textures, method=method, params=p, pyramid=pyr)  # compile
    for _ in range(reps):
        for k, p in configs.items():
            out[k].append(timed(lambda: ssr_pass(ctx, textures, method=method, params=p, pyramid=pyr)))
    from ssrtruth.raster.ssr import read_trace
    steps = {}
    for k, p in configs.items():
        t = read_trace(ssr_pass(ctx, textures, method=method, params=p, pyramid=pyr))
        refl = (t.end_reason != 0)
        steps[k] = float((t.march_steps + t.refine_steps)[refl].mean())
    print(method, {k: round(statistics.median(v)) for k, v in out.items()}, "ms; depth samples per ray",
          {k: round(v, 1) for k, v in steps.items()}, "; ms per depth sample per ray",
          {k: round(statistics.median(out[k]) / steps[k], 2) for k in configs}, flush=True)
