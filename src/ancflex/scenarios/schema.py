"""A small strict validator: every key is declared; unknown keys, wrong types and ranges raise
:class:`~ancflex.errors.ScenarioError` naming the dotted key path."""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from ..errors import ScenarioError

_MISSING = object()


class Table:
    """Reads keys from one TOML table and remembers which were read."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, dict):
            raise ScenarioError(path, f"must be a table, got {type(data).__name__}")
        self.data = data
        self.path = path
        self._used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def get(self, name: str, kind, default=_MISSING, *, check: Callable[[Any], str | None] | None = None,
            choices=None):
        self._used.add(name)
        if name not in self.data:
            if default is _MISSING:
                raise ScenarioError(self.key(name), "is required")
            return default
        value = self.data[name]
        value = _coerce(value, kind, self.key(name))
        if choices is not None and value not in choices:
            raise ScenarioError(self.key(name), f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        if check is not None:
            msg = check(value)
            if msg:
                raise ScenarioError(self.key(name), msg)
        return value

    def sub(self, name: str, required: bool = False) -> Table | None:
        self._used.add(name)
        if name not in self.data:
            if required:
                raise ScenarioError(self.key(name), "table is required")
            return None
        return Table(self.data[name], self.key(name))

    def array_of_tables(self, name: str) -> list[Table]:
        self._used.add(name)
        items = self.data.get(name, [])
        if isinstance(items, dict):
            items = [items]
        if not isinstance(items, list):
            raise ScenarioError(self.key(name), "must be an array of tables ([[...]])")
        return [Table(it, f"{self.key(name)}[{i}]") for i, it in enumerate(items)]

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise ScenarioError(self.key(unknown[0]), "unknown key (allowed here: "
                                f"{', '.join(sorted(self._used)) or 'none'}); check its spelling")


def _coerce(value, kind, key):
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(key, f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(key, f"must be finite, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(key, f"must be an integer, got {value!r}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(key, f"must be true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ScenarioError(key, f"must be a string, got {value!r}")
        return value
    if isinstance(kind, tuple) and kind[0] == "vector":
        n = kind[1]
        if not isinstance(value, list) or (n is not None and len(value) != n):
            raise ScenarioError(key, f"must be a list of {n} numbers, got {value!r}")
        return [_coerce(v, float, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(kind, tuple) and kind[0] == "ints":
        n = kind[1]
        if not isinstance(value, list) or (n is not None and len(value) != n):
            raise ScenarioError(key, f"must be a list of {n} integers, got {value!r}")
        return [_coerce(v, int, f"{key}[{i}]") for i, v in enumerate(value)]
    if kind is Any:
        return value
    raise TypeError(kind)


def positive(v) -> str | None:
    return None if v > 0 else f"must be positive, got {v}"


def non_negative(v) -> str | None:
    return None if v >= 0 else f"must be >= 0, got {v}"


def at_least(n):
    return lambda v: None if v >= n else f"must be >= {n}, got {v}"


def all_positive(v) -> str | None:
    return None if all(x > 0 for x in v) else f"entries must be positive, got {v}"


def numeric_array(value, key: str, what: str):
    """``value`` (a TOML number or nested list of numbers) as a finite float array, or a
    :class:`ScenarioError` naming ``key`` and saying what was expected (``what``)."""
    import numpy as np

    def ok(v):
        if isinstance(v, list):
            return all(ok(x) for x in v)
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if not ok(value):
        raise ScenarioError(key, f"must be {what}, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except ValueError:      # ragged nested lists
        raise ScenarioError(key, f"must be {what}, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(key, f"must be finite, got {value!r}")
    return arr
