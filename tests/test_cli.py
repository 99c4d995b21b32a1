"""Command-line interface: plant show / check, simulate, error handling, help texts."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import click
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from numpy.testing import assert_allclose

from rcatool.cli import cli
from rcatool.model.plant import default_plant, plant_to_toml

from reference import max_temperature_error, reference_solution


@pytest.fixture
def runner():
    return CliRunner()


def invoke(runner, args, code=0):
    result = runner.invoke(cli, args)
    assert result.exit_code == code, (result.output, result.exception)
    if code == 0:
        assert result.exception is None
    else:
        # a clean exit with a message, never an unhandled exception / traceback
        assert isinstance(result.exception, SystemExit), result.exception
        assert "Traceback" not in result.output
    return result


# =========================================================================== plant show

def test_plant_show_round_trips_through_plant_option(runner, tmp_path):
    out = invoke(runner, ["plant", "show"]).stdout
    assert out == plant_to_toml(default_plant())
    f = tmp_path / "shown.toml"
    f.write_text(out, encoding="utf-8")
    assert invoke(runner, ["plant", "show", "--plant", str(f)]).stdout == out


def test_plant_show_applies_a_partial_file(runner, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[valves.utility]\nk = 7000.5\n", encoding="utf-8")
    out = invoke(runner, ["plant", "show", "--plant", str(f)]).stdout
    util = out.split("[valves.utility]")[1]
    assert re.search(r"^k = 7000\.5 ", util, re.M)
    assert re.search(r"^k = 6089\.0 ", out.split("[valves.utility]")[0], re.M)
    g = tmp_path / "again.toml"
    g.write_text(out, encoding="utf-8")
    assert invoke(runner, ["plant", "show", "--plant", str(g)]).stdout == out


# =========================================================================== plant check

def test_plant_check_text(runner):
    out = invoke(runner, ["plant", "check"]).stdout
    assert "relative degrees: r1 = 1, r2 = 1" in out
    # condition number of D = diag((Tpi-Tp)/Vp, (Tui-Tu)/Vu) at the model notes' steady state
    d1 = (76.0 - 24.81196) / 2.685e-5
    d2 = (15.6 - 20.65815) / 1.141e-4
    m = re.search(r"condition number of D: ([0-9.eE+-]+)", out)
    assert m and float(m.group(1)) == pytest.approx(abs(d1 / d2), rel=1e-3)
    assert "process subsystem left-invertible: yes" in out
    assert "process valve left-invertible: yes" in out
    assert "utility valve left-invertible: yes" in out
    assert "the cascade valve -> process is left-invertible: yes" in out
    for name in ("process", "utility"):
        line = next(ln for ln in out.splitlines() if f"{name} valve poles:" in ln)
        assert "-4.08" in line and "-745.9" in line
    assert re.search(r"process poles: -2\.56\d*, -0\.32\d* 1/s", out)
    # stem friction is invisible under a constant command, on both valves
    for name in ("process", "utility"):
        section = out.split(f"{name} valve, constant command:")[1].split("moving command")[0]
        assert "stem_friction: no effect" in section
        moving = out.split(f"{name} valve, moving command")[1].split("constant command")[0]
        assert "stem_friction: no effect" not in moving
        assert "stem_friction vs pressure_drop: distinguishable" in moving


def test_plant_check_json(runner):
    data = json.loads(invoke(runner, ["plant", "check", "--json"]).stdout)
    assert data["relative_degrees"] == [1, 1]
    assert data["process_left_invertible"] is True
    assert data["actuator_left_invertible"] == {"process": True, "utility": True}
    op = data["operating_point"]
    assert round(op["Tp_degC"], 5) == 24.81196 and round(op["Tu_degC"], 5) == 20.65815
    assert round(op["X1"], 5) == 5.71522 and round(op["X2"], 5) == 4.76269
    for poles in data["valve_poles"].values():
        assert_allclose(poles, [-4.08, -745.9], rtol=1e-3)
    D = np.array(data["decoupling_matrix"])
    assert data["decoupling_condition"] == pytest.approx(np.linalg.cond(D))
    vis = data["distinguishability"]["process"]["constant"]["visible"]
    assert vis["stem_friction"] is False and vis["pressure_drop"] is True


def test_plant_check_reflects_the_plant_file(runner, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[valves.process]\nmu = 3000.0\n", encoding="utf-8")
    data = json.loads(invoke(runner, ["plant", "check", "--json", "--plant", str(f)]).stdout)
    disc = math.sqrt(3000.0 ** 2 - 4 * 2.0 * 6089.0)
    assert_allclose(data["valve_poles"]["process"], [(-3000 + disc) / 4, (-3000 - disc) / 4],
                    rtol=1e-9)
    assert_allclose(data["valve_poles"]["utility"], [-4.08, -745.9], rtol=1e-3)


# =========================================================================== simulate

def test_simulate_case_a_matches_independent_solution(runner, tmp_path):
    """The issue's "Done when": the written log matches an independent solution to 1e-3 degC."""
    out = tmp_path / "a.parquet"
    res = invoke(runner, ["simulate", "--scenario", "case-a", "--output", str(out)])
    assert "wrote" in res.stderr and "2 fault(s)" in res.stderr
    log = pd.read_parquet(out)
    assert list(log.columns) == ["time", "Tp", "Tu", "pc1", "pc2"]
    assert len(log) == 1201 and log.time.iloc[-1] == pytest.approx(120.0)
    truth = json.loads((tmp_path / "a.truth.json").read_text(encoding="utf-8"))
    assert {(f["valve"], f["cause"], f["t0_s"], f["change"]) for f in truth["faults"]} == {
        ("process", "pressure_drop", 80.0, 50e3), ("utility", "spring_stiffness", 60.0, 1000.0)}
    assert (tmp_path / "a.truth.parquet").exists()

    # the reference is built from the scenario as documented, not from the truth file
    from rcatool.model.simulate import FaultSpec
    faults = (FaultSpec("process", "pressure_drop", 80.0, 50e3),
              FaultSpec("utility", "spring_stiffness", 60.0, 1000.0))
    ref = reference_solution(default_plant(), faults, log[["pc1", "pc2"]].to_numpy(), 0.1)
    assert (log.pc1 == 1.2e6).all() and (log.pc2 == 1.0e6).all()
    err = max_temperature_error(log, ref)
    assert err < 1e-3
    assert err < 1e-6  # and in fact to the simulator's own specification


def test_simulate_with_options(runner, tmp_path):
    out = tmp_path / "b.csv.gz"
    invoke(runner, ["simulate", "--duration", "30", "--fault", "process:pneumatic_leak:10:-1e5",
                    "--fault", "utility:spring_stiffness:5:500:10", "--noise", "0.05",
                    "--noise-kind", "white", "--excitation", "prbs", "--excitation-amp", "0.05",
                    "--excitation-period", "2", "--seed", "3", "--timestamps", "datetime",
                    "--start", "2026-01-02T03:04:05Z", "-o", str(out)])
    log = pd.read_csv(out)
    assert list(log.columns) == ["time", "Tp", "Tu", "pc1", "pc2"]
    assert len(log) == 301
    assert log.time[0] == "2026-01-02T03:04:05+00:00"
    assert log.time[1] == "2026-01-02T03:04:05.100000+00:00"
    u = log.pc1 / 1.2e6 - 1
    assert_allclose(np.unique(u.round(12)), [-0.05, 0.0, 0.05], atol=1e-9)
    truth = json.loads((tmp_path / "b.truth.json").read_text(encoding="utf-8"))
    assert truth["timestamps"] == "datetime" and truth["start"] == "2026-01-02T03:04:05Z"
    assert [(f["cause"], f["t0_s"], f["change"], f["ramp_s"]) for f in truth["faults"]] == [
        ("pneumatic_leak", 10.0, -1e5, 0.0), ("spring_stiffness", 5.0, 500.0, 10.0)]
    assert truth["scenario"]["noise"] == 0.05 and truth["scenario"]["seed"] == 3
    tp = pd.read_parquet(tmp_path / "b.truth.parquet")
    noise = log.Tp.to_numpy() - tp.Tp_sensor.to_numpy()
    assert 0.03 < noise.std() < 0.07
    # the leak (-0.1 MPa from 10 s) lowers the process flow relative to its command by
    # about dpc / pc = -8 %
    rel = tp.Fp.to_numpy() / (4.17e-6 * log.pc1.to_numpy() / 1.2e6)
    t = tp.time.to_numpy()
    assert np.median(rel[t < 10]) == pytest.approx(1.0, abs=0.01)
    assert np.median(rel[t > 15]) == pytest.approx(1 - 1e5 / 1.2e6, abs=0.01)


def test_simulate_preset_with_extra_fault_and_plant(runner, tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[process]\nTpi = 70.0\n", encoding="utf-8")
    out = tmp_path / "c.parquet"
    invoke(runner, ["simulate", "--scenario", "healthy", "--duration", "5", "--noise", "0",
                    "--fault", "process:stem_friction:1:100", "--plant", str(f), "-o", str(out)])
    truth = json.loads((tmp_path / "c.truth.json").read_text(encoding="utf-8"))
    assert truth["plant"]["process"]["Tpi"] == 70.0
    assert [f["cause"] for f in truth["faults"]] == ["stem_friction"]
    assert len(pd.read_parquet(out)) == 51


# =========================================================================== errors

BAD_PLANT = "[process]\nhAA = 214.8\n"


@pytest.mark.parametrize("args, pattern", [
    (["simulate", "--fault", "process:pressure_drop:80", "-o", "{tmp}/x.parquet"],
     r"--fault 'process:pressure_drop:80': expected VALVE:CAUSE:T0:CHANGE"),
    (["simulate", "--fault", "process:pressure_drop:soon:1", "-o", "{tmp}/x.parquet"],
     r"must be numbers"),
    (["simulate", "--fault", "process:leak:80:1", "-o", "{tmp}/x.parquet"],
     r"unknown cause 'leak'; expected one of stem_friction"),
    (["simulate", "--fault", "pump:pressure_drop:80:1", "-o", "{tmp}/x.parquet"],
     r"fault valve 'pump'"),
    (["simulate", "--plant", "{tmp}/bad.toml", "-o", "{tmp}/x.parquet"],
     r"bad\.toml: \[process\]: unknown key 'hAA' \(did you mean 'hA'\?\)"),
    (["plant", "show", "--plant", "{tmp}/bad.toml"], r"unknown key 'hAA'"),
    (["plant", "check", "--plant", "{tmp}/bad.toml"], r"unknown key 'hAA'"),
    (["plant", "show", "--plant", "{tmp}/missing.toml"], r"missing\.toml: cannot read plant"),
    (["simulate", "--duration", "5", "-o", "{tmp}/x.xlsx"], r"unknown output format"),
    (["simulate", "--duration", "-5", "-o", "{tmp}/x.csv"], r"duration = -5\.0: must be > 0"),
    (["simulate", "--excitation-amp", "1.5", "-o", "{tmp}/x.csv"], r"excitation_amp"),
    (["simulate", "--excitation", "chirp", "-o", "{tmp}/x.csv"], r"Invalid value for "
                                                                 r"'--excitation'"),
    (["simulate", "--duration", "ten", "-o", "{tmp}/x.csv"], r"'ten' is not a valid float"),
    (["simulate"], r"Missing option '--output'"),
    (["plant", "frobnicate"], r"No such command 'frobnicate'"),
])
def test_bad_arguments_exit_2_with_a_message(runner, tmp_path, args, pattern):
    (tmp_path / "bad.toml").write_text(BAD_PLANT, encoding="utf-8")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    result = invoke(runner, args, code=2)
    assert re.search(pattern, result.output), result.output
    assert not (tmp_path / "x.xlsx").exists() and not (tmp_path / "x.parquet").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.toml"]  # nothing half-written


def test_library_errors_are_one_line(runner, tmp_path):
    result = invoke(runner, ["simulate", "--fault", "process:leak:1:1", "-o",
                             str(tmp_path / "x.csv")], code=2)
    assert result.stdout == ""
    assert result.stderr.startswith("rcatool: error: ") and result.stderr.count("\n") == 1


# =========================================================================== entry points

def test_python_dash_m_help():
    proc = subprocess.run([sys.executable, "-m", "rcatool", "--help"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Usage:" in proc.stdout
    for cmd in ("plant", "simulate"):
        assert cmd in proc.stdout
    assert "Traceback" not in proc.stderr


def test_version(runner):
    from rcatool.version import __version__
    assert __version__ in invoke(runner, ["--version"]).output


def _walk(cmd: click.Command, path: tuple[str, ...] = ()):
    yield path, cmd
    if isinstance(cmd, click.Group):
        for name, sub in sorted(cmd.commands.items()):
            yield from _walk(sub, path + (name,))


def test_every_command_has_help(runner):
    """META-TEST: every command and subcommand, recursively, documents itself and its options."""
    seen = []
    for path, cmd in _walk(cli):
        seen.append(" ".join(path))
        assert cmd.help and cmd.help.strip(), f"command {' '.join(path) or 'rcatool'!r} has no help"
        assert cmd.get_short_help_str().strip()
        for param in cmd.params:
            if isinstance(param, click.Option):
                assert param.help and param.help.strip(), (path, param.name)
        for flag in ("--help", "-h"):
            result = invoke(runner, [*path, flag])
            assert "Usage:" in result.output
            first = cmd.help.strip().splitlines()[0]
            assert first[:40] in " ".join(result.output.split())
    assert {"", "plant", "plant show", "plant check", "simulate"} <= set(seen)
