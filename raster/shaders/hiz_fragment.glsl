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
//   SSR_EXACT_FMA      the driver's fma() is not fused: emulate it in double
// Every numeric parameter is a uniform, so new values do not recompile.
//
// Coordinates: project pixels (x right, y DOWN from the top, as
// Camera.project); G-buffer texel of project pixel (row r, column c) is
// (c, H - 1 - r); the pyramid's rows are top-down: level l texel (cx, cy)
// is the cell of pixels [cy 2^l, (cy+1) 2^l) x [cx 2^l, (cx+1) 2^l).
//
// Arithmetic: float32 as Dr.Jit runs it, as ssr_fragment.glsl (the helpers
// below are its own): every local `precise`, fused() where Dr.Jit uses fma.

#ifndef SSR_METHOD_HIZ
#error "hiz_fragment.glsl runs the hiz march only (define SSR_METHOD_HIZ)"
#endif

// ---------------------------------------------------------------- inputs
uniform sampler2D position_texture;  // xyz: view-space position; w: 1 = valid
uniform sampler2D normal_texture;    // xyz: view-space unit normal; w: 1 = reflective
uniform sampler2D depth_texture;     // r: window depth (read by SSR_DEPTH_NDC only)
uniform sampler2D color_texture;     // rgb: colour fetched at the hit
uniform sampler2D pyramid_texture;   // r: min linear depth, `levels` mips, top-down rows

uniform ivec2 size;                  // (W, H) pixels
uniform vec2 size_float;             // (W, H) as floats
uniform vec2 projection_scale;       // (f / aspect, f), f = 1 / tan(fov_y / 2)
uniform vec2 window_depth_terms;     // ((far + near) / (far - near), 2 far near / (far - near))
uniform float near_limit;            // -NEAR_CLIP_MARGIN * near

uniform int max_steps;               // depth reads, any level
uniform int top_level;               // hiz_levels - 1
uniform float cross_epsilon;         // HIZ_CROSS_EPSILON, pixels
uniform float thickness;             // metres (linear) or window-depth units (ndc)
uniform float max_distance;          // metres
uniform float min_hit_distance_squared;  // pixels^2
uniform float edge_fade_scale;       // 1 / (edge_fade min(W, H)); 0: no edge fade

// --------------------------------------------------------------- outputs
layout(location = 0) out vec4 result;        // hit x, hit y (pixels), hit 0/1, confidence
layout(location = 1) out vec4 hit_position;  // xyz: view-space point of the ray at the hit
layout(location = 2) out ivec4 steps;        // depth reads, 0 (no refinement), end reason, 0
layout(location = 3) out vec4 hit_color;     // rgb: colour at pixel (floor(y), floor(x))

// ------------------------------------------------------------ arithmetic
#ifdef SSR_EXACT_FMA
// The product of two floats is exact in double; one rounding to double and
// one to float (a double rounding that differs from fma about once in 2^29).
float fused(float a, float b, float c) {
    precise double product = double(a) * double(b);
    precise double sum = product + double(c);
    return float(sum);
}
#else
float fused(float a, float b, float c) {
    precise float value = fma(a, b, c);
    return value;
}
#endif

// Dr.Jit's squared_norm / dot: fma(z, z', fma(y, y', x x')).
float dot_fused(vec3 a, vec3 b) {
    precise float xx = a.x * b.x;
    precise float value = fused(a.z, b.z, fused(a.y, b.y, xx));
    return value;
}

// v / |v|. Dr.Jit multiplies by its rsqrt (on AVX-512: rsqrt14 and one Newton
// step), which cannot be reproduced here; the correctly rounded 1 / sqrt (from
// double; twice per pixel, so cheap everywhere) is what it returns most often.
vec3 normalized(vec3 v) {
    precise float squared = dot_fused(v, v);
    precise double root = sqrt(double(squared));
    precise float inverse = float(1.0LF / root);
    precise vec3 unit = v * inverse;
    return unit;
}

float window_depth(float z_view) {
    precise float ratio = window_depth_terms.y / z_view;
    precise float sum = window_depth_terms.x + ratio;
    precise float depth = sum * 0.5 + 0.5;
    return depth;
}

// Camera.project without the depth: screen pixels, row 0 at the top.
vec2 project(vec3 q) {
    precise float inverse_w = 1.0 / -q.z;
    precise float px = (q.x * projection_scale.x * inverse_w * 0.5 + 0.5) * size_float.x;
    precise float py = (0.5 - q.y * projection_scale.y * inverse_w * 0.5) * size_float.y;
    return vec2(px, py);
}

// ------------------------------------------------------------ the ray
const float INFINITY = uintBitsToFloat(0x7f800000u);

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

bool near_origin(vec2 point) {
    precise float dx = point.x - start.x;
    precise float dy = point.y - start.y;
    precise float distance_squared = dx * dx + dy * dy;
    return distance_squared < min_hit_distance_squared;
}

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    result = vec4(0.0);
    hit_position = vec4(0.0);
    steps = ivec4(0);
    hit_color = vec4(0.0);

    vec4 normal_sample = texelFetch(normal_texture, texel, 0);
    if (normal_sample.w == 0.0) {
        return;  // not reflective: not traced
    }
    P = texelFetch(position_texture, texel, 0).xyz;
    vec3 N = normal_sample.xyz;
    precise vec3 V = normalized(P);
    precise float two_n_dot_v = 2.0 * dot_fused(N, V);
    precise vec3 mirrored = V - two_n_dot_v * N;
    vec3 R = normalized(mirrored);

    float L = max_distance;
    if (R.z > 0.0) {
        precise float limit = (near_limit - P.z) / R.z;
        L = min(max_distance, limit);
    }
    if (!(L > 0.0)) {
        steps = ivec4(0, 0, END_REASON_END, 0);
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
        if (level == 0 && near_origin(here.xy)) {
            front = true;  // self-intersection guard: cross the pixel
            s = cell_exit(cell, 1.0);
        } else if (behind) {
            if (level > 0) {
                level -= 1;  // descend; s unchanged
                moved = false;
            } else {
#ifdef SSR_DEPTH_NDC
                ivec2 pixel = ivec2(cell.x, size.y - 1 - int(cell.y));
                precise float z = -1.0 / here.z;
                precise float delta = window_depth(z) - texelFetch(depth_texture, pixel, 0).r;
#else
                precise float delta = ray_depth - zmin;
#endif
                if (front && delta <= thickness) {
                    hit = true;  // entered the pixel behind its surface, within the thickness
                    break;
                }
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
    steps = ivec4(k, 0, END_REASON_HIT, 0);
    vec2 point = point_at(s).xy;
    float confidence = 1.0;
    if (edge_fade_scale > 0.0) {
        precise float edge = min(min(point.x, size_float.x - point.x), min(point.y, size_float.y - point.y));
        precise float scaled_edge = edge * edge_fade_scale;
        confidence = min(max(scaled_edge, 0.0), 1.0);
    }
    result = vec4(point, 1.0, confidence);
    hit_position = vec4(position_at(s), 1.0);
    ivec2 fetch = ivec2(int(floor(point.x)), size.y - 1 - int(floor(point.y)));
    hit_color = vec4(texelFetch(color_texture, fetch, 0).rgb, 1.0);
}
