"""Craig-Bampton reduction (src/ancflex/reduction): rigid motion exact, solvers agree."""
from __future__ import annotations

import importlib
import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import ancflex
from ancflex.constraints.base import Constraint
from ancflex.errors import InputError, SingularSystemError
from ancflex.mesh.base import ElementBlock, Mesh
from ancflex.reduction import (
    POD,
    LoadRitz,
    ModalDerivatives,
    ProjectionWarning,
    TangentModes,
    reduce,
)
from ancflex.solvers import modal_analysis, solve_static

from .conftest import random_rotation


# ------------------------------------------------------------------------------ builders
def plate_model(Lx=0.3, Ly=0.3, nx=2, ny=2, *, E=1e5, support="pin", gravity=(0.0, 0.0, -9.81),
                thickness=0.01):
    model = ancflex.Model()
    body = model.add_mesh(ancflex.rectangular_plate(Lx, Ly, nx, ny), name="plate",
                          material=ancflex.Material(E=E, rho=7810.0), thickness=thickness)
    if support == "pin":
        model.fix(body.node_set("corner_00"))
    elif support == "clamp":
        model.fix(body.node_set("edge_x0"), kinds=("r", "r_x", "r_y", "r_xy"))
    model.set_gravity(gravity)
    return model, body


def line_mesh(dim, L, nel, family="cable", kinds=("r", "r_x"), origin=None):
    """A straight line of ``nel`` elements along x (cable: r, r_x; beam3d: r, r_x, r_y, r_z)."""
    x = np.linspace(0.0, L, nel + 1)
    coords = np.zeros((nel + 1, len(kinds), dim))
    coords[:, 0, 0] = x
    if origin is not None:
        coords[:, 0] += origin
    for k, kind in enumerate(kinds[1:], start=1):
        coords[:, k, "xyz".index(kind[-1])] = 1.0
    elems = np.column_stack([np.arange(nel), np.arange(1, nel + 1)])
    sets = {"start": [0], "end": [nel], "middle": [nel // 2], "all": np.arange(nel + 1)}
    return Mesh(dim, kinds, coords, [ElementBlock(family, elems, kinds, np.full(nel, L / nel))], sets)


def cable_model(dim=2, L=1.0, nel=6, E=2e7, d=0.01):
    from ancflex.elements.cable import Section
    model = ancflex.Model(dim)
    body = model.add_mesh(line_mesh(dim, L, nel), name="cable",
                          material=ancflex.Material(E=E, rho=7800.0), section=Section.circle(d))
    return model, body


def rigid_motion(model, R, c, q=None):
    """``R`` applied to every nodal vector of ``q`` (default: the reference), ``c`` added to positions."""
    d = model.dim
    Q = (model.reference_coordinates() if q is None else q).reshape(-1, d) @ R.T
    pos = [model.scalar_index(n, "r") for n in range(len(model.node_kinds))]
    Q[pos] += c
    return Q.ravel()


def lstsq_residual(red, q):
    # columns scaled to unit norm first: mass-normalised modes of a light plate have norms up to
    # 1e5, and the unscaled least-squares fit loses ~1e-10 to that conditioning, not to the span
    T = red.T.toarray()
    T = T / np.linalg.norm(T, axis=0)
    e = np.linalg.lstsq(T, q, rcond=None)[0]
    return np.linalg.norm(T @ e - q) / np.linalg.norm(q)


# ------------------------------------------------------------------------------ basis
def test_falling_plate_has_33_coordinates():
    model, _ = plate_model()
    red = reduce(model, boundary=["corner_00", "corner_11"], modes=3)
    assert model.ndof == 108
    assert red.ndof == 33
    c = red.components[0]
    assert c.boundary.size * 3 == 24 and c.n_modes == 3 and c.V.shape[1] == 3
    # the basis is sparse and T = T_s ⊗ I_3
    assert sp.issparse(red.T) and red.T.shape == (108, 33)
    assert np.array_equal(red.T.toarray(), np.kron(red.T_s.toarray(), np.eye(3)))
    # default boundary: only the pinned corner
    assert reduce(model, modes=3).ndof == 12 + 9
    # frequency cutoff: between the 2nd and 3rd fixed-interface frequency
    w = c.omega
    red_f = reduce(model, boundary=["corner_00", "corner_11"], modes="all",
                   max_frequency=0.5 * (w[1] + w[2]) / (2 * np.pi))
    assert red_f.ndof == 24 + 2 * 3
    np.testing.assert_allclose(red_f.components[0].omega, w[:2], rtol=1e-12)


def test_modes_are_mass_normalised_and_constraint_modes_static():
    model, _ = plate_model(nx=3, ny=3)
    red = reduce(model, boundary=["corner_00", "corner_11"], modes=5)
    c = red.components[0]
    m, k = model.m_scalar, model.k_scalar
    i, b = c.interior, c.boundary
    Phi = c.V
    np.testing.assert_allclose(Phi.T @ (m[i][:, i] @ Phi), np.eye(5), atol=1e-12)
    np.testing.assert_allclose(Phi.T @ (k[i][:, i] @ Phi), np.diag(c.omega**2),
                               atol=1e-10 * c.omega[-1] ** 2)
    r = k[i][:, i] @ c.Psi + k[i][:, b].toarray()
    assert np.abs(r).max() < 1e-10 * np.abs(k[i][:, b].toarray()).max()
    # K_bar = diag(K_bb - K_bi K_ii^-1 K_ib, Omega^2) (scalar): the modal block decouples
    kr = red.k_scalar_reduced
    nb = b.size
    np.testing.assert_allclose(kr[nb:, :nb], 0.0, atol=1e-9 * np.abs(kr).max())
    np.testing.assert_allclose(np.diag(kr[nb:, nb:]), c.omega**2, rtol=1e-9)


def enrichment_cases(model):
    q_static = solve_static(model, n_steps=2).q
    return {
        "modes": dict(modes=3),
        "no modes": dict(modes=0),
        "all modes": dict(modes="all"),
        "extra boundary": dict(modes=2, extra_boundary=["corner_10"]),
        "load ritz": dict(modes=2, enrich=[LoadRitz()]),
        "modal derivatives": dict(modes=3, enrich=[ModalDerivatives(max_vectors=6)]),
        "pod": dict(modes=2, enrich=[POD(q_static, n_vectors=3)]),
        "tangent modes": dict(modes=1, enrich=[TangentModes(3)]),
        "all enrichments": dict(modes=3, enrich=[LoadRitz(), ModalDerivatives(max_vectors=4),
                                                 POD(q_static, energy=0.999)]),
    }


def test_every_basis_contains_every_rigid_motion(rng):
    model, _ = plate_model(Lx=0.3, Ly=0.2, nx=3, ny=2, E=1e6, support="clamp")
    for name, opts in enrichment_cases(model).items():
        red = reduce(model, **opts)
        for _ in range(3):
            R, c = random_rotation(rng, 3), rng.standard_normal(3)
            q = rigid_motion(model, R, c)
            assert lstsq_residual(red, q) < 1e-10, name
            assert red.span_residual(q) < 1e-10, name            # the m-orthogonal projection too
        # and the reduced elastic force of a rigid motion vanishes
        e = red.project(rigid_motion(model, random_rotation(rng, 3), rng.standard_normal(3)))
        f = red.internal_force(e)
        scale = np.abs(red.constant_stiffness()).max() * np.abs(e).max()
        assert np.abs(f).max() < 1e-9 * scale, name


def test_enrichments_add_vectors_and_stay_orthonormal():
    model, _ = plate_model(Lx=0.3, Ly=0.2, nx=3, ny=2, E=1e6, support="clamp")
    for name, opts in enrichment_cases(model).items():
        red = reduce(model, **opts)
        c = red.components[0]
        m_ii = model.m_scalar[c.interior][:, c.interior]
        np.testing.assert_allclose(c.V.T @ (m_ii @ c.V), np.eye(c.V.shape[1]), atol=1e-9,
                                   err_msg=name)
        assert len(c.labels) == c.V.shape[1]
    labels = reduce(model, **enrichment_cases(model)["all enrichments"]).components[0].labels
    assert any(s.startswith("ritz") for s in labels)
    assert any(s.startswith("md") for s in labels)
    assert any(s.startswith("pod") for s in labels)


def test_rotated_training_run_gives_the_same_pod_span(rng):
    """T = T_s ⊗ I: a POD learnt from a rigidly rotated trajectory spans the same space."""
    model, _ = plate_model(Lx=0.3, Ly=0.2, nx=3, ny=2, E=1e6, support="clamp")
    Q = solve_static(model, n_steps=3).q
    R, c = random_rotation(rng, 3), rng.standard_normal(3)
    Qrot = np.array([rigid_motion(model, R, c, q) for q in Q])
    a = reduce(model, modes=2, enrich=[POD(Q, n_vectors=4)])
    b = reduce(model, modes=2, enrich=[POD(Qrot, n_vectors=4)])
    Ta, Tb = a.T.toarray(), b.T.toarray()
    # every column of one basis is in the span of the other
    for X, Y in ((Ta, Tb), (Tb, Ta)):
        E = np.linalg.lstsq(Y, X, rcond=None)[0]
        assert np.linalg.norm(Y @ E - X) < 1e-8 * np.linalg.norm(X)
    # untruncated, the rotated trajectory itself is in the rotated-trained basis
    b = reduce(model, modes=2, enrich=[POD(Qrot, rtol=1e-7)])
    res = max(b.span_residual(q) for q in Qrot)
    assert res < 1e-9, res


def test_singular_interior_names_the_fix():
    # two plates, the second one with no boundary node of its own given by hand ->
    # explicit boundary on a body without nodes is an input error; a node-free rigid part is singular
    model = ancflex.Model()
    mat = ancflex.Material(E=1e6, rho=7810.0)
    body = model.add_mesh(ancflex.rectangular_plate(0.3, 0.3, 2, 2), name="plate", material=mat,
                          thickness=0.01)
    with pytest.raises(InputError, match="boundary"):
        reduce(model)                                       # nothing touches the body
    with pytest.raises(InputError, match="no node set"):
        reduce(model, boundary="corner_99")
    # a cable whose boundary node carries only r (no gradient): the affine field is not held
    cm, cb = cable_model(dim=2, nel=4)
    cm.finalize()
    from ancflex.reduction.craig_bampton import _factor_interior
    k = cm.k_scalar
    i = np.arange(1, k.shape[0])                            # only node 0's r is boundary
    with pytest.raises(SingularSystemError, match="Add boundary nodes"):
        _factor_interior(sp.csr_array(k[i][:, i]), "cable")
    assert body is not None


# ------------------------------------------------------------------------------ statics, modes
def test_all_modes_static_solution_matches_full():
    model, body = plate_model(Lx=0.3, Ly=0.2, nx=3, ny=2, E=2e6, support="clamp")
    model.add_nodal_force(body.node_set("corner_11")[0], [0.0, 0.0, -0.5])
    full = solve_static(model, n_steps=4)
    red = reduce(model, modes="all")
    assert red.ndof == model.ndof
    res = solve_static(red, n_steps=4)
    q_red = red.expand(res.q_final)
    defl = full.q_final - model.reference_coordinates()
    assert np.abs(defl).max() > 0.05                        # large deflection (m)
    err = np.linalg.norm(q_red - full.q_final) / np.linalg.norm(defl)
    assert err < 1e-10, err
    # the reactions are the same (boundary coordinates are physical)
    np.testing.assert_allclose(res.lam[-1], full.lam[-1], rtol=1e-8, atol=1e-10)


def static_error(model, red, q_full):
    q = red.expand(solve_static(red, n_steps=4).q_final)
    d = q_full - model.reference_coordinates()
    return np.linalg.norm(q - q_full) / np.linalg.norm(d)


def test_static_error_decreases_with_modes_and_enrichment():
    # moderately nonlinear cantilever under gravity (tip rotation ~ 0.1 rad)
    model, body = plate_model(Lx=0.3, Ly=0.2, nx=4, ny=2, E=2e8, support="clamp")
    path = solve_static(model, n_steps=4).q
    q_full = path[-1]
    ns = (1, 3, 6, 12, 24)
    errs = [static_error(model, reduce(model, modes=n), q_full) for n in ns]
    assert all(a > b for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 0.02, errs
    # the Ritz vector of gravity (static correction) beats the same number of modes alone
    for n, e_plain in zip(ns[:3], errs[:3]):
        e_ritz = static_error(model, reduce(model, modes=n, enrich=[LoadRitz()]), q_full)
        assert e_ritz < e_plain, (n, e_ritz, e_plain)
    # modal derivatives (membrane coupling) improve on the same modes without them
    base = reduce(model, modes=3, enrich=[LoadRitz()])
    md = reduce(model, modes=3, enrich=[LoadRitz(), ModalDerivatives(max_vectors=8)])
    e_base, e_md = static_error(model, base, q_full), static_error(model, md, q_full)
    assert md.ndof == base.ndof + 8 * 3
    assert e_md < e_base, (e_md, e_base)
    # a POD of the full load path reproduces the full static solution (up to the directions
    # below the truncation rtol = 1e-7 of the candidate norm)
    e_pod = static_error(model, reduce(model, modes=1, enrich=[POD(path, rtol=1e-7)]), q_full)
    assert e_pod < 1e-6, e_pod


def test_modal_derivatives_do_not_depend_on_the_difference_step():
    """The Green-Lagrange tangent is quadratic in q: the central difference is exact."""
    model, _ = plate_model(Lx=0.3, Ly=0.2, nx=3, ny=2, E=2e8, support="clamp")
    a = reduce(model, modes=2, enrich=[ModalDerivatives()]).T.toarray()
    b = reduce(model, modes=2, enrich=[ModalDerivatives(step=1e-4)]).T.toarray()
    assert a.shape == b.shape and a.shape[1] > reduce(model, modes=2).ndof
    E = np.linalg.lstsq(b, a, rcond=None)[0]
    assert np.linalg.norm(b @ E - a) < 1e-7 * np.linalg.norm(a)


def linear_static(system):
    q0, _ = system.initial_state()
    _, K = system.internal_force_and_tangent(q0)
    K = sp.csr_array(K).toarray() if sp.issparse(K) else np.asarray(K)
    f = system.external_force(1.0, q0)
    Cq = sp.csr_array(system.constraint_jacobian(0.0, q0)).toarray()
    free = np.flatnonzero(~np.any(Cq != 0, axis=0))
    dq = np.zeros(q0.size)
    dq[free] = np.linalg.solve(K[np.ix_(free, free)], f[free])
    return dq


def test_load_ritz_makes_linear_gravity_response_exact():
    # flat plate, load normal to it: the linear stiffness is K_c alone, so k_ii^-1 f_i is exact
    model, _ = plate_model(Lx=0.3, Ly=0.2, nx=4, ny=3, E=1e6, support="clamp")
    exact = linear_static(model)
    plain = reduce(model, modes=2)
    ritz = reduce(model, modes=2, enrich=[LoadRitz()])
    assert ritz.ndof == plain.ndof + 3
    e_plain = np.linalg.norm(plain.T @ linear_static(plain) - exact) / np.linalg.norm(exact)
    e_ritz = np.linalg.norm(ritz.T @ linear_static(ritz) - exact) / np.linalg.norm(exact)
    assert e_ritz < 1e-10 and e_plain > 1e-4, (e_ritz, e_plain)


def test_reduced_frequencies_are_upper_bounds_and_converge():
    model, _ = plate_model(Lx=0.3, Ly=0.2, nx=4, ny=3, E=1e6, support="clamp")
    nf = 6
    w_full = modal_analysis(model, nf).omega
    prev = None
    for n in (2, 4, 6, 10, 20, 40):
        w = modal_analysis(reduce(model, modes=n), nf).omega
        assert np.all(w >= w_full * (1 - 1e-10)), (n, w, w_full)
        if prev is not None:
            assert np.all(w <= prev * (1 + 1e-10)), (n, w, prev)
        prev = w
    # enough modes: the lowest frequencies converge to the full ones
    np.testing.assert_allclose(prev[:3], w_full[:3], rtol=1e-3)
    w_all = modal_analysis(reduce(model, modes="all"), nf).omega
    np.testing.assert_allclose(w_all, w_full, rtol=1e-9)


def test_reduced_face_matches_projected_full_quantities(rng):
    model, body = plate_model(Lx=0.3, Ly=0.2, nx=3, ny=2, E=1e6, support="clamp")
    model.rayleigh = (0.3, 1e-3)
    model.add_nodal_moment(body.node_set("corner_11")[0], [0.0, 0.02, 0.0])
    red = reduce(model, boundary=["edge_x0", "corner_11"], modes=4)
    T = red.T.toarray()
    e = red.e_ref + 0.02 * rng.standard_normal(red.ndof)
    de = rng.standard_normal(red.ndof)
    q, v = T @ e, T @ de
    np.testing.assert_allclose(red.force(0.3, e, de), T.T @ model.force(0.3, q, v), rtol=1e-10,
                               atol=1e-10 * np.abs(model.force(0.3, q, v)).max())
    K, D = red.force_jacobians(0.3, e, de)
    Kf, Df = model.force_jacobians(0.3, q, v)
    dense = lambda A: A.toarray() if hasattr(A, "toarray") else np.asarray(A)
    np.testing.assert_allclose(K, T.T @ dense(Kf) @ T, rtol=1e-9, atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(D, T.T @ dense(Df) @ T, rtol=1e-9, atol=1e-9 * np.abs(D).max())
    np.testing.assert_allclose(red.mass(), T.T @ model.mass().toarray() @ T, atol=1e-14)
    Cq = red.constraint_jacobian(0.0, e)
    np.testing.assert_allclose(Cq.toarray(), model.constraint_jacobian(0.0, q).toarray() @ T)
    assert np.all(np.diff(Cq.indptr) == 1)                  # still selection rows
    np.testing.assert_allclose(red.constraints(0.0, e), model.constraints(0.0, q))
    assert red.energy(e, de) == pytest.approx(model.energy(q, v))
    # tangent = derivative of the reduced internal force (central differences)
    f0, Kt = red.internal_force_and_tangent(e)
    h = 1e-6
    J = np.column_stack([(red.internal_force(e + h * u) - red.internal_force(e - h * u)) / (2 * h)
                         for u in np.eye(red.ndof)])
    assert np.abs(J - Kt).max() < 1e-6 * np.abs(Kt).max()
    # expand works on trajectories, project inverts it
    E = rng.standard_normal((4, red.ndof))
    np.testing.assert_allclose(red.expand(E), E @ T.T)
    np.testing.assert_allclose(red.project(red.expand(E)), E, atol=1e-10)
    assert red.reduced_dofs(model.dofs(body.node_set("corner_11"), "r")).size == 3
    with pytest.raises(InputError, match="interior"):
        red.reduced_dofs(model.dofs(body.node_set("corner_10"), "r"))


def test_initial_state_outside_the_span_warns():
    model, _ = plate_model(Lx=0.3, Ly=0.2, nx=3, ny=2, E=1e6, support="clamp")
    q0 = model.reference_coordinates().copy()
    interior_z = model.dofs([5], "r", 2)                    # a node that is not boundary
    q0[interior_z] += 0.01
    model.set_initial_coordinates(q0)
    red = reduce(model, modes=1)
    with pytest.warns(ProjectionWarning, match="initial coordinates"):
        red.initial_state()
    red = reduce(model, modes=1, enrich=[POD(q0)])
    with warnings.catch_warnings():
        warnings.simplefilter("error", ProjectionWarning)
        e0, _ = red.initial_state()
    np.testing.assert_allclose(red.expand(e0), q0, atol=1e-12)


# ------------------------------------------------------------------------------ families
def test_cable_reduces_and_keeps_rigid_motion(rng):
    model, body = cable_model(dim=2, nel=6)
    model.fix(body.node_set("start"))
    model.set_gravity([0.0, -9.81])
    red = reduce(model, boundary=["start", "end"], modes=3)
    assert red.ndof == 2 * 2 * 2 + 3 * 2
    for _ in range(3):
        th = rng.uniform(-np.pi, np.pi)
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        assert lstsq_residual(red, rigid_motion(model, R, rng.standard_normal(2))) < 1e-10
    w_full = modal_analysis(model, 4).omega
    w_red = modal_analysis(red, 4).omega
    assert np.all(w_red >= w_full * (1 - 1e-10))


def test_curved_reference_is_kept_in_the_basis(rng):
    """A curved cable: its non-affine reference shape is added, rigid motions stay exact."""
    from ancflex.elements.cable import Section
    nel, Rc = 6, 1.0
    s = np.linspace(0.0, 0.5 * np.pi, nel + 1)
    coords = np.zeros((nel + 1, 2, 2))
    coords[:, 0] = Rc * np.column_stack([np.sin(s), 1 - np.cos(s)])
    coords[:, 1] = np.column_stack([np.cos(s), np.sin(s)])
    elems = np.column_stack([np.arange(nel), np.arange(1, nel + 1)])
    mesh = Mesh(2, ("r", "r_x"), coords,
                [ElementBlock("cable", elems, ("r", "r_x"), np.full(nel, Rc * s[1]))],
                {"start": [0], "end": [nel]})
    model = ancflex.Model(2)
    body = model.add_mesh(mesh, name="arc", material=ancflex.Material(E=2e7, rho=7800.0),
                          section=Section.circle(0.01))
    model.fix(body.node_set("start"))
    red = reduce(model, boundary=["start", "end"], modes=2)
    labels = red.components[0].labels
    assert sum(lab.startswith("reference") for lab in labels) >= 1
    assert red.span_residual(model.reference_coordinates()) < 1e-12
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    assert lstsq_residual(red, rigid_motion(model, R, np.array([0.3, -0.1]))) < 1e-10


def beam3d_available():
    try:
        importlib.import_module("ancflex.elements.beam3d").Beam3D  # noqa: B018
        return True
    except (ImportError, AttributeError):
        return False


@pytest.mark.skipif(not beam3d_available(), reason="ancflex.elements.beam3d is not there yet")
def test_beam3d_reduces_and_keeps_rigid_motion(rng):
    from ancflex.elements.cable import Section
    model = ancflex.Model(3)
    kinds = ("r", "r_x", "r_y", "r_z")
    body = model.add_mesh(line_mesh(3, 1.0, 4, family="beam3d", kinds=kinds), name="beam",
                          material=ancflex.Material(E=2e8, rho=7800.0),
                          section=Section.circle(0.01))
    model.fix(body.node_set("start"), kinds=kinds)
    red = reduce(model, boundary=["start", "end"], modes=3)
    assert red.ndof == 2 * 12 + 3 * 3
    for _ in range(3):
        q = rigid_motion(model, random_rotation(rng, 3), rng.standard_normal(3))
        assert lstsq_residual(red, q) < 1e-10
    w_full = modal_analysis(model, 6).omega
    w_red = modal_analysis(red, 6).omega
    assert np.all(w_red >= w_full * (1 - 1e-10))
    # all modes: the same frequencies to the eigensolver's accuracy, which is ~eps * cond for
    # this stiff beam (the full model's own degenerate pair differs by 5e-9 relative)
    np.testing.assert_allclose(modal_analysis(reduce(model, modes="all"), 6).omega, w_full,
                               rtol=1e-6)
    # a narrow strip: one constant-part weight is zero, so k has no stiffness on r_z and
    # Craig-Bampton on the constant part is impossible; the error says so
    strip = ancflex.Model(3)
    sb = strip.add_mesh(line_mesh(3, 1.0, 4, family="beam3d", kinds=kinds), name="strip",
                        material=ancflex.Material(E=2e8, rho=7800.0),
                        section=Section.rectangle(0.02, 0.002))
    strip.fix(sb.node_set("start"), kinds=kinds)
    with pytest.raises(SingularSystemError, match="no constant-part stiffness"):
        reduce(strip)


# ------------------------------------------------------------------------------ multi-body
class Coupling(Constraint):
    """``q[a] - q[b] = 0``: joins coordinates of two bodies."""

    def __init__(self, a, b):
        self.a, self.b = np.asarray(a), np.asarray(b)
        self.name = "coupling"

    def size(self):
        return self.a.size

    def residual(self, t, q):
        return q[self.a] - q[self.b]

    def jacobian(self, t, q, ndof):
        m = self.a.size
        r = np.concatenate([np.arange(m), np.arange(m)])
        c = np.concatenate([self.a, self.b])
        v = np.concatenate([np.ones(m), -np.ones(m)])
        return sp.csr_array((v, (r, c)), shape=(m, ndof))

    def dofs(self):
        return np.concatenate([self.a, self.b])


def two_plates():
    model = ancflex.Model()
    mat = ancflex.Material(E=2e8, rho=7810.0)
    a = model.add_mesh(ancflex.rectangular_plate(0.2, 0.2, 2, 2), name="a", material=mat,
                       thickness=0.01)
    b = model.add_mesh(ancflex.rectangular_plate(0.2, 0.2, 2, 2, origin=(0.2, 0.0, 0.0)), name="b",
                       material=mat, thickness=0.01)
    model.fix(a.node_set("edge_x0"), kinds=("r", "r_x", "r_y", "r_xy"))
    kinds = ("r", "r_x", "r_y", "r_xy")
    model.add_constraint(Coupling(model.dofs(a.node_set("edge_x1"), kinds),
                                  model.dofs(b.node_set("edge_x0"), kinds)))
    model.set_gravity([0.0, 0.0, -9.81])
    return model, a, b


def test_multibody_components_are_block_diagonal_and_agree_with_full():
    model, a, b = two_plates()
    full = solve_static(model, n_steps=4).q_final
    both = reduce(model, modes="all")
    only_a = reduce(model, bodies=["a"], modes="all")
    per = reduce(model, bodies={"a": {"modes": 2}, "b": {"modes": 3, "enrich": [LoadRitz()]}})
    for red in (both, only_a):
        q = red.expand(solve_static(red, n_steps=4).q_final)
        assert np.linalg.norm(q - full) < 1e-9 * np.linalg.norm(full - model.reference_coordinates())
    # T is block diagonal over the bodies: no column mixes scalars of two bodies
    for red in (both, only_a, per):
        Ts = red.T_s.tocsc()
        owner = np.full(model.nscalar, -1)
        for k, c in enumerate(red.components):
            owner[c.scalars] = k
        for j in range(Ts.shape[1]):
            rows = Ts.indices[Ts.indptr[j]:Ts.indptr[j + 1]]
            assert np.unique(owner[rows]).size == 1
    assert [c.reduced for c in only_a.components] == [True, False]
    # boundaries: a: clamp edge + coupled edge; b: coupled edge
    ca, cb = per.components
    assert set(ca.boundary_nodes) == set(a.node_set("edge_x0")) | set(a.node_set("edge_x1"))
    assert set(cb.boundary_nodes) == set(b.node_set("edge_x0"))
    nb = (ca.boundary.size + cb.boundary.size) * 3
    assert per.ndof == nb + 2 * 3 + (3 + 1) * 3
    err = np.linalg.norm(per.expand(solve_static(per, n_steps=4).q_final) - full)
    assert err < 0.1 * np.linalg.norm(full - model.reference_coordinates())   # measured 0.037
    with pytest.raises(InputError, match="no body"):
        reduce(model, bodies=["c"])
    with pytest.raises(InputError, match="unknown option"):
        reduce(model, bodies={"a": {"mode": 2}})


# ------------------------------------------------------------------------------ dynamics
def _has_integrator():
    try:
        return hasattr(importlib.import_module("ancflex.integrate"), "simulate")
    except ImportError:
        return False


needs_integrator = pytest.mark.skipif(not _has_integrator(), reason="ancflex.integrate.simulate missing")


def position_error(model, full, red, sol):
    """Max node-position difference over the run (reduced interpolated to the full times)."""
    Pf = np.array([model.node_positions(q) for q in full.q]).reshape(len(full.t), -1)
    Pr = np.array([model.node_positions(q) for q in red.expand(sol.q)]).reshape(len(sol.t), -1)
    Pi = np.column_stack([np.interp(full.t, sol.t, Pr[:, j]) for j in range(Pr.shape[1])])
    return float(np.abs(Pi - Pf).max())


@needs_integrator
def test_all_modes_trajectory_matches_full_falling_plate():
    from ancflex.integrate import simulate
    model, _ = plate_model()
    opts = dict(rho_inf=0.9, rtol=1e-11, atol=1e-13, newton="full")
    full = simulate(model, (0.0, 0.2), 2e-3, **opts)
    red = reduce(model, modes="all")
    sol = simulate(red, (0.0, 0.2), 2e-3, **opts)
    assert np.array_equal(sol.t, full.t)
    q = red.expand(sol.q)
    fall = np.abs(full.q - full.q[0]).max()
    assert np.abs(q - full.q).max() < 1e-10 * fall
    # the reaction forces of the pin are the same (physical boundary coordinates)
    np.testing.assert_allclose(sol.lam, full.lam, atol=1e-8 * np.abs(full.lam).max())


@needs_integrator
def test_falling_plate_33_dof_error_decreases_with_modes():
    """The seed's falling plate (E = 0.1 MPa): 2 boundary nodes, 3 modes -> 33 DOF."""
    from ancflex.integrate import simulate
    model, body = plate_model()
    full = simulate(model, (0.0, 0.3), 1e-3, rho_inf=0.9)
    errs = {}
    for n in (0, 3, 12):
        red = reduce(model, boundary=["corner_00", "corner_11"], modes=n)
        errs[red.ndof] = position_error(model, full, red, simulate(red, (0.0, 0.3), 1e-3, rho_inf=0.9))
    assert list(errs) == [24, 33, 60]
    e = list(errs.values())
    assert e[0] > e[1] > e[2], errs
    fall = np.abs(np.array([model.node_positions(q) for q in full.q]) - model.node_positions(full.q[0])).max()
    assert fall > 0.4 and errs[33] < 0.25 * fall, (errs, fall)


@needs_integrator
def test_cable_pendulum_error_decreases_with_modes():
    from ancflex.integrate import simulate
    model, body = cable_model(dim=2, nel=8, E=2e7, d=0.005)
    model.fix(body.node_set("start"))
    model.set_gravity([0.0, -9.81])
    full = simulate(model, (0.0, 0.6), 2e-3, rho_inf=0.9)
    tip = model.node_positions(full.q[-1], body.node_set("end"))[0]
    assert tip[1] < -0.5                                    # swung down: large rotation
    errs = []
    for n in (0, 1, 2, 4):
        red = reduce(model, boundary=["start", "end"], modes=n)
        errs.append(position_error(model, full, red, simulate(red, (0.0, 0.6), 2e-3, rho_inf=0.9)))
    assert all(a > b for a, b in zip(errs, errs[1:])), errs
    red = reduce(model, modes="all")
    assert position_error(model, full, red, simulate(red, (0.0, 0.6), 2e-3, rho_inf=0.9)) < 1e-8


@needs_integrator
@pytest.mark.skipif(not beam3d_available(), reason="ancflex.elements.beam3d is not there yet")
def test_beam3d_pendulum_reduces():
    """24-DOF beam falling as a pendulum (large rotation).

    The lowest modes of the beam's constant part are cross-section-gradient fields that
    the nonlinear (shear) part stiffens, so Craig-Bampton modes of ``k`` barely help here
    (measured: 0.204 m with 0 to 8 modes); the modes of the linearised tangent do.
    """
    from ancflex.elements.cable import Section
    from ancflex.integrate import simulate
    kinds = ("r", "r_x", "r_y", "r_z")
    model = ancflex.Model(3)
    body = model.add_mesh(line_mesh(3, 1.0, 6, family="beam3d", kinds=kinds), name="beam",
                          material=ancflex.Material(E=2e7, rho=7800.0), section=Section.circle(0.01))
    model.fix(body.node_set("start"))
    model.set_gravity([0.0, 0.0, -9.81])
    full = simulate(model, (0.0, 0.6), 2e-3, rho_inf=0.9)
    red = reduce(model, modes="all")
    assert position_error(model, full, red, simulate(red, (0.0, 0.6), 2e-3, rho_inf=0.9)) < 1e-8
    errs = []
    for n in (1, 4, 8):
        red = reduce(model, boundary=["start", "end"], modes=0, enrich=[TangentModes(n)])
        errs.append(position_error(model, full, red, simulate(red, (0.0, 0.6), 2e-3, rho_inf=0.9)))
    assert all(a > b for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 0.5 * errs[0], errs
