// Stencil pass of the shadow_volume technique: the volume polygons (side quads and caps),
// already extruded on the CPU. Homogeneous camera-relative positions: w = 1 for points on
// casters and finite extrusions, w = 0 for points at infinity. No colour is written.
#if defined VERTEX_SHADER
in vec4 in_position;
uniform mat4 view_proj;
invariant gl_Position;
void main() {
    gl_Position = view_proj * in_position;
}
#elif defined FRAGMENT_SHADER
void main() {}
#endif
