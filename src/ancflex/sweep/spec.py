"""The ``[sweep]`` scenario table and the list of runs it defines.

Keys (all optional; ``ancflex sweep`` options and :func:`ancflex.sweep` arguments add to them)
------------------------------------------------------------------------------------------------
``out``            output directory (default ``<scenario stem>_sweep``)
``grid``           ``{KEY = [values], ...}``: the Cartesian product of the lists (first key
                   slowest)
``zip``            ``{KEY = [values], ...}``: lists of one length, taken together (run i gets
                   the i-th value of every list); one axis of the product
``[sweep.random]`` ``n`` samples, ``seed`` (default 0), ``ranges = {KEY = [lo, hi]}``,
                   ``log = [KEY, ...]`` (sampled uniformly in log10): a scrambled Latin
                   hypercube (``scipy.stats.qmc.LatinHypercube``); one axis of the product
``[[sweep.probes]]``  what each run records beside the standard columns (see
                   :mod:`ancflex.sweep.probes`)
``results``        true (default): every run writes ``run_NNNN/results.h5``; false: only
                   ``row.json`` and the summary

``KEY`` is an override key (:mod:`ancflex.scenarios.overrides`): ``"materials.soft.E"``,
``"bodies[0].mesh"``; quote keys with dots or brackets in TOML (unquoted dotted keys also
work: they nest and are flattened back).  The runs are grid x zip x random, in that order.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import ScenarioError
from ..scenarios.loader import section
from ..scenarios.overrides import format_key, parse_key
from ..scenarios.schema import Table, at_least, non_negative

PROBE_TYPES = ("position", "max", "min", "event")


def _flatten(d: Any, key: str, prefix: str = "") -> dict[str, Any]:
    """``{'materials': {'soft': {'E': [..]}}}`` -> ``{'materials.soft.E': [..]}``."""
    if not isinstance(d, dict):
        raise ScenarioError(key, f"must be a table of KEY = [values], got {d!r}")
    out: dict[str, Any] = {}
    for k, v in d.items():
        full = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(_flatten(v, key, full))
        else:
            out[full] = v
    for k in out:
        parse_key(k)                 # syntax check, error names the key
    return out


def _axis_table(t: Table, name: str) -> dict[str, list]:
    raw = t.get(name, Any, None)
    if raw is None:
        return {}
    axes = _flatten(raw, t.key(name))
    for k, v in axes.items():
        if not isinstance(v, list) or not v:
            raise ScenarioError(f"{t.key(name)}.{k}", "must be a non-empty list of values")
    return axes


def _probe(t: Table, i: int) -> dict:
    p = {"type": t.get("type", str, choices=PROBE_TYPES), "key": t.path}
    p["name"] = t.get("name", str, f"{p['type']}{i}")
    if p["type"] == "position":
        p["body"] = t.get("body", str)
        p["node"] = t.get("node", Any)
        p["times"] = t.get("times", ("vector", None))
        if not p["times"]:
            raise ScenarioError(t.key("times"), "give at least one time")
    elif p["type"] in ("max", "min"):
        p["body"] = t.get("body", str, None)
        p["nodes"] = t.get("nodes", Any, None)
        p["of"] = t.get("of", str, "z", choices=("x", "y", "z", "displacement", "speed"))
    else:
        p["event"] = t.get("event", str)
    t.finish()
    return p


@section("sweep")
def _sweep_section(t: Table) -> dict:
    if not t.data:
        return {}
    out = {"out": t.get("out", str, None), "grid": _axis_table(t, "grid"),
           "zip": _axis_table(t, "zip"), "results": t.get("results", bool, True),
           "random": None, "probes": []}
    rt = t.sub("random")
    if rt is not None:
        out["random"] = {"n": rt.get("n", int, check=at_least(1)),
                         "seed": rt.get("seed", int, 0, check=non_negative),
                         "ranges": _axis_table(rt, "ranges"),
                         "log": rt.get("log", Any, [])}
        _check_random(out["random"], rt.path)
        rt.finish()
    out["probes"] = [_probe(p, i) for i, p in enumerate(t.array_of_tables("probes"))]
    names = [p["name"] for p in out["probes"]]
    if len(set(names)) != len(names):
        raise ScenarioError(t.key("probes"), f"probe names must differ, got {names}")
    return out


def _check_random(r: dict, key: str) -> None:
    if not r["ranges"]:
        raise ScenarioError(key + ".ranges", "give at least one KEY = [lo, hi]")
    for k, v in r["ranges"].items():
        ok = (len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                  for x in v) and v[0] <= v[1])
        if not ok:
            raise ScenarioError(f"{key}.ranges.{k}", f"must be [lo, hi] with lo <= hi, got {v!r}")
    log = r["log"]
    if not isinstance(log, list) or not all(k in r["ranges"] for k in log):
        raise ScenarioError(key + ".log", f"must be a list of keys of ranges, got {log!r}")
    for k in log:
        if not r["ranges"][k][0] > 0:
            raise ScenarioError(f"{key}.ranges.{k}", "a log-sampled range must be positive")


@dataclass
class SweepSpec:
    """Axes of a sweep (merged from the ``[sweep]`` table and the caller's arguments)."""

    grid: dict[str, list] = field(default_factory=dict)
    zip: dict[str, list] = field(default_factory=dict)
    random: dict | None = None
    probes: list[dict] = field(default_factory=list)

    def keys(self) -> list[str]:
        return (list(self.grid) + list(self.zip)
                + (list(self.random["ranges"]) if self.random else []))

    def runs(self) -> list[dict[str, Any]]:
        """The parameter sets, one dict ``{key: value}`` per run, in run order."""
        for k in self.keys():
            parse_key(k)
        dup = {k for k in self.keys() if self.keys().count(k) > 1}
        if dup:
            raise ScenarioError(sorted(dup)[0], "is varied by two sweep axes (grid, zip, random)")
        axes: list[list[dict]] = []
        for k, vals in self.grid.items():
            axes.append([{k: v} for v in vals])
        if self.zip:
            lens = {k: len(v) for k, v in self.zip.items()}
            if len(set(lens.values())) > 1:
                raise ScenarioError("sweep.zip", f"zipped lists must have one length, got {lens}")
            n = next(iter(lens.values()))
            axes.append([{k: v[i] for k, v in self.zip.items()} for i in range(n)])
        if self.random:
            axes.append(latin_hypercube(self.random))
        return [dict(itertools.chain.from_iterable(d.items() for d in combo))
                for combo in itertools.product(*axes)]


def latin_hypercube(r: dict) -> list[dict[str, float]]:
    """``r['n']`` samples of ``r['ranges']`` (log10-uniform for keys in ``r['log']``)."""
    from scipy.stats import qmc
    keys = list(r["ranges"])
    u = qmc.LatinHypercube(d=len(keys), seed=r.get("seed", 0)).random(r["n"])
    out = []
    for row in u:
        s = {}
        for j, k in enumerate(keys):
            lo, hi = (float(x) for x in r["ranges"][k])
            if k in r.get("log", []):
                s[k] = 10.0 ** (math.log10(lo) + row[j] * (math.log10(hi) - math.log10(lo)))
            else:
                s[k] = lo + row[j] * (hi - lo)
        out.append(s)
    return out


def canonical_key(key: str) -> str:
    """One spelling per key (``bodies[0].mesh``), used as the column name."""
    return format_key(parse_key(key))
