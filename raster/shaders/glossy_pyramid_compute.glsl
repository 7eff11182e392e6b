#version 430
// The mean-colour pyramid of the `mip` glossy mode (ssrtruth.kernels.glossy.colour_pyramid
// on the GPU), one dispatch per mip level of an RGBA32F texture. Not glGenerateMipmap:
// GL's non-power-of-two levels are floor-sized and its filter is the driver's,
// while ours are ceil-sized means of the pixels that exist.
//
// Layout as the hiz pyramid (hiz_pyramid_compute.glsl): rows top-down, the texture
// padded to a multiple of 2^(levels - 1) texels with empty texels, so that texel
// (c, r) of level l covers pixels [r 2^l, (r+1) 2^l) x [c 2^l, (c+1) 2^l).
// rgb: the mean colour of the pixels of the block that exist; a: their count
// (0 in the padding), so that each level is the count-weighted mean of the 2x2 below.
//
// Variants: GLOSSY_LEVEL0 copies the G-buffer's colour; otherwise level l from l - 1.

layout(local_size_x = 8, local_size_y = 8) in;

layout(rgba32f, binding = 0) writeonly uniform image2D target;  // level l

#ifdef GLOSSY_LEVEL0
uniform sampler2D color_texture;  // rgb: the G-buffer's colour (GL rows, bottom-up)
uniform ivec2 size;               // (W, H) of the image

void main() {
    ivec2 texel = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(texel, imageSize(target)))) {
        return;
    }
    vec4 value = vec4(0.0);
    if (texel.x < size.x && texel.y < size.y) {
        value = vec4(texelFetch(color_texture, ivec2(texel.x, size.y - 1 - texel.y), 0).rgb, 1.0);
    }
    imageStore(target, texel, value);
}

#else
layout(rgba32f, binding = 1) readonly uniform image2D finer;  // level l - 1

void main() {
    ivec2 texel = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(texel, imageSize(target)))) {
        return;
    }
    ivec2 base = texel * 2;
    vec4 a = imageLoad(finer, base);
    vec4 b = imageLoad(finer, base + ivec2(1, 0));
    vec4 c = imageLoad(finer, base + ivec2(0, 1));
    vec4 d = imageLoad(finer, base + ivec2(1, 1));
    float count = a.a + b.a + c.a + d.a;
    vec3 sum = a.rgb * a.a + b.rgb * b.a + c.rgb * c.a + d.rgb * d.a;
    imageStore(target, texel, count > 0.0 ? vec4(sum / count, count) : vec4(0.0));
}
#endif
