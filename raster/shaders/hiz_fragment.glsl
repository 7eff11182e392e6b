#version 430
// The `hiz` march of ssrtruth.ssr_params (hierarchical traversal of a
// min-depth pyramid, AMD FidelityFX SSSR / Uludag 2014), step for step as the
// Dr.Jit kernel ssrtruth.kernels.hiz.march runs it, one fragment per pixel
// (drawn with `fullscreen_vertex`). The pyramid is built by
// hiz_pyramid_compute.glsl (ssrtruth.raster.pyramid) just before this pass.
//
// Compile-time variants (program(..., defines=...)):
//   SSR_METHOD_HIZ     this march (the registry's define)
//   SSR_DEPTH_NDC      the thickness test at mip 0 compares window depth
//   SSR_THICKNESS_BACKFACE, SSR_LAYERS_2
//                      thickness_mode "backface", layers 2 (ssr_common.glsl)
//   SSR_EXACT_FMA      the driver's fma() is not fused: emulate it in double
// Every numeric parameter is a uniform, so new values do not recompile.
//
// Coordinates: project pixels (x right, y DOWN from the top, as
// Camera.project); G-buffer texel of project pixel (row r, column c) is
// (c, H - 1 - r); the pyramid's rows are top-down: level l texel (cx, cy)
// is the cell of pixels [cy 2^l, (cy+1) 2^l) x [cx 2^l, (cx+1) 2^l).
//
// Arithmetic: float32 as Dr.Jit runs it, with the helpers of ssr_common.glsl:
// every local `precise`, fused() where Dr.Jit uses fma.

#ifndef SSR_METHOD_HIZ
#error "hiz_fragment.glsl runs the hiz march only (define SSR_METHOD_HIZ)"
#endif

#include "ssr_common.glsl"

// The march's own inputs (depth_texture is read by SSR_DEPTH_NDC only; steps.y stays 0: no refinement).
uniform sampler2D pyramid_texture;   // r: min linear depth, `levels` mips, top-down rows
uniform int max_steps;               // depth reads, any level
uniform int top_level;               // hiz_levels - 1
uniform float cross_epsilon;         // HIZ_CROSS_EPSILON, pixels

// ------------------------------------------------------------ the ray
vec3 P, E;               // view-space origin and end
vec2 start;              // (x0, y0) = project(P)
vec2 delta_xy;           // (x1 - x0, y1 - y0)
float k0, k1, delta_k;   // 1 / -z at both ends, k1 - k0
vec2 step_edge;          // 1 where the ray leaves a cell by its right (lower) edge, else 0
vec2 push;               // +-cross_epsilon along the ray

vec3 point_at(float s) {  // x, y, k
    precise float x = fused(s, delta_xy.x, start.x);
    precise float y = fused(s, delta_xy.y, start.y);
    precise float k = fused(s, delta_k, k0);
    return vec3(x, y, k);
}

vec3 position_at(float s) {
    precise float dk = k1 - k0;
    precise float k = k0 + s * dk;
    precise vec3 a = P * k0;
    precise vec3 b = E * k1 - a;
    precise vec3 numerator = a + s * b;
    precise float inverse = 1.0 / k;
    precise vec3 q = numerator * inverse;
    return q;
}

bool offscreen(vec2 point) {  // NaN counts as off-screen
    return !(point.x >= 0.0 && point.x < size_float.x && point.y >= 0.0 && point.y < size_float.y);
}

// Just past the far edges of cell `cell` of `cell_size` pixels: the smaller parameter.
float cell_exit(vec2 cell, float cell_size) {
    float tx = INFINITY;
    float ty = INFINITY;
    if (delta_xy.x != 0.0) {
        precise float edge = (cell.x + step_edge.x) * cell_size;
        precise float shifted = edge + push.x;
        precise float t = (shifted - start.x) / delta_xy.x;
        tx = t;
    }
    if (delta_xy.y != 0.0) {
        precise float edge = (cell.y + step_edge.y) * cell_size;
        precise float shifted = edge + push.y;
        precise float t = (shifted - start.y) / delta_xy.y;
        ty = t;
    }
    return min(tx, ty);
}

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec3 R;
    float L;
    if (!mirror_ray(texel, P, R, L)) {
        return;
    }
    E = P + R * L;
    start = project(P);
    vec2 end_point = project(E);
    k0 = 1.0 / -P.z;
    k1 = 1.0 / -E.z;
    delta_xy = end_point - start;
    delta_k = k1 - k0;
    step_edge = vec2(delta_xy.x >= 0.0 ? 1.0 : 0.0, delta_xy.y >= 0.0 ? 1.0 : 0.0);
    push = vec2(delta_xy.x >= 0.0 ? cross_epsilon : -cross_epsilon,
                delta_xy.y >= 0.0 ? cross_epsilon : -cross_epsilon);

    // FidelityFX's InitialAdvanceRay: out of the origin's own pixel.
    float s = cell_exit(floor(start), 1.0);
    if (s > 1.0) {
        steps = ivec4(0, 0, END_REASON_END, 0);
        return;
    }
    if (offscreen(point_at(s).xy)) {
        steps = ivec4(0, 0, END_REASON_OFFSCREEN, 0);
        return;
    }
    int k = 0;
    int level = 0;
    bool front = true;
    bool hit = false;
    int reason = END_REASON_BUDGET;
    bool on_second = false;  // the hit is on layer 2 (SSR_LAYERS_2)
    while (true) {
        k += 1;
        precise vec3 here = point_at(s);
        float cell_size = float(1 << level);
        float inverse = 1.0 / cell_size;  // exact: a power of two
        precise vec2 scaled = here.xy * inverse;
        vec2 cell = floor(scaled);
        float zmin = texelFetch(pyramid_texture, ivec2(cell), level).r;
        precise float ray_depth = 1.0 / here.z;
        bool behind = ray_depth >= zmin;
        bool moved = true;
        if (level == 0 && near_origin(here.xy, start)) {
            front = true;  // self-intersection guard: cross the pixel
            s = cell_exit(cell, 1.0);
        } else if (behind) {
            if (level > 0) {
                level -= 1;  // descend; s unchanged
                moved = false;
            } else {
                ivec2 pixel = ivec2(cell.x, size.y - 1 - int(cell.y));  // mip 0: the pixel's GL texel
#ifdef SSR_DEPTH_NDC
                precise float z = -1.0 / here.z;
                precise float compared = window_depth(z);
                float scene = texelFetch(depth_texture, pixel, 0).r;
                precise float delta = compared - scene;
#else
                precise float compared = ray_depth;
                float scene = zmin;  // mip 0: the pixel's linear depth
                precise float delta = ray_depth - zmin;
#endif
                if (front && delta <= thickness_given(pixel, scene)) {
                    hit = true;  // entered the pixel behind its surface, within the thickness
                    break;
                }
#ifdef SSR_LAYERS_2
                if (second_hit(compared, pixel)) {
                    hit = true;  // a wall read without a layer-1 hit, inside layer 2's slab: s stays
                    on_second = true;
                    break;
                }
#endif
                front = false;
                s = cell_exit(cell, 1.0);
            }
        } else {
            front = true;
            float s_plane = INFINITY;
            if (delta_k < 0.0) {
                precise float target = 1.0 / zmin - k0;
                precise float t = target / delta_k;
                s_plane = t;
            }
            float s_exit = cell_exit(cell, cell_size);
            if (min(s_plane, s_exit) > 1.0) {
                reason = END_REASON_END;  // ends in front, inside the cell
                break;
            }
            if (s_plane < s_exit) {
                if (level == 0) {
                    if (offscreen(point_at(s_plane).xy)) {
                        reason = END_REASON_OFFSCREEN;  // in the overshoot past the screen's edge
                        break;
                    }
                    s = s_plane;
                    hit = true;  // meets the surface inside the pixel
                    break;
                }
                s = s_plane;
                level -= 1;
            } else {
                s = s_exit;
                level = min(level + 1, top_level);
            }
        }
        if (moved) {
            if (s > 1.0) {
                reason = END_REASON_END;
                break;
            }
            if (offscreen(point_at(s).xy)) {
                reason = END_REASON_OFFSCREEN;
                break;
            }
        }
        if (k >= max_steps) {
            reason = END_REASON_BUDGET;
            break;
        }
    }
    if (!hit) {
        steps = ivec4(k, 0, front ? reason : END_REASON_THICKNESS, 0);
        return;
    }
    vec2 point = point_at(s).xy;
    write_hit(k, 0, point, position_at(s), pixel_of(point));
#ifdef SSR_LAYERS_2
    if (on_second) {
        write_second_color(pixel_of(point));
    }
#endif
}
