"""Suites (which scenes, which techniques with which parameter sweeps) and run targets."""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from shadowproof import scenes
from shadowproof.harness.records.results import TechniqueConfig
from shadowproof.raster import registry
from shadowproof.scenes.errors import UserError

SUITE_DIR = scenes.SUITE_DIR
DEFAULT_SUITE = "default"


class SuiteError(UserError):
    """A malformed suite file."""


@dataclass
class Plan:
    """What a run does: scenes (by target string) and, per scene, its techniques."""

    scene_targets: list[str] = field(default_factory=list)
    techniques: dict[str, list[TechniqueConfig]] = field(default_factory=dict)


def expand_sweep(name: str, params: dict) -> list[TechniqueConfig]:
    """Resolve ``params``; list values sweep (the cartesian product, in the given order)."""
    technique = registry.get(name)
    keys = list(params)
    choices = [v if isinstance(v, list) else [v] for v in params.values()]
    configs = []
    for combo in itertools.product(*choices):
        configs.append(TechniqueConfig(name, technique.resolve_params(dict(zip(keys, combo)))))
    return configs


def default_techniques(scene) -> list[TechniqueConfig]:
    """Every registered technique that implements one of the scene's effects, with defaults
    (those not marked out of the default suite: ``Technique.default_suite``)."""
    return [
        TechniqueConfig(name, cls.resolve_params({}))
        for name, cls in registry.techniques().items()
        if set(cls.effects) & set(scene.effects) and cls.default_suite
    ]


def load_suite(path: Path) -> tuple[list[str], list[TechniqueConfig] | None]:
    """Scene targets (paths resolved against the suite file) and technique configs.

    Techniques are ``None`` when the suite names none (each scene then gets its defaults).
    """
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise SuiteError(f"{path}: cannot read suite: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"{path}: invalid TOML: {exc}") from None
    unknown = set(data) - {"name", "description", "scenes", "techniques"}
    if unknown:
        raise SuiteError(
            f"{path}: {sorted(unknown)[0]}: unknown key; valid: name, description, "
            "scenes, techniques"
        )
    names = data.get("scenes")
    if not isinstance(names, list) or not names or not all(isinstance(s, str) for s in names):
        raise SuiteError(f"{path}: scenes: expected a non-empty array of scene names or paths")
    targets = [str((Path(path).parent / s).resolve()) if s.endswith(".toml") else s for s in names]
    if "techniques" not in data:
        return targets, None
    entries = data["techniques"]
    if not isinstance(entries, list) or not entries:
        # An empty list ran nothing and exited 0: a gate fed that run judged no case.
        raise SuiteError(
            f"{path}: techniques: expected a non-empty array of tables ([[techniques]]); "
            "leave it out to run each scene's default techniques"
        )
    configs = []
    for k, entry in enumerate(entries):
        where = f"{path}: techniques[{k}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            raise SuiteError(f"{where}: expected a table with a technique name")
        extra = set(entry) - {"name", "params"}
        if extra:
            raise SuiteError(f"{where}.{sorted(extra)[0]}: unknown key; valid: name, params")
        params = entry.get("params", {})
        if not isinstance(params, dict):
            raise SuiteError(f"{where}.params: expected a table of parameters")
        try:
            configs.extend(expand_sweep(entry["name"], params))
        except UserError as exc:
            raise SuiteError(f"{where}: {exc}") from None
    return targets, configs


def is_suite_file(path: Path) -> bool:
    """A suite file has a ``scenes`` array and no ``camera`` table."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, RecursionError, tomllib.TOMLDecodeError):
        return False  # not a readable suite: the scene loader then says what is wrong
    return "scenes" in data and "camera" not in data


def make_plan(
    targets: list[str], technique_specs: list[str], *, allow_outside: bool = False
) -> Plan:
    """Turn the command line's targets and ``-t`` specs into a plan.

    A target is a built-in scene name, a built-in suite name, a scene ``.toml`` or a suite
    ``.toml``; none means the built-in default suite. ``-t`` overrides every suite's and
    scene's own technique list. ``allow_outside`` is ``--allow-outside-paths``: a scene
    whose default techniques are read may name mesh files outside its folder.
    """
    cli_configs = None
    if technique_specs:
        cli_configs = []
        for spec in technique_specs:
            name, params = registry.parse_spec(spec)
            cli_configs.extend(expand_sweep(name, params))
    plan = Plan()
    for target in targets or [DEFAULT_SUITE]:
        path = Path(target)
        suite_path = None
        if target.endswith(".toml") and path.is_file() and is_suite_file(path):
            suite_path = path
        elif (
            not target.endswith(".toml")
            and target in scenes.builtin_suite_names()
            and target not in scenes.builtin_scene_names()
        ):
            suite_path = SUITE_DIR / f"{target}.toml"
        if suite_path is not None:
            scene_targets, configs = load_suite(suite_path)
        else:
            scene_targets, configs = [target], None
        for scene_target in scene_targets:
            if scene_target not in plan.techniques:
                plan.scene_targets.append(scene_target)
                plan.techniques[scene_target] = []
            chosen = cli_configs if cli_configs is not None else configs
            if chosen is None:
                chosen = default_techniques(
                    scenes.resolve_scene(scene_target, allow_outside=allow_outside)
                )
            for config in chosen:
                if config not in plan.techniques[scene_target]:
                    plan.techniques[scene_target].append(config)
    return plan
