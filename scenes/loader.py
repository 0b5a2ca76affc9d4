"""Read a scene TOML file (scene-format.md, version 1) into a :class:`~scenes.model.Scene`.

Validation is strict and total: every key at every depth is checked against the tables
below, and anything the format does not define is a :class:`SceneError` naming the file,
the key path (``lights[1].cone_half_angle``), the bad value and what would be valid.
Geometry comes out in world space, float64, with each object's transform applied.

The typed readers of single values (a vec3, a length, a table of known keys) are
:mod:`scenes.toml_readers`; an object's ``mesh`` table, mesh files and their path checks
are :mod:`scenes.mesh_files`; its ``transform`` table is :mod:`scenes.object_transforms`.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np

from . import limits
from .effects import EFFECTS, Effect
from .errors import SceneError
from .limits import MAX_COORDINATE, MIN_LENGTH
from .mesh_files import read_mesh
from .model import (
    Animation,
    Camera,
    Channel,
    Keyframe,
    Light,
    Material,
    ReferenceSettings,
    Scene,
    SceneObject,
    Scoring,
)
from .object_transforms import read_transform
from .toml_readers import (
    NON_NEGATIVE,
    POSITIVE,
    UNIT,
    Interval,
    Source,
    array_of_tables,
    key_path,
    read_bool,
    read_choice,
    read_colour,
    read_direction,
    read_integer,
    read_length,
    read_nonzero_vec3,
    read_number,
    read_string,
    read_strings,
    read_table,
    read_vec3,
    show,
)

#: Largest accepted image side, in pixels. 16384 is the texture limit of current GPUs,
#: so a raster technique could not render a larger frame in one pass; it also caps a frame
#: at 16384 x 16384 pixels (about 2.7e8 rays for the reference).
MAX_RESOLUTION_SIDE = 16384
#: Sine of the angle below which two vectors count as parallel (camera up vs. view
#: direction, rect light edges). 1e-6 rad is far below anything a person means on purpose,
#: while leaving a cross product whose normalisation keeps ~10 significant digits.
PARALLEL_SINE = 1e-6
#: Largest seed: seeds are hashed as 64-bit integers (and TOML integers are signed 64-bit).
MAX_SEED = 2**63 - 1

SCENE_NAME_PATTERN = re.compile(r"[a-z0-9_-]+")

_TOP_KEYS = (
    "name",
    "description",
    "tags",
    "effects",
    "camera",
    "lights",
    "objects",
    "scoring",
    "reference",
    "animation",
)
_ANIMATION_KEYS = ("frames", "camera", "lights")
_CAMERA_KEYFRAME_KEYS = ("frame", "position", "target")
_LIGHT_KEYFRAME_KEYS = ("light", "frame", "position", "direction")
#: Which keys a light keyframe may animate, per light type (area lights do not animate).
_ANIMATED_LIGHT_KEYS = {
    "directional": ("direction",),
    "point": ("position",),
    "spot": ("position", "direction"),
}
#: Frames of an animated scene (scene-format.md 1.1): a sequence needs two frames for a
#: pair; 1000 frames of a 640 x 480 camera are already 3e8 primary rays of reference.
MIN_FRAMES, MAX_FRAMES = 2, 1000
#: Two keyframed directions closer to opposite than this (cosine) have no unique great
#: circle between them, so slerp would be undefined; 1e-9 is ~4.5e-5 rad from antipodal.
ANTIPODAL_COSINE = -1.0 + 1e-9
_CAMERA_KEYS = ("position", "target", "up", "fov_y", "resolution", "near", "far")
_OBJECT_KEYS = ("name", "mesh", "transform", "material", "casts_shadows")
_MATERIAL_KEYS = ("albedo", "mirror", "reflectance")
_SCORING_KEYS = ("edge_tolerance_px", "contact_distance")
_REFERENCE_KEYS = ("samples", "seed", "target_stderr", "mirror_bounces")
_LIGHT_COMMON_KEYS = ("type", "intensity", "name")
#: Keys each light type requires, beyond type / intensity / name (all are required).
_LIGHT_KEYS = {
    "directional": ("direction",),
    "point": ("position",),
    "spot": ("position", "direction", "cone_half_angle"),
    "area": ("shape",),
}
_AREA_SHAPE_KEYS = {
    "rect": ("position", "u", "v"),
    "disk": ("position", "normal", "radius"),
    "sphere": ("position", "radius"),
}


def load_scene(path, *, allow_outside: bool = False) -> Scene:
    """Read and validate one scene file.

    Parameters
    ----------
    path : str or os.PathLike
        The scene's TOML file.
    allow_outside : bool
        Accept ``mesh.file`` paths that resolve outside the scene file's folder
        (the CLI's ``--allow-outside-paths``).

    Raises
    ------
    SceneError
        The file cannot be read, is not valid TOML, or breaks scene-format.md.
    """
    try:
        with open(path, "rb") as f:
            raw = f.read(limits.MAX_SCENE_FILE_BYTES + 1)
        if len(raw) > limits.MAX_SCENE_FILE_BYTES:
            raise SceneError(
                path,
                "",
                f"the file is larger than {limits.MAX_SCENE_FILE_BYTES} "
                "bytes (16 MiB), the most a scene file may hold",
            )
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise SceneError(
            path,
            "",
            f"not a text file: byte {exc.start} is not valid UTF-8 (a scene file is UTF-8 TOML)",
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(path, "", f"invalid TOML: {exc}") from None
    except RecursionError:
        raise SceneError(
            path,
            "",
            "arrays or tables are nested too deeply to parse; scene "
            "files nest at most a few levels (e.g. transform.matrix)",
        ) from None
    except OSError as exc:
        raise SceneError(path, "", f"cannot read the scene file: {exc.strerror or exc}") from None
    return parse_scene(data, path, allow_outside=allow_outside)


def parse_scene(data: dict, path, *, allow_outside: bool = False) -> Scene:
    """Validate already-parsed TOML data and build the scene.

    Parameters
    ----------
    data : dict
        The TOML document, as ``tomllib`` returns it.
    path : str or os.PathLike or None
        The scene file: named in every message, and relative ``mesh.file`` paths resolve
        against its folder (the working directory when ``None``).
    allow_outside : bool
        Accept mesh paths that resolve outside that folder.

    Raises
    ------
    SceneError
        Anything that scene-format.md does not allow, naming the key path.
    """
    resolved = Path(path).resolve() if path is not None else None
    src = Source(
        file=str(path) if path is not None else "<scene>",
        folder=resolved.parent if resolved else Path.cwd().resolve(),
        allow_outside=allow_outside,
    )
    top = read_table(src, data, "", _TOP_KEYS, required=("name", "camera", "lights", "objects"))
    name = read_string(src, "name", top["name"])
    if not SCENE_NAME_PATTERN.fullmatch(name):
        raise src.error(
            "name",
            f"got {show(name)}; expected an identifier of lower-case "
            "letters, digits, '_' and '-' ([a-z0-9_-]+)",
        )
    if len(name) > limits.MAX_NAME_LENGTH:
        raise src.error(
            "name",
            f"got {show(name)} ({len(name)} characters); expected at most "
            f"{limits.MAX_NAME_LENGTH} (the name is a folder of the run's output)",
        )
    camera = _camera(src, top["camera"])
    lights = tuple(
        _light(src, key, t)
        for key, t in array_of_tables(src, "lights", top["lights"], "light", limits.MAX_LIGHTS)
    )
    objects, triangles = [], 0
    for key, t in array_of_tables(src, "objects", top["objects"], "object", limits.MAX_OBJECTS):
        objects.append(_object(src, key, t, camera, triangles))
        triangles += len(objects[-1].faces)
    objects = tuple(objects)
    _check_unique_names(src, objects)
    animation = _animation(src, top["animation"], camera, lights) if "animation" in top else None
    return Scene(
        name=name,
        camera=camera,
        lights=lights,
        objects=objects,
        description=read_string(src, "description", top.get("description", ""), empty_ok=True),
        tags=tuple(read_strings(src, "tags", top.get("tags", []))),
        effects=(
            _effects(src, top["effects"])
            if "effects" in top
            else _inferred_effects(lights, objects)
        ),
        scoring=_scoring(src, top.get("scoring", {})),
        reference=_reference(src, top.get("reference", {})),
        source_path=resolved,
        animation=animation,
    )


# --- checks ---------------------------------------------------------------------------


def _parallel(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether ``a`` and ``b`` (non-zero) are parallel to within :data:`PARALLEL_SINE`."""
    sine = np.linalg.norm(np.cross(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return bool(sine < PARALLEL_SINE)


# --- camera ----------------------------------------------------------------------------


def _camera(src, value) -> Camera:
    t = read_table(src, value, "camera", _CAMERA_KEYS, required=("position", "target", "up"))
    position = read_vec3(src, "camera.position", t["position"])
    target = read_vec3(src, "camera.target", t["target"])
    up = read_nonzero_vec3(src, "camera.up", t["up"])
    if np.array_equal(position, target):
        raise src.error(
            "camera.target",
            f"got {show(t['target'])}, equal to camera.position; the camera needs a view direction",
        )
    if limits.robust_norm(target - position) < MIN_LENGTH:
        raise src.error(
            "camera.target",
            f"got {show(t['target'])}, within {MIN_LENGTH:g} of "
            "camera.position; the view direction would normalise to NaN",
        )
    if _parallel(target - position, up):
        raise src.error(
            "camera.up",
            f"got {show(t['up'])}, parallel to target - position "
            f"{(target - position).tolist()}; pick an up vector across the view "
            "direction",
        )
    near = read_length(src, "camera.near", t.get("near", 0.05))
    far = read_number(src, "camera.far", t.get("far", 1000.0), POSITIVE)
    if not near < far:
        raise src.error("camera.far", f"got {far:g} with near = {near:g}; expected 0 < near < far")
    far = read_length(src, "camera.far", far)
    fov_y = read_number(src, "camera.fov_y", t.get("fov_y", 45.0), Interval(0.0, 180.0))
    if not limits.MIN_FOV_Y <= fov_y <= limits.MAX_FOV_Y:
        raise src.error(
            "camera.fov_y",
            f"got {fov_y:g}; expected degrees in "
            f"[{limits.MIN_FOV_Y:g}, {limits.MAX_FOV_Y:g}] (narrower, neighbouring "
            "pixels' rays are equal in float32; wider, tan(fov_y / 2) overflows)",
        )
    return Camera(
        position=position,
        target=target,
        up=up,
        fov_y=fov_y,
        resolution=_resolution(src, "camera.resolution", t.get("resolution", [640, 480])),
        near=near,
        far=far,
    )


def _resolution(src, key, value) -> tuple[int, int]:
    ok = (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in value)
    )
    if not ok:
        raise src.error(key, f"got {show(value)}; expected [width, height], two integers > 0")
    if max(value) > MAX_RESOLUTION_SIDE:
        raise src.error(
            key,
            f"got {show(value)}: too large; each side must be at most {MAX_RESOLUTION_SIDE} pixels",
        )
    if value[0] * value[1] > limits.MAX_PIXELS:
        raise src.error(
            key,
            f"got {show(value)}: {value[0] * value[1]} pixels; a frame may "
            f"have at most {limits.MAX_PIXELS} (4096 x 4096), what a run can "
            "hold in memory",
        )
    return int(value[0]), int(value[1])


# --- animation (version 1.1) -----------------------------------------------------------


def _animation(src, value, camera: Camera, lights) -> Animation:
    """The ``[animation]`` table: frame count, camera and light keyframes, every frame's
    camera checked as ``[camera]`` is (a view direction, not parallel to ``up``)."""
    t = read_table(src, value, "animation", _ANIMATION_KEYS, required=("frames",))
    frames = read_integer(src, "animation.frames", t["frames"], Interval(0.0))
    if not MIN_FRAMES <= frames <= MAX_FRAMES:
        raise src.error(
            "animation.frames",
            f"got {frames}; expected an integer in "
            f"[{MIN_FRAMES}, {MAX_FRAMES}] (a sequence needs two frames; more "
            f"than {MAX_FRAMES} is more reference than a run can trace)",
        )
    if "camera" not in t and "lights" not in t:
        raise src.error(
            "animation",
            "expected [[animation.camera]] or [[animation.lights]] "
            "keyframes; an animation without keyframes is a still scene",
        )
    camera_keys = _camera_keyframes(src, t["camera"], frames) if "camera" in t else {}
    light_keys = _light_keyframes(src, t["lights"], frames, lights) if "lights" in t else {}
    animation = Animation(
        frames=frames,
        camera={
            name: Channel(tuple(sorted(keys, key=lambda kf: kf.frame)))
            for name, keys in camera_keys.items()
            if keys
        },
        lights={
            channel: _light_channel(src, keyed, channel[1] == "direction")
            for channel, keyed in light_keys.items()
        },
    )
    _check_animated_cameras(src, animation, camera)
    return animation


def _camera_keyframes(src, value, frames: int) -> dict:
    """``[[animation.camera]]``: ``"position"`` / ``"target"`` -> their keyframes, in file
    order; the first keyframe must be at frame 0."""
    camera_keys = {"position": [], "target": []}
    seen = {}
    for key, k in array_of_tables(src, "animation.camera", value, "camera keyframe", frames):
        read_table(src, k, key, _CAMERA_KEYFRAME_KEYS, required=("frame",))
        frame = _keyframe_frame(src, key, k, frames, seen, "camera keyframe")
        if "position" not in k and "target" not in k:
            raise src.error(key, "expected position or target (or both) in a camera keyframe")
        for name in ("position", "target"):
            if name in k:
                camera_keys[name].append(
                    Keyframe(frame, read_vec3(src, key_path(key, name), k[name]))
                )
    first = min(seen)
    if first != 0:
        raise src.error(
            f"animation.camera[{seen[first]}].frame",
            f"the first camera keyframe is at frame {first}; expected one at frame 0",
        )
    return camera_keys


def _light_keyframes(src, value, frames: int, lights) -> dict:
    """``[[animation.lights]]``: ``(light index, "position" | "direction")`` -> its
    ``(key path, keyframe)`` pairs, in file order."""
    light_keys = {}
    seen = {}
    for key, k in array_of_tables(
        src, "animation.lights", value, "light keyframe", frames * len(lights)
    ):
        read_table(src, k, key, _LIGHT_KEYFRAME_KEYS, required=("light", "frame"))
        index = _keyed_light(src, key, k["light"], lights)
        light = lights[index]
        frame = _keyframe_frame(
            src, key, k, frames, seen.setdefault(index, {}), f"keyframe of light {index}"
        )
        allowed = _ANIMATED_LIGHT_KEYS.get(light.type, ())
        for name in ("position", "direction"):
            if name in k and name not in allowed:
                valid = " or ".join(allowed) or "nothing (area lights do not animate)"
                raise src.error(
                    key_path(key, name),
                    f"light {index} is a {light.type} light; its keyframes animate {valid}",
                )
        if not any(name in k for name in allowed):
            raise src.error(
                key, f"expected {' or '.join(allowed)} for light {index} (a {light.type} light)"
            )
        for name in allowed:
            if name in k:
                read = read_direction if name == "direction" else read_vec3
                light_keys.setdefault((index, name), []).append(
                    (key, Keyframe(frame, read(src, key_path(key, name), k[name])))
                )
    return light_keys


def _keyed_light(src, key, index, lights) -> int:
    """A light keyframe's ``light``: the index of a light in ``[[lights]]``."""
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(lights):
        raise src.error(
            key_path(key, "light"),
            f"got {show(index)}; expected the index "
            f"of a light in [[lights]], 0 to {len(lights) - 1}",
        )
    return index


def _keyframe_frame(src, key, k, frames: int, seen: dict, what: str) -> int:
    """A keyframe's ``frame``: in ``0..frames-1`` and not already keyed (``seen``: frame ->
    the index of the keyframe that has it)."""
    frame_key = key_path(key, "frame")
    frame = k["frame"]
    if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < frames:
        raise src.error(
            frame_key,
            f"got {show(frame)}; expected a frame in 0..{frames - 1} (animation.frames = {frames})",
        )
    index = int(key.rsplit("[", 1)[1].rstrip("]"))
    if frame in seen:
        parent = key.rsplit("[", 1)[0]
        raise src.error(
            frame_key, f"got {frame}, the frame of {parent}[{seen[frame]}] too; a {what} per frame"
        )
    seen[frame] = index
    return frame


def _light_channel(src, keyed: list, spherical: bool) -> Channel:
    """A light's keyframes as a channel; consecutive directions must not be opposite."""
    keyed = sorted(keyed, key=lambda pair: pair[1].frame)
    if spherical:
        for (_, a), (key, b) in zip(keyed, keyed[1:]):
            if float(np.dot(a.value, b.value)) < ANTIPODAL_COSINE:
                raise src.error(
                    key_path(key, "direction"),
                    f"{b.value.tolist()} is opposite the "
                    f"direction keyed at frame {a.frame}; slerp between opposite "
                    "directions is undefined: add a keyframe between them",
                )
    return Channel(tuple(kf for _, kf in keyed), spherical=spherical)


def _check_animated_cameras(src, animation: Animation, camera: Camera) -> None:
    """Every frame's camera needs a view direction across ``camera.up``."""
    if not animation.camera:
        return
    for frame in range(animation.frames):
        position = (
            animation.camera["position"].at(frame)
            if "position" in animation.camera
            else camera.position
        )
        target = (
            animation.camera["target"].at(frame) if "target" in animation.camera else camera.target
        )
        view = target - position
        if limits.robust_norm(view) < MIN_LENGTH or _parallel(view, camera.up):
            raise src.error(
                "animation.camera",
                f"at frame {frame} the camera looks from "
                f"{position.tolist()} at {target.tolist()}: no view direction, or "
                f"one parallel to camera.up {camera.up.tolist()}; move a keyframe",
            )


# --- lights ----------------------------------------------------------------------------

#: How each light key is read.
_LIGHT_READERS = {
    "position": read_vec3,
    "direction": read_direction,
    "normal": read_direction,
    "u": read_nonzero_vec3,
    "v": read_nonzero_vec3,
    "cone_half_angle": lambda src, key, x: read_number(src, key, x, Interval(0.0, 90.0)),
    "radius": read_length,
}


def _light(src, key, t) -> Light:
    kind = read_choice(src, key_path(key, "type"), t, "type", _LIGHT_KEYS)
    specific, what = _LIGHT_KEYS[kind], f" for a {kind} light"
    if kind == "area":
        shape = read_choice(src, key_path(key, "shape"), t, "shape", _AREA_SHAPE_KEYS)
        specific, what = specific + _AREA_SHAPE_KEYS[shape], f" for a {shape} area light"
    read_table(src, t, key, _LIGHT_COMMON_KEYS + specific, required=specific, what=what)
    fields = {k: _LIGHT_READERS[k](src, key_path(key, k), t[k]) for k in specific if k != "shape"}
    if kind == "area" and t["shape"] == "rect" and _parallel(fields["u"], fields["v"]):
        raise src.error(
            key_path(key, "v"),
            f"got {show(t['v'])}, parallel to u = {show(t['u'])}; "
            "a rect light needs two independent edge vectors",
        )
    return Light(
        type=kind,
        intensity=_intensity(src, key_path(key, "intensity"), t.get("intensity", 1.0)),
        name=read_string(src, key_path(key, "name"), t["name"]) if "name" in t else None,
        shape=t.get("shape"),
        **fields,
    )


def _intensity(src, key, value) -> float:
    x = read_number(src, key, value, NON_NEGATIVE)
    if x > MAX_COORDINATE:
        raise src.error(key, f"got {show(value)}; expected an intensity in [0, {MAX_COORDINATE:g}]")
    return x


# --- objects ---------------------------------------------------------------------------


def _object(src, key, t, camera: Camera, triangles_before: int) -> SceneObject:
    """One object in world space; ``triangles_before`` is what earlier objects hold."""
    read_table(src, t, key, _OBJECT_KEYS, required=("name", "mesh"))
    name = read_string(src, key_path(key, "name"), t["name"])
    vertices, faces, source = read_mesh(
        src, key_path(key, "mesh"), t["mesh"], limits.MAX_TRIANGLES - triangles_before
    )
    m = read_transform(src, key_path(key, "transform"), t.get("transform", {}))
    with np.errstate(over="ignore", invalid="ignore"):
        vertices = vertices @ m[:3, :3].T + m[:3, 3]
    problem = limits.placed_object_problem(vertices, camera.position)
    if problem:
        where = key_path(key, "transform") if "transform" in t else key_path(key, "mesh")
        raise src.error(where, f"the object's geometry {problem}")
    if np.linalg.det(m[:3, :3]) < 0:  # a mirroring transform turns the winding inside out
        faces = faces[:, ::-1]
    return SceneObject(
        name=name,
        vertices=np.ascontiguousarray(vertices, np.float64),
        faces=np.ascontiguousarray(faces, np.int64),
        material=_material(src, key_path(key, "material"), t.get("material", {})),
        casts_shadows=read_bool(src, key_path(key, "casts_shadows"), t.get("casts_shadows", True)),
        source=source,
    )


def _check_unique_names(src, objects) -> None:
    seen = {}
    for i, o in enumerate(objects):
        if o.name in seen:
            raise src.error(
                f"objects[{i}].name",
                f"got {o.name!r}, already the name of "
                f"objects[{seen[o.name]}]; object names must be unique",
            )
        seen[o.name] = i


def _material(src, key, value) -> Material:
    t = read_table(src, value, key, _MATERIAL_KEYS)
    return Material(
        albedo=read_colour(src, key_path(key, "albedo"), t.get("albedo", [0.8, 0.8, 0.8])),
        mirror=read_bool(src, key_path(key, "mirror"), t.get("mirror", False)),
        reflectance=read_number(src, key_path(key, "reflectance"), t.get("reflectance", 1.0), UNIT),
    )


# --- effects, scoring, reference -------------------------------------------------------


def _effects(src, value) -> tuple[str, ...]:
    names = read_strings(src, "effects", value)
    for i, e in enumerate(names):
        if e not in EFFECTS:
            raise src.error(f"effects[{i}]", f"got {e!r}; expected one of {', '.join(EFFECTS)}")
        if e in names[:i]:
            raise src.error(f"effects[{i}]", f"{e!r} is listed twice")
    return tuple(e for e in EFFECTS if e in names)


def _inferred_effects(lights, objects) -> tuple[str, ...]:
    """Effects implied by the scene when ``effects`` is omitted (scene-format.md)."""
    present = {
        Effect.HARD_SHADOWS: any(not light.is_area for light in lights),
        Effect.SOFT_SHADOWS: any(light.is_area for light in lights),
        Effect.PLANAR_REFLECTIONS: any(o.material.mirror for o in objects),
    }
    return tuple(e for e in EFFECTS if present[e])


def _scoring(src, value) -> Scoring:
    t = read_table(src, value, "scoring", _SCORING_KEYS)
    defaults = Scoring()
    return Scoring(
        edge_tolerance_px=_edge_tolerance(
            src, t.get("edge_tolerance_px", defaults.edge_tolerance_px)
        ),
        contact_distance=(
            read_length(src, "scoring.contact_distance", t["contact_distance"])
            if "contact_distance" in t
            else None
        ),
    )


def _edge_tolerance(src, value) -> float:
    x = read_number(src, "scoring.edge_tolerance_px", value, POSITIVE)
    if x > limits.MAX_EDGE_TOLERANCE_PX:
        raise src.error(
            "scoring.edge_tolerance_px",
            f"got {show(value)}; expected pixels in "
            f"(0, {limits.MAX_EDGE_TOLERANCE_PX:g}] (twice the longest image side; "
            "a wider tolerance covers every pixel anyway)",
        )
    return x


def _at_most(src, key, value: int, most: int) -> int:
    if value > most:
        raise src.error(
            key, f"got {value}; expected an integer > 0 and <= {most}, what a run can trace"
        )
    return value


def _reference(src, value) -> ReferenceSettings:
    t = read_table(src, value, "reference", _REFERENCE_KEYS)
    return ReferenceSettings(
        samples=(
            _at_most(
                src,
                "reference.samples",
                read_integer(src, "reference.samples", t["samples"], POSITIVE),
                limits.MAX_REFERENCE_SAMPLES,
            )
            if "samples" in t
            else None
        ),
        seed=_seed(src, t.get("seed", 0)),
        target_stderr=(
            read_number(src, "reference.target_stderr", t["target_stderr"], Interval(0.0, 1.0))
            if "target_stderr" in t
            else None
        ),
        mirror_bounces=_at_most(
            src,
            "reference.mirror_bounces",
            read_integer(src, "reference.mirror_bounces", t.get("mirror_bounces", 1), POSITIVE),
            limits.MAX_MIRROR_BOUNCES,
        ),
    )


def _seed(src, value) -> int:
    seed = read_integer(src, "reference.seed", value, NON_NEGATIVE)
    if seed > MAX_SEED:
        raise src.error("reference.seed", f"got {seed}; expected an integer >= 0 and <= 2^63 - 1")
    return seed
