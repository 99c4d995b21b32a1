"""Tests of the log reader (rcatool.io.reader, rcatool.io.logconfig, rcatool.io.units)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from rcatool.errors import ConfigError, InputError
from rcatool.io.reader import LogData, read_log
from rcatool.io.logconfig import LogConfig, parse_log_table, parse_map_option
from rcatool.io.units import PSI_PA, suggest_unit, to_degc, to_pa

LIMITS = {"pc1": (0.0, 2.4e6), "pc2": (0.0, 2.0e6)}


def make_frame(n: int = 200, dt: float = 0.1, seed: int = 0) -> pd.DataFrame:
    """A small nominal wide log: time [s], Tp, Tu [degC], pc1, pc2 [Pa]."""
    rng = np.random.default_rng(seed)
    return pd.DataFrame({
        "time": np.arange(n) * dt,
        "Tp": 25.0 + 0.1 * rng.standard_normal(n),
        "Tu": 20.7 + 0.1 * rng.standard_normal(n),
        "pc1": 1.2e6 + 1e3 * rng.standard_normal(n),
        "pc2": 1.0e6 + 1e3 * rng.standard_normal(n),
    })


def write(frame: pd.DataFrame, path, fmt: str | None = None):
    path = str(path)
    fmt = fmt or path.split(".", 1)[1]
    if fmt == "parquet":
        frame.to_parquet(path, index=False)
    elif fmt == "csv.gz":
        frame.to_csv(path, index=False, compression="gzip")
    else:
        frame.to_csv(path, index=False)
    return path


def assert_valid(log: LogData) -> None:
    n = len(log.time_s)
    assert np.isfinite(log.dt) and log.dt > 0
    np.testing.assert_allclose(log.time_s, np.arange(n) * log.dt)
    assert {"Tp", "Tu", "pc1", "pc2"} <= set(log.signals)
    for v in log.signals.values():
        assert v.dtype == np.float64 and v.shape == (n,)
    for a, b in log.segments:
        assert 0 <= a < b <= n


# =========================================================================
# units
# =========================================================================
@pytest.mark.parametrize("value, unit, expected", [
    (300.0, "K", 26.85), (77.0, "degF", 25.0), (25.0, "degC", 25.0),
    (273.15, "K", 0.0), (-40.0, "degF", -40.0)])
def test_temperature_units(value, unit, expected):
    assert to_degc(np.array([value]), unit)[0] == pytest.approx(expected)


@pytest.mark.parametrize("value, unit, expected", [
    (1.0, "bar", 1e5), (1.0, "psi", 6894.757), (1.0, "kPa", 1e3),
    (1.2, "MPa", 1.2e6), (5.0, "Pa", 5.0)])
def test_pressure_units(value, unit, expected):
    assert to_pa(np.array([value]), unit)[0] == pytest.approx(expected,
                                                              rel=1e-6)


def test_percent_of_span():
    out = to_pa(np.array([0.0, 50.0, 100.0]), "%", (0.2e5, 1e5))
    np.testing.assert_allclose(out, [0.2e5, 0.6e5, 1e5])
    assert PSI_PA == pytest.approx(6894.757, abs=1e-3)


def test_suggest_unit():
    assert suggest_unit(298.0, "degC", (-50, 400), 25.0) == "K"
    assert suggest_unit(1200.0, "Pa", (0, 2.4e6), 1.2e6) == "kPa"
    assert suggest_unit(25.0, "degC", (-50, 400), 25.0) == "degF"
    assert suggest_unit(float("nan"), "degC", (-50, 400), 25.0) is None


def test_units_applied_by_reader(tmp_path):
    f = make_frame()
    src = f.assign(Tp=f.Tp + 273.15, Tu=f.Tu * 9 / 5 + 32, pc1=f.pc1 / 1e5,
                   pc2=(f.pc2 - 0.2e6) / (1.8e6 - 0.2e6) * 100)
    cfg = LogConfig(units={"Tp": "K", "Tu": "degF", "pc1": "bar", "pc2": "%"},
                    percent_span={"pc2": (0.2e6, 1.8e6)})
    log = read_log(write(src, tmp_path / "u.csv"), cfg)
    for name in ("Tp", "Tu", "pc1", "pc2"):
        np.testing.assert_allclose(log.signals[name], f[name], rtol=1e-9)


# =========================================================================
# formats
# =========================================================================
def test_csv_gz_parquet_frame_identical(tmp_path):
    f = make_frame(300)
    logs = [read_log(write(f, tmp_path / f"a.{ext}"), pc_limits=LIMITS)
            for ext in ("csv", "csv.gz", "parquet")]
    logs.append(read_log(f))
    ref = logs[0]
    assert_valid(ref)
    assert ref.rows == 300 and ref.dt == pytest.approx(0.1)
    assert ref.segments == [(0, 300)] and not ref.resampled
    assert ref.warnings == [] and ref.t0 is None
    for other in logs[1:]:
        np.testing.assert_array_equal(other.time_s, ref.time_s)
        assert other.signals.keys() == ref.signals.keys()
        for k in ref.signals:
            np.testing.assert_allclose(other.signals[k], ref.signals[k],
                                       rtol=1e-15)
        assert (other.dt, other.rows, other.segments, other.gaps) == \
            (ref.dt, ref.rows, ref.segments, ref.gaps)
    assert len(ref.sha256) == 64 and logs[-1].sha256 is None
    assert logs[-1].path is None and ref.path.endswith("a.csv")


def test_sha256_of_file_bytes(tmp_path):
    import hashlib
    path = write(make_frame(), tmp_path / "h.csv")
    with open(path, "rb") as fh:
        assert read_log(path).sha256 == hashlib.sha256(fh.read()).hexdigest()


def test_to_frame_roundtrip_and_optional_signals(tmp_path):
    f = make_frame().assign(Tpi=30.0, Tui=15.0, extra=1)
    log = read_log(write(f, tmp_path / "o.csv"))
    assert set(log.signals) == {"Tp", "Tu", "pc1", "pc2", "Tpi", "Tui"}
    frame = log.to_frame()
    assert list(frame.columns) == ["time", "Tp", "Tu", "pc1", "pc2", "Tpi",
                                   "Tui"]
    again = read_log(frame)
    np.testing.assert_allclose(again.signals["Tpi"], 30.0)
    assert log.timestamps() is None


def test_column_mapping_and_caseless_match(tmp_path):
    f = make_frame().rename(columns={"Tp": "TI-101.PV", "Tu": "TU",
                                     "time": " Time "})
    cfg = LogConfig(mapping=dict([parse_map_option("Tp=TI-101.PV")]),
                    time_column="Time")
    log = read_log(write(f, tmp_path / "m.csv"), cfg)
    assert log.sources["Tp"] == "TI-101.PV" and log.sources["Tu"] == "TU"
    np.testing.assert_allclose(log.signals["Tp"], f["TI-101.PV"])


def test_semicolon_decimal_comma(tmp_path):
    f = make_frame(50)
    path = tmp_path / "eu.csv"
    f.to_csv(path, sep=";", decimal=",", index=False)
    log = read_log(path, LogConfig(decimal=",", delimiter=";"))
    np.testing.assert_allclose(log.signals["pc1"], f.pc1)


def test_ms_time_unit(tmp_path):
    f = make_frame().assign(time=lambda d: d.time * 1000)
    log = read_log(write(f, tmp_path / "ms.csv"), LogConfig(time_unit="ms"))
    assert log.dt == pytest.approx(0.1)


def test_skip_rows(tmp_path):
    path = tmp_path / "pre.csv"
    path.write_text("exported by historian\n\n" + make_frame().to_csv(
        index=False))
    log = read_log(path, LogConfig(skip_rows=2))
    assert log.rows == 200


@pytest.mark.slow
def test_a_day_at_10_hz_reads_whole_and_clean(tmp_path):
    """864 000 rows as CSV and Parquet (its speed is measured in benchmarks/, not here)."""
    n = 864_000
    rng = np.random.default_rng(1)
    table = pa.table({"time": np.arange(n) * 0.1,
                      "Tp": 25 + rng.standard_normal(n),
                      "Tu": 20.7 + rng.standard_normal(n),
                      "pc1": 1.2e6 + rng.standard_normal(n),
                      "pc2": 1.0e6 + rng.standard_normal(n)})
    pacsv.write_csv(table, tmp_path / "big.csv")
    pq.write_table(table, tmp_path / "big.parquet")
    for name in ("big.csv", "big.parquet"):
        log = read_log(tmp_path / name, pc_limits=LIMITS)
        assert len(log) == n and log.warnings == []
        np.testing.assert_allclose(log.signals["Tp"], table["Tp"].to_numpy(), rtol=1e-12)


# =========================================================================
# timestamps
# =========================================================================
def stamped(n=100, **kw) -> pd.DataFrame:
    f = make_frame(n)
    f["time"] = pd.date_range("2024-03-01 12:00", periods=n, freq="100ms",
                              **kw)
    return f


def test_naive_timestamps_are_utc(tmp_path):
    log = read_log(write(stamped(), tmp_path / "n.csv"))
    assert log.t0 == pd.Timestamp("2024-03-01 12:00", tz="UTC")
    assert log.dt == pytest.approx(0.1)
    stamps = log.timestamps()
    assert stamps[5] == pd.Timestamp("2024-03-01 12:00:00.5", tz="UTC")
    assert log.to_frame().index.name == "timestamp"


def test_naive_timestamps_with_tz(tmp_path):
    path = write(stamped(), tmp_path / "n.csv")
    log = read_log(path, tz="Europe/Paris")
    assert log.t0 == pd.Timestamp("2024-03-01 12:00", tz="Europe/Paris")
    assert log.t0.tz is not None and str(log.t0.tz) == "Europe/Paris"
    same = read_log(path, LogConfig(tz="Europe/Paris"))
    assert same.t0 == log.t0


def test_aware_timestamps_kept(tmp_path):
    f = stamped(tz="Europe/Paris")
    pq_log = read_log(write(f, tmp_path / "a.parquet"))
    assert str(pq_log.t0.tz) == "Europe/Paris"
    assert pq_log.t0 == pd.Timestamp("2024-03-01 11:00", tz="UTC")
    csv_log = read_log(write(f, tmp_path / "a.csv"), tz="America/New_York")
    assert csv_log.t0 == pq_log.t0           # tz applies to naive only
    assert csv_log.t0.utcoffset() == pd.Timedelta(hours=1)


def test_mixed_offsets_across_dst(tmp_path):
    f = make_frame(100)
    f["time"] = pd.date_range("2024-03-31 01:59:55", periods=100,
                              freq="100ms", tz="Europe/Paris")
    f["time"] = f["time"].map(lambda t: t.isoformat())
    log = read_log(write(f, tmp_path / "dst.csv"))
    assert log.dt == pytest.approx(0.1) and not log.resampled


def test_iso_with_z_suffix(tmp_path):
    f = make_frame(50)
    f["time"] = [f"2024-01-01T00:00:{i / 10:04.1f}Z" for i in range(50)]
    log = read_log(write(f, tmp_path / "z.csv"))
    assert log.t0 == pd.Timestamp("2024-01-01", tz="UTC")


def test_time_format_option(tmp_path):
    f = stamped(50)
    f["time"] = f["time"].dt.strftime("%d/%m/%Y %H:%M:%S.%f")
    log = read_log(write(f, tmp_path / "fmt.csv"),
                   LogConfig(time_format="%d/%m/%Y %H:%M:%S.%f"))
    assert log.t0 == pd.Timestamp("2024-03-01 12:00", tz="UTC")


# =========================================================================
# repairs: sampling, gaps, order, duplicates
# =========================================================================
def test_irregular_log_is_resampled(tmp_path):
    rng = np.random.default_rng(3)
    t = np.sort(rng.choice(np.arange(2000) * 0.1, 600, replace=False))
    t = np.r_[0.0, t[t > 0]]
    f = pd.DataFrame({"time": t, "Tp": 20 + 0.5 * t, "Tu": 20.7,
                      "pc1": np.floor(t), "pc2": 1e6})
    log = read_log(write(f, tmp_path / "irr.csv"))
    assert log.resampled and log.dt == pytest.approx(np.median(np.diff(t)))
    assert any("resampled" in w for w in log.warnings)
    assert_valid(log)
    grid = log.time_s
    inside = grid <= t[-1]
    np.testing.assert_allclose(log.signals["Tp"][inside], 20 + 0.5 *
                               grid[inside], atol=1e-9)
    j = np.searchsorted(t, grid, side="right") - 1
    np.testing.assert_allclose(log.signals["pc1"], np.floor(t[j]))


def test_missing_rows_are_filled_by_resampling(tmp_path):
    f = make_frame(200).drop(index=[50, 51, 120]).reset_index(drop=True)
    f["Tp"] = 20 + f.time
    log = read_log(write(f, tmp_path / "holes.csv"))
    assert log.resampled and len(log) == 200
    np.testing.assert_allclose(log.signals["Tp"], 20 + log.time_s, atol=1e-9)


def test_jitter_is_snapped(tmp_path):
    f = make_frame(100)
    f["time"] += np.random.default_rng(0).uniform(-0.005, 0.005, 100)
    f.loc[0, "time"] = 0.0
    log = read_log(write(f, tmp_path / "jit.csv"))
    assert not log.resampled and log.dt == pytest.approx(0.1)
    np.testing.assert_array_equal(log.signals["Tp"], f.Tp)


def test_gaps_split_segments(tmp_path):
    f = make_frame(400)
    f = f[(f.time < 10.0) | (f.time >= 30.0)].reset_index(drop=True)
    log = read_log(write(f, tmp_path / "gap.csv"))
    assert_valid(log)
    assert log.segments == [(0, 100), (300, 400)]
    assert log.gaps == [pytest.approx((9.9, 30.0))]
    assert np.isnan(log.signals["Tp"][100:300]).all()
    assert any("gap" in w for w in log.warnings)
    seg = log.segment(1)
    assert len(seg) == 100 and seg.time_s[0] == 0 and seg.offset_s == \
        pytest.approx(30.0)
    np.testing.assert_allclose(seg.signals["Tp"], f.Tp[100:])
    short = read_log(f, LogConfig(max_gap_s=100.0))
    assert short.segments == [(0, 400)] and short.gaps == []


def test_gap_in_resampled_log(tmp_path):
    rng = np.random.default_rng(5)
    t = np.r_[np.sort(rng.uniform(0, 20, 150)), np.sort(rng.uniform(60, 80,
                                                                    150))]
    f = pd.DataFrame({"time": t, "Tp": 25.0, "Tu": 20.0, "pc1": 1e6,
                      "pc2": 1e6})
    log = read_log(f)
    assert log.resampled and len(log.segments) == 2 and len(log.gaps) == 1
    a, b = log.segments[0][1], log.segments[1][0]
    assert np.isnan(log.signals["pc1"][a:b]).all()


def test_out_of_order_rows_sorted(tmp_path):
    f = make_frame(100)
    f.iloc[[10, 11]] = f.iloc[[11, 10]].to_numpy()
    log = read_log(write(f, tmp_path / "ooo.csv"))
    warn = [w for w in log.warnings if "out of time order" in w]
    assert warn and "row 12 (line 13)" in warn[0]
    np.testing.assert_allclose(log.signals["Tp"], make_frame(100).Tp)


def test_duplicate_timestamps(tmp_path):
    f = make_frame(100)
    dup_same = f.iloc[[20]]
    dup_diff = f.iloc[[40]].assign(Tp=99.0)
    g = pd.concat([f.iloc[:21], dup_same, f.iloc[21:41], dup_diff,
                   f.iloc[41:]], ignore_index=True)
    log = read_log(write(g, tmp_path / "dup.csv"))
    assert len(log) == 100 and log.rows == 102
    text = " | ".join(log.warnings)
    assert "1 duplicate row(s) with identical" in text and "row 22" in text
    assert "different values (first at row 43" in text and "first row" in text
    assert log.signals["Tp"][40] == f.Tp[40]


# =========================================================================
# bad values
# =========================================================================
def test_sporadic_state_strings_are_missing(tmp_path):
    f = make_frame(100).astype({"Tp": object, "pc2": object})
    f.loc[7, "Tp"] = "I/O Timeout"
    f.loc[9, "Tp"] = "Shutdown"
    f.loc[3, "pc2"] = "Bad Input"
    log = read_log(write(f, tmp_path / "s.csv"))
    assert np.isnan(log.signals["Tp"][[7, 9]]).all()
    assert np.isnan(log.signals["Tp"]).sum() == 2
    tp = [w for w in log.warnings if w.startswith("Tp")][0]
    assert "2 value(s) are text" in tp and "'I/O Timeout' x1" in tp
    assert "row 8 (line 9)" in tp
    assert any("pc2" in w and "row 4" in w for w in log.warnings)


def test_mostly_state_strings_refused(tmp_path):
    f = make_frame(100).astype({"Tu": object})
    f.loc[5:, "Tu"] = "Calc Failed"
    with pytest.raises(InputError, match=r"column 'Tu', row 6: .*95 of 100 "
                       r"values.*'Calc Failed' x95.*row 6 \(line 7\)") as e:
        read_log(write(f, tmp_path / "s.csv"))
    assert e.value.column == "Tu" and e.value.row == 6
    assert e.value.exit_code == 3


def test_state_string_deep_in_large_file(tmp_path):
    f = make_frame(50_000)
    f = f.astype({"pc1": object})
    f.loc[45_000, "pc1"] = "I/O Timeout"
    log = read_log(write(f, tmp_path / "deep.csv"))
    assert np.isnan(log.signals["pc1"]).sum() == 1
    assert "row 45001" in log.warnings[0]


def test_nan_inf_empty(tmp_path):
    f = make_frame(100)
    f.loc[3, "Tp"] = np.nan        # -> empty cell in CSV
    f.loc[4, "Tu"] = np.inf
    log = read_log(write(f, tmp_path / "nan.csv"))
    assert np.isnan(log.signals["Tp"][3]) and np.isnan(log.signals["Tu"][4])
    assert any("empty" in w for w in log.warnings)
    assert any("NaN or infinite" in w and "row 5" in w for w in log.warnings)
    f.loc[10:, "pc1"] = np.nan
    with pytest.raises(InputError, match="column 'pc1', row 11.*are empty"):
        read_log(f)


def test_long_layout_pivot_with_mapping_and_quality(tmp_path):
    f = make_frame(100)
    tags = {"Tp": "TI-101.PV", "Tu": "TI-102.PV", "pc1": "PY-1.OP",
            "pc2": "PY-2.OP"}
    parts = [pd.DataFrame({"tag": tag, "time": f.time, "value": f[name],
                           "quality": "Good"}) for name, tag in tags.items()]
    parts.append(pd.DataFrame({"tag": "OTHER", "time": f.time, "value": 1.0,
                               "quality": "Good"}))
    long_ = pd.concat(parts, ignore_index=True)
    long_.loc[5, "quality"] = "Bad"            # TI-101.PV, t=0.5
    long_.loc[105, "quality"] = "192"          # numeric good code
    mapping = dict(parse_map_option(f"{k}={v}") for k, v in tags.items())
    log = read_log(write(long_, tmp_path / "long.csv"),
                   LogConfig(mapping=mapping))
    assert log.rows == 500 and not log.resampled and len(log) == 100
    assert np.isnan(log.signals["Tp"][5])
    np.testing.assert_allclose(np.delete(log.signals["Tp"], 5),
                               np.delete(f.Tp.to_numpy(), 5))
    np.testing.assert_allclose(log.signals["pc2"], f.pc2)
    assert any("bad quality" in w and "row 6" in w for w in log.warnings)
    assert any("ignored 1 tag" in w for w in log.warnings)
    pq_log = read_log(write(long_, tmp_path / "long.parquet"),
                      {"mapping": mapping, "layout": "long"})
    np.testing.assert_array_equal(pq_log.signals["Tp"], log.signals["Tp"])
    frame_log = read_log(long_, LogConfig(mapping=mapping))
    np.testing.assert_array_equal(frame_log.signals["Tp"], log.signals["Tp"])


def test_long_layout_quality_convention(tmp_path):
    f = make_frame(30)
    long_ = pd.concat([pd.DataFrame({"tag": name, "time": f.time,
                                     "value": f[name], "quality": 0})
                       for name in ("Tp", "Tu", "pc1", "pc2")])
    with pytest.raises(InputError, match=r"column 'Tp', row 1: .*bad quality"
                       r".*good_quality.*OPC UA"):
        read_log(long_)
    log = read_log(long_, LogConfig(good_quality=("0",)))
    assert not np.isnan(log.signals["Tp"]).any()


def test_long_layout_compressed_tags_resampled(tmp_path):
    rng = np.random.default_rng(2)
    rows = []
    for tag, value in (("Tp", 25.0), ("Tu", 20.7), ("pc1", 1.2e6),
                       ("pc2", 1e6)):
        t = np.r_[0.0, np.sort(rng.uniform(0.1, 60, 80))]
        rows.append(pd.DataFrame({"tag": tag, "time": t, "value": value}))
    log = read_log(pd.concat(rows).pipe(write, tmp_path / "c.csv"))
    assert log.resampled and not np.isnan(log.signals["pc1"]).any()
    assert_valid(log)


def test_long_layout_missing_tag(tmp_path):
    f = pd.DataFrame({"tag": np.repeat(["TI101", "Tu", "pc1", "pc2"], 30),
                      "time": np.tile(np.arange(30) * 0.1, 4), "value": 1.0})
    with pytest.raises(InputError, match=r"column 'Tp'.*missing tag.*'Tp'.*"
                       "TI101"):
        read_log(write(f, tmp_path / "lt.csv"), LogConfig(layout="long"))


def test_temperature_in_kelvin_hint(tmp_path):
    hot = make_frame().assign(Tp=lambda d: d.Tp + 150 + 273.15)
    with pytest.raises(InputError, match=r"column 'Tp', row 1: .*implausible"
                       r".*did you mean K\?"):
        read_log(write(hot, tmp_path / "k.csv"))
    nominal = make_frame().assign(Tu=lambda d: d.Tu + 273.15)
    log = read_log(nominal)
    assert any("Tu: median" in w and "kelvin" in w for w in log.warnings)
    centi = make_frame().assign(Tp=lambda d: d.Tp * 100)
    with pytest.raises(InputError, match="column 'Tp'.*implausible"):
        read_log(centi)


def test_sporadic_implausible_temperature_missing(tmp_path):
    f = make_frame()
    f.loc[17, "Tu"] = 9999.0
    log = read_log(f)
    assert np.isnan(log.signals["Tu"][17])
    assert any("implausible" in w and "row 18" in w for w in log.warnings)


def test_commands_outside_range(tmp_path):
    f = make_frame()
    f.loc[3, "pc1"] = 2.41e6       # within the 2 % margin -> clipped
    f.loc[4, "pc2"] = 9e6          # far out, sporadic -> missing
    log = read_log(f, pc_limits=LIMITS)
    assert log.signals["pc1"][3] == 2.4e6 and np.isnan(log.signals["pc2"][4])
    assert any("clipped" in w and "row 4" in w for w in log.warnings)
    assert any("outside the valve command range" in w and "row 5" in w
               for w in log.warnings)
    with pytest.raises(InputError, match=r"column 'pc1', row 1: .*outside the "
                       r"valve command range.*did you mean Pa\?"):
        read_log(f, LogConfig(units={"pc1": "kPa"}), pc_limits=LIMITS)
    with pytest.raises(ConfigError, match="pc_limits"):
        read_log(f, pc_limits={"pc1": (2.0, 1.0)})
    with pytest.raises(ConfigError, match="unknown command"):
        read_log(f, pc_limits={"pc3": (0.0, 1.0)})


def test_optional_signal_dropped_when_bad(tmp_path):
    f = make_frame().assign(Tpi="Shutdown")
    log = read_log(write(f, tmp_path / "opt.csv"))
    assert "Tpi" not in log.signals
    assert any("dropped this optional signal" in w for w in log.warnings)
    with pytest.raises(InputError, match="column 'Tpi'"):
        read_log(f, LogConfig(mapping={"Tpi": "Tpi"}))


# =========================================================================
# refused inputs
# =========================================================================
def test_missing_column_lists_columns_and_closest(tmp_path):
    f = make_frame().rename(columns={"Tp": "T_p", "pc2": "PC2_cmd"})
    with pytest.raises(InputError, match=r"m\.csv, column 'Tp': missing "
                       r"column\(s\) 'Tp', 'pc2'.*'time', 'T_p'.*'Tp' -> "
                       r"'T_p'.*--map"):
        read_log(write(f, tmp_path / "m.csv"))
    mapped = LogConfig(mapping={"Tp": "TI-1"})
    with pytest.raises(InputError, match=r"'Tp' \(looked for 'TI-1'\)"):
        read_log(f, mapped)


def test_duplicate_header_column(tmp_path):
    path = tmp_path / "dup.csv"
    path.write_text("time,Tp,Tu,pc1,pc2,Tp\n" + "0,1,2,3,4,5\n" * 30)
    with pytest.raises(InputError, match="column 'Tp'.*appears 2 times"):
        read_log(path)


def test_long_layout_forced_wide_hint(tmp_path):
    f = pd.DataFrame({"tag": ["Tp"] * 30, "time": np.arange(30.0),
                      "value": 1.0})
    with pytest.raises(InputError, match="long historian layout"):
        read_log(write(f, tmp_path / "l.csv"), LogConfig(layout="wide"))


@pytest.mark.parametrize("content, match", [
    (b"", "file is empty"),
    (b"time,Tp,Tu,pc1,pc2\n", "header but no data rows"),
    (b"   \n\n", "no header and no data"),
    (b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4, "PNG image"),
    (json.dumps({"time": [0, 1], "Tp": [1, 2]}).encode(), "looks like JSON"),
    (bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8)),
     "binary data"),
    (b"<html><body>404</body></html>", "HTML"),
    (b"PK\x03\x04rest", "ZIP archive"),
])
def test_not_a_log(tmp_path, content, match):
    path = tmp_path / "x.csv"
    path.write_bytes(content)
    with pytest.raises(InputError, match=match) as e:
        read_log(path)
    assert str(path) in str(e.value)


def test_too_few_rows(tmp_path):
    with pytest.raises(InputError, match="only 5 usable sample.*at least 20"):
        read_log(write(make_frame(5), tmp_path / "few.csv"))


def test_unknown_extension_and_missing_file(tmp_path):
    path = tmp_path / "log.xlsx"
    path.write_bytes(b"PK\x03\x04")
    with pytest.raises(InputError, match=r"unknown file extension '.xlsx'"):
        read_log(path)
    with pytest.raises(InputError, match="file not found"):
        read_log(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="is a directory"):
        read_log(tmp_path)
    with pytest.raises(InputError, match="expected a file path"):
        read_log(42)


def test_truncated_parquet(tmp_path):
    path = write(make_frame(1000), tmp_path / "t.parquet")
    data = open(path, "rb").read()
    cut = tmp_path / "cut.parquet"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="cut.parquet: not a readable "
                       "Parquet file"):
        read_log(cut)


def test_truncated_gzip(tmp_path):
    path = write(make_frame(20000), tmp_path / "t.csv.gz")
    data = open(path, "rb").read()
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="cut.csv.gz: gzip .*truncated"):
        read_log(cut)
    plain = tmp_path / "plain.csv.gz"
    plain.write_bytes(b"time,Tp\n0,1\n")
    with pytest.raises(InputError, match="not a gzip-compressed CSV"):
        read_log(plain)


def test_csv_last_line_cut(tmp_path):
    path = tmp_path / "cut.csv"
    text = make_frame(100).to_csv(index=False)
    path.write_text(text[: text.rstrip().rfind(",") - 3])
    log = read_log(path)
    assert log.rows == 100 and len(log) in (99, 100)
    assert any("truncated" in w or "text" in w for w in log.warnings)
    path.write_text(text.rstrip()[:-25])
    log = read_log(path)
    assert any("last line is cut" in w and "row 100 (line 101)" in w
               for w in log.warnings)


def test_broken_lines_refused(tmp_path):
    path = tmp_path / "bad.csv"
    lines = make_frame(100).to_csv(index=False).splitlines()
    lines[10:30] = [ln.rsplit(",", 2)[0] for ln in lines[10:30]]
    path.write_text("\n".join(lines))
    with pytest.raises(InputError, match=r"row 10: 20 of 100 lines have the "
                       r"wrong number of fields.*line 11"):
        read_log(path)


def test_unparseable_time(tmp_path):
    f = make_frame().astype({"time": object})
    f.loc[7, "time"] = "yesterday"
    log = read_log(write(f, tmp_path / "t.csv"))
    assert any("time: 1 of 200" in w and "'yesterday'" in w and "row 8" in w
               for w in log.warnings)
    f.loc[:, "time"] = "noon"
    with pytest.raises(InputError, match=r"column 'time', row 1: 200 of 200 "
                       "time value.*expected float seconds"):
        read_log(write(f, tmp_path / "t.csv"))


def test_ambiguous_local_time_refused(tmp_path):
    f = make_frame(40)
    f["time"] = pd.date_range("2024-03-31 02:00", periods=40, freq="100ms")
    with pytest.raises(InputError, match="time zone 'Europe/Paris'"):
        read_log(write(f, tmp_path / "dst.csv"), tz="Europe/Paris")


def test_outlier_timestamp_refused(tmp_path):
    f = make_frame(100)
    f.loc[50, "time"] = 1e9
    with pytest.raises(InputError, match="largest jump.*wrong"):
        read_log(f)


def test_non_numeric_time_type():
    f = make_frame().assign(time=True)
    with pytest.raises(InputError):
        read_log(f)


# =========================================================================
# configuration
# =========================================================================
def test_config_roundtrip():
    cfg = LogConfig(mapping={"Tp": "TI-101.PV", "time": "ts"},
                    units={"Tp": "K", "pc1": "%"},
                    percent_span={"pc1": (2e4, 1e5)}, tz="Europe/Paris",
                    layout="long", max_gap_s=10.0, good_quality=("Good", "0"))
    table = cfg.to_table()
    assert table["percent_span"] == {"pc1": [2e4, 1e5]}
    assert parse_log_table(table) == cfg
    assert parse_log_table({}) == LogConfig()
    assert cfg.time_source == "ts"


@pytest.mark.parametrize("table, match", [
    ({"max_gap": 5}, r"unknown key 'max_gap' \(did you mean 'max_gap_s'\?\)"),
    ({"layout": "tall"}, r"layout = 'tall'.*'auto', 'wide', 'long'"),
    ({"units": {"Tp": "Kelvinn"}}, r"units.Tp = 'Kelvinn'.*'degC', 'K'"),
    ({"units": {"pc1": "%"}}, r"percent_span"),
    ({"units": {"Tpp": "K"}}, r"'Tpp'.*did you mean 'Tp'"),
    ({"mapping": {"Tp": ""}}, r"mapping.Tp"),
    ({"mapping": "Tp"}, r"expected a table"),
    ({"tz": "Mars/Olympus"}, r"tz = 'Mars/Olympus'.*IANA"),
    ({"max_gap_s": -1}, r"max_gap_s = -1"),
    ({"max_bad_fraction": 2}, r"max_bad_fraction"),
    ({"percent_span": {"pc1": [1, 1]}}, r"percent_span.pc1"),
    ({"decimal": ","}, r"decimal"),
    ({"time_unit": "h"}, r"time_unit = 'h'"),
])
def test_config_errors(table, match):
    with pytest.raises(ConfigError, match=match):
        parse_log_table(table)


def test_parse_map_option():
    assert parse_map_option("Tp=TI-101.PV") == ("Tp", "TI-101.PV")
    assert parse_map_option(" pc1 = A=B ") == ("pc1", "A=B")
    for bad, match in (("Tp", "CANONICAL=SOURCE"), ("Tx=1", "did you mean"),
                       ("Tp=", "empty source")):
        with pytest.raises(ConfigError, match=match):
            parse_map_option(bad)
    assert LogConfig(units={"Tp": "kelvin"}).units == {"Tp": "K"}
