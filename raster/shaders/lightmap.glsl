// Camera pass of the lightmap technique: primitive ID, the baked visibility sampled from
// the atlas through each vertex's light-map UV (the sampler's filter is the technique's
// `filter`: nearest or bilinear), and the projected size of one atlas texel, per pixel.
#if defined VERTEX_SHADER
in vec3 in_position;
in vec2 in_uv;                  // atlas coordinates in [0, 1], a second vertex buffer
uniform mat4 view_proj;
out vec2 v_uv;
void main() {
    v_uv = in_uv;
    gl_Position = view_proj * vec4(in_position, 1.0);
}
#elif defined FRAGMENT_SHADER
#include "lib/light_space.glsl"

in vec2 v_uv;
uniform sampler2D light_map;    // baked visibility of one light per texel, in [0, 1]
uniform vec2 atlas_size;        // texels

layout(location = 0) out uint out_primitive;
layout(location = 1) out float out_visibility;
layout(location = 2) out float out_footprint;

void main() {
    out_footprint = texel_footprint_px(v_uv * atlas_size);
    out_primitive = uint(gl_PrimitiveID) + 1u;
    out_visibility = clamp(texture(light_map, v_uv).r, 0.0, 1.0);
}
#endif
