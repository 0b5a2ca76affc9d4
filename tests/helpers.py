"""Helpers shared by the tests: built-in scenes at test size, tracing, rendering, agreement."""

from __future__ import annotations

import dataclasses

import numpy as np

import scenes
from raster import registry
from raster.gpu_scene import GPUScene
from reference import Reference


def with_resolution(scene, width, height):
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera,
                                                                 resolution=(width, height)))


def builtin(name, width=None, height=None):
    scene = scenes.load_builtin(name)
    return with_resolution(scene, width, height) if width else scene


def reference_frame(scene):
    """The reference frame traced in this process, no cache."""
    return Reference(cache=None, pool=None).frame(scene)


def render(ctx, scene, technique="shadow_map", light=0, repetitions=1, gpu_scene=None, **params):
    """Render one technique for one light; returns the TechniqueResult."""
    cls = registry.get(technique)
    own = gpu_scene is None
    gpu_scene = gpu_scene or GPUScene(ctx, scene)
    try:
        return cls().render(ctx, gpu_scene, light, cls.resolve_params(params), repetitions)
    finally:
        if own:
            gpu_scene.release()


def agreement(frame, result, light=0):
    """Share of scored pixels (same primitive, receiving) where binarised visibility agrees."""
    lv = frame.lights[light]
    scored = frame.hit & lv.receives & (result.primitive_id == frame.primitive_id)
    return float(np.mean((result.visibility[scored] >= 0.5) == (lv.visibility[scored] == 1.0)))
