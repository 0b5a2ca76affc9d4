"""On-disk cache of reference frames, keyed by everything that affects them.

An entry is one ``.npz`` file named by the key. It carries a SHA-256 of its own arrays, so
a truncated or corrupted entry is detected on load; it is then recomputed and rewritten.
Entries are written to a temporary file and renamed into place, so an interrupted run
never leaves a half-written entry behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from shadowproof.scenes.model import Scene

from .area import SoftLightVisibility, SoftSettings
from .frame import ReferenceFrame
from .hard import LightVisibility
from .mirror import MirrorReflection

#: Bump when the reference's output changes for the same scene (new offsets, new fields).
#: 2: area lights traced (soft records), soft settings in the key.
#: 3: mirror rays (planar reflections) stored with the frame.
REFERENCE_VERSION = 4

_LIGHT_FIELDS = ("visibility", "receives", "occluder_distance", "occluder_primitive")
_SOFT_FIELDS = ("visibility", "stderr", "samples", "receives")


def default_cache_dir() -> Path:
    env = os.environ.get("SHADOWPROOF_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "shadowproof"


def cache_key(scene: Scene, soft: SoftSettings | None = None) -> str:
    """The key of ``scene``'s frame; ``soft`` overrides its area-light sampling settings."""
    h = hashlib.sha256(f"reference-v{REFERENCE_VERSION}".encode())
    h.update(scene.content_hash().encode())
    if soft is not None:
        h.update(json.dumps(soft.as_dict(), sort_keys=True).encode())
    return h.hexdigest()


def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


class ReferenceCache:
    """Reference frames stored under ``directory/reference/<key>.npz``."""

    def __init__(self, directory: Path | None = None):
        self.directory = Path(directory or default_cache_dir()) / "reference"

    def path(self, key: str) -> Path:
        return self.directory / f"{key}.npz"

    def load(self, key: str) -> tuple[ReferenceFrame | None, str]:
        """The cached frame and ``"hit"``; or ``None`` and ``"miss"`` / ``"corrupt"``."""
        path = self.path(key)
        if not path.exists():
            return None, "miss"
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files if k != "meta"}
                meta = json.loads(str(data["meta"]))
            if meta.get("digest") != _digest(arrays):
                return None, "corrupt"
            return _frame_from_arrays(arrays, meta), "hit"
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):
            return None, "corrupt"

    def store(self, key: str, frame: ReferenceFrame) -> None:
        arrays = {"primitive_id": frame.primitive_id, "position": frame.position,
                  "normal": frame.normal}
        kinds, soft = [], {}
        for k, lv in enumerate(frame.lights):
            soft_record = isinstance(lv, SoftLightVisibility)
            kinds.append(None if lv is None else "soft" if soft_record else "hard")
            if lv is not None:
                for name in _SOFT_FIELDS if soft_record else _LIGHT_FIELDS:
                    arrays[f"light{k}_{name}"] = getattr(lv, name)
            if soft_record:
                soft[str(k)] = {"area_light_samples": lv.area_light_samples,
                                "settings": lv.settings}
        mirror = frame.mirror
        if mirror is not None:
            for name in MirrorReflection.ARRAY_FIELDS:
                arrays[f"mirror_{name}"] = getattr(mirror, name)
        meta = {"mirror": None if mirror is None else
                {"reflection_rays": mirror.reflection_rays, "shadow_rays": mirror.shadow_rays},
                "digest": _digest(arrays), "primary_rays": frame.primary_rays,
                "reference_ms": frame.reference_ms, "lights": kinds, "soft": soft,
                "shadow_rays": [lv.shadow_rays if lv else 0 for lv in frame.lights]}
        self.directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.directory, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
            os.replace(tmp, self.path(key))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def _frame_from_arrays(arrays: dict, meta: dict) -> ReferenceFrame:
    lights = []
    for k, kind in enumerate(meta["lights"]):
        if kind is None:
            lights.append(None)
        elif kind == "soft":
            fields = {name: arrays[f"light{k}_{name}"] for name in _SOFT_FIELDS}
            extra = meta["soft"][str(k)]
            lights.append(SoftLightVisibility(
                shadow_rays=int(meta["shadow_rays"][k]),
                area_light_samples=int(extra["area_light_samples"]),
                settings=dict(extra["settings"]), **fields))
        else:
            fields = {name: arrays[f"light{k}_{name}"] for name in _LIGHT_FIELDS}
            lights.append(LightVisibility(shadow_rays=int(meta["shadow_rays"][k]), **fields))
    mirror = None
    if meta.get("mirror") is not None:
        mirror = MirrorReflection(
            **{name: arrays[f"mirror_{name}"] for name in MirrorReflection.ARRAY_FIELDS},
            reflection_rays=int(meta["mirror"]["reflection_rays"]),
            shadow_rays=int(meta["mirror"]["shadow_rays"]))
    return ReferenceFrame(primitive_id=arrays["primitive_id"], position=arrays["position"],
                          normal=arrays["normal"], lights=lights,
                          primary_rays=int(meta["primary_rays"]),
                          reference_ms=float(meta["reference_ms"]), mirror=mirror)
