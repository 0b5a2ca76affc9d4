// Moments pass of the vsm technique: the occluders' linear depth along the light's axis
// (scene units) and its square, into one face's tile of an RG32F atlas.
#if defined VERTEX_SHADER
in vec3 in_position;            // camera-relative world position
uniform mat4 light_view;
uniform mat4 light_proj;
out float v_depth;
void main() {
    vec4 lv = light_view * vec4(in_position, 1.0);
    v_depth = -lv.z;
    gl_Position = light_proj * lv;
}
#elif defined FRAGMENT_SHADER
in float v_depth;
out vec2 out_moments;
void main() {
    out_moments = vec2(v_depth, v_depth * v_depth);
}
#endif
