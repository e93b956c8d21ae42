"""Static large-deflection cantilever: ancflex planar cable against Exudyn's ANCFCable2D.

Run:  python benchmarks/bench_cable_exudyn.py [--k 5] [--repeat 3]
(needs the ``bench`` extra: ``pip install -e .[bench]`` installs ``exudyn``)

Problem: L = 1 m, 10 x 10 mm section, E = 10 MPa (``EA L^2 / EI = 1.2e5``), clamped at
x = 0, dead tip force ``P = k EI / L^2`` downwards (default ``k = 5``), 10 equal load steps
in both codes, Newton to relative residual tolerances ``ANCFLEX_TOL = 1e-10`` (see there) and
``EXUDYN_TOL = 1e-8`` (Exudyn's default); either is far below the discretisation errors.  Both meshes: 8 ... 128 equal elements, the same nodes.

Prints (1) the tip position of both against the inextensible elastica (from
``scipy.integrate.solve_bvp``: ``theta'' = k cos(theta)``) and the wall time of the static
solve (model built, not timed) with the ratio ancflex / Exudyn; (2) ancflex's
``Model.internal_force_and_tangent`` (element kernels + CSR assembly) per element for
8 ... 4096 elements.  Best of ``--repeat`` runs; one thread for both (Exudyn
``parallel.numberOfThreads = 1``; ancflex single-threaded BLAS in ``solve_static``).

The two elements differ: ancflex uses the linearised curvature ``r_xx`` (constant bending
stiffness, the seed's split) and the Green strain ``(r_x.r_x - 1)/2``; Exudyn's ANCFCable2D
uses the nonlinear curvature ``(r_x x r_xx)/|r_x|^2`` and the engineering strain
``|r_x| - 1`` (Gerstmayr's cable).  Both converge to the elastica up to the axial
extension, ``~ P/EA`` relative.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_bvp

from ancflex import Material, Model, solve_static
from ancflex.elements.cable import Section
from ancflex.mesh import straight_line

L = 1.0
SECTION = Section.rectangle(0.01, 0.01)
MAT = Material(E=1.0e7, rho=1000.0, nu=0.3)
EI = MAT.E * SECTION.Iz
EA = MAT.E * SECTION.A
N_STEPS = 10
#: ancflex Newton tolerance (the default; solve_static also accepts a residual at its
#: round-off floor ~ |K| eps |q|, which grows like nel^3 for bending-dominated cables)
ANCFLEX_TOL = 1e-10
#: Exudyn's default static Newton relative tolerance
EXUDYN_TOL = 1e-8
SIZES = (8, 16, 32, 64, 128)
KERNEL_SIZES = (8, 32, 128, 512, 1024, 4096)
ITERATIONS: list[int] = []


def elastica_tip(k: float) -> np.ndarray:
    def f(s, y):
        return np.vstack([y[1], k * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])])

    def bc(a, b):
        return np.array([a[0], b[1], a[2], a[3]])
    s = np.linspace(0.0, 1.0, 41)
    y0 = np.zeros((4, s.size))
    y0[2] = s
    sol = solve_bvp(f, bc, s, y0, tol=1e-10, max_nodes=100000)
    if not sol.success:
        raise RuntimeError(sol.message)
    end = sol.sol(1.0)
    return np.array([end[2], end[3]]) * L


def ancflex_model(nel: int, P: float, mean: bool = False):
    m = Model(2)
    body = m.add_mesh(straight_line([0.0, 0.0], [L, 0.0], nel), material=MAT, section=SECTION,
                      mean_axial_strain=mean)
    m.fix(body.node_set("start"), ("r", "r_x"))
    tip = int(body.node_set("end")[0])
    m.add_nodal_force(tip, [0.0, -P])
    m.finalize()
    return m, tip


def ancflex_solve(nel: int, P: float, mean: bool = False):
    m, tip = ancflex_model(nel, P, mean)
    t0 = time.perf_counter()
    res = solve_static(m, n_steps=N_STEPS, tol=ANCFLEX_TOL)
    dt = time.perf_counter() - t0
    ITERATIONS.append(res.stats["newton_iterations"])
    return m.node_positions(res.q_final, [tip])[0], dt


def exudyn_solve(nel: int, P: float):
    import exudyn as exu
    from exudyn.itemInterface import (
        CoordinateConstraint,
        LoadForceVector,
        MarkerNodeCoordinate,
        MarkerNodePosition,
        NodePoint2DSlope1,
        NodePointGround,
        ObjectANCFCable2D,
    )
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    h = L / nel
    nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[i * h, 0.0, 1.0, 0.0]))
             for i in range(nel + 1)]
    for i in range(nel):
        mbs.AddObject(ObjectANCFCable2D(length=h, massPerLength=MAT.rho * SECTION.A,
                                        bendingStiffness=EI, axialStiffness=EA,
                                        nodeNumbers=[nodes[i], nodes[i + 1]]))
    ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
    gm = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    for c in range(4):              # clamp: x, y, and both slope components of node 0
        mc = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=c))
        mbs.AddObject(CoordinateConstraint(markerNumbers=[gm, mc]))
    mt = mbs.AddMarker(MarkerNodePosition(nodeNumber=nodes[-1]))
    mbs.AddLoad(LoadForceVector(markerNumber=mt, loadVector=[0.0, -P, 0.0]))
    mbs.Assemble()
    ss = exu.SimulationSettings()
    ss.staticSolver.numberOfLoadSteps = N_STEPS
    ss.staticSolver.newton.relativeTolerance = EXUDYN_TOL
    ss.staticSolver.verboseMode = 0
    ss.solution.file.write = False
    ss.parallel.numberOfThreads = 1
    ss.show.computationTime = False
    ss.show.statistics = False
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse   # default EXUdense: O(n^3)
    t0 = time.perf_counter()
    ok = mbs.SolveStatic(ss)
    dt = time.perf_counter() - t0
    if ok is False:
        raise RuntimeError(f"Exudyn static solve failed with {nel} elements")
    pos = mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)
    return np.asarray(pos[:2]), dt


def best(fn, repeat):
    out = [fn() for _ in range(repeat)]
    return out[0][0], min(o[1] for o in out)


def kernel_time(nel: int, repeat: int) -> float:
    m, _ = ancflex_model(nel, 1.0)
    rng = np.random.default_rng(0)
    q = m.reference_coordinates() + 1e-3 * rng.standard_normal(m.ndof)
    m.internal_force_and_tangent(q)
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            m.internal_force_and_tangent(q)
        dt = (time.perf_counter() - t0) / n
        if dt * n > 0.2 or n > 5000:
            break
        n *= 2
    for _ in range(repeat - 1):
        t0 = time.perf_counter()
        for _ in range(n):
            m.internal_force_and_tangent(q)
        dt = min(dt, (time.perf_counter() - t0) / n)
    return dt / nel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=float, default=5.0, help="load parameter P L^2 / EI")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    P = args.k * EI / L**2
    ref = elastica_tip(args.k)
    u = np.linalg.norm(ref - [L, 0.0])
    print(f"cantilever, P L^2/EI = {args.k:g}: elastica tip ({ref[0]:.6f}, {-ref[1]:.6f}) m, "
          f"P/EA = {P / EA:.1e}")
    try:
        import exudyn
        have_exu = exudyn.__version__
    except ImportError:
        have_exu = None
    print(f"Exudyn {have_exu or 'not installed (pip install exudyn)'}; errors are |tip - elastica| / |u_elastica|")
    print(f"{'nel':>5} | {'ancflex err':>11} {'(mean eps)':>11} {'Newton':>6} {'t [ms]':>8} | "
          f"{'Exudyn err':>11} {'t [ms]':>8} | {'ratio':>6}")
    for nel in SIZES:
        tip, t = best(lambda: ancflex_solve(nel, P), args.repeat)
        its = ITERATIONS[-1]
        tipm, _ = ancflex_solve(nel, P, mean=True)
        e = np.linalg.norm(tip - ref) / u
        em = np.linalg.norm(tipm - ref) / u
        if have_exu:
            tx, tex = best(lambda: exudyn_solve(nel, P), args.repeat)
            ex = np.linalg.norm(tx - ref) / u
            print(f"{nel:5d} | {e:11.2e} {em:11.2e} {its:6d} {1e3 * t:8.1f} | {ex:11.2e} "
                  f"{1e3 * tex:8.1f} | {t / tex:6.2f}")
        else:
            print(f"{nel:5d} | {e:11.2e} {em:11.2e} {its:6d} {1e3 * t:8.1f} |")
    print("\nancflex Model.internal_force_and_tangent (planar cable, kernels + CSR assembly):")
    print(f"{'nel':>6} {'us/element':>11}")
    for nel in KERNEL_SIZES:
        print(f"{nel:6d} {1e6 * kernel_time(nel, args.repeat):11.2f}")


if __name__ == "__main__":
    main()
