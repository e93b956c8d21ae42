"""[reduction] scenario table: reduced models through `ancflex check/run/modes/static`."""
import json
import re
import tomllib
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from ancflex.cli import main
from ancflex.errors import ScenarioError
from ancflex.integrate import simulate
from ancflex.io import ResultsWriter, read_metadata, read_results
from ancflex.reduction import ReducedModel, ReducedTensorForce
from ancflex.scenarios import build_model, build_run, build_system, load_scenario

from .test_run_cli import FREE

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
G = 9.81


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def falling_plate(t_end="0.02", reduction=None, reduced_example=True):
    """The example's text, shortened, with its [reduction] table replaced when asked."""
    name = "falling_plate_reduced.toml" if reduced_example else "falling_plate.toml"
    text = (EXAMPLES / name).read_text()
    text = re.sub(r"\nt_end = 1\.0 ", f"\nt_end = {t_end} ", text)
    text = text.replace("progress = true", "progress = false")
    assert f"t_end = {t_end}" in text
    if reduction is not None:
        text = text[: text.index("\n[reduction]")] + "\n[reduction]\n" + reduction
    return text


def invoke(*args):
    res = CliRunner().invoke(main, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res.output


# --------------------------------------------------------------------------- the example
def test_example_differs_from_the_full_one_only_by_the_reduction_table():
    full = tomllib.loads((EXAMPLES / "falling_plate.toml").read_text())
    red = tomllib.loads((EXAMPLES / "falling_plate_reduced.toml").read_text())
    assert "reduction" not in full and "reduction" in red
    red.pop("reduction")
    assert red == full


def test_seed_reduced_falling_plate_has_33_dof():
    sc = load_scenario(EXAMPLES / "falling_plate_reduced.toml")
    run = build_run(sc)
    assert isinstance(run.system, ReducedModel) and run.model.ndof == 108
    assert run.system.ndof == 33                      # 2 boundary nodes x 12 + 3 modes x 3
    assert isinstance(run.system.nonlinear, ReducedTensorForce)       # tensors = true
    body = run.model.bodies["plate"]
    np.testing.assert_array_equal(run.system.components[0].boundary_nodes,
                                  np.union1d(body.node_set("corner_00"), body.node_set("corner_11")))
    # the same through build_model + build_system (what `modes` and `static` use)
    model = build_model(sc)
    assert build_system(sc, model).ndof == 33
    out = invoke("check", EXAMPLES / "falling_plate_reduced.toml")
    assert "108 coordinates" in out and "33 coordinates (Craig-Bampton reduced from 108" in out
    # no [reduction] table: the system is the model itself, and check prints one size
    full = build_run(load_scenario(EXAMPLES / "falling_plate.toml"))
    assert full.system is full.model
    assert "reduced" not in invoke("check", EXAMPLES / "falling_plate.toml")


def test_run_writes_expanded_full_coordinates_and_reduced_ones(tmp_path):
    out = tmp_path / "out"
    text = invoke("run", write(tmp_path, falling_plate()), "--out", out, "--vtk-every", "40")
    assert "DOF: full model 108, reduced model 33" in text and "steps 80" in text
    sol = read_results(out / "results.h5")
    red_sol = read_results(out / "results.h5", coordinates="reduced")
    assert sol.success and sol.q.shape == (81, 108) and red_sol.q.shape == (81, 33)
    meta = read_metadata(out / "results.h5")
    assert meta["reduced"] and meta["reduced_ndof"] == 33 and meta["full_ndof"] == 108
    assert meta["ndof"] == 108
    red = build_run(load_scenario(write(tmp_path, falling_plate()))).system
    for full, e in ((sol.q, red_sol.q), (sol.v, red_sol.v), (sol.a, red_sol.a)):
        np.testing.assert_allclose(full, red.expand(e), rtol=0, atol=1e-13)
    # the basis stored in the file reproduces the expansion
    with h5py.File(out / "results.h5") as f:
        g = f["reduced"]
        import scipy.sparse as sp
        Ts = sp.csr_array((g["T_s_data"][()], g["T_s_indices"][()], g["T_s_indptr"][()]),
                          shape=tuple(g.attrs["T_s_shape"]))
    T = sp.kron(Ts, sp.identity(3)).tocsr()
    np.testing.assert_allclose((T @ red_sol.q[-1]), sol.q[-1], atol=1e-13)
    # the pinned corner stays, the free one falls; the VTK files draw the full state
    q = sol.q[-1]
    np.testing.assert_allclose(q[:3], 0.0, atol=1e-12)
    files = sorted((out / "vtk").glob("step_*.vtu"))
    assert [f.name for f in files] == ["step_0000.vtu", "step_0040.vtu", "step_0080.vtu"]
    m = meshio.read(files[-1])
    assert m.points.shape == (4 * 25, 3)              # 4 elements sampled 5 x 5
    model = build_model(load_scenario(EXAMPLES / "falling_plate.toml"))
    corner = q[model.dofs(model.bodies["plate"].node_set("corner_11"), ("r",))]
    k = int(np.argmin(np.linalg.norm(m.points - corner, axis=1)))
    np.testing.assert_allclose(m.points[k], corner, atol=1e-12)
    assert corner[2] < -1e-3


def test_all_modes_reduced_run_equals_the_full_run(tmp_path):
    q = {}
    for name, text in (("full", falling_plate(reduced_example=False)),
                       ("red", falling_plate(reduction='boundary = ["corner_00", "corner_11"]\n'
                                                        'modes = "all"\n'))):
        out = tmp_path / name
        invoke("run", write(tmp_path, text, f"{name}.toml"), "--out", out, "--vtk-every", "0")
        q[name] = read_results(out / "results.h5").q
    assert q["red"].shape == q["full"].shape == (81, 108)
    drop = np.abs(q["full"][-1] - q["full"][0]).max()
    assert drop > 1e-3
    assert np.abs(q["red"] - q["full"]).max() < 1e-9


def c_dofs(run):
    return run.model.dofs(run.model.bodies["plate"].node_set("corner_11"), ("r",))


def test_latch_state_event_in_a_reduced_run(tmp_path):
    """A free plate caught by a latch: the event sees expanded states (rigid fall is exact)."""
    text = FREE.replace("mesh = [1, 1]", "mesh = [2, 2]") + """[reduction]
modes = 2
tensors = false
"""
    run = build_run(load_scenario(write(tmp_path, text)))
    assert run.system.ndof == 12 + 2 * 3          # default boundary: the latched node
    w = ResultsWriter(tmp_path / "r.h5", reduced=run.system)
    try:
        sol = simulate(run.system, run.t_span, run.h, events=run.events, **run.options,
                       writer=w, progress=False)
    finally:
        w.close()
    back = read_results(tmp_path / "r.h5")          # events in full coordinates
    assert len(back.events) == 2 and back.q.shape[1] == run.model.ndof
    jump = back.events[0].velocity_jump
    np.testing.assert_allclose(jump, run.system.expand(sol.events[0].velocity_jump), atol=1e-14)
    np.testing.assert_allclose(back.events[0].impulse, run.model.mass() @ jump, atol=1e-12)
    assert np.abs(jump[c_dofs(run)]).max() > 0.1    # the caught corner stopped
    catch, release = sol.events
    t_exact = (0.5 + np.sqrt(0.25 + 0.2 * G)) / G
    assert abs(catch.t - t_exact) < 1e-6 and catch.n_constraints_after == 3
    assert release.n_constraints_after == 0
    held = (sol.t > catch.t) & (sol.t < release.t)
    c = c_dofs(run)
    q = run.system.expand(sol.q)
    np.testing.assert_allclose(q[held][:, c], [[0.3 + 0.2 * t_exact, 0.3, -0.1]] * held.sum(),
                               atol=1e-8)


def test_pod_basis_from_a_previous_full_run(tmp_path):
    invoke("run", write(tmp_path, falling_plate(reduced_example=False), "full.toml"),
           "--out", tmp_path / "train", "--vtk-every", "0")
    text = falling_plate(reduction='boundary = ["corner_00", "corner_11"]\nmodes = 3\n'
                                   'enrich = [{type = "pod", snapshots = "train/results.h5", '
                                   'n_vectors = 2}, {type = "load_ritz"}]\n')
    red = build_run(load_scenario(write(tmp_path, text))).system
    labels = red.components[0].labels
    assert [lb.split()[0] for lb in labels] == ["mode"] * 3 + ["pod"] * 2 + ["ritz"]
    assert red.ndof == 33 + 3 * 3


def test_disabled_reduction_builds_the_full_model(tmp_path):
    run = build_run(load_scenario(write(tmp_path, falling_plate(reduction="enabled = false\n"
                                                                          "modes = 3\n"))))
    assert run.system is run.model


# --------------------------------------------------------------------------- modes, static
CANTILEVER = """
[materials.steel]
E = 2.0e11
rho = 7800.0
[[bodies]]
name = "plate"
type = "plate"
material = "steel"
size = [1.0, 1.0]
mesh = [4, 4]
thickness = 0.01
[[constraints]]
type = "clamp"
body = "plate"
nodes = "edge_x0"
[modal]
n_modes = 6
"""


def test_reduced_modes_are_upper_bounds_of_the_full_ones(tmp_path):
    full = json.loads(invoke("modes", write(tmp_path, CANTILEVER, "full.toml"), "--json"))
    out = tmp_path / "modes"
    red = json.loads(invoke("modes", write(tmp_path, CANTILEVER + "[reduction]\nmodes = 4\n"),
                            "--json", "--out", out))
    assert red["ndof"] == full["ndof"] == 300 and red["reduced_ndof"] < 150
    f_full, f_red = np.array(full["frequency_hz"]), np.array(red["frequency_hz"])
    assert f_red.size == f_full.size == 6
    # Rayleigh-Ritz: upper bounds (up to the eigensolvers' round-off, measured 1e-9 relative)
    assert np.all(f_red >= f_full * (1 - 1e-7))
    assert f_red[-1] > 2 * f_full[-1]                           # beyond the basis: far above
    assert f_red[0] == pytest.approx(f_full[0], rel=1e-3)       # the first bending mode
    with h5py.File(out / "modes.h5") as f:                      # mode shapes in full coordinates
        assert f["modes"].shape == (300, 6) and f["q"].shape == (300,)
    text = invoke("modes", tmp_path / "s.toml")
    assert "300 coordinates; reduced model:" in text


def test_static_on_a_reduced_model_writes_full_coordinates(tmp_path):
    text = (EXAMPLES / "plate_under_gravity.toml").read_text().replace("mesh = [4, 4]",
                                                                        "mesh = [2, 2]")
    text = text.replace("n_steps = 10", "n_steps = 4")
    out_full = invoke("static", write(tmp_path, text, "full.toml"), "--out", tmp_path / "f")
    out_red = invoke("static", write(tmp_path, text + '[reduction]\nmodes = "all"\n'),
                     "--out", tmp_path / "r")
    assert "reduced model: 108 coordinates (Craig-Bampton reduced from 108" in out_red
    with h5py.File(tmp_path / "f" / "static.h5") as f, h5py.File(tmp_path / "r" / "static.h5") as g:
        assert g["q"].shape == f["q"].shape
        np.testing.assert_allclose(g["q"][-1], f["q"][-1], atol=1e-9)
    assert "largest displacement" in out_red and "largest displacement" in out_full


# --------------------------------------------------------------------------- bad input
BASE = falling_plate(reduction="")


@pytest.mark.parametrize("extra,key,msg", [
    ("modez = 3\n", "reduction.modez", "unknown key"),
    ("modes = -1\n", "reduction.modes", "count >= 0"),
    ("modes = 'some'\n", "reduction.modes", "count >= 0"),
    ("max_frequency = -5.0\n", "reduction.max_frequency", "positive"),
    ("tensors = 'yes'\n", "reduction.tensors", "true or false"),
    ("boundary = 'corner_00'\nenrich = [{type = 'ritz'}]\n", "reduction.enrich[0].type", "one of"),
    ("enrich = [{type = 'tangent_modes'}]\n", "reduction.enrich[0].n", "required"),
    ("enrich = [{type = 'pod', snapshots = 'x.h5', energy = 2.0}]\n",
     "reduction.enrich[0].energy", "(0, 1]"),
    ("enrich = [{type = 'load_ritz', n = 3}]\n", "reduction.enrich[0].n", "unknown key"),
    ("boundary = [1.5]\n", "reduction.boundary", "node-set names"),
    ("bodies = []\n", "reduction.bodies", "non-empty list"),
])
def test_bad_reduction_keys_are_named(tmp_path, extra, key, msg):
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, BASE + extra))
    assert err.value.key == key, err.value.key
    assert msg in str(err.value)


@pytest.mark.parametrize("extra,key,msg", [
    ("boundary = ['corner_00', 'corner_99']\n", "reduction.boundary",
     "body 'plate' has no node set 'corner_99'"),
    ("boundary = [0, 40]\n", "reduction.boundary[1]", "nodes 0..8"),
    ("bodies = ['sheet']\n", "reduction.bodies", "unknown body 'sheet'"),
    ("boundary = {sheet = ['corner_00']}\n", "reduction.boundary.sheet", "not a reduced body"),
    ("boundary = []\n", "reduction", "no boundary nodes"),
    ("enrich = [{type = 'pod', snapshots = 'missing/results.h5'}]\n",
     "reduction.enrich[0].snapshots", "does not exist"),
])
@pytest.mark.filterwarnings(r"ignore:reduce\(body:UserWarning")
def test_bad_reduction_references_are_named_when_built(tmp_path, extra, key, msg):
    with pytest.raises(ScenarioError) as err:
        build_run(load_scenario(write(tmp_path, BASE + extra)))
    assert err.value.key == key, err.value.key
    assert msg in str(err.value)
    res = CliRunner().invoke(main, ["check", str(tmp_path / "s.toml")])
    assert res.exit_code == 2 and f"scenario key '{key}'" in res.output


def test_empty_reduction_table_counts_as_absent(tmp_path):
    run = build_run(load_scenario(write(tmp_path, BASE)))
    assert run.system is run.model


def test_buffered_writer_is_the_results_writer():
    from ancflex.io.export import BufferedResultsWriter
    from ancflex.io.results import ResultsWriter
    assert BufferedResultsWriter is ResultsWriter
