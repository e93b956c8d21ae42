"""Issue 12: with ``regrow_check`` the release of a compressed, bent arch (run c04 of
docs/robot.md) does not spike.  The release excites the released end's element modes (slope accelerations of
1.5e8 1/s^2), the step is halved to resolve them, and it is doubled back only when the local
error estimate allows it (``regrow_check=True``); without it, the regrown step converged to a spurious solution (the end
element's slope shortened to 0.69, 1.4e3 J of axial strain energy) and the energy balance
failed by 99 %."""
import numpy as np


def test_release_of_a_pushed_arch_keeps_the_energy_balance():
    from ancflex.reproduce.robot import FlippingRobot, energy_balance, simulate_robot
    cfg = FlippingRobot(growth_rate=6.0, t_end=2.40, new_foot_lock="landing", latched_push=0.1,
                        latch_delay=0.8)
    m, ctl, body, info, sol, rows = simulate_robot(cfg, progress=False)   # regrow_check: default
    assert sol.success, sol.message
    t_rel = [e["t"] for e in ctl.log if e["event"] == "release"][0]
    k = int(np.argmin(np.abs(sol.t - t_rel)))
    assert sol.stats["n_rejected"] > 0            # the transient was resolved by short steps
    # no energy appears from nowhere after the release (the drive brakes; only the new foot's
    # carriage may add a little work within these 40 ms)
    assert np.max(sol.energy[k:]) <= 1.05 * sol.energy[k]
    # the slope vectors keep their length (no spurious axial strain)
    Q = sol.q[k:].reshape(len(sol.t) - k, -1, 2)
    assert np.max(np.abs(np.linalg.norm(Q[:, 1::2], axis=2) - 1.0)) < 1e-2
    eb = energy_balance(m, sol, rows)
    assert abs(eb["residual_relative"]) < 0.02
