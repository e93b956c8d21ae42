"""[reduction] keys of issue 8 (vector bases, snapshot sets, ECSW, error indicator) through
`ancflex run`: strict keys, errors naming the key, the indicator printed and stored."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from ancflex.errors import ScenarioError
from ancflex.reduction import ECSWForce, VectorReducedModel
from ancflex.scenarios import build_run, load_scenario

from .test_reduction_scenarios import falling_plate, invoke, write


@pytest.fixture(scope="module")
def snapshots(tmp_path_factory):
    """The results.h5 of a short full run: a snapshot set."""
    d = tmp_path_factory.mktemp("full")
    p = write(d, falling_plate("0.03", reduced_example=False), "full.toml")
    invoke("run", p, "--out", d / "run", "--vtk-every", 0)
    return d / "run" / "results.h5"


VEC = """boundary = ["corner_00", "corner_11"]
modes = 0
basis = "vector"
hyper_reduction = "ecsw"
indicator_every = 5
[[reduction.vector]]
type = "pod"
snapshots = "{snap}"
n_vectors = 12
[[reduction.vector]]
type = "nonlinear_ritz"
scales = [1.0]
max_vectors = 3
[reduction.ecsw]
tol = 1e-2
"""


def test_vector_basis_with_ecsw_and_indicator_through_run(tmp_path, snapshots):
    p = write(tmp_path, falling_plate("0.02", VEC.format(snap=snapshots)))
    run = build_run(load_scenario(p))
    red = run.system
    assert isinstance(red, VectorReducedModel)
    n_pod = sum(lab.startswith("vpod") for lab in red.labels)
    assert 1 <= n_pod <= 12 and sum(lab.startswith("nlritz") for lab in red.labels) == 3
    assert red.ndof == 24 + n_pod + 3
    assert isinstance(run.system.nonlinear, ECSWForce)
    out = invoke("run", p, "--out", tmp_path / "o", "--vtk-every", 0)
    assert "error indicator (reference, every 5 steps" in out and "ECSW" in out
    with h5py.File(tmp_path / "o" / "results.h5", "r") as f:
        assert f["q"].shape[1] == 108 and f["reduced/T"].shape == (108, red.ndof)
        T = f["reduced/T"][()]
        assert np.abs(f["reduced/q"][()] @ T.T - f["q"][()]).max() < 1e-12
        est = f["reduction/indicator/relative_estimate"][()]
        assert est.size == 17 and np.all(np.isfinite(est))


def test_kronecker_run_has_the_indicator_too(tmp_path):
    p = write(tmp_path, falling_plate("0.01"))
    out = invoke("run", p, "--out", tmp_path / "o", "--vtk-every", 0)
    assert "error indicator" in out
    p = write(tmp_path, falling_plate("0.01", 'boundary = ["corner_00", "corner_11"]\n'
                                            "indicator = false\n"), "off.toml")
    assert "error indicator" not in invoke("run", p, "--out", tmp_path / "o2", "--vtk-every", 0)


@pytest.mark.parametrize("table, key", [
    ('basis = "vectorial"\n', "reduction.basis"),
    ('hyper_reduction = "ecsw"\n', "reduction.hyper_reduction"),
    ('basis = "vector"\ntensors = true\n', "reduction.tensors"),
    ('basis = "vector"\nhyper_reduction = "ecsw"\n', "reduction.ecsw.snapshots"),
    ('basis = "vector"\n[[reduction.vector]]\ntype = "pca"\n', "reduction.vector[0].type"),
    ('basis = "vector"\n[[reduction.vector]]\ntype = "pod"\nsnapshots = 3\n',
     "reduction.vector[0].snapshots"),
    ('basis = "vector"\n[[reduction.vector]]\ntype = "pod"\nsnapshots = "nope.h5"\n',
     "reduction.vector[0].snapshots"),
    ('basis = "vector"\n[[reduction.vector]]\ntype = "nonlinear_ritz"\nscale = [1.0]\n',
     "reduction.vector[0].scale"),
    ('basis = "vector"\n[reduction.ecsw]\ntol = 2.0\n', "reduction.ecsw.tol"),
    ("indicator_every = 0\n", "reduction.indicator_every"),
    ("indicator_threshold = -1.0\n", "reduction.indicator_threshold"),
    ('indicator_mode = "exact"\n', "reduction.indicator_mode"),
])
def test_bad_keys_are_named(tmp_path, table, key):
    p = write(tmp_path, falling_plate("0.01", 'boundary = ["corner_00", "corner_11"]\n' + table))
    with pytest.raises(ScenarioError) as exc:
        build_run(load_scenario(p))
    assert key in str(exc.value)
