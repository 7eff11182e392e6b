#version 430
// The glossy modes' normal pass (SSRParams.glossy, ssrtruth.glossy_ssr): which
// pixels a march traces, and on which normal. Its first output replaces the
// G-buffer's normal texture in the march (ssr_common.glsl's mirror_ray reads
// xyz as the normal and traces where w != 0), so the method shaders march
// lobe rays unchanged, as the Dr.Jit driver swaps the G-buffer's normals.
//
// Variants:
//   GLOSSY_MASK     the G-buffer's normal; w cleared on the pixels rougher than
//                   roughness_cutoff (not traced) and, without GLOSSY_KEEP, on
//                   every glossy pixel (stochastic: the mirror pixels' march)
//   GLOSSY_SAMPLE   sample `lattice` of the GGX visible normals on the glossy
//                   pixels the mode traces (w = 1), nothing elsewhere (w = 0);
//                   second output r: the sample's weight G1(wi)
//
// The sampler is ssrtruth.kernels.glossy.visible_normals step for step: the PCG
// hash in uint32 (bit for bit), the rank-1 lattice's offsets as uniforms (the
// float32 values Dr.Jit adds), Duff et al.'s frame, Heitz 2018's listing 1.

uniform sampler2D position_texture;  // xyz: view-space position
uniform sampler2D normal_texture;    // xyz: view-space unit normal; w: 1 = reflective
uniform sampler2D material_texture;  // a: roughness (GGX alpha)
uniform ivec2 size;                  // (W, H)
uniform float roughness_cutoff;      // pixels above it are not traced

layout(location = 0) out vec4 out_normal;  // xyz: the normal the march uses; w: 1 = traced

#ifdef GLOSSY_SAMPLE
layout(location = 1) out vec4 out_weight;  // r: G1(wi), 0 where wi or wo is below the surface

uniform vec2 lattice;                // ((k + 0.5) / K, (k g mod K) / K), rounded to float32
uniform uint seed_hash;              // pcg(glossy_seed)

const float TWO_PI = 6.28318530717958647692;

// Jarzynski & Olano's PCG hash (ssrtruth.kernels.glossy.pcg_hash).
uint pcg(uint value) {
    uint state = value * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// The top 24 bits as a float in [0, 1), exact.
float unit_float(uint bits) {
    return float(bits >> 8u) * (1.0 / 16777216.0);
}
#endif

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec4 normal_sample = texelFetch(normal_texture, texel, 0);
    float alpha = texelFetch(material_texture, texel, 0).a;
    bool reflective = normal_sample.w != 0.0;
    bool glossy = reflective && alpha > 0.0;
    bool cut = glossy && alpha > roughness_cutoff;
#ifdef GLOSSY_MASK
#ifdef GLOSSY_KEEP
    bool traced = reflective && !cut;
#else
    bool traced = reflective && !glossy;
#endif
    out_normal = vec4(normal_sample.xyz, traced ? 1.0 : 0.0);
#else
    out_normal = vec4(0.0);
    out_weight = vec4(0.0);
    if (!glossy || cut) {
        return;
    }
    vec3 p = texelFetch(position_texture, texel, 0).xyz;
    vec3 n = normalize(normal_sample.xyz);
    alpha = max(alpha, 1e-7);
    // Frisvad's basis, as revised by Duff et al. 2017 (no singularity at n.z = -1).
    float sign_z = n.z >= 0.0 ? 1.0 : -1.0;
    float a = -1.0 / (sign_z + n.z);
    float b = n.x * n.y * a;
    vec3 t = vec3(1.0 + sign_z * n.x * n.x * a, sign_z * b, -sign_z * n.x);
    vec3 s = vec3(b, sign_z + n.y * n.y * a, -n.y);
    vec3 wo_view = -normalize(p);
    vec3 wo = vec3(dot(wo_view, t), dot(wo_view, s), dot(wo_view, n));
    // The sample's uniforms: the lattice point shifted by the pixel's hash
    // (the pixel's row-major index in project rows, top-down).
    uint index = uint((size.y - 1 - texel.y) * size.x + texel.x);
    uint key = pcg(index ^ seed_hash);
    float u1 = unit_float(key) + lattice.x;
    u1 = u1 - floor(u1);
    float u2 = unit_float(pcg(key)) + lattice.y;
    u2 = u2 - floor(u2);
    // Heitz 2018, "Sampling the GGX Distribution of Visible Normals", listing 1.
    vec3 vh = normalize(vec3(alpha * wo.x, alpha * wo.y, max(wo.z, 1e-6)));
    float lensq = vh.x * vh.x + vh.y * vh.y;
    float inverse_length = inversesqrt(max(lensq, 1e-30));
    vec3 t1 = lensq > 0.0 ? vec3(-vh.y * inverse_length, vh.x * inverse_length, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 t2 = cross(vh, t1);
    float r = sqrt(u1);
    float phi = TWO_PI * u2;
    float p1 = r * cos(phi);
    float p2 = r * sin(phi);
    float blend = 0.5 * (1.0 + vh.z);
    p2 = (1.0 - blend) * sqrt(max(1.0 - p1 * p1, 0.0)) + blend * p2;
    vec3 nh = t1 * p1 + t2 * p2 + vh * sqrt(max(1.0 - p1 * p1 - p2 * p2, 0.0));
    vec3 m = normalize(vec3(alpha * nh.x, alpha * nh.y, max(nh.z, 0.0)));
    vec3 wi = 2.0 * dot(wo, m) * m - wo;
    // Smith G1 of GGX for the reflected direction: 2 / (1 + sqrt(1 + alpha^2 tan^2)).
    float cos2 = wi.z * wi.z;
    float tan2 = max(1.0 - cos2, 0.0) / max(cos2, 1e-30);
    float g1 = 2.0 / (1.0 + sqrt(1.0 + alpha * alpha * tan2));
    out_weight = vec4(wi.z > 0.0 && wo.z > 0.0 ? g1 : 0.0, 0.0, 0.0, 0.0);
    out_normal = vec4(t * m.x + s * m.y + n * m.z, 1.0);
#endif
}
