#version 430
// Pixels whose primary ray escapes: the environment along the pixel ray, and
// the G-buffer's background values (normal 0, not valid, shape -1).
uniform vec2 size;               // width, height in pixels
uniform float tan_half_fov_y;
uniform float aspect;
uniform mat3 view_to_world;
uniform samplerCube environment;

layout(location = 0) out vec4 out_color;
layout(location = 1) out vec4 out_normal;
layout(location = 2) out vec4 out_material;
layout(location = 3) out vec4 out_albedo;
layout(location = 4) out int out_shape;

void main() {
    vec2 ndc = gl_FragCoord.xy / size * 2.0 - 1.0;
    vec3 direction = normalize(vec3(ndc.x * tan_half_fov_y * aspect, ndc.y * tan_half_fov_y, -1.0));
    out_color = vec4(texture(environment, view_to_world * direction).rgb, 1.0);
    out_normal = vec4(0.0);
    out_material = vec4(0.0);
    out_albedo = vec4(0.0);
    out_shape = -1;
}
