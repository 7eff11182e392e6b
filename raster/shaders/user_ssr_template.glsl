#version 430
// ssrtruth's interface for your own SSR fragment shader: `ssrtruth raster --shader FILE.glsl`.
//
// Copy this file and replace the body of main() with your march. It compiles as it is
// (every reflective pixel then reports "no hit"). Declare only what you use: the
// pipeline sets every uniform below that your shader declares, under these names and
// types; any other uniform, or an output not listed here, is refused with one line.
//
// How it runs: one full-screen triangle, one fragment per pixel, no vertex inputs.
// Everything is float32, OpenGL conventions throughout:
//   * View space is OpenGL's: right-handed, camera at the origin looking down -Z,
//     +X right, +Y up; scene units (metres for the bundled scenes).
//   * Textures are W x H, nearest filtering, clamped at the edges, GL row order:
//     texel (0, 0) is the BOTTOM-left pixel. This fragment's own texel is
//     ivec2(gl_FragCoord.xy); its pixel centre has UV gl_FragCoord.xy / resolution.
//   * UV: (0, 0) is the bottom-left CORNER of the image, (1, 1) the top-right one;
//     texel (i, j) covers [i, i + 1] / W x [j, j + 1] / H, its centre at
//     ((i + 0.5) / W, (j + 0.5) / H). `projection` maps a view-space point to clip
//     space, and uv = clip.xy / clip.w * 0.5 + 0.5.
//   * Window depth is OpenGL's: z_ndc * 0.5 + 0.5 in [0, 1] (1: far plane / background).

// ---------------------------------------------------------------- G-buffer
uniform sampler2D gbuffer_position;      // xyz: view-space position; w: 1 = geometry, 0 = background
uniform sampler2D gbuffer_normal;        // xyz: view-space unit shading normal (towards the camera);
                                         // w: 1 = reflective (trace this pixel), 0 = not traced
uniform sampler2D gbuffer_color;         // rgb: linear radiance of the surface: what a reflection fetches
uniform sampler2D gbuffer_material;      // rgb: Fresnel R0; a: roughness (0 for mirrors)
uniform sampler2D gbuffer_depth;         // r: window depth in [0, 1] (the depth buffer itself)
uniform sampler2D gbuffer_linear_depth;  // r: -z_view, scene units (background: the far plane)

// ------------------------------------------------------------------ camera
uniform vec2 resolution;                 // (W, H) in pixels
uniform mat4 projection;                 // view -> clip, OpenGL perspective (GLSL column-major)
uniform mat4 inverse_projection;         // clip -> view
uniform mat4 view_to_world;              // camera-to-world (the eye at view_to_world[3].xyz)
uniform mat4 world_to_view;              // its inverse (the view matrix)
uniform float near;                      // near plane distance, scene units (> 0)
uniform float far;                       // far plane distance, scene units

// -------------------------------------------------------------- parameters
// The SSR parameters (ssrtruth.ssr_params.SSRParams, resolved for the image size),
// so that one set of numbers drives your march and the built-in ones.
uniform int max_steps;                   // step budget (default max(W, H))
uniform int binary_steps;                // refinement steps after a crossing (default 8)
uniform float thickness;                 // accepted depth behind a surface: scene units of linear depth
                                         // (default 0.2); window-depth units with --depth ndc
uniform float max_distance;              // longest ray, scene units (default: far)
uniform int thickness_mode;              // 0: constant `thickness`; 1: "backface" (--thickness-mode backface):
                                         // the object's own back face bounds it (gbuffer_back_depth)
uniform int layers;                      // 1, or 2 (--layers 2): a hit may also land on the second layer

// ------------------------------------------------------------ depth layers
// Rendered only where the options above read them; a shader that declares one the run lacks is refused
// (one line naming the option that renders it). Linear depth (-z_view, scene units), +inf where there is none.
// uniform sampler2D gbuffer_back_depth;     // r: the nearest back face behind the visible surface
//                                           // (--thickness-mode backface or --layers 2)
// uniform sampler2D gbuffer_second_depth;   // r: the second layer: the nearest front face behind that
//                                           // back face (--layers 2; the depth peel)
// uniform sampler2D gbuffer_second_color;   // rgb: its colour (shaded as gbuffer_color) (--layers 2)
// uniform sampler2D gbuffer_second_normal;  // xyz: its view-space normal (--layers 2)

// ----------------------------------------------------------------- outputs
// ssr_hit is required; the others are optional (uncomment them, at these locations, to write them):
layout(location = 0) out vec4 ssr_hit;           // xy: the hit's UV (above); z: 1 hit, 0 no hit;
                                                 // w: your confidence in [0, 1] (the composite's blend)
layout(location = 2) out ivec4 ssr_steps;        // x: march steps, y: refinement steps, z: why the march
                                                 // ended (codes below). Without it: 0, 0, reason unknown
// layout(location = 1) out vec4 ssr_hit_position;  // xyz: view-space point of the hit. Without it: the
//                                                  // G-buffer position at the hit's pixel
// layout(location = 3) out vec4 ssr_color;         // rgb: the reflection colour you fetched. Without it:
//                                                  // gbuffer_color at the hit's pixel
// The hit's pixel is the texel containing its UV. Only reflective pixels are read back;
// a hit claimed at a UV that is not finite or outside [0, 1] is refused (one line).

// Why the march ended (ssr_steps.z), as ssrtruth's report splits "no hit":
const int END_HIT = 1;        // found a hit
const int END_BUDGET = 2;     // max_steps taken, still on screen
const int END_OFFSCREEN = 3;  // left the screen
const int END_END = 4;        // reached max_distance (or the near plane)
const int END_THICKNESS = 5;  // ended behind a surface thicker than `thickness`

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    ssr_hit = vec4(0.0);
    vec4 normal = texelFetch(gbuffer_normal, texel, 0);
    if (normal.w == 0.0) {
        ssr_steps = ivec4(0);
        return;  // not reflective: not traced
    }
    // Your march goes here: from texelFetch(gbuffer_position, texel, 0).xyz along
    // reflect(normalize(position), normal.xyz), writing the outputs above.
    ssr_steps = ivec4(0, 0, END_END, 0);
}
