// Shared by the camera passes of the shadow-map family (shadow_map.glsl, pcss.glsl):
// cube faces, light depths, texel footprints and receiver slopes. Depths are linear, in
// scene units along the light's view axis.

// Steepest receiver slope the slope-scaled bias follows (tan 84.3 deg); beyond it the
// bias would grow without bound at grazing light.
const float MAX_SLOPE = 10.0;
// Largest texel footprint reported, in pixels: texels seen edge-on are unbounded.
const float MAX_FOOTPRINT_PX = 64.0;

// The cube face whose axis is d's major axis, in the order +X, -X, +Y, -Y, +Z, -Z.
int cube_face(vec3 d) {
    vec3 a = abs(d);
    if (a.x >= a.y && a.x >= a.z) return d.x >= 0.0 ? 0 : 1;
    if (a.y >= a.z) return d.y >= 0.0 ? 2 : 3;
    return d.z >= 0.0 ? 4 : 5;
}

// A stored window-space depth in [0, 1] as a linear depth between near and far.
float linear_depth(float window_depth, bool perspective, float near, float far) {
    if (!perspective) return near + window_depth * (far - near);
    float ndc = 2.0 * window_depth - 1.0;
    return 2.0 * near * far / (far + near - ndc * (far - near));
}

// Projected size of one texel in screen pixels: 1 / sigma_min of the screen-space
// Jacobian of the texel coordinates tc. Call it in uniform control flow (derivatives).
float texel_footprint_px(vec2 tc) {
    vec2 jx = dFdx(tc), jy = dFdy(tc);
    float a = dot(jx, jx), b = dot(jx, jy), c = dot(jy, jy);
    float sigma_min_sq = 0.5 * (a + c - sqrt(max((a - c) * (a - c) + 4.0 * b * b, 0.0)));
    return min(inversesqrt(max(sigma_min_sq, 1e-12)), MAX_FOOTPRINT_PX);
}

// tan(theta) of the receiver, theta between its normal and the light, capped at MAX_SLOPE.
float receiver_slope(float n_dot_l) {
    float cos_t = clamp(n_dot_l, 1e-4, 1.0);
    return min(sqrt(1.0 - cos_t * cos_t) / cos_t, MAX_SLOPE);
}
