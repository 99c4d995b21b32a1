"""The entry points: diagnose a log in memory, a long record from disk, or rows in memory.

All three run the one engine (:mod:`rcatool.engine.engine`); they differ only
in how the rows arrive and in what the report can draw (whole-record traces
for a record held in memory, a bounded timeline for one streamed from disk).
The verdicts do not depend on it.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from rcatool.diagnosis.result import Diagnosis, RecordInfo
from rcatool.diagnosis.settings import DiagnoseSettings
from rcatool.engine.engine import Engine, StreamSettings
from rcatool.engine.logs import load_log, log_config
from rcatool.engine.result import diagnosis_of
from rcatool.errors import InputError
from rcatool.io.chunks import RecordReader
from rcatool.io.logdata import LogData
from rcatool.model.plant import Plant, default_plant, load_plant
from rcatool.signal import derivative

__all__ = ["diagnose", "diagnose_stream", "diagnose_log_streamed", "DiagnoseSettings",
           "StreamSettings"]


def _plant(plant) -> Plant:
    if isinstance(plant, Plant):
        return plant
    return load_plant(plant) if plant is not None else default_plant()


def _settings_dict(settings: DiagnoseSettings, stream: StreamSettings, t_start: float) -> dict:
    return {**settings.to_dict(), "stream": stream.to_dict(),
            "elapsed_s": round(time.monotonic() - t_start, 3)}


def diagnose_log_streamed(log: LogData, plant: Plant | str | Path | None = None,
                          settings: DiagnoseSettings | None = None,
                          stream: StreamSettings | None = None, *,
                          keep_all: bool = False) -> Diagnosis:
    """The engine on a record already in memory, fed as one chunk.

    Times stay those of ``log`` (a batch window keeps its log's seconds). With
    ``keep_all`` every row stays in memory and the result carries the
    whole-record traces a report draws (as :func:`diagnose` does).
    """
    plant = _plant(plant)
    settings = settings or DiagnoseSettings()
    stream = stream or StreamSettings()
    if len(log) == 0:
        raise InputError("the record holds no data rows", path=log.path)
    usable = [sg for sg in (log.segments or [(0, len(log))])
              if sg[1] - sg[0] >= derivative.MIN_SAMPLES]
    if not usable:
        raise InputError("no segment of the log is long enough to analyse "
                         f"(need {derivative.MIN_SAMPLES} samples)", path=log.path)
    t_start = time.monotonic()
    eng = Engine(plant, settings, stream, len(log), keep_all=keep_all)
    for start_s, piece, new in _chunks(log, stream.chunk_rows):
        eng.feed(start_s, piece, new)
    eng.flush()
    if keep_all:
        return diagnosis_of(eng, log, _settings_dict(settings, stream, t_start), log=log)
    info = RecordInfo(path=log.path or "<frame>", sha256=log.sha256, rows=log.rows,
                      time_s=np.array([float(log.time_s[0]), float(log.time_s[-1])]),
                      dt=log.dt, t0=log.t0, gaps=tuple(log.gaps), warnings=tuple(log.warnings),
                      units_from_headers=dict(log.units_from_headers))
    return diagnosis_of(eng, info, _settings_dict(settings, stream, t_start))


def _chunks(log: LogData, rows: int):
    """``log`` in pieces of at most ``rows`` rows, as the engine takes them: (time of the
    first row [s], the piece with its own time axis from 0 and its segments clipped,
    whether it starts a segment)."""
    n = len(log)
    segs = log.segments or [(0, n)]
    starts = {a for a, _ in segs}
    t = np.asarray(log.time_s)
    for a in range(0, n, max(1, rows)):
        b = min(n, a + rows)
        clipped = [(max(s, a) - a, min(e, b) - a) for s, e in segs if min(e, b) > max(s, a)]
        if not clipped:
            continue
        piece = dataclasses.replace(
            log, time_s=t[a:b] - t[a], rows=b - a,
            signals={k: v[a:b] for k, v in log.signals.items()}, segments=clipped)
        yield float(t[a]), piece, (a + clipped[0][0]) in starts


def diagnose(source, plant: Plant | str | Path | None = None,
             settings: DiagnoseSettings | None = None, *, mapping: dict[str, str] | None = None,
             tz: str | None = None, time_format: str | None = None,
             **overrides) -> Diagnosis:
    """Diagnose both valves of one log held in memory.

    Parameters
    ----------
    source : str, Path, pandas.DataFrame or LogData
        The log (CSV/Parquet path, or a frame in the canonical wide layout).
    plant : Plant, path to a plant TOML, or None
        Plant configuration (default: the paper's pilot).
    settings : DiagnoseSettings, optional
    mapping : dict, optional
        Canonical name -> source column (``--map``).
    tz : str, optional
        Time zone of naive timestamps (default UTC).
    time_format : str, optional
        strftime format of text timestamps (``--time-format``; overrides ``[log]``).
    **overrides
        Any field of :class:`DiagnoseSettings`, e.g. ``baseline_until_s=40``.

    Returns
    -------
    Diagnosis
        ``.to_report()`` gives the JSON report, ``.summary()`` a plain dict;
        ``episodes`` every fault episode, ``traces`` the whole-record signals.
    """
    plant = _plant(plant)
    settings = dataclasses.replace(settings or DiagnoseSettings(), **overrides)
    log = load_log(source, plant, mapping=mapping, tz=tz, time_format=time_format)
    return diagnose_log_streamed(log, plant, settings, keep_all=True)


def diagnose_stream(paths, plant: Plant | str | Path | None = None,
                    settings: DiagnoseSettings | None = None,
                    stream: StreamSettings | None = None, *, mapping: dict | None = None,
                    tz: str | None = None, time_format: str | None = None, progress=None,
                    **overrides) -> Diagnosis:
    """Diagnose one long record (one file, or consecutive files in order) in bounded memory.

    Parameters
    ----------
    paths : str, Path or list of them
        The record: a Parquet/CSV file, or files that continue one another.
    plant : Plant, path to a plant TOML, or None
    settings : DiagnoseSettings, optional
    stream : StreamSettings, optional
        Chunk size and threads (memory and speed only).
    mapping, tz, time_format : as :func:`diagnose`.
    progress : callable(rows_done, rows_total or None), optional
        Called after every chunk.
    **overrides : fields of DiagnoseSettings.

    Returns
    -------
    Diagnosis
        With ``episodes`` and a ``timeline``; ``traces`` are empty (the record
        was never held in memory).
    """
    plant = _plant(plant)
    settings = dataclasses.replace(settings or DiagnoseSettings(), **overrides)
    stream = stream or StreamSettings()
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [str(p) for p in paths]
    cfg = log_config(plant, mapping, time_format)
    limits = {v.command_column: (v.pc_min, v.pc_max) for v in plant.valves}
    reader = RecordReader(paths=paths, config=cfg, pc_limits=limits, tz=tz,
                          chunk_rows=stream.chunk_rows)
    total = reader.total_rows()
    eng = Engine(plant, settings, stream, total)
    t_start = time.monotonic()
    for chunk in _prefetched(reader):
        eng.feed(chunk.start_s, chunk.log, chunk.new_segment)
        if progress is not None:
            progress(reader.rows, total)
    if reader.dt is None:
        raise InputError("the record holds no data rows", path=paths[0])
    eng.flush()
    if not eng.channels:
        raise InputError("the record holds no usable samples", path=paths[0])
    sha = reader.sha256[paths[0]] if len(paths) == 1 else _combined_sha(reader.sha256, paths)
    info = RecordInfo(path=paths[0] if len(paths) == 1 else f"{paths[0]} (+{len(paths) - 1} files)",
                      sha256=sha, rows=reader.rows, time_s=np.array([0.0, eng.t_last]),
                      dt=reader.dt, t0=reader.t0, gaps=tuple(reader.gaps),
                      warnings=tuple(reader.warnings), sources=tuple(paths),
                      units_from_headers=dict(reader.units_from_headers))
    return diagnosis_of(eng, info, _settings_dict(settings, stream, t_start))


def _prefetched(reader, depth: int = 1):
    """Iterate over the reader's chunks, reading the next one in a thread meanwhile.

    Parquet decoding and the kernels release the GIL, so reading overlaps the
    analysis; at most ``depth`` chunks wait in memory. A reader error is raised
    in the caller when its chunk is due.
    """
    import queue
    import threading
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def work():
        try:
            for chunk in reader:
                while not stop.is_set():
                    try:
                        q.put(("ok", chunk), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(("ok", done))
        except BaseException as exc:   # handed to the consumer
            q.put(("err", exc))

    th = threading.Thread(target=work, name="rcatool-reader", daemon=True)
    th.start()
    try:
        while True:
            kind, item = q.get()
            if kind == "err":
                raise item
            if item is done:
                return
            yield item
    finally:
        stop.set()
        th.join(timeout=5)


def _combined_sha(shas: dict, paths) -> str:
    import hashlib
    h = hashlib.sha256()
    for p in paths:
        h.update(shas[p].encode())
    return h.hexdigest()
