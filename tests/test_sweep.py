"""Parameter sweeps on a Dask LocalCluster of 2 workers: tiny runs, results identical to the
same runs one by one, failures recorded, resume, a killed worker, the summary table."""
import json
import os
import signal
import threading
import time

import h5py
import numpy as np
import pandas as pd
import pytest
from distributed import Client, LocalCluster

import ancflex
from ancflex.errors import ScenarioError
from ancflex.integrate import simulate
from ancflex.scenarios import build_run, load_scenario
from ancflex.sweep.probes import STANDARD_COLUMNS
from ancflex.sweep.runner import read_summary, summary_frame, write_summary

TINY = """
[scenario]
name = "tiny pendulum"
[model]
dim = 2
[materials.steel]
E = 2.0e7
rho = 1000.0
[[bodies]]
name = "cable"
type = "cable"
length = 0.5
elements = 2
area = 1e-4
inertia = 1e-9
material = "steel"
[[constraints]]
type = "pin"
body = "cable"
nodes = [0]
[loads]
gravity = [0.0, -9.81]
[dynamics]
t_end = 0.05
h = 1e-3
rho_inf = 1.0
progress = false
[[sweep.probes]]
type = "position"
name = "tip"
body = "cable"
node = 2
times = [0.025, 0.05]
[[sweep.probes]]
type = "min"
name = "lowest"
body = "cable"
of = "y"
"""


@pytest.fixture(scope="module")
def client():
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=50) as cluster, Client(cluster) as c:
        c.wait_for_workers(2)
        yield c


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def _one_by_one(path, overrides):
    """The run as `ancflex run` does it, in this process."""
    r = build_run(load_scenario(path, overrides))
    return r, simulate(r.system, r.t_span, r.h, events=r.events, progress=False, throw=False,
                       **r.options)


def test_four_runs_identical_to_one_by_one(client, tiny, tmp_path):
    grid = {"materials.steel.E": [1e7, 4e7], "bodies[0].elements": [2, 3]}
    df = ancflex.sweep(tiny, vary=grid, scheduler=client, out=tmp_path / "sw", progress=False)
    assert len(df) == 4 and list(df["run"]) == [0, 1, 2, 3]
    assert (df["status"] == "ok").all(), df["message"].tolist()
    assert not (df["worker"] == f"{os.uname().nodename}:{os.getpid()}").any()   # on workers
    for _, row in df.iterrows():
        ov = [f"materials.steel.E={row['materials.steel.E']!r}",
              f"bodies[0].elements={row['bodies[0].elements']}"]
        r, sol = _one_by_one(tiny, ov)
        with h5py.File(tmp_path / "sw" / row["dir"] / "results.h5") as f:
            np.testing.assert_array_equal(f["q"][:], sol.q)     # bitwise
            np.testing.assert_array_equal(f["t"][:], sol.t)
        k = int(np.flatnonzero(np.isclose(sol.t, 0.05))[0])
        tip = r.model.node_positions(sol.q[k], r.model.bodies["cable"].nodes[[2]])[0]
        assert row["tip.x@0.05"] == tip[0] and row["tip.y@0.05"] == tip[1]
        y = sol.q[:, r.model.dofs(r.model.bodies["cable"].nodes, ("r",), [1])]
        assert row["lowest"] == y.min()
        assert row["n_steps"] == 50 and row["t_final"] == pytest.approx(0.05)
        # the pendulum conserves energy to the Newton tolerance (rho_inf = 1)
        assert row["energy_drift_rel"] < 1e-4
    # the table on disk is the returned one
    pd.testing.assert_frame_equal(read_summary(tmp_path / "sw"), df)


def test_failing_runs_are_recorded(client, tiny, tmp_path):
    # maxiter = 1 with a tolerance a single Newton step cannot meet, no step halving: the
    # integration fails at its first step; elements = 0 and E < 0 are bad parameters
    df = ancflex.sweep(tiny, zip={"dynamics.maxiter": [1, 10, 10, 10],
                                  "dynamics.min_step": [1e-3, 1e-3, 1e-3, 1e-3],
                                  "dynamics.rtol": [1e-14, 1e-8, 1e-8, 1e-8],
                                  "bodies[0].elements": [2, 2, 0, 2],
                                  "materials.steel.E": [2e7, 2e7, 2e7, -1.0]},
                       overrides=["dynamics.atol=1e-16"],
                       scheduler=client, out=tmp_path / "f", progress=False)
    assert list(df["status"]) == ["failed", "ok", "error", "error"]
    assert "t=" in df["message"][0] or "converge" in df["message"][0].lower()
    assert "bodies[0].elements" in df["message"][2]
    assert "materials.steel" in df["message"][3] and "E" in df["message"][3]
    assert df["t_final"][0] < 0.05 and np.isnan(df["tip.x@0.05"][0])
    assert (tmp_path / "f" / "run_0000" / "results.h5").exists()    # the steps done are kept


def test_a_sweep_where_every_run_is_invalid_is_an_error(tiny, tmp_path):
    with pytest.raises(ScenarioError, match=r"materials\.steel\.EE"):
        ancflex.sweep(tiny, vary={"materials.steel.EE": [1, 2]}, scheduler="serial",
                      out=tmp_path / "e", progress=False)


def test_resume_skips_finished_runs(client, tiny, tmp_path):
    out = tmp_path / "r"
    kw = dict(zip={"materials.steel.E": [1e7, 2e7, 3e7, 4e7]}, out=out, progress=False)
    df1 = ancflex.sweep(tiny, scheduler=client, **kw)
    # a partial sweep: runs 1 and 3 never finished
    for i in (1, 3):
        (out / f"run_{i:04d}" / "row.json").unlink()
    stamp = {i: os.stat(out / f"run_{i:04d}" / "results.h5").st_mtime_ns for i in range(4)}
    time.sleep(0.01)
    df2 = ancflex.sweep(tiny, scheduler="serial", resume=True, **kw)
    new = {i: os.stat(out / f"run_{i:04d}" / "results.h5").st_mtime_ns for i in range(4)}
    assert [new[i] == stamp[i] for i in range(4)] == [True, False, True, False]
    assert (df2["worker"][[1, 3]] == f"{os.uname().nodename}:{os.getpid()}").all()
    pd.testing.assert_frame_equal(df1.drop(columns=["worker", "wall_time", "sim_wall_time", "cpu_time"]),
                                  df2.drop(columns=["worker", "wall_time", "sim_wall_time", "cpu_time"]))
    with pytest.raises(ScenarioError, match="different sweep"):
        ancflex.sweep(tiny, scheduler="serial", resume=True,
                      zip={"materials.steel.E": [1e7, 5e7, 3e7, 4e7]}, out=out, progress=False)


def test_killed_worker_run_is_retried(client, tiny, tmp_path):
    """Kill one worker process while both are running: its run is redone elsewhere (runs of
    8 s simulated, so that no run can finish before the kill even on the compiled path; the
    nanny restarts the worker; the fixture's cluster has 2 workers again afterwards)."""
    c = client
    c.wait_for_workers(2)
    res = {}

    def go():
        res["df"] = ancflex.sweep(tiny, vary={"materials.steel.E": [1e7, 2e7, 3e7]},
                                  overrides=["dynamics.t_end=8.0"], scheduler=c,
                                  out=tmp_path / "k", progress=False)

    th = threading.Thread(target=go)
    th.start()
    deadline = time.monotonic() + 30
    busy = []
    while time.monotonic() < deadline:                       # both workers busy
        busy = [w for w, keys in c.processing().items() if keys]
        if len(busy) == 2:
            break
        time.sleep(0.05)
    assert len(busy) == 2
    time.sleep(0.1)
    pids = c.run(os.getpid)
    victim = pids[busy[0]]
    os.kill(victim, signal.SIGKILL)
    th.join(120)
    df = res["df"]
    assert (df["status"] == "ok").all(), df["message"].tolist()
    assert len(df) == 3
    # nothing had finished on the victim: every row comes from a surviving / new process
    assert not any(w.endswith(f":{victim}") for w in df["worker"])
    rows = [json.loads((tmp_path / "k" / f"run_{i:04d}" / "row.json").read_text())
            for i in range(3)]
    assert [r["row"]["status"] for r in rows] == ["ok"] * 3
    c.wait_for_workers(2, timeout=60)


def test_summary_columns_and_dtypes(tmp_path):
    params = [{"a.b": 1.5, "n": 2, "mesh": [4, 4], "flag": True},
              {"a.b": 2.0, "n": 3, "mesh": [2, 2], "flag": False}]
    rows = [{"run": 0, "status": "ok", "message": "done", "p": 1.0, "n_steps": 5},
            {"run": 1, "status": "error", "message": "bad"}]   # an error row lacks most columns
    df = summary_frame(rows, params, ["a.b", "n", "mesh", "flag"], ["p"])
    expect = {"run": "int64", "a.b": "float64", "n": "int64", "mesh": "str", "flag": "bool",
              "status": "str", "message": "str", "p": "float64"}
    for c, t in expect.items():
        assert str(df[c].dtype) == t, (c, df[c].dtype)
    for c, t in STANDARD_COLUMNS.items():
        assert c in df and str(df[c].dtype) == t, (c, df[c].dtype)
    assert list(df.columns[:5]) == ["run", "a.b", "n", "mesh", "flag"]
    assert df["mesh"][0] == "[4, 4]" and np.isnan(df["p"][1]) and df["n_steps"][1] == 0
    for fmt in ("parquet", "csv"):
        d = tmp_path / fmt
        d.mkdir()
        write_summary(df, d, fmt)
        back = read_summary(d)
        assert list(back.columns) == list(df.columns)
        for c in ("run", "a.b", "n", "p", "n_steps", "wall_time"):
            assert back[c].dtype == df[c].dtype, c
        assert back["message"].tolist() == ["done", "bad"]


def _product(x, y, scale=1.0):
    if x < 0:
        raise ValueError("x must be >= 0")
    return {"f": scale * x * y, "shape": [x, y]}


def test_map_function_over_keywords(client, tmp_path):
    df = ancflex.sweep.map_function(_product, vary={"x": [1.0, -1.0, 3.0], "y": [2.0, 5.0]},
                                    fixed={"scale": 0.5}, scheduler=client, out=tmp_path,
                                    progress=False)
    assert list(df["run"]) == list(range(6))
    ok = df[df["status"] == "ok"]
    np.testing.assert_array_equal(ok["f"], 0.5 * ok["x"] * ok["y"])
    bad = df[df["status"] == "error"]
    assert list(bad["x"]) == [-1.0, -1.0] and bad["message"].str.contains("x must be").all()
    assert df["shape"][0] == "[1.0, 2.0]"
    assert (tmp_path / "summary.parquet").exists()


def test_cli_sweep_options(tiny, tmp_path):
    from click.testing import CliRunner

    from ancflex.cli import main
    out = tmp_path / "cli"
    res = CliRunner().invoke(main, ["sweep", str(tiny), "--scheduler", "serial", "--out", str(out),
                                    "--vary", "bodies[0].start=[0.0, 0.0],[0.0, 1.0]",
                                    "--zip", "materials.steel.E=1e7,2e7",
                                    "--set", "dynamics.t_end=0.01", "--format", "csv"])
    assert res.exit_code == 0, res.output
    assert "4 runs" in res.output and "4 ok" in res.output
    df = read_summary(out)
    assert list(df["bodies[0].start"]) == ["[0.0, 0.0]"] * 2 + ["[0.0, 1.0]"] * 2
    assert list(df["materials.steel.E"]) == [1e7, 2e7, 1e7, 2e7]
    # the pendulum hung 1 m higher is the same pendulum 1 m higher (gravity is uniform)
    np.testing.assert_allclose(df["lowest"][2:].to_numpy() - df["lowest"][:2].to_numpy(), 1.0,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(df["t_final"], 0.01)
    res = CliRunner().invoke(main, ["sweep", str(tiny), "--list", "--sample",
                                    "materials.steel.E=1e6,1e8", "--log", "materials.steel.E",
                                    "--samples", "4", "--seed", "3", "--out", str(tmp_path / "l")])
    assert res.exit_code == 0, res.output
    assert "4 runs" in res.output and not (tmp_path / "l").exists()
    # a Latin hypercube: one sample in each quarter of the log range
    E = ancflex.sweep(tiny, sample={"materials.steel.E": (1e6, 1e8)}, log=["materials.steel.E"],
                      n_samples=4, seed=3, dry_run=True)["materials.steel.E"].to_numpy()
    assert sorted(np.floor((np.log10(E) - 6) / 0.5).astype(int)) == [0, 1, 2, 3]
    res = CliRunner().invoke(main, ["sweep", str(tiny), "--scheduler", "serial", "--out",
                                    str(tmp_path / "x"), "--sample", "materials.steel.E=1e7"])
    assert res.exit_code == 2 and "KEY=lo,hi" in res.output


def test_event_probe_and_terminal_status(tmp_path):
    p = tmp_path / "catch.toml"
    p.write_text(TINY + """
[[latches]]
name = "catch"
body = "cable"
nodes = [2]
engage = {when = "below", component = 1, value = -0.005, terminal = true}
[[sweep.probes]]
type = "event"
name = "caught"
event = "catch engage"
""")
    df = ancflex.sweep(p, vary={"materials.steel.E": [1e7, 2e7]}, scheduler="serial",
                       out=tmp_path / "c", progress=False, results=False)
    assert list(df["status"]) == ["terminated"] * 2
    for _, row in df.iterrows():
        _, sol = _one_by_one(p, [f"materials.steel.E={row['materials.steel.E']!r}"])
        (ev,) = sol.events
        assert row["caught"] == ev.t == row["t_final"] and row["n_events"] == 1
        assert json.loads(row["events"]) == [["catch engage", ev.t]]
    assert not (tmp_path / "c" / "run_0000" / "results.h5").exists()     # results = false
