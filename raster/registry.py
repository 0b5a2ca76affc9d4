"""The technique registry: every technique, built-in or plugin, found by its entry point.

Techniques register through the entry-point group ``shadowproof.techniques`` (each entry
point names a :class:`~shadowproof.raster.technique.Technique` subclass); the built-in
ones are listed in shadowproof's own ``pyproject.toml`` like any plugin's. A name that two
entry points claim is an error naming both.
"""

from __future__ import annotations

from importlib import metadata

from .technique import Technique, TechniqueError

ENTRY_POINT_GROUP = "shadowproof.techniques"

_REGISTRY: dict[str, type[Technique]] = {}
_SOURCES: dict[str, str] = {}
_loaded = False


def register(cls: type[Technique], source: str | None = None) -> type[Technique]:
    """Make ``cls`` available by its ``name``; ``source`` says where it came from.

    Raises
    ------
    TechniqueError
        Another technique already has that name (the message names both sources).
    """
    source = source or f"{cls.__module__}:{cls.__qualname__}"
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise TechniqueError(
            f"technique {cls.name!r} is registered twice: by {_SOURCES[cls.name]} and by {source}"
        )
    _REGISTRY[cls.name], _SOURCES[cls.name] = cls, source
    return cls


def _entry_point_source(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return f"{ep.value} (distribution {dist.name})" if dist is not None else ep.value


def _load_entry_points() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        cls = ep.load()
        if not (isinstance(cls, type) and issubclass(cls, Technique)):
            raise TechniqueError(
                f"entry point {ep.name} = {_entry_point_source(ep)} is not a Technique subclass"
            )
        if cls.name != ep.name:
            raise TechniqueError(
                f"entry point {ep.name} = {_entry_point_source(ep)} names a "
                f"technique called {cls.name!r}"
            )
        register(cls, _entry_point_source(ep))


def techniques() -> dict[str, type[Technique]]:
    """Every registered technique by name, sorted."""
    _load_entry_points()
    return dict(sorted(_REGISTRY.items()))


def get(name: str) -> type[Technique]:
    available = techniques()
    if name not in available:
        raise TechniqueError(f"unknown technique {name!r}; available: {', '.join(available)}")
    return available[name]


def parse_spec(spec: str) -> tuple[str, dict]:
    """``"shadow_map:resolution=512,depth_bias=0.05"`` -> ``("shadow_map", {...})`` (raw strings).

    A value ``a|b|c`` is a list, which a sweep expands (as a list does in a suite file).
    """
    name, _, rest = spec.partition(":")
    params = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise TechniqueError(f"technique {name}: {item!r} is not key=value")
        value = value.strip()
        params[key.strip()] = [v.strip() for v in value.split("|")] if "|" in value else value
    return name.strip(), params
