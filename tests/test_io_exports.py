"""Historian data as plants export it (issue 15): locale timestamps, units in headers,
the long layout streamed in chunks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from click.testing import CliRunner

from rcatool.cli import cli
from rcatool.errors import ConfigError, InputError
from rcatool.io.chunks import RecordReader
from rcatool.io.headers import split_unit
from rcatool.io.logconfig import LogConfig, parse_log_table
from rcatool.io.reader import read_log
from rcatool.io.stampformats import family_of, parse_family

ROOT = Path(__file__).resolve().parents[1]
CASE_A = ROOT / "sample_data" / "case_a.parquet"
LIMITS = {"pc1": (0.0, 2.4e6), "pc2": (0.0, 2.0e6)}
T0 = pd.Timestamp("2026-03-13 07:59:00")     # day 13: the data decide the order


def stamped_case_a(fmt: str, start: pd.Timestamp = T0) -> pd.DataFrame:
    """The sample log (case a) with its times as text timestamps in ``fmt``."""
    f = pd.read_parquet(CASE_A)
    stamps = start + pd.to_timedelta(np.round(f["time"].to_numpy() * 1e3), unit="ms")
    return f.assign(time=pd.DatetimeIndex(stamps).strftime(fmt))


def diagnose_json(path, *args) -> dict:
    res = CliRunner().invoke(cli, ["diagnose", str(path), "--json", "-q", *args])
    assert res.exit_code == 0, (res.output, res.exception)
    return json.loads(res.stdout)


def verdicts(report: dict) -> list:
    return [(v["valve"], v["status"], (v["root_cause"] or {}).get("cause"),
             (v["detection"] or {}).get("time_s")) for v in report["valves"]]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return diagnose_json(CASE_A)


# =========================================================================== time formats

@pytest.mark.parametrize("fmt", ["%m/%d/%Y %I:%M:%S.%f %p", "%d.%m.%Y %H:%M:%S.%f"])
def test_locale_timestamps_end_to_end(tmp_path, reference, fmt):
    """A US (PI-DataLink) and a European export diagnose as the numeric-time log."""
    path = tmp_path / "export.csv"
    stamped_case_a(fmt).to_csv(path, index=False)
    rep = diagnose_json(path)
    assert verdicts(rep) == verdicts(reference)
    assert rep["source"]["t_start_at"].startswith("2026-03-13T07:59:00")
    assert any(family_of(fmt).format in w for w in rep["data_quality"]["warnings"])


def test_ambiguous_dates_refused_with_exit_3(tmp_path):
    path = tmp_path / "ambiguous.csv"
    frame = stamped_case_a("%m/%d/%Y %I:%M:%S %p", pd.Timestamp("2026-03-02 08:00:00"))
    frame.rename(columns={"time": "Timestamp"}).to_csv(path, index=False)
    plant = tmp_path / "plant.toml"
    plant.write_text('[log]\ntime_column = "Timestamp"\n')
    proc = subprocess.run([sys.executable, "-m", "rcatool", "diagnose", str(path), "--json",
                           "--plant", str(plant)], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 3 and proc.stdout == ""
    assert "Traceback" not in proc.stderr
    msg = proc.stderr
    assert "ambiguous.csv" in msg and "column 'Timestamp'" in msg
    assert "'03/02/2026 08:00:00 AM' reads as 2 March 2026 (month first) or 3 February " \
           "2026 (day first)" in msg
    assert "--time-format" in msg and "'%m/%d/%Y %I:%M:%S %p'" in msg
    # the option settles it (here: day first)
    rep = diagnose_json(path, "--plant", str(plant), "--time-format", "%d/%m/%Y %I:%M:%S %p")
    assert rep["source"]["t_start_at"].startswith("2026-02-03T08:00:00")


def test_contradictory_rows_refused_with_the_row(tmp_path):
    f = stamped_case_a("%d/%m/%Y %H:%M:%S")
    f.loc[40, "time"] = "02/14/2026 08:00:40"          # month first here
    path = tmp_path / "mixed.csv"
    f.to_csv(path, index=False)
    with pytest.raises(InputError, match=r"rows disagree.*'13/03/2026 07:59:00' \(row 1"
                       r".*day first.*'02/14/2026 08:00:40' \(row 41.*month first") as e:
        read_log(path)
    assert e.value.column == "time" and e.value.row == 1


def test_dot_dates_are_day_first_and_bad_cells_are_marked():
    arr = pa.chunked_array([pa.array(["01.02.2026 10:00:00", "01.02.2026 10:00:01",
                                      "I/O Timeout", "30.02.2026 10:00:03"] +
                                     [f"01.02.2026 10:{m:02d}:00" for m in range(1, 30)])])
    frame = pd.DataFrame({"time": arr.to_pylist(), "Tp": 25.0, "Tu": 20.0, "pc1": 1.2e6,
                          "pc2": 1e6})
    log = read_log(frame, LogConfig(max_bad_fraction=0.1))
    assert log.time_format == "%d.%m.%Y %H:%M:%S"
    assert log.t0 == pd.Timestamp("2026-02-01 10:00:00", tz="UTC")
    assert any("2 of 33 time value(s) cannot be read" in w for w in log.warnings)


def test_family_parser_equals_pandas():
    t = pd.date_range("2023-12-30 22:00", periods=5000, freq="997ms")
    for fmt in ("%m/%d/%Y %I:%M:%S.%f %p", "%d/%m/%Y %H:%M:%S.%f", "%d.%m.%Y %H:%M:%S"):
        arr = pa.chunked_array([pa.array(list(t.strftime(fmt)))])
        expect = pd.to_datetime(t.strftime(fmt), format=fmt).as_unit("ns").asi8
        assert np.array_equal(parse_family(arr, family_of(fmt)), expect), fmt
    assert family_of("%Y-%m-%d %H:%M") is None


def test_explicit_other_format_and_validation(tmp_path):
    f = stamped_case_a("%Y%m%d %H%M%S.%f")
    log = read_log(f, LogConfig(time_format="%Y%m%d %H%M%S.%f"))
    assert log.t0 == pd.Timestamp(T0, tz="UTC") and log.dt == pytest.approx(0.1)
    cfg = parse_log_table({"time_format": "%d.%m.%Y %H:%M:%S"})
    assert cfg.to_table()["time_format"] == "%d.%m.%Y %H:%M:%S"
    assert parse_log_table(cfg.to_table()) == cfg
    with pytest.raises(ConfigError, match=r"time_format = 'dd/mm/yyyy'.*strftime"):
        LogConfig(time_format="dd/mm/yyyy")


@pytest.mark.parametrize("command", ["diagnose", "batch", "calibrate"])
def test_time_format_option_beside_tz(command):
    out = CliRunner().invoke(cli, [command, "--help"]).output
    assert "--tz" in out and "--time-format" in out


def test_streamed_chunks_keep_the_first_chunks_order(tmp_path):
    """The first chunk (31 March) decides day first; the later ones (1 April: 01/04,
    ambiguous alone) keep that order, and the record equals the whole-file read."""
    t = pd.date_range("2026-03-31 23:40", periods=4000, freq="s")
    f = pd.DataFrame({"time": t.strftime("%d/%m/%Y %H:%M:%S"), "Tp": 25.0, "Tu": 20.0,
                      "pc1": 1.2e6, "pc2": 1e6})
    path = tmp_path / "eu.parquet"
    f.to_parquet(path, index=False)
    with pytest.raises(InputError, match="reads as 4 January 2026"):
        read_log(f.iloc[1200:])               # April alone cannot say
    reader = RecordReader(paths=[str(path)], config=LogConfig(), pc_limits=LIMITS,
                          chunk_rows=1000)
    chunks = list(reader)
    assert reader.config.time_format == "%d/%m/%Y %H:%M:%S" and len(chunks) == 4
    assert reader.t0 == pd.Timestamp("2026-03-31 23:40", tz="UTC") and not reader.gaps
    assert [c.start_s for c in chunks] == [0.0, 1000.0, 2000.0, 3000.0]
    assert read_log(path).t0 == reader.t0


# =========================================================================== header units

@pytest.mark.parametrize("header, expected", [
    ("TI-101.PV [degF]", ("TI-101.PV", "degF")), ("Tp (kPa)", ("Tp", "kPa")),
    ("Tu_K", ("Tu", "K")), ("pc1_pct", ("pc1", "%")), ("pc2_percent", ("pc2", "%")),
    ("Tp_degC", ("Tp", "degC")), ("pc1 [bar]", ("pc1", "bar")), ("time_s", None),
    ("Flow (m3/h)", None), ("Tp", None)])
def test_split_unit(header, expected):
    assert split_unit(header) == expected


def test_degf_header_converts_and_is_reported(tmp_path, reference):
    f = pd.read_parquet(CASE_A)
    exported = pd.DataFrame({"time": f.time, "TI-101.PV [degF]": f.Tp * 9 / 5 + 32,
                             "Tu (K)": f.Tu + 273.15, "pc1_kPa": f.pc1 / 1e3,
                             "pc2 [bar]": f.pc2 / 1e5})
    path = tmp_path / "units.csv"
    exported.to_csv(path, index=False)
    orig = read_log(CASE_A)
    log = read_log(path, LogConfig(mapping={"Tp": "TI-101.PV"}))
    assert log.units_from_headers == {"Tp": "degF", "Tu": "K", "pc1": "kPa", "pc2": "bar"}
    for name, v in orig.signals.items():
        np.testing.assert_allclose(log.signals[name], v, rtol=1e-12, atol=1e-9)
    rep = diagnose_json(path, "--map", "Tp=TI-101.PV")
    assert rep["data_quality"]["units_from_headers"] == log.units_from_headers
    assert verdicts(rep) == verdicts(reference)
    assert "units_from_headers" not in reference["data_quality"]


def test_explicit_units_win_over_the_header_with_a_warning():
    f = pd.DataFrame({"time": np.arange(50.0), "Tp [degF]": 25.0, "Tu": 20.0,
                      "pc1": 1.2e6, "pc2": 1e6})
    log = read_log(f, LogConfig(units={"Tp": "degC"}))
    assert log.units_from_headers == {} and log.signals["Tp"][0] == 25.0
    assert any("[log] units gives 'degC' but the header says 'degF'" in w
               for w in log.warnings)
    with pytest.raises(InputError, match=r"column 'pc1_pct'.*percent_span"):
        read_log(f.rename(columns={"pc1": "pc1_pct"}))


def test_header_units_streamed_like_whole(tmp_path):
    f = pd.read_parquet(CASE_A)
    path = tmp_path / "f.parquet"
    f.assign(Tp=f.Tp * 9 / 5 + 32).rename(columns={"Tp": "Tp [degF]"}).to_parquet(path)
    reader = RecordReader(paths=[str(path)], config=LogConfig(), pc_limits=LIMITS,
                          chunk_rows=1000)
    got = np.concatenate([c.log.signals["Tp"] for c in reader])
    assert reader.units_from_headers == {"Tp": "degF"}
    np.testing.assert_allclose(got, f.Tp.to_numpy(), rtol=1e-12)


# =========================================================================== long layout

def long_frame(n: int, seed: int, compressed: bool, stamps: bool) -> pd.DataFrame:
    """Four tags on a 1 s scan; `compressed`: each tag logged on some scans only, a few
    Tp samples off the scan clock (the whole-file reader resamples)."""
    rng = np.random.default_rng(seed)
    parts = []
    for tag, base, sd in (("Tp", 25, 0.1), ("Tu", 20.7, 0.1), ("pc1", 1.2e6, 1e3),
                          ("pc2", 1e6, 1e3)):
        t = np.arange(n, dtype=float)
        if compressed:
            keep = rng.random(n) > (0.3 if tag.startswith("T") else 0.8)
            keep[0] = True
            t = t[keep]
            if tag == "Tp":
                t[5::50] += 0.4
        parts.append(pd.DataFrame({"tag": tag, "time": t, "quality": "Good",
                                   "value": base + sd * rng.standard_normal(len(t))}))
    f = pd.concat(parts).sort_values("time", kind="stable").reset_index(drop=True)
    if not compressed:
        f.loc[37, "quality"] = "Bad"
        f.loc[2001, "value"] = np.nan
    if stamps:
        f["time"] = pd.Timestamp("2026-03-01") + pd.to_timedelta(f["time"], unit="s")
    return f


def on_grid(chunks, n: int, dt: float) -> dict:
    out = {}
    for c in chunks:
        k0 = int(round(c.start_s / dt))
        for name, v in c.log.signals.items():
            out.setdefault(name, np.full(n, np.nan))[k0:k0 + len(v)] = v
    return out


@pytest.mark.parametrize("compressed, stamps, fmt", [
    (False, True, "parquet"), (True, False, "parquet"), (True, True, "csv")])
def test_long_layout_chunks_equal_the_whole_file(tmp_path, compressed, stamps, fmt):
    f = long_frame(4000, 1, compressed, stamps)
    if stamps:   # a gap of 40 s: two segments
        sec = (f.time - f.time.iloc[0]).dt.total_seconds()
        f = f[(sec < 2100) | (sec > 2140)].reset_index(drop=True)
    path = tmp_path / f"long.{fmt}"
    f.to_parquet(path, index=False) if fmt == "parquet" else f.to_csv(path, index=False)
    whole = read_log(path, LogConfig(), pc_limits=LIMITS)
    assert whole.resampled == compressed
    for rows in (1000, 7777, 10**8):
        reader = RecordReader(paths=[str(path)], config=LogConfig(), pc_limits=LIMITS,
                              chunk_rows=rows)
        chunks = list(reader)
        assert reader.dt == whole.dt and reader.rows == whole.rows
        assert reader.gaps == whole.gaps
        got = on_grid(chunks, len(whole), whole.dt)
        assert set(got) == set(whole.signals)
        for name, v in whole.signals.items():
            np.testing.assert_array_equal(got[name], v, err_msg=f"{name}, {rows} rows")


def test_long_layout_unsorted_rows_refused(tmp_path):
    f = long_frame(3000, 2, False, False)
    f.loc[2500:2503, "time"] -= 100.0
    path = tmp_path / "unsorted.parquet"
    f.to_parquet(path, index=False)
    reader = RecordReader(paths=[str(path)], config=LogConfig(), pc_limits=LIMITS,
                          chunk_rows=1000)
    with pytest.raises(InputError, match=r"unsorted.parquet, column 'time', row 2501: rows "
                       r"are not in time order.*--no-stream"):
        list(reader)
    read_log(path, LogConfig(), pc_limits=LIMITS)     # the whole-file reader sorts them


def test_long_layout_streams_through_the_cli(tmp_path):
    f = pd.read_parquet(CASE_A)
    parts = [pd.DataFrame({"tag": name, "time": f.time, "value": f[name]})
             for name in ("Tp", "Tu", "pc1", "pc2")]
    path = tmp_path / "long.parquet"
    pd.concat(parts).sort_values("time", kind="stable").to_parquet(path, index=False)
    whole = diagnose_json(path, "--no-stream")
    streamed = diagnose_json(path, "--stream", "--chunk-rows", "1000")
    assert verdicts(streamed) == verdicts(whole)
