"""Reading context: the file label, row numbering and warnings of one read.

Every step of the reader reports through a :class:`ReadContext`, so that
messages name the file, the column and the row (with the file line for CSV)
in one way, and repairs accumulate in one list of warnings.
:class:`SourceTable` is what a loader hands on to the record builder.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from rcatool.errors import InputError
from rcatool.io.logconfig import LogConfig

__all__ = ["ReadContext", "SourceTable", "first_line"]


@dataclass
class ReadContext:
    """One read: configuration, source path and format, warnings, row count."""

    cfg: LogConfig
    path: str | None
    kind: str                      # "csv", "csv.gz", "parquet", "frame"
    warnings: list[str] = field(default_factory=list)
    rows_total: int = 0
    time_format: str | None = None   # text timestamps' format (given or detected)
    header_units: dict[str, str] = field(default_factory=dict)  # signal -> unit

    def where(self, row: int | None) -> str:
        """'row R (line L)' for messages; row counts data rows from 1."""
        if row is None:
            return "an unknown row"
        if self.kind in ("csv", "csv.gz"):
            return f"row {row} (line {row + 1 + self.cfg.skip_rows})"
        return f"row {row}"

    def error(self, message: str, column: str | None = None,
              row: int | None = None) -> InputError:
        """An InputError naming this source (and column and row, if given)."""
        return InputError(message, path=self.path, column=column, row=row)

    def warn(self, message: str) -> None:
        """Add a note to the warnings of the read (``LogData.warnings``)."""
        self.warnings.append(message)


@dataclass
class SourceTable:
    """Selected source columns (pyarrow) in file order."""

    columns: dict[str, pa.ChunkedArray]   # role -> array
    sources: dict[str, str]               # role -> source column name
    layout: str                           # "wide" or "long"
    row_of: np.ndarray                    # data row number of each row


def first_line(exc: BaseException) -> str:
    """The first line (at most 300 characters) of an exception's message."""
    text = str(exc).strip().splitlines()
    return text[0][:300] if text else type(exc).__name__
