"""Issue 10: a technique module that is not registered fails loudly, and a name registered
twice is an error naming both sources. Issue 27: the declarations the listing reads without
importing the techniques are those of their classes, and plugins are listed too."""

from __future__ import annotations

import ast
import importlib
from importlib import metadata

import pytest

from shadowproof.raster import declarations, registry
from shadowproof.raster.programs import SHADER_DIR
from shadowproof.raster.technique import Param, Technique, TechniqueError

RASTER_DIR = SHADER_DIR.parent


def _technique_classes() -> set[tuple[str, str]]:
    """``(module, class)`` of every Technique subclass defined in a ``raster/*.py`` module."""
    found = set()
    for path in sorted(RASTER_DIR.glob("*.py")):
        module_name = f"shadowproof.raster.{path.stem}"
        tree = ast.parse(path.read_text())
        if not any(isinstance(node, ast.ClassDef) for node in tree.body):
            continue
        module = importlib.import_module(module_name)
        for node in tree.body:
            if isinstance(node, ast.ClassDef):
                cls = getattr(module, node.name)
                if isinstance(cls, type) and issubclass(cls, Technique) and cls is not Technique:
                    found.add((module_name, node.name))
    return found


def test_every_technique_module_is_registered():
    defined = _technique_classes()
    registered = {(cls.__module__, cls.__qualname__) for cls in registry.techniques().values()}
    assert len(defined) == 8  # shadow_map, pcss, shadow_volume, planar_reflection, vsm, esm,
    # csm, lightmap
    missing = defined - registered
    assert not missing, (
        f"Technique subclasses without an entry point in the "
        f"{registry.ENTRY_POINT_GROUP!r} group of pyproject.toml: {missing}"
    )


def test_a_second_registration_of_a_name_names_both_sources():
    existing = registry.get("shadow_map")

    class Impostor(Technique):
        name = "shadow_map"

    with pytest.raises(
        TechniqueError,
        match=r"technique 'shadow_map' is registered twice: by "
        r"shadowproof\.raster\.shadow_map:ShadowMap .* and by plugin-x:Impostor",
    ):
        registry.register(Impostor, "plugin-x:Impostor")
    assert registry.get("shadow_map") is existing


def test_the_builtin_declarations_are_those_of_the_classes():
    """What ``shadowproof techniques`` lists without importing a technique module
    (:func:`registry.declared`) is what every loaded class declares; every built-in entry
    point has its declaration, so none is imported to be listed."""
    classes = registry.techniques()
    assert registry.declared() == {name: cls.declaration() for name, cls in classes.items()}
    builtin = {
        ep.value
        for ep in metadata.entry_points(group=registry.ENTRY_POINT_GROUP)
        if ep.value.startswith("shadowproof.raster.")
    }
    assert builtin == set(declarations.BY_ENTRY_POINT)
    for value, declared in declarations.BY_ENTRY_POINT.items():
        assert classes[declared.name].declaration() == declared, value


class OutsideTechnique(Technique):
    """A plugin's technique: it declares on its class, as the docs tell plugins to."""

    name = "outside_technique"
    effects = ("hard_shadows",)
    summary = "a plugin"
    params = (Param("size", int, 3, "a size"),)


def _with_entry_points(monkeypatch, *extra: metadata.EntryPoint) -> None:
    """The installed entry points of the group, and ``extra``."""
    installed = metadata.entry_points(group=registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(
        registry.metadata, "entry_points", lambda group: [*installed, *extra], raising=True
    )


def test_a_plugin_entry_point_is_listed_from_its_loaded_class(monkeypatch):
    plugin = metadata.EntryPoint(
        "outside_technique", f"{__name__}:OutsideTechnique", registry.ENTRY_POINT_GROUP
    )
    _with_entry_points(monkeypatch, plugin)
    declared = registry.declared()
    assert declared["outside_technique"] == OutsideTechnique.declaration()
    assert declared["shadow_map"] == declarations.SHADOW_MAP


class ImpostorShadowMap(Technique):
    name = "shadow_map"


@pytest.mark.parametrize(
    ("entry_point", "error"),
    [
        (
            metadata.EntryPoint(
                "shadow_map", f"{__name__}:ImpostorShadowMap", registry.ENTRY_POINT_GROUP
            ),
            r"technique 'shadow_map' is registered twice: by shadowproof\.raster\.shadow_map:"
            rf"ShadowMap .* and by {__name__}:ImpostorShadowMap",
        ),
        (
            metadata.EntryPoint(
                "other_name", f"{__name__}:OutsideTechnique", registry.ENTRY_POINT_GROUP
            ),
            r"entry point other_name = .* names a technique called 'outside_technique'",
        ),
    ],
    ids=["twice", "misnamed"],
)
def test_the_listing_refuses_what_loading_refuses(monkeypatch, entry_point, error):
    _with_entry_points(monkeypatch, entry_point)
    with pytest.raises(TechniqueError, match=error):
        registry.declared()
