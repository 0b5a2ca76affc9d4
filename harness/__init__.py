"""The harness: scoring, run records, comparing runs, running cases, analyses, other
renderers and the CLI, one sub-package each (see each package's docstring).

The names most callers want are importable from here; each is loaded on first use, so
``import shadowproof.harness`` (and ``shadowproof --help``) costs nothing:

>>> from shadowproof.harness import make_plan, run_plan  # doctest: +SKIP
>>> results = run_plan(make_plan(["contact_box"], ["shadow_map"]), "out/")  # doctest: +SKIP

(``run_plan`` is :func:`harness.run.runner.run`: ``harness.run`` is the sub-package.)
"""

from __future__ import annotations

import importlib

#: Public name -> the module that defines it (and the name there, where it differs).
_EXPORTS = {
    "make_plan": "shadowproof.harness.run.suite",
    "run_plan": ("shadowproof.harness.run.runner", "run"),
    "TechniqueConfig": "shadowproof.harness.records.results",
    "read_results": "shadowproof.harness.records.results",
    "write_results": "shadowproof.harness.records.results",
    "score_hard": "shadowproof.harness.scoring.scorers",
    "score_hard_shadows": "shadowproof.harness.scoring.metrics",
    "HardShadowInputs": "shadowproof.harness.scoring.masks",
    "ErrorClass": "shadowproof.harness.scoring.error_classes",
    "compare": "shadowproof.harness.compare.gate",
    "pareto_fronts": "shadowproof.harness.compare.pareto",
    "export_scene": "shadowproof.harness.interop.export",
    "score_external": "shadowproof.harness.interop.external",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        module, attribute = (
            _EXPORTS[name] if isinstance(_EXPORTS[name], tuple) else (_EXPORTS[name], name)
        )
        value = getattr(importlib.import_module(module), attribute)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
