// Separable box filter of the vsm moments atlas, one direction per pass. Taps are clamped
// to the output texel's own tile, so cube faces never bleed into each other.
#if defined VERTEX_SHADER
in vec2 in_corner;              // a full-screen triangle
void main() {
    gl_Position = vec4(in_corner, 0.0, 1.0);
}
#elif defined FRAGMENT_SHADER
uniform sampler2D source;
uniform ivec2 step_dir;         // (1, 0) or (0, 1)
// Taps on each side: a compile-time constant (one program per blur width), so the loop
// unrolls; llvmpipe ran the uniform-bound loop about 1.5 times slower, with the same sums
// in the same order (bit-identical moments).
const int radius = BLUR_RADIUS;
uniform int resolution;         // texels per tile side
out vec2 out_moments;
void main() {
    ivec2 here = ivec2(gl_FragCoord.xy);
    ivec2 tile = (here / resolution) * resolution;
    vec2 sum = vec2(0.0);
    for (int i = -radius; i <= radius; ++i) {
        ivec2 t = clamp(here + i * step_dir, tile, tile + ivec2(resolution - 1));
        sum += texelFetch(source, t, 0).rg;
    }
    out_moments = sum / float(2 * radius + 1);
}
#endif
