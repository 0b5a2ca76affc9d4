"""Typed readers of TOML values: each reads one key's value, checks its type and bounds,
and raises an error naming the file, the key path and the bad value.

Every reader takes ``src`` first: anything with ``error(key, message)`` returning the
exception to raise, such as :class:`Source` (a scene file: :class:`SceneError`), and the
key path to name (``lights[1].cone_half_angle``, built with :func:`key_path`). Messages
read ``got <value>; expected <what would be valid>`` (:func:`show` keeps the value short),
so other TOML files (suites, gate thresholds) can reuse the readers with an error of
their own.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import limits
from .errors import SceneError
from .limits import MAX_COORDINATE, MIN_LENGTH


@dataclass(frozen=True)
class Interval:
    """A range of valid numbers, printed the way the error messages need it."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = True
    high_open: bool = True

    def __contains__(self, x) -> bool:
        above = x > self.low if self.low_open else x >= self.low
        below = x < self.high if self.high_open else x <= self.high
        return above and below

    def __str__(self) -> str:
        if self.high == math.inf:
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        return (
            f"in {'(' if self.low_open else '['}{self.low:g}, "
            f"{self.high:g}{')' if self.high_open else ']'}"
        )


#: > 0, >= 0 and [0, 1].
POSITIVE = Interval(0.0)
NON_NEGATIVE = Interval(0.0, low_open=False)
UNIT = Interval(0.0, 1.0, low_open=False, high_open=False)


@dataclass(frozen=True)
class Source:
    """Where a scene's data came from: the file named in messages and the folder its mesh
    files live in (and must stay inside unless ``allow_outside``)."""

    file: str
    folder: Path
    allow_outside: bool

    def error(self, key: str, message: str) -> SceneError:
        """The error to raise for ``key``'s value: ``<file>: <key>: <message>``."""
        return SceneError(self.file, key, message)


def key_path(parent: str, child) -> str:
    """Key path of ``child`` inside ``parent``: ``a.b`` for a key, ``a[3]`` for an index."""
    if isinstance(child, int):
        return f"{parent}[{child}]"
    return f"{parent}.{child}" if parent else child


def show(value) -> str:
    """The bad value, short enough for a one-line message."""
    if isinstance(value, dict):
        return "a table"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def read_table(src, value, key, allowed, required=(), what="") -> dict:
    """Check that ``value`` is a table holding only ``allowed`` keys and all ``required`` ones."""
    if not isinstance(value, dict):
        raise src.error(key or "(top level)", f"got {show(value)}; expected a table")
    for k in value:
        if k not in allowed:
            close = difflib.get_close_matches(k, allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise src.error(
                key_path(key, k), f"unknown key{hint}; valid keys{what}: {', '.join(allowed)}"
            )
    for k in required:
        if k not in value:
            raise src.error(key_path(key, k), f"missing required key{what}")
    return value


def array_of_tables(src, key, value, what, most: int):
    """Yield ``(key path, table)`` for each element of an array of 1 to ``most`` tables."""
    if not isinstance(value, list):
        raise src.error(key, f"got {show(value)}; expected an array of tables ([[{key}]] sections)")
    if not value:
        raise src.error(key, f"expected at least one {what}")
    if len(value) > most:
        raise src.error(key, f"got {len(value)} {what}s; a scene may have at most {most}")
    for i, t in enumerate(value):
        if not isinstance(t, dict):
            raise src.error(key_path(key, i), f"got {show(t)}; expected a table")
        yield key_path(key, i), t


def is_number(value) -> bool:
    """An int or a float, not a bool (which Python counts as an int)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def is_finite(value) -> bool:
    """A number that is finite as a float64 (a TOML integer may be too large for one)."""
    try:
        return is_number(value) and math.isfinite(value)
    except OverflowError:
        return False


def read_number(src, key, value, interval: Interval | None = None) -> float:
    """A finite number (not a bool), optionally inside ``interval``."""
    if not is_finite(value) or (interval and value not in interval):
        expected = f"a finite number {interval}" if interval else "a finite number"
        raise src.error(key, f"got {show(value)}; expected {expected}")
    return float(value)


def read_integer(src, key, value, interval: Interval) -> int:
    """An integer (not a bool) inside ``interval``."""
    if isinstance(value, bool) or not isinstance(value, int) or value not in interval:
        raise src.error(key, f"got {show(value)}; expected an integer {interval}")
    return value


def read_bool(src, key, value) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise src.error(key, f"got {show(value)}; expected true or false")
    return value


def read_string(src, key, value, empty_ok=False) -> str:
    """A string, non-empty unless ``empty_ok``."""
    if not isinstance(value, str) or not (value or empty_ok):
        raise src.error(
            key, f"got {show(value)}; expected a {'' if empty_ok else 'non-empty '}string"
        )
    return value


def read_strings(src, key, value) -> list[str]:
    """An array of non-empty strings."""
    if not isinstance(value, list):
        raise src.error(key, f"got {show(value)}; expected an array of strings")
    return [read_string(src, key_path(key, i), s) for i, s in enumerate(value)]


def read_numbers(src, key, value, n: int, interval: Interval | None = None) -> np.ndarray:
    """An array of ``n`` finite numbers, as float64."""
    ok = (
        isinstance(value, list)
        and len(value) == n
        and all(is_finite(x) and (not interval or x in interval) for x in value)
    )
    if not ok:
        each = f" {interval}" if interval else ""
        raise src.error(key, f"got {show(value)}; expected an array of {n} finite numbers{each}")
    return np.array(value, dtype=np.float64)


def read_vec3(src, key, value) -> np.ndarray:
    """Three finite numbers, each within +-MAX_COORDINATE (positions, offsets, vectors)."""
    v = read_numbers(src, key, value, 3)
    if np.max(np.abs(v)) > MAX_COORDINATE:
        raise src.error(
            key,
            f"got {show(value)}; each component must be in "
            f"[-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] (float32 products of "
            "larger coordinates overflow)",
        )
    return v


def read_length(src, key, value) -> float:
    """A finite number > 0 within [MIN_LENGTH, MAX_COORDINATE] scene units."""
    x = read_number(src, key, value, POSITIVE)
    if not MIN_LENGTH <= x <= MAX_COORDINATE:
        raise src.error(
            key,
            f"got {show(value)}; expected a length in "
            f"[{MIN_LENGTH:g}, {MAX_COORDINATE:g}] scene units (beyond, float32 "
            "squares of it underflow or overflow)",
        )
    return x


def read_colour(src, key, value) -> np.ndarray:
    """An RGB colour: three numbers in [0, 1], as float64."""
    return read_numbers(src, key, value, 3, UNIT)


def read_nonzero_vec3(src, key, value) -> np.ndarray:
    """A vec3 of length at least MIN_LENGTH (an edge vector, an up vector)."""
    v = read_vec3(src, key, value)
    if not np.any(v):
        raise src.error(key, f"got {show(value)}; expected a non-zero vector")
    if limits.robust_norm(v) < MIN_LENGTH:
        raise src.error(
            key,
            f"got {show(value)}; expected a vector of length at least "
            f"{MIN_LENGTH:g} (shorter ones normalise to NaN in float arithmetic)",
        )
    return v


def read_direction(src, key, value) -> np.ndarray:
    """A non-zero vec3, normalised to unit length."""
    v = read_nonzero_vec3(src, key, value)
    return v / np.linalg.norm(v)


def read_choice(src, key, table, name, options) -> str:
    """The value of ``table[name]``, which must be one of ``options``."""
    valid = ", ".join(map(repr, options))
    if name not in table:
        raise src.error(key, f"missing required key; expected one of {valid}")
    if not isinstance(table[name], str) or table[name] not in options:
        raise src.error(key, f"got {show(table[name])}; expected one of {valid}")
    return table[name]
