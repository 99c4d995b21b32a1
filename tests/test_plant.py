"""Plant configuration: embedded defaults vs the model notes, TOML round trip, errors.

Expected numbers are the model notes' (/work/shared/docs/model.md §1-2), not
outputs of the code under test.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from rcatool.errors import ConfigError
from rcatool.model.plant import (PROCESS_KEYS, VALVE_KEYS, VALVE_NAMES, Plant, default_plant,
                           load_plant, plant_from_table, plant_to_table, plant_to_toml)
from rcatool.model.process import steady_state


def sig(x: float, digits: int = 5) -> float:
    """x rounded to ``digits`` significant digits."""
    return float(f"{x:.{digits - 1}e}")


# --------------------------------------------------------------------------- defaults

def test_default_process_constants_match_model_notes():
    p = default_plant().process
    assert (p.hA, p.Vp, p.Vu) == (214.8, 2.685e-5, 1.141e-4)
    assert (p.rho_p, p.rho_u, p.cp_p, p.cp_u) == (1000.0, 1000.0, 4180.0, 4180.0)
    assert (p.Tpi, p.Tui) == (76.0, 15.6)
    assert p.sensor_tau == 0.0
    # derived rates, model notes §1: a = 1.91388, b = 0.450373 1/s
    assert sig(p.a, 6) == 1.91388
    assert sig(p.b, 6) == 0.450373


def test_default_valves_match_model_notes():
    plant = default_plant()
    assert tuple(v.name for v in plant.valves) == VALVE_NAMES == ("process", "utility")
    v1, v2 = plant.valves
    for v in (v1, v2):
        assert (v.m, v.Aa, v.mu, v.k, v.sg) == (2.0, 0.029, 1500.0, 6089.0, 1.0)
        assert v.pc_min < v.pc_nominal < v.pc_max
    assert (v1.pc_nominal, v1.dP) == (1.2e6, 60e3)
    assert (v2.pc_nominal, v2.dP) == (1.0e6, 0.6e6)
    # Cv to the digits printed in the model notes §2 (6 significant)
    assert sig(v1.Cv, 6) == 2.97870e-9
    assert sig(v2.Cv, 6) == 1.14389e-8
    # nominal flows at steady state X = Aa pc / k
    assert_allclose(v1.flow_nominal, 4.17e-6, rtol=1e-12)
    assert_allclose(v2.flow_nominal, 4.22e-5, rtol=1e-12)
    assert_allclose(v1.flow_gain, v1.Cv * math.sqrt(60e3), rtol=1e-15)
    assert (v1.command_column, v2.command_column) == ("pc1", "pc2")
    assert plant.valve("utility") is v2
    with pytest.raises(ConfigError, match=r"unknown valve 'steam'.*process, utility"):
        plant.valve("steam")


def test_nominal_steady_state_matches_model_notes():
    plant = default_plant()
    v1, v2 = plant.valves
    # model notes §2: X1 = 5.71522, X2 = 4.76269, Tp = 24.81196, Tu = 20.65815 degC
    assert round(v1.travel_nominal, 5) == 5.71522
    assert round(v2.travel_nominal, 5) == 4.76269
    Tp, Tu = steady_state(v1.flow_nominal, v2.flow_nominal, plant.process)
    assert round(Tp, 5) == 24.81196
    assert round(Tu, 5) == 20.65815


# --------------------------------------------------------------------------- round trip

def _modified_plant() -> Plant:
    base = default_plant()
    proc = dataclasses.replace(base.process, hA=1.0 / 3.0 * 600, Tpi=80.125, Tui=0.1 + 0.2,
                               sensor_tau=1.5, Vp=3.3e-5)
    util = dataclasses.replace(base.valve("utility"), k=7000.123456789, dP=5.5e5, mu=0.0,
                               Cv=1.2345678901234567e-8, pc_min=1e5)
    return dataclasses.replace(base.replace_valve(util), name='pilot "B" \u2014 r\u00e9acteur',
                               process=proc,
                               calibration={"source": "rcatool calibrate", "rmse_degC": 0.0123,
                                            "window_s": [10.0, 250.5],
                                            "fit": {"k": 6100.5, "n": 3}})


@pytest.mark.parametrize("plant", [default_plant(), _modified_plant()], ids=["default", "modified"])
def test_toml_round_trip(plant):
    text = plant_to_toml(plant)
    back = plant_from_table(tomllib.loads(text))
    assert back == plant
    assert plant_to_toml(back) == text
    assert back.config_sha256 == plant.config_sha256


def test_toml_lists_every_key_with_its_unit():
    text = plant_to_toml(default_plant())
    for key, (unit, _) in PROCESS_KEYS.items():
        assert any(line.startswith(f"{key} = ") and f"[{unit}]" in line
                   for line in text.splitlines()), key
    assert text.count("[valves.") == 2
    for key in VALVE_KEYS:
        assert sum(line.startswith(f"{key} = ") for line in text.splitlines()) == 2, key


def test_config_hash_changes_with_any_value():
    base = default_plant()
    other = base.replace_valve(dataclasses.replace(base.valve("process"), k=6090.0))
    assert base.config_sha256 == default_plant().config_sha256
    assert base.config_sha256 != other.config_sha256
    assert len(base.config_sha256) == 64


def test_plant_to_table_layout():
    table = plant_to_table(default_plant())
    assert set(table) == {"name", "process", "valves"}
    assert set(table["process"]) == set(PROCESS_KEYS)
    assert set(table["valves"]) == set(VALVE_NAMES)
    assert set(table["valves"]["process"]) == set(VALVE_KEYS)


def test_toml_round_trip_escapes_strings_and_keys():
    """Control characters, quotes, backslashes and non-ASCII keys survive plant_to_toml."""
    nasty = 'tab\there "q" back\\slash\r\nnul\x00 us\x1f del\x7f \u00e9\u2014'
    plant = dataclasses.replace(default_plant(), name=nasty,
                                calibration={nasty: nasty, "r\u00e9glage": 1.0, "a.b c": [1, 2]})
    assert plant_from_table(tomllib.loads(plant_to_toml(plant))) == plant


@settings(max_examples=40, deadline=None, database=None)
@given(hA=st.floats(1e-3, 1e6), k=st.floats(1.0, 1e6), mu=st.floats(0.0, 1e5),
       Tpi=st.floats(-50, 300), name=st.text(min_size=1, max_size=20).filter(str.strip))
def test_toml_round_trip_property(hA, k, mu, Tpi, name):
    base = default_plant()
    if Tpi == base.process.Tui:
        Tpi += 1.0
    plant = dataclasses.replace(
        base.replace_valve(dataclasses.replace(base.valve("process"), k=k, mu=mu)),
        name=name, process=dataclasses.replace(base.process, hA=hA, Tpi=Tpi))
    assert plant_from_table(tomllib.loads(plant_to_toml(plant))) == plant


# --------------------------------------------------------------------------- load_plant

def test_load_plant_none_is_default():
    assert load_plant(None) == default_plant()


def test_load_plant_partial_file_overrides_only_given_keys(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('name = "site-7"\n[process]\nhA = 200.0\nTui = 12\n'
                 '[valves.utility]\ndP = 5e5\n', encoding="utf-8")
    got = load_plant(f)
    base = default_plant()
    want = dataclasses.replace(
        base.replace_valve(dataclasses.replace(base.valve("utility"), dP=5e5)),
        name="site-7", process=dataclasses.replace(base.process, hA=200.0, Tui=12.0))
    assert got == want
    assert got.valve("process") == base.valve("process")
    assert isinstance(got.process.Tui, float)  # TOML integer accepted as a number


def test_load_plant_reads_back_plant_show_output(tmp_path):
    plant = _modified_plant()
    f = tmp_path / "full.toml"
    f.write_text(plant_to_toml(plant), encoding="utf-8")
    assert load_plant(f) == plant


# --------------------------------------------------------------------------- errors

@pytest.mark.parametrize("table, pattern", [
    ({"process": {"Vp": 0.0}}, r"process\.Vp = 0\.0: must be > 0"),
    ({"process": {"Vu": -1e-4}}, r"process\.Vu = -0\.0001: must be > 0"),
    ({"process": {"hA": -5}}, r"process\.hA = -5\.0: must be > 0"),
    ({"process": {"rho_p": 0}}, r"process\.rho_p = 0\.0: must be > 0"),
    ({"valves": {"process": {"m": 0.0}}}, r"valves\.process\.m = 0\.0: must be > 0"),
    ({"valves": {"utility": {"m": -2}}}, r"valves\.utility\.m = -2\.0: must be > 0"),
    ({"valves": {"utility": {"k": 0}}}, r"valves\.utility\.k = 0\.0: must be > 0"),
    ({"valves": {"utility": {"mu": -1}}}, r"valves\.utility\.mu = -1\.0: must be >= 0"),
    ({"process": {"sensor_tau": -0.1}}, r"process\.sensor_tau = -0\.1: must be >= 0"),
    ({"process": {"Tpi": 20.0, "Tui": 20.0}}, r"Tpi = process\.Tui = 20\.0: the inlet "
                                                r"temperatures must differ"),
    ({"process": {"Tpi": 15.6}}, r"inlet temperatures must differ"),
    ({"process": {"hAA": 214.8}}, r"\[process\]: unknown key 'hAA' \(did you mean 'hA'\?\)"),
    ({"valves": {"proces": {"k": 1.0}}},
     r"\[valves\]: unknown key 'proces' \(did you mean 'process'\?\)"),
    ({"valves": {"utility": {"Cvv": 1.0}}}, r"\[valves\.utility\]: unknown key 'Cvv' \(did you "
                                            r"mean 'Cv'\?\)"),
    ({"proces": {}}, r"top level: unknown key 'proces' \(did you mean 'process'\?\)"),
    ({"process": {"zzz": 1.0}}, r"unknown key 'zzz'; allowed keys: hA, Vp"),
    ({"process": {"hA": "big"}}, r"process\.hA = 'big': expected a number"),
    ({"process": {"hA": True}}, r"process\.hA = True: expected a number"),
    ({"valves": {"process": {"dP": [1.0]}}}, r"valves\.process\.dP = \[1\.0\]: expected a number"),
    ({"process": {"hA": float("nan")}}, r"process\.hA = nan: expected a finite number"),
    ({"valves": {"process": {"pc_min": 2e6, "pc_max": 2e6}}},
     r"valves\.process\.pc_min = 2000000\.0, pc_max = 2000000\.0: expected pc_min < pc_max"),
    ({"valves": {"utility": {"pc_min": 3e6}}}, r"expected pc_min < pc_max"),
    ({"valves": {"utility": {"pc_nominal": 5e6, "pc_max": 4e6}}},
     r"valves\.utility\.pc_nominal = 5000000\.0: must lie within"),
    ({"process": 3}, r"\[process\] must be a table"),
    ({"valves": {"process": 1}}, r"\[valves\.process\] must be a table"),
    ({"name": ""}, r"name = '': expected a non-empty string"),
    ({"name": 7}, r"name = 7: expected a non-empty string"),
])
def test_config_errors(table, pattern):
    with pytest.raises(ConfigError, match=pattern):
        plant_from_table(table)


def test_config_error_is_a_value_error():
    with pytest.raises(ValueError):
        plant_from_table({"process": {"Vp": 0.0}})


def test_load_plant_errors_name_the_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[process]\nhAA = 1.0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.toml: \[process\]: unknown key 'hAA' "
                                          r"\(did you mean 'hA'\?\)"):
        load_plant(f)


def test_load_plant_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read plant file"):
        load_plant(tmp_path / "nope.toml")


def test_load_plant_directory(tmp_path):
    with pytest.raises(ConfigError, match=r"cannot read plant file"):
        load_plant(tmp_path)


def test_load_plant_invalid_toml(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("[process\nhA = 1\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"broken\.toml: not valid TOML"):
        load_plant(f)


def test_load_plant_not_utf8(tmp_path):
    f = tmp_path / "latin.toml"
    f.write_bytes(b'name = "r\xe9acteur"\n')
    with pytest.raises(ConfigError, match=r"latin\.toml: not a UTF-8 text file"):
        load_plant(f)
