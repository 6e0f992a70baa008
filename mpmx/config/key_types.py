"""The types of the keys of ``input_data.json`` (:data:`mpmx.config.schema.SCHEMA` declares
them): a number, an integer, a choice, a string, a path, a block of keys or a list, with its
default, range and unit, and how a type reads in words."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable


class _Required:
    """Marker for a key without a default."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Ref:
    """A default copied from another key once that key is known, e.g. the mesh origin."""

    block: str
    key: str


@dataclass(frozen=True)
class Range:
    """Bounds on a number: ``gt``/``ge`` below, ``lt``/``le`` above (None = unbounded)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def contains(self, x: float) -> bool:
        """True when ``x`` satisfies every bound."""
        return ((self.gt is None or x > self.gt) and (self.ge is None or x >= self.ge)
                and (self.lt is None or x < self.lt) and (self.le is None or x <= self.le))

    def __str__(self) -> str:
        if self.ge is not None and self.le is not None:
            return f"between {_fmt(self.ge)} and {_fmt(self.le)}"
        parts = [f"{op} {_fmt(v)}" for op, v in
                 ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le)) if v is not None]
        return " and ".join(parts)


@dataclass(frozen=True)
class Key:
    """One key of the input file.

    ``kind`` is one of ``number`` (int or float, stored as float), ``integer``, ``string``,
    ``choice`` (a string from ``choices``), ``path`` (a non-empty file or folder name),
    ``object`` (nested ``fields``) or ``list`` (a non-empty list of ``item``).
    An optional ``object`` whose default is ``{}`` is filled with its fields' defaults when
    absent; with default ``None`` it stays ``None`` (e.g. no rigid body).
    """

    kind: str
    description: str
    default: Any = REQUIRED
    unit: str = ""
    range: Range | None = None
    choices: tuple[str, ...] = ()
    suffix: str = ""
    fields: dict[str, Key] = field(default_factory=dict)
    item: Key | None = None

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


# Small constructors so that the table below reads as a table.

def number(description: str, default: Any = REQUIRED, *, unit: str = "", gt: float | None = None,
           ge: float | None = None, lt: float | None = None, le: float | None = None) -> Key:
    """A real number (an int is accepted and stored as float)."""
    bounds = Range(gt, ge, lt, le) if (gt, ge, lt, le) != (None,) * 4 else None
    return Key("number", description, default, unit, bounds)


def integer(description: str, default: Any = REQUIRED, *, ge: int | None = None,
            le: int | None = None) -> Key:
    """A whole number (an integral float such as 20.0 is accepted)."""
    bounds = Range(ge=ge, le=le) if (ge, le) != (None, None) else None
    return Key("integer", description, default, range=bounds)


def choice(description: str, choices: tuple[str, ...], default: Any = REQUIRED) -> Key:
    """One string out of ``choices`` (case-sensitive)."""
    return Key("choice", description, default, choices=choices)


def text(description: str, default: Any = REQUIRED) -> Key:
    """A free string."""
    return Key("string", description, default)


def path(description: str, default: Any = REQUIRED, *, suffix: str = "") -> Key:
    """A file or folder name; ``suffix`` (e.g. ``.stl``) is checked case-insensitively."""
    return Key("path", description, default, suffix=suffix)


def block(description: str, fields: dict[str, Key], default: Any = REQUIRED) -> Key:
    """A JSON object with the keys ``fields``."""
    return Key("object", description, default, fields=fields)


def list_of(description: str, item: Key, default: Any = REQUIRED) -> Key:
    """A non-empty JSON list whose entries all follow ``item``."""
    return Key("list", description, default, item=item)


def _xyz(make: Callable[[str], Key], name: str) -> dict[str, Key]:
    """The three keys ``name x``, ``name y``, ``name z`` built by ``make(axis)``."""
    return {f"{name} {a}": make(a) for a in "xyz"}


def _fmt(x: Any) -> str:
    """A number as a person would write it: 50.0 -> 50, 1e-09 stays 1e-09."""
    if isinstance(x, float) and math.isfinite(x) and x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def describe_type(key: Key) -> str:
    """The expected type in words, e.g. ``a number > 0`` or ``one of 'yes', 'no'``."""
    if key.kind == "choice":
        return "one of " + ", ".join(f"'{c}'" for c in key.choices)
    noun = {"number": "a number", "integer": "an integer", "string": "a string",
            "path": "a non-empty string" + (f" ending in '{key.suffix}'" if key.suffix else ""),
            "object": "an object", "list": "a non-empty list"}[key.kind]
    return f"{noun} {key.range}" if key.range and str(key.range) else noun
