#version 430
// The SSR pass: the `screen` and `view` marches of ssrtruth.ssr_params, step
// for step as the Dr.Jit kernel ssrtruth.kernels.thesis.march runs them, one fragment
// per pixel (drawn with `fullscreen_vertex`).
//
// Compile-time variants (program(..., defines=...)):
//   SSR_METHOD_SCREEN or SSR_METHOD_VIEW   exactly one: the march
//   SSR_DEPTH_NDC                          compare window depth (default: linear)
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

// ---------------------------------------------------------------- inputs
uniform sampler2D position_texture;  // xyz: view-space position; w: 1 = valid
uniform sampler2D normal_texture;    // xyz: view-space unit normal; w: 1 = reflective
uniform sampler2D depth_texture;     // r: linear depth (metres) or window depth (SSR_DEPTH_NDC)
uniform sampler2D color_texture;     // rgb: colour fetched at the hit

// The camera, as Camera.project and Camera.window_depth use it.
uniform ivec2 size;                  // (W, H) pixels
uniform vec2 size_float;             // (W, H) as floats
uniform vec2 projection_scale;       // (f / aspect, f), f = 1 / tan(fov_y / 2)
uniform vec2 window_depth_terms;     // ((far + near) / (far - near), 2 far near / (far - near))
uniform float near_limit;            // -NEAR_CLIP_MARGIN * near (view z the ray must stay below)

// SSRParams (resolved) and the march's constants.
uniform float phase;                 // SCREEN_PHASE (screen); unused by view
uniform int max_steps;
uniform int binary_steps;
uniform float thickness;             // metres (linear) or window-depth units (ndc)
uniform float view_step;             // metres (view)
uniform float max_distance;          // metres
uniform float min_hit_distance_squared;  // pixels^2
uniform float edge_fade_scale;       // 1 / (edge_fade min(W, H)); 0: no edge fade

// --------------------------------------------------------------- outputs
layout(location = 0) out vec4 result;        // hit x, hit y (pixels), hit 0/1, confidence
layout(location = 1) out vec4 hit_position;  // xyz: view-space point of the ray at the hit
layout(location = 2) out ivec4 steps;        // march steps, refinement steps, end reason, 0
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

const float INFINITY = uintBitsToFloat(0x7f800000u);

// The screen point and the ray's depth at parameter s (screen: s in [0, 1];
// view: metres).
vec3 point_at(float s) {
#ifdef SSR_METHOD_SCREEN
    precise float k = fused(s, delta_k, k0);
    precise float x = fused(s, delta_xy.x, start.x);
    precise float y = fused(s, delta_xy.y, start.y);
#ifdef SSR_DEPTH_NDC
    precise float z = -1.0 / k;
    precise float ray_depth = window_depth(z);
#else
    precise float ray_depth = 1.0 / k;
#endif
    return vec3(x, y, ray_depth);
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

bool near_origin(vec2 point) {
    precise float dx = point.x - origin.x;
    precise float dy = point.y - origin.y;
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

    // Set-up: V = P / |P|, R = normalize(V - 2 (N . V) N), as kernels.thesis.march.
    precise vec3 V = normalized(P);
    precise float two_n_dot_v = 2.0 * dot_fused(N, V);
    precise vec3 mirrored = V - two_n_dot_v * N;
    R = normalized(mirrored);

    // Shorten rays towards the camera so that their end stays in front of the near plane.
    L = max_distance;
    if (R.z > 0.0) {
        precise float limit = (near_limit - P.z) / R.z;
        L = min(max_distance, limit);
    }
    if (!(L > 0.0)) {
        steps = ivec4(0, 0, END_REASON_END, 0);
        return;  // not usable: no hit, 0 steps, ended at once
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
        bool crossing = current.delta >= 0.0 && !near_origin(current.point);
        bool enter = crossing && front;
        front = !crossing;
        if (!enter) {
            continue;  // in front, or still behind the surface a rejected search found
        }
        // Bisection between the last sample in front and the first behind.
        precise float lo = s - ds;
        float hi = s;
        float delta_hi = current.delta;
        for (int round_index = 0; round_index < binary_steps; ++round_index) {
            b += 1;
            precise float mid = (lo + hi) * 0.5;
            Sample middle = sample_at(mid);
            if (middle.off || middle.delta >= 0.0) {  // off-screen counts as behind (delta +inf)
                hi = mid;
                delta_hi = middle.delta;
            } else {
                lo = mid;
            }
        }
        if (delta_hi <= thickness) {
            hit = true;
            s_hit = hi;
            break;
        }
        // Thicker than `thickness`: march on, refining again once back in front.
    }
    if (!hit) {
        // The last step only found the end and read no depth; behind a rejected surface: thickness.
        steps = ivec4(k - 1, b, front ? reason : END_REASON_THICKNESS, 0);
        return;
    }
    steps = ivec4(k, b, END_REASON_HIT, 0);
    vec2 point = point_at(s_hit).xy;
    float confidence = 1.0;
    if (edge_fade_scale > 0.0) {
        precise float edge = min(min(point.x, size_float.x - point.x), min(point.y, size_float.y - point.y));
        precise float scaled = edge * edge_fade_scale;
        confidence = min(max(scaled, 0.0), 1.0);
    }
    result = vec4(point, 1.0, confidence);
    hit_position = vec4(position_at(s_hit), 1.0);
    ivec2 fetch = ivec2(int(floor(point.x)), size.y - 1 - int(floor(point.y)));
    hit_color = vec4(texelFetch(color_texture, fetch, 0).rgb, 1.0);
}

#endif
