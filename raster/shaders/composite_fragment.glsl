#version 430
// The full-screen composite: SSR blended with a cubemap or billboard
// fallback by the thesis's modes, the optional distance blur, Schlick Fresnel
// from the G-buffer's R0, as ssrtruth.fallback.resolve_variants computes it.
#define FALLBACK_NONE 0
#define FALLBACK_CM 1
#define FALLBACK_PCCM 2
#define FALLBACK_BBR 3
#define BLEND_ADD 0
#define BLEND_BINARY 1
#define BLEND_FADE 2

uniform sampler2D gbuffer_color;
uniform sampler2D gbuffer_position;  // w: valid
uniform sampler2D gbuffer_normal;    // w: reflective
uniform sampler2D gbuffer_material;  // rgb: R0
uniform sampler2D ssr_result;        // x, y (project pixels, y down), hit flag, confidence
uniform sampler2D ssr_color;
uniform sampler2D ssr_hit_position;  // xyz: view-space hit point
uniform samplerCube cubemap;         // nearest texel, as the numpy lookup
// Billboards (BBR), as ssrtruth.billboards.lookup: K quads, their N x N textures in array layers.
uniform int billboard_count;                 // 0: BBR is CM
uniform int billboard_resolution;            // N
uniform float billboard_alpha_threshold;
uniform sampler2DArray billboard_color;      // rgb: radiance; texel (column, row, quad), row 0 at the top
uniform sampler2DArray billboard_coverage;   // r: alpha, g: offset along the normal (m)
uniform sampler2D billboard_quads;           // row k: (centre, half_u), (u, half_v), (v, 0), (normal, 0)

uniform int fallback;
uniform int blend_mode;
uniform bool ssr_enabled;            // false: the fallback alone
uniform float blur_pixels_per_metre; // 0: no blur
uniform bool blur_rough_only;        // the glossy mode "blur": mirrors keep the sharp fetch
uniform mat3 view_to_world;
uniform vec3 view_origin_world;      // the eye
uniform vec3 probe;
uniform vec3 proxy_min;
uniform vec3 proxy_max;
uniform int height;

layout(location = 0) out vec4 out_composite;
layout(location = 1) out vec4 out_reflection;

vec3 parallax_corrected(vec3 origin, vec3 direction) {
    // Lagarde & Zanuttini 2012; points within 1e-4 of the box size count as inside.
    float slack = 1e-4 * max(max(proxy_max.x - proxy_min.x, proxy_max.y - proxy_min.y), proxy_max.z - proxy_min.z);
    bool near_box = all(greaterThanEqual(origin, proxy_min - slack)) && all(lessThanEqual(origin, proxy_max + slack));
    vec3 x = clamp(origin, proxy_min, proxy_max);
    vec3 far_plane = mix(proxy_min, proxy_max, greaterThan(direction, vec3(0.0)));
    vec3 t_axes = vec3(1e38);
    for (int i = 0; i < 3; ++i) {
        if (direction[i] != 0.0) t_axes[i] = (far_plane[i] - x[i]) / direction[i];
    }
    float t_exit = min(min(t_axes.x, t_axes.y), t_axes.z);
    if (!near_box || t_exit >= 1e38 || t_exit < 0.0) return direction;
    vec3 corrected = x + direction * t_exit - probe;
    float len = length(corrected);
    return len > 1e-12 ? corrected / len : direction;
}

bool billboard_hit(vec3 origin, vec3 direction, out vec3 color) {
    // The alpha-tested quad hit with the smallest surface distance t + offset / (d . n) wins.
    float best = 1e38;
    bool found = false;
    color = vec3(0.0);
    for (int k = 0; k < billboard_count; ++k) {
        vec4 centre = texelFetch(billboard_quads, ivec2(0, k), 0);
        vec4 u = texelFetch(billboard_quads, ivec2(1, k), 0);
        vec3 v = texelFetch(billboard_quads, ivec2(2, k), 0).xyz;
        vec3 n = texelFetch(billboard_quads, ivec2(3, k), 0).xyz;
        float denom = dot(direction, n);
        float t = dot(centre.xyz - origin, n) / denom;
        // Rays from on (or within float noise of) the plane itself do not hit it.
        if (isnan(t) || isinf(t) || !(t > 1e-6 * max(max(centre.w, u.w), 1.0))) continue;
        vec3 p = origin + t * direction - centre.xyz;
        float a = dot(p, u.xyz) / centre.w;
        float b = dot(p, v) / u.w;
        if (abs(a) > 1.0 || abs(b) > 1.0) continue;
        int column = clamp(int(floor((a + 1.0) * 0.5 * float(billboard_resolution))), 0, billboard_resolution - 1);
        int row = clamp(int(floor((1.0 - b) * 0.5 * float(billboard_resolution))), 0, billboard_resolution - 1);
        vec2 coverage = texelFetch(billboard_coverage, ivec3(column, row, k), 0).rg;
        if (coverage.r < billboard_alpha_threshold) continue;
        float surface = t + coverage.g / denom;
        if (!(surface > 0.0)) surface = t;  // behind the ray's origin: ordered by the plane crossing
        if (surface < best) {
            best = surface;
            found = true;
            color = texelFetch(billboard_color, ivec3(column, row, k), 0).rgb;
        }
    }
    return found;
}

vec3 blurred_ssr(vec2 hit_pixel, float ray_length) {
    // The thesis's vertical blur: mean G-buffer colour over pixels_per_metre * length pixels.
    float half_height = max(0.5 * blur_pixels_per_metre * ray_length, 0.5);
    int column = int(floor(hit_pixel.x));
    int top = clamp(int(floor(hit_pixel.y - half_height)), 0, height - 1);
    int bottom = clamp(int(floor(hit_pixel.y + half_height)) + 1, 1, height);
    bottom = max(bottom, top + 1);
    vec3 total = vec3(0.0);
    for (int row = top; row < bottom; ++row) total += texelFetch(gbuffer_color, ivec2(column, height - 1 - row), 0).rgb;
    return total / float(bottom - top);
}

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec3 base = texelFetch(gbuffer_color, texel, 0).rgb;
    vec4 normal = texelFetch(gbuffer_normal, texel, 0);
    if (normal.w < 0.5) {
        out_composite = vec4(base, 1.0);
        out_reflection = vec4(0.0);
        return;
    }
    vec3 p = texelFetch(gbuffer_position, texel, 0).xyz;
    vec3 v = p / max(length(p), 1e-30);
    vec3 n = normal.xyz;
    vec3 r = normalize(v - 2.0 * dot(n, v) * n);

    vec3 fallback_color = vec3(0.0);
    if (fallback != FALLBACK_NONE) {
        vec3 direction = normalize(view_to_world * r);
        vec3 origin = view_to_world * p + view_origin_world;
        if (fallback == FALLBACK_PCCM) direction = parallax_corrected(origin, direction);
        fallback_color = texture(cubemap, direction).rgb;
        vec3 board;
        if (fallback == FALLBACK_BBR && billboard_count > 0 && billboard_hit(origin, direction, board))
            fallback_color = board;  // the billboards, then the cubemap (CM) where they show nothing
    }
    vec3 reflection = fallback_color;
    if (ssr_enabled) {
        vec4 result = texelFetch(ssr_result, texel, 0);
        bool hit = result.z > 0.5;
        vec3 color = texelFetch(ssr_color, texel, 0).rgb;
        if (hit && blur_pixels_per_metre > 0.0 && (!blur_rough_only || texelFetch(gbuffer_material, texel, 0).a > 0.0))
            color = blurred_ssr(result.xy, length(texelFetch(ssr_hit_position, texel, 0).xyz - p));
        if (fallback == FALLBACK_NONE) reflection = hit ? color : vec3(0.0);  // SSR alone
        else if (blend_mode == BLEND_ADD) reflection = (hit ? color : vec3(0.0)) + fallback_color;
        else if (blend_mode == BLEND_BINARY) reflection = hit ? color : fallback_color;
        else {
            float c = hit ? result.w : 0.0;
            reflection = c * color + (1.0 - c) * fallback_color;
        }
    }
    float cos_theta = clamp(-dot(n, v), 0.0, 1.0);
    vec3 r0 = texelFetch(gbuffer_material, texel, 0).rgb;
    float m = 1.0 - cos_theta;
    float m2 = m * m;
    vec3 fresnel = r0 + (1.0 - r0) * (m2 * m2 * m);
    out_composite = vec4((1.0 - fresnel) * base + fresnel * reflection, 1.0);
    out_reflection = vec4(reflection, 1.0);
}
