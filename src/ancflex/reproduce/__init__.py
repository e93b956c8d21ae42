"""One command per example of the seed: ``ancflex reproduce NAME``.

Each entry builds its models from documented, configurable parameters, runs them, and writes
figures, results files and a JSON summary into an output directory.
"""
from __future__ import annotations

from collections.abc import Callable

#: name -> (module, function, one-line description)
EXAMPLES: dict[str, tuple[str, str, str]] = {
    "falling-plate": ("ancflex.reproduce.falling_plate", "run",
                      "seed Fig. 2: a pinned plate falling under gravity, full (108 DOF) vs reduced (33 DOF)"),
    "net": ("ancflex.reproduce.net", "run",
            "seed Fig. 4: a body hits a corner-supported net at its centre (A) or an edge midpoint (B)"),
    "flipping-robot": ("ancflex.reproduce.robot", "run",
                       "seed Figs. 5-6: a self-excited phosphor-bronze strip that lands its tip, latches and flips"),
}


def get(name: str) -> Callable:
    import importlib

    from ..errors import InputError
    if name not in EXAMPLES:
        raise InputError(f"unknown example '{name}'; available: {', '.join(sorted(EXAMPLES))}")
    mod, fn, _ = EXAMPLES[name]
    return getattr(importlib.import_module(mod), fn)
