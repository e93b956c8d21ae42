"""Output-feedback pole placement (ancflex.control.design) on small known systems."""
import numpy as np
import pytest

from ancflex.control import StateSpace
from ancflex.control.design import closed_loop_poles, growth_rate, place_output_feedback

control = pytest.importorskip("control")


def oscillator_on_cart(w=10.0, zeta=0.01):
    """A damped oscillator carried by a cart driven in acceleration: states [w, x, w', x'],
    ``w'' + 2 zeta w w' + w^2 w = -a``, ``x'' = a``; outputs all four states."""
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 0], A[2, 2] = -w * w, -2 * zeta * w
    B = np.array([[0.0], [0.0], [-1.0], [1.0]])
    return StateSpace(A, B, np.eye(4), np.zeros((4, 1)))


@pytest.mark.parametrize("dt", [None, 2e-3])
def test_places_a_growing_pair_and_a_stable_pair(dt):
    ss = oscillator_on_cart()
    targets = [1.0 + 10.0j, -1.5 + 1.5j]
    d = place_output_feedback(ss.to_control(), targets, [[0.0, 4.0, 2.0, 3.0]], dt=dt)
    assert d.error < 1e-8
    # independent check: python-control's own closed loop (sampled with ZOH when dt)
    sys = ss.to_control()
    if dt is not None:
        sys = control.c2d(sys, dt, "zoh")
    cl = control.feedback(sys, control.ss([], [], [], d.K, dt=sys.dt if dt else 0), sign=-1)
    p = np.asarray(cl.poles(), dtype=complex)
    p = np.log(p) / dt if dt else p
    for t in targets:
        assert np.min(np.abs(p - t)) < 1e-7
        assert np.min(np.abs(p - np.conj(t))) < 1e-7
    np.testing.assert_allclose(np.sort_complex(closed_loop_poles(ss, d.K, dt)), np.sort_complex(p),
                               atol=1e-7)


def test_velocity_feedback_estimate():
    """For w'' + 2 zeta w w' + w^2 w = -a with a = -k w', the growth rate is k/2 - zeta w:
    placing only the oscillator's real part with the w' gain reproduces k."""
    w, zeta, sigma = 10.0, 0.01, 0.8
    ss = oscillator_on_cart(w, zeta)
    # the w' gain and the w gain fix the real and imaginary part; the carriage is left alone
    free = np.array([[True, False, True, False]])
    wd = np.sqrt(w * w - (zeta * w) ** 2)
    d = place_output_feedback(ss.to_control(), [complex(sigma, wd)], [[0.0, 0.0, 1.0, 0.0]], free=free)
    k = d.K[0, 2]
    assert k == pytest.approx(2 * (sigma + zeta * w), rel=1e-8)


def test_growth_rate_of_a_synthetic_envelope():
    t = np.linspace(0.0, 4.0, 40001)
    y = 1e-3 * np.exp(1.3 * t) * np.sin(2 * np.pi * 2.6 * t + 0.3)
    r, tp, pk = growth_rate(t, y, 0.0, 4.0, 1 / 2.6)
    assert r == pytest.approx(1.3, rel=2e-3)
    assert tp.size >= 9
