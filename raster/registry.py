"""The technique registry: every technique, built-in or plugin, found by its entry point.

Techniques register through the entry-point group ``shadowproof.techniques`` (each entry
point names a :class:`~shadowproof.raster.technique.Technique` subclass); the built-in
ones are listed in shadowproof's own ``pyproject.toml`` like any plugin's. A name that two
entry points claim is an error naming both.

:func:`techniques` loads every technique's class (and so its module's GL imports);
:func:`declared` lists what each declares, the built-ins' from :mod:`.declarations` without
loading them, so that ``shadowproof techniques`` starts without GL.
"""

from __future__ import annotations

from importlib import metadata

from .declarations import BY_ENTRY_POINT
from .technique import Declaration, Technique, TechniqueError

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


def _load(ep: metadata.EntryPoint) -> type[Technique]:
    """The Technique subclass entry point ``ep`` names (its module imported).

    Raises
    ------
    TechniqueError
        It is not a Technique subclass, or its technique has another name than the entry point.
    """
    cls = ep.load()
    if not (isinstance(cls, type) and issubclass(cls, Technique)):
        raise TechniqueError(
            f"entry point {ep.name} = {_entry_point_source(ep)} is not a Technique subclass"
        )
    _check_name(ep, cls.name)
    return cls


def _check_name(ep: metadata.EntryPoint, name: str) -> None:
    if name != ep.name:
        raise TechniqueError(
            f"entry point {ep.name} = {_entry_point_source(ep)} names a technique called {name!r}"
        )


def _load_entry_points() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        register(_load(ep), _entry_point_source(ep))


def techniques() -> dict[str, type[Technique]]:
    """Every registered technique by name, sorted."""
    _load_entry_points()
    return dict(sorted(_REGISTRY.items()))


def declared() -> dict[str, Declaration]:
    """What every registered technique declares, by name, sorted: what :func:`techniques`
    holds, without importing the built-ins' modules.

    A built-in's declaration is its entry point's in :data:`.declarations.BY_ENTRY_POINT`;
    a plugin's is read from its class, which is loaded; a technique registered directly
    (:func:`register`) is listed as it is.

    Raises
    ------
    TechniqueError
        As :func:`techniques`: an entry point that names no Technique, or another name, or
        a name that two entry points claim (naming both).
    """
    found: dict[str, Declaration] = {}
    claimed: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        declaration = BY_ENTRY_POINT.get(ep.value)
        if declaration is None:
            declaration = _load(ep).declaration()
        _check_name(ep, declaration.name)
        first = claimed.setdefault(ep.name, ep)
        if first.value != ep.value:  # as register() refuses a second class of one name
            raise TechniqueError(
                f"technique {ep.name!r} is registered twice: by {_entry_point_source(first)} "
                f"and by {_entry_point_source(ep)}"
            )
        found[ep.name] = declaration
    for name, cls in _REGISTRY.items():
        found.setdefault(name, cls.declaration())
    return dict(sorted(found.items()))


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
