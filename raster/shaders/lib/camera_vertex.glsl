// The camera pass's vertex shader of techniques that shade camera-relative positions with
// their geometric normals (pcss, csm): positions pass through to the fragment shader.
in vec3 in_position;
in vec3 in_normal;
uniform mat4 view_proj;
out vec3 v_position;
out vec3 v_normal;
void main() {
    v_position = in_position;
    v_normal = in_normal;
    gl_Position = view_proj * vec4(in_position, 1.0);
}
