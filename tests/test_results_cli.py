"""Self-describing results files and the commands that read them (`info`, `plot`, `export`,
`run --resume`); exit codes and the input errors a newcomer meets first."""
from __future__ import annotations

import csv

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from ancflex.cli import EXIT_INPUT, EXIT_INTERNAL, EXIT_NUMERICAL, main
from ancflex.integrate import simulate
from ancflex.io import read_results
from ancflex.io.results import ResultsWriter
from ancflex.scenarios import build_run, load_scenario

PLATE = """
[scenario]
name = "small plate"
[materials.soft]
E = 1.0e5
rho = 7810.0
[[bodies]]
name = "plate"
type = "plate"
material = "soft"
size = [0.3, 0.3]
mesh = [2, 2]
thickness = 0.01
[[constraints]]
type = "pin"
body = "plate"
nodes = "corner_00"
[loads]
gravity = [0.0, 0.0, -9.81]
[dynamics]
t_end = 0.05
h = 1e-3
rho_inf = 0.9
progress = false
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def run_cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture
def plate_run(tmp_path):
    scen = write(tmp_path, PLATE)
    out = tmp_path / "out"
    res = run_cli("run", scen, "--out", out, "--vtk-every", "0")
    assert res.exit_code == 0, res.output
    return scen, out / "results.h5"


def test_results_name_nodes_without_the_model(plate_run):
    scen, path = plate_run
    res = read_results(path)
    model = build_run(load_scenario(scen)).model
    # the node named in the file is the model's node: same positions at every step
    n11 = model.bodies["plate"].node_set("corner_11")
    expect = np.stack([model.node_positions(q, n11)[0] for q in res.q])
    np.testing.assert_array_equal(res.node("corner_11"), expect)
    np.testing.assert_array_equal(res.node("plate.corner_11"), expect)
    assert res.node("edge_x1").shape == (len(res.t), 3, 3)       # a set of three nodes
    lay = res.layout
    assert lay.n_nodes == 9 and lay.dim == 3
    assert lay.elements[0]["node_connectivity"].shape == (4, 4)
    np.testing.assert_array_equal(lay.q0, model.reference_coordinates())
    assert res.attrs["scenario_text"] == scen.read_text()
    with pytest.raises(ValueError, match=r"no node set 'nope'.*corner_11"):
        res.node("nope")


def test_uniform_output_times_are_exact(plate_run):
    _, path = plate_run
    t = read_results(path).t
    # t0 + k h, not a running sum: the last time is t_end to the bit
    np.testing.assert_array_equal(t, np.arange(51) * 1e-3)
    assert t[-1] == 0.05


def test_info_plot_and_export(plate_run, tmp_path):
    _, path = plate_run
    res = run_cli("info", path)
    assert res.exit_code == 0, res.output
    assert "complete" in res.output and "corner_11" in res.output and "units" in res.output
    png = tmp_path / "c.png"
    res = run_cli("plot", path, "--node", "corner_11", "--out", png)
    assert res.exit_code == 0 and png.stat().st_size > 10_000, res.output
    res = run_cli("plot", path, "--what", "energy", "--out", tmp_path / "e.png")
    assert res.exit_code == 0, res.output
    out = tmp_path / "p.csv"
    res = run_cli("export", path, "--csv", out, "--node", "corner_11")
    assert res.exit_code == 0, res.output
    rows = list(csv.reader(out.open()))
    assert rows[0][:3] == ["t [s]", "energy [J]", "corner_11 position x [m]"]
    table = np.array(rows[1:], dtype=float)
    np.testing.assert_array_equal(table[:, 2:5], read_results(path).node("corner_11"))
    res = run_cli("export", path, "--vtk", tmp_path / "vtk", "--every", "10")
    assert res.exit_code == 0, res.output
    import meshio
    frames = sorted((tmp_path / "vtk").glob("step_*.vtu"))
    assert len(frames) == 6 and (tmp_path / "vtk" / "results.pvd").exists()
    last = meshio.read(frames[-1])
    # the shape is the element interpolation at the last step: its corner is the stored one
    corner = read_results(path).node("corner_11")[-1]
    assert np.min(np.linalg.norm(last.points - corner, axis=1)) < 1e-12
    res = run_cli("plot", path, "--node", "nope")
    assert res.exit_code == EXIT_INPUT and "no node set 'nope'" in res.output
    res = run_cli("info", tmp_path / "missing.h5")
    assert res.exit_code == EXIT_INPUT and "does not exist" in res.output


class _Crash(Exception):
    pass


def test_a_killed_run_resumes_from_its_last_written_step(tmp_path):
    scen = write(tmp_path, PLATE.replace("t_end = 0.05", "t_end = 0.08"))
    full = tmp_path / "full"
    assert run_cli("run", scen, "--out", full, "--vtk-every", "0").exit_code == 0
    # a run that dies after 35 steps, its file flushed every 10 rows (a kill -9 keeps the same)
    sc = load_scenario(scen)
    r = build_run(sc)
    d = tmp_path / "killed"
    d.mkdir()
    w = ResultsWriter(d / "results.h5", model=r.model, scenario_text=sc.text, flush_every=10)

    def die(integ):
        if integ.n_steps == 35:
            raise _Crash
    with pytest.raises(_Crash):
        simulate(r.system, r.t_span, r.h, writer=w, callback=die, progress=False,
                 metadata={"scenario": str(scen), "name": sc.name}, **r.options)
    w._f.close()     # what the dead process leaves: flushed rows, no status
    part = read_results(d / "results.h5")
    assert part.status == -1 and len(part.t) == 30 and not part.attrs["complete"]
    res = run_cli("run", "--resume", d)
    assert res.exit_code == 0, res.output
    assert "resuming" in res.output
    a, b = read_results(full / "results.h5"), read_results(d / "results.h5")
    assert b.attrs["complete"] and len(b.t) == len(a.t)
    np.testing.assert_allclose(b.t, a.t, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(b.q[:30], a.q[:30])            # rows before the crash kept
    # the resumed part restarts the accelerations consistently: second-order close
    assert np.max(np.abs(b.q - a.q)) < 1e-4 * 0.3
    res = run_cli("run", "--resume", d)
    assert res.exit_code == 0 and "nothing to resume" in res.output


def test_failed_run_file_is_not_complete(tmp_path):
    # an absurd step (200 times the example's) with no step reduction: Newton fails at 0.25 s
    bad = PLATE.replace("t_end = 0.05", "t_end = 1.0").replace(
        "h = 1e-3", "h = 0.05\nmin_step = 0.05")
    out = tmp_path / "out"
    res = run_cli("run", write(tmp_path, bad), "--out", out, "--vtk-every", "0")
    assert res.exit_code == EXIT_NUMERICAL, res.output
    with h5py.File(out / "results.h5") as f:
        assert not f.attrs["complete"] and f.attrs["status"] == -1


def test_reused_out_dir_drops_stale_vtk_frames(tmp_path):
    scen = write(tmp_path, PLATE)
    out = tmp_path / "out"
    assert run_cli("run", scen, "--out", out, "--vtk-every", "1").exit_code == 0
    n_long = len(list((out / "vtk").glob("*.vtu")))
    short = write(tmp_path, PLATE.replace("t_end = 0.05", "t_end = 0.01"), "short.toml")
    res = run_cli("run", short, "--out", out, "--vtk-every", "1")
    assert res.exit_code == 0 and "holds an earlier run" in res.output
    assert len(list((out / "vtk").glob("*.vtu"))) == 11 < n_long


def test_input_errors_name_the_key_once(tmp_path):
    cases = {
        "E = 1.0e5": ("E = inf", "'materials.soft.E': must be finite"),
        "rho = 7810.0": ("rho = -1.0", "'materials.soft.rho': density must be positive"),
        "[materials.soft]": ("[materials.soft]\nnu = 0.5", "'materials.soft.nu'"),
        "h = 1e-3": ("h = 5.0", "'dynamics.h': the step h = 5 s is longer than the time span"),
        "mesh = [2, 2]": ("mesh = [2000, 2000]", "'bodies[0].mesh': this body needs about"),
    }
    for old, (new, msg) in cases.items():
        res = run_cli("check", write(tmp_path, PLATE.replace(old, new)))
        assert res.exit_code == EXIT_INPUT, res.output
        assert msg in res.output and res.output.count("scenario key") == 1, res.output
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\x00")
    res = run_cli("check", binary)
    assert res.exit_code == EXIT_INPUT and "not a UTF-8 text file" in res.output
    res = run_cli("modes", write(tmp_path, PLATE), "--n", "0")
    assert res.exit_code == 2 and "--n" in res.output
    res = run_cli("reproduce", "net", "--scenario", write(tmp_path, PLATE))
    assert res.exit_code == EXIT_INPUT and "not a 'net' scenario" in res.output


def test_insist_builds_what_the_estimate_refuses(tmp_path, monkeypatch):
    from ancflex.scenarios import memory
    monkeypatch.setattr(memory, "available_memory", lambda: 1000)      # 1 kB free
    scen = write(tmp_path, PLATE)
    res = run_cli("check", scen)
    assert res.exit_code == EXIT_INPUT and "only 1 kB is free" in res.output
    monkeypatch.delenv(memory.INSIST_ENV, raising=False)
    res = run_cli("--insist", "check", scen)
    assert res.exit_code == 0, res.output


def test_internal_errors_are_told_apart(tmp_path, monkeypatch):
    import ancflex.scenarios as scenarios
    monkeypatch.setattr(scenarios, "load_scenario", lambda *a, **k: 1 / 0)
    res = run_cli("check", write(tmp_path, PLATE))
    assert res.exit_code == EXIT_INTERNAL and "internal error: ZeroDivisionError" in res.output


def test_plain_progress_lines_when_not_a_terminal(capsys, monkeypatch):
    import ancflex.integrate.base as base
    monkeypatch.setattr(base, "PLAIN_PROGRESS_EVERY", 0.0)
    from ancflex.scenarios import load_scenario_text
    r = build_run(load_scenario_text(PLATE))
    simulate(r.system, (0.0, 0.005), r.h, progress=None, **r.options)   # stderr is captured
    err = capsys.readouterr().err
    assert "t = 0.005 of 0.005 s (100%)" in err
