// Separable box filter of the esm depth atlas, one direction per pass (one program per
// width, tile size and direction, as vsm_blur.glsl). ESM filters exp(c * d), not d: each
// output is the log-space mean (1 / c) * log(mean(exp(c * d_i))), summed relative to the
// largest tap so that no exponential overflows (the "log-space filtering" of Annen et al.
// 2008). Two passes compose exactly: exp(c * out_x) is the mean along x. Taps are clamped
// to the output texel's own tile, so cube faces never bleed into each other.
#if defined VERTEX_SHADER
in vec2 in_corner;              // a full-screen triangle
void main() {
    gl_Position = vec4(in_corner, 0.0, 1.0);
}
#elif defined FRAGMENT_SHADER
uniform sampler2D source;
uniform float exponent;         // c; 0 leaves the largest tap (visibility is 1 anyway)
const int radius = BLUR_RADIUS;
const int resolution = BLUR_TILE;   // texels per tile side
const int axis = BLUR_AXIS;         // 0: along x, 1: along y
out float out_depth;
void main() {
    ivec2 here = ivec2(gl_FragCoord.xy);
    int low = (here[axis] / resolution) * resolution;
    int high = low + resolution - 1;
    float taps[2 * radius + 1];
    float top = -3.0e38;
    for (int i = -radius; i <= radius; ++i) {
        ivec2 t = here;
        t[axis] = clamp(here[axis] + i, low, high);
        taps[i + radius] = texelFetch(source, t, 0).r;
        top = max(top, taps[i + radius]);
    }
    float sum = 0.0;
    for (int i = 0; i <= 2 * radius; ++i) sum += exp(exponent * (taps[i] - top));
    out_depth = exponent > 0.0 ? top + log(sum / float(2 * radius + 1)) / exponent : top;
}
#endif
