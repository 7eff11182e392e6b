#version 430
// The `dda` march of ssrtruth.ssr_params (McGuire & Mara 2014, JCGT 3(4)),
// step for step as the Dr.Jit kernel ssrtruth.kernels.dda.march runs it, one
// fragment per pixel (drawn with `fullscreen_vertex`); inputs, outputs, set-up
// and arithmetic from ssr_common.glsl.
//
// Compile-time variants (program(..., defines=...)):
//   SSR_METHOD_DDA      the march (the registry's define; required)
//   SSR_DEPTH_NDC       compare window depth (default: linear)
//   SSR_THICKNESS_BACKFACE, SSR_LAYERS_2
//                       thickness_mode "backface", layers 2 (ssr_common.glsl)
//   SSR_EXACT_FMA       the driver's fma() is not fused (llvmpipe): emulate it
//                       in double precision (ssr_common.glsl)
// Every numeric parameter is a uniform, so new values do not recompile.
//
// Coordinates: the project's pixel coordinates (x right, y DOWN from the top,
// as Camera.project); project pixel (row r, column c) is texel (c, H - 1 - r).
//
// Arithmetic: float32 as Dr.Jit runs it (see ssr_common.glsl): every local
// `precise`, fused() where the kernel calls dr.fma, the correctly rounded
// 1 / sqrt where Dr.Jit uses its rsqrt (1 ulp apart on some inputs).

#ifndef SSR_METHOD_DDA
#error "define SSR_METHOD_DDA"
#endif

#include "ssr_common.glsl"

// The march's own parameters.
uniform float phase;                 // SCREEN_PHASE: samples sit a third of a pixel off centres
uniform int max_steps;
uniform int binary_steps;            // bisection rounds, where stride > 1
uniform float stride;                // pixels per step along the major axis, >= 1
uniform float jitter;                // largest per-pixel offset, in strides

// DDA_JITTER_PATTERN of ssrtruth.ssr_params, row-major [row % 4][column % 4].
const int JITTER_PATTERN[16] = int[16](0, 8, 2, 10, 12, 4, 14, 6, 3, 11, 1, 9, 15, 7, 13, 5);

// ------------------------------------------------------------ the segment
vec3 P, E;           // view-space origin and end of the clipped ray
vec2 origin;         // (x0, y0) = project(P)
vec2 per_pixel;      // (dx, dy): screen step per pixel of the major axis
float k0, k1, dk;    // 1 / -z at both ends; dk per pixel of the major axis
float span;          // D: the segment's extent along its major axis, pixels

vec2 point_at(float u) {
    precise float x = fused(u, per_pixel.x, origin.x);
    precise float y = fused(u, per_pixel.y, origin.y);
    return vec2(x, y);
}

float ray_depth(float u) {
    precise float k = fused(u, dk, k0);
    return depth_of_k(k);
}

vec3 position_at(float u) {
    precise float k = fused(u, dk, k0);
    precise float t = u / span;
    precise vec3 a = P * k0;
    precise vec3 b = E * k1 - a;
    precise vec3 numerator = a + t * b;
    precise float inverse = 1.0 / k;  // Dr.Jit divides a 3-vector by one reciprocal
    precise vec3 q = numerator * inverse;
    return q;
}

// Scene depth at a screen point: +inf off-screen (or not a number) and on background.
float scene_at(vec2 p, out bool off) {
    off = !(p.x >= 0.0 && p.x < size_float.x && p.y >= 0.0 && p.y < size_float.y);
    if (off) {
        return INFINITY;
    }
    ivec2 texel = ivec2(int(p.x), size.y - 1 - int(p.y));  // truncation is floor on screen
    bool valid = texelFetch(position_texture, texel, 0).w != 0.0;
    return valid ? texelFetch(depth_texture, texel, 0).r : INFINITY;
}

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec3 R;
    float L;
    if (!mirror_ray(texel, P, R, L)) {
        return;
    }
    precise vec3 end_point = P + R * L;
    E = end_point;
    origin = project(P);
    vec2 end_screen = project(E);
    k0 = 1.0 / -P.z;
    k1 = 1.0 / -E.z;
    precise vec2 extent = end_screen - origin;
    span = max(max(abs(extent.x), abs(extent.y)), 1e-6);
    precise vec2 increments = extent / span;
    per_pixel = increments;
    precise float dk_total = k1 - k0;
    precise float dk_per_pixel = dk_total / span;
    dk = dk_per_pixel;

    int row = size.y - 1 - texel.y;
    precise float pattern = float(JITTER_PATTERN[(row % 4) * 4 + texel.x % 4]) * 0.0625;
    precise float offset = jitter * pattern;
    bool refines = stride > 1.0;
    precise float half_stride = stride * 0.5;

    int k = 0;
    int b = 0;
    bool front = true;
    bool hit = false;
    float u_hit = 0.0;
    int reason = END_REASON_HIT;
    bool on_second = false;  // the hit is on layer 2 (SSR_LAYERS_2)
    precise float first_u = fused(1.0 + offset, stride, phase);
    precise float first_low = first_u - half_stride;
    float z_prev = ray_depth(first_low);
    while (true) {
        k += 1;
        precise float u = fused(float(k) + offset, stride, phase);
        if (k > max_steps || u > span) {
            reason = k > max_steps ? END_REASON_BUDGET : END_REASON_END;
            break;
        }
        vec2 p = point_at(u);
        bool off;
        float scene = scene_at(p, off);
        if (off) {
            reason = END_REASON_OFFSCREEN;
            break;
        }
        precise float u_next = min(u + half_stride, span);
        float z_next = ray_depth(u_next);
        float lo = min(z_prev, z_next);
        float hi = max(z_prev, z_next);
        z_prev = z_next;
        if (near_origin(p, origin) || hi < scene) {
            front = true;
            continue;  // in front
        }
        precise float far_side = scene + thickness_given(texel_at(p), scene);  // the sample's own pixel
        if (lo > far_side) {
            front = false;
#ifdef SSR_LAYERS_2
            // Behind layer 1: does the step's depth range meet layer 2's slab? (no refinement)
            float second = compared_depth(texelFetch(second_depth_texture, texel_at(p), 0).r);
            precise float second_far = second + thickness;
            if (!(hi < second) && !(lo > second_far)) {
                u_hit = u;
                on_second = true;
                hit = true;
                break;
            }
#endif
            continue;  // behind the surface
        }
        // The ray's depth range meets the pixel's slab: a hit.
        u_hit = u;
        if (refines) {
            precise float lo_u = u - stride;
            precise float hi_u = min(u + half_stride, span);
            bool found = false;
            for (int round_index = 0; round_index < binary_steps; ++round_index) {
                b += 1;
                precise float mid = (lo_u + hi_u) * 0.5;
                bool mid_off;
                float scene_mid = scene_at(point_at(mid), mid_off);
                if (mid_off || ray_depth(mid) >= scene_mid) {  // off-screen counts as behind
                    hi_u = mid;
                    found = found || !mid_off;
                } else {
                    lo_u = mid;
                }
            }
            if (found) {
                u_hit = hi_u;
            }
        }
        hit = true;
        break;
    }
    if (!hit) {
        steps = ivec4(k - 1, b, front ? reason : END_REASON_THICKNESS, 0);
        return;
    }
    vec2 point = point_at(u_hit);
    write_hit(k, b, point, position_at(u_hit), pixel_of(point));
#ifdef SSR_LAYERS_2
    if (on_second) {
        write_second_color(pixel_of(point));
    }
#endif
}
