"""``shadowproof scenes`` and ``shadowproof techniques``: what is built in."""

from __future__ import annotations

from shadowproof.harness.command import (
    EXIT_OK,
    Command,
)


class Scenes(Command):
    name = "scenes"
    help = "list the built-in scenes and suites"

    def run(self, args) -> int:
        from shadowproof import scenes
        from shadowproof.harness.run.suite import builtin_suite_names

        rows = []
        for name in scenes.builtin_scene_names():
            scene = scenes.load_builtin(name)
            lights = ", ".join(light.type for light in scene.lights)
            rows.append((name, f"{scene.triangle_count:d} tris", f"[{lights}]", scene.description))
        for line in columns(rows, right=(1,)):
            print(line)
        print(f"\nsuites: {', '.join(builtin_suite_names())}")
        return EXIT_OK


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

        techniques = registry.techniques()
        # One width per column over every technique's parameters: the blocks align too.
        params = [
            (
                p.name,
                p.type.__name__,
                f"default {p.default!s}",
                p.doc + (f" one of {'|'.join(map(str, p.choices))}" if p.choices else ""),
            )
            for cls in techniques.values()
            for p in cls.params
        ]
        lines = iter(columns(params, gap=" "))
        for name, cls in techniques.items():
            print(f"{name}  (effects: {', '.join(cls.effects)})")
            if cls.summary:
                print(f"    {cls.summary}")
            for _ in cls.params:
                print(f"    {next(lines)}")
        return EXIT_OK
