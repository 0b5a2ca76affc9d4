"""Scoring: a technique's images against the reference frame, per pixel, on the CPU only.

- :mod:`.metrics`: the error classes and the hard-shadow metrics (acne, peter-panning,
  aliasing, light leak, misregistration);
- :mod:`.soft`, :mod:`.reflection`: soft shadows and planar reflections;
- :mod:`.temporal`, :mod:`.cascades`, :mod:`.seams`: flicker and shimmer over a sequence,
  cascade seams, light-map UV seams;
- :mod:`.light_texels`: each pixel's shadow-map texel (misregistration in texels);
- :mod:`.catalogue`: what every metric means, its direction and gate tolerance;
- :mod:`.scorers`: one scorer per effect, the table a run picks them from.

Nothing here imports OpenGL (``lint-imports`` checks it).
"""
