"""Reading a month of 1 s long-layout (historian) history in chunks: rows/s, CPU, peak RSS.

    python benchmarks/bench_long.py                    # writes /tmp/rcatool_long_month.parquet
    python benchmarks/bench_long.py --days 3 --chunk-rows 125000
    python benchmarks/bench_long.py --log FILE.parquet --no-write

A file of four tags (Tp, Tu, pc1, pc2) sampled every second, one row per tag
and sample, ``tag, time, value, quality`` (30 days: 10.4 M rows; timestamps,
dictionary-encoded tags, sorted by time as historians export them) is written
to /tmp by pyarrow in row groups, never held whole in memory. It is then read
through :class:`rcatool.io.chunks.RecordReader` (the streaming reader of
``rcatool diagnose --stream``) in a child process, which reports its wall
time, CPU time (user + sys) and peak RSS (``resource.getrusage``): the reader
alone, not the diagnosis. Prints one table (``--format json``: one record).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

TAGS = {"Tp": 25.0, "Tu": 20.7, "pc1": 1.2e6, "pc2": 1.0e6}
NOISE = {"Tp": 0.02, "Tu": 0.02, "pc1": 1e3, "pc2": 1e3}


def write_month(path: Path, days: float, seed: int = 0) -> int:
    """Write the long-layout record to ``path`` one day per row group; return its rows."""
    import numpy as np
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq
    rng = np.random.default_rng(seed)
    start = pd.Timestamp("2026-03-01", tz="UTC").value
    per_day, total = 86_400, int(round(days * 86_400))
    schema = pa.schema([("tag", pa.dictionary(pa.int8(), pa.string())),
                        ("time", pa.timestamp("ns", "UTC")), ("value", pa.float64()),
                        ("quality", pa.dictionary(pa.int8(), pa.string()))])
    names = pa.array(list(TAGS))
    rows = 0
    with pq.ParquetWriter(path, schema) as w:
        for a in range(0, total, per_day):
            n = min(per_day, total - a)
            t = start + (a + np.arange(n, dtype=np.int64)) * 1_000_000_000
            idx = np.tile(np.arange(len(TAGS), dtype=np.int8), n)
            vals = np.stack([TAGS[k] + NOISE[k] * rng.standard_normal(n) for k in TAGS], 1)
            tag = pa.DictionaryArray.from_arrays(pa.array(idx), names)
            good = pa.DictionaryArray.from_arrays(pa.array(np.zeros(idx.size, np.int8)),
                                                  pa.array(["Good"]))
            w.write_table(pa.table({"tag": tag, "time": pa.array(np.repeat(t, len(TAGS)),
                                                                  pa.timestamp("ns", "UTC")),
                                    "value": vals.ravel(), "quality": good}, schema=schema))
            rows += idx.size
    return rows


def _child(path: str, chunk_rows: int) -> None:
    """Read the record through RecordReader; print wall, CPU and peak RSS as JSON."""
    import resource

    from rcatool.io.chunks import RecordReader
    from rcatool.io.logconfig import LogConfig
    t = time.perf_counter()
    reader = RecordReader(paths=[path], config=LogConfig(layout="long"),
                          pc_limits={"pc1": (0.0, 2.4e6), "pc2": (0.0, 2.0e6)},
                          chunk_rows=chunk_rows)
    samples = chunks = 0
    for chunk in reader:
        samples += len(chunk.log)
        chunks += 1
    wall = time.perf_counter() - t
    ru = resource.getrusage(resource.RUSAGE_SELF)
    print(json.dumps({"rows": reader.rows, "grid_samples": samples, "chunks": chunks,
                      "wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime,
                      "peak_rss_mib": ru.ru_maxrss / 1024, "gaps": len(reader.gaps)}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, default=Path("/tmp/rcatool_long_month.parquet"))
    ap.add_argument("--days", type=float, default=30.0)
    ap.add_argument("--chunk-rows", type=int, default=500_000)
    ap.add_argument("--no-write", action="store_true", help="use an existing --log file")
    ap.add_argument("--format", choices=("table", "json"), default="table")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(str(args.log), args.chunk_rows)
        return 0
    if not args.no_write:
        t = time.perf_counter()
        write_month(args.log, args.days)
        print(f"wrote {args.log} in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    out = subprocess.run([sys.executable, __file__, "--child", "--log", str(args.log),
                          "--chunk-rows", str(args.chunk_rows)], check=True,
                         capture_output=True, text=True, env=os.environ)
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    rec.update(file=str(args.log), file_mib=args.log.stat().st_size / 2**20,
               chunk_rows=args.chunk_rows, rows_per_s=rec["rows"] / rec["wall_s"])
    if args.format == "json":
        print(json.dumps(rec))
        return 0
    for key in ("file", "file_mib", "rows", "grid_samples", "chunks", "chunk_rows", "wall_s",
                "rows_per_s", "cpu_s", "peak_rss_mib"):
        value = rec[key]
        print(f"{key:14s} {value:,.1f}" if isinstance(value, float) else f"{key:14s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
