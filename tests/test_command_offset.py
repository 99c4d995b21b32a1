"""A valve's command offset (``pc_offset``): the model, the plant file, and a leak the record
begins with, found by the baseline self-calibration instead of being mistaken for hA and Cv."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rcatool.engine.api import diagnose
from rcatool.model.plant import default_plant, load_plant, plant_to_toml
from rcatool.model.simulate import FaultSpec, Scenario, simulate


def test_an_offset_is_a_leak_present_from_the_start():
    """m X'' + mu X' + k X = Aa (pc + pc_offset): a plant with pc_offset = -80 kPa gives the
    readings of the nominal plant with a -80 kPa pneumatic leak active since before t = 0."""
    scen = Scenario(duration=120.0, noise=0.0, excitation="steps", seed=3)
    plant = default_plant()
    off = plant.replace_valve(dataclasses.replace(plant.valve("utility"), pc_offset=-80e3))
    leak = dataclasses.replace(scen, faults=(FaultSpec("utility", "pneumatic_leak", -1.0, -80e3),))
    a = simulate(scen, off)
    b = simulate(leak, plant)
    np.testing.assert_allclose(a.log[["Tp", "Tu"]].to_numpy(), b.log[["Tp", "Tu"]].to_numpy(),
                               rtol=0, atol=1e-12)
    v = off.valve("utility")
    assert v.travel_nominal == pytest.approx(v.Aa * (v.pc_nominal - 80e3) / v.k)


def test_the_plant_file_reads_and_writes_the_offset(tmp_path):
    plant = default_plant()
    off = plant.replace_valve(dataclasses.replace(plant.valve("process"), pc_offset=12.5e3))
    text = plant_to_toml(off)
    assert "pc_offset" in text and "Pa" in text
    path = tmp_path / "plant.toml"
    path.write_text(text)
    assert load_plant(path).valve("process").pc_offset == 12.5e3
    assert load_plant(path).valve("utility").pc_offset == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 4])
def test_a_leak_the_record_begins_with_is_calibrated_as_an_offset(seed):
    """The utility valve leaks -150 kPa from the start; the process spring fails (-1800 N/m) at
    1200 s. The baseline calibration finds the offset (not hA +17 %, Cv +17 %, as without the
    offset in the model), warns about it, and the spring fault is sized against that valve."""
    faults = (FaultSpec("utility", "pneumatic_leak", -1.0, -150e3),
              FaultSpec("process", "spring_stiffness", 1200.0, -1800.0))
    scen = Scenario(duration=1800.0, noise=0.02, excitation="steps", seed=seed, faults=faults)
    d = diagnose(simulate(scen).log)
    rep = d.to_report()
    cal = {p["name"]: p for p in rep["calibration"]["parameters"]}
    off = cal["pc_offset_utility"]
    assert off["status"] == "fitted" and "pc_offset_utility" in rep["calibration"]["applied"]
    assert off["value"] == pytest.approx(-150e3, abs=max(3 * off["std"], 3e3))
    assert abs(cal["hA"]["value"] / cal["hA"]["nominal"] - 1) < 0.03
    assert any("utility valve acts as if its command were" in w
               for w in rep["calibration"]["drift_warnings"])
    spring = d.valve("process")
    assert spring.status == "faulty" and spring.root_cause.cause == "spring_stiffness"
    assert spring.root_cause.estimated_change == pytest.approx(-1800.0, rel=0.02)
    assert d.valve("utility").status == "healthy"
    assert [e.valve for e in d.episodes] == ["process"]
