// Depth and lighting passes of the shadow_volume technique: one program for both, so the
// lighting pass reproduces the depth pass's depths bit for bit (its depth test is <=).
// Positions are camera-relative (the eye is the origin); the vertex transform is the same
// expression as shadow_volume.glsl's, declared invariant, so volume faces that lie on a
// surface (light caps, the start of side quads) get exactly that surface's depth.
// planar_reflection draws the mirrored view with this program too: it sets eye (the
// mirrored eye), clip_plane (with GL_CLIP_DISTANCE0 on) and primitive_base (first triangle
// of a partial draw); all are zero, hence inert, for the shadow_volume technique.
#if defined VERTEX_SHADER
in vec4 in_position;            // a 3-component attribute: GL supplies w = 1
in vec3 in_normal;
uniform mat4 view_proj;
uniform vec4 clip_plane;        // points with dot(clip_plane, p) < 0 are clipped (if enabled)
out vec3 v_position;
out vec3 v_normal;
invariant gl_Position;
void main() {
    v_position = in_position.xyz;
    v_normal = in_normal;
    gl_ClipDistance[0] = dot(clip_plane, in_position);
    gl_Position = view_proj * in_position;
}
#elif defined FRAGMENT_SHADER
const int DIRECTIONAL = 0;
const int POINT = 1;
const int SPOT = 2;

in vec3 v_position;
in vec3 v_normal;

uniform vec3 eye;               // camera-relative eye that sees the surface (the origin)
uniform int primitive_base;     // soup index of the draw call's first triangle
uniform bool lighting;          // false: depth pass (ambient, visibility 0); true: lit pass
uniform int light_type;
uniform vec3 light_vector;      // directional: unit direction towards the light; else position
uniform vec3 spot_axis;         // unit direction the spot light shines in
uniform float spot_cos;         // cosine of the cone half angle

layout(location = 0) out uint out_primitive;
layout(location = 1) out float out_visibility;

void main() {
    out_primitive = uint(gl_PrimitiveID + primitive_base) + 1u;
    if (!lighting) {
        out_visibility = 0.0;
        return;
    }
    vec3 n = normalize(v_normal);
    if (dot(n, eye - v_position) < 0.0) n = -n;  // the side the camera sees
    vec3 to_light = light_type == DIRECTIONAL ? light_vector : normalize(light_vector - v_position);
    bool receives = dot(n, to_light) > 0.0;
    if (light_type == SPOT) receives = receives && dot(-to_light, spot_axis) >= spot_cos;
    out_visibility = receives ? 1.0 : 0.0;
}
#endif
