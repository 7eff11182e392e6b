#version 430
// The depth layers' resolve (ssrtruth.raster.gbuffer), as resolve_fragment.glsl linearises layer 1: linear
// depth (-z_view, float32) from each layer's depth buffer, +inf where the layer has nothing at the pixel.
//   LAYERS_BACK      the back-face depth pass's buffer -> location 0
//   LAYERS_SECOND    the depth peel's buffer and its albedo target (a: drawn) -> location SECOND_LOCATION
uniform float near;
uniform float far;

const float INFINITY = uintBitsToFloat(0x7f800000u);

float linear_depth(float depth) {  // Camera.linear_depth
    return (2.0 * near * far) / ((far + near) - (depth * 2.0 - 1.0) * (far - near));
}

#ifdef LAYERS_BACK
uniform sampler2D back_buffer;
layout(location = 0) out float out_back_depth;
#endif
#ifdef LAYERS_SECOND
uniform sampler2D second_buffer;
uniform sampler2D second_albedo;
layout(location = SECOND_LOCATION) out float out_second_depth;
#endif

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
#ifdef LAYERS_BACK
    float back = texelFetch(back_buffer, texel, 0).r;
    out_back_depth = back < 1.0 ? linear_depth(back) : INFINITY;  // 1: cleared, no back face behind
#endif
#ifdef LAYERS_SECOND
    bool drawn = texelFetch(second_albedo, texel, 0).a > 0.5;
    out_second_depth = drawn ? linear_depth(texelFetch(second_buffer, texel, 0).r) : INFINITY;
#endif
}
