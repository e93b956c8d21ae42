"""Linear modal analysis about a state (default: the reference).

.. math::

    K \\phi = \\omega^2 M \\phi, \\qquad K = K_c + K_t(q), \\quad C_q \\phi = 0,

with the constrained coordinates removed (``phi = Z y``, ``Z`` a basis of the constraint null
space: a selection matrix when every constraint fixes coordinates).  Dense ``eigh`` for small
models, sparse shift-invert ``eigsh`` for large ones.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InputError
from ._linalg import free_coordinate_basis
from ._result import save_result

#: at or below this many free coordinates a dense eigensolver is used
DENSE_EIG_LIMIT = 2000


@dataclass
class ModalResult:
    """Natural frequencies (ascending) and mass-normalised mode shapes (full coordinates)."""

    omega: np.ndarray          # rad/s
    modes: np.ndarray          # (ndof, n_modes)
    q: np.ndarray              # linearisation state

    @property
    def frequencies(self) -> np.ndarray:
        """Frequencies in Hz."""
        return self.omega / (2.0 * np.pi)

    def to_dict(self) -> dict:
        return {"omega_rad_s": self.omega.tolist(), "frequency_hz": self.frequencies.tolist()}

    def save(self, path: str | Path) -> Path:
        """Write ``.json`` (frequencies) or ``.h5`` (frequencies, modes, state) by suffix."""
        return save_result(path, self.to_dict(), {"omega": self.omega, "modes": self.modes, "q": self.q})


def modal_analysis(system, n_modes: int = 10, *, q: np.ndarray | None = None, t: float = 0.0,
                   sigma: float | None = None, dense: bool | None = None) -> ModalResult:
    """The ``n_modes`` lowest modes of ``system`` linearised at ``q``.

    Parameters
    ----------
    n_modes : int
        Number of modes (rigid-body modes, if any, are included, with omega ~ 0).
    sigma : float, optional
        Shift for sparse shift-invert (default: a small negative shift, so zero modes are found).
    dense : bool, optional
        Force the dense (True) or sparse (False) path; default by size.
    """
    if int(n_modes) < 1:
        raise InputError(f"n_modes must be >= 1, got {n_modes}")
    q0, _ = system.initial_state()
    q = q0 if q is None else np.asarray(q, dtype=float)
    _, K = system.internal_force_and_tangent(q)
    M = system.mass()
    Z, free = free_coordinate_basis(system.constraint_jacobian(t, q), q.size)
    if free is not None:
        Kr = sp.csr_array(K)[free][:, free]
        Mr = sp.csr_array(M)[free][:, free]
    else:
        Kr = Z.T @ K @ Z
        Mr = Z.T @ M @ Z
    n = Kr.shape[0]
    if n == 0:
        raise InputError("every coordinate is constrained: there is nothing to vibrate")
    n_modes = min(int(n_modes), n)
    use_dense = (n <= DENSE_EIG_LIMIT) if dense is None else dense
    if use_dense or n_modes >= n - 1:
        Kd = Kr.toarray() if sp.issparse(Kr) else np.asarray(Kr)
        Md = Mr.toarray() if sp.issparse(Mr) else np.asarray(Mr)
        lam, Y = sla.eigh(0.5 * (Kd + Kd.T), 0.5 * (Md + Md.T), subset_by_index=[0, n_modes - 1])
    else:
        if sigma is None:
            diag = np.abs(Kr.diagonal()).mean() / max(np.abs(Mr.diagonal()).mean(), 1e-300)
            sigma = -1e-6 * diag
        lam, Y = spla.eigsh(sp.csc_array(Kr), k=n_modes, M=sp.csc_array(Mr), sigma=sigma, which="LM")
        order = np.argsort(lam)
        lam, Y = lam[order], Y[:, order]
    omega = np.sqrt(np.clip(lam, 0.0, None))
    modes = Z @ Y
    return ModalResult(omega, np.asarray(modes), q)
