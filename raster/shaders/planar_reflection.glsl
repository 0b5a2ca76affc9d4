// Projection pass of planar_reflection's method=texture: the mirror's triangles look up the
// reflection texture (the scene rendered from the mirrored camera) at their projective
// texture coordinates and write what it shows there: the reflected triangle, its visibility
// and texel footprint. Only the mirror's visible pixels are written: a fragment whose pixel
// the camera pass gave to another triangle is discarded (that surface hides the mirror).
#if defined VERTEX_SHADER
in vec3 in_position;            // camera-relative
uniform mat4 view_proj;         // the camera's
uniform mat4 texture_view_proj; // the mirrored camera's: the reflection texture's projection
out vec4 v_texture_clip;
void main() {
    v_texture_clip = texture_view_proj * vec4(in_position, 1.0);
    gl_Position = view_proj * vec4(in_position, 1.0);
}
#elif defined FRAGMENT_SHADER
in vec4 v_texture_clip;

uniform int primitive_base;              // soup index of this draw's first triangle
uniform usampler2D visible_primitive;    // the camera pass's primitive ID + 1
uniform usampler2D reflected_primitive;  // the reflection texture: primitive ID + 1
uniform sampler2D reflected_visibility;
uniform sampler2D reflected_footprint;

layout(location = 0) out uint out_primitive;
layout(location = 1) out float out_visibility;
layout(location = 2) out float out_footprint;

void main() {
    uint self = uint(gl_PrimitiveID + primitive_base) + 1u;
    if (texelFetch(visible_primitive, ivec2(gl_FragCoord.xy), 0).r != self) discard;
    ivec2 size = textureSize(reflected_primitive, 0);
    vec2 uv = (v_texture_clip.xy / v_texture_clip.w) * 0.5 + 0.5;
    ivec2 texel = clamp(ivec2(floor(uv * vec2(size))), ivec2(0), size - 1);
    out_primitive = texelFetch(reflected_primitive, texel, 0).r;
    out_visibility = texelFetch(reflected_visibility, texel, 0).r;
    out_footprint = texelFetch(reflected_footprint, texel, 0).r;
}
#endif
