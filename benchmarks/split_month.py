"""Cut a long benchmark log into a hive-partitioned dataset of daily or hourly files.

    python benchmarks/make_month.py --days 3 -o /tmp/month/month.parquet
    python benchmarks/split_month.py /tmp/month/month.parquet -o /tmp/month/daily --every 1d
    python benchmarks/split_month.py /tmp/month/month.parquet -o /tmp/month/hourly --every 1h
    rcatool batch /tmp/month/daily --output /tmp/month/out-daily

The plant history a batch overview is built for: ``date=YYYY-MM-DD/part-0.parquet``
(daily) or ``date=YYYY-MM-DD/hour=HH/part-0.parquet`` (hourly, also every
other length under a day: ``hour=HH`` names the piece's first hour and a
``part-<n>`` file counter keeps pieces of one hour apart). The ``time``
column becomes a UTC timestamp counted from ``--start`` (the record's first
sample), as a historian export would have it; ``--seconds`` keeps the
record's float seconds instead (then only the partition values date the files).
The record is read one row group at a time, so memory stays bounded by the
row-group size of the input (``make_month.py --chunk-rows``). The truth file
of the record is copied beside the dataset as ``truth.json`` (outside the
partitions: batch discovery skips it either way).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rcatool.atomic import atomic_path


def _parse_every(text: str) -> float:
    units = {"s": 1.0, "min": 60.0, "h": 3600.0, "d": 86400.0}
    for suffix in sorted(units, key=len, reverse=True):
        if text.endswith(suffix):
            return float(text[: -len(suffix)]) * units[suffix]
    return float(text)


def _piece_path(root: Path, start: pd.Timestamp, every_s: float, index: int) -> Path:
    day = root / f"date={start:%Y-%m-%d}"
    if every_s >= 86400.0:
        return day / "part-0.parquet"
    return day / f"hour={start:%H}" / f"part-{index}.parquet"


def split(src: Path, out: Path, every_s: float, start: pd.Timestamp, seconds: bool) -> int:
    """Write the pieces of ``src`` under ``out``; returns the number of files written."""
    pf = pq.ParquetFile(src)
    t_end = float(pf.read_row_group(pf.num_row_groups - 1, columns=["time"])["time"][-1].as_py())
    last = max(0, int(np.ceil(t_end / every_s)) - 1)  # the final sample closes the last piece
    writers: dict[int, tuple[pq.ParquetWriter, Path, object]] = {}
    done = 0

    def close(key):
        nonlocal done
        writer, _, ctx = writers.pop(key)
        writer.close()
        ctx.__exit__(None, None, None)  # atomic rename into place
        done += 1

    for g in range(pf.num_row_groups):
        frame = pf.read_row_group(g).to_pandas()
        piece = np.minimum(np.floor(frame["time"].to_numpy() / every_s).astype(np.int64), last)
        for key in np.unique(piece):
            for old in [k for k in writers if k < key]:
                close(old)
            part = frame[piece == key]
            if not seconds:
                part = part.assign(time=start + pd.to_timedelta(part["time"], unit="s"))
            table = pa.Table.from_pandas(part, preserve_index=False)
            if key not in writers:
                t_piece = start + pd.Timedelta(seconds=float(key) * every_s)
                path = _piece_path(out, t_piece, every_s, int(key) % max(1, round(3600 / every_s)))
                path.parent.mkdir(parents=True, exist_ok=True)
                ctx = atomic_path(path)
                tmp = ctx.__enter__()
                writers[int(key)] = (pq.ParquetWriter(tmp, table.schema), path, ctx)
            writers[int(key)][0].write_table(table)
    for key in list(writers):
        close(key)
    return done


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("log", type=Path, help="the record (.parquet, float seconds in 'time')")
    ap.add_argument("-o", "--output", type=Path, required=True, help="dataset directory")
    ap.add_argument("--every", default="1d", help="piece length: 1d, 1h, 30min, 600s (default 1d)")
    ap.add_argument("--start", default="2026-03-01T00:00:00",
                    help="UTC timestamp of the record's first sample (default 2026-03-01)")
    ap.add_argument("--seconds", action="store_true",
                    help="keep float seconds in 'time' (no timestamps in the files)")
    args = ap.parse_args(argv)
    every_s = _parse_every(args.every)
    if not 0 < every_s <= 86400.0 or (every_s < 86400.0 and 3600.0 % every_s and every_s < 3600.0):
        ap.error("--every must divide an hour, or be 1 h to 1 d")
    start = pd.Timestamp(args.start)
    start = start.tz_localize("UTC") if start.tzinfo is None else start.tz_convert("UTC")
    if args.output.exists():
        shutil.rmtree(args.output)
    n = split(args.log, args.output, every_s, start, args.seconds)
    truth = args.log.with_name(args.log.name.removesuffix(".parquet") + ".truth.json")
    if truth.is_file():
        shutil.copy(truth, args.output / "truth.json")
    print(f"wrote {n} file(s) under {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
