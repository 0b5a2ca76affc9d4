"""Issue 10: GL lifetime. A long sweep in one process keeps the number of live GL objects
flat: every GPUScene releases what it made (vertex arrays, targets, programs, buffers),
queries are made once per context, and per-context state lives in a weak mapping."""

from __future__ import annotations

import gc

import moderngl
import numpy as np
import pytest
from helpers import builtin, render

from shadowproof.raster.context import per_context
from shadowproof.raster.gpu_scene import GPUScene, samples_query

#: One case of each technique and planar-reflection variant, at a tiny size.
CASES = [
    ("mirror_floor", "shadow_map", {"resolution": 64}),
    ("soft_contact", "pcss", {"resolution": 64, "blocker_samples": 4, "filter_samples": 4}),
    ("mirror_floor", "vsm", {"resolution": 64}),
    ("mirror_floor", "shadow_volume", {}),
    ("mirror_floor", "planar_reflection", {"shadow_resolution": 64}),
    ("mirror_floor", "planar_reflection", {"method": "texture", "shadow_resolution": 64}),
    ("mirror_floor", "planar_reflection", {"shadows": "shadow_volume"}),
    ("mirror_floor", "planar_reflection", {"method": "texture", "shadows": "shadow_volume"}),
]
SWEEP = 200


def gl_object_counts() -> dict:
    """Live GL objects by type on the current context, by name.

    Mesa hands out names in increasing order (a new name is above every live one), so a
    freshly generated name bounds the scan; ``glIs*`` is true for each live object. A
    program deleted while in use stays a program until unbound (the GL spec): the last
    program drawn with counts as one.
    """
    from OpenGL import GL

    def scan(is_object, generate, delete):
        top = int(np.atleast_1d(generate())[0])
        delete(top)
        return sum(1 for name in range(1, top) if is_object(name))

    def one(gen):
        return lambda: gen(1)

    def drop(delete):
        return lambda name: delete(1, np.array([name], np.uint32))

    return {
        "buffer": scan(GL.glIsBuffer, one(GL.glGenBuffers), drop(GL.glDeleteBuffers)),
        "texture": scan(GL.glIsTexture, one(GL.glGenTextures), drop(GL.glDeleteTextures)),
        "framebuffer": scan(
            GL.glIsFramebuffer, one(GL.glGenFramebuffers), drop(GL.glDeleteFramebuffers)
        ),
        "renderbuffer": scan(
            GL.glIsRenderbuffer, one(GL.glGenRenderbuffers), drop(GL.glDeleteRenderbuffers)
        ),
        "vertex_array": scan(
            GL.glIsVertexArray, one(GL.glGenVertexArrays), drop(GL.glDeleteVertexArrays)
        ),
        "query": scan(GL.glIsQuery, one(GL.glGenQueries), drop(GL.glDeleteQueries)),
        "program": scan(GL.glIsProgram, GL.glCreateProgram, GL.glDeleteProgram),
    }


@pytest.mark.slow
def test_a_sweep_of_200_cases_keeps_the_gl_object_count_flat(ctx):
    """Before issue 10's fix this sweep grew from 23 objects after 8 cases to 455 after
    200 (401 programs, 51 queries); now it holds the count of the first round."""
    scenes = {name: builtin(name, 16, 12) for name in {c[0] for c in CASES}}
    # What earlier tests left alive is not the sweep's (moderngl frees nothing by itself,
    # and keeps the program of a shader that failed to compile): counted apart.
    before = gl_object_counts()
    counts = []
    for i in range(SWEEP):
        scene_name, technique, params = CASES[i % len(CASES)]
        gpu_scene = GPUScene(ctx, scenes[scene_name])
        try:
            render(ctx, scenes[scene_name], technique, repetitions=1, gpu_scene=gpu_scene, **params)
        finally:
            gpu_scene.release()
        if (i + 1) % len(CASES) == 0:
            counts.append(gl_object_counts())
    assert len(counts) == SWEEP // len(CASES)
    assert counts[-1] == counts[0], f"after one round {counts[0]}, after {SWEEP}: {counts[-1]}"
    # Beyond the context's own (parking framebuffer and its two renderbuffers, one timer
    # and one samples query, the last program bound) nothing survives a case.
    added = {kind: counts[-1][kind] - before[kind] for kind in before}
    assert added["buffer"] == added["texture"] == added["vertex_array"] == 0, added
    assert counts[-1]["query"] == max(before["query"], 2), (before, counts[-1])
    assert added["program"] <= 1, (before, counts[-1])


def test_gpu_scene_release_releases_its_programs(ctx):
    gpu_scene = GPUScene(ctx, builtin("contact_box", 8, 6))
    program = gpu_scene.program("depth_only")
    gpu_scene.release()
    assert isinstance(program.mglo, moderngl.InvalidObject)  # what release() leaves


def test_queries_are_made_once_per_context(ctx):
    assert samples_query(ctx) is samples_query(ctx)


def test_per_context_state_goes_with_its_context():
    """State is kept in a weak mapping keyed by the context, not by ``id(ctx)``: it goes
    when its context goes (a stand-in key: a second GL context would change the current
    one under the session's)."""
    from shadowproof.raster import context

    class StandIn:
        pass

    own, made = StandIn(), []
    assert per_context(own, "probe", lambda: made.append(1) or "state") == "state"
    assert per_context(own, "probe", lambda: made.append(1) or "other") == "state"
    assert made == [1] and own in context._per_context
    del own
    gc.collect()
    assert not any(isinstance(key, StandIn) for key in context._per_context.keys())
