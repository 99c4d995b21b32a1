"""Batch processing: discovery, windows, summary/index, errors, crashes, kill -9 + resume, Dask."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import unquote

import pandas as pd
import pytest
from click.testing import CliRunner

from rcatool.engine.batch import (SUMMARY_COLUMNS, TIMING_COLUMNS, default_overlap, parse_duration,
                           plan_windows)
from rcatool.cli import cli
from rcatool.errors import ConfigError
from rcatool.io.inputs import discover, partitions_of, safe_name
from rcatool.model.simulate import FaultSpec, Scenario, simulate, write_simulation

DURATION = 120.0
#: (file, fault or None): short logs, half of them faulty
LOGS = [
    ("a_healthy.parquet", None),
    ("b_faulty.parquet", FaultSpec("process", "pressure_drop", 55.0, 40e3)),
    ("c_healthy.csv", None),
    ("d_faulty.csv.gz", FaultSpec("utility", "pressure_drop", 50.0, 30e3)),
    ("sub/e_faulty.parquet", FaultSpec("process", "pressure_drop", 60.0, 30e3)),
    ("sub/f_healthy.parquet", None),
    ("sub/g_faulty.parquet", FaultSpec("utility", "pressure_drop", 45.0, 40e3)),
    ("sub/deeper/h_healthy.parquet", None),
]


def _write_log(path: Path, fault, seed: int, duration: float = DURATION, **kw) -> Path:
    scen = Scenario(duration=duration, noise=0.02, excitation="steps", seed=seed,
                    faults=(fault,) if fault else (), **kw)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_simulation(simulate(scen), path)
    return path


@pytest.fixture(scope="module")
def logs_dir(tmp_path_factory) -> Path:
    """8 short simulated logs (4 faulty) in nested directories, truth files beside them."""
    root = tmp_path_factory.mktemp("logs")
    for i, (name, fault) in enumerate(LOGS):
        _write_log(root / name, fault, seed=i)
    return root


def _batch(args, code=None, env=None):
    result = CliRunner().invoke(cli, ["batch", *map(str, args)], env=env)
    if code is not None:
        assert result.exit_code == code, (result.output, result.exception)
        assert "Traceback" not in result.output
    return result


def _rows(out: Path) -> pd.DataFrame:
    df = pd.read_parquet(out / "summary.parquet")
    return df.drop(columns=list(TIMING_COLUMNS)).sort_values(["unit", "valve"]) \
        .reset_index(drop=True)


@pytest.fixture(scope="module")
def clean_run(logs_dir, tmp_path_factory) -> Path:
    """An uninterrupted local run on logs_dir (-j 2, JSON reports)."""
    out = tmp_path_factory.mktemp("clean") / "out"
    _batch([logs_dir, "-o", out, "-j", 2, "--format", "json", "-q"], code=0)
    return out


# =========================================================================== small parts

def test_parse_duration():
    assert parse_duration("1h") == 3600
    assert parse_duration("1d") == 86400
    assert parse_duration("30min") == 1800
    assert parse_duration("600s") == 600
    assert parse_duration("1h30min") == 5400
    assert parse_duration("90") == 90
    for bad in ("", "abc", "10 parsecs", "0s", "-5s"):
        with pytest.raises(ConfigError, match="duration"):
            parse_duration(bad)


def test_plan_windows_cover_the_log_with_overlap():
    dt = 0.1
    wins = plan_windows(9001, dt, 600.0, 395.0)
    assert wins == [(0, 6000), (2050, 8050), (3001, 9001)]
    assert plan_windows(5000, dt, 600.0, 395.0) == [(0, 5000)]
    # consecutive windows overlap by at least the requested overlap, the last ends the log
    wins = plan_windows(864001, 1.0, 3600.0, default_overlap(3600.0))
    assert wins[0][0] == 0 and wins[-1][1] == 864001
    for (a0, b0), (a1, b1) in zip(wins, wins[1:]):
        assert b0 - a1 >= default_overlap(3600.0) - 1


def test_default_overlap_covers_baseline_warmup_and_fit():
    assert default_overlap(3600.0) == pytest.approx(900 + 5 + 180 + 60)
    assert default_overlap(86400.0) == pytest.approx(3600 + 5 + 180 + 60)
    assert default_overlap(600.0) >= 180.0


def test_discovery_skips_truth_hidden_and_own_outputs(tmp_path):
    ds = tmp_path / "plant"
    _write_log(ds / "date=2026-03-01" / "part-0.parquet", None, seed=0, duration=20.0)
    shutil.copy(ds / "date=2026-03-01" / "part-0.parquet", ds / "date=2026-03-02.parquet")
    (ds / "date=2026-03-03").mkdir()
    (ds / "date=2026-03-03" / "part-0.csv").write_text("time,Tp\n")
    (ds / "_common_metadata").write_text("x")
    (ds / ".hidden.parquet").write_text("x")
    (ds / "notes.txt").write_text("x")
    old_out = ds / "old_batch"
    (old_out / "reports").mkdir(parents=True)
    (old_out / ".rcatool-batch").write_text("")
    (old_out / "summary.csv").write_text("x")
    files = discover([ds, tmp_path / "missing.csv"])
    names = [f.name for f in files]
    assert names == ["missing.csv", "date=2026-03-01__part-0.parquet",
                     "date=2026-03-02.parquet", "date=2026-03-03__part-0.csv"]
    assert files[1].partitions == {"date": "2026-03-01"}
    assert not files[0].exists and all(f.exists for f in files[1:])
    assert partitions_of("x/site=A%20B/date=1/f.parquet") == {"site": "A B", "date": "1"}
    assert safe_name("a b/c?.csv") == "a_b__c_.csv"


# =========================================================================== mixed inputs

@pytest.mark.slow
def test_mixed_good_and_broken_inputs(logs_dir, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for name in ("b_faulty.parquet", "d_faulty.csv.gz"):
        shutil.copy(logs_dir / name, src / Path(name).name)
    hive = src / "plant=p1" / "date=2026-03-01"
    hive.mkdir(parents=True)
    shutil.copy(logs_dir / "sub" / "f_healthy.parquet", hive / "part-0.parquet")
    data = (logs_dir / "sub" / "e_faulty.parquet").read_bytes()
    (src / "truncated.parquet").write_bytes(data[: len(data) // 2])
    (src / "image.csv").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    frame = pd.read_csv(logs_dir / "c_healthy.csv").drop(columns=["pc2"])
    frame.to_csv(src / "no_pc2.csv", index=False)
    out = tmp_path / "out"
    res = _batch([src, "-o", out, "-j", 2], code=3)
    assert "4 error" not in res.output and "3 error(s)" in res.output

    df = pd.read_parquet(out / "summary.parquet")
    csv = pd.read_csv(out / "summary.csv")
    assert len(df) == len(csv) == 3 * 2 + 3
    assert list(df.columns) == list(SUMMARY_COLUMNS[:4]) + ["date", "plant"] + \
        list(SUMMARY_COLUMNS[4:])
    err = df[df.status == "error"].set_index("input_name")
    assert sorted(err.index) == ["image.csv", "no_pc2.csv", "truncated.parquet"]
    assert (err.error_kind == "input").all()
    assert "pc2" in err.loc["no_pc2.csv", "error"]
    assert "image.csv" in err.loc["image.csv", "error"]
    assert err.loc["truncated.parquet", "error"]
    assert err.valve.isna().all()
    ok = df[df.status != "error"]
    assert (ok.error == "").all() and ok.input_sha256.str.len().eq(64).all()
    faulty = ok[ok.status == "faulty"].set_index("input_name")
    assert sorted(faulty.index) == ["b_faulty.parquet", "d_faulty.csv.gz"]
    assert faulty.loc["b_faulty.parquet", "valve"] == "process"
    assert faulty.loc["b_faulty.parquet", "cause"] == "pressure_drop"
    assert faulty.loc["b_faulty.parquet", "estimated_change"] == pytest.approx(40e3, rel=0.1)
    assert 55.0 <= faulty.loc["b_faulty.parquet", "detection_time_s"] < 60.0
    assert faulty.loc["d_faulty.csv.gz", "valve"] == "utility"
    part = ok[ok.input_name == "plant=p1__date=2026-03-01__part-0.parquet"]
    assert (part.date == "2026-03-01").all() and (part.plant == "p1").all()
    assert (part.partitions == "plant=p1/date=2026-03-01").all()

    # reports: the same files as diagnose --output, per input
    for name in ok.input_name.unique():
        assert (out / "reports" / name / "report.json").is_file()
        assert (out / "reports" / name / "report.html").is_file()
        rep = json.loads((out / "reports" / name / "report.json").read_text())
        assert rep["schema"] == "rcatool.report/1"

    # index.html: every input in the table data, paths relative to the input, errors listed,
    # the two faulty logs on the work list, relative links that resolve, nothing external
    page = (out / "index.html").read_text()
    data = json.loads(re.search(r'<script type="application/json" id="batch-data">(.*?)</script>',
                                page, re.S).group(1))
    assert len(data["units"]) == 6
    assert sorted(u[5] for u in data["units"]) == ["error"] * 3 + ["faulty"] * 2 + ["healthy"]
    assert sorted(u[0] for u in data["units"]) == sorted(
        ["b_faulty.parquet", "d_faulty.csv.gz", "image.csv", "no_pc2.csv", "truncated.parquet",
         "plant=p1/date=2026-03-01/part-0.parquet"])
    assert str(src) not in page and str(tmp_path) not in page
    errors = page[page.index('id="errors-section"'):]
    assert "Errors <span class=\"count\">(3)</span>" in page
    for name in ["truncated.parquet", "image.csv", "no_pc2.csv"]:
        assert f"<code>{name}</code> <span class=\"kind\">input</span>" in errors
    work = page[page.index('id="worklist"'):page.index('id="timeline-section"')]
    faulty_rows = ok[ok.status == "faulty"]
    assert re.findall(r'<tr class="work" data-valve="(\w+)" data-cause="(\w+)"', work) == \
        sorted(zip(faulty_rows.valve, faulty_rows.cause))
    links = re.findall(r'href="([^"]+)"', page)
    assert not [u for u in links if "://" in u]
    assert "<script src" not in page and "<link" not in page
    report_links = {u[6] for u in data["units"] if u[6]}
    assert len(report_links) == 3
    for u in report_links | {unquote(x) for x in links if x.endswith("report.html")}:
        assert (out / unquote(u)).is_file()
    man = json.loads((out / "manifest.json").read_text())
    assert man["counts"] == {"faulty": 2, "healthy": 1, "undetermined": 0, "error": 3}


def test_no_inputs_is_a_usage_error(tmp_path):
    (tmp_path / "empty").mkdir()
    res = _batch([tmp_path / "empty", "-o", tmp_path / "out"], code=2)
    assert "no log files found" in res.output


# =========================================================================== windows

@pytest.mark.slow
def test_window_finds_a_fault_at_a_window_edge(tmp_path):
    # 900 s log, fault 10 s before the end of the first 600 s window
    log = _write_log(tmp_path / "long.parquet", FaultSpec("process", "pressure_drop", 590.0, 40e3),
                     seed=3, duration=900.0)
    out = tmp_path / "out"
    _batch([log, "-o", out, "-j", 2, "--window", "600s", "--format", "json", "-q"], code=0)
    df = pd.read_parquet(out / "summary.parquet")
    wins = df.drop_duplicates("window").sort_values("window")
    assert list(wins.window) == [0, 1, 2]
    assert list(wins.window_start_s) == pytest.approx([0.0, 205.0, 300.1])
    assert list(wins.window_end_s) == pytest.approx([599.9, 804.9, 900.0])
    hits = df[(df.status == "faulty") & (df.valve == "process")]
    assert len(hits) >= 1
    # times in the original log's time, not the window's
    assert hits.detection_time_s.between(590.0, 600.0).all()
    assert (hits.cause == "pressure_drop").any()
    assert not (df[df.valve == "utility"].status == "faulty").any()
    first = hits.sort_values("window").iloc[0]
    rep = json.loads((out / first.report).read_text())
    assert rep["valves"][0]["detection"]["time_s"] == pytest.approx(first.detection_time_s)


def test_window_shorter_than_baseline_and_fit_is_refused(tmp_path):
    log = _write_log(tmp_path / "x.parquet", None, seed=0, duration=20.0)
    res = _batch([log, "-o", tmp_path / "out", "--window", "200s"], code=2)
    assert "too short" in res.output


# =========================================================================== crash, resume

@pytest.mark.slow
def test_worker_crash_is_recorded_and_the_rest_continues(logs_dir, tmp_path):
    inputs = [logs_dir / "a_healthy.parquet", logs_dir / "c_healthy.csv",
              logs_dir / "sub" / "f_healthy.parquet", logs_dir / "sub" / "deeper" / "h_healthy.parquet"]
    out = tmp_path / "out"
    res = _batch([*inputs, "-o", out, "-j", 2, "--format", "json"], code=4,
                 env={"RCATOOL_TEST_CRASH_ON": "c_healthy.csv"})
    assert "1 error(s)" in res.output
    df = pd.read_parquet(out / "summary.parquet").set_index("input_name")
    crash = df.loc["c_healthy.csv"]
    assert crash.status == "error" and crash.error_kind == "crash"
    assert "crashed" in crash.error and "exit code 1" in crash.error
    assert (df.drop("c_healthy.csv").status == "healthy").all()
    assert len(df) == 1 + 3 * 2
    # a resumed run retries only the crashed unit
    res = _batch([*inputs, "-o", out, "-j", 2, "--format", "json", "--resume"], code=0)
    assert "3 from an earlier run" in res.output
    df = pd.read_parquet(out / "summary.parquet")
    assert (df.status == "healthy").all() and len(df) == 8


@pytest.mark.slow
def test_resume_reruns_changed_inputs(logs_dir, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(logs_dir / "a_healthy.parquet", src / "one.parquet")
    shutil.copy(logs_dir / "c_healthy.csv", src / "two.csv")
    out = tmp_path / "out"
    _batch([src, "-o", out, "--format", "json", "-j", 1], code=0)
    shutil.copy(logs_dir / "b_faulty.parquet", src / "one.parquet")
    res = _batch([src, "-o", out, "--format", "json", "-j", 1, "--resume"], code=0)
    assert "1 from an earlier run" in res.output
    df = pd.read_parquet(out / "summary.parquet").set_index(["input_name", "valve"])
    assert df.loc[("one.parquet", "process"), "status"] == "faulty"
    # other settings: nothing is reused
    res = _batch([src, "-o", out, "--format", "json", "-j", 1, "--resume",
                  "--false-alarm-rate", "0.01"], code=0)
    assert "earlier run" not in res.output
    # every unit resumed: the overview page still has the faulty unit's episode from its record
    page_before = (out / "index.html").read_text()
    res = _batch([src, "-o", out, "--format", "json", "-j", 1, "--resume",
                  "--false-alarm-rate", "0.01"], code=0)
    assert "2 from an earlier run" in res.output
    work = re.findall(r'<tr class="work" data-valve="(\w+)"', (out / "index.html").read_text())
    assert work == ["process"] and work == re.findall(r'<tr class="work" data-valve="(\w+)"',
                                                      page_before)
    # a record of the previous schema (no overview) is re-run, not misread
    rec_path = out / "units" / "one.parquet.json"
    rec = json.loads(rec_path.read_text())
    assert rec["schema"] == "rcatool.batch-unit/2" and rec["overview"]["episodes"]
    rec["schema"] = "rcatool.batch-unit/1"
    del rec["overview"]
    rec_path.write_text(json.dumps(rec))
    res = _batch([src, "-o", out, "--format", "json", "-j", 1, "--resume",
                  "--false-alarm-rate", "0.01"], code=0)
    assert "1 from an earlier run" in res.output
    assert json.loads(rec_path.read_text())["schema"] == "rcatool.batch-unit/2"


def _records(units: Path) -> list[Path]:
    return [p for p in units.glob("*.json") if not p.name.startswith(".")]


@pytest.mark.slow
def test_kill9_then_resume_equals_an_uninterrupted_run(logs_dir, clean_run, tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "rcatool", "batch", str(logs_dir), "-o", str(out), "-j", "2",
           "--format", "json", "-q"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    units = out / "units"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if units.is_dir() and _records(units):
                break
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # parent and workers, like a machine crash
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the batch finished before it could be killed"
    done_before = len(_records(units))
    assert 1 <= done_before < len(LOGS)
    assert not (out / "summary.parquet").exists()
    res = _batch([logs_dir, "-o", out, "-j", 2, "--format", "json", "--resume"], code=0)
    assert "from an earlier run" in res.output
    pd.testing.assert_frame_equal(_rows(out), _rows(clean_run))
    assert len(_rows(out)) == 2 * len(LOGS)
    for d in (out, clean_run):
        assert not [p for p in d.rglob("*.tmp*")], "temporary files left behind"


# =========================================================================== dask

@pytest.mark.slow
def test_dask_executor_matches_the_local_run(logs_dir, clean_run, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "out"
        _batch([logs_dir, "-o", out, "--executor", "dask", "--scheduler",
                cluster.scheduler_address, "--format", "json", "-q"], code=0)
    pd.testing.assert_frame_equal(_rows(out), _rows(clean_run))


@pytest.mark.slow
def test_clean_run_summary(clean_run, logs_dir):
    df = pd.read_parquet(clean_run / "summary.parquet")
    assert len(df) == 16 and (df.error == "").all()
    by = df[df.status == "faulty"].groupby("input_name").valve.first().to_dict()
    expect = {safe_name(n): f.valve for n, f in LOGS if f}
    assert by == expect
    assert not df.input.str.contains("truth").any()
