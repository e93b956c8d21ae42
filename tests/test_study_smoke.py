"""Smoke test of benchmarks/study_falling_plate.py on a tiny configuration (a few seconds)."""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "study_falling_plate.py"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("study_falling_plate", _PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod          # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def full_run(study):
    return study.run(study.Config(2), 0.04, 2e-3)


def test_all_modes_reduced_equals_full(study, full_run):
    red = study.run(study.Config(2), 0.04, 2e-3, study.seed_basis("all"))
    assert red["ndof"] == full_run["ndof"] == 108
    err = study.corner_errors(full_run, red, (0.02, 0.04))
    for which in ("corner_11", "corners"):
        for T in ("0.02", "0.04"):
            assert err[which][T] < 1e-8


def test_errors_reported_per_basis(study, full_run):
    rows = {}
    for label, spec in [("seed, 0 modes", study.seed_basis(0)), ("seed, 3 modes", study.seed_basis(3)),
                        ("seed + ritz", study.seed_basis(3, enrich=[("ritz", {})]))]:
        r = study.run(study.Config(2), 0.04, 2e-3, spec)
        rows[label] = (r["ndof"], study.corner_errors(full_run, r, (0.02, 0.04, 1.0)))
    assert [v[0] for v in rows.values()] == [24, 33, 36]
    for ndof, e in rows.values():
        assert set(e) == {"corner_11", "corners"}
        assert e["corners"]["1.0"] is None              # past the end of the run: not reported
        for T in ("0.02", "0.04"):
            assert 0.0 < e["corner_11"][T] <= e["corners"][T] + 1e-15
            assert e["corners"][T] < 0.05               # 40 ms of fall: small but non-zero


def test_tilted_release_and_perturbation(study):
    model, body = study.build(study.Config(2, tilt_deg=15.0, perturb=1e-6))
    q0, _ = model.initial_state()
    P = q0[study.corner_dofs(model, body)].reshape(4, 3)
    assert np.allclose(P[0], 0.0)                                        # the pin
    assert P[2, 2] == pytest.approx(0.3 * math.sin(math.radians(15.0)) + 1e-6, abs=1e-12)


def test_snapshot_compression_keeps_span(study):
    rng = np.random.default_rng(0)
    S = rng.standard_normal((300, 8)) @ rng.standard_normal((8, 108))   # rank 8
    C = study.stack_snapshots({"a": {"Q": S}}, ["a"], rank=20)
    assert C.shape == (20, 108)
    # every original state lies in the row space of the compressed set
    coef, *_ = np.linalg.lstsq(C.T, S.T, rcond=None)
    assert np.linalg.norm(C.T @ coef - S.T) < 1e-9 * np.linalg.norm(S)


def test_profile_parts_sum_to_total(study):
    p = study.profile(study.Config(2), study.seed_basis(3), None, 0.01)
    assert p["ndof"] == 33
    assert sum(p["parts"].values()) == pytest.approx(p["total"], rel=1e-9)
    assert p["parts"]["element kernels"] >= 0.0
