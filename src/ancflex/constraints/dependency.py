"""Dependent (redundant) constraint rows, and which constraint each row belongs to.

Two simple supports meeting at a plate corner both fix the corner's position: the stacked
Jacobian ``C_q`` then has repeated rows, the saddle-point matrix
``[[K, C_q^T], [C_q, 0]]`` is singular, and a static solve fails although the problem is
well posed (the modal solver, which eliminates coordinates, does not notice).  A row is
*dependent* when it is a linear combination of the rows before it; dropping it changes
nothing when the constraints are consistent, and its multiplier is then not unique.

* Every row selects one coordinate (pins, clamps, supports, fixes): a row is dependent
  exactly when an earlier row selects the same coordinate (``O(m)``).
* Otherwise a column-pivoted (rank-revealing) Householder QR of the row-normalised
  ``C_q^T``: the rank is the number of diagonal entries of ``R`` above ``rtol |R_00|``, and
  the rows that the pivoting leaves beyond the rank are the dependent ones.  Dense over the
  coordinates the constraints touch, so only up to :data:`DENSE_QR_LIMIT` entries; larger
  general systems are not checked (logged).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

log = logging.getLogger(__name__)

#: relative size of the orthogonal part below which a (normalised) row is dependent
DEPENDENCY_RTOL = 1e-10
#: largest ``m * (coordinates touched)`` checked by the dense QR (general constraints)
DENSE_QR_LIMIT = 20_000_000


@dataclass
class RowOwner:
    """Rows ``start .. start + size - 1`` of ``C`` belong to the constraint ``name``."""

    name: str
    start: int
    size: int


def row_owners(constraints) -> list[RowOwner]:
    """Owners of the stacked rows of the active ``constraints`` (in stacking order)."""
    out, k = [], 0
    for i, c in enumerate(constraints):
        m = c.size()
        out.append(RowOwner(c.name or f"constraint {i} ({type(c).__name__})", k, m))
        k += m
    return out


def owner_of(row: int, owners: list[RowOwner]) -> tuple[str, int]:
    """``(constraint name, row within it)`` of a stacked row."""
    for o in owners:
        if o.start <= row < o.start + o.size:
            return o.name, row - o.start
    return "?", row


def dependent_rows(Cq, *, rtol: float = DEPENDENCY_RTOL) -> np.ndarray | None:
    """Indices of rows of ``Cq`` that depend on earlier rows (sorted), or ``None`` when the
    system is too large to check (general constraints beyond :data:`DENSE_QR_LIMIT`)."""
    Cq = sp.csr_array(Cq)
    m, n = Cq.shape
    if m == 0:
        return np.zeros(0, dtype=int)
    Cq.eliminate_zeros()
    counts = np.diff(Cq.indptr)
    if np.any(counts == 0):
        zero = np.flatnonzero(counts == 0)            # an empty row depends on anything
    else:
        zero = np.zeros(0, dtype=int)
    if np.all(counts <= 1):
        cols = np.full(m, -1)
        cols[counts == 1] = Cq.indices
        rows = np.flatnonzero(counts == 1)
        _, first = np.unique(cols[rows], return_index=True)
        dup = np.setdiff1d(rows, rows[first])
        return np.union1d(dup, zero)
    cols = np.unique(Cq.indices)                   # only the coordinates constraints touch
    if m * cols.size > DENSE_QR_LIMIT:
        log.info("constraint dependency not checked: %d rows x %d coordinates is above the "
                 "dense QR limit", m, cols.size)
        return None
    A = Cq[:, cols].toarray()
    norms = np.linalg.norm(A, axis=1)
    A[norms > 0] /= norms[norms > 0, None]
    R, perm = sla.qr(A.T, mode="r", pivoting=True, check_finite=False)
    d = np.abs(np.diag(R))
    rank = int(np.sum(d > rtol * max(d[0], 1e-300))) if d.size else 0
    return np.union1d(np.sort(perm[rank:]), zero)


def describe_rows(rows, owners: list[RowOwner], limit: int = 6) -> str:
    """``"'support A' row 3, 'support B' row 0, ..."`` for messages."""
    parts = []
    for r in list(rows)[:limit]:
        name, i = owner_of(int(r), owners)
        parts.append(f"'{name}' row {i}")
    more = len(rows) - limit
    return ", ".join(parts) + (f" and {more} more" if more > 0 else "")


def summarize_rows(rows, owners: list[RowOwner]) -> str:
    """``"'support B' (6 of its 30 rows), ..."``: dependent rows grouped by constraint."""
    counts: dict[str, int] = {}
    sizes = {o.name: o.size for o in owners}
    for r in rows:
        name, _ = owner_of(int(r), owners)
        counts[name] = counts.get(name, 0) + 1
    return ", ".join(f"'{n}' ({c} of its {sizes.get(n, '?')} rows)" for n, c in counts.items())
