// Depth-only pass: the shadow map as seen from the light (one face of it).
#if defined VERTEX_SHADER
in vec3 in_position;          // camera-relative world position
uniform mat4 light_view_proj;
void main() {
    gl_Position = light_view_proj * vec4(in_position, 1.0);
}
#elif defined FRAGMENT_SHADER
void main() {}
#endif
