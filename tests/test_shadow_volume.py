"""The shadow_volume technique against the Embree reference, and the mesh topology it uses.

Agreement is measured on *scored* pixels: the reference and the technique see the same
triangle there and the surface receives the light (faces it, inside a spot's cone). A
pixel agrees when the technique's binary visibility equals the reference's.
"""

from __future__ import annotations

from pathlib import Path

import moderngl
import numpy as np
import pytest
import trimesh

from shadowproof import scenes
from shadowproof.raster import gl_raw, registry
from shadowproof.raster.context import get_context, park
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.raster.mesh_topology import edge_topology, silhouette_edges
from shadowproof.raster.shadow_volume import build_volumes, stencil_target
from shadowproof.reference import Reference
from shadowproof.scenes.model import Camera, Light, Scene, SceneObject, unit

#: Small camera: the suite runs on 2 CPU cores; 160x120 still gives ~10k scored pixels.
RESOLUTION = (160, 120)
#: Timer repetitions per render: correctness tests render untimed (0: every pass once, no
#: timer query), so that no timer reading can affect them.
REPETITIONS = 0
#: Teapot of the shared assets (open: no bottom, gaps around the lid).
TEAPOT = Path(scenes.__file__).with_name("meshes") / "teapot.obj"  # shipped with the built-ins


@pytest.fixture(scope="module")
def ctx():
    context = get_context()
    yield context
    assert context.error == "GL_NO_ERROR"


@pytest.fixture(autouse=True)
def _no_gl_error(ctx):
    yield
    assert ctx.error == "GL_NO_ERROR"


def _object(name, mesh, offset=(0.0, 0.0, 0.0), casts_shadows=True):
    return SceneObject(
        name,
        np.asarray(mesh.vertices, np.float64) + np.asarray(offset),
        np.asarray(mesh.faces, np.int64),
        casts_shadows=casts_shadows,
    )


def _ground(size=20.0):
    return _object("ground", trimesh.creation.box(extents=[size, size, 0.2]), (0, 0, -0.1))


def _camera(position, target):
    return Camera(
        np.array(position, float), np.array(target, float), np.array([0, 0, 1.0]), 45.0, RESOLUTION
    )


LIGHTS = {  # from the -x side: the shadows fall towards +x, in view of the cameras below
    "directional": Light("directional", direction=unit([1.0, 0.3, -0.9])),
    "point": Light("point", position=np.array([-1.5, -0.5, 2.5])),
    "spot": Light(
        "spot",
        position=np.array([-2.0, -1.0, 4.0]),
        direction=unit([2.5, 1.0, -4.0]),
        cone_half_angle=35.0,
    ),
}


def _render(ctx, scene, spec: str, light_index: int = 0, repetitions: int = REPETITIONS):
    gpu_scene = GPUScene(ctx, scene)
    try:
        technique = registry.get("shadow_volume")()
        _, given = registry.parse_spec("shadow_volume:" + spec)
        result = technique.render(
            ctx, gpu_scene, light_index, technique.resolve_params(given), repetitions
        )
        stencil = stencil_target(ctx, gpu_scene).read_stencil()
    finally:
        gpu_scene.release()
    return result, stencil


def _scored(reference, result, light_index=0):
    """Mask of scored pixels, (H, W) bool."""
    receives = reference.lights[light_index].receives
    return receives & (result.primitive_id == reference.primitive_id) & reference.hit


def _agreement(reference, result, light_index=0) -> tuple[float, int]:
    """Share of scored pixels where technique and reference agree, and their number."""
    scored = _scored(reference, result, light_index)
    truth = reference.lights[light_index].visibility == 1.0
    agree = (result.visibility >= 0.5) == truth
    return float(agree[scored].mean()), int(scored.sum())


def _box_on_ground(light):
    # Close enough that the ground's volume passes behind the eye: for a point light its
    # dark cap has an edge at infinity crossing the eye plane (see clip_infinite_triangles).
    cam = _camera([2.5, -3.5, 2.5], [0.3, 0.3, 0.3])
    return Scene(
        "box_on_ground",
        cam,
        (light,),
        (_ground(), _object("box", trimesh.creation.box(), (0, 0, 0.5))),
    )


@pytest.mark.parametrize("far", ["infinite", "clamp", "finite"])
@pytest.mark.parametrize("light", sorted(LIGHTS))
def test_zfail_matches_reference_for_a_closed_box(ctx, light, far):
    scene = _box_on_ground(LIGHTS[light])
    reference = Reference().frame(scene)
    result, stencil = _render(ctx, scene, f"method=zfail,far={far}")
    agreement, scored = _agreement(reference, result)
    shadowed = reference.lights[0].visibility[_scored(reference, result)] == 0.0
    assert scored > 5000 and shadowed.sum() > 100  # a real shadow is being scored
    assert agreement >= 0.998, f"zfail {light} far={far}: agreement {agreement:.4%}"
    assert result.diagnostics["closed"] and result.diagnostics["open_edges"] == 0
    assert result.texel_footprint_px is None
    assert result.visibility.shape == result.primitive_id.shape == RESOLUTION[::-1]
    assert np.all(result.primitive_id[~reference.hit] == -1)
    assert result.timing["repetitions"] == 0  # untimed
    assert result.diagnostics["stencil_fill_fragments"] > 0
    # The lighting pass lit exactly the receiving pixels whose stencil count is 0.
    receiving = _scored(reference, result)
    assert np.array_equal((stencil == 0)[receiving], (result.visibility == 1.0)[receiving])


def test_a_timed_render_times_each_pass_and_draws_what_the_untimed_one_draws(ctx):
    scene = _box_on_ground(LIGHTS["directional"])
    untimed, _ = _render(ctx, scene, "method=zfail")
    result, _ = _render(ctx, scene, "method=zfail", repetitions=2)
    timing = result.timing
    assert timing["repetitions"] == 2 and isinstance(timing["gpu_timing_reliable"], bool)
    for key in (
        "depth_pass_gpu_ms",
        "stencil_pass_gpu_ms",
        "lighting_pass_gpu_ms",
        "technique_gpu_ms",
    ):  # None only where the timer never read plausibly
        assert (timing[key] is None and not timing["gpu_timing_reliable"]) or timing[key] >= 0.0
    assert timing["technique_cpu_ms"] >= 0.0 and timing["volume_build_cpu_ms"] >= 0.0
    assert np.array_equal(result.primitive_id, untimed.primitive_id)
    assert np.array_equal(result.visibility, untimed.visibility)
    assert untimed.timing["technique_gpu_ms"] is untimed.timing["depth_pass_gpu_ms"] is None
    assert untimed.timing["technique_cpu_ms"] is None


def test_zpass_fails_with_the_eye_inside_a_shadow_volume_and_zfail_does_not(ctx):
    """The eye stands in a tall box's shadow, looking down its shadow on the ground: z-pass
    counts miss the volume face behind the eye (clipped by the near plane), z-fail does not."""
    light = Light("directional", direction=unit([1.0, 0.0, -0.5]))
    tower = _object("tower", trimesh.creation.box(extents=[1.0, 1.0, 4.0]), (0, 0, 2.0))
    cam = _camera([3.0, 0.0, 0.6], [8.0, 1.5, 0.0])
    scene = Scene("eye_in_shadow", cam, (light,), (_ground(40.0), tower))
    reference = Reference().frame(scene)
    zpass, _ = _render(ctx, scene, "method=zpass")
    zfail, _ = _render(ctx, scene, "method=zfail")
    zpass_agreement, scored = _agreement(reference, zpass)
    zfail_agreement, _ = _agreement(reference, zfail)
    truth = reference.lights[0].visibility[_scored(reference, zfail)]
    assert scored > 5000 and 0.1 < truth.mean() < 0.9  # both lit and shadowed ground in view
    assert 1.0 - zpass_agreement >= 0.20, f"zpass wrong on only {1 - zpass_agreement:.2%}"
    assert zfail_agreement >= 0.998, f"zfail agreement {zfail_agreement:.4%}"


def test_silhouette_volumes_are_cheaper_with_the_same_pixels(ctx):
    sphere = _object("sphere", trimesh.creation.icosphere(subdivisions=3, radius=0.8), (0, 0, 1.2))
    cam = _camera([4.0, -5.0, 3.0], [0.0, 0.0, 0.4])
    scene = Scene("icosphere", cam, (LIGHTS["point"],), (_ground(), sphere))
    reference = Reference().frame(scene)
    outline, _ = _render(ctx, scene, "method=zfail,silhouette=true")
    per_triangle, _ = _render(ctx, scene, "method=zfail,silhouette=false")
    sphere_quads = [
        next(o["volume_quads"] for o in r.diagnostics["objects"] if o["name"] == "sphere")
        for r in (outline, per_triangle)
    ]
    assert sphere_quads[0] <= 0.2 * sphere_quads[1], sphere_quads
    assert outline.diagnostics["volume_quads"] <= 0.2 * per_triangle.diagnostics["volume_quads"]
    drawn = outline.primitive_id >= 0
    assert np.array_equal(outline.primitive_id, per_triangle.primitive_id)
    same = (outline.visibility == per_triangle.visibility)[drawn].mean()
    assert same >= 0.999, f"silhouette and per-triangle volumes differ on {1 - same:.3%}"
    assert _agreement(reference, outline)[0] >= 0.998


def _open_box():
    """A unit box without its top (+z) face: 10 triangles, 4 open edges."""
    box = trimesh.creation.box()
    top = box.face_normals[:, 2] > 0.5
    return trimesh.Trimesh(box.vertices, box.faces[~top], process=False)


def _fin():
    """Three triangles on one edge (non-manifold), the middle one wound the other way."""
    vertices = np.array([[0, 0, 0], [0, 0, 1.0], [1, 0, 0.5], [-0.7, 0.7, 0.5], [-0.7, -0.7, 0.5]])
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    return trimesh.Trimesh(vertices, faces, process=False)


@pytest.mark.parametrize("method", ["zfail", "zpass"])
@pytest.mark.parametrize("silhouette", [True, False])
def test_open_and_non_manifold_casters_shadow_correctly(ctx, method, silhouette):
    """An open box lit through its opening (its floor's inside is lit, a face whose winding
    faces away), a sheet wound away from the light, and a non-manifold fin."""
    light = Light("point", position=np.array([-1.0, -0.5, 4.0]))
    sheet = trimesh.Trimesh(
        [[1.2, 0.8, 1.5], [2.2, 0.8, 1.5], [2.2, 1.8, 1.5], [1.2, 1.8, 1.5]],
        [[0, 2, 1], [0, 3, 2]],
        process=False,
    )  # normal -z: away from light
    cam = _camera([4.0, -5.0, 4.0], [0.5, 0.5, 0.3])
    scene = Scene(
        "open_casters",
        cam,
        (light,),
        (
            _ground(),
            _object("open_box", _open_box(), (0, 0, 0.7)),
            _object("sheet", sheet),
            _object("fin", _fin(), (-1.5, 1.0, 0.6)),
        ),
    )
    reference = Reference().frame(scene)
    result, _ = _render(ctx, scene, f"method={method},silhouette={str(silhouette).lower()}")
    agreement, scored = _agreement(reference, result)
    assert scored > 5000
    assert agreement >= 0.99, f"{method} silhouette={silhouette}: agreement {agreement:.4%}"
    d = result.diagnostics
    assert d["closed"] is False and d["open_edges"] > 0 and d["non_manifold_edges"] == 1
    by_name = {o["name"]: o for o in d["objects"]}
    assert by_name["open_box"]["open_edges"] == 4
    assert by_name["ground"]["strategy"].startswith("closed_")
    for name in ("open_box", "sheet", "fin"):
        assert by_name[name]["strategy"].startswith("two_sided_")
    assert d["strategy"].startswith("mixed: ")


@pytest.mark.slow
def test_open_teapot_shadows_correctly(ctx):
    mesh = trimesh.load(TEAPOT, process=False, force="mesh")
    vertices = np.asarray(mesh.vertices)[:, [0, 2, 1]] * np.array([0.4, -0.4, 0.4])  # y-up to z-up
    teapot = SceneObject(
        "teapot", vertices + np.array([0, 0, 0.8]), np.asarray(mesh.faces, np.int64)[:, [0, 2, 1]]
    )
    cam = _camera([5.0, -6.0, 4.0], [0.0, 0.0, 0.5])
    scene = Scene("teapot", cam, (LIGHTS["spot"],), (_ground(), teapot))
    reference = Reference().frame(scene)
    result, _ = _render(ctx, scene, "method=zfail")
    agreement, scored = _agreement(reference, result)
    assert scored > 5000 and agreement >= 0.99, f"agreement {agreement:.4%}"
    teapot_info = next(o for o in result.diagnostics["objects"] if o["name"] == "teapot")
    assert not teapot_info["closed"] and teapot_info["open_edges"] > 0
    assert teapot_info["strategy"] == "two_sided_silhouette_edges"


# --- mesh topology -----------------------------------------------------------------------

TETRAHEDRON = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])


def test_tetrahedron_is_closed_and_consistently_wound():
    topology = edge_topology(TETRAHEDRON)
    assert len(topology.edges) == 6
    assert topology.closed and topology.consistently_wound
    assert topology.open_edges == topology.non_manifold_edges == topology.inconsistent_edges == 0


def test_single_triangle_has_three_open_edges():
    topology = edge_topology([[0, 1, 2]])
    assert topology.open_edges == 3 and not topology.closed
    as_wound = {tuple(e) for e in silhouette_edges(topology, [1]).tolist()}
    flipped = {tuple(e) for e in silhouette_edges(topology, [-1]).tolist()}
    assert as_wound == {(0, 1), (1, 2), (2, 0)}
    assert flipped == {(1, 0), (2, 1), (0, 2)}
    assert silhouette_edges(topology, [0]).shape == (0, 2)


def test_three_triangles_on_one_edge_are_non_manifold():
    topology = edge_topology([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    assert topology.non_manifold_edges == 1 and topology.open_edges == 6
    assert not topology.closed


def test_flipped_face_makes_winding_inconsistent():
    faces = TETRAHEDRON.copy()
    faces[0] = faces[0][::-1]
    topology = edge_topology(faces)
    assert topology.closed and not topology.consistently_wound
    assert topology.inconsistent_edges == 3


def test_silhouette_of_an_axis_lit_cube_is_its_four_top_edges():
    cube = trimesh.creation.box()
    light_facing = (cube.face_normals @ np.array([0, 0, 1.0]) > 0).astype(int)  # light from +z
    edges = silhouette_edges(edge_topology(cube.faces), light_facing)
    assert len(edges) == 4
    assert np.all(cube.vertices[edges][..., 2] == 0.5)  # all on the top face
    # Each directed as in its top face, so the four chain into one counter-clockwise loop.
    assert sorted(edges[:, 0].tolist()) == sorted(edges[:, 1].tolist())


def test_per_triangle_volumes_of_a_triangle_are_three_quads_and_two_caps():
    tri = SceneObject("tri", np.array([[0, 0, 1.0], [1, 0, 1], [0, 1, 1]]), np.array([[0, 1, 2]]))
    cam = _camera([0.0, -3.0, 2.0], [0.0, 0.0, 0.0])
    scene = Scene("triangle", cam, (LIGHTS["point"],), (tri,))
    volumes = build_volumes(
        scene.camera_relative_soup(), scene, LIGHTS["point"], "zfail", True, None
    )
    assert volumes.volume_quads == 3 and volumes.cap_triangles == 2
    assert volumes.vertices.shape == (3 * 2 + 2, 3, 4)
    assert np.all(volumes.vertices[:, :, 3] >= 0)


# --- stencil mechanics -------------------------------------------------------------------

QUAD_PROGRAM = """
#version 330 core
in vec2 in_position;
void main() { gl_Position = vec4(in_position, 0.5, 1.0); }
"""


def test_stencil_counts_wrap_per_facing(ctx):
    """Two counter-clockwise (front) full-screen quads increment, one clockwise decrements,
    and a lone clockwise quad wraps 0 to 255."""
    size = (4, 4)
    depth_stencil = ctx.depth_texture(size)
    gl_raw.respecify_depth24_stencil8(depth_stencil)
    fbo = ctx.framebuffer(depth_attachment=depth_stencil)
    gl_raw.attach_depth_stencil(fbo, depth_stencil)
    prog = ctx.program(
        vertex_shader=QUAD_PROGRAM, fragment_shader="#version 330 core\nvoid main() {}"
    )
    ccw = np.array([-1, -1, 1, -1, 1, 1, -1, -1, 1, 1, -1, 1], np.float32)
    cw = ccw.reshape(-1, 3, 2)[:, ::-1].ravel()
    buffers = [ctx.buffer(v.tobytes()) for v in (ccw, cw)]
    vaos = [ctx.vertex_array(prog, [(b, "2f", "in_position")]) for b in buffers]
    try:
        fbo.use()
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        gl_raw.clear_stencil(0)
        gl_raw.enable_stencil(
            front=("keep", "keep", "incr_wrap"), back=("keep", "keep", "decr_wrap")
        )
        for vao in (vaos[0], vaos[0], vaos[1]):
            vao.render(moderngl.TRIANGLES)
        assert np.all(gl_raw.read_stencil(fbo, size) == 1)
        gl_raw.clear_stencil(0)
        vaos[1].render(moderngl.TRIANGLES)
        assert np.all(gl_raw.read_stencil(fbo, size) == 255)
    finally:
        gl_raw.disable_stencil()
        for obj in vaos + buffers + [prog]:
            obj.release()
        park(ctx)  # never release the bound framebuffer (raster/context.py)
        fbo.release()
        depth_stencil.release()
