#version 430
// Depth-only render of one shadow-atlas tile.
uniform mat4 tile_matrix;  // world -> the tile's clip space
layout(location = 0) in vec3 in_position;
void main() {
    gl_Position = tile_matrix * vec4(in_position, 1.0);
}
