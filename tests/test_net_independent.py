"""The physical truth docs/net.md's slide-off verdict rests on (benchmarks/net_independent_model.py).

A frictionless sphere (radius R, weight W) resting on one taut string: the string wraps the
sphere on a great circle in the plane through the string's ends and the sphere's centre, so
it can swing about its chord without stretching.  With ``w`` the depth of the string's
lowest point below the chord, the sphere's centre lies ``h = w - R`` below the chord: a
pendulum of length ``h`` when ``w > R`` (stable), an inverted one when ``w < R``
(unstable).  Quasi-statically the sideways stiffness of the sphere is ``W / (w - R)``.

Checked here on the exact potential ``V = W z + U(L)`` of the wrapped string (``L`` its
length over the sphere, ``U`` its elastic energy), independent of ancflex, and the
independent model's contact law against its closed form.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

A_HALF, R, EA, L0 = 1.0, 0.05, 2.5e3, 1.98     # string of rest length 1.98 between y = -1, 1


def wrapped_length(h: float) -> float:
    """Length of a string from (-a, 0) to (a, 0) wrapped under a circle of radius R whose
    centre is at depth h below the chord (h < 0: above it)."""
    d = np.hypot(A_HALF, h)
    gamma = np.arccos(-h / d)                       # angle of Q->A from the downward vertical
    beta = gamma - np.arccos(R / d)                 # half the wrap angle
    assert beta >= 0.0                              # the string touches the circle
    return 2.0 * (np.sqrt(d * d - R * R) + R * beta)


def potential(x: float, z: float, W: float, z_side: int) -> float:
    """``V`` of the sphere centre at ``(x, z)`` (cross-section through the middle of the
    string); ``z_side = +1`` for a centre above the chord, -1 below."""
    rho = np.hypot(x, z)
    h = -rho if z_side > 0 else rho                 # depth of the centre below the chord
    L = wrapped_length(h)
    return W * z + 0.5 * EA / L0 * max(L - L0, 0.0) ** 2


def equilibrium(W: float, z_side: int) -> float:
    def dVdz(z):
        e = 1e-7
        return (potential(0.0, z + e, W, z_side) - potential(0.0, z - e, W, z_side)) / (2 * e)
    lo, hi = (1e-6, R - 1e-6) if z_side > 0 else (-0.9, -1e-6)
    return brentq(dVdz, lo, hi, xtol=1e-14)


@pytest.mark.parametrize("W,z_side", [(1.0, +1), (30.0, -1)])
def test_frictionless_sphere_on_a_string_is_stable_only_below_the_chord(W, z_side):
    z0 = equilibrium(W, z_side)
    w = R - z0                                      # depth of the string's lowest point
    e = 1e-4
    K = (potential(e, z0, W, z_side) - 2 * potential(0.0, z0, W, z_side)
         + potential(-e, z0, W, z_side)) / e ** 2
    # the pendulum about the chord: K = W / (w - R); negative (unstable) iff w < R
    assert (K < 0) == (w < R)
    assert K == pytest.approx(W / (w - R), rel=1e-3)


def test_independent_model_line_contact_matches_its_closed_form():
    net = _model().StringNet(seg=4)
    # one straight, rigid segment along y, the sphere above it at penetration d << R:
    # F = k_l sqrt(2 R) (4/3) d^1.5 = K d^1.5 with K = ancflex's "auto" stiffness
    X = net.X0.copy()
    line = net.lines[net.hit_line]
    seg = np.flatnonzero(np.isin(net.a_idx, line) & np.isin(net.b_idx, line))[5:6]
    P0, P1 = X[net.a_idx[seg[0]]], X[net.b_idx[seg[0]]]
    mid = 0.5 * (P0 + P1)
    for d in (1e-5, 1e-4):
        c = mid + [0.0, 0.0, net.R - d]
        fs, fa, fb, U = net.line_forces(X, c, seg)
        assert fs[2] == pytest.approx(net.k_point * d ** 1.5, rel=2 * d / net.R + 1e-9)
        assert fs[:2] == pytest.approx([0.0, 0.0], abs=1e-9 * fs[2])
        np.testing.assert_allclose(fa + fb, -fs[None], rtol=1e-12, atol=1e-12 * fs[2])
        # the potential is the work of that force: U = K d^2.5 / 2.5
        assert U == pytest.approx(net.k_point * d ** 2.5 / 2.5, rel=2 * d / net.R + 1e-9)


def _model():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import net_independent_model as M
    finally:
        sys.path.pop(0)
    return M


def test_independent_string_net_pulls_a_displaced_node_back_with_the_string_tension():
    M = _model()
    net = M.StringNet(seg=4)
    nn = net.nn
    y = net.initial(0.0)
    y[6 * nn + 2] = 10.0                         # the body far away
    k = net.lines[net.hit_line][6]               # an inner node of the hit cable
    dz = 0.05
    y[3 * k + 2] = -dz
    a = net.rhs(0.0, y)[3 * nn:6 * nn].reshape(nn, 3)
    # two segments of length s stretched to sqrt(s^2 + dz^2): T = EA (l - s) / s, the
    # vertical pull 2 T dz / l upward, minus gravity
    s = net.s
    l = np.hypot(s, dz)
    T = M.EA * (l - s) / s
    assert a[k, 2] == pytest.approx(2 * T * dz / l / net.m[k] - M.G, rel=1e-12)
    assert a[k, :2] == pytest.approx([0.0, 0.0], abs=1e-9)
