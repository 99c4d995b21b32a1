"""Streaming diagnosis: chunk-size equivalence, episodes against the simulator's truth,
agreement with the in-memory path, the chunked reader and the command line."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from rcatool.model.simulate import FaultSpec, Scenario, simulate, simulate_chunks
from rcatool.engine.api import StreamSettings, diagnose_stream

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def _write(frame: pd.DataFrame, path) -> str:
    frame.to_parquet(path, index=False)
    return str(path)


def _record(tmp_path, name, *, duration, faults, seed, noise=0.02, excitation="steps"):
    scen = Scenario(duration=duration, rate=10.0, noise=noise, excitation=excitation,
                    faults=tuple(faults), seed=seed, substep_s=0.01)
    parts = [log for log, _ in simulate_chunks(scen, chunk_rows=200_000)]
    return _write(pd.concat(parts, ignore_index=True), tmp_path / f"{name}.parquet")


def _comparable(d) -> str:
    rep = d.to_report()
    rep["settings"].pop("elapsed_s", None)
    rep["settings"].pop("stream", None)
    return json.dumps(rep, sort_keys=True)


# ----------------------------------------------------------------------------- equivalence

@pytest.fixture(scope="module")
def two_hour(tmp_path_factory):
    """2 h: a pressure drop repaired after 2000 s, then a pneumatic leak that stays."""
    tmp = tmp_path_factory.mktemp("stream")
    faults = [FaultSpec("process", "pressure_drop", 3000.0, -20e3),
              FaultSpec("process", "pressure_drop", 5000.0, 20e3),
              FaultSpec("utility", "pneumatic_leak", 4000.0, -60e3)]
    return _record(tmp, "two_hour", duration=7200.0, faults=faults, seed=5)


@pytest.mark.slow
def test_same_report_for_any_chunk_size(two_hour):
    """One chunk holding the whole record (the in-memory run) = any chunking."""
    whole = diagnose_stream(two_hour, stream=StreamSettings(chunk_rows=10**9))
    ref = _comparable(whole)
    for rows in (7777, 30_001):
        assert _comparable(diagnose_stream(two_hour,
                                           stream=StreamSettings(chunk_rows=rows))) == ref
    # single-threaded valves give the same numbers as the two threads
    assert _comparable(diagnose_stream(two_hour, stream=StreamSettings(threads=1))) == ref


@pytest.mark.slow
def test_the_moves_examined_do_not_depend_on_the_chunk_size(two_hour, monkeypatch):
    """What the friction claims rest on, the moves scored in each valve's move test, is the
    same set with the same scores for any chunking (the alarms at 3000 s and 4000 s are
    followed by moves that a chunk ending just after the alarm has not scored yet)."""
    import rcatool.engine.api as api
    engines = []

    class Recording(api.Engine):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            engines.append(self)

    monkeypatch.setattr(api, "Engine", Recording)

    def examined(rows):
        diagnose_stream(two_hour, stream=StreamSettings(chunk_rows=rows))
        return [dict(ch.move.examined) for ch in engines[-1].channels]

    ref = examined(10**9)
    assert all(len(e) > 100 for e in ref)
    for rows in (1000, 7777):
        assert examined(rows) == ref, rows


@pytest.mark.slow
def test_repair_ends_the_episode_and_rearms(two_hour):
    d = diagnose_stream(two_hour)
    eps = {(e.valve, e.cause): e for e in d.episodes}
    dp = eps[("process", "pressure_drop")]
    assert abs(dp.onset_s - 3000.0) <= 1.0
    assert dp.end_s is not None and abs(dp.end_s - 5000.0) <= 1.0
    assert dp.estimated_change == pytest.approx(-20e3, rel=0.05)
    leak = eps[("utility", "pneumatic_leak")]
    assert leak.end_s is None and abs(leak.onset_s - 4000.0) <= 2.0
    assert leak.estimated_change == pytest.approx(-60e3, rel=0.1)
    assert len(d.episodes) == 2
    status = {v.valve: v.status for v in d.valves}
    assert status == {"process": "healthy", "utility": "faulty"}   # latest state
    assert d.valve("utility").root_cause.cause == "pneumatic_leak"


@pytest.mark.slow
def test_report_validates_with_episodes(two_hour):
    import jsonschema

    from rcatool.report.json import load_schema
    rep = diagnose_stream(two_hour).to_report()
    jsonschema.validate(rep, load_schema())
    ended = [e for e in rep["episodes"] if e["status"] == "ended"]
    assert len(ended) == 1 and ended[0]["end_s"] == pytest.approx(5000.0, abs=1.0)


# ----------------------------------------------------------------------------- episodes

@pytest.mark.slow
@pytest.mark.parametrize("seed", [11, 12])
def test_three_episodes_repaired_incipient_active(tmp_path, seed):
    """A 4-h record with one repaired, one incipient and one still-active fault."""
    faults = [FaultSpec("process", "pressure_drop", 5000.0, -20e3),
              FaultSpec("process", "pressure_drop", 7000.0, 20e3),
              FaultSpec("utility", "pneumatic_leak", 8000.0, -150e3, 2400.0),
              FaultSpec("process", "spring_stiffness", 12000.0, -1800.0)]
    path = _record(tmp_path, f"three{seed}", duration=14400.0, faults=faults, seed=seed)
    d = diagnose_stream(path)
    got = sorted((e.valve, e.cause) for e in d.episodes)
    assert got == [("process", "pressure_drop"), ("process", "spring_stiffness"),
                   ("utility", "pneumatic_leak")]
    ep = {e.cause: e for e in d.episodes}
    assert ep["pressure_drop"].end_s == pytest.approx(7000.0, abs=2.0)
    leak = ep["pneumatic_leak"]
    assert leak.kind == "incipient" and leak.end_s is None
    # the onset of a ramp is where the line through its growing sizes meets zero, no later
    # than the first confirming window placed it: within 10 % of the 2400-s ramp either
    # way (the first size is fitted on the ramp's first minutes only, and lags the ramp by
    # up to 10 kPa; measured: seed 11 188 s late, the first window's onset, seed 12 1 s)
    assert abs(leak.onset_s - 8000.0) <= 0.10 * 2400.0
    assert leak.estimated_change == pytest.approx(-150e3, rel=0.05)
    sizes = [p.estimated_change for p in leak.trend]
    assert len(sizes) >= 3 and abs(sizes[-1]) > abs(sizes[0])      # trended while growing
    spring = ep["spring_stiffness"]
    assert spring.end_s is None and abs(spring.onset_s - 12000.0) <= 1.0
    assert spring.estimated_change == pytest.approx(-1800.0, rel=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [21, 22])
def test_healthy_long_record_has_no_episode(tmp_path, seed):
    path = _record(tmp_path, f"healthy{seed}", duration=4 * 3600.0, faults=[], seed=seed)
    d = diagnose_stream(path)
    assert d.episodes == ()
    assert all(v.status == "healthy" for v in d.valves)


@pytest.mark.slow
def test_agrees_with_the_in_memory_path(tmp_path):
    """On a short log both engines find the same fault (times and sizes close)."""
    from rcatool.engine.api import diagnose
    scen = Scenario(duration=1200.0, noise=0.02, excitation="steps", seed=3, substep_s=0.01,
                    faults=(FaultSpec("utility", "spring_stiffness", 700.0, -300.0),))
    path = _write(simulate(scen).log, tmp_path / "short.parquet")
    mem, st = diagnose(path), diagnose_stream(path)
    for a, b in zip(mem.valves, st.valves):
        assert a.status == b.status
    rm, rs = mem.valve("utility").root_cause, st.valve("utility").root_cause
    assert rm.cause == rs.cause == "spring_stiffness"
    assert abs(rm.onset_s - rs.onset_s) <= 1.0
    assert rs.estimated_change == pytest.approx(rm.estimated_change, rel=0.05)
    assert [e.cause for e in mem.episodes] == [e.cause for e in st.episodes]


# ----------------------------------------------------------------------------- reader

@pytest.mark.slow
def test_csv_and_concatenated_files_equal_one_parquet(tmp_path, two_hour):
    frame = pd.read_parquet(two_hour)
    ref = _comparable(diagnose_stream(two_hour))
    csv = tmp_path / "rec.csv"
    frame.to_csv(csv, index=False)
    got = diagnose_stream(str(csv), stream=StreamSettings(chunk_rows=20_000))
    assert [(e.cause, e.onset_s, e.end_s) for e in got.episodes] == \
        [(e.cause, e.onset_s, e.end_s) for e in diagnose_stream(two_hour).episodes]
    parts = [_write(frame.iloc[a:a + 25_000], tmp_path / f"part{k}.parquet")
             for k, a in enumerate(range(0, len(frame), 25_000))]
    joined = diagnose_stream(parts)
    assert json.loads(_comparable(joined))["episodes"] == json.loads(ref)["episodes"]


@pytest.mark.slow
def test_gap_between_files_starts_a_new_segment(tmp_path):
    scen = Scenario(duration=1800.0, noise=0.02, excitation="steps", seed=4, substep_s=0.01)
    frame = simulate(scen).log
    a = _write(frame.iloc[:9000], tmp_path / "a.parquet")
    later = frame.iloc[9000:].copy()
    later["time"] += 600.0                       # 10 min missing between the files
    b = _write(later, tmp_path / "b.parquet")
    d = diagnose_stream([a, b])
    assert len(d.log.gaps) == 1 and d.log.gaps[0][1] - d.log.gaps[0][0] == pytest.approx(600.1)
    assert d.episodes == ()


def test_bad_row_in_a_later_chunk_names_file_and_row(tmp_path, two_hour):
    from rcatool.errors import InputError
    frame = pd.read_parquet(two_hour)
    frame["Tp"] = frame["Tp"].astype(object)
    frame.loc[50_000:, "Tp"] = "n/a"
    bad = tmp_path / "bad.csv"
    frame.to_csv(bad, index=False)
    with pytest.raises(InputError) as err:
        diagnose_stream(str(bad), stream=StreamSettings(chunk_rows=20_000))
    msg = str(err.value)
    assert "bad.csv" in msg and "Tp" in msg


@pytest.mark.slow
def test_time_going_back_between_files_is_an_error(tmp_path, two_hour):
    from rcatool.errors import InputError
    frame = pd.read_parquet(two_hour)
    a = _write(frame.iloc[30_000:40_000], tmp_path / "a.parquet")
    b = _write(frame.iloc[:10_000], tmp_path / "b.parquet")
    with pytest.raises(InputError, match="goes back"):
        diagnose_stream([a, b])


# ----------------------------------------------------------------------------- command line

@pytest.mark.slow
def test_cli_stream_writes_reports_and_json(tmp_path, two_hour):
    import jsonschema
    from click.testing import CliRunner

    from rcatool.cli import cli
    from rcatool.report.json import load_schema
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["diagnose", two_hour, "--stream", "--json", "-o", str(out)])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    jsonschema.validate(rep, load_schema())
    assert len(rep["episodes"]) == 2
    assert (out / "report.html").exists() and (out / "figures" / "fig-timeline.svg").exists()
    html = (out / "report.html").read_text()
    assert "Episodes" in html


@pytest.mark.slow
def test_cli_concat_directory_and_refusals(tmp_path, two_hour):
    from click.testing import CliRunner

    from rcatool.cli import cli
    frame = pd.read_parquet(two_hour)
    folder = tmp_path / "days"
    folder.mkdir()
    for k, a in enumerate(range(0, len(frame), 36_001)):
        _write(frame.iloc[a:a + 36_001], folder / f"day{k:02d}.parquet")
    r = CliRunner()
    res = r.invoke(cli, ["diagnose", str(folder), "--concat", "--json"])
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["episodes"]) == 2
    assert r.invoke(cli, ["diagnose", str(folder)]).exit_code == 2          # a directory
    res = r.invoke(cli, ["diagnose", two_hour, "--stream", "--no-calibrate", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["calibration"]["source"] == "none (nominal plant)"


def test_progress_bar_counts_rows():
    import io

    from rcatool.engine.progress import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True
    s = Tty()
    p = Progress(25_920_001, label="rows", stream=s)
    p.set(12_000_000)
    assert "12.0M/25.9M rows" in p.line()
    assert "ETA" in p.line()
    assert Progress(0, label="rows", stream=Tty()).line().startswith("0 rows")
    quiet = Progress(10, label="rows", stream=Tty(), quiet=True)
    assert not quiet.enabled


@pytest.mark.slow
def test_batch_stream_counts_episodes(tmp_path, two_hour):
    from rcatool.engine.batch import run_batch
    res = run_batch([two_hour], tmp_path / "out", stream=True, jobs=1, quiet=True)
    summary = pd.read_parquet(tmp_path / "out" / "summary.parquet").set_index("valve")
    assert summary.loc["process", "episodes"] == 1 and summary.loc["process", "episodes_ended"] == 1
    assert summary.loc["process", "status"] == "healthy"
    assert summary.loc["utility", "status"] == "faulty"
    assert summary.loc["utility", "cause"] == "pneumatic_leak"
    assert res.units == 1
    # windows through the same kernels: the window holding the repair sees it end
    run_batch([two_hour], tmp_path / "o2", stream=True, window_s=3600.0, jobs=1, quiet=True)
    win = pd.read_parquet(tmp_path / "o2" / "summary.parquet")
    proc = win[win.valve == "process"].sort_values("window")
    assert proc.episodes.sum() >= 1
    first = proc[proc.episodes > 0].iloc[0]
    assert first.window_start_s <= 3000.0 <= first.window_end_s


def _drift_reference(x, bn, nb):
    """Straightforward definition: x minus the median of the last nb block means."""
    out, meds, level = np.empty_like(x), [], np.nan
    for i in range(len(x)):
        out[i] = x[i] - level
        if (i + 1) % bn == 0:
            b = x[i + 1 - bn:i + 1]
            b = b[np.isfinite(b)]
            if b.size:
                meds.append(np.mean(b))
                level = np.median(meds[-nb:])
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drift_tracker_is_the_running_median_of_block_means(seed):
    from rcatool.diagnosis import kernels as K
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(12_000)
    x[rng.integers(0, x.size, 200)] = np.nan
    x[4000:] += 1.0
    out = np.empty_like(x)
    blk, ring, srt = np.zeros(20), np.zeros(120), np.zeros(120)
    meta = np.array([0.0, 0.0, 0.0, np.nan])
    for a in range(0, x.size, 3001):          # chunked
        K.drift_chunk(x[a:a + 3001], out[a:a + 3001], blk, ring, srt, meta, 10, 120)
    ref = _drift_reference(x, 10, 120)
    assert np.array_equal(np.isnan(out), np.isnan(ref))
    assert np.nanmax(np.abs(out - ref)) < 1e-12


def test_clean_chunk_checks_equal_numpy():
    """The reader's one-pass checks of a clean chunk equal the NumPy expressions."""
    from rcatool.io import chunks
    rng = np.random.default_rng(7)
    t = np.arange(5000) * 0.1 + rng.normal(0, 1e-9, 5000)
    for scale in (1.0, 1e-3):
        ts = t * scale
        assert chunks.step_deviation(t, scale, 0.1 * scale) == np.abs(np.diff(ts) - 0.1 * scale).max()
    ti = np.arange(0, 500_000, 100, dtype=np.int64)          # integer milliseconds
    assert chunks.step_deviation(ti, 1e-3, 0.1) == np.abs(np.diff(ti * 1e-3) - 0.1).max()
    for bad in (np.nan, np.inf):
        tb = t.copy()
        tb[77] = bad
        assert chunks.step_deviation(tb, 1.0, 0.1) == np.inf
    v = rng.uniform(10.0, 90.0, 5000)
    out = np.empty_like(v)
    assert chunks.copy_checked(v, out, 0.0, 100.0) and np.array_equal(out, v)
    assert chunks.copy_checked(v.astype(np.float32), out, 0.0, 100.0)
    assert np.array_equal(out, v.astype(np.float32).astype(float))
    for bad, lo, hi in ((np.nan, 0.0, 100.0), (np.inf, 0.0, np.inf), (-1.0, 0.0, 100.0),
                        (101.0, 0.0, 100.0)):
        vb = v.copy()
        vb[4321] = bad
        assert not chunks.copy_checked(vb, out, lo, hi)


def test_reader_fast_path_equals_the_full_reader(two_hour):
    """Clean chunks (read from Arrow without the full reader) equal read_log on them;
    the file hash (computed in a thread meanwhile) is the file's."""
    import hashlib

    import pyarrow.parquet as pq

    from rcatool.io.chunks import RecordReader
    from rcatool.io.reader import read_log
    from rcatool.io.logconfig import LogConfig
    cfg = LogConfig()
    reader = RecordReader(paths=[two_hour], config=cfg, pc_limits={}, chunk_rows=20_000)
    chunks = list(reader)
    assert reader._sources is not None         # the later chunks took the fast path
    frame = pq.read_table(two_hour).to_pandas()
    assert reader.rows == len(frame) and sum(len(c.log) for c in chunks) == len(frame)
    assert [c.new_segment for c in chunks] == [True] + [False] * (len(chunks) - 1)
    for c in chunks[1:]:
        ref = read_log(frame.iloc[c.first_row:c.first_row + len(c.log)], cfg)
        assert set(ref.signals) == set(c.log.signals)
        for k, v in ref.signals.items():
            assert np.array_equal(v, c.log.signals[k]), k
        assert c.start_s == pytest.approx(float(frame["time"].iloc[c.first_row]) -
                                          float(frame["time"].iloc[0]), abs=1e-9)
    with open(two_hour, "rb") as f:
        assert reader.sha256[two_hour] == hashlib.sha256(f.read()).hexdigest()


def test_reconstruct_kernel_equals_reconstruct_flows():
    from rcatool.diagnosis import kernels as K
    from rcatool.model.plant import default_plant
    from rcatool.model.process import reconstruct_flows
    p = default_plant().process
    rng = np.random.default_rng(4)
    n = 50_000
    Tp, Tu = 40 + 5 * rng.standard_normal(n), 25 + 5 * rng.standard_normal(n)
    dTp, dTu = rng.standard_normal(n), rng.standard_normal(n)
    Tp[::97] = p.Tpi + 0.01                        # ill-conditioned samples
    ref = reconstruct_flows(Tp, Tu, dTp, dTu, p, min_drive=0.5, max_flow=(1e-4, 1e-3))
    Fp, Fu = np.empty(n), np.empty(n)
    K.reconstruct_chunk(Tp, Tu, dTp, dTu, np.full(n, p.Tpi), np.full(n, p.Tui), p.Vp, p.Vu,
                        p.a, p.b, 0.5, 1e-4, 1e-3, Fp, Fu)
    np.testing.assert_array_equal(Fp, ref.Fp)
    np.testing.assert_array_equal(Fu, ref.Fu)


@pytest.mark.slow
def test_in_memory_log_through_the_stream_engine_matches_the_file(two_hour):
    from rcatool.engine.logs import load_log
    from rcatool.model.plant import default_plant
    from rcatool.engine.api import diagnose_log_streamed
    a = json.loads(_comparable(diagnose_stream(two_hour)))
    b = json.loads(_comparable(diagnose_log_streamed(load_log(two_hour, default_plant()))))
    assert a["episodes"] == b["episodes"] and a["valves"] == b["valves"]


def test_long_records_are_streamed_by_default(tmp_path):
    from rcatool.cli import STREAM_AUTO_ROWS, _long_record
    n = STREAM_AUTO_ROWS + 1
    long = _write(pd.DataFrame({"time": np.arange(n) * 0.1, "Tp": 30.0, "Tu": 20.0,
                                "pc1": 1.2e6, "pc2": 1.0e6}), tmp_path / "long.parquet")
    short = _write(pd.DataFrame({"time": np.arange(100) * 0.1, "Tp": 30.0, "Tu": 20.0,
                                 "pc1": 1.2e6, "pc2": 1.0e6}), tmp_path / "short.parquet")
    assert _long_record([long]) and not _long_record([short])


def test_quantiles_equal_scipy_stats():
    import scipy.stats

    from rcatool.diagnosis.detection import chi2_ppf, norm_isf
    for q in (0.01, 0.5, 0.99):
        for df in (1, 2.5, 10, 1e3, 1e6):
            assert chi2_ppf(q, df) == pytest.approx(scipy.stats.chi2.ppf(q, df), rel=1e-12)
    for p in (1e-12, 1e-6, 1e-3, 0.1, 0.5):
        assert norm_isf(p) == pytest.approx(scipy.stats.norm.isf(p), rel=1e-12, abs=1e-15)
