"""State equations of constrained ANCF systems: the plant (nonlinear) and its linear model.

The seed (section 3(2)) turns the robot's index-3 DAE into an ODE for controller design by
eliminating the constraint forces.  With *linear* constraints ``C_q q = b(t)`` (pins,
clamps, supports, drives, couplings and engaged latches are all linear in absolute nodal
coordinates) every admissible motion is

.. math::

    q = Z x + P_c\\, b_c(t) + P_u\\, s, \\qquad C_q Z = 0, \\quad P = C_q^+ = [P_c, P_u],

with ``Z`` an orthonormal basis of the null space of ``C_q`` (a selection of the free
coordinates when every constraint fixes coordinates) and ``P`` the pseudo-inverse (a
particular solution; ``Z^T P = 0``).  Rows ``c`` keep their own ``b_c(t)`` (fixed values,
prescribed motions); rows ``u`` are *driven by the controller*: their values ``s`` are states
and their accelerations ``s'' = u_a`` inputs (a ball-screw drive).  Premultiplying
``M q'' + C_q^T lambda = f + B_F u`` by ``Z^T`` removes ``lambda``:

.. math::

    M_{ff}\\, \\ddot x = Z^T \\big(f(t, q, \\dot q) + B_F u - M (P_c \\ddot b_c + P_u u_a)\\big),
    \\qquad \\ddot s = u_a, \\qquad M_{ff} = Z^T M Z,

which, linearised (``K = -df/dq``, ``D = -df/dv``), is the seed's
``M_ff x'' + D_ff x' + K_ff x = f_nl + B u`` with ``K_ff = Z^T K Z``, ``D_ff = Z^T D Z`` and the
drive coupling ``-Z^T (K P_u s + D P_u s' + M P_u u_a)``.  A constraint named as a
:class:`ConstraintForce` input is left out of ``C_q``: its multiplier ``lambda_l`` becomes
the input ``u_l`` with ``B_F = -C_l^T`` (the seed's "latch force treated as an external
force").  See ``docs/control.md``.

State ``X = [y, y']`` with ``y = [x, s]``.  Inputs and outputs are given in the coordinates of
the *full* model (``model.dofs(...)``); for a Craig-Bampton :class:`ReducedModel` they are
mapped through ``T`` (drives must act on boundary coordinates), so the same input and output
specifications serve full and reduced plants.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import DimensionError, InputError
from ..solvers._linalg import free_coordinate_basis

#: above this many free coordinates the projected mass is factorised sparse (SuperLU)
DENSE_MASS_LIMIT = 2000
#: a particular solution of the constraints must reproduce them to this relative accuracy
CONSTRAINT_RTOL = 1e-9

_AXES = "xyz"


# --------------------------------------------------------------------------- linear model
@dataclass
class StateSpace:
    """A linear time-invariant model ``StateSpace(A, B, C, D)`` with labelled signals.

    .. math::

        \\dot{\\delta X} = A\\, \\delta X + B\\, \\delta u, \\qquad
        \\delta y = C\\, \\delta X + D\\, \\delta u,

    deviations from the operating point ``(x0, u0, y0)`` at time ``t``.  A thin record: use
    :meth:`to_control` for everything python-control does (poles, frequency response, LQR,
    interconnection).

    Attributes
    ----------
    A, B, C, D : ndarray
        Shapes (n, n), (n, m), (p, n), (p, m).
    state_labels, input_labels, output_labels : list of str
    x0, u0, y0 : ndarray or None
        The operating point and its output.
    t : float
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_labels: list[str] = field(default_factory=list)
    input_labels: list[str] = field(default_factory=list)
    output_labels: list[str] = field(default_factory=list)
    x0: np.ndarray | None = None
    u0: np.ndarray | None = None
    y0: np.ndarray | None = None
    t: float = 0.0

    def __post_init__(self) -> None:
        self.A, self.B, self.C, self.D = (np.atleast_2d(np.asarray(X, dtype=float))
                                          for X in (self.A, self.B, self.C, self.D))
        n, m, p = self.A.shape[0], self.B.shape[1], self.C.shape[0]
        if (self.A.shape != (n, n) or self.B.shape != (n, m) or self.C.shape != (p, n)
                or self.D.shape != (p, m)):
            raise DimensionError(f"inconsistent state-space shapes A {self.A.shape}, B {self.B.shape}, "
                                 f"C {self.C.shape}, D {self.D.shape}")
        for name, labels, k in (("state", self.state_labels, n), ("input", self.input_labels, m),
                                ("output", self.output_labels, p)):
            if labels and len(labels) != k:
                raise DimensionError(f"{len(labels)} {name} labels for {k} {name}s")

    @property
    def nstates(self) -> int:
        return self.A.shape[0]

    @property
    def ninputs(self) -> int:
        return self.B.shape[1]

    @property
    def noutputs(self) -> int:
        return self.C.shape[0]

    def to_control(self, **kwargs):
        """A python-control ``StateSpace`` (``control.ss``) with the same signal names.

        ``kwargs`` go to ``control.ss`` (e.g. ``name=``).
        """
        import control
        named = {}
        for key, labels in (("states", self.state_labels), ("inputs", self.input_labels),
                            ("outputs", self.output_labels)):
            if labels:
                named[key] = _unique(labels)
        return control.ss(self.A, self.B, self.C, self.D, **named, **kwargs)


def _unique(labels: list[str]) -> list[str]:
    """python-control needs distinct signal names: number repeated ones."""
    seen: dict[str, int] = {}
    out = []
    for s in labels:
        k = seen.get(s, 0)
        seen[s] = k + 1
        out.append((s if k == 0 else f"{s}_{k}").replace(".", "_"))
    return out


# --------------------------------------------------------------------------- signal specs
class DriveAcceleration:
    """Input: the accelerations of constrained coordinates (a drive, e.g. a ball screw).

    The coordinates (of the full model, ``model.dofs(...)``) must be fixed or prescribed by an
    active constraint; the plant replaces their constraint values by the states ``s, s'`` and
    takes ``s'' = u`` as input.
    """

    def __init__(self, dofs, name: str = "a"):
        self.dofs = np.atleast_1d(np.asarray(dofs, dtype=int)).ravel()
        if self.dofs.size == 0:
            raise InputError("DriveAcceleration needs at least one coordinate")
        self.name = name

    @property
    def width(self) -> int:
        return int(self.dofs.size)


class GeneralizedForce:
    """Input: generalized forces ``f += F u`` on the full model's coordinates.

    Give ``dofs`` (one unit force per coordinate) or ``vectors`` (full ndof x k).
    """

    def __init__(self, dofs=None, vectors=None, name: str = "F"):
        if (dofs is None) == (vectors is None):
            raise InputError("GeneralizedForce needs exactly one of dofs= or vectors=")
        self.dofs = None if dofs is None else np.atleast_1d(np.asarray(dofs, dtype=int)).ravel()
        self.vectors = None if vectors is None else np.asarray(vectors, dtype=float)
        if self.vectors is not None and self.vectors.ndim == 1:
            self.vectors = self.vectors[:, None]
        self.name = name

    @property
    def width(self) -> int:
        return int(self.dofs.size if self.dofs is not None else self.vectors.shape[1])


class ConstraintForce:
    """Input: the multiplier of an active constraint (a latch) moved to the right-hand side.

    The plant leaves the constraint out of ``C_q`` (its coordinates become free) and adds
    ``-C_l^T u``: ``u`` has the sign of the integrator's ``lambda`` for that constraint, so
    feeding the DAE's multipliers reproduces the constrained motion.  For a coordinate
    constraint (latch) ``-u`` is the reaction force on the body.
    """

    def __init__(self, constraint, name: str | None = None):
        self.constraint = constraint
        self.name = name or (getattr(constraint, "name", "") or "lambda")

    @property
    def width(self) -> int:
        return int(self.constraint.size())


class NodePosition:
    """Output: positions ``r`` of nodes (components ``components``, default all), optionally
    relative to another node's position (e.g. a tip deflection relative to the driven base)."""

    def __init__(self, nodes, components=None, relative_to: int | None = None, name: str = "r"):
        self.nodes = np.atleast_1d(np.asarray(nodes, dtype=int)).ravel()
        self.components = components
        self.relative_to = relative_to
        self.name = name
        self.velocity = False

    def matrix(self, model) -> tuple[sp.csr_array, list[str]]:
        comps = list(range(model.dim)) if self.components is None else list(np.atleast_1d(self.components))
        rows, cols, vals, labels = [], [], [], []
        for n in self.nodes:
            for c in comps:
                r = len(labels)
                rows.append(r)
                cols.append(int(model.dofs([n], ("r",), [c])[0]))
                vals.append(1.0)
                lab = f"{self.name}_n{int(n)}_{_AXES[int(c)]}"
                if self.relative_to is not None:
                    rows.append(r)
                    cols.append(int(model.dofs([self.relative_to], ("r",), [c])[0]))
                    vals.append(-1.0)
                    lab += f"_rel_n{int(self.relative_to)}"
                labels.append(lab)
        return sp.csr_array((vals, (rows, cols)), shape=(len(labels), model.ndof)), labels


class NodeVelocity(NodePosition):
    """Output: velocities of node positions (same options as :class:`NodePosition`)."""

    def __init__(self, nodes, components=None, relative_to: int | None = None, name: str = "v"):
        super().__init__(nodes, components, relative_to, name)
        self.velocity = True


class LinearOutput:
    """Output ``y = H_q q + H_v v`` for matrices on the full model's coordinates."""

    def __init__(self, Hq=None, Hv=None, labels=None, name: str = "y"):
        if Hq is None and Hv is None:
            raise InputError("LinearOutput needs Hq= or Hv=")
        self.Hq = None if Hq is None else np.atleast_2d(np.asarray(Hq, dtype=float))
        self.Hv = None if Hv is None else np.atleast_2d(np.asarray(Hv, dtype=float))
        self.labels = labels
        self.name = name


# --------------------------------------------------------------------------- helpers
def _dense(A) -> np.ndarray:
    return A.toarray() if sp.issparse(A) else np.asarray(A, dtype=float)


def _full_model(system):
    """``(model, T)``: the full model under ``system`` and the map ``q_full = T q_sys``
    (``T = None`` for a full model)."""
    T = getattr(system, "T", None)
    model = getattr(system, "model", None)
    if T is not None and model is not None:
        return model, sp.csr_array(T)
    return system, None


def _coordinate_labels(system) -> list[str]:
    model, T = _full_model(system)
    n_sys = system.ndof
    if not hasattr(model, "node_kinds"):
        return [f"q{i}" for i in range(n_sys)]
    d = model.dim
    full = []
    for node, kinds in enumerate(model.node_kinds):
        for k in kinds:
            for c in range(d):
                full.append(f"n{node}_{k}_{_AXES[c]}")
    if T is None:
        return full
    labels = [f"e{i}" for i in range(n_sys)]
    f2r = getattr(system, "_full_to_reduced", None)
    if f2r is not None:
        for fi, ri in enumerate(f2r):
            if ri >= 0:
                labels[ri] = full[fi]
    return labels


def _pseudo_inverse(Cq: sp.csr_array) -> sp.csr_array:
    """``C_q^+`` (n, m): exact and sparse when every row fixes one distinct coordinate."""
    m, n = Cq.shape
    if m == 0:
        return sp.csr_array((n, 0))
    counts = np.diff(Cq.indptr)
    if np.all(counts == 1) and np.unique(Cq.indices).size == m:
        return sp.csr_array((1.0 / Cq.data, (Cq.indices, np.arange(m))), shape=(n, m))
    return sp.csr_array(np.linalg.pinv(Cq.toarray()))


# --------------------------------------------------------------------------- the plant
class ConstrainedPlant:
    """The constraint-free state equation of a mechanical system with linear constraints.

    .. math::

        \\dot X = F(t, X, u), \\quad X = [x, s, \\dot x, \\dot s], \\qquad
        Z^T M Z\\, \\ddot x = Z^T \\big(f(t, q, \\dot q) + B_F u - M (P_c \\ddot b_c + P_u u_a)\\big),
        \\quad \\ddot s = u_a,

    with ``q = Z x + P_c b_c(t) + P_u s`` (module docstring).  The active constraint set is
    frozen at construction: build one plant per phase when latches switch.

    Parameters
    ----------
    system : MechanicalSystem
        A :class:`~ancflex.model.Model` or a :class:`~ancflex.reduction.ReducedModel`; its
        active constraints must all be linear in q.
    inputs : sequence of DriveAcceleration, GeneralizedForce, ConstraintForce
        In this order they make up ``u``.
    outputs : sequence of NodePosition, NodeVelocity, LinearOutput, optional
        In this order they make up ``y``; default: ``y = X``.
    t : float
        Time at which the constraint Jacobian is taken (it is constant).

    Attributes
    ----------
    Z : sparse (ndof, nx)
    nx, ns : int
        Free and driven coordinates; ``nstates = 2 (nx + ns)``.
    state_labels, input_labels, output_labels : list of str

    Examples
    --------
    >>> import numpy as np, ancflex
    >>> from ancflex.mesh import straight_line
    >>> from ancflex.control import ConstrainedPlant, DriveAcceleration, NodePosition, linearize
    >>> model = ancflex.Model(2)
    >>> body = model.add_mesh(straight_line([0, 0], [0.35, 0], 4), name="strip",
    ...                       material=ancflex.Material(E=1.1e11, rho=8.8e3), area=1.2e-5, inertia=3.6e-13)
    >>> start, tip = body.node_set("start")[0], body.node_set("end")[0]
    >>> _ = model.fix([start], ("r", "r_x"))
    >>> plant = ConstrainedPlant(model, inputs=[DriveAcceleration(model.dofs([start], "r", [1]))],
    ...                          outputs=[NodePosition([tip], [1], relative_to=start)])
    >>> plant.nx, plant.ns, linearize(plant).A.shape
    (16, 1, (34, 34))
    """

    def __init__(self, system, inputs=(), outputs=None, *, t: float = 0.0):
        self.system = system
        n = self.ndof = int(system.ndof)
        q_ref, _ = system.initial_state()
        self.q_ref = np.asarray(q_ref, dtype=float)
        lin = getattr(system, "linear_constraints", True)
        if not lin:
            raise InputError("ConstrainedPlant eliminates linear constraints only; this system has "
                             "a nonlinear one (e.g. a rigid-body frame). Use a natural-coordinate "
                             "free body without it, or linearise the DAE instead")
        model, T = _full_model(system)
        self.model, self._T = model, T
        Cq = sp.csr_array(system.constraint_jacobian(t, self.q_ref))
        Cq.sort_indices()
        m = Cq.shape[0]
        # rows of each active constraint
        rows_of = {}
        acts = list(system.active_constraints()) if hasattr(system, "active_constraints") else []
        if sum(c.size() for c in acts) == m:
            k = 0
            for c in acts:
                rows_of[id(c)] = np.arange(k, k + c.size())
                k += c.size()
        self.input_specs = list(inputs)
        self.output_specs = None if outputs is None else list(outputs)
        # ---- inputs: widths, removed rows, driven rows, force columns (system coordinates)
        removed: list[np.ndarray] = []
        drive_full: list[int] = []
        for spec in self.input_specs:
            if not isinstance(spec, (DriveAcceleration, GeneralizedForce, ConstraintForce)):
                raise InputError(f"unknown input specification {spec!r}; use DriveAcceleration, "
                                 "GeneralizedForce or ConstraintForce")
        nu = sum(int(s.width) for s in self.input_specs)
        Bf = np.zeros((n, nu))
        acc_cols: list[int] = []
        labels_in: list[str] = []
        coord_labels = _coordinate_labels(system)
        col = 0
        for spec in self.input_specs:
            w = spec.width
            if isinstance(spec, DriveAcceleration):
                drive_full.extend(int(d) for d in spec.dofs)
                acc_cols.extend(range(col, col + w))
                sysd = self._system_dofs(spec.dofs)
                labels_in += [f"{spec.name}_{coord_labels[d]}" for d in sysd]
            elif isinstance(spec, GeneralizedForce):
                if spec.dofs is not None:
                    V = np.zeros((model.ndof, w))
                    V[spec.dofs, np.arange(w)] = 1.0
                    labels_in += [f"{spec.name}_{_coordinate_labels(model)[d]}" for d in spec.dofs]
                else:
                    V = spec.vectors
                    if V.shape[0] != model.ndof:
                        raise DimensionError(f"GeneralizedForce vectors need {model.ndof} rows, got {V.shape[0]}")
                    labels_in += [f"{spec.name}[{i}]" for i in range(w)]
                Bf[:, col:col + w] = V if T is None else _dense(T.T @ V)
            elif isinstance(spec, ConstraintForce):
                c = spec.constraint
                if id(c) not in rows_of:
                    raise InputError(f"ConstraintForce: constraint '{getattr(c, 'name', c)}' is not "
                                     "active (an open latch has no force); engage it first")
                r = rows_of[id(c)]
                removed.append(r)
                Bf[:, col:col + w] = -_dense(Cq[r].T)
                labels_in += [f"{spec.name}[{i}]" for i in range(w)]
            else:
                raise InputError(f"unknown input specification {spec!r}; use DriveAcceleration, "
                                 "GeneralizedForce or ConstraintForce")
            col += w
        kept = np.setdiff1d(np.arange(m), np.concatenate(removed) if removed else [])
        Ck = sp.csr_array(Cq[kept]) if kept.size else sp.csr_array((0, n))
        # driven rows among the kept ones: rows selecting exactly one drive coordinate
        drive_sys = self._system_dofs(np.asarray(drive_full, dtype=int)) if drive_full else np.zeros(0, int)
        urow = []
        counts = np.diff(Ck.indptr)
        for d in drive_sys:
            hit = [i for i in range(Ck.shape[0]) if counts[i] == 1 and Ck.indices[Ck.indptr[i]] == d]
            if not hit:
                raise InputError(f"DriveAcceleration: coordinate {coord_labels[d]} is not fixed or "
                                 "prescribed by an active constraint; fix it (model.fix / prescribe) "
                                 "so that the drive can move it")
            urow.append(hit[0])
        urow = np.asarray(urow, dtype=int)
        crow = np.setdiff1d(np.arange(Ck.shape[0]), urow)
        self._kept, self._crow, self._urow = kept, crow, urow
        Z, free = free_coordinate_basis(Ck, n)
        self.Z = sp.csr_array(Z)
        self.free = free
        P = _pseudo_inverse(Ck)
        self.P_c = sp.csr_array(P[:, crow]) if crow.size else sp.csr_array((n, 0))
        self.P_u = sp.csr_array(P[:, urow]) if urow.size else sp.csr_array((n, 0))
        self.C_c = sp.csr_array(Ck[crow]) if crow.size else sp.csr_array((0, n))
        self.C_u = sp.csr_array(Ck[urow]) if urow.size else sp.csr_array((0, n))
        self.nx, self.ns = self.Z.shape[1], urow.size
        # q = G y + P_c b_c
        self.G = (sp.csr_array(sp.hstack([self.Z, self.P_u], format="csr")) if self.ns
                  else self.Z)
        self.B_F = Bf
        S = np.zeros((self.ns, nu))
        S[np.arange(self.ns), acc_cols] = 1.0
        self.S_acc = S
        self.ninputs = nu
        M = system.mass()
        Mff = self.Z.T @ M @ self.Z
        self._M = M
        if self.nx > DENSE_MASS_LIMIT and sp.issparse(Mff):
            import scipy.sparse.linalg as spla
            lu = spla.splu(sp.csc_array(Mff))
            self._msolve = lu.solve
        else:
            cf = sla.cho_factor(_dense(Mff))
            self._msolve = lambda b: sla.cho_solve(cf, b)
        # ---- labels
        if free is not None:
            xl = [coord_labels[i] for i in free]
        else:
            xl = [f"z{i}" for i in range(self.nx)]
        sl = [f"s_{coord_labels[d]}" for d in drive_sys]
        pos = xl + sl
        self.state_labels = pos + [f"d({s})" for s in pos]
        self.input_labels = labels_in
        self._setup_outputs()

    # -- construction helpers
    def _system_dofs(self, full_dofs) -> np.ndarray:
        full_dofs = np.asarray(full_dofs, dtype=int)
        if self._T is None:
            return full_dofs
        return np.asarray(self.system.reduced_dofs(full_dofs), dtype=int)

    def _setup_outputs(self) -> None:
        n = self.ndof
        if self.output_specs is None:
            self._Hq = self._Hv = None
            self.output_labels = list(self.state_labels)
            self.noutputs = self.nstates
            return
        Hq, Hv, labels = [], [], []
        for spec in self.output_specs:
            if isinstance(spec, NodePosition):
                H, lab = spec.matrix(self.model)
                H = _dense(H)
                z = np.zeros_like(H)
                Hq.append(z if spec.velocity else H)
                Hv.append(H if spec.velocity else z)
            elif isinstance(spec, LinearOutput):
                p = (spec.Hq if spec.Hq is not None else spec.Hv).shape[0]
                nf = self.model.ndof
                hq = np.zeros((p, nf)) if spec.Hq is None else spec.Hq
                hv = np.zeros((p, nf)) if spec.Hv is None else spec.Hv
                if hq.shape != (p, nf) or hv.shape != (p, nf):
                    raise DimensionError(f"LinearOutput matrices need shape ({p}, {nf})")
                Hq.append(hq)
                Hv.append(hv)
                lab = spec.labels or [f"{spec.name}[{i}]" for i in range(p)]
            else:
                raise InputError(f"unknown output specification {spec!r}; use NodePosition, "
                                 "NodeVelocity or LinearOutput")
            labels += list(lab)
        Hq, Hv = np.vstack(Hq), np.vstack(Hv)
        if self._T is not None:
            Hq, Hv = _dense(sp.csr_array(Hq) @ self._T), _dense(sp.csr_array(Hv) @ self._T)
        assert Hq.shape[1] == n
        self._Hq, self._Hv = Hq, Hv
        self.output_labels = labels
        self.noutputs = len(labels)

    # -- sizes
    @property
    def npos(self) -> int:
        return self.nx + self.ns

    @property
    def nstates(self) -> int:
        return 2 * self.npos

    # -- constraint data
    def prescribed(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(b_c, b_c', b_c'')`` of the kept, not driven constraint rows at time ``t``."""
        z = np.zeros(self.ndof)
        sysm = self.system
        b = -np.asarray(sysm.constraints(t, z))[self._kept][self._crow]
        bd = -np.asarray(sysm.constraint_time_derivative(t, z))[self._kept][self._crow]
        bdd = -np.asarray(sysm.constraint_second_time_derivative(t, z))[self._kept][self._crow]
        return b, bd, bdd

    def coordinates(self, t: float, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """System coordinates and velocities ``(q, v)`` of the state ``X`` at time ``t``."""
        X = np.asarray(X, dtype=float)
        if X.shape != (self.nstates,):
            raise DimensionError(f"the plant state has {self.nstates} entries, got shape {X.shape}")
        y, yd = X[:self.npos], X[self.npos:]
        b, bd, _ = self.prescribed(t)
        return self.G @ y + self.P_c @ b, self.G @ yd + self.P_c @ bd

    def state(self, q: np.ndarray, v: np.ndarray | None = None, t: float | None = None) -> np.ndarray:
        """The plant state of system coordinates ``(q, v)``: ``x = Z^T q``, ``s = C_u q``.

        With ``t`` given, checks that ``q`` satisfies the kept constraints at ``t``.
        """
        q = np.asarray(q, dtype=float)
        v = np.zeros_like(q) if v is None else np.asarray(v, dtype=float)
        if q.shape != (self.ndof,) or v.shape != (self.ndof,):
            raise DimensionError(f"q and v need shape ({self.ndof},)")
        if t is not None and self._crow.size:
            b = self.prescribed(t)[0]
            res = np.linalg.norm(self.C_c @ q - b)
            if res > CONSTRAINT_RTOL * max(1.0, np.linalg.norm(b), np.linalg.norm(q)):
                raise InputError(f"q violates the plant's constraints at t={t} (residual {res:.2e})")
        y = np.concatenate([self.Z.T @ q, self.C_u @ q])
        yd = np.concatenate([self.Z.T @ v, self.C_u @ v])
        return np.concatenate([y, yd])

    def initial_state(self) -> np.ndarray:
        """The state of the system's initial coordinates and velocities."""
        q0, v0 = self.system.initial_state()
        return self.state(q0, v0)

    def _u(self, u) -> np.ndarray:
        if u is None:
            return np.zeros(self.ninputs)
        u = np.atleast_1d(np.asarray(u, dtype=float)).ravel()
        if u.shape != (self.ninputs,):
            raise DimensionError(f"the plant has {self.ninputs} inputs, got {u.size}")
        return u

    # -- the state equation
    def rhs(self, t: float, X: np.ndarray, u=None) -> np.ndarray:
        """``dX/dt = F(t, X, u)``; ``u`` defaults to zero (usable with ``solve_ivp``)."""
        u = self._u(u)
        q, v = self.coordinates(t, X)
        _, _, bdd = self.prescribed(t)
        f = self.system.force(t, q, v) + self.B_F @ u
        ua = self.S_acc @ u
        a_p = self.P_c @ bdd + self.P_u @ ua
        xdd = self._msolve(self.Z.T @ (f - self._M @ a_p))
        return np.concatenate([X[self.npos:], xdd, ua])

    def outputs(self, t: float, X: np.ndarray, u=None) -> np.ndarray:
        """``y = H_q q + H_v v`` (or ``X`` when the plant has no output specification)."""
        if self._Hq is None:
            return np.asarray(X, dtype=float).copy()
        q, v = self.coordinates(t, X)
        return self._Hq @ q + self._Hv @ v

    def jacobian(self, t: float, X: np.ndarray, u=None) -> np.ndarray:
        """``dF/dX`` (analytic, from ``force_jacobians``), e.g. ``jac=`` for ``solve_ivp``."""
        return self._linear_parts(t, X, u)[0]

    def _linear_parts(self, t, X, u):
        u = self._u(u)
        q, v = self.coordinates(t, X)
        K, D = self.system.force_jacobians(t, q, v)
        npos, nx = self.npos, self.nx
        G = self.G
        ZK = _dense(self.Z.T @ (K @ G))
        A = np.zeros((2 * npos, 2 * npos))
        A[:npos, npos:] = np.eye(npos)
        A[npos:npos + nx, :npos] = -self._msolve(ZK)
        if D is not None:
            A[npos:npos + nx, npos:] = -self._msolve(_dense(self.Z.T @ (D @ G)))
        B = np.zeros((2 * npos, self.ninputs))
        if self.ninputs:
            MPu = _dense(self._M @ (self.P_u @ self.S_acc)) if self.ns else 0.0
            B[npos:npos + nx] = self._msolve(_dense(self.Z.T @ (self.B_F - MPu)))
            B[npos + nx:] = self.S_acc
        return A, B

    def output_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(C, D)`` of the (linear) output map."""
        if self._Hq is None:
            return np.eye(self.nstates), np.zeros((self.nstates, self.ninputs))
        G = _dense(self.G)
        C = np.hstack([self._Hq @ G, self._Hv @ G])
        return C, np.zeros((self.noutputs, self.ninputs))

    def to_control(self, **kwargs):
        """The plant as a python-control ``NonlinearIOSystem`` (``control.nlsys``)."""
        import control
        return control.nlsys(lambda t, x, u, params: self.rhs(t, x, u),
                             lambda t, x, u, params: self.outputs(t, x, u),
                             states=_unique(self.state_labels), inputs=_unique(self.input_labels) or 0,
                             outputs=_unique(self.output_labels), **kwargs)
