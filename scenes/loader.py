"""Read a scene TOML file (scene-format.md, version 1) into a :class:`~scenes.model.Scene`.

Validation is strict and total: every key at every depth is checked against the tables
below, and anything the format does not define is a :class:`SceneError` naming the file,
the key path (``lights[1].cone_half_angle``), the bad value and what would be valid.
Geometry comes out in world space, float64, with each object's transform applied.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import limits
from .errors import SceneError
from .limits import MAX_COORDINATE, MIN_LENGTH
from .model import (
    EFFECTS,
    Animation,
    Camera,
    Channel,
    Effect,
    Keyframe,
    Light,
    Material,
    ReferenceSettings,
    Scene,
    SceneObject,
    Scoring,
)
from .primitives import ParameterError, build_primitive, primitive_triangle_count

#: Largest accepted image side, in pixels. 16384 is the texture limit of current GPUs,
#: so a raster technique could not render a larger frame in one pass; it also caps a frame
#: at 16384 x 16384 pixels (about 2.7e8 rays for the reference).
MAX_RESOLUTION_SIDE = 16384
#: Sine of the angle below which two vectors count as parallel (camera up vs. view
#: direction, rect light edges). 1e-6 rad is far below anything a person means on purpose,
#: while leaving a cross product whose normalisation keeps ~10 significant digits.
PARALLEL_SINE = 1e-6
#: A transform matrix whose 3x3 part has a larger condition number is treated as singular:
#: beyond 1e12 float64 keeps under four significant digits of the inverse.
MAX_TRANSFORM_CONDITION = 1e12
#: A triangle is degenerate (dropped) when its height over its longest edge is at most
#: this: 1e-12 is a few thousand float64 ULPs, so only triangles that are flat to rounding
#: error go, never a thin sliver someone modelled.
DEGENERATE_HEIGHT_SHARE = 1e-12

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
_TRANSFORM_KEYS = ("matrix", "scale", "rotate", "translate")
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


@dataclass(frozen=True)
class _Interval:
    """A range of valid numbers, printed the way the error messages need it."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = True
    high_open: bool = True

    def __contains__(self, x) -> bool:
        above = x > self.low if self.low_open else x >= self.low
        below = x < self.high if self.high_open else x <= self.high
        return above and below

    def __str__(self) -> str:
        if self.high == math.inf:
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        return (
            f"in {'(' if self.low_open else '['}{self.low:g}, "
            f"{self.high:g}{')' if self.high_open else ']'}"
        )


_POSITIVE = _Interval(0.0)
_NON_NEGATIVE = _Interval(0.0, low_open=False)
#: Largest seed: seeds are hashed as 64-bit integers (and TOML integers are signed 64-bit).
MAX_SEED = 2**63 - 1
_UNIT = _Interval(0.0, 1.0, low_open=False, high_open=False)


@dataclass(frozen=True)
class _Source:
    """Where the data came from: the file named in messages and the folder meshes live in."""

    file: str
    folder: Path
    allow_outside: bool

    def error(self, key: str, message: str) -> SceneError:
        return SceneError(self.file, key, message)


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
    src = _Source(
        file=str(path) if path is not None else "<scene>",
        folder=resolved.parent if resolved else Path.cwd().resolve(),
        allow_outside=allow_outside,
    )
    top = _table(src, data, "", _TOP_KEYS, required=("name", "camera", "lights", "objects"))
    name = _string(src, "name", top["name"])
    if not SCENE_NAME_PATTERN.fullmatch(name):
        raise src.error(
            "name",
            f"got {_show(name)}; expected an identifier of lower-case "
            "letters, digits, '_' and '-' ([a-z0-9_-]+)",
        )
    if len(name) > limits.MAX_NAME_LENGTH:
        raise src.error(
            "name",
            f"got {_show(name)} ({len(name)} characters); expected at most "
            f"{limits.MAX_NAME_LENGTH} (the name is a folder of the run's output)",
        )
    camera = _camera(src, top["camera"])
    lights = tuple(
        _light(src, key, t)
        for key, t in _array_of_tables(src, "lights", top["lights"], "light", limits.MAX_LIGHTS)
    )
    objects, triangles = [], 0
    for key, t in _array_of_tables(src, "objects", top["objects"], "object", limits.MAX_OBJECTS):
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
        description=_string(src, "description", top.get("description", ""), empty_ok=True),
        tags=tuple(_string_array(src, "tags", top.get("tags", []))),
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


# --- generic readers -------------------------------------------------------------------


def _key(parent: str, child) -> str:
    """Key path of ``child`` inside ``parent``: ``a.b`` for a key, ``a[3]`` for an index."""
    if isinstance(child, int):
        return f"{parent}[{child}]"
    return f"{parent}.{child}" if parent else child


def _show(value) -> str:
    """The bad value, short enough for a one-line message."""
    if isinstance(value, dict):
        return "a table"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _table(src, value, key, allowed, required=(), what="") -> dict:
    """Check that ``value`` is a table holding only ``allowed`` keys and all ``required`` ones."""
    if not isinstance(value, dict):
        raise src.error(key or "(top level)", f"got {_show(value)}; expected a table")
    for k in value:
        if k not in allowed:
            close = difflib.get_close_matches(k, allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise src.error(
                _key(key, k), f"unknown key{hint}; valid keys{what}: {', '.join(allowed)}"
            )
    for k in required:
        if k not in value:
            raise src.error(_key(key, k), f"missing required key{what}")
    return value


def _array_of_tables(src, key, value, what, most: int):
    """Yield ``(key path, table)`` for each element of an array of 1 to ``most`` tables."""
    if not isinstance(value, list):
        raise src.error(
            key, f"got {_show(value)}; expected an array of tables ([[{key}]] sections)"
        )
    if not value:
        raise src.error(key, f"expected at least one {what}")
    if len(value) > most:
        raise src.error(key, f"got {len(value)} {what}s; a scene may have at most {most}")
    for i, t in enumerate(value):
        if not isinstance(t, dict):
            raise src.error(_key(key, i), f"got {_show(t)}; expected a table")
        yield _key(key, i), t


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_finite(value) -> bool:
    """A number that is finite as a float64 (a TOML integer may be too large for one)."""
    try:
        return _is_number(value) and math.isfinite(value)
    except OverflowError:
        return False


def _number(src, key, value, interval: _Interval | None = None) -> float:
    """A finite number (not a bool), optionally inside ``interval``."""
    if not _is_finite(value) or (interval and value not in interval):
        expected = f"a finite number {interval}" if interval else "a finite number"
        raise src.error(key, f"got {_show(value)}; expected {expected}")
    return float(value)


def _integer(src, key, value, interval: _Interval) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value not in interval:
        raise src.error(key, f"got {_show(value)}; expected an integer {interval}")
    return value


def _seed(src, value) -> int:
    seed = _integer(src, "reference.seed", value, _NON_NEGATIVE)
    if seed > MAX_SEED:
        raise src.error("reference.seed", f"got {seed}; expected an integer >= 0 and <= 2^63 - 1")
    return seed


def _bool(src, key, value) -> bool:
    if not isinstance(value, bool):
        raise src.error(key, f"got {_show(value)}; expected true or false")
    return value


def _string(src, key, value, empty_ok=False) -> str:
    if not isinstance(value, str) or not (value or empty_ok):
        raise src.error(
            key, f"got {_show(value)}; expected a {'' if empty_ok else 'non-empty '}string"
        )
    return value


def _string_array(src, key, value) -> list[str]:
    if not isinstance(value, list):
        raise src.error(key, f"got {_show(value)}; expected an array of strings")
    return [_string(src, _key(key, i), s) for i, s in enumerate(value)]


def _numbers(src, key, value, n: int, interval: _Interval | None = None) -> np.ndarray:
    """An array of ``n`` finite numbers, as float64."""
    ok = (
        isinstance(value, list)
        and len(value) == n
        and all(_is_finite(x) and (not interval or x in interval) for x in value)
    )
    if not ok:
        each = f" {interval}" if interval else ""
        raise src.error(key, f"got {_show(value)}; expected an array of {n} finite numbers{each}")
    return np.array(value, dtype=np.float64)


def _vec3(src, key, value) -> np.ndarray:
    """Three finite numbers, each within +-MAX_COORDINATE (positions, offsets, vectors)."""
    v = _numbers(src, key, value, 3)
    if np.max(np.abs(v)) > MAX_COORDINATE:
        raise src.error(
            key,
            f"got {_show(value)}; each component must be in "
            f"[-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] (float32 products of "
            "larger coordinates overflow)",
        )
    return v


def _length(src, key, value) -> float:
    """A finite number > 0 within [MIN_LENGTH, MAX_COORDINATE] scene units."""
    x = _number(src, key, value, _POSITIVE)
    if not MIN_LENGTH <= x <= MAX_COORDINATE:
        raise src.error(
            key,
            f"got {_show(value)}; expected a length in "
            f"[{MIN_LENGTH:g}, {MAX_COORDINATE:g}] scene units (beyond, float32 "
            "squares of it underflow or overflow)",
        )
    return x


def _colour(src, key, value) -> np.ndarray:
    return _numbers(src, key, value, 3, _UNIT)


def _nonzero_vec3(src, key, value) -> np.ndarray:
    v = _vec3(src, key, value)
    if not np.any(v):
        raise src.error(key, f"got {_show(value)}; expected a non-zero vector")
    if limits.robust_norm(v) < MIN_LENGTH:
        raise src.error(
            key,
            f"got {_show(value)}; expected a vector of length at least "
            f"{MIN_LENGTH:g} (shorter ones normalise to NaN in float arithmetic)",
        )
    return v


def _direction(src, key, value) -> np.ndarray:
    """A non-zero vec3, normalised to unit length."""
    v = _nonzero_vec3(src, key, value)
    return v / np.linalg.norm(v)


def _parallel(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether ``a`` and ``b`` (non-zero) are parallel to within :data:`PARALLEL_SINE`."""
    sine = np.linalg.norm(np.cross(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return bool(sine < PARALLEL_SINE)


# --- camera ----------------------------------------------------------------------------


def _camera(src, value) -> Camera:
    t = _table(src, value, "camera", _CAMERA_KEYS, required=("position", "target", "up"))
    position = _vec3(src, "camera.position", t["position"])
    target = _vec3(src, "camera.target", t["target"])
    up = _nonzero_vec3(src, "camera.up", t["up"])
    if np.array_equal(position, target):
        raise src.error(
            "camera.target",
            f"got {_show(t['target'])}, equal to camera.position; "
            "the camera needs a view direction",
        )
    if limits.robust_norm(target - position) < MIN_LENGTH:
        raise src.error(
            "camera.target",
            f"got {_show(t['target'])}, within {MIN_LENGTH:g} of "
            "camera.position; the view direction would normalise to NaN",
        )
    if _parallel(target - position, up):
        raise src.error(
            "camera.up",
            f"got {_show(t['up'])}, parallel to target - position "
            f"{(target - position).tolist()}; pick an up vector across the view "
            "direction",
        )
    near = _length(src, "camera.near", t.get("near", 0.05))
    far = _number(src, "camera.far", t.get("far", 1000.0), _POSITIVE)
    if not near < far:
        raise src.error("camera.far", f"got {far:g} with near = {near:g}; expected 0 < near < far")
    far = _length(src, "camera.far", far)
    fov_y = _number(src, "camera.fov_y", t.get("fov_y", 45.0), _Interval(0.0, 180.0))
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
        raise src.error(key, f"got {_show(value)}; expected [width, height], two integers > 0")
    if max(value) > MAX_RESOLUTION_SIDE:
        raise src.error(
            key,
            f"got {_show(value)}: too large; each side must be at most "
            f"{MAX_RESOLUTION_SIDE} pixels",
        )
    if value[0] * value[1] > limits.MAX_PIXELS:
        raise src.error(
            key,
            f"got {_show(value)}: {value[0] * value[1]} pixels; a frame may "
            f"have at most {limits.MAX_PIXELS} (4096 x 4096), what a run can "
            "hold in memory",
        )
    return int(value[0]), int(value[1])


# --- animation (version 1.1) -----------------------------------------------------------


def _animation(src, value, camera: Camera, lights) -> Animation:
    """The ``[animation]`` table: frame count, camera and light keyframes, every frame's
    camera checked as ``[camera]`` is (a view direction, not parallel to ``up``)."""
    t = _table(src, value, "animation", _ANIMATION_KEYS, required=("frames",))
    frames = _integer(src, "animation.frames", t["frames"], _Interval(0.0))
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
    camera_keys = {"position": [], "target": []}
    if "camera" in t:
        seen = {}
        for key, k in _array_of_tables(
            src, "animation.camera", t["camera"], "camera keyframe", frames
        ):
            _table(src, k, key, _CAMERA_KEYFRAME_KEYS, required=("frame",))
            frame = _keyframe_frame(src, key, k, frames, seen, "camera keyframe")
            if "position" not in k and "target" not in k:
                raise src.error(key, "expected position or target (or both) in a camera keyframe")
            for name in ("position", "target"):
                if name in k:
                    camera_keys[name].append(Keyframe(frame, _vec3(src, _key(key, name), k[name])))
        first = min(seen)
        if first != 0:
            raise src.error(
                f"animation.camera[{seen[first]}].frame",
                f"the first camera keyframe is at frame {first}; expected one at frame 0",
            )
    light_keys = {}
    if "lights" in t:
        seen = {}
        for key, k in _array_of_tables(
            src, "animation.lights", t["lights"], "light keyframe", frames * len(lights)
        ):
            _table(src, k, key, _LIGHT_KEYFRAME_KEYS, required=("light", "frame"))
            index = k["light"]
            if (
                isinstance(index, bool)
                or not isinstance(index, int)
                or not 0 <= index < len(lights)
            ):
                raise src.error(
                    _key(key, "light"),
                    f"got {_show(index)}; expected the index "
                    f"of a light in [[lights]], 0 to {len(lights) - 1}",
                )
            light = lights[index]
            frame = _keyframe_frame(
                src, key, k, frames, seen.setdefault(index, {}), f"keyframe of light {index}"
            )
            allowed = _ANIMATED_LIGHT_KEYS.get(light.type, ())
            for name in ("position", "direction"):
                if name in k and name not in allowed:
                    valid = " or ".join(allowed) or "nothing (area lights do not animate)"
                    raise src.error(
                        _key(key, name),
                        f"light {index} is a {light.type} light; its keyframes animate {valid}",
                    )
            if not any(name in k for name in allowed):
                raise src.error(
                    key, f"expected {' or '.join(allowed)} for light {index} (a {light.type} light)"
                )
            for name in allowed:
                if name in k:
                    read = _direction if name == "direction" else _vec3
                    light_keys.setdefault((index, name), []).append(
                        (key, Keyframe(frame, read(src, _key(key, name), k[name])))
                    )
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


def _keyframe_frame(src, key, k, frames: int, seen: dict, what: str) -> int:
    """A keyframe's ``frame``: in ``0..frames-1`` and not already keyed (``seen``: frame ->
    the index of the keyframe that has it)."""
    frame_key = _key(key, "frame")
    frame = k["frame"]
    if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < frames:
        raise src.error(
            frame_key,
            f"got {_show(frame)}; expected a frame in 0..{frames - 1} "
            f"(animation.frames = {frames})",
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
                    _key(key, "direction"),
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
    "position": _vec3,
    "direction": _direction,
    "normal": _direction,
    "u": _nonzero_vec3,
    "v": _nonzero_vec3,
    "cone_half_angle": lambda src, key, x: _number(src, key, x, _Interval(0.0, 90.0)),
    "radius": _length,
}


def _light(src, key, t) -> Light:
    kind = _choice(src, _key(key, "type"), t, "type", _LIGHT_KEYS)
    specific, what = _LIGHT_KEYS[kind], f" for a {kind} light"
    if kind == "area":
        shape = _choice(src, _key(key, "shape"), t, "shape", _AREA_SHAPE_KEYS)
        specific, what = specific + _AREA_SHAPE_KEYS[shape], f" for a {shape} area light"
    _table(src, t, key, _LIGHT_COMMON_KEYS + specific, required=specific, what=what)
    fields = {k: _LIGHT_READERS[k](src, _key(key, k), t[k]) for k in specific if k != "shape"}
    if kind == "area" and t["shape"] == "rect" and _parallel(fields["u"], fields["v"]):
        raise src.error(
            _key(key, "v"),
            f"got {_show(t['v'])}, parallel to u = {_show(t['u'])}; "
            "a rect light needs two independent edge vectors",
        )
    return Light(
        type=kind,
        intensity=_intensity(src, _key(key, "intensity"), t.get("intensity", 1.0)),
        name=_string(src, _key(key, "name"), t["name"]) if "name" in t else None,
        shape=t.get("shape"),
        **fields,
    )


def _intensity(src, key, value) -> float:
    x = _number(src, key, value, _NON_NEGATIVE)
    if x > MAX_COORDINATE:
        raise src.error(
            key, f"got {_show(value)}; expected an intensity in [0, {MAX_COORDINATE:g}]"
        )
    return x


def _choice(src, key, table, name, options) -> str:
    """The value of ``table[name]``, which must be one of ``options``."""
    valid = ", ".join(map(repr, options))
    if name not in table:
        raise src.error(key, f"missing required key; expected one of {valid}")
    if not isinstance(table[name], str) or table[name] not in options:
        raise src.error(key, f"got {_show(table[name])}; expected one of {valid}")
    return table[name]


# --- objects ---------------------------------------------------------------------------


def _object(src, key, t, camera: Camera, triangles_before: int) -> SceneObject:
    """One object in world space; ``triangles_before`` is what earlier objects hold."""
    _table(src, t, key, _OBJECT_KEYS, required=("name", "mesh"))
    name = _string(src, _key(key, "name"), t["name"])
    vertices, faces, source = _mesh(
        src, _key(key, "mesh"), t["mesh"], limits.MAX_TRIANGLES - triangles_before
    )
    m = _transform(src, _key(key, "transform"), t.get("transform", {}))
    with np.errstate(over="ignore", invalid="ignore"):
        vertices = vertices @ m[:3, :3].T + m[:3, 3]
    problem = limits.placed_object_problem(vertices, camera.position)
    if problem:
        where = _key(key, "transform") if "transform" in t else _key(key, "mesh")
        raise src.error(where, f"the object's geometry {problem}")
    if np.linalg.det(m[:3, :3]) < 0:  # a mirroring transform turns the winding inside out
        faces = faces[:, ::-1]
    return SceneObject(
        name=name,
        vertices=np.ascontiguousarray(vertices, np.float64),
        faces=np.ascontiguousarray(faces, np.int64),
        material=_material(src, _key(key, "material"), t.get("material", {})),
        casts_shadows=_bool(src, _key(key, "casts_shadows"), t.get("casts_shadows", True)),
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
    t = _table(src, value, key, _MATERIAL_KEYS)
    return Material(
        albedo=_colour(src, _key(key, "albedo"), t.get("albedo", [0.8, 0.8, 0.8])),
        mirror=_bool(src, _key(key, "mirror"), t.get("mirror", False)),
        reflectance=_number(src, _key(key, "reflectance"), t.get("reflectance", 1.0), _UNIT),
    )


def _mesh(src, key, value, budget: int) -> tuple[np.ndarray, np.ndarray, str]:
    """Local-frame geometry of one ``mesh`` table, and a label for messages.

    ``budget`` is how many triangles the scene may still add (of MAX_TRIANGLES); a mesh
    over it is refused before it is built or read.
    """
    if not isinstance(value, dict):
        raise src.error(key, f"got {_show(value)}; expected a table")
    if ("primitive" in value) == ("file" in value):
        raise src.error(key, "expected exactly one of 'primitive' or 'file'")
    if "file" in value:
        _table(src, value, key, ("file",), what=" for a mesh file")
        file_key = _key(key, "file")
        return (
            *_mesh_file(src, file_key, _string(src, file_key, value["file"]), budget),
            value["file"],
        )
    name = value["primitive"]
    params = {k: v for k, v in value.items() if k != "primitive"}
    try:
        count = primitive_triangle_count(name, params)
        if count > budget:
            raise src.error(
                key,
                f"{name} with {_show_params(params)} has {count} triangles; {_over_budget(budget)}",
            )
        vertices, faces = build_primitive(name, params)
    except ParameterError as exc:
        raise src.error(_key(key, exc.parameter), str(exc)) from None
    return vertices, faces, name


def _show_params(params: dict) -> str:
    return ", ".join(f"{k} = {_show(v)}" for k, v in params.items()) or "its defaults"


def _over_budget(budget: int) -> str:
    used = limits.MAX_TRIANGLES - budget
    return (
        f"a scene may hold at most {limits.MAX_TRIANGLES} triangles (MAX_TRIANGLES, what "
        f"a run can hold in memory) and the objects before it hold {used}"
    )


def _inside_path(src, key, name: str, base: Path, label: str = "") -> Path:
    """``name`` resolved against ``base``; refused outside the scene's folder (unless allowed).

    ``label`` starts every message (``"'a.obj': mtllib "`` for a material library).
    """
    if "\0" in name:
        raise src.error(key, f"{label}{_show(name)} contains a NUL byte; expected a file path")
    try:
        path = (base / name).resolve()
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop (Python < 3.13)
        raise src.error(
            key,
            f"{label}{_show(name)}: cannot resolve the path: "
            f"{getattr(exc, 'strerror', None) or exc}",
        ) from None
    if not src.allow_outside and not path.is_relative_to(src.folder):
        raise src.error(
            key,
            f"{label}{name!r} resolves to {path}, outside the scene's folder "
            f"{src.folder}; move the mesh next to the scene, or allow it "
            "explicitly (--allow-outside-paths)",
        )
    return path


def _mesh_file(src, key, name: str, budget: int) -> tuple[np.ndarray, np.ndarray]:
    path = _inside_path(src, key, name, src.folder)
    try:
        if not path.is_file():
            raise src.error(key, f"{name!r}: no such file ({path})")
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(limits.MAX_MESH_FILE_BYTES + 1 if path.suffix.lower() == ".obj" else 1)
    except OSError as exc:
        raise src.error(key, f"{name!r}: cannot read {path}: {exc.strerror or exc}") from None
    if size > limits.MAX_MESH_FILE_BYTES:
        raise src.error(
            key,
            f"{name!r} is {size} bytes; a mesh file may be at most "
            f"{limits.MAX_MESH_FILE_BYTES} bytes (128 MiB, about MAX_TRIANGLES "
            "triangles of OBJ text)",
        )
    if path.suffix.lower() == ".obj":
        _check_material_libraries(src, key, name, path, head)
    import trimesh  # deferred: only scenes that name mesh files pay for the import

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 -- trimesh's parsers raise any type on bad input
        raise src.error(
            key, f"{name!r}: cannot read {path} as a mesh: {type(exc).__name__}: {exc}"
        ) from None
    faces = getattr(mesh, "faces", None)  # None: trimesh found only points
    if faces is None or len(faces) == 0:
        raise src.error(
            key,
            f"{name!r} contains no triangles; expected a triangle mesh "
            "(OBJ, PLY, STL, OFF, GLB/glTF)",
        )
    if len(faces) > budget:
        raise src.error(key, f"{name!r} has {len(faces)} triangles; {_over_budget(budget)}")
    if len(mesh.vertices) > 3 * limits.MAX_TRIANGLES:
        raise src.error(
            key,
            f"{name!r} has {len(mesh.vertices)} vertices; a mesh may have at "
            f"most {3 * limits.MAX_TRIANGLES} (3 per triangle of MAX_TRIANGLES)",
        )
    vertices = np.asarray(mesh.vertices, np.float64)
    return _clean_mesh(src, key, name, vertices, np.asarray(faces, np.int64))


#: An OBJ statement naming a material library: ``mtllib a.mtl b.mtl``.
_MTLLIB = re.compile(rb"^[ \t]*mtllib[ \t]+(.+?)[ \t]*$", re.MULTILINE)


def _check_material_libraries(src, key, name, path: Path, text: bytes) -> None:
    """Refuse an OBJ whose ``mtllib`` names a file outside the scene's folder.

    The mesh reader would open it (relative to the OBJ's own folder), so it is an outside
    path like any other.
    """
    for match in _MTLLIB.finditer(text):
        library = match.group(1).decode("utf-8", "replace")
        _inside_path(src, key, library, path.parent, label=f"{name!r}: mtllib ")


def _clean_mesh(src, key, name, vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Validate a loaded mesh, drop degenerate triangles and unused vertices.

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (M, 3) int64

    Returns
    -------
    vertices : (N', 3) float64
        Only the vertices some kept triangle uses.
    faces : (M', 3) int64
        The non-degenerate triangles, re-indexed.
    """
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise src.error(
            key,
            f"{name!r}: vertex {i} is {vertices[i].tolist()}; every vertex "
            f"must be finite ({int(bad.sum())} of {len(vertices)} are not)",
        )
    big = (np.abs(vertices) > MAX_COORDINATE).any(axis=1)
    if big.any():
        i = int(np.flatnonzero(big)[0])
        raise src.error(
            key,
            f"{name!r}: vertex {i} is {vertices[i].tolist()}; every "
            f"coordinate must be in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] "
            f"({int(big.sum())} of {len(vertices)} vertices are not)",
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise src.error(
            key,
            f"{name!r}: a face indexes vertex {int(faces.max())} of "
            f"{len(vertices)}; face indices must be in range",
        )
    keep = ~_degenerate(vertices[faces])
    if not keep.any():
        raise src.error(
            key,
            f"{name!r}: all {len(faces)} triangles are degenerate "
            "(zero area); expected a mesh with some area",
        )
    used, faces = np.unique(faces[keep], return_inverse=True)
    return vertices[used], faces.reshape(-1, 3).astype(np.int64)


def _degenerate(triangles: np.ndarray) -> np.ndarray:
    """Which of ``triangles`` (T, 3, 3) have zero area to rounding error, (T,) bool."""
    edges = triangles[:, [1, 2, 0]] - triangles  # (T, 3, 3)
    longest = np.linalg.norm(edges, axis=2).max(axis=1)
    twice_area = np.linalg.norm(np.cross(edges[:, 0], edges[:, 1]), axis=1)  # longest * height
    return twice_area <= DEGENERATE_HEIGHT_SHARE * longest**2


# --- transforms ------------------------------------------------------------------------


def _transform(src, key, value) -> np.ndarray:
    """The object's 4x4 float64 matrix: ``matrix``, or ``translate * rotate_n..1 * scale``."""
    t = _table(src, value, key, _TRANSFORM_KEYS)
    if "matrix" in t:
        if len(t) > 1:
            others = ", ".join(k for k in t if k != "matrix")
            raise src.error(
                _key(key, "matrix"),
                f"given together with {others}; use either "
                "matrix alone or any of scale / rotate / translate",
            )
        return _matrix(src, _key(key, "matrix"), t["matrix"])
    m = _scale(src, _key(key, "scale"), t.get("scale", 1.0))
    for rotation in _rotations(src, _key(key, "rotate"), t.get("rotate", [])):
        m = rotation @ m
    translate = np.eye(4)
    translate[:3, 3] = _vec3(src, _key(key, "translate"), t.get("translate", [0.0, 0.0, 0.0]))
    return translate @ m


def _matrix(src, key, value) -> np.ndarray:
    ok = (
        isinstance(value, list)
        and len(value) == 4
        and all(
            isinstance(row, list) and len(row) == 4 and all(_is_finite(x) for x in row)
            for row in value
        )
    )
    if not ok:
        raise src.error(key, f"got {_show(value)}; expected 4 rows of 4 finite numbers (row-major)")
    m = np.array(value, dtype=np.float64)
    if np.max(np.abs(m)) > MAX_COORDINATE:
        raise src.error(
            key,
            f"got {_show(value)}; every entry must be in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}]",
        )
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise src.error(
            key, f"last row is {m[3].tolist()}; expected [0, 0, 0, 1] (an affine transform)"
        )
    if np.linalg.cond(m[:3, :3]) > MAX_TRANSFORM_CONDITION:
        raise src.error(key, f"got {_show(value)}; the matrix is singular (not invertible)")
    return m


def _scale(src, key, value) -> np.ndarray:
    if _is_number(value):
        factors = np.full(3, _number(src, key, value))
    elif isinstance(value, list):
        factors = _vec3(src, key, value)
    else:
        raise src.error(key, f"got {_show(value)}; expected a number or an array of 3 numbers")
    if not np.all(factors):
        raise src.error(key, f"got {_show(value)}; scale factors must be non-zero")
    size = np.abs(factors)
    if size.min() < limits.MIN_SCALE_FACTOR or size.max() > limits.MAX_SCALE_FACTOR:
        raise src.error(
            key,
            f"got {_show(value)}; each scale factor's magnitude must be in "
            f"[{limits.MIN_SCALE_FACTOR:g}, {limits.MAX_SCALE_FACTOR:g}]",
        )
    return np.diag([*factors, 1.0])


def _rotations(src, key, value):
    """Yield one 4x4 rotation per ``[axis_x, axis_y, axis_z, degrees]`` entry, in order."""
    if not isinstance(value, list):
        raise src.error(
            key,
            f"got {_show(value)}; expected an array of [axis_x, axis_y, axis_z, degrees] arrays",
        )
    for i, entry in enumerate(value):
        k = _key(key, i)
        axis_angle = _numbers(src, k, entry, 4)
        axis = axis_angle[:3]
        if not np.any(axis):
            raise src.error(k, f"got {_show(entry)}; the rotation axis must be non-zero")
        if limits.robust_norm(axis) < MIN_LENGTH or np.max(np.abs(axis)) > MAX_COORDINATE:
            raise src.error(
                k,
                f"got {_show(entry)}; the rotation axis must have a length in "
                f"[{MIN_LENGTH:g}, {MAX_COORDINATE:g}]",
            )
        yield _axis_angle_matrix(axis / np.linalg.norm(axis), math.radians(axis_angle[3]))


def _axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Right-handed rotation by ``angle`` radians about unit ``axis``, as a 4x4 matrix."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    cross = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    m = np.eye(4)
    m[:3, :3] = c * np.eye(3) + s * cross + (1.0 - c) * np.outer(axis, axis)
    return m


# --- effects, scoring, reference -------------------------------------------------------


def _effects(src, value) -> tuple[str, ...]:
    names = _string_array(src, "effects", value)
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
    t = _table(src, value, "scoring", _SCORING_KEYS)
    defaults = Scoring()
    return Scoring(
        edge_tolerance_px=_edge_tolerance(
            src, t.get("edge_tolerance_px", defaults.edge_tolerance_px)
        ),
        contact_distance=(
            _length(src, "scoring.contact_distance", t["contact_distance"])
            if "contact_distance" in t
            else None
        ),
    )


def _edge_tolerance(src, value) -> float:
    x = _number(src, "scoring.edge_tolerance_px", value, _POSITIVE)
    if x > limits.MAX_EDGE_TOLERANCE_PX:
        raise src.error(
            "scoring.edge_tolerance_px",
            f"got {_show(value)}; expected pixels in "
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
    t = _table(src, value, "reference", _REFERENCE_KEYS)
    return ReferenceSettings(
        samples=(
            _at_most(
                src,
                "reference.samples",
                _integer(src, "reference.samples", t["samples"], _POSITIVE),
                limits.MAX_REFERENCE_SAMPLES,
            )
            if "samples" in t
            else None
        ),
        seed=_seed(src, t.get("seed", 0)),
        target_stderr=(
            _number(src, "reference.target_stderr", t["target_stderr"], _Interval(0.0, 1.0))
            if "target_stderr" in t
            else None
        ),
        mirror_bounces=_at_most(
            src,
            "reference.mirror_bounces",
            _integer(src, "reference.mirror_bounces", t.get("mirror_bounces", 1), _POSITIVE),
            limits.MAX_MIRROR_BOUNCES,
        ),
    )
