"""Row schemas: what every field of a JSON-lines row format must be, and the one reader of them.

A benchmark stores one JSON object per finished trial, one per line of ``rows.jsonl``
(Table I, :mod:`cbfinc.experiments.table1_rows`; the arena, :mod:`cbfinc.experiments.arena`;
the controller bench, :mod:`cbfinc.experiments.controller_bench`). Each format declares a
:class:`RowSchema` next to its writer: the format name and version, each :class:`Field` (its
kind, range, whether ``null`` is allowed and whether the key may be absent) and the
:class:`Rule` s that tie fields together (``path_duration`` exactly when ``success``).
:meth:`RowSchema.check` validates a decoded row against it; :meth:`RowSchema.read` and
:meth:`RowSchema.read_line` read a file through the hardened file reading of
:mod:`cbfinc.infra.row_files`. So every format refuses a bad row the same way, with one line
``<file>: line <n>: <field>: must be …, got …``, and reads a file the same way (a torn last line
ignored, a repeated trial keeping its first row, rows sorted by trial so that nothing depends on
the order the trials finished in).

The rules every schema shares: the row is a JSON object whose ``format`` and ``version`` (an
integer: ``true`` and ``1.0`` equal 1 in Python but are not versions) are the schema's; every
field is present unless it is marked ``absent_ok`` (rows written before the field existed);
keys the schema does not name are kept as they are (a row is
checked, not rewritten).

:func:`read_csv_rows` checks the lines of a CSV file (a summary such as ``controller.csv``,
which has no ``format`` or ``version``) with the same fields and rules, a cell typed by its
field (empty: null; numbers only in JSON's ASCII syntax, so ``nan``, ``1_0`` or ``٣`` are
refused).
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from cbfinc import files
from cbfinc.errors import FileFormatError
from cbfinc.infra.row_files import decoded_line, decoded_lines

K = TypeVar("K", bound=Hashable)

#: The kinds of value a field may hold (``custom``: ``test`` decides, ``must`` describes it).
KINDS = ("int", "float", "str", "bool", "choice", "int_list", "object", "custom")


def bad_field(where: str, name: str, must: str, value: Any) -> FileFormatError:
    """The error of a bad row field: ``<where>: <name>: must be <must>, got <value!r>``."""
    return FileFormatError(f"{where}: {name}: must be {must}, got {value!r}")


def _is_int(v: Any, low: float | None) -> bool:
    return (isinstance(v, int) and not isinstance(v, bool)
            and (low is None or v >= low))


@dataclass(frozen=True)
class Field:
    """One field of a row format.

    Attributes:
        name: the JSON key.
        kind: one of :data:`KINDS`.
        doc: what the field means (units in brackets), for the format's documentation.
        low: ``int``, ``float``, ``int_list``: the smallest value allowed (None: no bound).
        above: ``float``: the value must be strictly above ``low`` (a time limit > 0).
        choices: ``choice``: the allowed strings, or a function returning them (looked up
            when a row is checked: the registries live above this layer).
        nullable: ``null`` is allowed.
        absent_ok: the key may be missing (rows written before the field existed; a reader
            takes ``row.get(name)``).
        test: ``custom``: whether a (non-null) value is valid; ``must``: its description.
    """

    name: str
    kind: str
    doc: str = ""
    low: float | None = None
    above: bool = False
    choices: tuple[str, ...] | Callable[[], Sequence[str]] | None = None
    nullable: bool = False
    absent_ok: bool = False
    test: Callable[[Any], bool] | None = None
    must: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Field {self.name}: kind must be one of {', '.join(KINDS)}")
        if (self.kind == "custom") != (self.test is not None):
            raise ValueError(f"Field {self.name}: a test goes with kind 'custom' only")

    def allowed(self) -> tuple[str, ...]:
        """The choices of a ``choice`` field (the function called, if it is one)."""
        c = self.choices() if callable(self.choices) else self.choices
        return tuple(c or ())

    def rule(self) -> str:
        """What a value must be, as the error message and the docs say it."""
        low = "" if self.low is None else f" {'>' if self.above else '>='} {self.low:g}"
        text = {
            "int": f"an integer{low}",
            "float": f"a finite number{low}",
            "str": "a non-empty string",
            "bool": "true or false",
            "int_list": f"a non-empty list of integers{low}",
            "object": "an object",
        }.get(self.kind)
        if self.kind == "choice":
            text = f"one of {', '.join(self.allowed())}"
        elif self.kind == "custom":
            text = self.must
        return str(text) + (" or null" if self.nullable else "")

    def valid(self, v: Any) -> bool:
        """Whether ``v`` (a decoded JSON value, None for null) is a valid value."""
        if v is None:
            return self.nullable
        k = self.kind
        if k == "int":
            return _is_int(v, self.low)
        if k == "float":
            return files.finite_number(v) and (
                self.low is None or (v > self.low if self.above else v >= self.low))
        if k == "str":
            return isinstance(v, str) and bool(v)
        if k == "bool":
            return isinstance(v, bool)
        if k == "choice":
            return isinstance(v, str) and v in self.allowed()
        if k == "int_list":
            return isinstance(v, list) and bool(v) and all(_is_int(x, self.low) for x in v)
        if k == "object":
            return isinstance(v, dict)
        return bool(self.test(v))  # type: ignore[misc]  # custom: __post_init__ checked it


@dataclass(frozen=True)
class Rule:
    """A check across fields, run once every field is valid.

    Attributes:
        field: the field the message names.
        must: what it must be (``"a value exactly when success is true"``).
        holds: ``holds(row)``: whether the row keeps the rule.
    """

    field: str
    must: str
    holds: Callable[[Mapping[str, Any]], bool]


#: The provenance every benchmark row records last (Table I, the arena, the controller bench):
#: what a resume compares before it adds rows to a file.
PROVENANCE_FIELDS = (
    Field("problem_hash", "str", "fingerprint of the problem"),
    Field("model_hash", "str", "fingerprint of the trained files the method loads (null: "
          "none)", nullable=True),
    Field("git_rev", "str", "the code's git revision (null: not known)", nullable=True),
    Field("finished_utc", "str", "the finish time (ISO 8601, UTC)"),
)


def exactly_when(name: str, flag: str = "success") -> Rule:
    """The rule "``name`` is not null exactly when the boolean ``flag`` is true"."""
    return Rule(name, f"a value exactly when {flag} is true",
                lambda r: (r.get(name) is not None) == bool(r[flag]))


@dataclass(frozen=True)
class RowSchema(Generic[K]):
    """A row format: its name, version, fields, rules and the trial a row belongs to.

    Attributes:
        format: the rows' ``format`` field (``"cbfinc.table1_row"``).
        version: the integer ``version`` this cbfinc reads and writes.
        fields: every field but ``format`` and ``version``, in the order they are checked
            (the first bad one is reported) and documented.
        key: the trial (hashable) a valid row belongs to; a file keeps one row per trial.
        order: the sort key of a trial (the order in which the trials run).
        rules: the checks across fields.
    """

    format: str
    version: int
    fields: tuple[Field, ...]
    key: Callable[[Mapping[str, Any]], K]
    order: Callable[[K], Any]
    rules: tuple[Rule, ...] = ()

    def __post_init__(self) -> None:
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names) or {"format", "version"} & set(names):
            raise ValueError(f"{self.format}: field names must be unique and not format/version")

    def check(self, row: Any, where: str) -> dict[str, Any]:
        """``row`` (a decoded JSON value) if it is a valid row of this format.

        Raises:
            FileFormatError: ``<where>: <field>: must be …, got …`` for the first bad field
                (``<where>: <field>: missing (must be …)`` for an absent one).
        """
        if not isinstance(row, dict):
            raise bad_field(where, "row", f"a {self.format} JSON object", type(row).__name__)
        if row.get("format") != self.format:
            raise bad_field(where, "format", repr(self.format), row.get("format"))
        v = row.get("version")
        if type(v) is not int or v != self.version:
            raise bad_field(where, "version", f"the integer {self.version}", v)
        check_fields(self.fields, self.rules, row, where)
        return row

    def checked_lines(self, lines: Iterable[tuple[int, Any]], where: str
                      ) -> list[tuple[int, dict[str, Any]]]:
        """``(line number, row)`` of decoded lines, each checked (``where``: the file, as
        messages name it; a bad row is reported as ``<where>: line <n>: …``)."""
        return [(n, self.check(row, f"{where}: line {n}")) for n, row in lines]

    def read(self, path: str | os.PathLike) -> list[dict[str, Any]]:
        """The valid rows of a rows file (``.jsonl``, or gzip'd ``.jsonl.gz``), one per trial
        (the first row of a repeated trial), sorted by trial.

        A missing ``.jsonl`` has no rows (a run that has not written one yet); a last line
        without its newline (a write cut short) is ignored.

        Raises:
            FileFormatError: the file cannot be read (not a regular file, too large, a missing
                or broken ``.gz``), or a complete line is not valid JSON or not a valid row.
        """
        p = files.as_path(path, "rows file")
        rows: dict[K, dict[str, Any]] = {}
        for _, row in self.checked_lines(decoded_lines(p), f"rows file {p}"):
            rows.setdefault(self.key(row), row)
        return [rows[k] for k in sorted(rows, key=self.order)]

    def read_line(self, path: str | os.PathLike, line: int) -> dict[str, Any]:
        """Line ``line`` (1-based) of a rows file, validated as :meth:`read` validates every
        line (the other lines are not read as JSON).

        Raises:
            FileFormatError: the file cannot be read, has fewer complete lines, or that line
                is not a valid row.
        """
        return read_row_at(path, line, (self,))

    def field_table(self) -> str:
        """The Markdown table of the format's fields (``| field | must be | meaning |``), as
        docs/formats.md shows it."""
        out = ["| field | must be | meaning |", "|---|---|---|",
               f"| `format`, `version` | `\"{self.format}\"`, the integer {self.version} "
               "| the row format |"]
        for f in self.fields:
            must = f.rule() + ("; may be absent" if f.absent_ok else "")
            out.append(f"| `{f.name}` | {must.replace('|', '/')} | {f.doc} |")
        out += [f"| (rule) `{r.field}` | {r.must} | |" for r in self.rules]
        return "\n".join(out)


def check_fields(fields: Sequence[Field], rules: Sequence[Rule], row: Mapping[str, Any],
                 where: str) -> None:
    """Check every field of ``row`` (a mapping of decoded values), then every rule.

    Raises:
        FileFormatError: ``<where>: <field>: must be …, got …`` for the first bad field or
            broken rule, ``<where>: <field>: missing (must be …)`` for an absent field.
    """
    for f in fields:
        if f.name not in row:
            if f.absent_ok:
                continue
            raise FileFormatError(f"{where}: {f.name}: missing (must be {f.rule()})")
        if not f.valid(row[f.name]):
            raise bad_field(where, f.name, f.rule(), row[f.name])
    for r in rules:
        if not r.holds(row):
            raise bad_field(where, r.field, r.must, row.get(r.field))


def read_row_at(path: str | os.PathLike, line: int, schemas: Sequence[RowSchema]
                ) -> dict[str, Any]:
    """Line ``line`` (1-based) of a rows file of any of ``schemas`` (picked by the row's
    ``format``), validated (``cbfinc view --row FILE:LINE`` reads a row through this).

    Raises:
        FileFormatError: the file cannot be read, has fewer complete lines, or that line is
            not a valid row of one of ``schemas``.
    """
    p = files.as_path(path, "rows file")
    where = f"rows file {p}: line {line}"
    row = decoded_line(p, line)
    return schema_of(row, where, schemas).check(row, where)


def schema_of(row: Any, where: str, schemas: Sequence[RowSchema]) -> RowSchema:
    """The schema of ``schemas`` whose format a decoded row names (the only one, when there is
    one: it then says what is wrong with any row).

    Raises:
        FileFormatError: several schemas and the row names none of their formats.
    """
    if len(schemas) == 1:
        return schemas[0]
    fmt = row.get("format") if isinstance(row, dict) else None
    for s in schemas:
        if s.format == fmt:
            return s
    raise bad_field(where, "format", "one of " + ", ".join(s.format for s in schemas), fmt)


# ---------------------------------------------------------------------------------- CSV rows
#: A CSV number cell: JSON's ASCII number syntax (``float`` alone would also take ``nan``,
#: ``1_0`` and other digits than 0-9).
_INT_CELL = re.compile(r"-?(?:0|[1-9][0-9]*)")
_NUMBER_CELL = re.compile(r"-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?")


def _cell(f: Field, text: str) -> Any:
    """A CSV cell as the value of field ``f``: empty is null, a number in JSON's syntax is a
    number; anything else stays text, for the field's check to refuse."""
    if text == "":
        return None
    if f.kind == "int" and _INT_CELL.fullmatch(text):
        return int(text)
    if f.kind == "float" and _NUMBER_CELL.fullmatch(text):
        return float(text)  # 1e400 is inf here, refused as not finite
    return text


def read_csv_rows(path: str | os.PathLike, fields: Sequence[Field], what: str, *,
                  rules: Sequence[Rule] = (), max_bytes: int = 2**24
                  ) -> list[dict[str, Any]]:
    """The rows of a CSV file with a header line, each cell typed by its column's field and
    every row checked as a JSON row is (the same kinds, ranges, rules and messages, with
    ``<what> <path>: line <n>``); columns no field names are ignored.

    Raises:
        FileFormatError: the file cannot be read (not a regular file, larger than
            ``max_bytes``, not UTF-8), lacks a column, has a line of another cell count, or a
            bad cell.
    """
    p = files.as_path(path, what)
    text = files.decode_text(files.read_bytes(p, what, max_bytes=max_bytes), f"{what} {p}")
    reader = csv.DictReader(io.StringIO(text, newline=""))
    out = []
    try:
        header = reader.fieldnames or []
        for f in fields:
            if f.name not in header:
                raise FileFormatError(f"{what} {p}: line 1: {f.name}: missing column")
        for row in reader:
            where = f"{what} {p}: line {reader.line_num}"
            if None in row or None in row.values():
                raise FileFormatError(f"{where}: must have {len(header)} cells")
            typed = {f.name: _cell(f, row[f.name]) for f in fields}
            check_fields(fields, rules, typed, where)
            out.append(typed)
    except csv.Error as exc:
        raise FileFormatError(f"{what} {p}: line {reader.line_num}: not CSV ({exc})") from None
    return out
