"""Overrides of scenario keys: ``KEY=VALUE`` strings applied to the TOML data before validation.

``KEY`` is a dotted path with array indices, as the validator names keys in its errors:
``materials.soft.E``, ``bodies[0].mesh``, ``dynamics.t_end``, ``initial_pose[0].angle``.
``VALUE`` is a TOML value (``1.2e5``, ``[4, 4]``, ``true``, ``"modified"``,
``{axis = [1, 0, 0], angle = 0.1}``); a bare word that is not valid TOML (``modified``) is
taken as a string, so ``--set dynamics.newton=modified`` works without shell quoting.

The overridden data go through the same strict validation as the file itself
(:func:`ancflex.scenarios.loader.parse_scenario`), so a wrong type or range is reported with
the key, and a key the schema does not know is an "unknown key" error naming it.  Missing
tables on the way are created (``dynamics.rho_inf`` in a file without ``rho_inf``); an array
index must exist or be one past the end, which appends an entry (``initial_pose[0].angle=0.1``
in a file without ``[[initial_pose]]``; ``bodies[3]`` in a file with one body is an error
naming ``bodies[3]``).
"""
from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Iterable, Mapping
from typing import Any

from ..errors import ScenarioError

_NAME = re.compile(r'[A-Za-z0-9_-]+|"[^"]*"')
_BARE = re.compile(r"[A-Za-z_][A-Za-z0-9_.:/+-]*")


def parse_key(key: str) -> tuple[str | int, ...]:
    """``'bodies[0].mesh'`` -> ``('bodies', 0, 'mesh')``; raises ScenarioError on bad syntax."""
    s = key.strip()
    parts: list[str | int] = []
    i = 0
    expect_name = True
    while i < len(s):
        if expect_name:
            m = _NAME.match(s, i)
            if not m:
                raise ScenarioError(key, "override key must be a dotted path like "
                                    "'materials.soft.E' or 'bodies[0].mesh'")
            name = m.group(0)
            parts.append(name[1:-1] if name.startswith('"') else name)
            i = m.end()
            expect_name = False
        elif s[i] == ".":
            i += 1
            expect_name = True
        elif s[i] == "[":
            j = s.find("]", i)
            idx = s[i + 1:j] if j > 0 else ""
            if not idx.isdigit():
                raise ScenarioError(key, f"array index must be a non-negative integer, got "
                                    f"[{idx}]")
            parts.append(int(idx))
            i = j + 1
        else:
            raise ScenarioError(key, f"unexpected character {s[i]!r} in the override key")
    if not parts or expect_name:
        raise ScenarioError(key, "override key is empty or ends with '.'")
    return tuple(parts)


def format_key(path: Iterable[str | int]) -> str:
    """Inverse of :func:`parse_key`."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            p = p if re.fullmatch(r"[A-Za-z0-9_-]+", p) else f'"{p}"'
            out += f".{p}" if out else p
    return out


def parse_value(text: str, key: str = "") -> Any:
    """A TOML value from text; a bare word that is not TOML is a string."""
    t = text.strip()
    try:
        return tomllib.loads(f"v = {t}")["v"]
    except tomllib.TOMLDecodeError as exc:
        if _BARE.fullmatch(t):
            return t
        raise ScenarioError(key, f"override value {text!r} is not a TOML value ({exc}); quote "
                            "strings, write lists as [1, 2]") from exc


def _split(item: str) -> tuple[str, str]:
    """Split ``KEY=VALUE`` at the first '=' outside brackets and quotes."""
    depth, quote = 0, False
    for i, ch in enumerate(item):
        if ch == '"':
            quote = not quote
        elif not quote and ch == "[":
            depth += 1
        elif not quote and ch == "]":
            depth -= 1
        elif not quote and depth == 0 and ch == "=":
            return item[:i].strip(), item[i + 1:]
    raise ScenarioError(item, "an override is KEY=VALUE (e.g. materials.soft.E=1.2e5)")


def parse_overrides(overrides) -> list[tuple[tuple[str | int, ...], Any]]:
    """Normalise overrides: a mapping ``{key: value}`` (values as they are), or an iterable of
    ``'KEY=VALUE'`` strings (values parsed as TOML) or ``(key, value)`` pairs."""
    if overrides is None:
        return []
    items = overrides.items() if isinstance(overrides, Mapping) else overrides
    out = []
    for it in items:
        if isinstance(it, str):
            k, v = _split(it)
            out.append((parse_key(k), parse_value(v, k)))
        else:
            k, v = it
            out.append((parse_key(k) if isinstance(k, str) else tuple(k), v))
    return out


def apply_overrides(data: dict, overrides) -> dict:
    """Return a deep copy of the TOML ``data`` with ``overrides`` (see :func:`parse_overrides`)
    set; the caller validates the result."""
    data = copy.deepcopy(data)
    for path, value in parse_overrides(overrides):
        node: Any = data
        for n, p in enumerate(path):
            here = format_key(path[:n + 1])
            last = n == len(path) - 1
            if isinstance(p, int):
                if not isinstance(node, list):
                    raise ScenarioError(here, f"'{format_key(path[:n])}' is not an array; "
                                        "drop the index (in an override)")
                if p == len(node):                  # one past the end: a new entry
                    node.append({} if not last else None)
                if p > len(node) - 1:
                    raise ScenarioError(here, f"index out of range: the scenario has "
                                        f"{len(node)} entr{'y' if len(node) == 1 else 'ies'} "
                                        f"in '{format_key(path[:n])}' (in an override)")
                if last:
                    node[p] = copy.deepcopy(value)
                else:
                    node = node[p]
            else:
                if not isinstance(node, dict):
                    raise ScenarioError(here, f"'{format_key(path[:n])}' is not a table (in "
                                        "an override)")
                if last:
                    node[p] = copy.deepcopy(value)
                else:
                    if p not in node:
                        node[p] = [] if isinstance(path[n + 1], int) else {}
                    node = node[p]
    return data
