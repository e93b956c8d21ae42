"""Newton iteration parts shared by the implicit integrators.

* named tuning constants (as in ``scipy.integrate._ivp.radau``),
* :class:`LinearSolver`: one factorisation of a (saddle-point) iteration matrix, dense
  (``scipy.linalg.lu_factor``) or sparse (``scipy.sparse.linalg.splu``), chosen by
  :func:`choose_linear_solver`,
* :func:`weighted_max_norm`: the scaled norm used by the convergence test,
* :class:`NewtonFailure`: raised by an integrator's step attempt; the base class turns it
  into a step-size reduction or, when it cannot recover, into a failed run / ConvergenceError.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SingularSystemError

#: Maximum Newton iterations per step attempt (full Newton converges in 2-4 on smooth
#: problems; modified Newton needs a few more).
NEWTON_MAXITER = 10
#: Default relative and absolute tolerances of the weighted increment/residual norms.
NEWTON_RTOL = 1e-8
NEWTON_ATOL = 1e-10
#: A scaled residual below this value is accepted whatever the last increment was (the
#: residual, divided by the diagonal of the iteration matrix, estimates the next increment).
NEWTON_RESIDUAL_ONLY = 1e-3
#: Modified Newton refreshes the Jacobian when the contraction rate of the increments
#: exceeds this value (or after ``NEWTON_REFRESH_ITER`` iterations without convergence).
NEWTON_REFRESH_RATE = 0.5
NEWTON_REFRESH_ITER = 4
#: An increment larger than this factor times the previous one is divergence.
NEWTON_DIVERGENCE_RATE = 2.0
#: Systems with ``ndof + m`` up to this size use dense LU even when the matrices are sparse
#: (dense LAPACK is faster than SuperLU for small systems; see benchmarks/bench_integrator.py).
DENSE_MAX_SIZE = 200


class NewtonFailure(Exception):
    """A step attempt failed (no convergence, divergence, non-finite values).

    Internal: caught by :meth:`ancflex.integrate.base.Integrator.step`.
    """

    def __init__(self, message: str, *, t: float, residual: float = float("nan"),
                 iterations: int = 0, q: np.ndarray | None = None):
        super().__init__(message)
        self.message = message
        self.t = t
        self.residual = residual
        self.iterations = iterations
        self.q = q


def weighted_max_norm(x: np.ndarray, w: np.ndarray | float) -> float:
    """``max_i |x_i| w_i`` (0 for an empty vector)."""
    if x.size == 0:
        return 0.0
    return float(np.max(np.abs(x) * w))


#: SuperLU options for the (structurally symmetric) iteration matrices: minimum degree on
#: A^T + A with diagonal pivoting first is 3-6x faster than the default COLAMD ordering on
#: plate meshes of 16 x 16 and up (benchmarks/bench_dynamics.py), same residual
SPLU_OPTIONS = {"permc_spec": "MMD_AT_PLUS_A", "diag_pivot_thresh": 0.0,
                "options": {"SymmetricMode": True}}


def choose_linear_solver(option: str, size: int, *matrices) -> str:
    """Return ``'dense'`` or ``'sparse'``.

    ``option='auto'`` picks sparse when any matrix is a SciPy sparse matrix and
    ``size > DENSE_MAX_SIZE``, dense otherwise.
    """
    if option not in ("auto", "dense", "sparse"):
        raise ValueError(f"linear_solver must be 'auto', 'dense' or 'sparse', got {option!r}")
    if option != "auto":
        return option
    any_sparse = any(sp.issparse(A) for A in matrices if A is not None)
    return "sparse" if (any_sparse and size > DENSE_MAX_SIZE) else "dense"


def to_dense(A) -> np.ndarray:
    return A.toarray() if sp.issparse(A) else np.asarray(A, dtype=float)


class LinearSolver:
    """LU factorisation of a square matrix with a ``solve(b)`` method.

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
    kind : {'dense', 'sparse'}
    what : str
        Used in the error message when ``A`` is singular.
    """

    def __init__(self, A, kind: str, what: str = "iteration matrix"):
        self.kind = kind
        n = A.shape[0]
        if kind == "sparse":
            try:
                self._lu = spla.splu(sp.csc_matrix(A), **SPLU_OPTIONS)
            except RuntimeError as exc:  # "Factor is exactly singular"
                raise SingularSystemError(f"singular {what} ({n} x {n}): {exc}") from exc
            self._solve = self._lu.solve
        else:
            Ad = to_dense(A)
            lu, piv = sla.lu_factor(Ad, check_finite=False)
            d = np.abs(np.diag(lu))
            if n and (d.min() == 0.0 or d.min() <= 1e-14 * d.max()):
                raise SingularSystemError(
                    f"singular {what} ({n} x {n}): pivot ratio {d.min() / max(d.max(), 1e-300):.1e}"
                    " (rank-deficient constraint Jacobian or mass matrix?)")
            self._lu = (lu, piv)
            self._solve = lambda b: sla.lu_solve(self._lu, b, check_finite=False)

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._solve(b)


def saddle_matrix(A, B, kind: str):
    """``[[A, B^T], [B, 0]]`` (``B`` may have zero rows) as dense array or CSC matrix."""
    m = B.shape[0] if B is not None else 0
    if kind == "sparse":
        A = sp.csc_matrix(A)
        if m == 0:
            return A
        B = sp.csr_matrix(B)
        return sp.bmat([[A, B.T], [B, None]], format="csc")
    A = to_dense(A)
    if m == 0:
        return A
    B = to_dense(B)
    return np.block([[A, B.T], [B, np.zeros((m, m))]])
