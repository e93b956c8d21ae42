"""The falling-plate reproduction runs end to end (shortened) and reports honestly."""
import json

from ancflex.reproduce.falling_plate import FallingPlate, run


def test_falling_plate_reproduction_short(tmp_path):
    cfg = FallingPlate(t_end=0.1, h=2e-3, snapshot_times=[0.0, 0.05, 0.1], fine_mesh=0)
    s = run(tmp_path, config=cfg, progress=False, log=lambda *a: None)
    assert s["runs"]["full"]["ndof"] == 108 and s["runs"]["reduced"]["ndof"] == 33
    for name in ("snapshots.png", "corner_trajectories.png", "differences.png", "animation.gif",
                 "full.h5", "reduced.h5", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0
    d = s["difference_over_plate_size"]
    # the pin holds in every run; the sensitivity to a 1e-6 m perturbation stays ~1e-6 early on,
    # far below the reduction error, which is real but small in the first 0.1 s
    assert all(r["max_constraint_residual"] < 1e-9 for r in s["runs"].values())
    pert = d["full vs full + 1e-06 m perturbation"]["max_0_0.1s"]
    red = d["reduction (seed basis)"]["max_0_0.1s"]
    assert pert < 1e-4 < red < 0.2
    assert json.loads((tmp_path / "summary.json").read_text())["runs"]["reduced"]["ndof"] == 33


def test_net_reproduction_short(tmp_path):
    from ancflex.reproduce.net import run as run_net
    s = run_net(tmp_path, after_contact=0.03, progress=False, log=lambda *a: None)
    a, b = s["cases"]["A"], s["cases"]["B"]
    # the body starts 1 cm above the net at 8 m/s: first contact after ~1.25 ms
    assert 0.001 < a["contact_time_s"] < 0.003 and 0.001 < b["contact_time_s"] < 0.003
    assert a["max_net_deflection_m"] > 0.1 and b["max_net_deflection_m"] > 0.05
    assert (tmp_path / "net_after_contact.png").stat().st_size > 0
