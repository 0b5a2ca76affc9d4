// Separable box filter of the vsm moments atlas, one direction per pass (one program per
// direction). Taps are clamped to the output texel's own tile, so cube faces never bleed
// into each other.
#if defined VERTEX_SHADER
in vec2 in_corner;              // a full-screen triangle
void main() {
    gl_Position = vec4(in_corner, 0.0, 1.0);
}
#elif defined FRAGMENT_SHADER
uniform sampler2D source;
// Compile-time constants (one program per blur width, tile size and direction), so the
// loop unrolls, the tile is found by a division by a constant and only the filtered axis
// is clamped: llvmpipe ran the uniform-bound loop about 1.5 times slower, and the
// uniform tile size and direction about 1.6 times slower again, with the same taps summed
// in the same order (bit-identical moments).
const int radius = BLUR_RADIUS;
const int resolution = BLUR_TILE;   // texels per tile side
const int axis = BLUR_AXIS;         // 0: along x, 1: along y
out vec2 out_moments;
void main() {
    ivec2 here = ivec2(gl_FragCoord.xy);
    int low = (here[axis] / resolution) * resolution;
    int high = low + resolution - 1;
    vec2 sum = vec2(0.0);
    for (int i = -radius; i <= radius; ++i) {
        ivec2 t = here;
        t[axis] = clamp(here[axis] + i, low, high);
        sum += texelFetch(source, t, 0).rg;
    }
    out_moments = sum / float(2 * radius + 1);
}
#endif
