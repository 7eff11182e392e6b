#version 430
// A plain linear SSR march, written only against ssrtruth's user-shader interface
// (raster/shaders/user_ssr_template.glsl in the package). Run it with
//     ssrtruth raster atrium --shader examples/ssr_linear.glsl -o out
// From each reflective pixel, step along the mirror ray in view space in max_steps equal
// steps over max_distance; the first sample that lies behind the depth buffer by less
// than `thickness` is the hit. No refinement, no jitter, no hierarchy.

uniform sampler2D gbuffer_position;      // xyz: view-space position; w: 1 = geometry
uniform sampler2D gbuffer_normal;        // xyz: view-space normal; w: 1 = reflective
uniform sampler2D gbuffer_linear_depth;  // r: -z_view
uniform vec2 resolution;                 // (W, H) pixels
uniform mat4 projection;                 // view -> clip (OpenGL)
uniform float near;
uniform int max_steps;
uniform float thickness;
uniform float max_distance;

layout(location = 0) out vec4 ssr_hit;           // xy: hit UV; z: 1 = hit; w: confidence
layout(location = 1) out vec4 ssr_hit_position;  // xyz: view-space hit point
layout(location = 2) out ivec4 ssr_steps;        // march steps, refinement steps, end reason

const int END_HIT = 1;
const int END_OFFSCREEN = 3;
const int END_END = 4;

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    ssr_hit = vec4(0.0);
    ssr_hit_position = vec4(0.0);
    ssr_steps = ivec4(0);
    vec4 normal = texelFetch(gbuffer_normal, texel, 0);
    if (normal.w == 0.0) {
        return;  // not reflective: not traced
    }
    vec3 origin = texelFetch(gbuffer_position, texel, 0).xyz;
    vec3 direction = reflect(normalize(origin), normal.xyz);
    float step_length = max_distance / float(max_steps);
    int reason = END_END;
    int taken = 0;
    for (int i = 1; i <= max_steps; ++i) {
        vec3 point = origin + direction * (step_length * float(i));
        if (point.z > -near) {
            break;  // in front of the near plane: the ray's end
        }
        vec4 clip = projection * vec4(point, 1.0);
        vec2 uv = clip.xy / clip.w * 0.5 + 0.5;
        if (any(lessThan(uv, vec2(0.0))) || any(greaterThanEqual(uv, vec2(1.0)))) {
            reason = END_OFFSCREEN;
            break;
        }
        taken = i;
        ivec2 sample_texel = ivec2(uv * resolution);
        if (texelFetch(gbuffer_position, sample_texel, 0).w == 0.0) {
            continue;  // background: nothing to hit
        }
        float behind = -point.z - texelFetch(gbuffer_linear_depth, sample_texel, 0).r;
        if (behind > 0.0 && behind < thickness) {
            ssr_hit = vec4(uv, 1.0, 1.0);
            ssr_hit_position = vec4(point, 1.0);
            ssr_steps = ivec4(taken, 0, END_HIT, 0);
            return;
        }
    }
    ssr_steps = ivec4(taken, 0, reason, 0);
}
