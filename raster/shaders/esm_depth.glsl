// Depth pass of the esm technique: the occluders' linear depth along the light's axis,
// normalised to [0, 1] between the map's near and far planes, into one face's tile of an
// R32F atlas. The exponential is applied only when the map is filtered and read (in log
// space), so no stored value overflows whatever the exponent.
#if defined VERTEX_SHADER
in vec3 in_position;            // camera-relative world position
uniform mat4 light_view;
uniform mat4 light_proj;
uniform float light_near;
uniform float light_far;
out float v_depth;
void main() {
    vec4 lv = light_view * vec4(in_position, 1.0);
    v_depth = (-lv.z - light_near) / (light_far - light_near);
    gl_Position = light_proj * lv;
}
#elif defined FRAGMENT_SHADER
in float v_depth;
out float out_depth;
void main() {
    out_depth = v_depth;
}
#endif
