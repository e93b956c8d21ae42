"""Error indicator of reduced runs (issue 8): the full residual at the expanded state, turned
into a position-error estimate by the linearised error equation.

Truths: for a complete basis the defect vanishes, so the estimate is zero (round-off); with
modes removed the defect is non-zero and the estimate grows; for the seed's plate it follows
the true error (reduced vs full) within a factor 3 over the first 0.1 s.
"""
from __future__ import annotations

import warnings

import h5py
import numpy as np
import pytest

import ancflex
from ancflex.integrate import simulate
from ancflex.reduction import reduce
from ancflex.reduction.indicator import ErrorIndicator, IndicatorCalibration, ReductionErrorWarning

SEED = ["corner_00", "corner_11"]
T, H = 0.1, 1e-3


@pytest.fixture(scope="module")
def plate():
    m = ancflex.Model()
    b = m.add_mesh(ancflex.rectangular_plate(0.3, 0.3, 2, 2), name="plate", thickness=0.01,
                   material=ancflex.Material(E=1e5, rho=7810.0, nu=0.3))
    m.fix(b.node_set("corner_00"))
    m.set_gravity([0.0, 0.0, -9.81])
    m.finalize()
    full = simulate(m, (0.0, T), H, rho_inf=0.9, progress=False)
    return m, full


def _run(model, modes, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        red = reduce(model, boundary=SEED, modes=modes)
        ob = ErrorIndicator(red, every=5, **kw)
        sol = simulate(red, (0.0, T), H, rho_inf=0.9, progress=False, observers=[ob])
    return red, ob, sol


def test_indicator_zero_for_complete_basis(plate):
    model, _ = plate
    _, ob, _ = _run(model, "all")
    assert len(ob.t) == 21
    assert max(ob.estimate) / ob.length < 1e-9


def test_indicator_grows_when_modes_are_removed_and_tracks_true_error(plate):
    model, full = plate
    finals = {}
    for modes in ("all", 3, 0):
        red, ob, sol = _run(model, modes)
        finals[modes] = ob.estimate[-1]
        if modes == "all":
            continue
        Q = red.expand(sol.q)
        for tc, est in zip(ob.t, ob.estimate):
            i = int(np.argmin(np.abs(sol.t - tc)))
            true = np.max(np.linalg.norm((Q[i] - full.q[i])[ob.pos_dofs].reshape(-1, 3), axis=1))
            if true > 1e-3 * ob.length:         # judged where the error is measurable
                assert true / 3 <= est <= 3 * true, (modes, tc, est, true)
    assert finals["all"] < 1e-9 * finals[3] and finals[3] < finals[0]


def test_indicator_warns_and_writes(plate, tmp_path):
    model, _ = plate
    with pytest.warns(ReductionErrorWarning, match="above the threshold"):
        red = reduce(model, boundary=SEED, modes=0)
        ob = ErrorIndicator(red, every=5, threshold=0.01)
        simulate(red, (0.0, T), H, rho_inf=0.9, progress=False, observers=[ob])
    assert ob.warned_at is not None and "ABOVE" in ob.summary()
    p = tmp_path / "r.h5"
    ob.write(p)
    with h5py.File(p, "r") as f:
        g = f["reduction/indicator"]
        assert np.allclose(g["estimate"][()], ob.estimate)
        assert g.attrs["threshold"] == 0.01


def test_indicator_bad_input(plate):
    model, _ = plate
    red = reduce(model, boundary=SEED, modes=1)
    for kw in ({"every": 0}, {"threshold": -1.0}, {"mode": "magic"}):
        with pytest.raises(ancflex.errors.InputError):
            ErrorIndicator(red, **kw)


@pytest.mark.parametrize("mode", ["positive", "absolute"])
def test_clipped_modes_zero_for_complete_basis_and_grow_without_modes(plate, mode):
    model, _ = plate
    finals = {}
    for modes in ("all", 3, 0):
        _, ob, _ = _run(model, modes, mode=mode)
        finals[modes] = ob.estimate[-1]
    assert finals["all"] / ob.length < 1e-9 and finals["all"] < 1e-6 * finals[3] < finals[0]


def test_positive_part_keeps_the_stable_spectrum(plate):
    """K_+ has the generalised eigenvalues max(w, 0) of K (same eigenvectors)."""
    import scipy.linalg as sla
    model, _ = plate
    red = reduce(model, boundary=SEED, modes=1)
    ob = ErrorIndicator(red, mode="positive")
    rng = np.random.default_rng(0)
    q0, v0 = model.initial_state()
    K, _ = model.force_jacobians(0.0, q0 + 0.02 * rng.standard_normal(q0.size), v0)
    Kd = K.toarray() if hasattr(K, "toarray") else np.asarray(K)
    Kd = 0.5 * (Kd + Kd.T)
    M = ob.M.toarray()
    w = sla.eigh(Kd, M, eigvals_only=True)
    wp = sla.eigh(ob._positive_part(Kd).toarray(), M, eigvals_only=True)
    assert w.min() < 0                          # the perturbed state has unstable directions
    assert np.allclose(np.sort(wp), np.sort(np.maximum(w, 0.0)), atol=1e-8 * abs(w).max())


def test_calibration_recovers_a_known_log_linear_relation():
    rng = np.random.default_rng(1)
    runs = []
    for _ in range(3):
        t = np.linspace(0.01, 0.5, 40)
        feats = {"estimate": np.exp(rng.uniform(-6, 0, t.size)),
                 "residual_integral": np.exp(rng.uniform(-4, 1, t.size)), "t": t}
        true = 0.4 * feats["estimate"] ** 0.7 * feats["residual_integral"] ** 0.25
        runs.append((feats, true))
    cal = IndicatorCalibration.fit(runs, ("estimate", "residual_integral"), min_true=0.0)
    assert np.allclose(cal.coef, [np.log(0.4), 0.7, 0.25], atol=1e-10) and cal.spread < 1e-10
    assert np.allclose(cal.predict(runs[0][0]), runs[0][1], rtol=1e-10)
    assert np.allclose(IndicatorCalibration.from_dict(cal.to_dict()).coef, cal.coef)


def test_calibrated_indicator_reports_the_calibrated_estimate(plate, tmp_path):
    model, _ = plate
    cal = IndicatorCalibration([np.log(2.0), 1.0], ("estimate",))      # twice the raw estimate
    red, ob, _ = _run(model, 0, calibration=cal)
    raw = np.asarray(ob.estimate) / ob.length
    assert np.allclose(ob.calibrated[1:], 2.0 * raw[1:]) and "calibrated" in ob.summary()
    ob.write(tmp_path / "r.h5")
    with h5py.File(tmp_path / "r.h5", "r") as f:
        assert np.allclose(f["reduction/indicator/calibrated_estimate"][()], ob.calibrated)
    with pytest.raises(ancflex.errors.InputError, match="calibration"):
        ErrorIndicator(red, calibration={"coef": [0, 1]})
    with pytest.raises(ancflex.errors.InputError, match="coef"):
        IndicatorCalibration([1.0], ("estimate",))


def test_scenario_keys_mode_and_calibration_file(tmp_path):
    import json

    from ancflex.errors import ScenarioError
    from ancflex.scenarios import build_run, load_scenario
    from ancflex.scenarios.reduction import make_indicator

    from .test_reduction_scenarios import falling_plate, write
    cal = IndicatorCalibration([-1.0, 0.6, 0.2], spread=0.3)
    (tmp_path / "cal.json").write_text(json.dumps(cal.to_dict()))
    table = ('boundary = ["corner_00", "corner_11"]\nindicator_mode = "absolute"\n'
             'indicator_calibration = "{}"\n')
    sc = load_scenario(write(tmp_path, falling_plate("0.01", table.format("cal.json"))))
    ob = make_indicator(sc, build_run(sc).system)
    assert ob.mode == "absolute" and np.allclose(ob.calibration.coef, cal.coef)
    sc = load_scenario(write(tmp_path, falling_plate("0.01", table.format("nope.json")), "bad.toml"))
    with pytest.raises(ScenarioError, match=r"reduction\.indicator_calibration"):
        make_indicator(sc, build_run(sc).system)
