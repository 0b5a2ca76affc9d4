"""An object's ``transform`` table (scene-format.md): a 4x4 ``matrix``, or ``scale``,
``rotate`` and ``translate`` composed as ``translate * rotate_n..1 * scale``, in float64.
"""

from __future__ import annotations

import math

import numpy as np

from . import limits
from .limits import MAX_COORDINATE, MIN_LENGTH
from .toml_readers import (
    is_finite,
    is_number,
    key_path,
    read_number,
    read_numbers,
    read_table,
    read_vec3,
    show,
)

#: Keys of a ``transform`` table.
TRANSFORM_KEYS = ("matrix", "scale", "rotate", "translate")
#: A transform matrix whose 3x3 part has a larger condition number is treated as singular:
#: beyond 1e12 float64 keeps under four significant digits of the inverse.
MAX_TRANSFORM_CONDITION = 1e12


def read_transform(src, key, value) -> np.ndarray:
    """The object's 4x4 float64 matrix: ``matrix``, or ``translate * rotate_n..1 * scale``."""
    t = read_table(src, value, key, TRANSFORM_KEYS)
    if "matrix" in t:
        if len(t) > 1:
            others = ", ".join(k for k in t if k != "matrix")
            raise src.error(
                key_path(key, "matrix"),
                f"given together with {others}; use either "
                "matrix alone or any of scale / rotate / translate",
            )
        return _matrix(src, key_path(key, "matrix"), t["matrix"])
    m = _scale(src, key_path(key, "scale"), t.get("scale", 1.0))
    for rotation in _rotations(src, key_path(key, "rotate"), t.get("rotate", [])):
        m = rotation @ m
    translate = np.eye(4)
    translate[:3, 3] = read_vec3(
        src, key_path(key, "translate"), t.get("translate", [0.0, 0.0, 0.0])
    )
    return translate @ m


def _matrix(src, key, value) -> np.ndarray:
    ok = (
        isinstance(value, list)
        and len(value) == 4
        and all(
            isinstance(row, list) and len(row) == 4 and all(is_finite(x) for x in row)
            for row in value
        )
    )
    if not ok:
        raise src.error(key, f"got {show(value)}; expected 4 rows of 4 finite numbers (row-major)")
    m = np.array(value, dtype=np.float64)
    if np.max(np.abs(m)) > MAX_COORDINATE:
        raise src.error(
            key,
            f"got {show(value)}; every entry must be in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}]",
        )
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise src.error(
            key, f"last row is {m[3].tolist()}; expected [0, 0, 0, 1] (an affine transform)"
        )
    if np.linalg.cond(m[:3, :3]) > MAX_TRANSFORM_CONDITION:
        raise src.error(key, f"got {show(value)}; the matrix is singular (not invertible)")
    return m


def _scale(src, key, value) -> np.ndarray:
    if is_number(value):
        factors = np.full(3, read_number(src, key, value))
    elif isinstance(value, list):
        factors = read_vec3(src, key, value)
    else:
        raise src.error(key, f"got {show(value)}; expected a number or an array of 3 numbers")
    if not np.all(factors):
        raise src.error(key, f"got {show(value)}; scale factors must be non-zero")
    size = np.abs(factors)
    if size.min() < limits.MIN_SCALE_FACTOR or size.max() > limits.MAX_SCALE_FACTOR:
        raise src.error(
            key,
            f"got {show(value)}; each scale factor's magnitude must be in "
            f"[{limits.MIN_SCALE_FACTOR:g}, {limits.MAX_SCALE_FACTOR:g}]",
        )
    return np.diag([*factors, 1.0])


def _rotations(src, key, value):
    """Yield one 4x4 rotation per ``[axis_x, axis_y, axis_z, degrees]`` entry, in order."""
    if not isinstance(value, list):
        raise src.error(
            key,
            f"got {show(value)}; expected an array of [axis_x, axis_y, axis_z, degrees] arrays",
        )
    for i, entry in enumerate(value):
        k = key_path(key, i)
        axis_angle = read_numbers(src, k, entry, 4)
        axis = axis_angle[:3]
        if not np.any(axis):
            raise src.error(k, f"got {show(entry)}; the rotation axis must be non-zero")
        if limits.robust_norm(axis) < MIN_LENGTH or np.max(np.abs(axis)) > MAX_COORDINATE:
            raise src.error(
                k,
                f"got {show(entry)}; the rotation axis must have a length in "
                f"[{MIN_LENGTH:g}, {MAX_COORDINATE:g}]",
            )
        yield _axis_angle_matrix(axis / np.linalg.norm(axis), math.radians(axis_angle[3]))


def _axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Right-handed rotation by ``angle`` radians about unit ``axis``, as a 4x4 matrix."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    cross = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    m = np.eye(4)
    m[:3, :3] = c * np.eye(3) + s * cross + (1.0 - c) * np.outer(axis, axis)
    return m
