"""Linear algebra shared by the solvers: the saddle-point system and constraint elimination."""
from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SingularSystemError

#: below this many unknowns a dense LU is faster than SuperLU
DENSE_LIMIT = 200
#: below this reciprocal condition number a dense matrix counts as singular
RCOND_SINGULAR = 1e-17


def is_sparse(A) -> bool:
    return sp.issparse(A)


def saddle_matrix(K, Cq):
    """``[[K, Cq^T], [Cq, 0]]``: sparse when K is sparse, dense when K is dense."""
    m = Cq.shape[0]
    if not is_sparse(K) and is_sparse(Cq):
        Cq = Cq.toarray()
    if is_sparse(K):
        return sp.csc_array(sp.bmat([[sp.csr_array(K), sp.csr_array(Cq).T],
                                     [sp.csr_array(Cq), None]], format="csc")) if m else sp.csc_array(K)
    Cq = np.asarray(Cq)
    return np.block([[K, Cq.T], [Cq, np.zeros((m, m))]]) if m else np.asarray(K)


class Factorized:
    """LU factors of a square matrix, dense or sparse by size; raises SingularSystemError."""

    def __init__(self, A, what: str = "system matrix"):
        n = A.shape[0]
        self.what = what
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", sla.LinAlgWarning)
                if not is_sparse(A) or n <= DENSE_LIMIT:
                    Ad = A.toarray() if is_sparse(A) else np.asarray(A)
                    self._lu = sla.lu_factor(Ad, check_finite=True)
                    # reciprocal condition number from the LU factors (LAPACK gecon): a pivot
                    # test against max|A| misfires on well-posed saddle systems whose rows
                    # mix units (stiff plates with constraint rows)
                    anorm = np.abs(Ad).sum(axis=0).max()
                    rcond, info = sla.lapack.dgecon(self._lu[0], anorm, norm="1")
                    if info != 0 or not rcond > RCOND_SINGULAR:
                        raise sla.LinAlgError(f"reciprocal condition number {rcond:.1e}")
                    self._solve = lambda b: sla.lu_solve(self._lu, b)
                else:
                    from ..integrate.newton import SPLU_OPTIONS
                    lu = spla.splu(sp.csc_array(A), **SPLU_OPTIONS)
                    self._solve = lu.solve
        except (RuntimeError, sla.LinAlgError, sla.LinAlgWarning, ValueError) as exc:
            raise SingularSystemError(
                f"the {what} is singular ({exc}). Usual causes: a body free to move as a rigid "
                "body (add a pin, clamp or support), a constraint that repeats another, or a "
                "NaN in the state") from exc

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._solve(b)


def free_coordinate_basis(Cq, ndof: int):
    """A basis ``Z`` of ``{dq : Cq dq = 0}``.

    When every row of Cq selects one coordinate (fixes, supports, clamps) Z is a selection of
    the remaining coordinates (sparse); otherwise the dense null space.
    """
    Cq = sp.csr_array(Cq)
    m = Cq.shape[0]
    if m == 0:
        return sp.identity(ndof, format="csr"), np.arange(ndof)
    rowcounts = np.diff(Cq.indptr)
    if np.all(rowcounts == 1):
        fixed = np.unique(Cq.indices)
        free = np.setdiff1d(np.arange(ndof), fixed)
        Z = sp.csr_array((np.ones(free.size), (free, np.arange(free.size))), shape=(ndof, free.size))
        return Z, free
    if ndof > 5000:
        raise SingularSystemError("general linear constraints on more than 5000 coordinates are not "
                                  "eliminated in modal analysis; use coordinate constraints")
    return sp.csr_array(sla.null_space(Cq.toarray())), None
