"""``results.json``: writing it atomically, reading it back with version checks."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from shadowproof.scenes.errors import UserError

SCHEMA_VERSION = 1


class ResultsError(UserError):
    """A results.json that is missing, corrupted or of an unknown schema."""


def write_results(path: Path, results: dict) -> None:
    """Write ``results`` to ``path`` atomically: a temporary file renamed into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".results-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(results, fh, indent=1, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_results(path: Path) -> dict:
    """Load a run's results (a run directory or its results.json), checking its schema."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultsError(f"{path}: no such results file (run `shadowproof run` first)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{path}: cannot read results: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path}: corrupted results (invalid JSON at line {exc.lineno}, "
                           f"column {exc.colno}); re-run `shadowproof run`") from None
    if not isinstance(data, dict) or "schema_version" not in data:
        raise ResultsError(f"{path}: schema_version: missing; this is not a shadowproof results file")
    version = data["schema_version"]
    if version != SCHEMA_VERSION:
        raise ResultsError(f"{path}: schema_version: {version!r} is not supported (this shadowproof "
                           f"reads version {SCHEMA_VERSION}); re-run `shadowproof run` to regenerate it")
    if not isinstance(data.get("cases"), list):
        raise ResultsError(f"{path}: cases: expected a list of cases")
    return data
