"""Issue 10: a technique module that is not registered fails loudly, and a name registered
twice is an error naming both sources."""

from __future__ import annotations

import ast
import importlib

import pytest

from shadowproof.raster import registry
from shadowproof.raster.programs import SHADER_DIR
from shadowproof.raster.technique import Technique, TechniqueError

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
