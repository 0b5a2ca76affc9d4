// Camera pass of the pcss technique (Fernando 2005): blocker search, penumbra estimate and
// a variable-size PCF over a cube shadow map rendered from the area light's centre.
// Positions are camera-relative (the eye is the origin); depths are linear, in scene units
// along each cube face's axis.
//
// Kernels are Vogel (golden-angle spiral) disks laid in the cube face's plane at the
// receiver's depth; every sample point is then moved, along its ray from the light, onto
// the receiver's tangent plane, so a planar receiver compares against its own depth at
// every tap (no self-shadowing from a wide kernel on a tilted surface), and a sample that
// leaves its face is looked up in the face it lands on (no seams).
#if defined VERTEX_SHADER
#include "lib/camera_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "lib/light_space.glsl"
// The golden angle, radians: consecutive Vogel-disk samples turn by it.
const float GOLDEN_ANGLE = 2.39996323;

in vec3 v_position;
in vec3 v_normal;

uniform vec3 light_centre;      // camera-relative
uniform vec4 emitter_plane;     // one-sided emitters: receivers need dot(xyz, p) + w > 0
uniform float light_radius;     // scene units: the emitter's equivalent disk radius
uniform mat4 light_view[6];
uniform mat4 light_proj;
uniform ivec2 tile_origin[6];
uniform int resolution;
uniform float light_near;
uniform float light_far;
uniform float texel_world;      // a texel's size at unit depth
uniform float depth_bias;
uniform float slope_bias;
uniform int blocker_samples;
uniform int filter_samples;
uniform float max_search_texels;
uniform float min_filter_texels;
uniform float max_filter_texels;
uniform bool rotate_kernel;
uniform sampler2D shadow_map;

layout(location = 0) out uint out_primitive;
layout(location = 1) out float out_visibility;
layout(location = 2) out float out_footprint;

// Depth of the nearest caster towards point q (x), and q's own depth (y), along q's face axis.
vec2 depths_at(vec3 q) {
    int face = cube_face(q - light_centre);
    vec4 lv = light_view[face] * vec4(q, 1.0);
    vec4 clip = light_proj * lv;
    vec2 tc = ((clip.xy / clip.w) * 0.5 + 0.5) * float(resolution);
    ivec2 t = clamp(ivec2(floor(tc)), ivec2(0), ivec2(resolution - 1));
    float d = texelFetch(shadow_map, t + tile_origin[face], 0).r;
    return vec2(d >= 1.0 ? 1e30 : linear_depth(d, true, light_near, light_far), -lv.z);
}

// Point i of an n-point Vogel disk of the given radius (scene units) around p, in the
// face plane spanned by right/up, moved along its light ray onto the receiver's plane.
vec3 kernel_point(vec3 p, vec3 n, vec3 right, vec3 up, int i, int count, float radius,
                  float spin) {
    float r = radius * sqrt((float(i) + 0.5) / float(count));
    float a = float(i) * GOLDEN_ANGLE + spin;
    vec3 q = p + r * (cos(a) * right + sin(a) * up);
    vec3 ray = q - light_centre;
    float denom = dot(n, ray);
    float t = dot(n, p - light_centre) / denom;
    // Grazing or turned away: keep the point in the face plane.
    return (denom < 0.0 && t > 0.0 && t < 4.0) ? light_centre + t * ray : q;
}

void main() {
    vec3 n = normalize(v_normal);
    if (dot(n, -v_position) < 0.0) n = -n;
    vec3 to_light = normalize(light_centre - v_position);
    float n_dot_l = dot(n, to_light);
    int face = cube_face(v_position - light_centre);
    mat4 view = light_view[face];
    vec3 right = vec3(view[0][0], view[1][0], view[2][0]);
    vec3 up = vec3(view[0][1], view[1][1], view[2][1]);
    float z_r = -(view * vec4(v_position, 1.0)).z;
    float texel = texel_world * z_r;              // a texel's size at the receiver, scene units

    vec4 clip = light_proj * (view * vec4(v_position, 1.0));
    vec2 tc = ((clip.xy / clip.w) * 0.5 + 0.5) * float(resolution);
    float footprint = texel_footprint_px(tc);
    float bias = depth_bias + slope_bias * receiver_slope(n_dot_l) * texel;
    // Interleaved gradient noise (Jimenez 2014): a per-pixel kernel rotation.
    float spin = rotate_kernel
        ? 6.28318531 * fract(52.9829189 * fract(dot(gl_FragCoord.xy, vec2(0.06711056, 0.00583715))))
        : 0.0;

    // 1. Blocker search: blockers between the light's near plane and the receiver can
    //    cover the light; their region in the receiver's face plane has this radius.
    float search = min(light_radius * (z_r / light_near - 1.0), max_search_texels * texel);
    float blocker_ratio = 0.0;   // sum of blocker depth / receiver depth
    int blockers = 0;
    for (int i = 0; i < blocker_samples; ++i) {
        vec2 d = depths_at(kernel_point(v_position, n, right, up, i, blocker_samples, search, spin));
        if (d.x < d.y - bias) {
            blocker_ratio += d.x / d.y;
            blockers += 1;
        }
    }
    float visibility = 1.0;
    if (blockers > 0) {
        // 2. Penumbra estimate (similar triangles): w = light size (z_r - z_b) / z_b.
        float rho = blocker_ratio / float(blockers);
        float width = light_radius * (1.0 / max(rho, 1e-4) - 1.0);
        float radius = clamp(width, min_filter_texels * texel, max_filter_texels * texel);
        // 3. Variable-size PCF over that radius.
        float lit = 0.0;
        for (int i = 0; i < filter_samples; ++i) {
            vec2 d = depths_at(kernel_point(v_position, n, right, up, i, filter_samples, radius, spin));
            lit += d.x >= d.y - bias ? 1.0 : 0.0;
        }
        visibility = lit / float(filter_samples);
    }

    bool receives = n_dot_l > 0.0;
    if (emitter_plane.xyz != vec3(0.0))
        receives = receives && dot(emitter_plane.xyz, v_position) + emitter_plane.w > 0.0;
    out_primitive = uint(gl_PrimitiveID) + 1u;
    out_visibility = receives ? visibility : 0.0;
    out_footprint = footprint;
}
#endif
