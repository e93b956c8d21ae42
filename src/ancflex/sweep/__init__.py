"""Parameter sweeps on Dask distributed: many runs of a scenario, one summary table.

``ancflex.sweep(...)`` (this module is callable) is :func:`ancflex.sweep.runner.sweep`::

    import ancflex
    df = ancflex.sweep("examples/sweep_falling_plate.toml", vary={"materials.soft.E": [5e4, 1e5]})

:func:`ancflex.sweep.map_function` sweeps a Python function (e.g. over the fields of a
configuration dataclass such as the flipping robot's).  ``ancflex sweep SCENARIO`` is the
command line; ``docs/sweep.md`` the guide.  Importing this
package does not import Dask (the ``[sweep]`` table parser is registered with the scenario
loader from :mod:`ancflex.sweep.spec`).
"""
from __future__ import annotations

import sys
import types

__all__ = ["map_function", "read_summary", "run_one", "sweep"]


def sweep(*args, **kwargs):
    """See :func:`ancflex.sweep.runner.sweep`."""
    from .runner import sweep as _sweep
    return _sweep(*args, **kwargs)


def __getattr__(name):
    if name in ("map_function", "read_summary", "run_one", "summary_frame"):
        from . import runner
        return getattr(runner, name)
    raise AttributeError(name)


class _CallableModule(types.ModuleType):
    """``ancflex.sweep`` is both this package and the function :func:`sweep`."""

    def __call__(self, *args, **kwargs):
        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
