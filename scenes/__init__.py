"""Scenes: the TOML scene format (docs: scene-format.md) and the in-memory :class:`Scene`.

Built-in scenes are the TOML files in ``scenes/builtin/``; :func:`resolve_scene` turns a
command-line target (a ``.toml`` path or a built-in name) into a loaded scene.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import SceneError, UserError

if TYPE_CHECKING:
    from .model import Scene

#: Names loaded on first use: the loader imports numpy and the mesh readers, and building a
#: scene's meshes imports trimesh (and through it scipy), which a verb that reads no scene
#: (``--help``, ``gate``, ``pareto``) never needs.
_LAZY = {"load_scene": ".loader", "parse_scene": ".loader", "Scene": ".model"}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Scene",
    "SceneError",
    "UserError",
    "builtin_scene_names",
    "load_builtin",
    "load_scene",
    "parse_scene",
    "resolve_scene",
]

BUILTIN_DIR = Path(__file__).resolve().parent / "builtin"


def builtin_scene_names() -> list[str]:
    """Names of the built-in scenes (the stems of ``scenes/builtin/*.toml``), sorted."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


#: The built-in suites' folder (``harness.run.suite`` reads them).
SUITE_DIR = Path(__file__).resolve().parent / "suites"


def builtin_suite_names() -> list[str]:
    """Names of the built-in suites (the stems of ``scenes/suites/*.toml``), sorted."""
    return sorted(p.stem for p in SUITE_DIR.glob("*.toml"))


def load_builtin(name: str) -> Scene:
    """Load the built-in scene ``name``.

    Built-in scenes are package data, so their mesh files may live anywhere in the package
    (``scenes/meshes/``, shared between scenes), not only next to the TOML file.

    Raises
    ------
    SceneError
        ``name`` is not a built-in scene (the message lists those that are).
    """
    names = builtin_scene_names()
    if name not in names:
        raise SceneError(
            name,
            "",
            "not a scene file (.toml) and not a built-in scene; "
            f"built-in scenes: {', '.join(names) or 'none installed'}",
        )
    from .loader import load_scene

    return load_scene(BUILTIN_DIR / f"{name}.toml", allow_outside=True)


def resolve_scene(target: str, *, allow_outside: bool = False) -> Scene:
    """Load ``target``: a path ending in ``.toml``, else the name of a built-in scene.

    Parameters
    ----------
    target : str
        A scene file path or a built-in scene name.
    allow_outside : bool
        Passed to :func:`load_scene` for scene files.

    Raises
    ------
    SceneError
        No such file, no such built-in scene, or the scene is malformed.
    """
    from .loader import load_scene

    path = Path(target)
    if path.suffix == ".toml":
        if not path.is_file():
            raise SceneError(target, "", "no such scene file")
        return load_scene(path, allow_outside=allow_outside)
    return load_builtin(target)
