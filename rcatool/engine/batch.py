"""Diagnose many logs: a local process pool or a Dask cluster, resumable, crash-tolerant.

``run_batch(inputs, output_dir, ...) -> BatchResult`` finds the log files
(:mod:`rcatool.io.inputs`), cuts them into units of work (one per file, or
overlapping time windows of long logs), runs the engine (:func:`rcatool.engine.api.diagnose_log_streamed`)
on every unit in worker processes and writes::

    DIR/reports/<unit>/report.json|.md|.html   same files as ``diagnose --output``
    DIR/units/<unit>.json                        per-unit completion record (resume)
    DIR/summary.parquet, DIR/summary.csv         one row per (input, window, valve)
    DIR/index.html                               overview: work list, timeline, table
    DIR/manifest.json                            run settings and the list of units

Units of work
    Workers receive a small spec (paths, plant, settings) and return a small
    record (the summary rows), never data frames. Each worker writes its unit's
    reports and then, last, its record ``units/<unit>.json`` (atomically): the
    record is the commit point of the unit.

Faults
    A log that cannot be read or analysed gives a row with status ``error`` and
    the message; the batch goes on. A worker process that dies (segfault,
    ``os._exit``, SIGKILL, out-of-memory kill) is recorded for the unit it was
    running (error kind ``crash``) and a new worker takes over the remaining
    units: the local executor runs one single-process pool per slot, so a dead
    worker identifies its unit exactly and only that slot is rebuilt.

Resume
    With ``resume=True`` a unit is skipped when its record exists, its
    fingerprint (input path and SHA-256, tool version, plant config SHA-256,
    diagnosis settings, mapping, time zone, report formats and window) equals
    the current one, and every report file it lists is present with the same
    SHA-256. Since every file is written atomically and the record last, a run
    killed at any moment (``kill -9``) resumes to the same summary as an
    uninterrupted run. Crashed units have no record and are retried.

Windows
    ``window_s`` cuts each log into windows of that length overlapping by
    ``overlap_s`` (default :func:`default_overlap`: the window's baseline +
    detection warm-up + isolation fit window + a margin), so a fault that starts
    anywhere is at least once after a window's baseline with the full fit
    window after it. Each window is diagnosed on its own, with its own first
    part (``baseline_s``, default 25 % of the window, 10 s to 1 h) as the
    healthy baseline, and all times stay in the original log's time.
    Caveat: a window judges its data against its own baseline, so a fault that
    began in an earlier window and persists is in the later windows' baseline
    and they usually report ``healthy`` (or a later change): read an input's
    verdict as "faulty if any window is faulty", with the first faulty window
    giving the onset.

Test hook (test-only, never set it in production): the environment variable
``RCATOOL_TEST_CRASH_ON=<file name>`` (read by the parent process) makes the
worker that takes a unit of that input file kill itself with ``os._exit(1)``
(``<file name>:sigkill`` sends itself SIGKILL instead).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from rcatool.version import __version__
from rcatool.atomic import atomic_path, atomic_write_text
from rcatool.errors import ConfigError, InputError, RcaError
from rcatool.engine.executors import DaskExecutor, LocalExecutor, make_executor
from rcatool.io.inputs import OUTPUT_MARKER, InputFile, discover, file_sha256, input_root
from rcatool.report.batch_data import unit_overview
from rcatool.report.batch_index import unit_status, write_index

__all__ = ["run_batch", "BatchResult", "parse_duration", "default_overlap", "plan_windows",
           "window_log", "run_unit", "scan_log", "LocalExecutor", "DaskExecutor",
           "SUMMARY_COLUMNS", "TIMING_COLUMNS", "RECORD_SCHEMA", "MANIFEST_SCHEMA"]

#: Version 2 adds the unit's ``overview`` (episodes, warnings) the batch index page reads.
RECORD_SCHEMA = "rcatool.batch-unit/2"
MANIFEST_SCHEMA = "rcatool.batch/1"
SCAN_SCHEMA = "rcatool.batch-scan/1"

#: Columns of summary.parquet / summary.csv, in order (partition keys follow ``partitions``).
SUMMARY_COLUMNS: tuple[str, ...] = (
    "input", "input_name", "unit", "partitions",
    "window", "window_start_s", "window_end_s", "window_start_at", "window_end_at",
    "valve", "status", "cause", "parameter", "estimated_change", "unit_of_change",
    "relative_change", "detection_time_s", "detection_at", "onset_s", "onset_at",
    "confidence", "ambiguous_with", "warnings_count", "warnings", "error", "error_kind",
    "input_sha256", "report", "tool_version", "elapsed_s", "episodes", "episodes_ended",
    "change_std", "action")
#: Columns that depend on the run's timing (excluded when comparing runs).
TIMING_COLUMNS: tuple[str, ...] = ("elapsed_s",)

_FLOAT_COLS = {"window_start_s", "window_end_s", "estimated_change", "relative_change",
               "detection_time_s", "onset_s", "confidence", "elapsed_s", "change_std"}
_INT_COLS = {"window", "warnings_count", "episodes", "episodes_ended"}

_MARGIN_S = 60.0  # extra overlap beyond baseline + warm-up + fit window [s]


# =========================================================================== durations, windows

_DUR_UNITS = {"": 1.0, "s": 1.0, "sec": 1.0, "secs": 1.0, "second": 1.0, "seconds": 1.0,
              "m": 60.0, "min": 60.0, "mins": 60.0, "minute": 60.0, "minutes": 60.0,
              "h": 3600.0, "hr": 3600.0, "hour": 3600.0, "hours": 3600.0,
              "d": 86400.0, "day": 86400.0, "days": 86400.0}
_DUR_RX = re.compile(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*([a-zA-Z]*)")


def parse_duration(text: str | float) -> float:
    """``"1h"``, ``"1d"``, ``"30min"``, ``"600s"``, ``"1h30min"``, ``"90"`` -> seconds.

    Raises ConfigError for anything else, or a duration that is not > 0.
    """
    if isinstance(text, (int, float)):
        value = float(text)
    else:
        s = str(text).strip()
        pos, value = 0, 0.0
        while pos < len(s):
            m = _DUR_RX.match(s, pos)
            if not m or m.group(2).lower() not in _DUR_UNITS:
                raise ConfigError(f"duration {text!r}: expected e.g. 600s, 30min, 1h, 1d")
            value += float(m.group(1)) * _DUR_UNITS[m.group(2).lower()]
            pos = m.end()
        if not s:
            raise ConfigError("empty duration: expected e.g. 600s, 30min, 1h, 1d")
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"duration {text!r}: must be > 0")
    return value


def _fit_and_warmup_s(settings) -> float:
    from rcatool.engine.windows import FIT_AFTER_S, FIT_BEFORE_S
    return settings.detection.warmup_s + FIT_BEFORE_S + FIT_AFTER_S


def default_baseline(window_s: float) -> float:
    """The diagnosis' default baseline for a log of this length [s] (25 %, 10 s to 1 h)."""
    from rcatool.diagnosis.baseline import default_baseline_s
    return default_baseline_s(window_s)


def default_overlap(window_s: float, baseline_s: float | None = None, settings=None) -> float:
    """Overlap of consecutive windows [s] so no fault at an edge is lost.

    A window can detect and size a fault that starts after its baseline and
    warm-up and at least a fit window before its end; consecutive windows
    leave no gap between those ranges when the overlap is at least baseline +
    warm-up + fit window (60 s before + 120 s after the detection); a 60 s
    margin covers the detection delay. Never less than 3 minutes.
    """
    from rcatool.diagnosis.settings import DiagnoseSettings
    settings = settings or DiagnoseSettings()
    base = default_baseline(window_s) if baseline_s is None else baseline_s
    return max(180.0, base + _fit_and_warmup_s(settings) + _MARGIN_S)


def plan_windows(n: int, dt: float, window_s: float, overlap_s: float) -> list[tuple[int, int]]:
    """Sample ranges ``[a, b)`` of the windows of an ``n``-sample log with period ``dt``.

    Windows start every ``window_s - overlap_s``; the last one is aligned on the
    log's end (full length, overlapping its predecessor by at least
    ``overlap_s``). A log no longer than one window is one window.
    """
    wn = max(2, int(round(window_s / dt)))
    step = max(1, int(round((window_s - overlap_s) / dt)))
    if n <= wn:
        return [(0, n)]
    out = []
    a = 0
    while a + wn < n:
        out.append((a, a + wn))
        a += step
    last = n - wn
    if last > out[-1][0]:
        out.append((last, n))
    return out


def window_log(log, a: int, b: int):
    """Samples ``[a, b)`` of a :class:`rcatool.io.reader.LogData`, times kept in the log's own time.

    ``time_s`` is not restarted: detection times, onsets and figures of the
    window's diagnosis are in the original log's seconds (``t0`` unchanged).
    Segments and gaps are clipped to the window.
    """
    n = len(log)
    segs = log.segments or [(0, n)]
    new_segs = [(max(s, a) - a, min(e, b) - a) for s, e in segs if min(e, b) > max(s, a)]
    t_lo, t_hi = float(log.time_s[a]), float(log.time_s[b - 1])
    gaps = [(max(f, t_lo), min(t, t_hi)) for f, t in log.gaps if t > t_lo and f < t_hi]
    return dataclasses.replace(
        log, time_s=log.time_s[a:b].copy(), rows=b - a,
        signals={k: v[a:b].copy() for k, v in log.signals.items()},
        warnings=list(log.warnings), gaps=gaps, segments=new_segs or [(0, b - a)])


# =========================================================================== worker side

_LOG_CACHE: dict = {}


def _load(spec: dict):
    """The unit's log, cached per worker process (windows of one file share one read)."""
    from rcatool.engine.logs import load_log
    key = (spec["input"], spec["sha256"], json.dumps(spec["mapping"], sort_keys=True),
           spec["tz"], spec.get("time_format"), spec["plant"].config_sha256)
    if key in _LOG_CACHE:
        return _LOG_CACHE[key]
    _LOG_CACHE.clear()
    log = load_log(spec["input"], spec["plant"], mapping=spec["mapping"] or None, tz=spec["tz"],
                   time_format=spec.get("time_format"))
    _LOG_CACHE[key] = log
    return log


def _crash_hook(spec: dict) -> None:
    """Test-only: die like a crashed worker on the file named by RCATOOL_TEST_CRASH_ON."""
    target = spec.get("crash_on")
    if not target:
        return
    name, _, how = target.partition(":")
    if os.path.basename(spec["input"]) != name:
        return
    if how == "sigkill":
        import signal
        os.kill(os.getpid(), signal.SIGKILL)
    os._exit(1)


def _error_kind(exc: BaseException) -> str:
    if isinstance(exc, InputError):
        return "input"
    if isinstance(exc, ConfigError):
        return "config"
    return "internal"


def _error_text(exc: BaseException) -> str:
    if isinstance(exc, RcaError):
        return str(exc)
    return f"internal error ({type(exc).__name__}: {exc})"


def scan_log(spec: dict) -> dict:
    """Worker task: read a log and return its length, period and start time (window plan)."""
    _crash_hook(spec)
    try:
        log = _load(spec)
    except Exception as exc:  # every failure is data for the summary
        return {"ok": False, "error": _error_text(exc), "error_kind": _error_kind(exc),
                "sha256": spec["sha256"]}
    return {"ok": True, "n": len(log), "dt": float(log.dt), "sha256": log.sha256 or spec["sha256"],
            "t0": None if log.t0 is None else log.t0.isoformat()}


def _stamp(t0, t_s):
    if t0 is None or t_s is None:
        return None
    import pandas as pd
    return (t0 + pd.Timedelta(seconds=round(float(t_s), 3))).isoformat()


def _base_row(spec: dict) -> dict:
    row = {c: None for c in SUMMARY_COLUMNS}
    row.update(input=spec["display"], input_name=spec["name"], unit=spec["id"],
               partitions="/".join(f"{k}={v}" for k, v in spec["partitions"].items()),
               input_sha256=spec["sha256"], tool_version=__version__, error="", error_kind="",
               warnings_count=0, warnings="", ambiguous_with="", report="")
    w = spec.get("window")
    if w is not None:
        row["window"] = w["index"]
    return row


def _error_rows(spec: dict, message: str, kind: str, elapsed: float | None = None) -> list[dict]:
    row = _base_row(spec)
    row.update(status="error", error=message, error_kind=kind, elapsed_s=elapsed)
    return [row]


def _rows_from_report(spec: dict, d, report: dict, report_rel: str) -> list[dict]:
    log = d.log
    warnings = list(report["data_quality"]["warnings"])
    t_lo = float(log.time_s[0]) if len(log) else None
    t_hi = float(log.time_s[-1]) if len(log) else None
    rows = []
    for v in report["valves"]:
        det = v.get("detection") or {}
        rc = v.get("root_cause") or {}
        row = _base_row(spec)
        row.update(
            window_start_s=t_lo, window_end_s=t_hi,
            window_start_at=_stamp(log.t0, t_lo), window_end_at=_stamp(log.t0, t_hi),
            valve=v["valve"], status=v["status"], cause=rc.get("cause"),
            parameter=rc.get("parameter"), estimated_change=rc.get("estimated_change"),
            unit_of_change=rc.get("unit"), relative_change=rc.get("relative_change"),
            detection_time_s=det.get("time_s"), detection_at=det.get("at"),
            onset_s=rc.get("onset_s"), onset_at=rc.get("onset_at"),
            confidence=rc.get("confidence"),
            ambiguous_with=";".join(rc.get("ambiguous_with") or []),
            warnings_count=len(warnings), warnings=" | ".join(warnings),
            input_sha256=report["source"].get("sha256") or spec["sha256"], report=report_rel,
            episodes=sum(e["valve"] == v["valve"] for e in report.get("episodes", [])),
            episodes_ended=sum(e["valve"] == v["valve"] and e["status"] == "ended"
                               for e in report.get("episodes", [])),
            change_std=rc.get("change_std"), action=rc.get("action"))
        rows.append(row)
    return rows


def _write_unit_reports(d, out_dir: Path, formats) -> tuple[list[Path], str]:
    """Write the unit's reports; ('' or an error message). Falls back to report.json alone."""
    try:
        from rcatool.report.writer import write_reports
    except ImportError:  # pragma: no cover - writer not available
        write_reports = None
    if write_reports is not None:
        try:
            return list(write_reports(d, out_dir, formats)), ""
        except Exception as exc:
            problem = f"reports not written ({type(exc).__name__}: {exc}); report.json only"
    else:  # pragma: no cover
        problem = "" if tuple(formats) == ("json",) else "report writer unavailable; report.json only"
    from rcatool.report.json import write_report_json
    return [write_report_json(d.to_report(), out_dir / "report.json")], problem


def _record_path(output: str | Path, unit_id: str) -> Path:
    return Path(output) / "units" / f"{unit_id}.json"


def run_unit(spec: dict) -> dict:
    """Worker task: diagnose one unit, write its reports and record, return the record.

    Never raises for a bad log or a failed diagnosis: the error becomes the
    record's row. The record is written last (atomically): it marks the unit done.
    """
    _crash_hook(spec)
    t_start = time.perf_counter()
    out = Path(spec["output"])
    rec_path = _record_path(out, spec["id"])
    rep_dir = out / "reports" / spec["id"]
    try:
        rec_path.unlink()
    except FileNotFoundError:
        pass
    reports: dict[str, str] = {}
    overview = {"episodes": [], "warnings": []}
    try:
        settings = spec["settings"]
        w = spec.get("window")
        from rcatool.engine.api import diagnose_log_streamed, diagnose_stream
        if spec.get("stream") and w is None:
            # the whole file read in chunks, in bounded memory
            d = diagnose_stream(spec["input"], spec["plant"], settings,
                                mapping=spec["mapping"] or None, tz=spec["tz"],
                                time_format=spec.get("time_format"))
        else:
            log = _load(spec)
            if w is not None:   # a window, judged against its own first part
                log = window_log(log, w["a"], w["b"])
                settings = dataclasses.replace(settings, baseline_until_s=w["baseline_s"])
            d = diagnose_log_streamed(log, spec["plant"], settings,
                                      keep_all=not spec.get("stream"))
        report = d.to_report()
    except Exception as exc:
        shutil.rmtree(rep_dir, ignore_errors=True)
        rows = _error_rows(spec, _error_text(exc), _error_kind(exc))
        kind = rows[0]["error_kind"]
    else:
        if rep_dir.exists():  # a previous run's files (other formats, other figures)
            shutil.rmtree(rep_dir, ignore_errors=True)
        written, problem = _write_unit_reports(d, rep_dir, spec["formats"])
        reports = {p.relative_to(rep_dir).as_posix(): file_sha256(p) for p in written}
        main = "report.html" if "report.html" in reports else (
            "report.md" if "report.md" in reports else "report.json")
        rows = _rows_from_report(spec, d, report, f"reports/{spec['id']}/{main}")
        overview = unit_overview(report)
        kind = ""
        if problem:
            kind = "internal"
            for r in rows:
                r.update(error=problem, error_kind=kind)
    elapsed = time.perf_counter() - t_start
    for r in rows:
        r["elapsed_s"] = elapsed
    record = {"schema": RECORD_SCHEMA, "id": spec["id"], "fingerprint": spec["fingerprint"],
              "error_kind": kind, "reports": reports, "rows": rows, "overview": overview,
              "elapsed_s": elapsed, "finished_at": _now()}
    atomic_write_text(rec_path, json.dumps(record, indent=1, allow_nan=False) + "\n")
    return record


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# =========================================================================== the batch

@dataclass
class BatchResult:
    """What a batch did.

    Attributes
    ----------
    output : Path
    rows : list of dict
        The summary rows (columns :data:`SUMMARY_COLUMNS` + partition keys).
    units : int
        Units of work (files, or windows).
    skipped : int
        Units taken from a previous run (``resume``).
    counts : dict
        Units per outcome: faulty, healthy, undetermined, error.
    refused, crashed, internal : int
        Units refused as bad input / bad setting, lost to a crashed worker,
        hit by an internal error.
    """

    output: Path
    rows: list[dict]
    units: int
    skipped: int
    counts: dict
    refused: int = 0
    crashed: int = 0
    internal: int = 0
    elapsed_s: float = 0.0
    files: dict = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        """0 all processed; 3 some inputs refused (errors in the summary); 4 crash/internal."""
        if self.crashed or self.internal:
            return 4
        if self.refused:
            return 3
        return 0


def _settings_dict(settings) -> dict:
    from rcatool.diagnosis.result import jsonable
    return jsonable(settings.to_dict())


def _same(a, b) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def _valid_record(spec: dict) -> dict | None:
    """The unit's record if it is complete and matches the current fingerprint."""
    path = _record_path(spec["output"], spec["id"])
    try:
        rec = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("schema") != RECORD_SCHEMA:
        return None
    if not _same(rec.get("fingerprint"), spec["fingerprint"]) or not rec.get("rows"):
        return None
    rep_dir = Path(spec["output"]) / "reports" / spec["id"]
    for rel, sha in (rec.get("reports") or {}).items():
        if file_sha256(rep_dir / rel) != sha:
            return None
    kind = rec.get("error_kind") or ""
    if kind in ("internal", "crash"):
        return None  # retried: may be transient (memory, a lost worker)
    if kind == "" and not rec.get("reports"):
        return None
    return rec


def run_batch(inputs: Sequence[str], output: str | os.PathLike, *, plant=None, settings=None,
              mapping: dict | None = None, tz: str | None = None,
              time_format: str | None = None, formats=None,
              window_s: float | None = None, overlap_s: float | None = None,
              baseline_s: float | None = None, jobs: int | None = None,
              executor: str = "local", scheduler: str | None = None, resume: bool = False,
              quiet: bool = False, progress_stream=None, stream: bool = False) -> BatchResult:
    """Diagnose every log named by ``inputs`` into ``output``; see the module docstring.

    Parameters
    ----------
    inputs : sequence of str
        Files, globs, directories (searched recursively) or hive datasets.
    output : path
        Output directory (created).
    plant : Plant, path or None
    settings : DiagnoseSettings, optional
        ``baseline_until_s`` applies per file; with windows use ``baseline_s``.
    mapping, tz, time_format
        As for :func:`rcatool.engine.api.diagnose`.
    formats : iterable of str, optional
        Report formats (default: all, as ``diagnose --output``).
    window_s, overlap_s : float, optional
        Cut each log into windows [s] overlapping by ``overlap_s`` [s]
        (default :func:`default_overlap`).
    baseline_s : float, optional
        With windows: baseline length at each window's start [s] (default
        25 % of the window, 10 s to 1 h).
    jobs : int, optional
        Local worker processes (default: the CPUs available); with Dask and no
        scheduler, the LocalCluster's workers.
    executor : "local" or "dask"
    scheduler : str, optional
        Dask scheduler address (``tcp://host:8786``); None starts a LocalCluster.
    resume : bool
        Skip units completed by an earlier run with the same fingerprint.
    quiet : bool
        No progress bar.
    stream : bool
        Read each file in chunks in bounded memory (:func:`rcatool.engine.api.diagnose_stream`: every fault
        episode, the summary's ``episodes`` columns): each file whole in one pass
        in bounded memory, or, with windows, each window through the same kernels.

    Returns
    -------
    BatchResult
    """
    from rcatool.diagnosis.settings import DiagnoseSettings
    from rcatool.model.plant import Plant, default_plant, load_plant
    from rcatool.engine.progress import Progress
    from rcatool.report.writer import FORMATS, parse_formats

    t_run = time.perf_counter()
    if not isinstance(plant, Plant):
        plant = load_plant(plant) if plant is not None else default_plant()
    settings = settings or DiagnoseSettings()
    try:
        formats = parse_formats(list(formats)) if formats else FORMATS
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    mapping = dict(mapping or {})
    if executor not in ("local", "dask"):
        raise ConfigError(f"executor {executor!r}: expected 'local' or 'dask'")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"jobs = {jobs}: must be >= 1")
    win = None
    if window_s is not None:
        if settings.baseline_until_s is not None:
            raise ConfigError("with windows give the baseline length per window (baseline_s), "
                              "not baseline_until_s")
        base = default_baseline(window_s) if baseline_s is None else float(baseline_s)
        ov = default_overlap(window_s, base, settings) if overlap_s is None else float(overlap_s)
        need = base + settings.detection.warmup_s
        if base + _fit_and_warmup_s(settings) + _MARGIN_S >= window_s:
            raise ConfigError(f"window {window_s:g} s is too short: it must be longer than "
                              f"its baseline ({base:g} s) + warm-up and fit window "
                              f"({_fit_and_warmup_s(settings):g} s) + {_MARGIN_S:g} s; "
                              "use a longer --window")
        if not 0 <= ov < window_s:
            raise ConfigError(f"window overlap {ov:g} s must be >= 0 and shorter than the "
                              f"window ({window_s:g} s)")
        if ov < need:
            raise ConfigError(f"window overlap {ov:g} s is shorter than the baseline + warm-up "
                              f"({need:g} s): faults near window edges would be lost")
        win = {"length_s": float(window_s), "overlap_s": ov, "baseline_s": base}
    elif baseline_s is not None:
        raise ConfigError("baseline_s applies to windows; use settings.baseline_until_s")

    out = Path(output).resolve()
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--output {output}: exists and is not a directory")
    (out / "units").mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(out)
    marker = out / OUTPUT_MARKER
    if not marker.exists():
        atomic_write_text(marker, "rcatool batch output directory (not searched for inputs)\n")

    files = discover(inputs, exclude=[out])
    if not files:
        raise ConfigError("no log files found in " + ", ".join(map(str, inputs)) +
                          " (searched for *.parquet, *.csv, *.csv.gz)")
    hashes = {f.path: (file_sha256(f.path) if f.exists else None) for f in files}
    crash_on = os.environ.get("RCATOOL_TEST_CRASH_ON") or None
    common = {"tool_version": __version__, "plant_sha256": plant.config_sha256,
              "settings": _settings_dict(settings), "mapping": mapping, "tz": tz,
              "formats": list(formats), "stream": bool(stream)}
    if time_format is not None:   # only then: earlier runs' fingerprints stay valid
        common["time_format"] = time_format

    def spec_of(f: InputFile, window=None, sha=None) -> dict:
        sha = sha if sha is not None else hashes[f.path]
        uid = f.name if window is None else f"{f.name}__w{window['index']:03d}"
        fp = {**common, "input": f.abspath, "input_sha256": sha,
              "window": None if window is None else {**win, "index": window["index"],
                                                     "a": window["a"], "b": window["b"]}}
        return {"id": uid, "name": f.name, "input": f.abspath, "display": f.path,
                "partitions": dict(f.partitions), "sha256": sha, "window": window,
                "output": str(out), "plant": plant, "settings": settings, "mapping": mapping,
                "tz": tz, "time_format": time_format, "formats": list(formats),
                "fingerprint": fp, "crash_on": crash_on,
                "stream": bool(stream)}

    n_jobs = jobs or _cpu_count()
    ex = None
    records: dict[str, dict] = {}
    specs: list[dict] = []
    skipped = 0
    try:
        # ---- plan: one unit per file, or its windows (scan the logs' lengths)
        if win is None:
            specs = [spec_of(f) for f in files]
        else:
            scans: dict[str, dict] = {}
            to_scan = []
            for f in files:
                cached = _read_scan(out, f, common, hashes[f.path]) if resume else None
                if cached is not None:
                    scans[f.path] = cached
                else:
                    to_scan.append(f)
            if to_scan:
                ex = ex or make_executor(executor, scheduler, min(n_jobs, len(to_scan)))
                by_path = {f.path: f for f in to_scan}

                def scanned(key, res, fail):
                    if fail is not None:
                        res = {"ok": False, "error": fail[1], "error_kind": fail[0],
                               "sha256": hashes[key]}
                    scans[key] = res
                    if res["ok"]:
                        _write_scan(out, by_path[key], common, hashes[key], res)
                ex.map(scan_log, [(f.path, spec_of(f)) for f in to_scan], scanned)
            for f in files:
                res = scans[f.path]
                if not res["ok"]:
                    sp = spec_of(f)
                    specs.append(sp)
                    records[sp["id"]] = {"rows": _error_rows(sp, res["error"], res["error_kind"]),
                                         "error_kind": res["error_kind"], "fresh": True}
                    continue
                for k, (a, b) in enumerate(plan_windows(res["n"], res["dt"], win["length_s"],
                                                        win["overlap_s"])):
                    specs.append(spec_of(f, {"index": k, "a": a, "b": b,
                                             "baseline_s": win["baseline_s"]}))
        # ---- resume
        todo = []
        for sp in specs:
            if sp["id"] in records:
                continue
            rec = _valid_record(sp) if resume else None
            if rec is not None:
                for r in rec["rows"]:  # as spelled on this run's command line
                    r.update(input=sp["display"], input_name=sp["name"], unit=sp["id"],
                             partitions=_base_row(sp)["partitions"])
                records[sp["id"]] = rec
                skipped += 1
            else:
                todo.append(sp)
        # ---- run
        bar = Progress(len(specs), stream=progress_stream, quiet=quiet)
        bar.skip(len(specs) - len(todo))
        if todo:
            ex = ex or make_executor(executor, scheduler, min(n_jobs, len(todo)))
            by_id = {sp["id"]: sp for sp in todo}

            def finished(key, rec, fail):
                if fail is not None:
                    rec = {"rows": _error_rows(by_id[key], fail[1], fail[0]),
                           "error_kind": fail[0]}
                rec["fresh"] = True
                records[key] = rec
                bar.update(error=rec["rows"][0].get("status") == "error")
            ex.map(run_unit, [(sp["id"], sp) for sp in todo], finished)
        bar.close()
    finally:
        if ex is not None:
            ex.close()

    # ---- summary
    rows = []
    counts = {"faulty": 0, "healthy": 0, "undetermined": 0, "error": 0}
    refused = crashed = internal = 0
    part_keys = sorted({k for f in files for k in f.partitions})
    for sp in specs:
        rec = records[sp["id"]]
        kind = rec.get("error_kind") or ""
        refused += kind in ("input", "config")
        crashed += kind == "crash"
        internal += kind == "internal"
        counts[unit_status(rec["rows"])] += 1
        for r in rec["rows"]:
            r = {c: r.get(c) for c in SUMMARY_COLUMNS}
            for k in part_keys:
                r[_part_col(k)] = sp["partitions"].get(k)
            rows.append(r)
    columns = _columns(part_keys)
    paths = {"summary_parquet": out / "summary.parquet", "summary_csv": out / "summary.csv",
             "index": out / "index.html", "manifest": out / "manifest.json"}
    write_summary(rows, columns, paths["summary_parquet"], paths["summary_csv"])
    overviews = {sp["id"]: records[sp["id"]].get("overview") for sp in specs}
    write_index(rows, out, paths["index"], skipped=skipped, window=win, overviews=overviews,
                root=input_root(inputs, files))
    elapsed = time.perf_counter() - t_run
    manifest = {"schema": MANIFEST_SCHEMA, "tool_version": __version__, "finished_at": _now(),
                "elapsed_s": elapsed, "inputs": [str(i) for i in inputs], "output": str(out),
                "executor": executor, "scheduler": scheduler,
                "jobs": n_jobs if executor == "local" else None, "window": win,
                "settings": common, "resumed_units": skipped, "counts": counts,
                "units": [{"id": sp["id"], "input": sp["display"],
                           "window": sp["window"], "input_sha256": sp["sha256"],
                           "status": unit_status(records[sp["id"]]["rows"]),
                           "error": records[sp["id"]]["rows"][0].get("error") or "",
                           "record": f"units/{sp['id']}.json"} for sp in specs]}
    atomic_write_text(paths["manifest"], json.dumps(manifest, indent=1, allow_nan=False) + "\n")
    return BatchResult(output=out, rows=rows, units=len(specs), skipped=skipped, counts=counts,
                       refused=refused, crashed=crashed, internal=internal, elapsed_s=elapsed,
                       files=paths)


def _remove_stale_temporaries(out: Path) -> None:
    """Temporary files of atomic writes a killed run left in DIR and DIR/units (one run per DIR)."""
    for d in (out, out / "units"):
        for p in d.glob(".*.tmp*"):
            try:
                p.unlink()
            except OSError:
                pass


def _cpu_count() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _scan_path(out: Path, f: InputFile) -> Path:
    return out / "units" / f"{f.name}.scan.json"


def _scan_key(f: InputFile, common: dict, sha) -> dict:
    return {"input": f.abspath, "input_sha256": sha, "tool_version": common["tool_version"],
            "plant_sha256": common["plant_sha256"], "mapping": common["mapping"],
            "tz": common["tz"], **({"time_format": common["time_format"]}
                                   if "time_format" in common else {})}


def _read_scan(out: Path, f: InputFile, common: dict, sha) -> dict | None:
    try:
        rec = json.loads(_scan_path(out, f).read_text("utf-8"))
    except (OSError, ValueError):
        return None
    if rec.get("schema") != SCAN_SCHEMA or not _same(rec.get("key"), _scan_key(f, common, sha)):
        return None
    return rec.get("result")


def _write_scan(out: Path, f: InputFile, common: dict, sha, res: dict) -> None:
    atomic_write_text(_scan_path(out, f), json.dumps(
        {"schema": SCAN_SCHEMA, "key": _scan_key(f, common, sha), "result": res}) + "\n")


def _part_col(key: str) -> str:
    return f"partition_{key}" if key in SUMMARY_COLUMNS else key


def _columns(part_keys) -> list[str]:
    cols = list(SUMMARY_COLUMNS)
    i = cols.index("partitions") + 1
    return cols[:i] + [_part_col(k) for k in part_keys] + cols[i:]


# =========================================================================== summary files

def write_summary(rows: list[dict], columns: list[str], parquet_path, csv_path) -> None:
    """summary.parquet (typed columns) and summary.csv, both atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    fields = []
    for c in columns:
        typ = pa.float64() if c in _FLOAT_COLS else pa.int64() if c in _INT_COLS else pa.string()
        fields.append(pa.field(c, typ))
    schema = pa.schema(fields)
    data = {c: [_cell(r.get(c), c) for r in rows] for c in columns}
    table = pa.table(data, schema=schema)
    with atomic_path(parquet_path) as tmp:
        pq.write_table(table, tmp)
    with atomic_path(csv_path) as tmp:
        table.to_pandas().to_csv(tmp, index=False)


def _cell(v, col):
    if v is None:
        return None
    if col in _FLOAT_COLS:
        v = float(v)
        return v if math.isfinite(v) else None
    if col in _INT_COLS:
        return int(v)
    return str(v)


def read_summary(path) -> "Any":
    """summary.parquet or summary.csv as a pandas DataFrame."""
    import pandas as pd
    path = Path(path)
    return pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
