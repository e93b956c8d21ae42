"""The numba plate kernels (src/ancflex/elements/_plate_compiled.py) against numpy: the first
experiment (CompiledPlateKernel) and the adopted one (SymmetricPlateKernel, used by Model).

Skipped when numba is not installed (the model then uses the numpy kernel).
"""
import numpy as np
import pytest

pytest.importorskip("numba", reason="numba not installed: the compiled plate kernel is optional")

from ancflex import Material, Model, rectangular_plate
from ancflex.elements import _plate_compiled as pc
from ancflex.elements._plate_compiled import (
    CompiledPlateKernel,
    SymmetricPlateKernel,
    element_coloring,
)
from ancflex.elements.plate import KIND_SLOPES, NODE_CORNERS, Plate
from ancflex.errors import InputError

MAT = Material(E=1e5, rho=7810.0, nu=0.3)


def rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def model(nx, ny, Lx=0.3, Ly=0.2, **kw):
    m = Model(3)
    m.add_mesh(rectangular_plate(Lx, Ly, nx, ny), material=MAT, thickness=0.01, **kw)
    m.dense_tangent = False
    m.finalize()
    return m


@pytest.mark.parametrize("nx, ny, quadrature", [(1, 1, 7), (3, 2, 7), (5, 4, 7), (3, 2, 5)])
def test_force_and_tangent_match_numpy(rng, nx, ny, quadrature):
    m = model(nx, ny, quadrature=quadrature)
    g = m.groups[0]
    ck = CompiledPlateKernel(g.family)
    for amp in (1e-3, 3e-2):
        q = m.reference_coordinates() + amp * rng.standard_normal(m.ndof)
        X = q.reshape(m.nscalar, 3)[g.scalar_conn]
        Q0, K0 = g.family.nonlinear_force_and_tangent_blocks(X)
        Q1, K1 = ck.force_and_tangent_blocks(X)
        assert rel(Q1, Q0) < 1e-12
        assert rel(K1, K0) < 1e-12


def flat_elements(sizes, rng, amp=0.02):
    """Reference (flat, unit gradients) and randomly deformed coordinates of elements of the
    given sizes."""
    X0 = np.zeros((len(sizes), 16, 3))
    for e, (a, b) in enumerate(sizes):
        for node, (ix, iy) in enumerate(NODE_CORNERS):
            for kind, (sx, sy) in enumerate(KIND_SLOPES):
                v = X0[e, 4 * node + kind]
                if (sx, sy) == (0, 0):
                    v[:2] = ix * a, iy * b
                elif (sx, sy) == (1, 0):
                    v[0] = 1.0
                elif (sx, sy) == (0, 1):
                    v[1] = 1.0
    return X0, X0 + amp * rng.standard_normal(X0.shape)


@pytest.mark.parametrize("nx, ny, quadrature", [(1, 1, 7), (3, 2, 7), (3, 2, 5), (2, 3, 3)])
def test_symmetric_kernel_matches_numpy(rng, nx, ny, quadrature):
    m = model(nx, ny, quadrature=quadrature)
    g = m.groups[0]
    ck = SymmetricPlateKernel(g.family)
    for amp in (1e-3, 3e-2):
        q = m.reference_coordinates() + amp * rng.standard_normal(m.ndof)
        X = q.reshape(m.nscalar, 3)[g.scalar_conn]
        Q0, K0 = g.family.nonlinear_force_and_tangent_blocks(X)
        Q1, K1 = ck.force_and_tangent_blocks(X)
        assert rel(Q1, Q0) < 1e-12
        assert rel(K1, K0) < 1e-12


@pytest.mark.parametrize("kernel", [CompiledPlateKernel, SymmetricPlateKernel])
def test_non_uniform_element_sizes(rng, kernel):
    sizes = np.array([[0.1, 0.2], [0.3, 0.05], [0.1, 0.2], [0.25, 0.25], [0.3, 0.05]])
    X0, X = flat_elements(sizes, rng)
    p = Plate(X0, sizes, MAT, 0.01)
    assert len(p._tables) == 3
    ck = kernel(p)
    Q0, K0 = p.nonlinear_force_and_tangent_blocks(X)
    Q1, K1 = ck.force_and_tangent_blocks(X)
    assert rel(Q1, Q0) < 1e-12
    assert rel(K1, K0) < 1e-12


@pytest.mark.parametrize("kernel", [CompiledPlateKernel, SymmetricPlateKernel])
def test_tangent_is_symmetric(rng, kernel):
    m = model(2, 2)
    g = m.groups[0]
    X = (m.reference_coordinates() + 0.03 * rng.standard_normal(m.ndof)).reshape(m.nscalar, 3)[g.scalar_conn]
    _, K = kernel(g.family).force_and_tangent_blocks(X)
    K = K.transpose(0, 1, 3, 2, 4).reshape(-1, 48, 48)
    assert np.abs(K - K.transpose(0, 2, 1)).max() < 1e-13 * np.abs(K).max()


def test_coloring_separates_elements():
    m = model(6, 5)
    conn = m.groups[0].scalar_conn
    cols = element_coloring(conn)
    assert sorted(np.concatenate(cols).tolist()) == list(range(conn.shape[0]))
    assert len(cols) == 4                      # a structured quad mesh: 2 x 2 checkerboard
    for c in cols:
        s = conn[c].ravel()
        assert np.unique(s).size == s.size


@pytest.mark.parametrize("variant", ["buffer", "fused"])
def test_assembly_matches_model(rng, variant):
    m = model(5, 4)
    g = m.groups[0]
    ck = CompiledPlateKernel(g.family)
    block_slot = np.empty(g.csr_map.size, dtype=np.int64)
    block_slot[g.family.native_order()] = g.csr_map
    ck.set_assembly(block_slot, g.scalar_conn)
    q = m.reference_coordinates() + 0.02 * rng.standard_normal(m.ndof)
    F0, K0 = m.internal_force_and_tangent(q)
    data = np.zeros(K0.data.size)
    Qg = np.zeros((m.nscalar, 3))
    getattr(ck, f"assemble_{variant}")(q.reshape(m.nscalar, 3)[g.scalar_conn], data, Qg)
    F1 = m._Kc_mv @ (q - m.q_ref) + Qg.ravel()
    assert rel(F1, F0) < 1e-12
    assert rel(data + m._Kc_csr_data, K0.data) < 1e-12


@pytest.mark.parametrize("dense", [True, False])
def test_model_uses_compiled_kernel_with_same_result(rng, dense):
    """Model.compiled_kernels (default: on when numba is installed) gives the numpy
    assembly's force and tangent, on the dense and the CSR path."""
    ms = []
    for ck in (False, None):
        m = Model(3)
        m.add_mesh(rectangular_plate(0.3, 0.2, 3, 2), material=MAT, thickness=0.01)
        m.dense_tangent = dense
        m.compiled_kernels = ck
        m.finalize()
        ms.append(m)
    assert ms[0].groups[0].compiled is None and ms[1].groups[0].compiled is not None
    q = ms[0].reference_coordinates() + 0.02 * rng.standard_normal(ms[0].ndof)
    F0, K0 = ms[0].internal_force_and_tangent(q, dense=dense)
    F1, K1 = ms[1].internal_force_and_tangent(q, dense=dense)
    if not dense:
        K0, K1 = K0.toarray(), K1.toarray()
    assert rel(F1, F0) < 1e-12
    assert rel(K1, K0) < 1e-12
    assert rel(ms[1].internal_force(q), ms[0].internal_force(q)) < 1e-12   # force only


def test_compiled_kernels_without_numba(monkeypatch):
    monkeypatch.setattr(pc, "HAVE_NUMBA", False)
    m = model(2, 2)                                    # default: numpy kernel, silently
    assert m.groups[0].compiled is None
    m = Model(3)
    m.add_mesh(rectangular_plate(0.3, 0.2, 2, 2), material=MAT, thickness=0.01)
    m.compiled_kernels = True
    with pytest.raises(InputError, match="numba"):
        m.finalize()


@pytest.mark.parametrize("dense", [False, True])
def test_run_scatter_matches_per_entry_scatter(rng, dense):
    """The scatter by runs of 12 contiguous slots (a node's coordinates in a CSR or dense
    row) adds the same tangent as the scatter entry by entry."""
    m = Model(3)
    m.add_mesh(rectangular_plate(0.3, 0.2, 4, 3), material=MAT, thickness=0.01)
    m.dense_tangent = dense
    m.finalize()
    g = m.groups[0]
    ck = SymmetricPlateKernel(g.family)
    block_slot = np.empty(g.csr_map.size, dtype=np.int64)
    block_slot[g.family.native_order()] = g.dense_map if dense else g.csr_map
    runs = ck.slot_map(block_slot)
    assert runs.shape == (g.family.nel, 48, 4)
    entries = CompiledPlateKernel.slot_map(ck, block_slot)
    assert entries.shape == (g.family.nel, 2304)
    ck.set_assembly(block_slot, g.scalar_conn)
    X = (m.reference_coordinates() + 0.02 * rng.standard_normal(m.ndof)).reshape(m.nscalar, 3)[
        g.scalar_conn]
    size = m.ndof**2 if dense else m._Kc_csr_data.size
    d1, d2 = np.zeros(size), np.zeros(size)
    Q1, Q2 = np.zeros((m.nscalar, 3)), np.zeros((m.nscalar, 3))
    ck.assemble(X, d1, Q1, runs)
    ck.assemble(X, d2, Q2, entries)
    assert np.abs(d1).max() > 0
    assert rel(d1, d2) < 1e-14 and rel(Q1, Q2) == 0.0
