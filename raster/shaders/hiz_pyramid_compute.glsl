#version 430
// The min-depth pyramid of the `hiz` march (ssrtruth.kernels.pyramid.min_depth_pyramid
// on the GPU), one dispatch per mip level of an R32F texture.
//
// Layout: rows top-down (texel (c, r) of every level is project pixel block
// (row r, column c)), unlike the G-buffer textures, so that the 2x2 blocks of
// every level line up with the image's top-left corner as in numpy. The
// texture is padded to a multiple of 2^(levels - 1) texels: each level is
// exactly half the one below, the padding holds +inf (never the minimum), so
// texel (r, c) of level l is the minimum over pixels [r 2^l, (r+1) 2^l) x
// [c 2^l, (c+1) 2^l) of the image, as ceil-sized levels are.
//
// Variants: HIZ_LEVEL0 copies linear depth (+inf on the background and in the
// padding); otherwise level l = min of the 2x2 texels of level l - 1.

layout(local_size_x = 8, local_size_y = 8) in;

const float INFINITY = uintBitsToFloat(0x7f800000u);

layout(r32f, binding = 0) writeonly uniform image2D target;  // level l

#ifdef HIZ_LEVEL0
uniform sampler2D position_texture;  // w: 1 where the pixel holds geometry
uniform sampler2D depth_texture;     // r: linear depth (GL rows, bottom-up)
uniform ivec2 size;                  // (W, H) of the image

void main() {
    ivec2 texel = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(texel, imageSize(target)))) {
        return;
    }
    float depth = INFINITY;
    if (texel.x < size.x && texel.y < size.y) {
        ivec2 source = ivec2(texel.x, size.y - 1 - texel.y);  // project row r is GL row H - 1 - r
        if (texelFetch(position_texture, source, 0).w != 0.0) {
            depth = texelFetch(depth_texture, source, 0).r;
        }
    }
    imageStore(target, texel, vec4(depth));
}

#else
layout(r32f, binding = 1) readonly uniform image2D finer;    // level l - 1

void main() {
    ivec2 texel = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(texel, imageSize(target)))) {
        return;
    }
    ivec2 base = texel * 2;
    float a = imageLoad(finer, base).r;
    float b = imageLoad(finer, base + ivec2(1, 0)).r;
    float c = imageLoad(finer, base + ivec2(0, 1)).r;
    float d = imageLoad(finer, base + ivec2(1, 1)).r;
    imageStore(target, texel, vec4(min(min(a, b), min(c, d))));
}
#endif
