"""The real-time techniques in moderngl: one module per technique, registered by name
(:mod:`.registry`, entry-point group ``shadowproof.techniques``), the GPU scene and the
timed passes they share (:mod:`.gpu_scene`), the headless context (:mod:`.context`) and
the raw GL calls moderngl lacks (:mod:`.gl_raw`).

The names most callers want are importable from here, each loaded on first use (so
importing the package does not import moderngl).
"""

from __future__ import annotations

import importlib

#: Public name -> the module that defines it.
_EXPORTS = {
    "Declaration": "shadowproof.raster.technique",
    "Technique": "shadowproof.raster.technique",
    "TechniqueResult": "shadowproof.raster.technique",
    "Param": "shadowproof.raster.technique",
    "techniques": "shadowproof.raster.registry",
    "get": "shadowproof.raster.registry",
    "parse_spec": "shadowproof.raster.registry",
    "register": "shadowproof.raster.registry",
    "get_context": "shadowproof.raster.context",
    "GPUScene": "shadowproof.raster.gpu_scene",
    "timed": "shadowproof.raster.gpu_scene",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
