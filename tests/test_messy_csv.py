"""The issue's "Done when": a newcomer's messy historian export diagnoses like the clean log.

A simulated case-(a)/case-(b)-like log (the presets' faults, with the step
excitation so that every cause is distinguishable and the verdict does not
hinge on a coin-flip between equivalent causes) is written once clean
(canonical columns, float seconds) and then as a historian would export it:

* other tag names (TI-101.PV, TI-102.PV, PV-101.OUT, PV-102.OUT) and an
  unrelated extra column, a ``Timestamp`` column of ISO timestamps with a
  +01:00 zone;
* Tp in degC, Tu in K (or degF), pc1 in kPa, pc2 in percent of a configured
  0 %/100 % pressure span;
* a few ``I/O Timeout`` cells in the temperature columns and a ~10 s gap;
* or the long layout ``tag,time,value,quality`` with a few bad-quality rows.

Each is diagnosed through the CLI (CliRunner) with a plant TOML ``[log]``
table and/or ``--map`` options, and must give the clean log's verdict
(status and cause per valve), with the repairs listed in the JSON report's
``data_quality.warnings``. Broken files exit 3 with a message naming the file
and the column/row to fix, never a traceback.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from rcatool.cli import cli
from rcatool.model.simulate import scenario_preset, simulate
from rcatool.engine.api import diagnose

TAGS = {"Tp": "TI-101.PV", "Tu": "TI-102.PV", "pc1": "PV-101.OUT", "pc2": "PV-102.OUT"}
SPAN2 = (20e3, 2.02e6)                    # pc2: Pa at 0 % and at 100 %
ZONE = "+01:00"
START_LOCAL = pd.Timestamp("2026-03-01 09:00:00")   # wall-clock time in ZONE
GAP = (100.0, 110.0)                      # samples strictly inside are removed
CASES = {"case-a": 0, "case-b": 1}        # preset -> seed
DURATION = 120.0


# --------------------------------------------------------------------------- helpers

def run(args, code=0):
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == code, (result.output, result.exception)
    if code:
        assert isinstance(result.exception, SystemExit), result.exception
        assert "Traceback" not in result.output
    return result


def verdict(report: dict) -> dict:
    return {v["valve"]: (v["status"], (v.get("root_cause") or {}).get("cause"))
            for v in report["valves"]}


#: Below this confidence the clean log's cause is itself a toss-up between
#: candidates the data cannot tell apart (the report says so); the messy
#: export must then name one of the clean report's leading candidates.
CONFIDENT = 0.8


def assert_same_verdict(rep: dict, clean: dict):
    assert {v: s for v, (s, _) in verdict(rep).items()} == \
        {v: s for v, (s, _) in verdict(clean).items()}, (verdict(rep), verdict(clean))
    for got, ref in zip(rep["valves"], clean["valves"]):
        rc, gc = ref.get("root_cause"), got.get("root_cause")
        if rc is None:
            assert gc is None
            continue
        if rc["confidence"] >= CONFIDENT:
            assert gc["cause"] == rc["cause"], (ref["valve"], gc, rc)
        else:
            lead = {rc["cause"], *(rc.get("ambiguous_with") or ())}
            lead |= {c["cause"] for c in ref["candidates"][:2]}
            assert gc["cause"] in lead, (ref["valve"], gc["cause"], lead)


def diagnose_json(path, *extra) -> dict:
    return json.loads(run(["diagnose", path, "--json", *extra]).stdout)


def iso_stamps(t: np.ndarray) -> list[str]:
    wall = START_LOCAL + pd.to_timedelta(np.round(t * 1000).astype(np.int64), unit="ms")
    return list(wall.strftime("%Y-%m-%dT%H:%M:%S.%f").str[:-3] + ZONE)


def to_unit(name: str, values: np.ndarray, unit: str) -> np.ndarray:
    if unit == "K":
        return values + 273.15
    if unit == "degF":
        return values * 9.0 / 5.0 + 32.0
    if unit == "kPa":
        return values / 1e3
    if unit == "%":
        return (values - SPAN2[0]) / (SPAN2[1] - SPAN2[0]) * 100.0
    return values


UNITS = {"Tp": "degC", "pc1": "kPa", "pc2": "%"}


def messy_wide(log: pd.DataFrame, tu_unit: str, seed: int = 7) -> pd.DataFrame:
    t = log["time"].to_numpy()
    units = {**UNITS, "Tu": tu_unit}
    out = pd.DataFrame({"Timestamp": iso_stamps(t)})
    for name in ("Tp", "Tu", "pc1", "pc2"):
        vals = to_unit(name, log[name].to_numpy(), units[name])
        out[TAGS[name]] = [f"{v:.7f}" for v in vals]
    out["FI-900.PV"] = "1.0"                       # a column nobody asked for
    keep = ~((t > GAP[0]) & (t < GAP[1]))
    rng = np.random.default_rng(seed)
    for name in ("Tp", "Tu"):
        rows = rng.choice(np.flatnonzero(keep & (t > 5)), 4, replace=False)
        out.loc[rows, TAGS[name]] = "I/O Timeout"
    return out[keep].reset_index(drop=True)


def messy_long(log: pd.DataFrame, tu_unit: str, seed: int = 11) -> pd.DataFrame:
    wide = messy_wide(log, tu_unit, seed)
    frames = []
    for name in ("Tp", "Tu", "pc1", "pc2"):
        tag = TAGS[name]
        frames.append(pd.DataFrame({"tag": tag, "time": wide["Timestamp"], "value": wide[tag],
                                    "quality": "Good"}))
    long = pd.concat(frames, ignore_index=True)      # sorted by tag, then time (PI export)
    rng = np.random.default_rng(seed)
    temp = np.flatnonzero(long["tag"].isin([TAGS["Tp"], TAGS["Tu"]]).to_numpy()
                          & (long["value"] != "I/O Timeout").to_numpy())
    long.loc[rng.choice(temp, 6, replace=False), "quality"] = "Bad"
    return long


def log_toml(tu_unit: str, *, mapping: bool, layout: str | None = None) -> str:
    text = "[log]\n"
    if layout:
        text += f'layout = "{layout}"\n'
    if mapping:
        if layout != "long":
            text += 'time_column = "Timestamp"\n'
        text += "[log.mapping]\n"
        text += "".join(f'{k} = "{v}"\n' for k, v in TAGS.items())
    text += f'[log.units]\nTu = "{tu_unit}"\npc1 = "kPa"\npc2 = "%"\n'
    text += f"[log.percent_span]\npc2 = [{SPAN2[0]!r}, {SPAN2[1]!r}]\n"
    return text


MAP_OPTS = [x for k, v in TAGS.items() for x in ("--map", f"{k}={v}")]


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """Per preset: (simulated log, clean CSV path, clean report)."""
    root = tmp_path_factory.mktemp("clean")
    out = {}
    for name, seed in CASES.items():
        sim = simulate(scenario_preset(name, duration=DURATION, seed=seed, excitation="steps"))
        path = root / f"{name}.csv"
        sim.log.to_csv(path, index=False, float_format="%.10g")
        rep = diagnose_json(path)
        out[name] = (sim.log, path, rep)
    return out


@pytest.mark.slow
def test_clean_logs_find_both_faults(cases):
    for name, (_, _, rep) in cases.items():
        assert {v[0] for v in verdict(rep).values()} == {"faulty"}, (name, verdict(rep))


def _assert_repairs_listed(rep: dict, *, long: bool):
    warns = rep["data_quality"]["warnings"]
    text = "\n".join(warns)
    assert "I/O Timeout" in text, warns
    for name in ("Tp", "Tu"):
        assert any(w.startswith(f"{name} ('{TAGS[name]}')") and "set missing" in w
                   for w in warns), (name, warns)
    assert any("gap" in w and "10 s" in w for w in warns), warns
    if long:
        assert "bad quality flags" in text, warns
    gaps = rep["data_quality"]["gaps"]
    assert len(gaps) == 1 and gaps[0]["to_s"] - gaps[0]["from_s"] == pytest.approx(10.0, abs=0.15)
    assert rep["source"]["t_start_at"].endswith(ZONE)
    assert rep["source"]["sample_period_s"] == pytest.approx(0.1)


# --------------------------------------------------------------------------- same verdict

@pytest.mark.parametrize("name,variant", [
    ("case-b", "wide-K-toml"), pytest.param("case-a", "wide-degF-map", marks=pytest.mark.slow),
    pytest.param("case-b", "long-K-map", marks=pytest.mark.slow),
])
def test_messy_export_gives_the_clean_verdict(cases, tmp_path, name, variant):
    log, _, clean = cases[name]
    layout, unit, how = variant.split("-")
    frame = (messy_long if layout == "long" else messy_wide)(log, unit)
    path = tmp_path / f"export-{variant}.csv"
    frame.to_csv(path, index=False)
    plant = tmp_path / "plant.toml"
    if how == "toml":                         # everything in the [log] table
        plant.write_text(log_toml(unit, mapping=True))
        extra = ["--plant", plant]
    else:                                     # units in [log], names with --map
        plant.write_text(log_toml(unit, mapping=False))
        extra = ["--plant", plant, *MAP_OPTS]
        if layout == "wide":
            extra += ["--map", "time=Timestamp"]
    rep = diagnose_json(path, *extra)
    assert_same_verdict(rep, clean)
    _assert_repairs_listed(rep, long=layout == "long")
    assert rep["source"]["path"].endswith(path.name)


def test_map_only_naive_local_time(tmp_path):
    """No plant file at all: degC/Pa under other names, naive local times + --tz."""
    log = simulate(scenario_preset("healthy", duration=60.0, seed=2)).log
    frame = pd.DataFrame({"Zeit": [s[:-len(ZONE)] for s in iso_stamps(log["time"].to_numpy())],
                          **{TAGS[k]: log[k] for k in TAGS}})
    path = tmp_path / "naive.csv"
    frame.to_csv(path, index=False, float_format="%.10g")
    rep = diagnose_json(path, *MAP_OPTS, "--map", "time=Zeit", "--tz", "Europe/Paris")
    # the verdict of the log read directly (a constant command: friction not examined)
    assert verdict(rep) == verdict(diagnose(log).to_report())
    assert {s for s, _ in verdict(rep).values()} <= {"healthy", "undetermined"}
    assert rep["source"]["t_start_at"] == "2026-03-01T09:00:00+01:00"
    assert rep["source"]["rows"] == len(log)


def test_messy_parquet_long_layout(cases, tmp_path):
    """The long historian layout as Parquet (values as text, as some exporters write)."""
    log, _, clean = cases["case-a"]
    path = tmp_path / "export.parquet"
    messy_long(log, "K").to_parquet(path, index=False)
    plant = tmp_path / "plant.toml"
    plant.write_text(log_toml("K", mapping=True, layout="long"))
    rep = diagnose_json(path, "--plant", plant)
    assert_same_verdict(rep, clean)
    _assert_repairs_listed(rep, long=True)


def test_state_string_in_a_command_column(cases, tmp_path):
    log, _, clean = cases["case-a"]
    frame = messy_wide(log, "K")
    frame.loc[[300, 901], TAGS["pc1"]] = "I/O Timeout"
    path = tmp_path / "cmd.csv"
    frame.to_csv(path, index=False)
    plant = tmp_path / "plant.toml"
    plant.write_text(log_toml("K", mapping=True))
    rep = diagnose_json(path, "--plant", plant)
    assert_same_verdict(rep, clean)


# --------------------------------------------------------------------------- broken files

def _short_messy(tmp_path) -> pd.DataFrame:
    sim = simulate(scenario_preset("healthy", duration=20.0, seed=3))
    return messy_wide(sim.log, "K")


def _write_plant(tmp_path, **kw) -> str:
    plant = tmp_path / "plant.toml"
    plant.write_text(log_toml("K", mapping=True, **kw))
    return str(plant)


def _broken(tmp_path, kind: str):
    """(path, extra CLI args, regexes the message must match)."""
    plant = _write_plant(tmp_path)
    frame = _short_messy(tmp_path)
    if kind == "missing column":
        p = tmp_path / "nocol.csv"
        frame.drop(columns=[TAGS["Tu"]]).to_csv(p, index=False)
        return p, ["--plant", plant], [r"column 'Tu'", r"TI-102\.PV", r"TI-101\.PV"]
    if kind == "mostly text":
        p = tmp_path / "text.csv"
        frame.loc[3:, TAGS["Tp"]] = "I/O Timeout"
        frame.to_csv(p, index=False)
        return p, ["--plant", plant], [r"column .Tp \('TI-101\.PV'\).", r"row 4\b",
                                       r"'I/O Timeout'", r"max_bad_fraction"]
    if kind == "truncated parquet":
        p = tmp_path / "cut.parquet"
        frame.to_parquet(p, index=False)
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])
        return p, ["--plant", plant], [r"truncated or corrupt"]
    if kind == "png as csv":
        p = tmp_path / "chart.csv"
        p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
        return p, [], [r"PNG image", r"CSV"]
    if kind == "empty":
        p = tmp_path / "empty.csv"
        p.write_bytes(b"")
        return p, [], [r"empty"]
    if kind == "header only":
        p = tmp_path / "header.csv"
        frame.iloc[:0].to_csv(p, index=False)
        return p, ["--plant", plant], [r"no data rows"]
    if kind == "unknown tag":
        p = tmp_path / "long.csv"
        sim = simulate(scenario_preset("healthy", duration=20.0, seed=3))
        messy_long(sim.log, "K").to_csv(p, index=False)
        plant = tmp_path / "units.toml"
        plant.write_text(log_toml("K", mapping=False))
        args = ["--plant", plant, *MAP_OPTS[:-2], "--map", "pc2=PV-201.OUT"]
        return p, args, [r"column 'pc2'", r"PV-201\.OUT", r"PV-102\.OUT"]
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["missing column", "mostly text", "truncated parquet",
                                  "png as csv", "empty", "header only", "unknown tag"])
def test_broken_file_exits_3_naming_what_to_fix(tmp_path, kind):
    path, extra, patterns = _broken(tmp_path, kind)
    res = run(["diagnose", path, *extra], code=3)
    msg = res.stderr
    assert msg.startswith("rcatool: error: ") and len(msg.strip().splitlines()) == 1, msg
    assert str(path) in msg, msg
    for pat in patterns:
        assert re.search(pat, msg), (pat, msg)
    assert res.stdout == ""
    # --json does not change that: no half report on stdout
    res = run(["diagnose", path, "--json", *extra], code=3)
    assert res.stdout == ""
