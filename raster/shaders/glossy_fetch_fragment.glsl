#version 430
// The `mip` glossy mode's fetch (ssrtruth.glossy_ssr.apply_mip): after the mirror
// march, each hit of a glossy pixel the mode traces takes its colour from the
// mean-colour pyramid (glossy_pyramid_compute.glsl) at the level of the
// reflection cone's footprint, fetched trilinearly with texelFetch (texel (c, r)
// of level l centred at ((c + 0.5) 2^l, (r + 0.5) 2^l), clamped to the level's
// ceil(W / 2^l) x ceil(H / 2^l) texels that exist). The other outputs are the
// march's, copied.

uniform sampler2D march_result;       // hit x, hit y (pixels), hit 0/1, confidence
uniform sampler2D march_position;
uniform isampler2D march_steps;
uniform sampler2D march_color;
uniform sampler2D normal_texture;     // the G-buffer's: w: 1 = reflective
uniform sampler2D material_texture;   // a: roughness
uniform sampler2D pyramid_texture;    // the colour pyramid, rows top-down, `levels` mip levels
uniform ivec2 size;                   // (W, H)
uniform int levels;                   // hiz_level_limit(W, H)
uniform float roughness_cutoff;

const float LOG_0244 = -1.41058705;   // ln 0.244 (Uludag's cone)

layout(location = 0) out vec4 result;
layout(location = 1) out vec4 hit_position;
layout(location = 2) out ivec4 steps;
layout(location = 3) out vec4 hit_color;

// Bilinear within level `level` at screen point `point` (pixels, top-down), clamped to its texels.
vec3 bilinear(vec2 point, int level) {
    ivec2 extent = (size + (1 << level) - 1) >> level;
    vec2 uv = point * exp2(-float(level)) - 0.5;
    vec2 corner = floor(uv);
    vec2 f = uv - corner;
    ivec2 c0 = ivec2(corner);
    vec3 value = vec3(0.0);
    for (int dy = 0; dy < 2; ++dy) {
        for (int dx = 0; dx < 2; ++dx) {
            ivec2 at = clamp(c0 + ivec2(dx, dy), ivec2(0), extent - 1);
            float w = (dx == 1 ? f.x : 1.0 - f.x) * (dy == 1 ? f.y : 1.0 - f.y);
            value += texelFetch(pyramid_texture, at, level).rgb * w;
        }
    }
    return value;
}

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    result = texelFetch(march_result, texel, 0);
    hit_position = texelFetch(march_position, texel, 0);
    steps = texelFetch(march_steps, texel, 0);
    hit_color = texelFetch(march_color, texel, 0);
    float alpha = texelFetch(material_texture, texel, 0).a;
    bool glossy = texelFetch(normal_texture, texel, 0).w != 0.0 && alpha > 0.0 && !(alpha > roughness_cutoff);
    if (!glossy || !(result.z > 0.5)) {
        return;
    }
    // Cone half-angle: half of acos(c), c = 0.244^(1 / (n + 1)), n = 2 / alpha^2 - 2 (Walter et al.; Uludag).
    // tan(acos(c) / 2) = sqrt((1 - c) / (1 + c)), with 1 - c = -expm1(k) by its series where k is small:
    // acos and 1 - exp(k) in float32 lose the digits a smooth floor's small cone needs.
    float a = clamp(alpha, 0.0, 1.0);
    float a2 = a * a;
    float k = LOG_0244 * a2 / (2.0 - a2);
    float one_minus_c = abs(k) < 0.03 ? -k * (1.0 + k * (0.5 + k * (1.0 / 6.0 + k / 24.0))) : 1.0 - exp(k);
    float tan_theta = sqrt(one_minus_c / (2.0 - one_minus_c));
    vec2 centre = vec2(float(texel.x) + 0.5, float(size.y - 1 - texel.y) + 0.5);
    // Uludag's incircle of the cone's triangle: 2 r = 2 l t (sqrt(1 + t^2) - t).
    float diameter = 2.0 * length(result.xy - centre) * tan_theta * (sqrt(1.0 + tan_theta * tan_theta) - tan_theta);
    int top = levels - 1;
    float level = clamp(log2(max(diameter, 1.0)), 0.0, float(top));
    float lower = min(floor(level), float(max(top - 1, 0)));
    float f = level - lower;
    int l0 = int(lower);
    vec3 colour = bilinear(result.xy, l0) * (top == 0 ? 1.0 : 1.0 - f);
    if (top > 0) {
        colour += bilinear(result.xy, min(l0 + 1, top)) * f;
    }
    hit_color = vec4(colour, 1.0);
}
