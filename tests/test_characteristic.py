"""Valve characteristic (model notes §7): flow from travel, local gain, plant-file keys.

Expected values are hand-derived from the model notes' formula
``F = Cv sqrt(dP/sg) X_full f(x)``, ``x = clip(X / X_full, 0, 1)``,
``X_full = Aa pc_max / k``, with f = x, R^(x-1), sqrt(x); not outputs of the code.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner
from numpy.testing import assert_allclose

from rcatool.cli import cli
from rcatool.errors import ConfigError
from rcatool.model.actuator import (flow_gain, relative_gain, travel_flow, valve_flow,
                                    valve_flow_slope)
from rcatool.model.check import check_plant
from rcatool.model.plant import (CHARACTERISTICS, default_plant, plant_from_table,
                                 plant_to_toml)
from rcatool.model.simulate import Scenario, simulate

PLANT = default_plant()
F_FORMULA = {"linear": lambda x, R: x, "equal_percentage": lambda x, R: R ** (x - 1.0),
             "quick_opening": lambda x, R: math.sqrt(x)}


def _with(valve_name: str, **kw):
    return PLANT.replace_valve(dataclasses.replace(PLANT.valve(valve_name), **kw))


def test_full_travel_puts_the_nominal_command_at_half_travel():
    # X_full = Aa pc_max / k = 0.029 * 2.4e6 / 6089 (process), 0.029 * 2e6 / 6089 (utility)
    v1, v2 = PLANT.valves
    assert v1.travel_full == pytest.approx(0.029 * 2.4e6 / 6089.0, rel=1e-15)
    assert v2.travel_full == pytest.approx(0.029 * 2.0e6 / 6089.0, rel=1e-15)
    for v in PLANT.valves:
        assert v.travel_nominal / v.travel_full == pytest.approx(0.5, rel=1e-15)


@pytest.mark.parametrize("char", CHARACTERISTICS)
@pytest.mark.parametrize("x", [0.25, 0.5, 1.0])
def test_steady_flow_of_each_characteristic_matches_the_formula(char, x):
    """Simulated steady flow at the command putting the stem at travel fraction x."""
    R = 30.0
    plant = _with("utility", characteristic=char, rangeability=R)
    v = plant.valve("utility")
    want = v.Cv * math.sqrt(v.dP / v.sg) * v.travel_full * F_FORMULA[char](x, R)
    pc = x * v.pc_max                       # X = Aa pc / k = x X_full at steady state
    n = 11
    sim = simulate(Scenario(duration=1.0), plant,
                   commands=np.column_stack([np.full(n, 1.2e6), np.full(n, pc)]))
    assert_allclose(sim.truth.Fu.to_numpy(), want, rtol=1e-12)
    assert_allclose(valve_flow(x * v.travel_full, v), want, rtol=1e-13)


def test_flow_is_clipped_to_the_travel_range_for_nonlinear_characteristics():
    v = dataclasses.replace(PLANT.valve("process"), characteristic="equal_percentage",
                            rangeability=50.0)
    g, Xf = flow_gain(v), v.travel_full
    assert_allclose(valve_flow(np.array([-1.0, 0.0, Xf, 2 * Xf]), v),
                    [g * Xf / 50.0, g * Xf / 50.0, g * Xf, g * Xf], rtol=1e-14)
    q = dataclasses.replace(v, characteristic="quick_opening")
    assert_allclose(valve_flow(np.array([-1.0, 0.0, 0.25 * Xf, 3 * Xf]), q),
                    [0.0, 0.0, 0.5 * g * Xf, g * Xf], rtol=1e-14)
    # the linear valve is the paper's F = Cv sqrt(dP/sg) X, without a clip
    lin = PLANT.valve("process")
    assert valve_flow(2 * Xf, lin) == flow_gain(lin) * (2 * Xf)


def test_linear_flow_is_bit_identical_to_the_papers_formula():
    rng = np.random.default_rng(3)
    X = rng.uniform(-2.0, 15.0, 1000)
    for v in PLANT.valves:
        g = v.Cv * math.sqrt(v.dP / v.sg)
        assert np.array_equal(valve_flow(X, v), g * X)
        assert all(travel_flow(x, g, v.travel_full, 0, v.rangeability) == g * x for x in X[:50])
        assert v.flow_nominal == v.flow_gain * v.travel_nominal


@pytest.mark.parametrize("char, R, x, want", [
    ("linear", 50.0, 0.5, 1.0),
    ("equal_percentage", 50.0, 0.5, 0.5 * math.log(50.0)),   # model notes §7: ~2x for R = 50
    ("equal_percentage", 30.0, 0.3, 0.3 * math.log(30.0)),
    ("quick_opening", 50.0, 0.7, 0.5),
])
def test_relative_gain(char, R, x, want):
    v = dataclasses.replace(PLANT.valve("utility"), characteristic=char, rangeability=R)
    assert relative_gain(v, x * v.travel_full) == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("char", CHARACTERISTICS)
def test_local_gain_is_the_derivative_of_the_flow(char):
    v = dataclasses.replace(PLANT.valve("process"), characteristic=char, rangeability=40.0)
    X = np.array([0.2, 0.45, 0.8]) * v.travel_full
    d = 1e-6 * v.travel_full
    numeric = (valve_flow(X + d, v) - valve_flow(X - d, v)) / (2 * d)
    assert_allclose(valve_flow_slope(X, v), numeric, rtol=1e-7)


def test_nominal_flow_through_the_characteristic():
    lin = PLANT.valve("utility")
    eq = dataclasses.replace(lin, characteristic="equal_percentage", rangeability=50.0)
    qo = dataclasses.replace(lin, characteristic="quick_opening")
    # x = 0.5: linear g X_full / 2, equal percentage g X_full 50^-0.5, quick g X_full sqrt(0.5)
    assert eq.flow_nominal == pytest.approx(lin.flow_nominal * 2 / math.sqrt(50.0), rel=1e-13)
    assert qo.flow_nominal == pytest.approx(lin.flow_nominal * 2 * math.sqrt(0.5), rel=1e-13)


def test_plant_check_reports_the_local_gain():
    plant = _with("utility", characteristic="equal_percentage", rangeability=50.0)
    chk = check_plant(plant).to_dict()
    a = chk["actuators"]["utility"]
    assert a["characteristic"] == "equal_percentage"
    assert a["travel_fraction"] == pytest.approx(0.5)
    assert a["relative_gain"] == pytest.approx(0.5 * math.log(50.0), rel=1e-12)
    # dF/dX = g ln R R^(x-1) against the linear g
    assert a["slope_vs_linear"] == pytest.approx(math.log(50.0) / math.sqrt(50.0), rel=1e-12)
    assert chk["actuators"]["process"]["relative_gain"] == pytest.approx(1.0)
    assert chk["actuator_left_invertible"] == {"process": True, "utility": True}


# --------------------------------------------------------------------------- plant file

def test_characteristic_keys_round_trip():
    plant = _with("utility", characteristic="quick_opening", rangeability=35.5,
                  coulomb_friction=120.0, static_friction=180.0)
    text = plant_to_toml(plant)
    assert 'characteristic = "quick_opening"' in text
    assert any(line.startswith("rangeability = 35.5") and "[-]" in line for line in text.splitlines())
    assert any(line.startswith("coulomb_friction = 120.0") and "[N]" in line
               for line in text.splitlines())
    back = plant_from_table(tomllib.loads(text))
    assert back == plant and plant_to_toml(back) == text


def test_static_friction_defaults_to_coulomb_friction():
    plant = plant_from_table({"valves": {"process": {"coulomb_friction": 75}}})
    v = plant.valve("process")
    assert (v.coulomb_friction, v.static_friction) == (75.0, 75.0)
    assert dataclasses.replace(PLANT.valve("process"), coulomb_friction=5.0,
                               static_friction=None).static_friction == 5.0
    assert PLANT.valve("utility").static_friction == 0.0


@pytest.mark.parametrize("table, pattern", [
    ({"characteristic": "equal_percent"},
     r"valves\.utility\.characteristic = 'equal_percent' \(did you mean 'equal_percentage'\?\): "
     r"expected one of 'linear', 'equal_percentage', 'quick_opening'"),
    ({"characteristic": 2}, r"valves\.utility\.characteristic = 2: expected a string"),
    ({"rangeability": 1.0}, r"valves\.utility\.rangeability = 1\.0: must be > 1"),
    ({"rangeability": 0.5}, r"rangeability = 0\.5: must be > 1"),
    ({"rangeability": "big"}, r"valves\.utility\.rangeability = 'big': expected a number"),
    ({"coulomb_friction": -1.0}, r"valves\.utility\.coulomb_friction = -1\.0: must be >= 0 \[N\]"),
    ({"coulomb_friction": 100.0, "static_friction": 50.0},
     r"valves\.utility\.static_friction = 50\.0: must be >= coulomb_friction = 100\.0 \[N\]"),
    ({"coulomb_frictoin": 1.0}, r"unknown key 'coulomb_frictoin' \(did you mean 'coulomb_friction'\?\)"),
])
def test_bad_valve_keys_are_refused(table, pattern):
    with pytest.raises(ConfigError, match=pattern):
        plant_from_table({"valves": {"utility": table}})


@pytest.mark.parametrize("body, message", [
    ('characteristic = "parabolic"', "characteristic = 'parabolic'"),
    ("rangeability = 1.0", "rangeability = 1.0: must be > 1"),
    ("coulomb_friction = 100.0\nstatic_friction = 20.0",
     "static_friction = 20.0: must be >= coulomb_friction = 100.0"),
])
@pytest.mark.parametrize("command", [["plant", "show"], ["plant", "check"]])
def test_bad_plant_file_exits_2_with_a_message(tmp_path, body, message, command):
    f = tmp_path / "bad.toml"
    f.write_text(f"[valves.process]\n{body}\n", encoding="utf-8")
    res = CliRunner().invoke(cli, [*command, "--plant", str(f)])
    assert res.exit_code == 2, res.output
    assert isinstance(res.exception, SystemExit)
    assert "Traceback" not in res.output
    assert "bad.toml" in res.output and "valves.process." in res.output and message in res.output
