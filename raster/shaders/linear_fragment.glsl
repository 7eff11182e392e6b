#version 430
// The `linear` SSR pass: Bevy's depth raymarch (bevy_pbr ssr/raymarch.wgsl, after
// h3r2tic's raymarch.hlsl) as ssrtruth.ssr_params specifies it and the Dr.Jit
// kernel ssrtruth.kernels.linear.march runs it: linear steps over the screen-space
// ray, bisection, one secant step, the depth buffer sampled bilinearly and by
// nearest texel. One fragment per pixel (drawn with `fullscreen_vertex`).
//
// Compile-time variants (program(..., defines=...)):
//   SSR_METHOD_LINEAR   this pass (required)
//   SSR_DEPTH_NDC       sample window depth (default: inverse linear depth)
//   SSR_THICKNESS_BACKFACE, SSR_LAYERS_2
//                       thickness_mode "backface", layers 2 (ssr_common.glsl)
//   SSR_EXACT_FMA       the driver's fma() is not fused: emulate it in double
// Every numeric parameter is a uniform, so new values do not recompile.
//
// Coordinates and arithmetic as ssr_common.glsl (included): project pixel (row r, column
// c) is texel (c, H - 1 - r); float32 with every local `precise` so that no
// driver contracts a * b + c where Dr.Jit does not, fused() where Dr.Jit fuses
// (dot products). The bilinear filter is done by hand from four texelFetch()es
// with float weights, as the specification says (hardware filtering quantises
// the weights).

#ifndef SSR_METHOD_LINEAR
#error "define SSR_METHOD_LINEAR"
#endif

#include "ssr_common.glsl"

// The march's own parameters.
uniform int linear_steps;
uniform float linear_exponent;
uniform int bisection_steps;
uniform int use_secant;              // 0 / 1
uniform int linear_jitter;           // 0 / 1

// Bevy's constants (ssrtruth.kernels.linear.BEVY_DEPTH_BIAS, SECANT_IMPROVEMENT).
const float DEPTH_BIAS_FACTOR = 1.000002;
const float SECANT_IMPROVEMENT = 0.9;

// Bevy's ssr.wgsl procedural noise (PCG rand_f), frame 0.
float rand_f(inout uint state) {
    state = state * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    precise float value = float((word >> 22u) ^ word) * uintBitsToFloat(0x2f800004u);
    return value;
}

// ------------------------------------------------------------ the ray
vec2 start;      // (x0, y0)
vec2 segment;    // (Dx, Dy): the screen-clipped segment
float k0, segment_k;

vec3 point_at(float t) {
    precise float k = k0 + t * segment_k;
    precise float x = start.x + t * segment.x;
    precise float y = start.y + t * segment.y;
    return vec3(x, y, depth_of_k(k));
}

// T at project pixel (row, col), clamped into the image: inverse linear depth
// (0 on background) or window depth (1 on background).
float texel_value(int row, int col) {
    ivec2 texel = ivec2(clamp(col, 0, size.x - 1), size.y - 1 - clamp(row, 0, size.y - 1));
    bool valid = texelFetch(position_texture, texel, 0).w != 0.0;
    float stored = texelFetch(depth_texture, texel, 0).r;
#ifdef SSR_DEPTH_NDC
    return valid ? stored : 1.0;
#else
    precise float inverse = 1.0 / stored;
    return valid ? inverse : 0.0;
#endif
}

float scene_depth(float value) {
#ifdef SSR_DEPTH_NDC
    return value;
#else
    precise float depth = 1.0 / value;  // 1 / 0 = +inf on background
    return depth;
#endif
}

// Bevy's distance function at t: (distance, penetration).
vec2 sample_at(float t) {
    precise vec3 p = point_at(t);
    precise float u = p.x - 0.5;
    precise float v = p.y - 0.5;
    float u_floor = floor(u);
    float v_floor = floor(v);
    precise float fu = u - u_floor;
    precise float fv = v - v_floor;
    int c0 = int(u_floor);
    int r0 = int(v_floor);
    float t00 = texel_value(r0, c0);
    float t01 = texel_value(r0, c0 + 1);
    float t10 = texel_value(r0 + 1, c0);
    float t11 = texel_value(r0 + 1, c0 + 1);
    precise float top = t00 + fu * (t01 - t00);
    precise float bottom = t10 + fu * (t11 - t10);
    precise float mixed = top + fv * (bottom - top);
    float bilinear = scene_depth(mixed);
    float nearest = scene_depth(texel_value(int(floor(p.y)), int(floor(p.x))));
    precise float distance = max(bilinear, nearest) * DEPTH_BIAS_FACTOR - p.z;
    precise float penetration = p.z - min(bilinear, nearest);
    return vec2(distance, penetration);
}

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec3 P, R;
    float L;
    if (!mirror_ray(texel, P, R, L)) {
        return;
    }
    precise vec3 E = P + R * L;
    start = project(P);
    vec2 end_point = project(E);
    precise float inverse_p = 1.0 / -P.z;
    precise float inverse_e = 1.0 / -E.z;
    k0 = inverse_p;
    float k1 = inverse_e;
    precise vec2 delta_xy = end_point - start;
    // Clip to the screen as Bevy clips its NDC ray (dx = 0: +inf).
    precise float cx = delta_xy.x >= 0.0 ? (size_float.x - start.x) / delta_xy.x : -start.x / delta_xy.x;
    precise float cy = delta_xy.y >= 0.0 ? (size_float.y - start.y) / delta_xy.y : -start.y / delta_xy.y;
    precise float clip_t = min(1.0, min(cx, cy));
    bool clipped = clip_t < 1.0;
    segment = clip_t * delta_xy;
    precise float delta_k = k1 - k0;
    segment_k = clip_t * delta_k;
    precise float length_squared = segment.x * segment.x + segment.y * segment.y;
    precise float length_px = sqrt(length_squared);
    int count = int(max(2.0, min(float(linear_steps), floor(length_px))));
    float count_float = float(count);

    float jitter = 1.0;
    if (linear_jitter != 0) {
        int row = size.y - 1 - texel.y;
        uint state = (uint(texel.x) * 2131358057u) ^ (uint(row) * 3416869721u);
        rand_f(state);
        rand_f(state);
        jitter = rand_f(state);
    }

    // Linear steps.
    float lo_t = 0.0, hi_t = 1.0;
    vec2 lo = vec2(0.0), hi = vec2(0.0);
    bool found = false;
    int k = 0, b = 0;
    for (int n = 0; n < count; ++n) {
        precise float base = (float(n) + jitter) / count_float;
        float t = linear_exponent == 1.0 ? base : pow(base, linear_exponent);
        k += 1;
        vec2 d = sample_at(t);
        if (d.x < 0.0) {
            hi_t = t;
            hi = d;
            found = true;
            break;
        }
        lo_t = t;
        lo = d;
    }
    float hit_t = hi_t;
    vec2 best = hi;
    if (found) {
        for (int round_index = 0; round_index < bisection_steps; ++round_index) {
            b += 1;
            precise float mid = (lo_t + hi_t) * 0.5;
            vec2 d = sample_at(mid);
            if (d.x < 0.0) {
                hi_t = mid;
                hi = d;
            } else {
                lo_t = mid;
                lo = d;
            }
        }
        hit_t = hi_t;
        best = hi;
        precise float denominator = lo.x - hi.x;
        precise float weight = lo.x / denominator;
        if (use_secant != 0 && !isnan(weight)) {  // NaN: lo saw only background
            b += 1;
            precise float t = lo_t * (1.0 - weight) + hi_t * weight;
            vec2 d = sample_at(t);
            precise float bound = lo.x * SECANT_IMPROVEMENT;
            if (abs(d.x) < bound) {
                hit_t = t;
                best = d;
            }
        }
    }
    // The final point's nearest texel, clamped into the image: its thickness and its colour.
    ivec2 final_pixel = clamp(pixel_of(point_at(hit_t).xy), ivec2(0), ivec2(size.y - 1, size.x - 1));
    float limit = thickness_at(texel_of_pixel(final_pixel));
    bool hit = found && best.y < limit && best.x < limit;
#ifdef SSR_LAYERS_2
    // A crossing rejected for thickness: layer 2's slab at the final point, once.
    bool on_second = found && !hit && second_hit(point_at(hit_t).z, texel_of_pixel(final_pixel));
    hit = hit || on_second;
#endif
    if (!hit) {
        int reason = found ? END_REASON_THICKNESS : (clipped ? END_REASON_OFFSCREEN : END_REASON_END);
        steps = ivec4(k, b, reason, 0);
        return;
    }
    vec2 point = point_at(hit_t).xy;
    // View-space point: (P k0 + t c (E k1 - P k0)) / k, divided by one reciprocal as Dr.Jit does.
    precise float k_hit = k0 + hit_t * segment_k;
    precise vec3 a = P * k0;
    precise vec3 span = E * k1 - a;
    precise float along = hit_t * clip_t;
    precise vec3 numerator = a + along * span;
    precise float inverse = 1.0 / k_hit;
    // The colour of the hit pixel, clamped into the image.
    ivec2 pixel = clamp(pixel_of(point), ivec2(0), ivec2(size.y - 1, size.x - 1));
    write_hit(k, b, point, numerator * inverse, pixel);
#ifdef SSR_LAYERS_2
    if (on_second) {
        write_second_color(pixel);
    }
#endif
}
