"""`ancflex run`: results and VTK files, failure reporting; the dynamics scenario tables."""
from pathlib import Path

import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from ancflex.cli import main
from ancflex.errors import ScenarioError
from ancflex.integrate import simulate
from ancflex.io import read_results
from ancflex.scenarios import build_run, load_scenario

G = 9.81

TINY = """
[scenario]
name = "tiny plate"
[materials.soft]
E = 1.0e5
rho = 7810.0
[[bodies]]
name = "plate"
type = "plate"
material = "soft"
size = [0.3, 0.3]
mesh = [1, 1]
thickness = 0.01
[[constraints]]
type = "pin"
body = "plate"
nodes = "corner_00"
[loads]
gravity = [0.0, 0.0, -9.81]
[dynamics]
t_end = 0.02
h = 1e-3
rho_inf = 0.9
output = 2
progress = false
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_run_writes_results_and_vtk(tmp_path):
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["run", str(write(tmp_path, TINY)), "--out", str(out),
                                    "--vtk-every", "5"])
    assert res.exit_code == 0, res.output
    assert "steps 20" in res.output and "max constraint residual" in res.output
    sol = read_results(out / "results.h5")
    assert sol.success and sol.status == 0
    np.testing.assert_allclose(sol.t, np.arange(0, 21, 2) * 1e-3, atol=1e-12)   # output = 2
    assert sol.q.shape == (11, 48) and np.all(sol.n_active == 3)
    assert sol.stats["n_steps"] == 20
    files = sorted((out / "vtk").glob("step_*.vtu"))
    assert [f.name for f in files] == [f"step_{i:04d}.vtu" for i in (0, 5, 10, 15, 20)]
    assert (out / "vtk" / "series.pvd").read_text().count("<DataSet") == 5
    m = meshio.read(files[-1])
    assert m.points.shape == (25, 3) and m.cells_dict["quad"].shape == (16, 4)   # 5 x 5 grid
    # the sampled grid corners are the nodes: the free corner (node 3, x = y = 0.3) has dropped
    q_end = sol.q[-1]
    corner = q_end[3 * 12: 3 * 12 + 3]
    k = int(np.argmin(np.linalg.norm(m.points[:, :2] - corner[:2], axis=1)))
    np.testing.assert_allclose(m.points[k], corner, atol=1e-12)
    np.testing.assert_allclose(m.point_data["displacement"][k], corner - [0.3, 0.3, 0.0], atol=1e-12)
    assert corner[2] < -1e-4


def test_newton_failure_is_reported_and_steps_are_kept(tmp_path):
    """An absurd step (h = 0.05 s, 200 times the example's) with no step reduction."""
    text = (Path(__file__).resolve().parents[1] / "examples" / "falling_plate.toml").read_text()
    text = text.replace("\nh = 2.5e-4\n", "\nh = 0.05\nmin_step = 0.05\n").replace("progress = true",
                                                                          "progress = false")
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["run", str(write(tmp_path, text)), "--out",
                                                    str(out), "--vtk-every", "0"])
    assert res.exit_code == 1
    assert "error: integration failed" in res.stderr
    assert "t=0.25" in res.stderr and "Newton" in res.stderr       # where and why
    sol = read_results(out / "results.h5")
    assert sol.status == -1 and not sol.success
    np.testing.assert_allclose(sol.t, np.arange(5) * 0.05, atol=1e-12)   # t = 0 .. 0.2 done
    assert not (out / "vtk").exists()


def test_check_builds_the_dynamics_tables(tmp_path):
    text = TINY + """
[[latches]]
name = "catch"
body = "plate"
nodes = "corner_11"
engage = {when = "below", component = 2, value = -0.01}
"""
    res = CliRunner().invoke(main, ["check", str(write(tmp_path, text))])
    assert res.exit_code == 0, res.output
    assert "3 constraint equations" in res.output      # the pin; the latch is not engaged


FREE = """
[materials.soft]
E = 1.0e5
rho = 7810.0
[[bodies]]
name = "plate"
type = "plate"
material = "soft"
size = [0.3, 0.3]
mesh = [1, 1]
thickness = 0.01
[loads]
gravity = [0.0, 0.0, -9.81]
[dynamics]
t_end = 0.3
h = 1e-2
rho_inf = 0.9
progress = false
[[initial_velocity]]
velocity = [0.2, 0.0, 0.5]
[[latches]]
name = "catch"
body = "plate"
nodes = "corner_11"
engage = {when = "below", component = 2, value = -0.1}
release = {when = "time", t = 0.25}
"""


def test_latch_state_event_from_scenario_catches_a_free_falling_plate(tmp_path):
    """A free plate falls as a rigid translation (uniform gravity, no support), so its corner
    crosses z = -0.1 at t* = (vz0 + sqrt(vz0^2 + 0.2 g)) / g exactly; the latch then holds the
    corner (3 equations) until its release at the time event t = 0.25 s."""
    run = build_run(load_scenario(write(tmp_path, FREE)))
    sol = simulate(run.model, run.t_span, run.h, events=run.events, **run.options,
                   progress=False)
    assert sol.success
    catch, release = sol.events
    t_exact = (0.5 + np.sqrt(0.25 + 0.2 * G)) / G
    assert abs(catch.t - t_exact) < 1e-6 and catch.name == "catch engage"
    assert catch.n_constraints_after == 3
    assert release.kind == "time" and release.t == pytest.approx(0.25, abs=1e-14)
    assert release.n_constraints_after == 0
    # held at the catch point (x = 0.3 + 0.2 t*, y = 0.3, z = -0.1) while engaged
    held = (sol.t > catch.t) & (sol.t < release.t)
    c = run.model.dofs(run.model.bodies["plate"].node_set("corner_11"), ("r",))
    np.testing.assert_allclose(sol.q[held][:, c], [[0.3 + 0.2 * t_exact, 0.3, -0.1]] * held.sum(),
                               atol=1e-8)


def test_sinusoid_drive_damping_and_drag_are_built(tmp_path):
    text = TINY.replace("output = 2", "output = 1") + """
[damping]
alpha = 0.5
beta = 1e-3
[[drag]]
body = "plate"
cd = 1.2
[[drives]]
name = "shake"
body = "plate"
nodes = "corner_00"
components = [2]
motion = "sinusoid"
amplitude = 0.01
frequency = 5.0
"""
    text = text.replace('type = "pin"', 'type = "fix"\ncomponents = [0, 1]')
    run = build_run(load_scenario(write(tmp_path, text)))
    m = run.model
    assert m.rayleigh == (0.5, 1e-3) and len(m.extra_forces) == 1
    z = m.dofs(m.bodies["plate"].node_set("corner_00"), ("r",), [2])
    q0, v0 = m.initial_state()
    assert v0[z[0]] == pytest.approx(0.01 * 2 * np.pi * 5.0)    # consistent start
    sol = simulate(m, run.t_span, run.h, events=run.events, **run.options, progress=False)
    assert sol.success
    np.testing.assert_allclose(sol.q[:, z[0]], 0.01 * np.sin(2 * np.pi * 5.0 * sol.t), atol=1e-12)


@pytest.mark.parametrize("extra,key,msg", [
    ("[dynamics]\nt_end = 1.0\n", "dynamics.h", "required"),
    ("[dynamics]\nt_end = 1.0\nh = 1e-3\nrho_inf = 1.5\n", "dynamics.rho_inf", "[0, 1]"),
    ("[dynamics]\nt_end = 1.0\nh = 1e-3\nnewton = 'quasi'\n", "dynamics.newton", "one of"),
    ("[dynamics]\nt_end = 1.0\nh = 1e-3\nouptut = 2\n", "dynamics.ouptut", "unknown key"),
    ("[dynamics]\nt_end = 1.0\nh = 1e-3\nmin_step = 1e-2\n", "dynamics.min_step", "(0, h"),
    ("[damping]\nalpha = -1.0\n", "damping.alpha", ">= 0"),
    ("[[latches]]\nbody = 'plate'\nnodes = 'corner_11'\nengage = {when = 'soon'}\n",
     "latches[0].engage.when", "one of"),
    ("[[latches]]\nbody = 'plate'\nnodes = 'corner_11'\n", "latches[0].engage", "needs an 'engage'"),
    ("[[drives]]\nbody = 'plate'\nnodes = 'corner_11'\nmotion = 'sinusoid'\nfrequency = 1.0\n",
     "drives[0].amplitude", "required"),
    ("[[drag]]\nbody = 'plate'\ncd = 1.0\nwidht = 0.1\n", "drag[0].widht", "unknown key"),
])
def test_bad_dynamics_tables_name_the_key(tmp_path, extra, key, msg):
    base = TINY[: TINY.index("[dynamics]")]
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, base + extra))
    assert err.value.key.startswith(key), err.value.key
    assert msg in str(err.value)


@pytest.mark.parametrize("extra,key,msg", [
    ("[[latches]]\nbody = 'sheet'\nnodes = 'corner_11'\nengage = {when = 'time', t = 0.1}\n",
     "latches[0].body", "unknown body 'sheet'"),
    ("[[latches]]\nbody = 'plate'\nnodes = 'corner_99'\nengage = {when = 'time', t = 0.1}\n",
     "latches[0].nodes", "no node set"),
    ("[[drives]]\nbody = 'plate'\nnodes = 'corner_11'\nmotion = 'ramp'\ndistance = [1.0, 2.0]\n"
     "duration = 1.0\n", "drives[0].distance", "1 or 3 values"),
    ("[[initial_velocity]]\nvelocity = [1.0, 0.0]\n", "initial_velocity[0].velocity", "3 components"),
])
def test_bad_references_name_the_key_when_built(tmp_path, extra, key, msg):
    with pytest.raises(ScenarioError) as err:
        build_run(load_scenario(write(tmp_path, TINY + extra)))
    assert err.value.key.startswith(key), err.value.key
    assert msg in str(err.value)


def test_run_without_dynamics_table_is_an_error(tmp_path):
    base = TINY[: TINY.index("[dynamics]")]
    res = CliRunner().invoke(main, ["run", str(write(tmp_path, base)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "no [dynamics] table" in res.output


def test_buffered_writer_writes_the_same_file_as_the_plain_one(tmp_path):
    """Ragged multipliers (a latch engages), events, 250 steps (several flushes)."""
    from ancflex.io.export import BufferedResultsWriter
    from ancflex.io.results import ResultsWriter
    run = build_run(load_scenario(write(tmp_path, FREE.replace("h = 1e-2", "h = 1.2e-3"))))
    sols = []
    for i, cls in enumerate((ResultsWriter, BufferedResultsWriter)):
        w = cls(tmp_path / f"r{i}.h5")
        try:
            simulate(run.model, run.t_span, run.h, events=run.events, **run.options,
                     writer=w, progress=False)
        finally:
            w.close()
        for lt in run.latches.values():     # the same start for the second run
            lt.active = False
        sols.append(read_results(tmp_path / f"r{i}.h5"))
    a, b = sols
    assert len(a.t) == len(b.t) > 200 and len(a.events) == len(b.events) == 2
    for name in ("t", "q", "v", "a", "n_active", "constraint_residual", "energy", "h"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.lam, b.lam)
    assert a.stats == b.stats | {"wall_time": a.stats["wall_time"]}


def test_vtu_of_a_planar_cable_is_a_polyline(tmp_path):
    from ancflex import Material, Model
    from ancflex.io.export import write_vtu
    from ancflex.mesh.base import ElementBlock, Mesh
    nel = 3
    coords = np.zeros((nel + 1, 2, 2))
    coords[:, 0, 0], coords[:, 1, 0] = np.linspace(0.0, 1.0, nel + 1), 1.0
    mesh = Mesh(2, ("r", "r_x"), coords, [ElementBlock(
        "cable", np.stack([np.arange(nel), np.arange(1, nel + 1)], 1), ("r", "r_x"),
        np.full(nel, 1.0 / nel))])
    m = Model(2)
    m.add_mesh(mesh, material=Material(E=1e6, rho=1000.0), area=1e-4, inertia=1e-10)
    q = m.reference_coordinates()
    q[m.dofs(np.arange(nel + 1), ("r",), [1])] += 0.1                   # translated up 0.1
    out = meshio.read(write_vtu(tmp_path / "c.vtu", m, q, t=0.5))
    assert out.cells_dict["line"].shape == (nel * 4, 2) and out.points.shape == (nel * 5, 3)
    np.testing.assert_allclose(out.points[:, 1], 0.1, atol=1e-14)
    np.testing.assert_allclose(out.points[:, 0], np.repeat(np.arange(nel), 5) / nel
                               + np.tile(np.linspace(0, 1, 5), nel) / nel, atol=1e-14)
    np.testing.assert_allclose(out.point_data["displacement"][:, 2], 0.0)
