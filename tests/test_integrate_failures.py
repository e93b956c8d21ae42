"""A Newton failure while an event is being located is a failed run (data, with the results
so far), not a crash: the same contract as any other failed step."""
from __future__ import annotations

import numpy as np
import pytest

from ancflex import Material, Model
from ancflex.errors import ConvergenceError
from ancflex.integrate import GeneralizedAlpha, StateEvent, simulate
from ancflex.integrate.newton import NewtonFailure
from ancflex.mesh.lines import straight_line


class _FailsWhenShortened(GeneralizedAlpha):
    """Every step shorter than the nominal one fails: the event locator's trial steps."""

    name = "fails-when-shortened"

    def _attempt(self, st, h):
        if h < 0.999 * self.h_nominal:
            raise NewtonFailure("no convergence (forced by the test)", t=st.t + h)
        return super()._attempt(st, h)


def _pendulum():
    m = Model(2)
    body = m.add_mesh(straight_line([0.0, 0.0], [1.0, 0.0], 4, family="cable"),
                      material=Material(E=1e7, rho=1000.0), area=1e-4, inertia=1e-10)
    m.fix(body.node_set("start"), ("r",))
    m.set_gravity([0.0, -9.81])
    tip = m.dofs(body.node_set("end"), ("r",), [1])[0]
    return m, tip


@pytest.mark.parametrize("throw", [False, True])
def test_failed_event_location_is_a_failed_run(throw):
    m, tip = _pendulum()
    ev = StateEvent(lambda t, q, v: q[tip] + 0.05, direction=-1, name="tip_down")
    kw = dict(method=_FailsWhenShortened, events=[ev], progress=False, rho_inf=0.9,
              compiled=False, throw=throw)
    if throw:
        with pytest.raises(ConvergenceError, match="locating event 'tip_down'"):
            simulate(m, (0.0, 1.0), 1e-3, **kw)
        return
    sol = simulate(m, (0.0, 1.0), 1e-3, **kw)
    assert sol.status == -1 and not sol.success
    assert "locating event 'tip_down'" in sol.message
    # every step before the crossing is kept: the tip is still above the event level
    assert len(sol.t) > 10 and np.all(sol.q[:, tip] > -0.05)


def test_dependent_supports_are_named_in_dynamics():
    """Four simply supported edges fix each corner twice: a dynamic run says which rows repeat
    (the static solver drops them; see tests/test_static_edge_cases.py)."""
    from ancflex.errors import SingularSystemError
    from ancflex.scenarios import build_run, load_scenario_text
    edges = "".join(f'[[constraints]]\ntype = "simple_support"\nbody = "plate"\nnodes = "{e}"\n'
                    for e in ("edge_x0", "edge_x1", "edge_y0", "edge_y1"))
    text = f"""
[materials.steel]
E = 2.0e11
rho = 7800.0
[[bodies]]
name = "plate"
type = "plate"
material = "steel"
size = [1.0, 1.0]
mesh = [2, 2]
thickness = 0.01
{edges}
[dynamics]
t_end = 0.01
h = 1e-3
"""
    r = build_run(load_scenario_text(text))
    with pytest.raises(SingularSystemError, match=r"constraint rows repeat others \('constraints\[2\]'"):
        simulate(r.system, r.t_span, r.h, progress=False, **r.options)
