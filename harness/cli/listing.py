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

        for name in scenes.builtin_scene_names():
            scene = scenes.load_builtin(name)
            lights = ", ".join(light.type for light in scene.lights)
            print(f"{name:24s} {scene.triangle_count:>7d} tris  [{lights}]  {scene.description}")
        print(f"\nsuites: {', '.join(builtin_suite_names())}")
        return EXIT_OK


class Techniques(Command):
    name = "techniques"
    help = "list the techniques, their effects, parameters and defaults"

    def run(self, args) -> int:
        from shadowproof.raster import registry

        for name, cls in registry.techniques().items():
            print(f"{name}  (effects: {', '.join(cls.effects)})")
            if cls.summary:
                print(f"    {cls.summary}")
            for p in cls.params:
                choices = f" one of {'|'.join(map(str, p.choices))}" if p.choices else ""
                print(
                    f"    {p.name:14s} {p.type.__name__:5s} default {p.default!s:8s} "
                    f"{p.doc}{choices}"
                )
        return EXIT_OK
