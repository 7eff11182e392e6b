#version 430
// The back-face depth pass (ssrtruth.raster.gbuffer; front faces culled, depth test LESS): the nearest back
// face behind layer 1, as ssrtruth.gt.layers finds it along the pixel ray. A depth peel: fragments at or in
// front of layer 1's depth plus peel_epsilon (window depth: a few quanta of the depth buffer) are dropped, so
// that a back face seen directly (a two-sided surface from behind) is layer 1, not its own thickness.
uniform sampler2D first_depth;
uniform float peel_epsilon;

void main() {
    if (gl_FragCoord.z <= texelFetch(first_depth, ivec2(gl_FragCoord.xy), 0).r + peel_epsilon) {
        discard;
    }
}
