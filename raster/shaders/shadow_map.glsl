// Camera pass of the shadow_map technique: primitive ID, visibility of one light, and the
// projected size of a shadow-map texel, per pixel. Positions are camera-relative (the eye
// is the origin). Depths are compared linearly, in scene units along the light's axis.
// planar_reflection draws the mirrored view with this program too: it sets eye (the
// mirrored eye), clip_plane (with GL_CLIP_DISTANCE0 on) and primitive_base (first triangle
// of a partial draw); all are zero, hence inert, for the plain shadow_map technique.
#if defined VERTEX_SHADER
in vec3 in_position;
in vec3 in_normal;
uniform mat4 view_proj;
uniform vec4 clip_plane;        // points with dot(clip_plane, p) < 0 are clipped (if enabled)
out vec3 v_position;
out vec3 v_normal;
void main() {
    v_position = in_position;
    v_normal = in_normal;
    gl_ClipDistance[0] = dot(clip_plane, vec4(in_position, 1.0));
    gl_Position = view_proj * vec4(in_position, 1.0);
}
#elif defined FRAGMENT_SHADER
const int DIRECTIONAL = 0;
const int POINT = 1;
const int SPOT = 2;
#include "lib/light_space.glsl"

in vec3 v_position;
in vec3 v_normal;

uniform vec3 eye;               // camera-relative eye that sees the surface (the origin)
uniform int primitive_base;     // soup index of the draw call's first triangle
uniform int light_type;
uniform vec3 light_vector;      // directional: unit direction towards the light; else position
uniform vec3 spot_axis;         // unit direction the spot light shines in
uniform float spot_cos;         // cosine of the cone half angle
uniform vec4 emitter_plane;     // one-sided area light: receivers need dot(xyz, p) + w > 0
uniform mat4 light_view[6];     // one per face (6 for a point light's cube)
uniform mat4 light_proj;
uniform ivec2 tile_origin[6];   // where each face lies in the shadow-map atlas, texels
uniform int resolution;         // texels per face side
uniform bool perspective;
uniform float light_near;
uniform float light_far;
uniform float texel_world;      // orthographic: texel size; perspective: at unit depth
uniform float depth_bias;       // scene units
uniform float slope_bias;       // multiples of the receiver's depth slope across a texel
uniform float normal_offset;    // texels
uniform int pcf;                // odd kernel width in texels
uniform bool pcf_receiver_plane;  // PCF taps compare at the receiver's plane (Isidoro 2006)
uniform float texel_offset;     // texels added to both lookup coordinates (a deliberate bug)
uniform sampler2D shadow_map;   // window-space depth in [0, 1]; 1 = nothing drawn
#if defined VARIANCE_SHADOW_MAP
uniform sampler2D moments;      // (E[z], E[z^2]) of the occluders' linear depth, filtered
uniform float min_variance;     // variance floor, in squared texels at the receiver
uniform float bleed_reduction;  // light-bleeding reduction threshold in [0, 1)
#elif defined EXPONENTIAL_SHADOW_MAP
uniform sampler2D esm_depths;   // occluders' depth normalised to [0, 1], log-space filtered
uniform float exponent;         // c of exp(c * (d_occluder - d_receiver))

// Exponential shadow map (Annen et al. 2008): the share exp(c * (d - z)) of the filtered
// occluder depth d over the receiver's z, at most 1. The four texels around tc are
// interpolated bilinearly in exp space, in logs relative to the largest weighted term,
// so no exponential overflows.
float esm_visibility(vec2 tc, ivec2 tile, float z) {
    vec2 p = clamp(tc, vec2(0.5), vec2(float(resolution) - 0.5)) - 0.5;
    ivec2 t0 = ivec2(floor(p));
    ivec2 t1 = min(t0 + 1, ivec2(resolution - 1));
    vec2 f = p - vec2(t0);
    float w[4] = float[4]((1.0 - f.x) * (1.0 - f.y), f.x * (1.0 - f.y), (1.0 - f.x) * f.y, f.x * f.y);
    float d[4] = float[4](
        texelFetch(esm_depths, tile + t0, 0).r, texelFetch(esm_depths, tile + ivec2(t1.x, t0.y), 0).r,
        texelFetch(esm_depths, tile + ivec2(t0.x, t1.y), 0).r, texelFetch(esm_depths, tile + t1, 0).r);
    float a[4];
    float top = -3.0e38;
    for (int i = 0; i < 4; ++i) {
        a[i] = w[i] > 0.0 ? log(w[i]) + exponent * (d[i] - z) : -3.0e38;
        top = max(top, a[i]);
    }
    float sum = 0.0;
    for (int i = 0; i < 4; ++i) sum += exp(a[i] - top);
    return exp(min(top + log(sum), 0.0));
}
#endif

layout(location = 0) out uint out_primitive;
layout(location = 1) out float out_visibility;
layout(location = 2) out float out_footprint;

void main() {
    vec3 n = normalize(v_normal);
    if (dot(n, eye - v_position) < 0.0) n = -n;  // the side the camera sees
    vec3 to_light = light_type == DIRECTIONAL ? light_vector : normalize(light_vector - v_position);
    float n_dot_l = dot(n, to_light);
    int face = light_type == POINT ? cube_face(v_position - light_vector) : 0;

    float receiver_depth = -(light_view[face] * vec4(v_position, 1.0)).z;
    float texel = perspective ? texel_world * receiver_depth : texel_world;
    vec3 p = v_position + n * (normal_offset * texel);
    vec4 lv = light_view[face] * vec4(p, 1.0);
    vec4 clip = light_proj * lv;
    vec2 uv = (clip.xy / clip.w) * 0.5 + 0.5;
    vec2 tc = uv * float(resolution);

    float footprint = texel_footprint_px(tc);
    float bias = depth_bias + slope_bias * receiver_slope(n_dot_l) * texel;
    float z_receiver = -lv.z - bias;

    // Receiver-plane depth: the receiver's light depth per texel step, from the screen
    // derivatives of texel coordinates and depth (solve [jx jy]^T g = [dz/dx dz/dy]).
    // A PCF tap dx, dy texels away then compares at z_receiver + g . (dx, dy): a planar
    // receiver is not shadowed by its own depth across a wide kernel.
    vec2 jx = dFdx(tc), jy = dFdy(tc), jz = vec2(dFdx(-lv.z), dFdy(-lv.z));
    float det = jx.x * jy.y - jx.y * jy.x;
    vec2 plane = abs(det) > 1e-12
        ? vec2(jy.y * jz.x - jx.y * jz.y, jx.x * jz.y - jy.x * jz.x) / det : vec2(0.0);
    plane = clamp(plane, vec2(-MAX_SLOPE * texel), vec2(MAX_SLOPE * texel));
    if (!pcf_receiver_plane) plane = vec2(0.0);

#if defined VARIANCE_SHADOW_MAP
    // Variance shadow map (Donnelly and Lauritzen 2006): the filtered moments (E[z], E[z^2])
    // of the occluders' linear depth bound the lit share by Chebyshev's inequality.
    vec2 tile = vec2(tile_origin[face]);
    vec2 texel_uv = clamp(tc, vec2(0.5), vec2(float(resolution) - 0.5)) + tile;
    vec2 m = texture(moments, texel_uv / vec2(textureSize(moments, 0))).rg;
    float visibility = 1.0;
    if (z_receiver > m.x) {
        float variance = max(m.y - m.x * m.x, min_variance * texel * texel);
        float d = z_receiver - m.x;
        float p_max = variance / (variance + d * d);
        // Light-bleeding reduction: shares below the threshold count as shadow.
        visibility = clamp((p_max - bleed_reduction) / (1.0 - bleed_reduction), 0.0, 1.0);
    }
#elif defined EXPONENTIAL_SHADOW_MAP
    float z_unit = (z_receiver - light_near) / (light_far - light_near);
    float visibility = esm_visibility(tc, tile_origin[face], z_unit);
#else
    // texel_offset 0 is the right lookup; 0.5 is the classic half-texel (texel-centre) bug.
    ivec2 centre = ivec2(floor(tc + vec2(texel_offset)));
    int r = pcf / 2;
    float lit = 0.0;
    for (int dy = -r; dy <= r; ++dy) {
        for (int dx = -r; dx <= r; ++dx) {
            ivec2 t = clamp(centre + ivec2(dx, dy), ivec2(0), ivec2(resolution - 1));
            float d = texelFetch(shadow_map, t + tile_origin[face], 0).r;
            float z_tap = z_receiver + dot(plane, vec2(dx, dy));
            lit += (d >= 1.0 || z_tap <= linear_depth(d, perspective, light_near, light_far))
                ? 1.0 : 0.0;
        }
    }
    float visibility = lit / float(pcf * pcf);
#endif

    bool receives = n_dot_l > 0.0;
    if (light_type == SPOT) receives = receives && dot(-to_light, spot_axis) >= spot_cos;
    if (emitter_plane.xyz != vec3(0.0))
        receives = receives && dot(emitter_plane.xyz, v_position) + emitter_plane.w > 0.0;
    out_primitive = uint(gl_PrimitiveID + primitive_base) + 1u;
    out_visibility = receives ? visibility : 0.0;
    out_footprint = footprint;
}
#endif
