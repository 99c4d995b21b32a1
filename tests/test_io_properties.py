"""Property tests: random corruptions give a valid LogData or an InputError."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rcatool.errors import InputError
from rcatool.io.reader import LogData, read_log
from rcatool.io.logconfig import LogConfig

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])
STATES = ["I/O Timeout", "Shutdown", "Bad Input", "Calc Failed", "", "nan",
          "inf", "-1e999", "1,5", "  ", "NULL"]
COLUMNS = ["time", "Tp", "Tu", "pc1", "pc2"]
LIMITS = {"pc1": (0.0, 2.4e6), "pc2": (0.0, 2.0e6)}


def base_frame(n: int, stamps: bool) -> pd.DataFrame:
    rng = np.random.default_rng(n)
    frame = pd.DataFrame({
        "time": np.arange(n) * 0.1,
        "Tp": 25 + 0.1 * rng.standard_normal(n),
        "Tu": 20.7 + 0.1 * rng.standard_normal(n),
        "pc1": 1.2e6 + 1e3 * rng.standard_normal(n),
        "pc2": 1.0e6 + 1e3 * rng.standard_normal(n),
    })
    if stamps:
        frame["time"] = pd.date_range("2024-05-01", periods=n, freq="100ms")
    return frame


# -- row-level corruptions ---------------------------------------------------
def pick_column(f, data, signals_only=False):
    names = [c for c in f.columns if c != "time" or not signals_only]
    return data.draw(st.sampled_from(names)) if names else None


def op_delete(f, data):
    idx = data.draw(st.lists(st.integers(0, len(f) - 1), max_size=10))
    return f.drop(index=f.index[sorted(set(idx))])


def op_duplicate(f, data):
    i = data.draw(st.integers(0, len(f) - 1))
    return pd.concat([f.iloc[: i + 1], f.iloc[[i]], f.iloc[i + 1:]])


def op_swap(f, data):
    i, j = data.draw(st.integers(0, len(f) - 1)), data.draw(
        st.integers(0, len(f) - 1))
    order = list(range(len(f)))
    order[i], order[j] = order[j], order[i]
    return f.iloc[order]


def op_shuffle(f, data):
    seed = data.draw(st.integers(0, 2**16))
    return f.sample(frac=1.0, random_state=seed)


def op_state(f, data):
    col = pick_column(f, data)
    if col is None:
        return f
    idx = data.draw(st.lists(st.integers(0, len(f) - 1), min_size=1,
                             max_size=len(f)))
    g = f.astype({col: object})
    g.iloc[sorted(set(idx)), g.columns.get_loc(col)] = data.draw(
        st.sampled_from(STATES))
    return g


def op_nan(f, data):
    col = pick_column(f, data, signals_only=True)
    if col is None:
        return f
    idx = data.draw(st.lists(st.integers(0, len(f) - 1), min_size=1,
                             max_size=len(f)))
    g = f.copy()
    g.iloc[sorted(set(idx)), g.columns.get_loc(col)] = data.draw(
        st.sampled_from([np.nan, np.inf, -np.inf, 1e300]))
    return g


def op_drop_column(f, data):
    if len(f.columns) < 2:
        return f
    return f.drop(columns=[data.draw(st.sampled_from(list(f.columns)))])


def op_gap(f, data):
    if len(f) < 2:
        return f
    if "time" not in f:
        return f
    i = data.draw(st.integers(1, len(f) - 1))
    g = f.copy()
    shift = data.draw(st.sampled_from([1.0, 30.0, 1e4]))
    col = g.columns.get_loc("time")
    if pd.api.types.is_datetime64_any_dtype(g["time"]):
        g.iloc[i:, col] = g["time"].iloc[i:] + pd.Timedelta(seconds=shift)
    elif pd.api.types.is_numeric_dtype(g["time"]):
        g.iloc[i:, col] = g["time"].iloc[i:] + shift
    return g


def op_scale(f, data):
    col = pick_column(f, data, signals_only=True)
    g = f.copy()
    if col is not None and pd.api.types.is_numeric_dtype(g[col]):
        g[col] = g[col] * data.draw(st.sampled_from([1e-3, 1e3, -1.0]))
    return g


ROW_OPS = [op_delete, op_duplicate, op_swap, op_shuffle, op_state, op_nan,
           op_drop_column, op_gap, op_scale]


# -- byte-level corruptions --------------------------------------------------
def corrupt_bytes(raw: bytes, data) -> bytes:
    kind = data.draw(st.sampled_from(["none", "truncate", "insert",
                                      "overwrite"]))
    if kind == "none" or not raw:
        return raw
    pos = data.draw(st.integers(0, len(raw)))
    if kind == "truncate":
        return raw[:pos]
    junk = data.draw(st.binary(min_size=1, max_size=40))
    if kind == "insert":
        return raw[:pos] + junk + raw[pos:]
    return raw[:pos] + junk + raw[pos + len(junk):]


def serialize(f: pd.DataFrame, path, fmt: str) -> None:
    if fmt == "parquet":
        g = f.copy()
        for col in g.columns:
            if g[col].dtype == object:
                g[col] = g[col].astype(str)
        g.to_parquet(path, index=False)
    elif fmt == "csv.gz":
        f.to_csv(path, index=False, compression="gzip")
    else:
        f.to_csv(path, index=False)


def check(log: LogData) -> None:
    n = len(log.time_s)
    assert isinstance(log, LogData) and n >= 1
    assert np.isfinite(log.dt) and log.dt > 0
    assert log.time_s.dtype == np.float64
    np.testing.assert_allclose(log.time_s, np.arange(n) * log.dt, rtol=0,
                               atol=1e-9 * max(1.0, n * log.dt))
    assert {"Tp", "Tu", "pc1", "pc2"} <= set(log.signals)
    for v in log.signals.values():
        assert v.dtype == np.float64 and v.shape == (n,)
        assert not np.isinf(v).any()
    assert log.segments and len(log.gaps) == len(log.segments) - 1
    prev = 0
    for a, b in log.segments:
        assert prev <= a < b <= n
        prev = b
    assert all(isinstance(w, str) for w in log.warnings)
    if log.t0 is not None:
        assert log.t0.tz is not None
        assert len(log.timestamps()) == n
    for i in range(len(log.segments)):
        seg = log.segment(i)
        assert len(seg.time_s) == log.segments[i][1] - log.segments[i][0]


def read_or_refuse(source, **kw):
    try:
        log = read_log(source, **kw)
    except InputError as exc:
        assert str(exc)
        return None
    check(log)
    return log


# -- properties ----------------------------------------------------------------
@SETTINGS
@given(data=st.data(), n=st.integers(1, 80), stamps=st.booleans(),
       fmt=st.sampled_from(["csv", "csv.gz", "parquet"]),
       ops=st.lists(st.sampled_from(ROW_OPS), max_size=4))
def test_corrupted_files(tmp_path, data, n, stamps, fmt, ops):
    frame = base_frame(n, stamps)
    for op in ops:
        if len(frame) == 0:
            break
        frame = op(frame, data)
    path = tmp_path / f"log.{fmt}"
    serialize(frame, path, fmt)
    path.write_bytes(corrupt_bytes(path.read_bytes(), data))
    read_or_refuse(path, pc_limits=data.draw(st.sampled_from([None, LIMITS])))


@SETTINGS
@given(data=st.data(), n=st.integers(1, 60),
       ops=st.lists(st.sampled_from(ROW_OPS), max_size=4))
def test_corrupted_frames(data, n, ops):
    frame = base_frame(n, data.draw(st.booleans()))
    for op in ops:
        if len(frame) == 0:
            break
        frame = op(frame, data)
    read_or_refuse(frame.reset_index(drop=True), pc_limits=LIMITS)


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@SETTINGS
@given(times=st.lists(finite_or_not, min_size=0, max_size=60),
       values=st.lists(finite_or_not, min_size=60, max_size=60),
       unit=st.sampled_from(["degC", "K", "degF"]))
def test_arbitrary_numbers(times, values, unit):
    n = len(times)
    frame = pd.DataFrame({"time": times, "Tp": values[:n], "Tu": 20.0,
                          "pc1": values[::-1][:n], "pc2": 1e6})
    read_or_refuse(frame, config=LogConfig(units={"Tu": unit}))


@pytest.mark.slow
@SETTINGS
@given(data=st.data(), n=st.integers(20, 60),
       ops=st.lists(st.sampled_from([op_delete, op_duplicate, op_shuffle,
                                     op_state]), max_size=3))
def test_corrupted_long_layout(tmp_path, data, n, ops):
    wide = base_frame(n, stamps=False)
    parts = [pd.DataFrame({"tag": name, "time": wide.time, "value": wide[name],
                           "quality": "Good"}) for name in COLUMNS[1:]]
    frame = pd.concat(parts, ignore_index=True).rename(
        columns={"value": "Tp"})            # reuse the ops on the value column
    for op in ops:
        frame = op(frame, data) if len(frame) else frame
    frame = frame.rename(columns={"Tp": "value"})
    if "quality" in frame and len(frame):
        i = data.draw(st.integers(0, len(frame) - 1))
        frame.iloc[i, frame.columns.get_loc("quality")] = data.draw(
            st.sampled_from(["Bad", "0", "192", "", "Uncertain"]))
    path = tmp_path / "long.csv"
    frame.to_csv(path, index=False)
    path.write_bytes(corrupt_bytes(path.read_bytes(), data))
    read_or_refuse(path)


@pytest.mark.parametrize("fmt", ["csv", "csv.gz", "parquet"])
def test_every_truncation_point(tmp_path, fmt):
    """Cut a file at many byte offsets: never anything but an InputError."""
    path = tmp_path / f"t.{fmt}"
    serialize(base_frame(60, stamps=True), path, fmt)
    raw = path.read_bytes()
    for cut in np.unique(np.linspace(0, len(raw), 80).astype(int)):
        path.write_bytes(raw[:cut])
        read_or_refuse(path)
