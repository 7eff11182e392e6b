#version 430
// Turns what a user's SSR shader wrote (the layout of user_ssr_template.glsl) into the
// layout of the built-in SSR passes (ssr_common.glsl's outputs), which the composite and
// ssrtruth.raster.ssr.read_trace read: the hit's UV becomes project pixels (x right,
// y down from the top), optional outputs the shader lacks come from the G-buffer at the
// hit's pixel, and pixels that are not reflective are cleared. Ours, so it is not timed
// with the user's pass.

uniform sampler2D user_hit;           // xy: UV (origin bottom-left corner); z: hit; w: confidence
uniform sampler2D user_hit_position;  // xyz: view-space hit point (with has_hit_position)
uniform isampler2D user_steps;        // march steps, refinement steps, end reason (with has_steps)
uniform sampler2D user_color;         // rgb: reflection colour (with has_color)
uniform sampler2D gbuffer_position;
uniform sampler2D gbuffer_normal;     // w: reflective
uniform sampler2D gbuffer_color;
uniform ivec2 size;                   // (W, H)
uniform int has_hit_position;
uniform int has_steps;
uniform int has_color;

layout(location = 0) out vec4 result;        // hit x, hit y (project pixels), hit 0/1, confidence
layout(location = 1) out vec4 hit_position;  // xyz: view-space point of the hit
layout(location = 2) out ivec4 steps;        // march steps, refinement steps, end reason, 0
layout(location = 3) out vec4 hit_color;     // rgb: colour of the hit

const int END_HIT = 1;
const int END_THICKNESS = 5;

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    result = vec4(0.0);
    hit_position = vec4(0.0);
    steps = ivec4(0);
    hit_color = vec4(0.0);
    if (texelFetch(gbuffer_normal, texel, 0).w == 0.0) {
        return;  // not reflective: not traced
    }
    vec4 hit = texelFetch(user_hit, texel, 0);
    ivec4 counts = has_steps != 0 ? texelFetch(user_steps, texel, 0) : ivec4(0);
    if (!(hit.z > 0.5)) {
        // A miss keeps its reason where it is one of the misses' codes; otherwise "unknown" (0).
        int reason = (counts.z > END_HIT && counts.z <= END_THICKNESS) ? counts.z : 0;
        steps = ivec4(counts.x, counts.y, reason, 0);
        return;
    }
    vec2 point = vec2(hit.x * float(size.x), (1.0 - hit.y) * float(size.y));
    // The hit's project pixel (row, column), clamped into the image, and its texel.
    ivec2 pixel = clamp(ivec2(floor(point.y), floor(point.x)), ivec2(0), ivec2(size.y - 1, size.x - 1));
    ivec2 hit_texel = ivec2(pixel.y, size.y - 1 - pixel.x);
    float confidence = hit.w >= 0.0 ? min(hit.w, 1.0) : 0.0;  // NaN: 0
    result = vec4(point, 1.0, confidence);
    vec3 position = has_hit_position != 0 ? texelFetch(user_hit_position, texel, 0).xyz
                                          : texelFetch(gbuffer_position, hit_texel, 0).xyz;
    hit_position = vec4(position, 1.0);
    steps = ivec4(counts.x, counts.y, END_HIT, 0);
    vec3 color = has_color != 0 ? texelFetch(user_color, texel, 0).rgb : texelFetch(gbuffer_color, hit_texel, 0).rgb;
    hit_color = vec4(color, 1.0);
}
