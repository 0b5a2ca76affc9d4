// Texel surface points of the lightmap technique: the scene drawn in its atlas's UV space
// (one fragment per texel sample), writing the camera-relative surface point, the
// triangle's geometric normal and its soup index. Charts do not overlap (xatlas packs
// them apart), so no depth test is needed; winding in UV space is either way (no culling).
#if defined VERTEX_SHADER
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;                  // atlas coordinates in [0, 1]
out vec3 v_position;
out vec3 v_normal;
void main() {
    v_position = in_position;
    v_normal = in_normal;
    gl_Position = vec4(in_uv * 2.0 - 1.0, 0.0, 1.0);
}
#elif defined FRAGMENT_SHADER
in vec3 v_position;
in vec3 v_normal;
layout(location = 0) out vec4 out_position;   // xyz: camera-relative point; w: 1 = covered
layout(location = 1) out vec4 out_normal;     // xyz: unit geometric normal (winding order)
layout(location = 2) out uint out_primitive;  // soup triangle + 1 (0: no triangle here)
void main() {
    out_position = vec4(v_position, 1.0);
    out_normal = vec4(normalize(v_normal), 0.0);
    out_primitive = uint(gl_PrimitiveID) + 1u;
}
#endif
