// Stencil pass of the shadow_volume technique: the volume polygons (side quads and caps),
// already extruded on the CPU. Homogeneous camera-relative positions: w = 1 for points on
// casters and finite extrusions, w = 0 for points at infinity. No colour is written.
// planar_reflection clips the mirrored volumes at the mirror's plane like the surfaces
// (clip_plane with GL_CLIP_DISTANCE0 on), so light caps are clipped exactly as the surfaces
// they lie on; zero, hence inert, for the shadow_volume technique.
#if defined VERTEX_SHADER
in vec4 in_position;
uniform mat4 view_proj;
uniform vec4 clip_plane;        // points with dot(clip_plane, p) < 0 are clipped (if enabled)
invariant gl_Position;
void main() {
    gl_ClipDistance[0] = dot(clip_plane, in_position);
    gl_Position = view_proj * in_position;
}
#elif defined FRAGMENT_SHADER
void main() {}
#endif
