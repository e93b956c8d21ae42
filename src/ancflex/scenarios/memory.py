"""Refuse a model that cannot fit in memory before building it.

A 2000 x 2000 plate mesh used to allocate for a minute and then die with a ``MemoryError``
traceback.  The estimate here is per body, from the element count and the quadrature, with
per-element costs measured on this code (``tracemalloc`` peak of building the model and one
force-and-tangent evaluation: plate about 180 kB per element, nearly independent of the
Gauss rule thanks to sum factorisation; cable 13 kB; 24-DOF beam 40 kB plus 7 kB per Gauss
point).  It is deliberately rough (within a factor of about 2): it only has to tell a model
that fits from one that is hundreds of times too large.
"""
from __future__ import annotations

import os

from ..errors import ScenarioError

#: family -> (bytes per element, bytes per element and Gauss point), measured (module docstring)
PER_ELEMENT = {"plate": (1.8e5, 90.0), "cable": (1.35e4, 90.0), "beam3d": (4.0e4, 6.9e3)}
#: refuse when the estimate exceeds this fraction of the memory available now
AVAILABLE_FRACTION = 0.8
#: set to 1 to build the model whatever the estimate (the CLI's ``ancflex --insist``)
INSIST_ENV = "ANCFLEX_INSIST"


def available_memory() -> int | None:
    """Bytes of memory available now (``MemAvailable`` of ``/proc/meminfo``), or None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _fmt(n: float) -> str:
    for unit, s in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= s:
            return f"{n / s:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


def estimate_body_memory(family: str, n_elements: int, gauss_points: int,
                         gauss_1d: int) -> float:
    """Estimated peak bytes of a body of ``n_elements`` elements of ``family`` with
    ``gauss_points`` quadrature points per element (``gauss_1d`` per direction: the Gauss rule
    itself is computed from a dense ``gauss_1d``-square matrix)."""
    base, per_qp = PER_ELEMENT[family]
    return n_elements * (base + per_qp * gauss_points) + 24.0 * gauss_1d ** 2


def check_body_memory(key: str, quadrature_key: str, family: str, n_elements: int,
                      gauss_points: int, gauss_1d: int) -> None:
    """Raise :class:`ScenarioError` when the body cannot fit in memory, naming ``key`` (the
    mesh size) or ``quadrature_key``, whichever makes most of the estimate."""
    need = estimate_body_memory(family, n_elements, gauss_points, gauss_1d)
    base = estimate_body_memory(family, n_elements, 0, 0)
    if need > 2 * base:
        key = quadrature_key
    if os.environ.get(INSIST_ENV, "") not in ("", "0"):
        return
    avail = available_memory()
    if avail is None or need <= AVAILABLE_FRACTION * avail:
        return
    raise ScenarioError(key, f"this body needs about {_fmt(need)} of memory ({n_elements:,} "
                             f"{family} elements, {gauss_points} Gauss points each), but only "
                             f"{_fmt(avail)} is free: use a coarser mesh or fewer Gauss points "
                             f"(or, to try anyway, `ancflex --insist ...` or {INSIST_ENV}=1)")
