"""One schema mechanism for every config file: declared fields, one check, one error format.

Every loader (``hifi/config.py``, ``hifi/vehicle/airframe.py``, ``hifi/diagnosis/faults.py``,
``hifi/contingency/config.py``, ``model/config.py``, ``campaign/spec.py``,
``analysis/robustness.py``) declares its file as a :class:`Table` of fields and calls
:func:`check` on the parsed TOML before building its dataclasses. :func:`check` rejects, with one
:class:`~uascma.errors.ConfigError` naming the file and the dotted key
(``battery.cell_capacity_ah``; a list item as ``rotor_azimuth_deg[2]``; a key that is not a
bare TOML key in double quotes):

* an unknown key (checked before the missing ones, so a misspelt key is named as written);
* a missing key: **the schema holds no defaults** (docs/reliability.md, "Configuration"): a
  config file is complete and each number lives in it, with its source in the comment. A field
  declared ``optional`` may be absent and then reads as ``None``, which means "not set here":
  the value comes from somewhere else that is named in the field's doc (another config, the
  solver's own settings), never from a number typed in the schema (a ``None`` value, which TOML
  cannot write but a mapping built in Python can, reads as absent);
* a number that is a bool, a string, ``nan`` or ``inf``, or outside its range;
* a value of the wrong type (a table where a number goes, a number where a list goes ...).

Each field carries its unit (``unit``) and what it means (``doc``); the sources of the numbers
stay in the shipped TOML's comments. :func:`reference` renders a schema as a Markdown table.

Why not pydantic: it would do the same checks, but importing it and building two small models
costs about 0.3 s in a process that already holds numpy and the loaders, a third of the 1 s
target of a warm ``uascma fly``, where this module checks ``hifi.toml`` in 0.2 ms
(``benchmarks/bench_config.py``; BENCHMARKS.md, "Config layer"); and its errors would still have
to be rewritten into the one-line format. This module is only what the configs need.
"""

from __future__ import annotations

import math
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from uascma.errors import ConfigError
from uascma.validate import P_OBS_HIGH, P_OBS_LOW

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def join(where: str, key: str | int) -> str:
    """The dotted key of ``key`` inside ``where`` (a list index as ``[i]``, a key that is not a
    bare TOML key in double quotes, as TOML writes it)."""
    if isinstance(key, int):
        return f"{where}[{key}]"
    part = key if _BARE_KEY.match(key) else '"' + key.replace('"', '\\"') + '"'
    return f"{where}.{part}" if where else part


def _fmt(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _shown(value: Any) -> str:
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "a list"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass(frozen=True)
class Field(ABC):
    """Base of every schema node: what it means, and whether it may be absent."""

    doc: str = ""
    optional: bool = False

    @abstractmethod
    def describe(self) -> str:
        """What the field takes, for the messages ("a finite number in (0, 1000]")."""

    @abstractmethod
    def check(self, value: Any, key: str, path: str | None) -> Any:
        """The checked value, or one ConfigError naming ``path`` and the dotted ``key``."""

    def fail(self, value: Any, key: str, path: str | None) -> ConfigError:
        """The one error of a value that is not what this field takes."""
        return ConfigError(f"must be {self.describe()}, got {_shown(value)}", key=key, path=path)


def _range(ge: float | None, gt: float | None, le: float | None, lt: float | None) -> str:
    lo = ge if ge is not None else gt
    hi = le if le is not None else lt
    if lo is not None and hi is not None:
        return (f" in {'[' if ge is not None else '('}{_fmt(lo)}, {_fmt(hi)}"
                f"{']' if le is not None else ')'}")
    if lo is not None:
        return f" {'>=' if ge is not None else '>'} {_fmt(lo)}"
    if hi is not None:
        return f" {'<=' if le is not None else '<'} {_fmt(hi)}"
    return ""


@dataclass(frozen=True)
class Num(Field):
    """A finite real number (an int or a float in the TOML, never a bool), read as a float,
    in the range the bounds give (``ge``/``gt`` below, ``le``/``lt`` above)."""

    unit: str = ""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None

    def describe(self) -> str:
        """What the field takes (see :meth:`Field.describe`)."""
        return "a finite number" + _range(self.ge, self.gt, self.le, self.lt)

    def check(self, value: Any, key: str, path: str | None) -> float:
        """The checked value (see :meth:`Field.check`)."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(value, key, path)
        try:
            v = float(value)
        except OverflowError:  # an integer too large for a float
            raise self.fail(value, key, path) from None
        if (not math.isfinite(v) or (self.ge is not None and v < self.ge)
                or (self.gt is not None and v <= self.gt) or (self.le is not None and v > self.le)
                or (self.lt is not None and v >= self.lt)):
            raise self.fail(value, key, path)
        return v


def Prob(doc: str = "", **kw: Any) -> Num:
    """A probability: a finite number in [0, 1]."""
    return Num(doc=doc, unit="-", ge=0.0, le=1.0, **kw)


def PObs(doc: str = "", **kw: Any) -> Num:
    """An observation accuracy ``P_o``: in :data:`uascma.validate.P_OBS_RANGE`, ``(0.5, 1]``."""
    return Num(doc=doc, unit="-", gt=P_OBS_LOW, le=P_OBS_HIGH, **kw)


@dataclass(frozen=True)
class Int(Field):
    """A whole number (a TOML integer, not a float, not a bool) in ``[ge, le]``."""

    unit: str = ""
    ge: int | None = None
    le: int | None = None

    def describe(self) -> str:
        """What the field takes (see :meth:`Field.describe`)."""
        return "an integer" + _range(self.ge, None, self.le, None)

    def check(self, value: Any, key: str, path: str | None) -> int:
        """The checked value (see :meth:`Field.check`)."""
        if (isinstance(value, bool) or not isinstance(value, int)
                or (self.ge is not None and value < self.ge)
                or (self.le is not None and value > self.le)):
            raise self.fail(value, key, path)
        return value


@dataclass(frozen=True)
class Bool(Field):
    """``true`` or ``false``."""

    def describe(self) -> str:
        """What the field takes (see :meth:`Field.describe`)."""
        return "true or false"

    def check(self, value: Any, key: str, path: str | None) -> bool:
        """The checked value (see :meth:`Field.check`)."""
        if not isinstance(value, bool):
            raise self.fail(value, key, path)
        return value


@dataclass(frozen=True)
class Str(Field):
    """A string; one of ``choices`` if given; not empty if ``nonempty``."""

    choices: tuple[str, ...] | None = None
    nonempty: bool = False

    def describe(self) -> str:
        """What the field takes (see :meth:`Field.describe`)."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        return "a non-empty string" if self.nonempty else "a string"

    def check(self, value: Any, key: str, path: str | None) -> str:
        """The checked value (see :meth:`Field.check`)."""
        if (not isinstance(value, str) or (self.choices is not None and value not in self.choices)
                or (self.nonempty and not value)):
            raise self.fail(value, key, path)
        return value


@dataclass(frozen=True)
class List(Field):
    """A list of ``item``; its length in ``[min_len, max_len]``; no value twice if ``unique``."""

    item: Field = field(default_factory=Num)
    min_len: int = 0
    max_len: int | None = None
    unique: bool = False

    def describe(self) -> str:
        """What the field takes (see :meth:`Field.describe`)."""
        if self.max_len is not None and self.max_len == self.min_len:
            n = f"{self.min_len} "
        elif self.max_len is not None:
            n = f"{self.min_len} to {self.max_len} "
        elif self.min_len == 1:
            n = "a non-empty "
        else:
            n = f"at least {self.min_len} " if self.min_len else ""
        return f"a list of {n}items, each {self.item.describe()}"

    def check(self, value: Any, key: str, path: str | None) -> list[Any]:
        """The checked value (see :meth:`Field.check`)."""
        if (not isinstance(value, list) or len(value) < self.min_len
                or (self.max_len is not None and len(value) > self.max_len)):
            raise self.fail(value, key, path)
        out = [self.item.check(v, join(key, i), path) for i, v in enumerate(value)]
        if self.unique:
            seen = []
            for i, v in enumerate(out):
                if v in seen:
                    raise ConfigError(f"lists {_shown(v)} twice", key=join(key, i), path=path)
                seen.append(v)
        return out


@dataclass(frozen=True)
class Table(Field):
    """A table with the keys ``fields`` (each required unless declared ``optional``)."""

    fields: Mapping[str, Field] = field(default_factory=dict)

    def describe(self) -> str:
        """What the field takes (see :meth:`Field.describe`)."""
        return "a table"

    def check(self, value: Any, key: str, path: str | None) -> dict[str, Any]:
        """The checked value (see :meth:`Field.check`)."""
        if not isinstance(value, Mapping):
            raise self.fail(value, key, path)
        for k in value:
            if k not in self.fields:
                allowed = ", ".join(sorted(self.fields))
                raise ConfigError(f"unknown key (expected one of: {allowed})", key=join(key, k),
                                  path=path)
        out: dict[str, Any] = {}
        for k, f in self.fields.items():  # in the declared order: missing or bad, the first
            if k not in value or (f.optional and value[k] is None):
                if not f.optional:
                    raise ConfigError(f"missing (expected {f.describe()})", key=join(key, k),
                                      path=path)
                out[k] = None
            else:
                out[k] = f.check(value[k], join(key, k), path)
        return out


@dataclass(frozen=True)
class Map(Field):
    """A table whose keys are not fixed (factor rows, named ranges): each key matches ``keys``
    (a check returning an error message or ``None``), each value is a ``value``."""

    value: Field = field(default_factory=Num)
    keys: Callable[[str], str | None] | None = None
    min_len: int = 0

    def describe(self) -> str:
        """What the field takes (see :meth:`Field.describe`)."""
        return f"a table of {self.value.describe()}"

    def check(self, value: Any, key: str, path: str | None) -> dict[str, Any]:
        """The checked value (see :meth:`Field.check`)."""
        if not isinstance(value, Mapping) or len(value) < self.min_len:
            raise self.fail(value, key, path)
        out = {}
        for k, v in value.items():
            problem = self.keys(k) if self.keys is not None else None
            if problem:
                raise ConfigError(problem, key=join(key, k), path=path)
            out[k] = self.value.check(v, join(key, k), path)
        return out


def check(schema: Table, data: Any, path: str | None) -> dict[str, Any]:
    """Validate a parsed config file against its schema; the checked values (numbers as floats,
    an absent optional key as ``None``).

    Raises:
        ConfigError: the first problem, naming ``path`` and the dotted key.
    """
    return schema.check(data, "", path)


def interval(values: list[float], key: str, path: str | None) -> tuple[float, float]:
    """A ``[min, max]`` pair (already checked as two numbers) with min <= max."""
    a, b = values
    if a > b:
        raise ConfigError(f"[{_fmt(a)}, {_fmt(b)}] has min > max", key=key, path=path)
    return a, b


def reference(schema: Table, where: str = "") -> list[tuple[str, str, str, str]]:
    """The fields of a schema as rows ``(dotted key, what it takes, unit, doc)``, tables first
    by their fields."""
    rows: list[tuple[str, str, str, str]] = []
    for k, f in schema.fields.items():
        name = join(where, k)
        if isinstance(f, Table):
            rows.extend(reference(f, name))
            continue
        what = f.describe() + (" (optional)" if f.optional else "")
        unit = getattr(f.item if isinstance(f, List) else f, "unit", "")
        rows.append((name, what, unit, f.doc))
    return rows
