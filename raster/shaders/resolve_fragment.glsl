#version 430
// Engine-style reconstruction from the depth buffer (at its stored precision):
// linear depth, and the view-space position of every pixel centre.
uniform sampler2D depth_buffer;
uniform sampler2D albedo;        // a: valid
uniform vec2 size;
uniform float tan_half_fov_y;
uniform float aspect;
uniform float near;
uniform float far;

layout(location = 0) out vec4 out_position;      // xyz view position; w: valid
layout(location = 1) out float out_linear_depth;

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    bool valid = texelFetch(albedo, texel, 0).a > 0.5;
    float depth = texelFetch(depth_buffer, texel, 0).r;
    // Camera.linear_depth; the background lies on the far plane.
    float linear_depth = valid ? (2.0 * near * far) / ((far + near) - (depth * 2.0 - 1.0) * (far - near)) : far;
    vec2 ndc = gl_FragCoord.xy / size * 2.0 - 1.0;
    out_position = vec4(ndc.x * tan_half_fov_y * aspect * linear_depth, ndc.y * tan_half_fov_y * linear_depth,
                        -linear_depth, valid ? 1.0 : 0.0);
    out_linear_depth = linear_depth;
}
