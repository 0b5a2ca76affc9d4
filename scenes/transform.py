"""Whole-scene similarity transforms: move or uniformly scale everything, camera included.

A correct renderer's picture does not change under either, so they are the stability
tests of the hard-case suite (``shadowproof run --translate X,Y,Z --scale S``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .model import Scene


def transformed(scene: Scene, offset=(0.0, 0.0, 0.0), scale: float = 1.0) -> Scene:
    """``scene`` with every point mapped by ``p -> scale * p + offset`` (float64).

    Directions, angles and the field of view are unchanged; lengths (near, far, light
    radii and edges, the contact distance) scale with ``scale``.
    """
    offset = np.asarray(offset, np.float64)
    if scale <= 0 or not np.isfinite(scale) or not np.all(np.isfinite(offset)):
        raise ValueError(f"a similarity transform needs a finite positive scale and a finite "
                         f"offset, not scale={scale!r}, offset={offset.tolist()!r}")

    def point(p):
        return None if p is None else scale * np.asarray(p, np.float64) + offset

    def length(x):
        return None if x is None else x * scale

    cam = scene.camera
    camera = dataclasses.replace(cam, position=point(cam.position), target=point(cam.target),
                                 near=cam.near * scale, far=cam.far * scale)
    lights = tuple(dataclasses.replace(
        light, position=point(light.position),
        u=None if light.u is None else light.u * scale,
        v=None if light.v is None else light.v * scale,
        radius=length(light.radius)) for light in scene.lights)
    objects = tuple(dataclasses.replace(o, vertices=scale * o.vertices + offset)
                    for o in scene.objects)
    scoring = dataclasses.replace(scene.scoring,
                                  contact_distance=length(scene.scoring.contact_distance))
    return dataclasses.replace(scene, camera=camera, lights=lights, objects=objects,
                               scoring=scoring)
