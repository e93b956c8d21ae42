"""Scenario validation names the bad key; the CLI runs the shipped examples."""
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from ancflex.cli import main
from ancflex.errors import ScenarioError
from ancflex.scenarios.loader import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

BASE = """
[materials.steel]
E = 2.0e11
rho = 7800.0
[[bodies]]
name = "plate"
type = "plate"
material = "steel"
size = [1.0, 1.0]
mesh = [2, 2]
thickness = 0.01
[[constraints]]
type = "clamp"
body = "plate"
nodes = "edge_x0"
"""


def write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("edit,key,msg", [
    (("thickness = 0.01", "thickness = 0.0"), "bodies[0].thickness", "positive"),
    (("E = 2.0e11", "E = -2.0e11"), "materials.steel", "Young"),
    (("mesh = [2, 2]", "mesh = [2, 2]\nmessh = 3"), "bodies[0].messh", "unknown key"),
    (('nodes = "edge_x0"', 'nodes = "edge_q"'), "constraints[0].nodes", "no node set 'edge_q'"),
    (("size = [1.0, 1.0]", 'size = "big"'), "bodies[0].size", "list of 2 numbers"),
    (('type = "clamp"', 'type = "glue"'), "constraints[0].type", "one of"),
    (('material = "steel"', 'material = "wood"'), "bodies[0].material", "unknown material"),
])
def test_bad_scenarios_name_the_key(tmp_path, edit, key, msg):
    path = write(tmp_path, BASE.replace(*edit))
    with pytest.raises(ScenarioError) as err:
        from ancflex.scenarios import build_model
        build_model(load_scenario(path))
    assert err.value.key.startswith(key), err.value.key
    assert msg in str(err.value)


def test_unknown_top_level_table(tmp_path):
    with pytest.raises(ScenarioError, match="unknown key"):
        load_scenario(write(tmp_path, BASE + "\n[modall]\nn_modes = 3\n"))


def test_cli_error_is_a_message_not_a_traceback(tmp_path):
    res = CliRunner().invoke(main, ["modes", str(write(tmp_path, BASE.replace("E = 2.0e11", "E = 0.0")))])
    assert res.exit_code == 2
    assert "error: scenario key 'materials.steel.E'" in res.output


def test_cli_modes_json_prints_the_cantilever_frequencies():
    res = CliRunner().invoke(main, ["modes", str(EXAMPLES / "square_cantilever_plate.toml"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    import numpy as np
    E, nu, rho, h, a = 2.0e11, 0.3, 7800.0, 0.01, 1.0
    D = E * h**3 / (12 * (1 - nu**2))
    lam = np.array(out["omega_rad_s"][:4]) * a**2 * np.sqrt(rho * h / D)
    assert np.allclose(lam, [3.471, 8.507, 21.29, 27.20], rtol=5e-3)


def test_cli_static_writes_results(tmp_path):
    res = CliRunner().invoke(main, ["static", str(EXAMPLES / "plate_under_gravity.toml"), "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    data = json.loads((tmp_path / "static.json").read_text())
    assert data["success"] and len(data["q_final"]) == 300
    assert (tmp_path / "static.h5").exists()
