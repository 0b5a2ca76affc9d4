"""Whole-scene similarity transforms: move or uniformly scale everything, camera included.

A correct renderer's picture does not change under either, so they are the stability
tests of the hard-case suite (``shadowproof run --translate X,Y,Z --scale S``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import limits
from .errors import SceneError
from .model import Scene


def transformed(scene: Scene, offset=(0.0, 0.0, 0.0), scale: float = 1.0) -> Scene:
    """``scene`` with every point mapped by ``p -> scale * p + offset`` (float64).

    Directions, angles and the field of view are unchanged; lengths (near, far, light
    radii and edges, the contact distance) scale with ``scale``.

    Raises
    ------
    SceneError
        The moved scene breaks a bound of :mod:`~shadowproof.scenes.limits` (a coordinate
        beyond MAX_COORDINATE, a length below MIN_LENGTH, an object lost in float32): the
        message names the scene file, the key and ``--translate`` / ``--scale``.
    """
    offset = np.asarray(offset, np.float64)
    if scale <= 0 or not np.isfinite(scale) or not np.all(np.isfinite(offset)):
        raise ValueError(
            f"a similarity transform needs a finite positive scale and a finite "
            f"offset, not scale={scale!r}, offset={offset.tolist()!r}"
        )

    def point(p):
        return None if p is None else scale * np.asarray(p, np.float64) + offset

    def length(x):
        return None if x is None else x * scale

    # Overflow becomes inf here and is refused with its key by _check_moved.
    with np.errstate(over="ignore", invalid="ignore"):
        cam = scene.camera
        camera = dataclasses.replace(
            cam,
            position=point(cam.position),
            target=point(cam.target),
            near=cam.near * scale,
            far=cam.far * scale,
        )
        lights = tuple(
            dataclasses.replace(
                light,
                position=point(light.position),
                u=None if light.u is None else light.u * scale,
                v=None if light.v is None else light.v * scale,
                radius=length(light.radius),
            )
            for light in scene.lights
        )
        objects = tuple(
            dataclasses.replace(o, vertices=scale * o.vertices + offset) for o in scene.objects
        )
        scoring = dataclasses.replace(
            scene.scoring, contact_distance=length(scene.scoring.contact_distance)
        )
    moved = dataclasses.replace(
        scene, camera=camera, lights=lights, objects=objects, scoring=scoring
    )
    _check_moved(moved, scene, offset, scale)
    return moved


def _check_moved(moved: Scene, original: Scene, offset: np.ndarray, scale: float) -> None:
    """Refuse a moved scene that float32 geometry could not hold (see :mod:`.limits`)."""
    how = f"with --translate {','.join(f'{x:g}' for x in offset)} and --scale {scale:g}"

    def fail(key, message):
        raise SceneError(original.source_path or original.name, key, f"{how}, {message}")

    cam = moved.camera
    points = {"camera.position": cam.position, "camera.target": cam.target}
    points.update(
        {
            f"lights[{k}].position": light.position
            for k, light in enumerate(moved.lights)
            if light.position is not None
        }
    )
    for key, p in points.items():
        if not np.all(np.abs(p) <= limits.MAX_COORDINATE):
            fail(
                key,
                f"becomes {p.tolist()}; every coordinate must be within "
                f"[-{limits.MAX_COORDINATE:g}, {limits.MAX_COORDINATE:g}]",
            )
    lengths = {
        "camera.near": cam.near,
        "camera.far": cam.far,
        "camera.target": limits.robust_norm(cam.target - cam.position),
    }
    if moved.scoring.contact_distance is not None:
        lengths["scoring.contact_distance"] = moved.scoring.contact_distance
    for k, light in enumerate(moved.lights):
        for name in ("radius", "u", "v"):
            value = getattr(light, name)
            if value is not None:
                lengths[f"lights[{k}].{name}"] = limits.robust_norm(np.atleast_1d(value))
    for key, x in lengths.items():
        if not limits.MIN_LENGTH <= x <= limits.MAX_COORDINATE:
            fail(
                key,
                f"a length becomes {x:g}; lengths must be within "
                f"[{limits.MIN_LENGTH:g}, {limits.MAX_COORDINATE:g}]",
            )
    for k, o in enumerate(moved.objects):
        problem = limits.placed_object_problem(o.vertices, cam.position)
        if problem:
            fail(f"objects[{k}]", f"the object's geometry {problem}")
