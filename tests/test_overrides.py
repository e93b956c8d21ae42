"""Overrides of scenario keys (``--set KEY=VALUE``): parsing, validation like the file, errors
that name the key."""
import json

import numpy as np
import pytest
from click.testing import CliRunner

from ancflex.cli import main
from ancflex.errors import ScenarioError
from ancflex.scenarios import build_model, load_scenario
from ancflex.scenarios.overrides import apply_overrides, parse_key, parse_overrides, parse_value

PLATE = "examples/falling_plate.toml"
SQ = "examples/cable_cantilever.toml"


def test_parse_key_and_values():
    assert parse_key("materials.soft.E") == ("materials", "soft", "E")
    assert parse_key("bodies[0].mesh") == ("bodies", 0, "mesh")
    assert parse_key('sweep.grid."a.b"') == ("sweep", "grid", "a.b")
    assert parse_value("1.2e5") == 1.2e5 and parse_value("[4, 4]") == [4, 4]
    assert parse_value("true") is True and parse_value('"x y"') == "x y"
    assert parse_value("modified") == "modified"          # a bare word is a string
    assert parse_value("{axis = [1, 0, 0], angle = 0.5}") == {"axis": [1, 0, 0], "angle": 0.5}
    # '=' inside brackets or quotes does not split
    ((path, val),) = parse_overrides(["initial_pose[0]={angle = 0.1}"])
    assert path == ("initial_pose", 0) and val == {"angle": 0.1}


@pytest.mark.parametrize("bad", ["", "a..b", "bodies[x].mesh", "a.", "bodies[0", "a b"])
def test_bad_keys_are_errors(bad):
    with pytest.raises(ScenarioError):
        parse_key(bad)


def test_bad_value_and_missing_equals():
    with pytest.raises(ScenarioError, match="not a TOML value"):
        parse_value("[1, 2")
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_overrides(["materials.soft.E"])


def test_overrides_change_the_model():
    base = load_scenario(PLATE)
    sc = load_scenario(PLATE, ["materials.soft.E=1.2e5", "bodies[0].mesh=[4,4]",
                               "dynamics.newton=modified", "dynamics.rho_inf=0.9"])
    assert base.materials["soft"].E == 1.0e5 and sc.materials["soft"].E == 1.2e5
    assert sc.dynamics["newton"] == "modified" and sc.dynamics["rho_inf"] == 0.9
    # 5 x 5 nodes x 4 kinds (r, r_x, r_y, r_xy) x 3 components
    assert build_model(sc).ndof == 300 and build_model(base).ndof == 108
    # a mapping works too (values as they are) and the file data are not modified
    sc2 = load_scenario(PLATE, {"bodies[0].thickness": 0.02})
    assert sc2.bodies[0]["params"]["thickness"] == 0.02
    assert load_scenario(PLATE).bodies[0]["params"]["thickness"] == 0.01


def test_apply_overrides_copies():
    data = {"a": {"b": [1, 2]}, "l": [{"x": 1}]}
    new = apply_overrides(data, ["a.b=[3]", "l[0].x=2", "c.d=1"])
    assert data == {"a": {"b": [1, 2]}, "l": [{"x": 1}]}
    assert new == {"a": {"b": [3]}, "l": [{"x": 2}], "c": {"d": 1}}


@pytest.mark.parametrize("override, key, msg", [
    ("materials.soft.E=soft", "materials.soft.E", "must be a number"),
    ("materials.soft.EE=1.0", "materials.soft.EE", "unknown key"),
    ("dynamics.h=-1", "dynamics.h", "must be positive"),
    ("bodies[0].mesh=[0, 2]", "bodies[0].mesh", "element"),
    ("bodies[3].mesh=[2, 2]", "bodies[3]", "index out of range"),
    ("nosuchtable.x=1", "nosuchtable", "unknown key"),
    ("materials.soft.E[0]=1", "materials.soft.E[0]", "not an array"),
])
def test_override_errors_name_the_key(override, key, msg):
    with pytest.raises(ScenarioError, match=msg) as e:
        load_scenario(PLATE, [override])
    assert e.value.key == key
    assert "override" in str(e.value)


def test_set_on_every_command():
    r = CliRunner()
    res = r.invoke(main, ["check", PLATE, "--set", "bodies[0].mesh=[4,4]"])
    assert res.exit_code == 0, res.output
    assert "300 coordinates" in res.output
    res = r.invoke(main, ["check", PLATE, "--set", "materials.soft.E=soft"])
    assert res.exit_code == 2
    assert "materials.soft.E" in res.output and "must be a number" in res.output
    for cmd in ("modes", "static", "run", "sweep"):
        assert "--set" in r.invoke(main, [cmd, "--help"]).output
    # linear modes: omega ~ sqrt(E), so 4 E doubles every frequency
    f = []
    for E in ("", "--set=materials.soft.E=" + repr(4 * load_scenario(SQ).materials["soft"].E)):
        res = r.invoke(main, ["modes", SQ, "--n", "3", "--json"] + ([E] if E else []))
        assert res.exit_code == 0, res.output
        f.append(np.array(json.loads(res.output)["omega_rad_s"]))
    np.testing.assert_allclose(f[1], 2 * f[0], rtol=1e-9)
