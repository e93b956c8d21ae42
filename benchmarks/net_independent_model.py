"""An independent model of the net capture's open case: a small frictionless body between crossings.

The case (docs/net.md, section 5): a sphere of radius 0.05 m and 2 kg at 80 m/s hits the
seed's net (8 m x 8 m, 4 x 4 meshes, EA = 2.5 kN, corners pinned) on the cable x = 4 m
midway between the crossings y = 2 m and y = 4 m.  Frictionless, ancflex lets it balance on
the cable, slide off sideways and fall through the 2 m x 2 m mesh.  Is that physics or an
artefact of ancflex's ANCF cables and contact law?

This script decides it with a model that shares nothing with ancflex (no ancflex import):

* **lumped-mass string net**: every cable line is a chain of straight segments (``--seg``
  per mesh side, default 8: 0.25 m), point masses ``rho A s`` lumped at the nodes, the
  segments are tension-only springs ``F = EA (l - l0) / l0`` (engineering strain; ancflex:
  ANCF cubic elements, Green strain, compression and a small bending stiffness), the four
  corners pinned, gravity;
* **a frictionless sphere** (a point mass with radius R) pressing on the cables as a
  distributed penalty: every cable point inside the sphere is pushed out radially with
  ``k_l delta^e`` per unit length (``delta`` = R - its distance from the centre), so every
  material point counts once, wherever the closest point is (ancflex: one point force per
  element at its closest point, ``k delta^1.5``).  Against a straight cable this gives
  ``F = K d^(e + 1/2)``: law "hertz" (``e = 1``) is the 1.5-power law with the ``K`` ancflex
  picks ("auto", stop the body's energy within R/4 of a rigid cable), law "steep"
  (``e = 2``) a 2.5-power law stopping it at the same depth (the outcome must not depend
  on the law);
* integrated by velocity Verlet (explicit, symplectic, fixed step 5 us; ``--dt``) or by
  ``scipy.integrate.solve_ivp`` (DOP853, ``--method DOP853``; correct, much slower): no
  implicit integrator, no step control on the contact.

and with a closed-form argument it rests on (the **swinging-V criterion**).  A cable pushed
into a V of depth ``w`` (the hit point below the chord joining the two ends of the V) can
swing about that chord without stretching.  The body rides on the bottom of the V: its
centre is ``R`` above the contact point along the contact normal.  When the V swings by a
small angle ``phi`` about the chord, the contact point moves on a circle of radius ``w``
about the chord and the body's centre on a circle of radius ``w - R``: for ``w > R`` the
body hangs below the chord like a pendulum (stable), for ``w < R`` it balances above it like
an inverted pendulum (unstable; the lateral offset grows like ``exp(sigma t)``,
``sigma = sqrt(a_n / (R - w))``, ``a_n`` the normal force per mass).  Equivalently: the
lateral stiffness ``T (1/a + 1/b)`` of a string of tension ``T`` and spans ``a, b`` times
``R`` against the normal force ``T (sin alpha_a + sin alpha_b)``.  Without friction the only
thing that holds the body on the cable is ``w > R``; friction adds a tangential force that
resists the first sideways slip.  ``tests/test_net_independent.py`` checks the criterion on
the exact quasi-static energy of a single string and sphere.

Printed: for every initial sideways offset of the body (0, 1e-6, 1e-3 m; the net is mirror
symmetric about x = 4 m, so with offset 0 only round-off breaks the symmetry) and both
contact laws, the body's sideways offset over time, the V depth w at the body against R, the
time of the last contact, the body's height above the net's lowest node at the end, the
outcome; and, with ``--ancflex``, the same quantities from ancflex's run of the case (the
scenario of benchmarks/bench_net.py --capture, offsets 0 and 1e-3 m; minutes of CPU).

Run::

    PYTHONPATH=src python benchmarks/net_independent_model.py [--after 0.1] [--seg 8] [--workers 2] [--ancflex]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp

# the seed's net (examples/net_impact.toml)
SIZE, CELLS = 8.0, 4
E_MOD, RHO, AREA = 1.0e8, 7810.0, 25.0e-6
EA = E_MOD * AREA
G = 9.81
# the open case
R_BODY, M_BODY, V0 = 0.05, 2.0, 80.0
HIT = (4.0, 3.0)


def k_auto(mass: float, speed: float, radius: float, stop_fraction: float = 0.25,
           e: float = 1.5) -> float:
    """ancflex's "auto" penalty stiffness: stops the body's kinetic energy within
    ``stop_fraction`` of its radius against a rigid cable, ``(e+1) E / (s R)^(e+1)``."""
    E = 0.5 * mass * speed ** 2
    return (e + 1.0) * E / (stop_fraction * radius) ** (e + 1.0)


class StringNet:
    """Lumped-mass, tension-only string net with a frictionless sphere (see module doc)."""

    def __init__(self, seg: int = 8, law: str = "hertz", radius: float = R_BODY,
                 mass: float = M_BODY):
        if law not in ("hertz", "steep"):
            raise ValueError(f"law must be 'hertz' or 'steep', got {law!r}")
        self.R, self.mb, self.law = radius, mass, law
        n_line = CELLS * seg                 # segments per cable line
        s = SIZE / n_line
        self.s = s
        coords = {}
        lines = []                           # node indices of every cable line, in order

        def node(x, y):
            key = (round(x / s), round(y / s))
            if key not in coords:
                coords[key] = len(coords)
            return coords[key]

        for i in range(CELLS + 1):
            c = i * SIZE / CELLS
            lines.append([node(c, j * s) for j in range(n_line + 1)])     # along y at x = c
            lines.append([node(j * s, c) for j in range(n_line + 1)])     # along x at y = c
        self.nn = len(coords)
        X0 = np.zeros((self.nn, 3))
        for (ix, iy), k in coords.items():
            X0[k] = (ix * s, iy * s, 0.0)
        self.X0 = X0
        self.lines = np.array(lines)                       # (n_lines, n_line + 1)
        self.a_idx = self.lines[:, :-1].reshape(-1)        # segment ends
        self.b_idx = self.lines[:, 1:].reshape(-1)
        self.nseg_line = n_line
        self.l0 = np.linalg.norm(X0[self.b_idx] - X0[self.a_idx], axis=1)
        m = np.zeros(self.nn)
        np.add.at(m, self.a_idx, 0.5 * RHO * AREA * self.l0)
        np.add.at(m, self.b_idx, 0.5 * RHO * AREA * self.l0)
        self.m = m
        import scipy.sparse as sps
        ns = self.a_idx.size
        # incidence: dX = D X (segment vectors), nodal forces -D^T f
        self.D = sps.csr_array((np.r_[-np.ones(ns), np.ones(ns)],
                                (np.r_[np.arange(ns), np.arange(ns)],
                                 np.r_[self.a_idx, self.b_idx])), shape=(ns, self.nn))
        self.DT = sps.csr_array(self.D.T)
        corners = [coords[(0, 0)], coords[(n_line, 0)], coords[(0, n_line)],
                   coords[(n_line, n_line)]]
        self.free = np.ones(self.nn, dtype=bool)
        self.free[corners] = False
        # distributed penalty k_l delta^e per unit length.  Against a straight rigid cable at
        # penetration d it gives F = k_l sqrt(2 R) C_e d^(e + 1/2), C_e = int (1-u^2)^e du:
        # "hertz" (e = 1): the 1.5-power law of ancflex's "auto" stiffness (stops the body's
        # energy within R/4); "steep" (e = 2): a 2.5-power law stopping it at the same depth
        e = 1.0 if law == "hertz" else 2.0
        Ce = 4.0 / 3.0 if e == 1.0 else 16.0 / 15.0
        E_kin = 0.5 * mass * (V0 * M_BODY / mass) ** 2
        d_stop = 0.25 * radius
        K = (e + 1.5) * E_kin / d_stop ** (e + 1.5)          # F = K d^(e + 1/2)
        self.e, self.k_l = e, K / (np.sqrt(2.0 * radius) * Ce)
        self.k_point = k_auto(mass, V0 * M_BODY / mass, radius)
        self.gx, self.gw = np.polynomial.legendre.leggauss(8)
        # the crossings next to the hit point (the ends of the V) and the hit node
        self.cross_a = coords[(round(HIT[0] / s), round(2.0 / s))]
        self.cross_b = coords[(round(HIT[0] / s), round(4.0 / s))]
        self.hit_line = [i for i, ln in enumerate(lines)
                         if all(abs(X0[k, 0] - HIT[0]) < 1e-12 for k in ln)][0]

    # ------------------------------------------------------------------ contact
    def contact(self, X, c):
        """Segments within reach of the centre ``c``: (segment, closest-point distance)."""
        P0, P1 = X[self.a_idx], X[self.b_idx]
        u = P1 - P0
        w0 = c - P0
        t = np.clip(np.einsum("ij,ij->i", w0, u) / np.einsum("ij,ij->i", u, u), 0.0, 1.0)
        d = w0 - t[:, None] * u
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        seg = np.flatnonzero(dist < self.R)
        return seg, dist[seg]

    def line_forces(self, X, c, seg):
        """Distributed contact along the segments ``seg``: every cable point ``X(t)`` inside
        the sphere is pushed out along ``X - c`` with ``k_l delta^e`` per unit (reference)
        length, ``delta = R - |X - c|``: the potential ``int k_l delta^(e+1) / (e+1) ds``
        counts every material point once (no double count at a node, no jump when the
        closest point changes segment).  Returns (force on the sphere, forces on the
        segment ends a, b, potential)."""
        P0, P1 = X[self.a_idx[seg]], X[self.b_idx[seg]]
        u = P1 - P0
        w0 = P0 - c
        a = np.einsum("ij,ij->i", u, u)
        b = 2.0 * np.einsum("ij,ij->i", u, w0)
        cc = np.einsum("ij,ij->i", w0, w0) - self.R ** 2
        disc = np.sqrt(np.maximum(b * b - 4.0 * a * cc, 0.0))
        t1 = np.clip((-b - disc) / (2.0 * a), 0.0, 1.0)
        t2 = np.clip((-b + disc) / (2.0 * a), 0.0, 1.0)
        half = 0.5 * (t2 - t1)
        tg = 0.5 * (t1 + t2)[:, None] + half[:, None] * self.gx[None, :]     # (k, ng)
        Xg = P0[:, None, :] + tg[..., None] * u[:, None, :]
        r = Xg - c
        dist = np.sqrt(np.einsum("kgi,kgi->kg", r, r))
        delta = np.maximum(self.R - dist, 0.0)
        wq = (half * self.l0[seg])[:, None] * self.gw[None, :]
        p = self.k_l * delta ** self.e * wq / np.maximum(dist, 1e-300)   # force / |r|
        f = p[..., None] * r                                   # on the cable, outward
        fa = np.einsum("kg,kgi->ki", 1.0 - tg, f)
        fb = np.einsum("kg,kgi->ki", tg, f)
        U = float(np.sum(self.k_l * delta ** (self.e + 1.0) / (self.e + 1.0) * wq))
        return -(fa.sum(axis=0) + fb.sum(axis=0)), fa, fb, U

    # ------------------------------------------------------------------ dynamics
    def rhs(self, _t, y):
        nn = self.nn
        X = y[:3 * nn].reshape(nn, 3)
        V = y[3 * nn:6 * nn].reshape(nn, 3)
        c, vc = y[6 * nn:6 * nn + 3], y[6 * nn + 3:]
        dX = self.D @ X
        l = np.sqrt(np.einsum("ij,ij->i", dX, dX))
        T = EA * np.maximum(l - self.l0, 0.0) / self.l0           # tension only
        F = -(self.DT @ ((T / l)[:, None] * dX))        # a pulled toward b, b toward a
        F[:, 2] -= self.m * G
        Fc = np.array([0.0, 0.0, -self.mb * G])
        seg, _ = self.contact(X, c)
        if seg.size:
            fs, fa, fb, _ = self.line_forces(X, c, seg)
            Fc += fs
            np.add.at(F, self.a_idx[seg], fa)
            np.add.at(F, self.b_idx[seg], fb)
        A = F / self.m[:, None]
        A[~self.free] = 0.0
        return np.concatenate([V.reshape(-1), A.reshape(-1), vc, Fc / self.mb])

    def initial(self, offset: float):
        nn = self.nn
        y = np.zeros(6 * nn + 6)
        y[:3 * nn] = self.X0.reshape(-1)
        y[6 * nn:6 * nn + 3] = (HIT[0] + offset, HIT[1], self.R + 0.005)
        y[6 * nn + 5] = -V0 * M_BODY / self.mb
        return y

    def run(self, offset: float, after: float, n_out: int = 2000, dt: float = 5e-6,
            method: str = "verlet"):
        """Integrate ``after`` seconds past the first contact: ``method = "verlet"`` (velocity
        Verlet, fixed step ``dt``: symplectic, one force evaluation per step; ``dt`` = 5 us is
        a seventh of its stability limit on the stiffest contact here) or ``"DOP853"``
        (``scipy.integrate.solve_ivp``, rtol 1e-8: correct but slow, thousands of rejected
        steps at the contact's onsets)."""
        t_end = 0.005 / V0 + after
        y0 = self.initial(offset)
        t0 = time.perf_counter()
        if method == "DOP853":
            t_eval = np.linspace(0.0, t_end, n_out + 1)
            sol = solve_ivp(self.rhs, (0.0, t_end), y0, method="DOP853", t_eval=t_eval,
                            rtol=1e-8, atol=1e-10)
            if not sol.success:
                raise RuntimeError(sol.message)
            ts, Y, note = sol.t, sol.y.T, f"DOP853, {sol.nfev} evaluations"
        else:
            nn = self.nn
            n_steps = int(np.ceil(t_end / dt))
            every = max(1, n_steps // n_out)
            x = np.concatenate([y0[:3 * nn], y0[6 * nn:6 * nn + 3]])
            v = np.concatenate([y0[3 * nn:6 * nn], y0[6 * nn + 3:]])

            def acc(x):
                y = np.concatenate([x[:3 * nn], np.zeros(3 * nn), x[3 * nn:], np.zeros(3)])
                d = self.rhs(0.0, y)
                return np.concatenate([d[3 * nn:6 * nn], d[6 * nn + 3:]])

            a = acc(x)
            ts, Y = [0.0], [y0]
            for k in range(1, n_steps + 1):
                v += 0.5 * dt * a
                x += dt * v
                a = acc(x)
                v += 0.5 * dt * a
                if k % every == 0 or k == n_steps:
                    ts.append(k * dt)
                    Y.append(np.concatenate([x[:3 * nn], v[:3 * nn], x[3 * nn:], v[3 * nn:]]))
            ts, Y, note = np.array(ts), np.array(Y), f"Verlet, dt = {dt:g} s"
        wall = time.perf_counter() - t0
        return self.analyse(ts, Y, offset, wall, note)

    # ------------------------------------------------------------------ results
    def analyse(self, ts, Y, offset, wall, note):
        nn = self.nn
        rows = []
        for t, y in zip(ts, Y):
            X = y[:3 * nn].reshape(nn, 3)
            c = y[6 * nn:6 * nn + 3]
            seg, _ = self.contact(X, c)
            on = bool(np.any(seg // self.nseg_line == self.hit_line))
            # the V: the point of the hit cable under the body against the chord between
            # the neighbouring crossings
            A_, B_ = X[self.cross_a], X[self.cross_b]
            ln = self.lines[self.hit_line]
            P = X[ln]
            k = int(np.argmin(np.linalg.norm(P[:, :2] - c[:2], axis=1)))
            ch = B_ - A_
            lam = np.clip((P[k] - A_) @ ch / (ch @ ch), 0.0, 1.0)
            w = np.linalg.norm(P[k] - (A_ + lam * ch))
            rows.append((t, c[0] - HIT[0], c[2], on, w, X[:, 2].min()))
        rows = np.array(rows, dtype=float)
        return summarise(rows, offset, self.R, wall, note)


def summarise(rows, offset, R, wall, note):
    """``rows``: t, sideways offset, body z, on the hit cable (0/1), V depth w, net's lowest z."""
    t, x, z, on, w, low = rows.T
    touched = np.flatnonzero(on > 0)
    out = dict(offset=offset, wall=wall, note=note)
    out["last_contact"] = float(t[touched[-1]]) if touched.size else float("nan")
    out["first_contact"] = float(t[touched[0]]) if touched.size else float("nan")
    sel = (t >= out["first_contact"]) & (t <= out["last_contact"])
    out["w_max"] = float(np.max(w[sel])) if sel.any() else float("nan")
    wr = w[sel] > R
    out["w_over_R_fraction"] = float(np.mean(wr)) if sel.any() else float("nan")
    out["x_end"] = float(x[-1])
    out["height_end"] = float(z[-1] - low[-1])
    out["in_contact_end"] = bool(on[-1])
    # below the net's lowest point at the end: through the mesh (the cell is 20 diameters
    # wide); otherwise held (on the cable, or between two bounces on it)
    out["outcome"] = ("fell through the mesh" if z[-1] < low[-1]
                      else "held on the cable" if on[-1] or out["last_contact"] > t[-1] - 0.005
                      else "above the net, off the cable")
    # sideways offset at a few times after contact
    tc = out["first_contact"] if touched.size else 0.005 / V0   # (the geometric first touch)
    out["x_at"] = {dt: float(np.interp(tc + dt, t, x)) for dt in (0.01, 0.02, 0.04, 0.06, 0.08)}
    out["w_at"] = {dt: float(np.interp(tc + dt, t, w)) for dt in (0.01, 0.02, 0.04, 0.06, 0.08)}
    return out


# ---------------------------------------------------------------------------- ancflex
def ancflex_case(offset: float, after: float):
    """The same case in ancflex (the scenario of bench_net.py --capture), same rows."""
    import tomllib
    from pathlib import Path

    from ancflex.integrate import simulate
    from ancflex.reproduce.net import _contact
    from ancflex.scenarios.dynamics import build_run
    from ancflex.scenarios.loader import parse_scenario
    ex = Path(__file__).resolve().parents[1] / "examples" / "net_impact.toml"
    d = tomllib.loads(ex.read_text())
    d["rigid_bodies"][0].update(mass=M_BODY, position=[HIT[0] + offset, HIT[1], R_BODY + 0.005],
                                inertia=[0.4 * M_BODY * R_BODY ** 2] * 3)
    d["initial_velocity"][0]["velocity"] = [0.0, 0.0, -V0]
    d["contacts"][0].update(radius=R_BODY, friction=0.0)
    d["dynamics"]["t_end"] = 0.005 / V0 + after
    run = build_run(parse_scenario(d))
    t0 = time.perf_counter()
    sol = simulate(run.model, run.t_span, run.h, progress=False, throw=False, **run.options)
    wall = time.perf_counter() - t0
    ct = _contact(run.model)
    q0 = sol.q[0]
    # the elements of the hit cable x = 4 m between the crossings y = 2 m and y = 4 m
    mids = np.array([ct.point(q0, el, 0.5) for el in range(ct.nel)])
    els = np.flatnonzero((np.abs(mids[:, 0] - HIT[0]) < 1e-9) & (mids[:, 1] > 2.0)
                         & (mids[:, 1] < 4.0))
    ends = [(el, xi) for el in els for xi in (0.0, 1.0)]
    pa = min(ends, key=lambda e: np.linalg.norm(ct.point(q0, *e) - [HIT[0], 2.0, 0.0]))
    pb = min(ends, key=lambda e: np.linalg.norm(ct.point(q0, *e) - [HIT[0], 4.0, 0.0]))
    xis = np.linspace(0.0, 1.0, 33)
    rows = []
    for t, q, v in zip(sol.t, sol.q, sol.v):
        c = q[ct.c_dofs]
        on = ct.report(q, v)["n"] > 0
        A_, B_ = ct.point(q, *pa), ct.point(q, *pb)
        # the hit cable's point under the body (sampled along its elements)
        pts = np.array([ct.point(q, el, xi) for el in els for xi in xis])
        k = int(np.argmin(np.linalg.norm(pts[:, :2] - c[:2], axis=1)))
        ch = B_ - A_
        lam = np.clip((pts[k] - A_) @ ch / (ch @ ch), 0.0, 1.0)
        w = np.linalg.norm(pts[k] - (A_ + lam * ch))
        rows.append((t, c[0] - HIT[0], c[2], on, w, ct.lowest_point(q)))
    return summarise(np.array(rows, dtype=float), offset, R_BODY, wall,
                     f"{sol.stats['n_steps']} steps, status {sol.status}")


def _one(args):
    law, off, seg, after, dt, method = args
    return StringNet(seg=seg, law=law).run(off, after, dt=dt, method=method)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--after", type=float, default=0.1, help="seconds after contact")
    ap.add_argument("--seg", type=int, default=8, help="segments per mesh side")
    ap.add_argument("--offsets", type=float, nargs="*", default=[0.0, 1e-6, 1e-3])
    ap.add_argument("--ancflex", action="store_true", help="also run the case in ancflex")
    ap.add_argument("--dt", type=float, default=5e-6, help="Verlet step [s]")
    ap.add_argument("--method", default="verlet", choices=("verlet", "DOP853"))
    ap.add_argument("--workers", type=int, default=1, help="processes for the string-net runs")
    a = ap.parse_args()
    print(f"net {SIZE:g} m x {SIZE:g} m, {CELLS} x {CELLS} meshes of {SIZE / CELLS:g} m, body "
          f"R = {R_BODY} m (diameter {2 * R_BODY:g} m: the mesh is "
          f"{SIZE / CELLS / (2 * R_BODY):.0f} diameters wide), {M_BODY:g} kg at {V0:g} m/s on "
          f"the cable x = {HIT[0]:g} m at y = {HIT[1]:g} m (between crossings), frictionless; "
          f"{a.after:g} s after contact")
    hdr = (f"{'model':<34} {'offset [m]':>10} | {'x(t) - 4 m at +0.01/0.02/0.04/0.06/0.08 s [m]':>50}"
           f" | {'w max [m]':>9} {'w > R':>6} | {'last contact':>12} {'height end':>10} | outcome")
    print(hdr)
    print("-" * len(hdr))

    def show(name, r):
        xs = " ".join(f"{r['x_at'][k]: .1e}" for k in sorted(r["x_at"]))
        print(f"{name:<34} {r['offset']:>10.0e} | {xs:>50} | {r['w_max']:9.3f} "
              f"{100 * r['w_over_R_fraction']:5.0f}% | {r['last_contact']:12.4f} "
              f"{r['height_end']:10.3f} | {r['outcome']} ({r['note']}, {r['wall']:.0f} s)",
              flush=True)

    jobs = [(law, off) for law in ("hertz", "steep") for off in a.offsets]
    if a.workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(a.workers) as ex:
            res = list(ex.map(_one, [(law, off, a.seg, a.after, a.dt, a.method) for law, off in jobs]))
    else:
        res = [_one((law, off, a.seg, a.after, a.dt, a.method)) for law, off in jobs]
    for (law, _), r in zip(jobs, res):
        show(f"string net, {law} contact, {a.seg}/mesh", r)
    if a.ancflex:
        for off in (0.0, 1e-3):
            show("ancflex (ANCF, closest point)", ancflex_case(off, a.after))


if __name__ == "__main__":
    main()
