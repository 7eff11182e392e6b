#version 430
// World-space triangle corners -> clip space; view-space position and normal for shading.
uniform mat4 view_matrix;        // world -> view (Camera.view_matrix)
uniform mat4 projection_matrix;  // view -> clip (Camera.projection_matrix)

layout(location = 0) in vec3 in_position;
layout(location = 1) in vec3 in_normal;
layout(location = 2) in vec2 in_uv;

out vec3 view_position;
out vec3 view_normal;
out vec2 uv;
out vec3 world_position;

void main() {
    vec4 p = view_matrix * vec4(in_position, 1.0);
    view_position = p.xyz;
    view_normal = mat3(view_matrix) * in_normal;  // a rotation: normals need no inverse transpose
    uv = in_uv;
    world_position = in_position;
    gl_Position = projection_matrix * p;
}
