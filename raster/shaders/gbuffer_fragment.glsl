#version 430
// The G-buffer pass: the thesis's deferred-renderer targets, with the same
// direct lighting as the ground truth's colour layer (emission plus Lambert
// through the BSDF's diffuse base from point, spot and directional lights),
// with shadow maps (one depth atlas, see ssrtruth.raster.shadows) where the
// truth traces shadow rays.
#define MAX_LIGHTS 32
#define KIND_POINT 0.0
#define KIND_SPOT 1.0
#define KIND_DIRECTIONAL 2.0
const float INV_PI = 0.31830988618379067;

in vec3 view_position;
in vec3 view_normal;
in vec2 uv;
in vec3 world_position;

uniform vec3 base_color;
uniform bool has_texture;
uniform sampler2D base_texture;
uniform vec3 emission;
uniform bool twosided;
uniform bool reflective;
uniform float roughness;
uniform vec3 r0;
uniform int shape_id;

uniform int light_count;
uniform vec4 light_position[MAX_LIGHTS];   // view space; w: kind
uniform vec4 light_direction[MAX_LIGHTS];  // view space, where the light shines; w: cos(cutoff)
uniform vec4 light_intensity[MAX_LIGHTS];  // rgb; w: cutoff angle (radians)
uniform float light_beam[MAX_LIGHTS];      // beam width (radians)

uniform bool shadows;
uniform sampler2DShadow shadow_atlas;      // depth, compare mode, 2x2 PCF
uniform int shadow_columns;                // tiles per atlas row
uniform float shadow_tile_size;            // texels
uniform int light_first_tile[MAX_LIGHTS];
uniform float light_texel[MAX_LIGHTS];     // world size of a texel (directional) or per unit distance
uniform vec3 light_world_position[MAX_LIGHTS];
uniform mat3 view_to_world;
layout(std430, binding = 0) readonly buffer ShadowTiles { mat4 tile_matrix[]; };

float visibility(int i, vec3 n_world) {
    vec3 offset = world_position - light_world_position[i];
    int tile = light_first_tile[i];
    float texel = light_texel[i];
    if (light_position[i].w != KIND_DIRECTIONAL) {
        vec3 a = abs(offset);  // cube face by the major axis: +X -X +Y -Y +Z -Z
        int face = (a.x >= a.y && a.x >= a.z) ? (offset.x > 0.0 ? 0 : 1)
                 : (a.y >= a.z ? (offset.y > 0.0 ? 2 : 3) : (offset.z > 0.0 ? 4 : 5));
        tile += face;
        texel *= length(offset);
    }
    // Normal offset against acne on surfaces grazed by the light.
    vec4 clip = tile_matrix[tile] * vec4(world_position + n_world * (1.5 * texel), 1.0);
    vec3 ndc = clip.xyz / clip.w;
    vec2 inside = clamp(ndc.xy * 0.5 + 0.5, vec2(0.5 / shadow_tile_size), vec2(1.0 - 0.5 / shadow_tile_size));
    vec2 origin = vec2(tile % shadow_columns, tile / shadow_columns) * shadow_tile_size;
    vec2 atlas = (origin + inside * shadow_tile_size) / vec2(textureSize(shadow_atlas, 0));
    return texture(shadow_atlas, vec3(atlas, ndc.z * 0.5 + 0.5));
}

#ifdef GBUFFER_PEEL
// The second layer's pass (ssrtruth.raster.gbuffer, back faces culled): a depth peel keeping only what lies
// behind layer 1's depth by more than peel_epsilon (window depth: a few quanta of the depth buffer).
uniform sampler2D first_depth;
uniform float peel_epsilon;
#endif

layout(location = 0) out vec4 out_color;
layout(location = 1) out vec4 out_normal;    // xyz: view normal towards the camera; w: reflective
layout(location = 2) out vec4 out_material;  // rgb: R0; a: roughness
layout(location = 3) out vec4 out_albedo;    // rgb: diffuse reflectance; a: valid
layout(location = 4) out int out_shape;

void main() {
#ifdef GBUFFER_PEEL
    if (gl_FragCoord.z <= texelFetch(first_depth, ivec2(gl_FragCoord.xy), 0).r + peel_epsilon) {
        discard;  // layer 1 itself, or in front of it
    }
#endif
    // gl_FrontFacing: Mitsuba's geometric normal (corner winding) faces the camera.
    vec3 n = normalize(view_normal) * (gl_FrontFacing ? 1.0 : -1.0);
    vec3 albedo = has_texture ? texture(base_texture, uv).rgb : base_color;
    bool shaded = gl_FrontFacing || twosided;  // one-sided BSDFs are black from behind
    vec3 color = gl_FrontFacing ? emission : vec3(0.0);
    if (shaded) {
        for (int i = 0; i < light_count; ++i) {
            vec3 to_light;
            vec3 incoming = light_intensity[i].rgb;
            if (light_position[i].w == KIND_DIRECTIONAL) {
                to_light = -light_direction[i].xyz;
            } else {
                vec3 offset = light_position[i].xyz - view_position;
                float distance2 = dot(offset, offset);
                to_light = offset * inversesqrt(distance2);
                incoming /= distance2;
                if (light_position[i].w == KIND_SPOT) {
                    // Mitsuba's spot falloff: 1 inside the beam, linear in angle to the cutoff.
                    float cos_theta = dot(-to_light, light_direction[i].xyz);
                    float cutoff = light_intensity[i].w;
                    float beam = light_beam[i];
                    float falloff = cos_theta >= cos(beam) ? 1.0 : (cutoff - acos(clamp(cos_theta, -1.0, 1.0))) / max(cutoff - beam, 1e-6);
                    incoming *= cos_theta > light_direction[i].w ? falloff : 0.0;
                }
            }
            float cosine = max(dot(n, to_light), 0.0);
            if (cosine > 0.0 && shadows) incoming *= visibility(i, view_to_world * n);
            color += albedo * INV_PI * cosine * incoming;
        }
    }
    out_color = vec4(color, 1.0);
    out_normal = vec4(n, reflective ? 1.0 : 0.0);
    out_material = reflective ? vec4(r0, roughness) : vec4(0.0);
    out_albedo = vec4(shaded ? albedo : vec3(0.0), 1.0);
    out_shape = shape_id;
}
