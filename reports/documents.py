"""The documents of ``shadowproof scale`` (``scaling.json``) and ``shadowproof bias``
(``bias.json``), read for their pages.

A document is read only from a regular file of at most :data:`MAX_DOCUMENT_BYTES`, parsed
strictly (UTF-8, no NaN or Infinity, no duplicate keys, no nesting too deep to parse) and
checked against everything its page reads, within the bounds below, before a figure is
drawn or a file written. Every fault is one :class:`AnalysisDocumentError`,
``<file>: <key>: <what is wrong>``, which the CLI turns into exit code 2.

Names taken from a document never become paths unchecked: a scaling family's ``name``
names its figure (``scaling/<name>.png``), so it must be a plain file name
(:data:`FAMILY_NAME`), unique in the document; bias figures are numbered.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from shadowproof.scenes.errors import UserError
from shadowproof.scenes.files import (
    BoundedReadError,
    StrictJSONError,
    parse_strict_json,
    read_bounded,
)

#: Largest scaling.json or bias.json read. A bias record of 200 sweep steps (the bias
#: verb's most) holds some 100 kB; :data:`MAX_BIAS_RECORDS` of them fit in 16 MB.
MAX_DOCUMENT_BYTES = 64 * 2**20

#: Most scene lights a bias page draws: one figure each, about half a second apiece, so
#: the largest page takes about a minute. 3.5 times what the bias verb writes for every
#: built-in scene (36 hard-shadow lights).
MAX_BIAS_RECORDS = 128
#: Most bias kinds a record plots side by side (the analysis has three).
MAX_BIAS_KINDS = 8
#: Most bias values a curve has (the bias verb sweeps at most 200).
MAX_BIAS_VALUES = 1024

#: Most families a scaling page draws: one figure each, about half a second apiece. Ten
#: times the families ``shadowproof scale`` has (6).
MAX_SCALING_FAMILIES = 64
#: Most measured things a family plots (a family has at most 4).
MAX_SCALING_MEASURED = 32
#: Most sizes a measured thing has (at most 6, with ``--large``).
MAX_SCALING_POINTS = 64
#: Most costs a size records, and samples a cost has (``--repetitions`` is at most 100).
MAX_SCALING_COSTS = 32
MAX_SCALING_SAMPLES = 1000
#: Most rows of the exponent table and of the claims (a few dozen are written).
MAX_SCALING_ROWS = 4096
#: Longest text the pages show or draw (labels, claims, units, scene names).
MAX_TEXT = 1000

#: A family name names a file: letters, digits, ``_`` and ``-``, at most 64 of them (no
#: ``/``, no ``..``, never absolute).
FAMILY_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")

#: The rates a bias curve draws, predicted and (after ``--verify``) measured.
BIAS_RATES = ("acne_rate", "peter_panning_rate", "light_leak_rate")
#: The flags of a verified entry's ``check`` the page shows.
BIAS_CHECKS = ("acne_within_one_step", "lost_within_one_step", "measured_window_empty")

_MISSING = object()


class AnalysisDocumentError(UserError):
    """A scaling.json or bias.json that cannot be read, or does not hold what its page
    shows."""


# --------------------------------------------------------------------------- reading


def _unread(path: Path, exc: BoundedReadError) -> str:
    """The one line for a document :func:`read_bounded` would not read."""
    if exc.kind == "not_regular":
        return f"{path}: not a regular file; the scale and bias verbs write plain files"
    if exc.kind == "too_large":
        size = f"{exc.detail} bytes, more than" if exc.detail is not None else "more than"
        return f"{path}: {size} the {MAX_DOCUMENT_BYTES} bytes (MAX_DOCUMENT_BYTES) a page is drawn from"
    if exc.kind == "missing":
        return f"{path}: cannot read: No such file or directory"
    return f"{path}: cannot read: {exc.detail}"


def _not_json(path: Path, exc: StrictJSONError) -> str:
    """The one line for a document :func:`parse_strict_json` refused."""
    if exc.kind == "not_utf8":
        return f"{path}: not UTF-8 (at byte {exc.detail})"
    if exc.kind == "invalid":
        line, column, message = exc.detail
        return f"{path}: not JSON (at line {line}, column {column}: {message})"
    if exc.kind == "too_deep":
        return f"{path}: nested too deeply to parse"
    return f"{path}: not plain JSON ({exc.detail})"  # NaN, Infinity, a duplicate key


def read_json(path) -> dict:
    """The JSON object in ``path``, read as described above.

    Raises
    ------
    AnalysisDocumentError
        Naming the file and what is wrong.
    """
    path = Path(path)
    try:
        data = parse_strict_json(read_bounded(path, MAX_DOCUMENT_BYTES))
    except BoundedReadError as exc:
        raise AnalysisDocumentError(_unread(path, exc)) from None
    except StrictJSONError as exc:
        raise AnalysisDocumentError(_not_json(path, exc)) from None
    if not isinstance(data, dict):
        raise AnalysisDocumentError(f"{path}: {_json_type(data)}; expected a JSON object")
    return data


# --------------------------------------------------------------------------- checking


def _json_type(value) -> str:
    if value is _MISSING:
        return "missing"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number" if _is_number(value) else "not a finite number"
    return {str: "a string", list: "a list", dict: "an object"}.get(type(value), "a value")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _is_text(value) -> bool:
    return isinstance(value, str) and len(value) <= MAX_TEXT


class _Checker:
    """Checks one document: every failure names the file and the key."""

    def __init__(self, where):
        self.where = where

    def fail(self, key: str, what: str):
        raise AnalysisDocumentError(f"{self.where}: {key}: {what}")

    def value(self, table: dict, key: str, at: str, test, expected: str, *, optional=False):
        """``table[key]`` if it passes ``test``; absent is allowed with ``optional``."""
        value = table.get(key, _MISSING)
        if value is _MISSING and optional:
            return None
        if value is _MISSING or not test(value):
            self.fail(f"{at}{key}", f"{_json_type(value)}; expected {expected}")
        return value

    def text(self, table, key, at, *, optional=False):
        return self.value(
            table,
            key,
            at,
            _is_text,
            f"a string of at most {MAX_TEXT} characters",
            optional=optional,
        )

    def number(self, table, key, at, *, null=False):
        test = (lambda v: v is None or _is_number(v)) if null else _is_number
        return self.value(table, key, at, test, "a finite number" + (" or null" if null else ""))

    def boolean(self, table, key, at, *, optional=False):
        return self.value(
            table, key, at, lambda v: isinstance(v, bool), "true or false", optional=optional
        )

    def obj(self, table, key, at, *, optional=False):
        return self.value(
            table, key, at, lambda v: isinstance(v, dict), "an object", optional=optional
        )

    def items(self, table, key, at, bound: int, bound_name: str, *, kind=list, least=0):
        """A list (or object) of at most ``bound`` entries, refused naming the bound."""
        expected = "a list" if kind is list else "an object"
        value = self.value(table, key, at, lambda v: isinstance(v, kind), expected)
        if len(value) > bound:
            self.fail(
                f"{at}{key}",
                f"{len(value)} entries, more than the {bound} ({bound_name}) a page draws",
            )
        if len(value) < least:
            self.fail(f"{at}{key}", f"{len(value)} entries; expected at least {least}")
        return value

    def numbers(self, table, key, at, bound: int, bound_name: str, *, least=0):
        values = self.items(table, key, at, bound, bound_name, least=least)
        for n, v in enumerate(values):
            if not _is_number(v):
                self.fail(f"{at}{key}[{n}]", f"{_json_type(v)}; expected a finite number")
        return values

    def entry(self, value, at: str) -> dict:
        if not isinstance(value, dict):
            self.fail(at, f"{_json_type(value)}; expected an object")
        return value

    def header(self, doc: dict, kind: str) -> None:
        version = doc.get("schema_version", _MISSING)
        if type(version) is not int or version != 1:
            self.fail(
                "schema_version",
                f"{'missing' if version is _MISSING else repr(version)}; this shadowproof "
                "reads version 1 (an integer)",
            )
        found = doc.get("kind", _MISSING)
        if found != kind:
            verb = "scale" if kind == "scaling" else "bias"
            self.fail(
                "kind",
                f"{'missing' if found is _MISSING else repr(found)[:80]}; expected {kind!r} "
                f"(the {kind}.json of `shadowproof {verb}`)",
            )


def _growth(c: _Checker, table: dict, key: str, at: str) -> None:
    growth = c.obj(table, key, at)
    c.number(growth, "exponent", f"{at}{key}.")
    c.text(growth, "interval", f"{at}{key}.")


def check_scaling(where, doc: dict) -> None:
    """Check a scaling.json document against what its page reads.

    Raises
    ------
    AnalysisDocumentError
        Naming ``where``, the key and what is wrong.
    """
    c = _Checker(where)
    c.header(doc, "scaling")
    c.value(doc, "repetitions", "", _is_count, "a number of repetitions (an integer)")
    c.boolean(doc, "large", "", optional=True)
    environment = c.obj(doc, "environment", "")
    c.text(environment, "gl_renderer", "environment.")
    c.text(environment, "cpu", "environment.")
    c.boolean(environment, "software_rasteriser", "environment.")
    families = c.items(doc, "families", "", MAX_SCALING_FAMILIES, "MAX_SCALING_FAMILIES")
    names = {}
    for n, family in enumerate(families):
        at = f"families[{n}]."
        c.entry(family, at[:-1])
        name = c.value(family, "name", at, lambda v: isinstance(v, str), "a string")
        if not FAMILY_NAME.fullmatch(name):
            c.fail(
                f"{at}name",
                f"{name[:80]!r} is not a family name: it names the figure's file, so only "
                "letters, digits, '_' and '-' (1 to 64 of them)",
            )
        if name in names:
            c.fail(f"{at}name", f"{name!r} is also the name of families[{names[name]}]")
        names[name] = n
        c.text(family, "variable", at)
        measured = c.items(
            family, "measured", at, MAX_SCALING_MEASURED, "MAX_SCALING_MEASURED", kind=dict
        )
        for label, points in measured.items():
            where_label = f"{at}measured.{label[:80]}"
            if len(label) > MAX_TEXT:
                c.fail(where_label, f"a label of more than {MAX_TEXT} characters")
            if not isinstance(points, list):
                c.fail(where_label, f"{_json_type(points)}; expected a list of sizes")
            if len(points) > MAX_SCALING_POINTS:
                c.fail(
                    where_label,
                    f"{len(points)} sizes, more than the {MAX_SCALING_POINTS} "
                    "(MAX_SCALING_POINTS) a figure draws",
                )
            for k, point in enumerate(points):
                _scaling_point(c, point, f"{where_label}[{k}]")
    for key, check in (("exponents", _exponent_row), ("verdicts", _verdict_row)):
        rows = c.items(doc, key, "", MAX_SCALING_ROWS, "MAX_SCALING_ROWS")
        for n, row in enumerate(rows):
            check(c, c.entry(row, f"{key}[{n}]"), f"{key}[{n}].")


def _scaling_point(c: _Checker, point, at: str) -> None:
    c.entry(point, at)
    c.number(point, "x", f"{at}.")
    samples = c.items(point, "samples", f"{at}.", MAX_SCALING_COSTS, "MAX_SCALING_COSTS", kind=dict)
    for cost in samples:
        if len(cost) > MAX_TEXT:
            c.fail(f"{at}.samples", f"a cost name of more than {MAX_TEXT} characters")
        c.numbers(samples, cost, f"{at}.samples.", MAX_SCALING_SAMPLES, "MAX_SCALING_SAMPLES")


def _exponent_row(c: _Checker, row: dict, at: str) -> None:
    for key in ("family", "measured", "cost"):
        c.text(row, key, at)
    _growth(c, row, "growth", at)
    _growth(c, row, "tail", at)
    c.number(row, "first", at, null=True)
    c.number(row, "last", at, null=True)


def _verdict_row(c: _Checker, row: dict, at: str) -> None:
    for key in ("claim", "family", "measured", "cost", "expected"):
        c.text(row, key, at)
    _growth(c, row, "growth", at)
    c.boolean(row, "tail", at)
    c.boolean(row, "holds", at)


def check_bias(where, doc: dict) -> None:
    """Check a bias.json document against what its page reads.

    Raises
    ------
    AnalysisDocumentError
        Naming ``where``, the key and what is wrong.
    """
    c = _Checker(where)
    c.header(doc, "bias")
    c.text(doc, "technique", "")
    verified = c.boolean(doc, "verified", "")
    c.obj(doc, "params", "", optional=True)
    records = c.items(doc, "lights", "", MAX_BIAS_RECORDS, "MAX_BIAS_RECORDS")
    for n, record in enumerate(records):
        at = f"lights[{n}]."
        c.entry(record, at[:-1])
        c.text(record, "scene", at)
        c.value(record, "light", at, _is_count, "a light index (an integer, 0 or more)")
        c.text(record, "light_type", at)
        c.value(record, "resolution", at, _is_count, "a number of texels (an integer)")
        c.text(record, "cull", at)
        c.value(
            record, "max_rate", at, lambda v: _is_number(v) and 0 <= v <= 1, "a share in [0, 1]"
        )
        kinds = c.items(record, "kinds", at, MAX_BIAS_KINDS, "MAX_BIAS_KINDS", kind=dict, least=1)
        for kind, entry in kinds.items():
            if len(kind) > MAX_TEXT:
                c.fail(f"{at}kinds", f"a bias kind of more than {MAX_TEXT} characters")
            _bias_entry(c, c.entry(entry, f"{at}kinds.{kind}"), f"{at}kinds.{kind}.", verified)


def _bias_entry(c: _Checker, entry: dict, at: str, verified: bool) -> None:
    c.text(entry, "unit", at)
    c.value(entry, "unsatisfiable_pixels", at, _is_count, "a number of pixels (an integer)")
    window = entry.get("window", _MISSING)
    if not (
        window is None
        or isinstance(window, list)
        and len(window) == 2
        and _is_number(window[0])
        and (window[1] is None or _is_number(window[1]))
    ):
        c.fail(
            f"{at}window",
            f"{_json_type(window) if not isinstance(window, list) else repr(window)[:80]}; "
            "expected null (empty) or [low, high] (numbers; high null: unbounded)",
        )
    values = c.numbers(entry, "values", at, MAX_BIAS_VALUES, "MAX_BIAS_VALUES", least=1)
    for key in ("predicted", "measured"):
        curves = entry.get(key)
        if key == "measured" and curves is None and not verified:
            continue  # measured only by --verify
        curves = c.obj(entry, key, at)
        for rate in BIAS_RATES:
            got = c.numbers(curves, rate, f"{at}{key}.", MAX_BIAS_VALUES, "MAX_BIAS_VALUES")
            if len(got) != len(values):
                c.fail(
                    f"{at}{key}.{rate}",
                    f"{len(got)} rates for {len(values)} bias values; expected one a value",
                )
    if verified:
        check = c.obj(entry, "check", at)
        for flag in BIAS_CHECKS:
            c.boolean(check, flag, f"{at}check.", optional=True)
