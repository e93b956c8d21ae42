"""[[rigid_bodies]] and [[contacts]] tables; the net impact example runs."""
from pathlib import Path

import numpy as np
import pytest

from ancflex.errors import ScenarioError
from ancflex.integrate import simulate
from ancflex.scenarios import build_run
from ancflex.scenarios.loader import parse_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_net_impact_example_builds_and_the_ball_is_slowed_by_the_net(tmp_path):
    import tomllib
    data = tomllib.loads((EXAMPLES / "net_impact.toml").read_text())
    data["dynamics"]["t_end"] = 0.06
    run = build_run(parse_scenario(data))
    m = run.model
    ball = m.bodies["ball"]
    assert m.node_kinds[int(ball.nodes[0])] == ("r", "r_x", "r_y", "r_z")
    z = m.dofs(ball.nodes, ("r",), [2])[0]
    sol = simulate(m, run.t_span, run.h, events=run.events, progress=False, **run.options)
    assert sol.success
    assert sol.v[0, z] == pytest.approx(-8.0)
    # free fall would give -8 - g t; the net pushes back once the ball touches it
    free = -8.0 - 9.81 * sol.t[-1]
    assert sol.v[-1, z] > free + 0.1
    assert np.abs(sol.constraint_residual).max() < 1e-9      # rigid frame and pins hold


BASE = """
[materials.m]
E = 1.0e6
rho = 1000.0
[[bodies]]
name = "plate"
type = "plate"
material = "m"
size = [1.0, 1.0]
mesh = [1, 1]
thickness = 0.01
"""


@pytest.mark.parametrize("extra,key,msg", [
    ('[[rigid_bodies]]\nname = "b"\nmass = -1.0\nposition = [0, 0, 1]\n', "rigid_bodies[0].mass", "positive"),
    ('[[rigid_bodies]]\nname = "b"\nmass = 1.0\nposition = [0, 0, 1]\ninertia = [1.0, 2.0, 3.0]\n',
     "rigid_bodies[0]", "I1 + I2 > I3"),
    ('[[rigid_bodies]]\nname = "b"\nmass = 1.0\nposition = [0, 0]\n', "rigid_bodies[0].position", "3 components"),
    ('[[rigid_bodies]]\nname = "b"\nmass = 1.0\nposition = [0, 0, 1]\n[[contacts]]\nsphere = "c"\n'
     'bodies = ["plate"]\nradius = 0.1\nstiffness = 1e5\n', "contacts[0].sphere", "unknown body 'c'"),
    ('[[rigid_bodies]]\nname = "b"\nmass = 1.0\nposition = [0, 0, 1]\nradius = 0.1\n',
     "rigid_bodies[0].radius", "unknown key"),
])
def test_bad_rigid_tables_name_the_key(extra, key, msg):
    from ancflex.scenarios import build_model
    with pytest.raises(ScenarioError) as err:
        build_model(parse_scenario(__import__("tomllib").loads(BASE + extra)))
    assert err.value.key.startswith(key), err.value.key
    assert msg in str(err.value)


def test_point_mass_attached_nowhere_falls_freely():
    import tomllib
    sc = parse_scenario(tomllib.loads(BASE + '''
[[constraints]]
type = "clamp"
body = "plate"
nodes = "all"
[[rigid_bodies]]
name = "p"
mass = 2.0
position = [0.5, 0.5, 1.0]
[loads]
gravity = [0.0, 0.0, -9.81]
[dynamics]
t_end = 0.1
h = 0.01
'''))
    run = build_run(sc)
    sol = simulate(run.model, run.t_span, run.h, progress=False, **run.options)
    z = run.model.dofs(run.model.bodies["p"].nodes, ("r",), [2])[0]
    assert sol.q[-1, z] == pytest.approx(1.0 - 0.5 * 9.81 * 0.1**2, rel=1e-12)
