"""Nodes, coordinates, element groups and sparse assembly: the full ANCF model.

Coordinates
-----------
Every node carries a tuple of coordinate kinds (``r``, ``r_x``, ``r_y``, ``r_z``, ``r_xy``);
each (node, kind) pair is one *scalar coordinate* ``s`` holding a ``dim``-vector, and the
global coordinate of component ``i`` is ``s * dim + i``.  Because every component is
interpolated by the same scalar functions, the constant matrices are Kronecker products
``M = m ⊗ I_dim`` and ``K_c = k ⊗ I_dim`` of scalar matrices ``m``, ``k`` over scalar
coordinates (the seed's ``I_3 ⊗ k`` in component-major order).  The element-to-system map (the
seed's "velocity transformation matrix") is the integer connectivity ``scalar_conn``.

Equation of motion
------------------
.. math::

    M \\ddot q + D \\dot q + K_c (q - q_0) + Q_{nl}(q) + C_q^T \\lambda = Q_{ext}(t, q),
    \\qquad C(q, t) = 0.

``Model`` implements :class:`ancflex.system.MechanicalSystem`.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .constraints.base import Constraint, CoordinateConstraint
from .elements.base import ElementFamily
from .errors import DimensionError, InputError
from .loads import GradientMoment, Load, PressureLoad, check_gradient_moments, section_moment_split
from .materials import Material
from .mesh.base import Mesh

#: up to this many coordinates the tangent is returned as a dense array
DENSE_TANGENT_LIMIT = 200

#: family name -> (module, class); each class is built as ``cls.from_block(X0, size, material, **params)``
FAMILIES = {
    "plate": ("ancflex.elements.plate", "Plate"),
    "cable": ("ancflex.elements.cable", "Cable"),
    "beam3d": ("ancflex.elements.beam3d", "Beam3D"),
    "rigid": ("ancflex.elements.rigid", "RigidBody"),
}


def family_class(name: str) -> type[ElementFamily]:
    if name not in FAMILIES:
        raise InputError(f"unknown element family '{name}'; known: {', '.join(sorted(FAMILIES))}")
    mod, cls = FAMILIES[name]
    return getattr(importlib.import_module(mod), cls)


@dataclass
class ElementGroup:
    """A family instance with its connectivity into the scalar coordinates."""

    family: ElementFamily
    scalar_conn: np.ndarray   # (nel, nshape) scalar coordinate indices
    body: str
    # filled by Model.finalize: positions of each (e, a, b) block in the global block pattern
    block_map: np.ndarray | None = None
    csr_map: np.ndarray | None = None
    dense_map: np.ndarray | None = None
    native: bool = False      # csr_map / dense_map index the family's native tangent order
    compiled: object = None   # compiled force + tangent kernel with its slot maps, or None
    compiled_slots: dict = field(default_factory=dict)


@dataclass
class Body:
    """A flexible body added from a mesh: its nodes (global ids) and named node sets."""

    name: str
    model: Model
    nodes: np.ndarray
    node_sets: dict[str, np.ndarray] = field(default_factory=dict)
    groups: list[int] = field(default_factory=list)

    def node_set(self, name: str) -> np.ndarray:
        if name not in self.node_sets:
            raise InputError(f"body '{self.name}' has no node set '{name}'; it has: "
                             f"{', '.join(sorted(self.node_sets))}")
        ids = self.node_sets[name]
        if ids.size == 0:
            raise InputError(f"node set '{name}' of body '{self.name}' is empty")
        return ids

    def select(self, predicate) -> np.ndarray:
        """Global ids of this body's nodes whose reference position ``x`` (n, dim) satisfies
        ``predicate(x) -> bool array``, e.g. ``body.select(lambda x: x[:, 0] > 0.1)``."""
        pos = self.model.node_positions(self.model.reference_coordinates(), self.nodes)
        return self.nodes[np.asarray(predicate(pos), dtype=bool)]

    def dofs(self, nodes, kinds=("r",), components=None) -> np.ndarray:
        """Global coordinates of ``nodes`` (a set name or global ids) for ``kinds``."""
        ids = self.node_set(nodes) if isinstance(nodes, str) else np.asarray(nodes, dtype=int).ravel()
        return self.model.dofs(ids, kinds, components)


class Model:
    """A full ANCF model: bodies, elements, loads, constraints; assembly on a fixed pattern.

    Parameters
    ----------
    dim : int
        Spatial dimension, 2 (planar) or 3.
    """

    def __init__(self, dim: int = 3):
        if dim not in (2, 3):
            raise InputError(f"model dim must be 2 or 3, got {dim!r}")
        self.dim = dim
        self.node_kinds: list[tuple[str, ...]] = []
        self._node_first: list[int] = []      # first scalar coordinate of each node
        self._ref_chunks: list[np.ndarray] = []
        self.nscalar = 0
        self.groups: list[ElementGroup] = []
        self.bodies: dict[str, Body] = {}
        self.constraint_set: list[Constraint] = []
        self.loads: list[Load] = []
        self.point_masses: list[tuple[int, float]] = []
        self.gravity = np.zeros(dim)
        self.rayleigh = (0.0, 0.0)      # D = alpha M + beta K_c
        self.extra_forces: list = []    # objects with force(t,q,v) and jacobians(t,q,v) (drag etc.)
        #: tangent as a dense array (small models: avoids sparse overhead per Newton iteration);
        #: None: dense up to DENSE_TANGENT_LIMIT coordinates
        self.dense_tangent: bool | None = None
        #: use compiled (numba) element kernels where a family has one (plates): True, False,
        #: or None = when numba is installed
        self.compiled_kernels: bool | None = None
        self._v0: np.ndarray | None = None
        self._q0_override: np.ndarray | None = None
        self._final = False

    # -- building ------------------------------------------------------------------------------
    def add_nodes(self, kinds: tuple[str, ...], coords: np.ndarray) -> np.ndarray:
        """Add nodes carrying ``kinds`` with reference coordinates (n, len(kinds), dim)."""
        coords = np.asarray(coords, dtype=float)
        if coords.ndim != 3 or coords.shape[1:] != (len(kinds), self.dim):
            raise DimensionError(f"node coords must have shape (n, {len(kinds)}, {self.dim}), got {coords.shape}")
        self._check_open()
        first = len(self.node_kinds)
        for i in range(coords.shape[0]):
            self.node_kinds.append(tuple(kinds))
            self._node_first.append(self.nscalar + i * len(kinds))
        self.nscalar += coords.shape[0] * len(kinds)
        self._ref_chunks.append(coords.reshape(-1, self.dim))
        return np.arange(first, first + coords.shape[0])

    def scalar_index(self, node: int, kind: str) -> int:
        kinds = self.node_kinds[node]
        if kind not in kinds:
            raise InputError(f"node {node} has no coordinate '{kind}' (it carries {kinds})")
        return self._node_first[node] + kinds.index(kind)

    def dofs(self, nodes, kinds=("r",), components=None) -> np.ndarray:
        """Global coordinate indices of ``nodes`` x ``kinds`` x ``components``."""
        nodes = np.atleast_1d(np.asarray(nodes, dtype=int))
        if isinstance(kinds, str):
            kinds = (kinds,)
        comps = range(self.dim) if components is None else np.atleast_1d(components)
        for c in comps:
            if not 0 <= int(c) < self.dim:
                raise InputError(f"component {c} out of range for a {self.dim}D model")
        out = [self.scalar_index(int(n), k) * self.dim + int(c) for n in nodes for k in kinds for c in comps]
        return np.asarray(out, dtype=int)

    def add_mesh(self, mesh: Mesh, *, material: Material, name: str | None = None,
                 **params) -> Body:
        """Add a flexible body: the mesh's nodes and one element group per block.

        ``params`` go to the family (e.g. ``thickness=`` and ``quadrature=`` for plates).
        """
        if mesh.dim != self.dim:
            raise DimensionError(f"a {mesh.dim}D mesh cannot go into a {self.dim}D model")
        if not isinstance(material, Material):
            raise InputError("material must be an ancflex.Material")
        name = name or f"body{len(self.bodies)}"
        if name in self.bodies:
            raise InputError(f"a body named '{name}' exists already")
        nodes = self.add_nodes(mesh.kinds, mesh.coords)
        body = Body(name, self, nodes, {k: nodes[v] for k, v in mesh.node_sets.items()})
        ref = self.reference_coordinates_scalar()
        for blk in mesh.blocks:
            cls = family_class(blk.family)
            gnodes = nodes[np.asarray(blk.nodes, dtype=int)]
            conn = np.array([[self.scalar_index(n, k) for n in row for k in blk.kinds] for row in gnodes],
                            dtype=int)
            X0 = ref[conn]                                       # (nel, nshape, dim)
            fam = cls.from_block(X0, blk.size, material, **params)
            self.groups.append(ElementGroup(fam, conn, name))
            body.groups.append(len(self.groups) - 1)
        self.bodies[name] = body
        return body

    def add_rigid_body(self, mass: float, inertia, position, orientation=None, *,
                       name: str | None = None) -> Body:
        """A rigid body in natural coordinates (node kinds ``r, r_x, r_y, r_z``).

        Parameters
        ----------
        mass : float
        inertia : array (3, 3)
            Inertia tensor about the centre of mass, in body axes [kg m^2].
        position : array (3,)
            Centre of mass.
        orientation : array (3, 3), optional
            Rotation matrix whose columns are the body axes (default identity).

        The body's frame is kept orthonormal by a :class:`~ancflex.constraints.joints.RigidFrame`
        constraint; its node set ``"center"`` is the body node.
        """
        from .constraints.joints import RigidFrame
        if self.dim != 3:
            raise InputError("rigid bodies with rotation need a 3D model; use add_point_mass in 2D")
        R = np.eye(3) if orientation is None else np.asarray(orientation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-10) or np.linalg.det(R) < 0:
            raise InputError("rigid body orientation must be a rotation matrix")
        name = name or f"body{len(self.bodies)}"
        if name in self.bodies:
            raise InputError(f"a body named '{name}' exists already")
        coords = np.vstack([np.asarray(position, dtype=float)[None], R.T])[None]   # rows: r, e1, e2, e3
        node = self.add_nodes(("r", "r_x", "r_y", "r_z"), coords)
        conn = np.array([[self.scalar_index(int(node[0]), k) for k in ("r", "r_x", "r_y", "r_z")]])
        fam = family_class("rigid")(coords, mass, inertia)
        self.groups.append(ElementGroup(fam, conn, name))
        body = Body(name, self, node, {"center": node, "all": node}, [len(self.groups) - 1])
        self.bodies[name] = body
        self.add_constraint(RigidFrame(self.dofs(node, ("r_x", "r_y", "r_z")), name=f"{name} frame"))
        return body

    def attach(self, node: int, body: Body, kinds=("r",), name: str = "") -> Constraint:
        """Attach a node's coordinates to a rigid body at their reference body-frame location.

        ``r = r_b + sum_k s_k e_k`` (and for a gradient kind ``g = sum_k a_k e_k``), linear in q.
        """
        from .constraints.joints import LinearConstraint
        bnode = int(body.nodes[0])
        if self.node_kinds[bnode] != ("r", "r_x", "r_y", "r_z") or body.groups == []:
            raise InputError(f"'{body.name}' is not a rigid body")
        ref = self.reference_coordinates().reshape(self.nscalar, self.dim)
        rb = ref[self.scalar_index(bnode, "r")]
        Rb = np.stack([ref[self.scalar_index(bnode, k)] for k in ("r_x", "r_y", "r_z")], axis=1)
        rows, cols, vals = [], [], []
        row = 0
        for kind in (kinds,) if isinstance(kinds, str) else kinds:
            x = ref[self.scalar_index(int(node), kind)]
            s = Rb.T @ (x - rb) if kind == "r" else Rb.T @ x
            for i in range(3):
                entries = [(self.scalar_index(int(node), kind) * 3 + i, 1.0)]
                if kind == "r":
                    entries.append((self.scalar_index(bnode, "r") * 3 + i, -1.0))
                entries += [(self.scalar_index(bnode, kk) * 3 + i, -s[k])
                            for k, kk in enumerate(("r_x", "r_y", "r_z"))]
                for col, val in entries:
                    rows.append(row)
                    cols.append(col)
                    vals.append(val)
                row += 1
        A = sp.csr_array((vals, (rows, cols)), shape=(row, self.ndof))
        return self.add_constraint(LinearConstraint(A, np.zeros(row), name=name or f"attach {node}"))

    def couple(self, nodes_a, nodes_b, kinds=("r",), *, keep_offset: bool = True, name: str = "") -> Constraint:
        """Make coordinates of two node lists move together (node coupling)."""
        from .constraints.joints import Coupling
        a = self.dofs(nodes_a, kinds)
        b = self.dofs(nodes_b, kinds)
        q0 = self.reference_coordinates()
        off = (q0[a] - q0[b]) if keep_offset else np.zeros(a.size)
        return self.add_constraint(Coupling(a, b, self.ndof, offset=off, name=name or "coupling"))

    def add_latch(self, nodes, kinds=("r",), components=None, *, position=None, engaged: bool = False,
                  name: str = "latch"):
        """A latch on coordinates, switched by events (see :class:`~ancflex.constraints.joints.Latch`)."""
        from .constraints.joints import Latch
        lt = Latch(self.dofs(nodes, kinds, components), position=position, engaged=engaged, name=name)
        if engaged and position is None:
            lt.values = self.reference_coordinates()[lt.dofs()]
        self.constraint_set.append(lt)
        return lt

    def add_point_mass(self, node: int, mass: float) -> None:
        """A lumped mass at a node's position coordinate (a rigid particle when alone)."""
        if not float(mass) > 0:
            raise InputError(f"point mass must be positive, got {mass}")
        self._check_open()
        self.point_masses.append((int(node), float(mass)))

    def set_gravity(self, g) -> None:
        g = np.asarray(g, dtype=float)
        if g.shape != (self.dim,):
            raise DimensionError(f"gravity must have {self.dim} components, got shape {g.shape}")
        self.gravity = g
        if self._final:
            self._refresh_gravity()

    def add_load(self, load: Load) -> Load:
        self.loads.append(load)
        return load

    def add_nodal_force(self, node: int, F, amplitude=None) -> Load:
        F = np.asarray(F, dtype=float)
        if F.shape != (self.dim,):
            raise DimensionError(f"nodal force needs {self.dim} components")
        vec = np.zeros(self.ndof)
        vec[self.dofs([node], ("r",))] = F
        return self.add_load(Load(vec, amplitude, name=f"force@{node}"))

    def add_nodal_moment(self, node: int, moment, kind: str = "r_x", amplitude=None) -> Load:
        """A moment at ``node`` through its gradient ``kind`` (see :class:`GradientMoment`).

        Its component along that gradient does no work; the model refuses a node's moments
        that do no work at all and warns when a component is lost
        (:func:`ancflex.loads.check_gradient_moments`).  For a 24-DOF beam node use
        :meth:`add_section_moment`."""
        return self.add_load(GradientMoment(self.dofs([node], (kind,)), moment, amplitude,
                                            name=f"moment@{node}"))

    def add_section_moment(self, node: int, moment, amplitude=None) -> list[Load]:
        """A moment on a 24-DOF beam node, shared by ``r_x, r_y, r_z`` in proportion to the
        element's stiffness shares (:func:`ancflex.loads.section_moment_split`), so that it
        does the work ``M · dtheta`` and distorts no section.  Returns the gradient loads."""
        from .elements.beam3d import Beam3D
        kinds = self.node_kinds[int(node)] if 0 <= int(node) < len(self.node_kinds) else ()
        for g in self.groups:
            if not isinstance(g.family, Beam3D) or "r_y" not in kinds:
                continue
            hit = np.argwhere(g.scalar_conn == self.scalar_index(int(node), "r_y"))
            if hit.size:
                e, a = int(hit[0, 0]), int(hit[0, 1])
                split = section_moment_split(g.family, e, 0 if a < 4 else 1, moment)
                return [self.add_nodal_moment(int(node), m, kind=k, amplitude=amplitude)
                        for k, m in split.items() if np.any(m != 0.0)]
        raise InputError(f"add_section_moment needs a node of a 24-DOF beam (beam3d), node "
                         f"{node} is not one; use add_nodal_moment(node, moment, kind)")

    def add_pressure(self, body: str, p: float, amplitude=None) -> Load:
        """Follower pressure ``p`` [Pa] on every plate element of ``body``."""
        if body not in self.bodies:
            raise InputError(f"no body named '{body}'")
        gids = [gi for gi in self.bodies[body].groups
                if hasattr(self.groups[gi].family, "pressure_force_and_tangent")]
        if not gids:
            raise InputError(f"body '{body}' has no plate elements to carry a pressure")
        return self.add_load(PressureLoad(self, gids, p, amplitude))

    def add_constraint(self, c: Constraint) -> Constraint:
        if isinstance(c, CoordinateConstraint) and c.values is None and c.motion is None:
            c.values = self.reference_coordinates()[c.dofs()]
        self.constraint_set.append(c)
        return c

    def fix(self, nodes, kinds=("r",), components=None, name: str = "") -> CoordinateConstraint:
        """Fix coordinates at their reference values: a pin is ``kinds=("r",)``, a clamp all kinds."""
        return self.add_constraint(CoordinateConstraint(self.dofs(nodes, kinds, components), name=name))

    def prescribe(self, nodes, kinds, components, motion, name: str = "") -> CoordinateConstraint:
        """Prescribe coordinates as functions of time: ``motion(t) -> (value, velocity, accel.)``."""
        return self.add_constraint(CoordinateConstraint(self.dofs(nodes, kinds, components),
                                                        motion=motion, name=name))

    def set_initial_velocity(self, v0: np.ndarray) -> None:
        v0 = np.asarray(v0, dtype=float)
        if v0.shape != (self.ndof,):
            raise DimensionError(f"initial velocity must have shape ({self.ndof},)")
        self._v0 = v0.copy()

    def set_initial_coordinates(self, q0: np.ndarray) -> None:
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (self.ndof,):
            raise DimensionError(f"initial coordinates must have shape ({self.ndof},)")
        self._q0_override = q0.copy()

    def _check_open(self) -> None:
        if self._final:
            raise InputError("the model is already assembled; add nodes and masses before solving")

    # -- assembly -----------------------------------------------------------------------------
    @property
    def ndof(self) -> int:
        return self.nscalar * self.dim

    def reference_coordinates_scalar(self) -> np.ndarray:
        if not self._ref_chunks:
            return np.zeros((0, self.dim))
        return np.concatenate(self._ref_chunks, axis=0)

    def reference_coordinates(self) -> np.ndarray:
        """``q0``: the stress-free reference, shape (ndof,)."""
        return self.reference_coordinates_scalar().ravel()

    def dof_positions(self) -> np.ndarray:
        """The reference position of every coordinate, shape (ndof, dim): each ANCF coordinate
        (position and gradient components alike) gets its node's reference position (the
        ``'r'`` coordinate of the node; a node without one: its first).  Used by the sparse
        solver's geometric nested-dissection ordering (:mod:`ancflex.solvers.ordering`)."""
        ref = self.reference_coordinates_scalar()
        pos_scalar = np.empty((self.nscalar,), dtype=np.int64)
        for node, kinds in enumerate(self.node_kinds):
            first = self._node_first[node]
            at = first + (kinds.index("r") if "r" in kinds else 0)
            pos_scalar[first:first + len(kinds)] = at
        return np.repeat(ref[pos_scalar], self.dim, axis=0)

    def finalize(self) -> None:
        """Assemble the constant matrices and the block pattern of the tangent (once)."""
        if self._final:
            return
        if self.nscalar == 0:
            raise InputError("the model has no nodes; add a mesh first")
        ns, d = self.nscalar, self.dim
        self.q_ref = self.reference_coordinates()
        self._check_moment_loads()
        rows, cols, mdat, kdat = [], [], [], []
        mvec = np.zeros(ns)
        for g in self.groups:
            c = g.scalar_conn
            nsh = c.shape[1]
            rows.append(np.repeat(c, nsh, axis=1).ravel())
            cols.append(np.tile(c, (1, nsh)).ravel())
            mdat.append(g.family.scalar_mass().ravel())
            kdat.append(g.family.scalar_stiffness().ravel())
            np.add.at(mvec, c.ravel(), g.family.mass_vector().ravel())
        for node, mass in self.point_masses:
            s = self.scalar_index(node, "r")
            rows.append(np.array([s]))
            cols.append(np.array([s]))
            mdat.append(np.array([mass]))
            kdat.append(np.array([0.0]))
            mvec[s] += mass
        if rows:
            r, c = np.concatenate(rows), np.concatenate(cols)
        else:
            r = c = np.zeros(0, dtype=int)
        m = sp.csr_array((np.concatenate(mdat) if mdat else [], (r, c)), shape=(ns, ns))
        k = sp.csr_array((np.concatenate(kdat) if kdat else [], (r, c)), shape=(ns, ns))
        m.sum_duplicates()
        k.sum_duplicates()
        self.m_scalar, self.k_scalar, self.mass_vector_scalar = m, k, mvec
        # the seed's bending matrix also on curved elements (whose bending is nonlinear): the
        # stiffness reduced bases are built from (ElementFamily.basis_stiffness)
        self.k_basis_scalar = k
        if any(np.any(getattr(g.family, "projected", False)) for g in self.groups):
            kb = [g.family.basis_stiffness().ravel() for g in self.groups]
            kb += [np.array([0.0])] * len(self.point_masses)
            self.k_basis_scalar = sp.csr_array((np.concatenate(kb), (r, c)), shape=(ns, ns))
            self.k_basis_scalar.sum_duplicates()
        eye = sp.identity(d, format="csr")
        self._M = sp.csr_array(sp.kron(m, eye, format="csr"))
        self._Kc = sp.csr_array(sp.kron(k, eye, format="csr"))
        # block pattern: union of all element (a, b) pairs plus the mass pattern
        patt = sp.csr_array((np.ones(r.size), (r, c)), shape=(ns, ns))
        patt.sum_duplicates()
        patt.sort_indices()
        self._indptr, self._indices = patt.indptr.copy(), patt.indices.copy()
        nnzb = self._indices.size
        lookup = sp.csr_array((np.arange(nnzb, dtype=float) + 1.0, self._indices, self._indptr), shape=(ns, ns))
        for g in self.groups:
            cc = g.scalar_conn
            nsh = cc.shape[1]
            rr = np.repeat(cc, nsh, axis=1).ravel()
            co = np.tile(cc, (1, nsh)).ravel()
            g.block_map = (np.asarray(lookup[rr, co]).ravel() - 1).astype(np.int64)
        allmap = (np.concatenate([g.block_map for g in self.groups]) if self.groups
                  else np.zeros(0, dtype=np.int64))
        self._perm = np.argsort(allmap, kind="stable")
        sorted_map = allmap[self._perm]
        self._present = np.unique(sorted_map)
        self._starts = np.searchsorted(sorted_map, self._present)
        # K_c in the block layout, so K_c + K_t is one add on the block data
        kb = np.zeros(nnzb)
        kb_csr = sp.csr_array(k)
        kb_csr.sort_indices()
        kk = sp.csr_array((np.ones(kb_csr.nnz), kb_csr.indices, kb_csr.indptr), shape=(ns, ns))
        pos = np.asarray(lookup[*kk.nonzero()]).ravel() - 1
        kb[pos.astype(int)] = np.asarray(k[*kk.nonzero()]).ravel()
        self._Kc_blocks = kb[:, None, None] * np.eye(d)[None]
        # the CSR layout of the full tangent, and for every element block entry its CSR slot:
        # assembling K_t is then one bincount, with no BSR -> CSR conversion per iteration
        tag = np.arange(1, nnzb * d * d + 1, dtype=float).reshape(nnzb, d, d)
        csr = sp.csr_array(sp.bsr_array((tag, self._indices, self._indptr),
                                        shape=(self.ndof, self.ndof), blocksize=(d, d)).tocsr())
        csr.sort_indices()
        self._csr_indptr, self._csr_indices = csr.indptr.copy(), csr.indices.copy()
        slot_of_block_entry = np.empty(nnzb * d * d, dtype=np.int64)
        slot_of_block_entry[csr.data.astype(np.int64) - 1] = np.arange(csr.data.size)
        for g in self.groups:
            g.csr_map = (slot_of_block_entry.reshape(nnzb, d * d)[g.block_map]).ravel()
            if hasattr(g.family, "native_order"):     # scatter the kernel's own layout directly
                g.csr_map = g.csr_map[g.family.native_order()]
                g.native = True
        self._Kc_csr_data = self._Kc_blocks.reshape(-1)[csr.data.astype(np.int64) - 1]
        self._dense = (self.ndof <= DENSE_TANGENT_LIMIT) if self.dense_tangent is None else self.dense_tangent
        if self._dense:
            rows = np.repeat(np.arange(self.ndof), np.diff(self._csr_indptr))
            flat = rows * self.ndof + self._csr_indices            # CSR slot -> dense flat index
            for g in self.groups:
                g.dense_map = flat[g.csr_map]
            self._Kc_dense = self._Kc.toarray()
        self._attach_compiled_kernels()
        # matrix-vector products per Newton iteration: dense arrays are several times faster
        # than CSR for small models
        self._Kc_mv = self._Kc_dense if self._dense else self._Kc
        self._M_mv = self._M.toarray() if self._dense else self._M
        self._gravity_force = np.outer(mvec, self.gravity).ravel()
        self._final = True

    def _attach_compiled_kernels(self) -> None:
        """Give plate groups the compiled force + tangent kernel (fused with the scatter into
        the tangent's data; see ``elements/_plate_compiled.py``) when enabled."""
        use = self.compiled_kernels
        if use is False:
            return
        from .elements import _plate_compiled as pc
        if not pc.HAVE_NUMBA:
            if use:
                raise InputError("compiled_kernels=True needs numba: pip install numba")
            return
        from .elements.plate import Plate
        for g in self.groups:
            if not (isinstance(g.family, Plate) and g.native):
                continue
            ck = pc.SymmetricPlateKernel(g.family)
            order = g.family.native_order()
            block_slot = np.empty(g.csr_map.size, dtype=np.int64)
            block_slot[order] = g.csr_map
            ck.set_assembly(block_slot, g.scalar_conn)
            g.compiled_slots = {"csr": ck.slot}
            if g.dense_map is not None:
                block_slot[order] = g.dense_map
                g.compiled_slots["dense"] = ck.slot_map(block_slot)
            g.compiled = ck

    def _refresh_gravity(self) -> None:
        self._gravity_force = np.outer(self.mass_vector_scalar, self.gravity).ravel()

    # -- MechanicalSystem ------------------------------------------------------------------------
    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        self.finalize()
        q0 = self.q_ref.copy() if self._q0_override is None else self._q0_override.copy()
        v0 = np.zeros(self.ndof) if self._v0 is None else self._v0.copy()
        return q0, v0

    def mass(self) -> sp.csr_array:
        self.finalize()
        return self._M

    def constant_stiffness(self) -> sp.csr_array:
        """``K_c = k ⊗ I``: bending (and torsion) stiffness, constant."""
        self.finalize()
        return self._Kc

    def damping_matrix(self) -> sp.csr_array | None:
        a, b = self.rayleigh
        if a == 0.0 and b == 0.0:
            return None
        return sp.csr_array(a * self.mass() + b * self.constant_stiffness())

    def _element_coords(self, g: ElementGroup, q: np.ndarray) -> np.ndarray:
        return q.reshape(self.nscalar, self.dim)[g.scalar_conn]

    def nonlinear_force(self, q: np.ndarray) -> np.ndarray:
        """Assembled Green-Lagrange force ``Q_nl(q)``, shape (ndof,)."""
        self.finalize()
        out = np.zeros((self.nscalar, self.dim))
        for g in self.groups:
            if g.compiled is not None:
                g.compiled.add_force(self._element_coords(g, q), out)
                continue
            Qe = g.family.nonlinear_force(self._element_coords(g, q))
            for i in range(self.dim):
                out[:, i] += np.bincount(g.scalar_conn.ravel(), Qe[..., i].ravel(), minlength=self.nscalar)
        return out.ravel()

    def nonlinear_force_and_tangent(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Q_nl(q)`` and the block data (nnzb, dim, dim) of ``K_t`` in the model's pattern."""
        self.finalize()
        d = self.dim
        Q = np.zeros((self.nscalar, d))
        blocks = []
        for g in self.groups:
            Qe, Ke = g.family.nonlinear_force_and_tangent_blocks(self._element_coords(g, q))
            for i in range(d):
                Q[:, i] += np.bincount(g.scalar_conn.ravel(), Qe[..., i].ravel(), minlength=self.nscalar)
            blocks.append(Ke.reshape(-1, d, d))
        nnzb = self._indices.size
        data = np.zeros((nnzb, d, d))
        if blocks:
            allb = np.concatenate(blocks, axis=0)[self._perm]
            data[self._present] = np.add.reduceat(allb, self._starts, axis=0)
        return Q.ravel(), data

    def _bsr(self, blocks: np.ndarray) -> sp.csr_array:
        d = self.dim
        return sp.csr_array(sp.bsr_array((blocks, self._indices, self._indptr),
                                         shape=(self.ndof, self.ndof), blocksize=(d, d)).tocsr())

    def internal_force(self, q: np.ndarray) -> np.ndarray:
        """``K_c (q - q0) + Q_nl(q)``."""
        self.finalize()
        return self._Kc_mv @ (q - self.q_ref) + self.nonlinear_force(q)

    def internal_force_and_tangent(self, q: np.ndarray, dense: bool = False):
        """``K_c (q - q0) + Q_nl(q)`` and its tangent ``K_c + K_t(q)``: CSR, or a dense array
        when ``dense`` (and the model is small enough to have the dense map)."""
        self.finalize()
        dense = dense and self._dense
        d = self.dim
        Q = np.zeros((self.nscalar, d))
        data = self._Kc_dense.ravel().copy() if dense else self._Kc_csr_data.copy()
        for g in self.groups:
            X = self._element_coords(g, q)
            if g.compiled is not None:
                g.compiled.assemble(X, data, Q, g.compiled_slots["dense" if dense else "csr"])
                continue
            if g.native:
                Qe, Ke = g.family.nonlinear_force_and_tangent_native(X)
            else:
                Qe, Ke = g.family.nonlinear_force_and_tangent_blocks(X)
            for i in range(d):
                Q[:, i] += np.bincount(g.scalar_conn.ravel(), Qe[..., i].ravel(), minlength=self.nscalar)
            data += np.bincount(g.dense_map if dense else g.csr_map, Ke.ravel(), minlength=data.size)
        if dense:
            K = data.reshape(self.ndof, self.ndof)
        else:
            K = sp.csr_array((data, self._csr_indices, self._csr_indptr), shape=(self.ndof, self.ndof))
        return self._Kc_mv @ (q - self.q_ref) + Q.ravel(), K

    def _check_moment_loads(self) -> None:
        """A moment along its own gradient does no work: refuse or warn (once per load set;
        loads may be added after ``finalize``)."""
        if getattr(self, "_moments_checked", -1) != len(self.loads):
            check_gradient_moments(self)
            self._moments_checked = len(self.loads)

    def external_force(self, t: float, q: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
        self.finalize()
        self._check_moment_loads()
        f = self._gravity_force.copy()
        for ld in self.loads:
            f += ld.force(t, q)
        if v is not None:
            for ef in self.extra_forces:
                f += ef.force(t, q, v)
        return f

    def external_jacobians(self, t: float, q: np.ndarray, v: np.ndarray | None = None):
        """``(dQ_ext/dq, dQ_ext/dv)``, either may be ``None``."""
        Kq = None
        Kv = None
        for ld in self.loads:
            T = ld.tangent(t, q)
            if T is not None:
                Kq = T if Kq is None else Kq + T
        if v is not None:
            for ef in self.extra_forces:
                Jq, Jv = ef.jacobians(t, q, v)
                if Jq is not None:
                    Kq = Jq if Kq is None else Kq + Jq
                if Jv is not None:
                    Kv = Jv if Kv is None else Kv + Jv
        return Kq, Kv

    def force(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        f = self.external_force(t, q, v) - self.internal_force(q)
        Dm = self.damping_matrix()
        if Dm is not None:
            f -= Dm @ v
        return f

    def force_jacobians(self, t: float, q: np.ndarray, v: np.ndarray):
        """``(-df/dq, -df/dv)``; dense arrays for small models (see :attr:`dense_tangent`)."""
        _, K = self.internal_force_and_tangent(q, dense=True)
        Kq, Kv = self.external_jacobians(t, q, v)
        if Kq is not None:
            K = K - Kq
        D = self.damping_matrix()
        if Kv is not None:
            D = sp.csr_array(-Kv) if D is None else sp.csr_array(D - Kv)
        return K, D

    def check_step(self, t0: float, q0: np.ndarray, v0: np.ndarray, t1: float, q1: np.ndarray,
                   v1: np.ndarray) -> str | None:
        """A reason to reject the step ``(q0, v0) -> (q1, v1)`` from an extra force (contact step
        control, see ``Integrator.step``), or ``None``."""
        for ef in self.extra_forces:
            fn = getattr(ef, "check_step", None)
            why = fn(t0, q0, v0, t1, q1, v1) if fn is not None else None
            if why:
                return why
        return None

    def active_constraints(self) -> list[Constraint]:
        return [c for c in self.constraint_set if c.active]

    def n_constraints(self) -> int:
        return sum(c.size() for c in self.active_constraints())

    def constraints(self, t: float, q: np.ndarray) -> np.ndarray:
        act = self.active_constraints()
        return np.concatenate([c.residual(t, q) for c in act]) if act else np.zeros(0)

    def constraint_jacobian(self, t: float, q: np.ndarray) -> sp.csr_array:
        act = self.active_constraints()
        # linear constraints have a constant Jacobian: cache it per active set
        key = tuple(id(c) for c in act)
        cached = getattr(self, "_cq_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        if not act:
            Cq = sp.csr_array((0, self.ndof))
        else:
            Cq = sp.csr_array(sp.vstack([c.jacobian(t, q, self.ndof) for c in act], format="csr"))
        if all(c.linear for c in act):
            self._cq_cache = (key, Cq)
        return Cq

    @property
    def linear_constraints(self) -> bool:
        """True when every active constraint is linear in q (constant Jacobian)."""
        return all(c.linear for c in self.active_constraints())

    def constraint_force_jacobian(self, t: float, q: np.ndarray, lam: np.ndarray):
        """``d(C_q^T lam)/dq``: the constraints' geometric stiffness; None when all are linear."""
        if self.linear_constraints:
            return None
        out = sp.csr_array((self.ndof, self.ndof))
        k = 0
        for c in self.active_constraints():
            m = c.size()
            J = c.force_jacobian(t, q, lam[k:k + m], self.ndof)
            if J is not None:
                out = out + J
            k += m
        return sp.csr_array(out)

    def constraint_time_derivative(self, t: float, q: np.ndarray) -> np.ndarray:
        act = self.active_constraints()
        return np.concatenate([c.time_derivative(t, q) for c in act]) if act else np.zeros(0)

    def constraint_second_time_derivative(self, t: float, q: np.ndarray) -> np.ndarray:
        act = self.active_constraints()
        return np.concatenate([c.second_time_derivative(t, q) for c in act]) if act else np.zeros(0)

    # -- energies and output ----------------------------------------------------------------------
    def energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Total mechanical energy (kinetic + elastic + potential of gravity and dead loads)."""
        return self.energies(q, v)["total"]

    def energies(self, q: np.ndarray, v: np.ndarray) -> dict[str, float]:
        """Kinetic, elastic (constant + nonlinear) and potential energy, and their total."""
        self.finalize()
        T = 0.5 * float(v @ (self._M_mv @ v))
        dq = q - self.q_ref
        Uc = 0.5 * float(dq @ (self._Kc_mv @ dq))
        Unl = float(sum(g.family.nonlinear_energy(self._element_coords(g, q)).sum() for g in self.groups))
        V = -float(self._gravity_force @ dq)
        V += sum(ld.potential(q, self.q_ref) for ld in self.loads if ld.conservative)
        V += sum(ef.potential(q) for ef in self.extra_forces if hasattr(ef, "potential"))
        return {"kinetic": T, "elastic": Uc + Unl, "potential": V, "total": T + Uc + Unl + V}

    def node_positions(self, q: np.ndarray, nodes=None) -> np.ndarray:
        """Positions of nodes (all by default), shape (n, dim)."""
        nodes = np.arange(len(self.node_kinds)) if nodes is None else np.atleast_1d(nodes)
        Q = np.asarray(q).reshape(self.nscalar, self.dim)
        return Q[[self.scalar_index(int(n), "r") for n in nodes]]
