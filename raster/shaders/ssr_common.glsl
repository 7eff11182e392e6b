// What every SSR march shares, included by ssr_, dda_, hiz_ and linear_fragment.glsl
// (the include line is expanded by ssrtruth.raster.programs.shader_source):
// the G-buffer inputs, the camera and the common parameters, the outputs, the
// float32 arithmetic of Dr.Jit, the mirror ray's set-up and the hit's outputs.
//
// Coordinates: project pixels (x right, y DOWN from the top, as Camera.project);
// project pixel (row r, column c) is texel (c, H - 1 - r) of the GL textures, and
// the fragment's own pixel is texel ivec2(gl_FragCoord.xy).
//
// Arithmetic: every local is `precise` so that no driver contracts a * b + c
// into an fma Dr.Jit does not use; fused() stands for the fma()s Dr.Jit does use.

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

// SSRParams (resolved) that every march reads.
uniform float thickness;             // metres (linear) or window-depth units (ndc)
uniform float max_distance;          // metres
uniform float min_hit_distance_squared;  // pixels^2 (not read by linear)
uniform float edge_fade_scale;       // 1 / (edge_fade min(W, H)); 0: no edge fade

// --------------------------------------------------------------- outputs
layout(location = 0) out vec4 result;        // hit x, hit y (pixels), hit 0/1, confidence
layout(location = 1) out vec4 hit_position;  // xyz: view-space point of the ray at the hit
layout(location = 2) out ivec4 steps;        // march steps, refinement steps, end reason, 0
layout(location = 3) out vec4 hit_color;     // rgb: colour at the hit pixel

const float INFINITY = uintBitsToFloat(0x7f800000u);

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

// The ray's depth where k = 1 / -z: window depth (SSR_DEPTH_NDC) or linear depth 1 / k.
float depth_of_k(float k) {
#ifdef SSR_DEPTH_NDC
    precise float z = -1.0 / k;
    precise float depth = window_depth(z);
#else
    precise float depth = 1.0 / k;
#endif
    return depth;
}

// Closer to the ray's origin on screen than min_hit_distance (a self-hit).
bool near_origin(vec2 point, vec2 ray_origin) {
    precise float dx = point.x - ray_origin.x;
    precise float dy = point.y - ray_origin.y;
    precise float distance_squared = dx * dx + dy * dy;
    return distance_squared < min_hit_distance_squared;
}

// ------------------------------------------------------------ the ray
// Clears the outputs, then sets up the mirror ray of the fragment at `texel` as
// the Dr.Jit kernels do (ssrtruth.kernels.ray_setup): P, R = normalize(V - 2 (N . V) N)
// with V = P / |P|, and the length L shortened so that rays towards the camera end
// in front of the near plane. False where the pixel is not traced: not reflective
// (outputs 0), or L <= 0 (no hit, 0 steps, ended at once).
bool mirror_ray(ivec2 texel, out vec3 P, out vec3 R, out float L) {
    result = vec4(0.0);
    hit_position = vec4(0.0);
    steps = ivec4(0);
    hit_color = vec4(0.0);

    vec4 normal_sample = texelFetch(normal_texture, texel, 0);
    if (normal_sample.w == 0.0) {
        return false;  // not reflective: not traced
    }
    P = texelFetch(position_texture, texel, 0).xyz;
    vec3 N = normal_sample.xyz;
    precise vec3 V = normalized(P);
    precise float two_n_dot_v = 2.0 * dot_fused(N, V);
    precise vec3 mirrored = V - two_n_dot_v * N;
    R = normalized(mirrored);

    L = max_distance;
    if (R.z > 0.0) {
        precise float limit = (near_limit - P.z) / R.z;
        L = min(max_distance, limit);
    }
    if (!(L > 0.0)) {
        steps = ivec4(0, 0, END_REASON_END, 0);
        return false;  // not usable: no hit, 0 steps, ended at once
    }
    return true;
}

// ------------------------------------------------------------ the hit
// The edge-fade confidence of a hit at screen point `point`, in [0, 1].
float edge_confidence(vec2 point) {
    float confidence = 1.0;
    if (edge_fade_scale > 0.0) {
        precise float edge = min(min(point.x, size_float.x - point.x), min(point.y, size_float.y - point.y));
        precise float scaled = edge * edge_fade_scale;
        confidence = min(max(scaled, 0.0), 1.0);
    }
    return confidence;
}

// The outputs of a hit: `march` march steps and `refine` refinement steps, the hit
// at screen point `point`, view-space `position`, and the colour of project pixel
// (row, column) = `pixel`.
void write_hit(int march, int refine, vec2 point, vec3 position, ivec2 pixel) {
    steps = ivec4(march, refine, END_REASON_HIT, 0);
    result = vec4(point, 1.0, edge_confidence(point));
    hit_position = vec4(position, 1.0);
    hit_color = vec4(texelFetch(color_texture, ivec2(pixel.y, size.y - 1 - pixel.x), 0).rgb, 1.0);
}

// Project pixel (row, column) of an on-screen point: (floor(y), floor(x)).
ivec2 pixel_of(vec2 point) {
    return ivec2(int(floor(point.y)), int(floor(point.x)));
}

// ------------------------------------------------------------ depth layers
// SSRParams.thickness_mode and .layers ("Per-pixel thickness and a second depth
// layer" in ssrtruth.ssr_params; ssrtruth.kernels.DepthLayers), compile-time variants:
//   SSR_THICKNESS_BACKFACE  each thickness test uses its pixel's own thickness
//                           back - scene (compared units, clamped at 0), `thickness`
//                           where there is no back face or the pixel is background
//   SSR_LAYERS_2            a sample behind layer 1 without a layer-1 hit also tests
//                           layer 2's slab [second, second + thickness]
// Without them every helper below is the constant `thickness` or absent: today's passes.
#ifdef SSR_THICKNESS_BACKFACE
uniform sampler2D back_depth_texture;    // r: linear depth of the nearest back face behind layer 1; +inf: none
#endif
#ifdef SSR_LAYERS_2
uniform sampler2D second_depth_texture;  // r: linear depth of the second layer; +inf: none
uniform sampler2D second_color_texture;  // rgb: its colour (the same shading as color_texture)
#endif

// The GL texel of project pixel (row, column) = `pixel`.
ivec2 texel_of_pixel(ivec2 pixel) {
    return ivec2(pixel.y, size.y - 1 - pixel.x);
}

// The GL texel of an on-screen point (truncation is floor for non-negative coordinates).
ivec2 texel_at(vec2 point) {
    return ivec2(int(point.x), size.y - 1 - int(point.y));
}

// A linear depth (+inf: none) in the units the march compares (ssrtruth.kernels._compared).
float compared_depth(float linear) {
#ifdef SSR_DEPTH_NDC
    if (isinf(linear) || isnan(linear)) {
        return INFINITY;
    }
    precise float z = -linear;
    precise float depth = window_depth(z);
    return depth;
#else
    return linear;
#endif
}

// The thickness a test at GL texel `texel` uses (ssrtruth.kernels.pixel_thickness).
float thickness_at(ivec2 texel) {
#ifdef SSR_THICKNESS_BACKFACE
    float back = texelFetch(back_depth_texture, texel, 0).r;
    bool valid = texelFetch(position_texture, texel, 0).w != 0.0;
    if (!valid || isinf(back) || isnan(back)) {
        return thickness;  // background or an open surface: the constant
    }
    precise float own = compared_depth(back) - texelFetch(depth_texture, texel, 0).r;
    return max(own, 0.0);
#else
    return thickness;
#endif
}

// thickness_at where the march has just read the scene depth there (`scene`, compared units, +inf on
// background: the same test as the valid flag): one fetch instead of three, for tests taken every step.
float thickness_given(ivec2 texel, float scene) {
#ifdef SSR_THICKNESS_BACKFACE
    float back = texelFetch(back_depth_texture, texel, 0).r;
    if (isinf(scene) || isinf(back) || isnan(back)) {
        return thickness;
    }
    precise float own = compared_depth(back) - scene;
    return max(own, 0.0);
#else
    return thickness;
#endif
}

#ifdef SSR_LAYERS_2
// Layer 2 at GL texel `texel` holds a ray at compared depth `ray_depth`: 0 <= ray - second <= thickness
// (the constant; never where the pixel has no second layer).
bool second_hit(float ray_depth, ivec2 texel) {
    float second = compared_depth(texelFetch(second_depth_texture, texel, 0).r);
    precise float delta2 = ray_depth - second;
    return delta2 >= 0.0 && delta2 <= thickness;
}

// A hit on layer 2 shows layer 2's colour at project pixel `pixel` (after write_hit).
void write_second_color(ivec2 pixel) {
    hit_color = vec4(texelFetch(second_color_texture, texel_of_pixel(pixel), 0).rgb, 1.0);
}
#endif
