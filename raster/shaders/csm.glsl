// Camera pass of the csm technique (cascaded shadow maps, directional lights): primitive
// ID, visibility and the selected cascade's texel footprint per pixel. Cascade c's depth
// map is tile (c, 0) of the atlas; every cascade is orthographic and compared linearly, in
// scene units along the light's axis. Positions are camera-relative (the eye is the
// origin). With CASCADE_INDEX defined, out_visibility carries the selected cascade's index
// instead (the cascade-index image).
#if defined VERTEX_SHADER
#include "lib/camera_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "lib/light_space.glsl"
const int MAX_CASCADES = 8;

in vec3 v_position;
in vec3 v_normal;

uniform vec3 light_vector;                 // unit direction towards the light
uniform vec3 camera_forward;               // unit view axis of the camera
uniform int cascade_count;
uniform mat4 light_view[MAX_CASCADES];
uniform mat4 light_proj[MAX_CASCADES];
uniform float light_near[MAX_CASCADES];
uniform float light_far[MAX_CASCADES];
uniform float texel_world[MAX_CASCADES];   // texel size of each cascade, scene units
uniform float split_near[MAX_CASCADES];    // view depth where each cascade's interval starts
uniform float split_far[MAX_CASCADES];     // ... and ends
uniform int resolution;                    // texels per cascade side
uniform bool select_by_map;                // map: first cascade whose map holds the point
uniform float blend;                       // blend band, share of a cascade's interval
uniform float depth_bias;
uniform float slope_bias;
uniform float normal_offset;
uniform int pcf;
uniform bool pcf_receiver_plane;
uniform sampler2D shadow_map;

layout(location = 0) out uint out_primitive;
layout(location = 1) out float out_visibility;
layout(location = 2) out float out_footprint;

vec3 matrix_row(mat4 m, int i) { return vec3(m[0][i], m[1][i], m[2][i]); }

// Texel coordinates of the (normal-offset) point in cascade c.
vec2 cascade_tc(int c, vec3 p) {
    vec4 clip = light_proj[c] * (light_view[c] * vec4(p, 1.0));
    return (clip.xy * 0.5 + 0.5) * float(resolution);
}

// PCF lit share of cascade c. dpdx, dpdy: screen derivatives of the position, taken in
// uniform control flow by the caller.
float cascade_visibility(int c, vec3 n, float n_dot_l, vec3 dpdx, vec3 dpdy) {
    float texel = texel_world[c];
    vec3 p = v_position + n * (normal_offset * texel);
    vec4 lv = light_view[c] * vec4(p, 1.0);
    vec2 tc = cascade_tc(c, p);
    float z_receiver = -lv.z - (depth_bias + slope_bias * receiver_slope(n_dot_l) * texel);
    vec3 rx = matrix_row(light_view[c], 0), ry = matrix_row(light_view[c], 1);
    vec3 rz = matrix_row(light_view[c], 2);
    vec2 jx = vec2(dot(rx, dpdx), dot(ry, dpdx)) / texel;
    vec2 jy = vec2(dot(rx, dpdy), dot(ry, dpdy)) / texel;
    vec2 jz = vec2(-dot(rz, dpdx), -dot(rz, dpdy));
    float det = jx.x * jy.y - jx.y * jy.x;
    vec2 plane = abs(det) > 1e-12
        ? vec2(jy.y * jz.x - jx.y * jz.y, jx.x * jz.y - jy.x * jz.x) / det : vec2(0.0);
    plane = clamp(plane, vec2(-MAX_SLOPE * texel), vec2(MAX_SLOPE * texel));
    if (!pcf_receiver_plane) plane = vec2(0.0);
    ivec2 centre = ivec2(floor(tc));
    int r = pcf / 2;
    float lit = 0.0;
    for (int dy = -r; dy <= r; ++dy) {
        for (int dx = -r; dx <= r; ++dx) {
            ivec2 t = clamp(centre + ivec2(dx, dy), ivec2(0), ivec2(resolution - 1));
            float d = texelFetch(shadow_map, t + ivec2(c * resolution, 0), 0).r;
            float z_tap = z_receiver + dot(plane, vec2(dx, dy));
            lit += (d >= 1.0 || z_tap <= linear_depth(d, false, light_near[c], light_far[c]))
                ? 1.0 : 0.0;
        }
    }
    return lit / float(pcf * pcf);
}

// Whether cascade c's map holds the point with the PCF kernel inside it.
bool inside_map(int c) {
    vec2 tc = cascade_tc(c, v_position);
    float margin = float(pcf / 2) + 1.0;
    return all(greaterThanEqual(tc, vec2(margin)))
        && all(lessThanEqual(tc, vec2(float(resolution) - margin)));
}

void main() {
    vec3 n = normalize(v_normal);
    if (dot(n, -v_position) < 0.0) n = -n;  // the side the camera sees
    float n_dot_l = dot(n, light_vector);
    vec3 dpdx = dFdx(v_position), dpdy = dFdy(v_position);
    float view_depth = dot(v_position, camera_forward);

    int c = cascade_count - 1;
    for (int i = cascade_count - 1; i >= 0; --i) {
        bool holds = select_by_map ? inside_map(i) : view_depth <= split_far[i];
        if (holds) c = i;
    }
    float visibility = cascade_visibility(c, n, n_dot_l, dpdx, dpdy);
    // Blend band: over the last `blend` share of cascade c's interval, fade into c + 1.
    float band = blend * (split_far[c] - split_near[c]);
    if (c + 1 < cascade_count && band > 0.0 && view_depth > split_far[c] - band) {
        float s = clamp((view_depth - (split_far[c] - band)) / band, 0.0, 1.0);
        visibility = mix(visibility, cascade_visibility(c + 1, n, n_dot_l, dpdx, dpdy), s);
    }

    // Projected texel footprint of cascade c, from the position's screen derivatives.
    vec3 rx = matrix_row(light_view[c], 0), ry = matrix_row(light_view[c], 1);
    vec2 jx = vec2(dot(rx, dpdx), dot(ry, dpdx)) / texel_world[c];
    vec2 jy = vec2(dot(rx, dpdy), dot(ry, dpdy)) / texel_world[c];
    float a = dot(jx, jx), b = dot(jx, jy), cc = dot(jy, jy);
    float sigma_min_sq = 0.5 * (a + cc - sqrt(max((a - cc) * (a - cc) + 4.0 * b * b, 0.0)));
    float footprint = min(inversesqrt(max(sigma_min_sq, 1e-12)), MAX_FOOTPRINT_PX);

    out_primitive = uint(gl_PrimitiveID) + 1u;
#if defined CASCADE_INDEX
    out_visibility = float(c);
#else
    out_visibility = n_dot_l > 0.0 ? visibility : 0.0;
#endif
    out_footprint = footprint;
}
#endif
