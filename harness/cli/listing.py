"""``shadowproof scenes`` and ``shadowproof techniques``: what is built in.

Both read declarations, not the things declared: a scene's TOML (no mesh is built, so no
trimesh) and each technique's :class:`~shadowproof.raster.technique.Declaration` (no
technique module is imported, so no GL): neither waits for libraries it does not use.
"""

from __future__ import annotations

from shadowproof.harness.command import (
    EXIT_OK,
    Command,
)
from shadowproof.scenes.spelling import value_text


class Scenes(Command):
    name = "scenes"
    help = "list the built-in scenes and suites"

    def run(self, args) -> int:
        from shadowproof import scenes
        from shadowproof.scenes.catalog import builtin_summary

        summaries = {name: builtin_summary(name) for name in scenes.builtin_scene_names()}
        for line in scene_lines(summaries):
            print(line)
        print(f"\nsuites: {', '.join(scenes.builtin_suite_names())}")
        return EXIT_OK


def scene_lines(summaries: dict) -> list[str]:
    """One aligned line per scene: name, triangles, light types, description.

    ``summaries`` maps a scene's name to its :class:`~shadowproof.scenes.catalog.SceneSummary`.
    """
    rows = [
        (name, f"{s.triangle_count:d} tris", f"[{', '.join(s.light_types)}]", s.description)
        for name, s in summaries.items()
    ]
    return columns(rows, right=(1,))


def columns(rows: list[tuple[str, ...]], right=(), gap: str = "  ") -> list[str]:
    """``rows`` as aligned lines: each column as wide as its longest cell (the ``right``
    ones aligned right), the last one as it is."""
    if not rows:
        return []
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return [
        gap.join(
            [
                cell.rjust(w) if i in right else cell.ljust(w)
                for i, (cell, w) in enumerate(zip(row, widths))
            ]
            + [row[-1]]
        ).rstrip()
        for row in rows
    ]


class Techniques(Command):
    name = "techniques"
    help = "list the techniques, their effects, parameters and defaults"

    def run(self, args) -> int:
        from shadowproof.raster import registry

        for line in technique_lines(registry.declared()):
            print(line)
        return EXIT_OK


def technique_lines(techniques: dict) -> list[str]:
    """Each technique's name and effects, its summary and one line per parameter.

    ``techniques`` maps a name to what it declares: a
    :class:`~shadowproof.raster.technique.Declaration`, or the Technique class itself (both
    have ``effects``, ``summary`` and ``params``).
    """
    # One width per column over every technique's parameters: the blocks align too.
    params = [
        (
            p.name,
            p.type.__name__,
            f"default {value_text(p.default)}",
            p.doc + (f" one of {'|'.join(map(str, p.choices))}" if p.choices else ""),
        )
        for declared in techniques.values()
        for p in declared.params
    ]
    param_lines = iter(columns(params, gap=" "))
    lines = []
    for name, declared in techniques.items():
        lines.append(f"{name}  (effects: {', '.join(declared.effects)})")
        if declared.summary:
            lines.append(f"    {declared.summary}")
        lines += [f"    {next(param_lines)}" for _ in declared.params]
    return lines
