#version 430
// The SSR pass: the `screen` and `view` marches of ssrtruth.ssr_params, step
// for step as the Dr.Jit kernel ssrtruth.kernels.thesis.march runs them, one fragment
// per pixel (drawn with `fullscreen_vertex`).
//
// Compile-time variants (program(..., defines=...)):
//   SSR_METHOD_SCREEN or SSR_METHOD_VIEW   exactly one: the march
//   SSR_DEPTH_NDC                          compare window depth (default: linear)
//   SSR_THICKNESS_BACKFACE, SSR_LAYERS_2   thickness_mode "backface", layers 2
//                                          (ssr_common.glsl, "depth layers")
//   SSR_EXACT_FMA                          the driver's fma() is not fused
//                                          (llvmpipe lowers it to mul + add):
//                                          emulate it in double precision
//   SSR_FMA_PROBE                          instead of the pass: one fma() of the
//                                          uniform `probe`, to find that out
// Every numeric parameter is a uniform, so new values do not recompile.
//
// Coordinates: the march runs in the project's pixel coordinates (x right,
// y DOWN from the top, as Camera.project); project pixel (row r, column c) is
// texel (c, H - 1 - r) of the GL textures, and this fragment's own pixel is
// texel ivec2(gl_FragCoord.xy).
//
// Arithmetic: float32 as Dr.Jit runs it. Every local is `precise` so that no
// driver contracts a * b + c into an fma Dr.Jit does not use, and fused()
// stands for the fma()s Dr.Jit does use (dot products, the screen method's
// point(s)). Division is `/` (IEEE on llvmpipe, as Dr.Jit's fdiv). The one
// known difference: Dr.Jit's rsqrt (rsqrt14 plus a Newton step on AVX-512)
// is not reproducible here; the correctly rounded 1 / sqrt used instead
// differs from it by 1 ulp on about a quarter of the inputs, which moves V
// and R by about 1e-7 and the hit point by up to 2^-binary_steps of a step
// where a bisection comparison flips.

#ifdef SSR_FMA_PROBE

uniform vec3 probe;
layout(location = 0) out vec4 probe_out;

void main() {
    precise float value = fma(probe.x, probe.y, probe.z);
    probe_out = vec4(value);
}

#else

#if defined(SSR_METHOD_SCREEN) == defined(SSR_METHOD_VIEW)
#error "define exactly one of SSR_METHOD_SCREEN, SSR_METHOD_VIEW"
#endif

#include "ssr_common.glsl"

// The march's own parameters.
uniform float phase;                 // SCREEN_PHASE (screen); unused by view
uniform int max_steps;
uniform int binary_steps;
uniform float view_step;             // metres (view)

// ------------------------------------------------------------ the ray
vec3 P;          // view-space origin
vec3 R;          // unit mirror direction
float L;         // ray length (metres)
vec2 origin;     // camera.project(P)
#ifdef SSR_METHOD_SCREEN
vec3 E;          // P + R L
vec2 start;      // (x0, y0)
vec2 delta_xy;   // (x1 - x0, y1 - y0)
float k0, k1, delta_k;
#endif

struct Sample {
    vec2 point;      // screen point (pixels)
    bool off;        // off-screen (or not a number)
    float delta;     // ray depth - scene depth; +inf off-screen
};

// The screen point and the ray's depth at parameter s (screen: s in [0, 1];
// view: metres).
vec3 point_at(float s) {
#ifdef SSR_METHOD_SCREEN
    precise float k = fused(s, delta_k, k0);
    precise float x = fused(s, delta_xy.x, start.x);
    precise float y = fused(s, delta_xy.y, start.y);
    return vec3(x, y, depth_of_k(k));
#else
    precise vec3 q = P + R * s;
    precise vec2 screen = project(q);
#ifdef SSR_DEPTH_NDC
    precise float ray_depth = window_depth(q.z);
#else
    precise float ray_depth = -q.z;
#endif
    return vec3(screen, ray_depth);
#endif
}

// View-space point of the ray at s.
vec3 position_at(float s) {
#ifdef SSR_METHOD_SCREEN
    precise float dk = k1 - k0;
    precise float k = k0 + s * dk;
    precise vec3 a = P * k0;
    precise vec3 b = E * k1 - a;
    precise vec3 numerator = a + s * b;
    precise float inverse = 1.0 / k;  // Dr.Jit divides a 3-vector by one reciprocal
    precise vec3 q = numerator * inverse;
    return q;
#else
    precise vec3 q = P + R * s;
    return q;
#endif
}

Sample sample_at(float s) {
    precise vec3 p = point_at(s);
    Sample result_sample;
    result_sample.point = p.xy;
    // Written so that NaN counts as off-screen (the specification's reading);
    // Dr.Jit tests x < 0 || x >= W || ..., which differs for NaN only.
    result_sample.off = !(p.x >= 0.0 && p.x < size_float.x && p.y >= 0.0 && p.y < size_float.y);
    result_sample.delta = INFINITY;
    if (!result_sample.off) {
        // Truncation is floor for on-screen (non-negative) points.
        ivec2 texel = ivec2(int(p.x), size.y - 1 - int(p.y));
        bool valid = texelFetch(position_texture, texel, 0).w != 0.0;
        float scene = valid ? texelFetch(depth_texture, texel, 0).r : INFINITY;  // background never occludes
        precise float delta = p.z - scene;
        result_sample.delta = delta;
    }
    return result_sample;
}

void main() {
    if (!mirror_ray(ivec2(gl_FragCoord.xy), P, R, L)) {
        return;
    }
    origin = project(P);

#ifdef SSR_METHOD_SCREEN
    E = P + R * L;
    start = origin;
    vec2 end_point = project(E);
    k0 = 1.0 / -P.z;
    k1 = 1.0 / -E.z;
    delta_xy = end_point - start;
    delta_k = k1 - k0;
    precise float span = max(max(abs(delta_xy.x), abs(delta_xy.y)), 1e-6);
    precise float ds = 1.0 / span;
    const float s_end = 1.0;
    float march_phase = phase;
#else
    float ds = view_step;
    float s_end = L;
    const float march_phase = 0.0;
#endif

    int k = 0;
    int b = 0;
    bool front = true;
    bool hit = false;
    float s_hit = 0.0;
    int reason = END_REASON_HIT;
    bool on_second = false;  // the hit is on layer 2 (SSR_LAYERS_2)
    while (true) {
        k += 1;
        precise float s = (float(k) + march_phase) * ds;
        if (k > max_steps || s > s_end) {
            reason = k > max_steps ? END_REASON_BUDGET : END_REASON_END;
            break;  // exhausted: no hit
        }
        Sample current = sample_at(s);
        if (current.off) {
            reason = END_REASON_OFFSCREEN;
            break;  // left the screen: no hit
        }
        bool crossing = current.delta >= 0.0 && !near_origin(current.point, origin);
        bool enter = crossing && front;
        front = !crossing;
        if (!enter) {
#ifdef SSR_LAYERS_2
            if (crossing && second_hit(point_at(s).z, texel_at(current.point))) {
                hit = true;  // behind layer 1, inside layer 2's slab: the sample itself
                on_second = true;
                s_hit = s;
                break;
            }
#endif
            continue;  // in front, or still behind the surface a rejected search found
        }
        // Bisection between the last sample in front and the first behind.
        precise float lo = s - ds;
        float hi = s;
        float delta_hi = current.delta;
#ifdef SSR_THICKNESS_BACKFACE
        Sample hi_sample = current;  // the pixel whose thickness the test uses
#endif
        for (int round_index = 0; round_index < binary_steps; ++round_index) {
            b += 1;
            precise float mid = (lo + hi) * 0.5;
            Sample middle = sample_at(mid);
            if (middle.off || middle.delta >= 0.0) {  // off-screen counts as behind (delta +inf)
                hi = mid;
                delta_hi = middle.delta;
#ifdef SSR_THICKNESS_BACKFACE
                hi_sample = middle;
#endif
            } else {
                lo = mid;
            }
        }
#ifdef SSR_THICKNESS_BACKFACE
        // The refined sample's own pixel; an off-screen one (delta +inf) is rejected.
        float limit = hi_sample.off ? 0.0 : thickness_at(texel_at(hi_sample.point));
#else
        float limit = thickness;
#endif
        if (delta_hi <= limit) {
            hit = true;
            s_hit = hi;
            break;
        }
#ifdef SSR_LAYERS_2
        if (second_hit(point_at(s).z, texel_at(current.point))) {
            hit = true;  // the refinement was rejected: layer 2's slab at the sample itself
            on_second = true;
            s_hit = s;
            break;
        }
#endif
        // Thicker than `thickness`: march on, refining again once back in front.
    }
    if (!hit) {
        // The last step only found the end and read no depth; behind a rejected surface: thickness.
        steps = ivec4(k - 1, b, front ? reason : END_REASON_THICKNESS, 0);
        return;
    }
    vec2 point = point_at(s_hit).xy;
    write_hit(k, b, point, position_at(s_hit), pixel_of(point));
#ifdef SSR_LAYERS_2
    if (on_second) {
        write_second_color(pixel_of(point));
    }
#endif
}

#endif
