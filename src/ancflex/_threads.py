"""BLAS thread control.

On these 2-core machines a multithreaded OpenBLAS makes the small dense factorisations of
Newton iterations several times slower (measured: a 300-coordinate static solve 1.6 s with
2 threads, 0.29 s with 1).  Solvers run their loops under :func:`blas_threads`.
"""
from __future__ import annotations

import contextlib
import functools

from threadpoolctl import threadpool_limits

#: BLAS threads inside solver loops; None leaves the library default
SOLVER_BLAS_THREADS: int | None = 1


def blas_threads(n: int | None = None):
    """Context manager limiting BLAS threads to ``n`` (default :data:`SOLVER_BLAS_THREADS`)."""
    n = SOLVER_BLAS_THREADS if n is None else n
    if n is None:
        return contextlib.nullcontext()
    return threadpool_limits(limits=n, user_api="blas")


def single_threaded_blas(fn):
    """Decorator form of :func:`blas_threads`."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with blas_threads():
            return fn(*args, **kwargs)
    return wrapper
