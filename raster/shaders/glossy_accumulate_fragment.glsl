#version 430
// The stochastic mode's accumulation and resolve (ssrtruth.glossy_ssr.trace_stochastic):
// after each of the K lobe marches, GLOSSY_ACCUMULATE folds that march's outputs
// into the running sums (ping-pong: reads the previous sums, writes the next);
// GLOSSY_RESOLVE then writes the SSR pass's four outputs: the lobe's resolve on
// the glossy pixels the mode traces, the mirror march elsewhere.
//
// Per pixel, with w the sample's weight and f the ray's confidence (edge fade,
// 0 without a hit): colour = sum(w f c) / sum(w f), confidence = sum(w f) / sum(w),
// the hit geometry of the ray with the largest w f among those that hit, the
// steps summed, and without a hit the end reason of the heaviest ray that missed.

uniform ivec2 size;  // (W, H)

#ifdef GLOSSY_ACCUMULATE
uniform int first;                    // 1 for the first ray: no previous sums
// The previous sums (ignored when `first`).
uniform sampler2D previous_color;     // rgb: sum w f c; a: sum w f
uniform sampler2D previous_weight;    // r: sum w; g: largest w f of a hit (-1: none); b: largest w of a miss (-1)
uniform sampler2D previous_hit;       // xy: hit point of the strongest ray
uniform sampler2D previous_position;  // xyz: its view-space hit point
uniform isampler2D previous_steps;    // march steps, refinement steps, end reason of the heaviest miss
// This ray: the march's outputs and the sample's weight.
uniform sampler2D ray_result;         // x, y, hit 0/1, confidence
uniform sampler2D ray_position;
uniform isampler2D ray_steps;
uniform sampler2D ray_color;
uniform sampler2D ray_weight;         // r: w

layout(location = 0) out vec4 out_color;
layout(location = 1) out vec4 out_weight;
layout(location = 2) out vec4 out_hit;
layout(location = 3) out vec4 out_position;
layout(location = 4) out ivec4 out_steps;

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec4 color = vec4(0.0);
    vec4 weights = vec4(0.0, -1.0, -1.0, 0.0);
    vec4 hit_point = vec4(0.0);
    vec4 position = vec4(0.0);
    ivec4 steps = ivec4(0, 0, END_REASON_END, 0);
    if (first == 0) {
        color = texelFetch(previous_color, texel, 0);
        weights = texelFetch(previous_weight, texel, 0);
        hit_point = texelFetch(previous_hit, texel, 0);
        position = texelFetch(previous_position, texel, 0);
        steps = texelFetch(previous_steps, texel, 0);
    }
    vec4 result = texelFetch(ray_result, texel, 0);
    ivec4 ray = texelFetch(ray_steps, texel, 0);
    float w = texelFetch(ray_weight, texel, 0).r;
    bool hit = result.z > 0.5;
    float strength = hit ? w * result.w : 0.0;
    color += vec4(strength * texelFetch(ray_color, texel, 0).rgb, strength);
    weights.r += w;
    steps.xy += ray.xy;
    if (hit && strength > weights.g) {
        weights.g = strength;
        hit_point = vec4(result.xy, 0.0, 0.0);
        position = vec4(texelFetch(ray_position, texel, 0).xyz, 1.0);
    }
    // The reason of the heaviest ray that found nothing usable: a miss, or a hit of no strength (faded to
    // 0 at the screen's edge: offscreen), as the Dr.Jit driver.
    if ((!hit || strength <= 0.0) && w > weights.b) {
        weights.b = w;
        steps.z = hit ? END_REASON_OFFSCREEN : ray.z;
    }
    out_color = color;
    out_weight = weights;
    out_hit = hit_point;
    out_position = position;
    out_steps = steps;
}

#else  // GLOSSY_RESOLVE
uniform sampler2D normal_texture;     // the G-buffer's: w: 1 = reflective
uniform sampler2D material_texture;   // a: roughness
uniform float roughness_cutoff;
uniform sampler2D sum_color;          // the sums after the last ray (as above)
uniform sampler2D sum_weight;
uniform sampler2D sum_hit;
uniform sampler2D sum_position;
uniform isampler2D sum_steps;
uniform sampler2D mirror_result;      // the mirror pixels' march (the glossy ones not traced)
uniform sampler2D mirror_position;
uniform isampler2D mirror_steps;
uniform sampler2D mirror_color;

// The SSR pass's outputs (ssr_common.glsl).
layout(location = 0) out vec4 result;
layout(location = 1) out vec4 hit_position;
layout(location = 2) out ivec4 steps;
layout(location = 3) out vec4 hit_color;

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    float alpha = texelFetch(material_texture, texel, 0).a;
    bool glossy = texelFetch(normal_texture, texel, 0).w != 0.0 && alpha > 0.0 && !(alpha > roughness_cutoff);
    if (!glossy) {  // mirror pixels, the cut-off and the others: the mirror march (cleared where not traced)
        result = texelFetch(mirror_result, texel, 0);
        hit_position = texelFetch(mirror_position, texel, 0);
        steps = texelFetch(mirror_steps, texel, 0);
        hit_color = texelFetch(mirror_color, texel, 0);
        return;
    }
    vec4 color = texelFetch(sum_color, texel, 0);
    vec4 weights = texelFetch(sum_weight, texel, 0);
    ivec4 sums = texelFetch(sum_steps, texel, 0);
    bool found = color.a > 0.0;
    float confidence = weights.r > 0.0 ? color.a / weights.r : 0.0;
    if (found) {
        result = vec4(texelFetch(sum_hit, texel, 0).xy, 1.0, confidence);
        hit_position = texelFetch(sum_position, texel, 0);
        hit_color = vec4(color.rgb / color.a, 1.0);
        steps = ivec4(sums.xy, END_REASON_HIT, 0);
    } else {
        result = vec4(0.0);
        hit_position = vec4(0.0);
        hit_color = vec4(0.0);
        steps = ivec4(sums.xy, sums.z, 0);
    }
}
#endif
