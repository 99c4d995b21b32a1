"""Read a reactor temperature log into a canonical, uniformly sampled record.

Entry point: :func:`read_log`. Supported inputs are ``.csv``, ``.csv.gz`` and
``.parquet`` files in the *wide* layout (one column per signal) or the *long*
historian layout (``tag, time, value[, quality]``), and pandas DataFrames in
the wide layout. Columns are mapped onto the canonical names ``time``, ``Tp``,
``Tu``, ``pc1``, ``pc2`` (required), ``Tpi``, ``Tui`` (optional) by a
:class:`~rcatool.io.logconfig.LogConfig`; values are converted to degC and Pa.

Repairs (each reported in :attr:`LogData.warnings`, with count and first row)
and refusals (:class:`~rcatool.errors.InputError`) are listed in the
docstring of :func:`read_log`.

The steps are modules of their own, each with one job:
:mod:`~rcatool.io.sniff` (format and content), :mod:`~rcatool.io.loaders`
and :mod:`~rcatool.io.csvload` (the mapped columns, resolved by
:mod:`~rcatool.io.columns`), :mod:`~rcatool.io.record` (times by
:mod:`~rcatool.io.times`, values by :mod:`~rcatool.io.convert` and
:mod:`~rcatool.io.clean`) and :mod:`~rcatool.io.grid` (the uniform grid).
:class:`LogData` is defined in :mod:`rcatool.io.logdata` and re-exported
here.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os

import numpy as np
import pandas as pd

from rcatool.errors import ConfigError, InputError
from rcatool.io.context import ReadContext
from rcatool.io.loaders import load_file, load_frame
from rcatool.io.logconfig import COMMANDS, LogConfig, parse_log_table
from rcatool.io.logdata import LogData
from rcatool.io.record import build_record
from rcatool.io.sniff import format_of

__all__ = ["LogData", "read_log", "LogConfig"]


def read_log(source, config: LogConfig | None = None, *,
             pc_limits: dict[str, tuple[float, float]] | None = None,
             tz: str | None = None) -> LogData:
    """Read a log file (or a wide DataFrame) into a canonical :class:`LogData`.

    Parameters
    ----------
    source : str, os.PathLike or pandas.DataFrame
        A ``.csv``, ``.csv.gz`` or ``.parquet`` file, or a DataFrame (wide
        layout; the time may also be its index, named like the time column;
        or long layout).
    config : LogConfig or dict, optional
        Column mapping, units, layout and repair limits (a dict is parsed as
        a ``[log]`` table); defaults apply.
    pc_limits : dict of str to (float, float), optional
        Valve command range ``{"pc1": (lo, hi), "pc2": (lo, hi)}`` [Pa].
        Commands outside it by at most ``config.clip_margin`` of the span
        are clipped onto it (warning); further out they are invalid values
        (set missing if sporadic, refused otherwise).
    tz : str, optional
        Time zone of naive timestamps; overrides ``config.tz``. Default UTC.

    Returns
    -------
    LogData

    Raises
    ------
    InputError
        The file is unreadable or not a valid log; the message names the
        file, the column, the first offending row and what was expected.
    ConfigError
        `pc_limits` or `tz` is invalid.

    Notes
    -----
    Repairs, reported in ``warnings`` (a "bad value" is text in a numeric
    column such as ``I/O Timeout``, an empty cell, NaN/inf, a bad quality
    flag, an implausible temperature or a command far outside `pc_limits`):

    * bad values of a signal, at most ``max_bad_fraction`` (5 %) of its
      samples -> missing (NaN); more -> refused (optional signals ``Tpi``,
      ``Tui`` are dropped instead, unless mapped explicitly);
    * unreadable times, at most ``max_bad_fraction`` of rows -> rows dropped;
    * CSV lines with a wrong field count (e.g. a cut last line), at most
      ``max_bad_fraction`` of lines -> skipped;
    * out-of-order rows -> sorted (stable);
    * duplicate timestamps -> identical rows dropped; conflicting rows: the
      first in file order is kept;
    * irregular sampling -> resampled onto a uniform grid at the median
      interval (or ``dt_s``): linear interpolation for temperatures,
      previous-value hold for commands (``resampled=True``);
    * timestamp jitter up to 10 % of dt -> snapped onto the grid;
    * gaps longer than ``max_gap_s`` (default ``max(5 s, 20 dt)``) -> not
      interpolated; NaN inside, listed in ``gaps``, split into ``segments``.
    """
    if isinstance(config, dict):
        config = parse_log_table(config)
    cfg = config if config is not None else LogConfig()
    if tz is not None:
        cfg = dataclasses.replace(cfg, tz=tz)
    limits = _check_limits(pc_limits)
    if isinstance(source, pd.DataFrame):
        ctx = ReadContext(cfg, None, "frame")
        table = load_frame(ctx, source)
        sha = None
    elif isinstance(source, (str, os.PathLike)):
        path = str(source)
        ctx = ReadContext(cfg, path, format_of(path))
        table = load_file(ctx)
        sha = _sha256(ctx)
    else:
        raise InputError(f"expected a file path or a pandas DataFrame, got "
                         f"{type(source).__name__}")
    return build_record(ctx, table, limits, sha)


def _check_limits(pc_limits) -> dict[str, tuple[float, float]]:
    if pc_limits is None:
        return {}
    out = {}
    for name, lim in dict(pc_limits).items():
        if name not in COMMANDS:
            raise ConfigError(f"pc_limits: unknown command {name!r}; "
                              f"allowed: {', '.join(COMMANDS)}")
        try:
            lo, hi = (float(v) for v in lim)
        except (TypeError, ValueError):
            raise ConfigError(f"pc_limits[{name!r}] = {lim!r}: expected "
                              "(low, high) in Pa") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ConfigError(f"pc_limits[{name!r}] = {lim!r}: expected "
                              "finite low < high in Pa")
        out[name] = (lo, hi)
    return out


def _sha256(ctx: ReadContext) -> str:
    digest = hashlib.sha256()
    try:
        with open(ctx.path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    except OSError as exc:
        raise ctx.error(f"cannot read file: {exc.strerror or exc}") from None
    return digest.hexdigest()
