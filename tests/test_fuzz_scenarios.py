"""Property-based fuzzing of scenario tables: whatever a user writes, the outcome is a model or
a clear error (an :class:`~ancflex.errors.AncflexError` naming what is wrong), never a
traceback from inside the library."""
from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from ancflex.errors import AncflexError  # noqa: E402
from ancflex.scenarios import build_run, build_system, parse_scenario  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
BASES = [tomllib.loads((EXAMPLES / name).read_text()) for name in
         ("falling_plate.toml", "cable_cantilever.toml", "net_impact.toml",
          "falling_plate_reduced.toml")]

# values a user might type; integers stay small so that a valid mesh stays cheap to build
scalars = st.one_of(
    st.integers(-3, 8), st.sampled_from([0.0, -1.0, 1e-300, 1e300, math.inf, -math.inf, math.nan,
                                         0.5, 2.5, 1e5]),
    st.booleans(), st.sampled_from(["", "pin", "clamp", "corner_00", "all", "x", "edge_x0"]))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(["a", "E", "type", "nodes"]),
                                                 inner, max_size=3)), max_leaves=6)


def _paths(node, prefix=()):
    """Every (container, key) in a TOML document."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield node, k
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield node, i
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated(draw):
    doc = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 3))):
        places = list(_paths(doc))
        container, key = draw(st.sampled_from(places))
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "replace":
            container[key] = draw(values)
        elif action == "delete":
            del container[key]
        elif isinstance(container, dict):
            container[draw(st.sampled_from(["extra", "E", "mesh", "h", "t_end", "nodes"]))] = \
                draw(values)
    return doc


@settings(max_examples=120, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated())
def test_every_scenario_gives_a_model_or_a_clear_error(doc):
    try:
        sc = parse_scenario(doc)
        if sc.sections.get("dynamics"):
            build_run(sc)
        else:
            from ancflex.scenarios import build_model
            build_system(sc, build_model(sc))
    except AncflexError as exc:
        msg = str(exc)
        assert msg and "Traceback" not in msg
        assert msg.count("scenario key") <= 1, msg      # one key named once
