"""File format and content sniffing: by the name, and by the first bytes.

A log that is really an image, a workbook, a database or a misnamed file is
refused here, before any parser sees it, with a message that says what the
content is.
"""

from __future__ import annotations

from pathlib import Path

from rcatool.errors import InputError
from rcatool.io.context import ReadContext

__all__ = ["HEAD_BYTES", "format_of", "read_head", "magic_name", "check_magic"]

#: Bytes read from the start of a file to sniff its content.
HEAD_BYTES = 256 * 1024
_MAGIC = [
    (b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
    (b"GIF8", "a GIF image"), (b"%PDF", "a PDF document"),
    (b"PK\x03\x04", "a ZIP archive (an .xlsx workbook?)"),
    (b"\xd0\xcf\x11\xe0", "an OLE document (an .xls workbook?)"),
    (b"SQLite format 3", "an SQLite database"), (b"PAR1", "a Parquet file"),
    (b"\x1f\x8b", "gzip-compressed data"), (b"BZh", "bzip2-compressed data"),
    (b"\xfd7zXZ", "xz-compressed data"),
]


def format_of(path: str) -> str:
    """The log format of `path` by its extension: csv, csv.gz or parquet."""
    name = Path(path).name.lower()
    p = Path(path)
    if not p.exists():
        raise InputError("file not found", path=path)
    if p.is_dir():
        raise InputError("is a directory, expected a log file", path=path)
    for suffix, kind in ((".csv.gz", "csv.gz"), (".csv", "csv"),
                         (".parquet", "parquet"), (".pq", "parquet")):
        if name.endswith(suffix):
            return kind
    ext = "".join(p.suffixes[-2:]) or "(none)"
    raise InputError(f"unknown file extension {ext!r}; supported: .csv, "
                     ".csv.gz, .parquet (export spreadsheets as CSV)",
                     path=path)


def read_head(ctx: ReadContext) -> bytes:
    """The first HEAD_BYTES bytes of the file; refuse if unreadable, empty."""
    try:
        with open(ctx.path, "rb") as fh:
            head = fh.read(HEAD_BYTES)
    except OSError as exc:
        raise ctx.error(f"cannot read file: {exc.strerror or exc}") from None
    if not head:
        raise ctx.error("file is empty (0 bytes); expected a log with a "
                        "header and data rows")
    return head


def magic_name(head: bytes) -> str | None:
    """What the magic bytes starting `head` say the content is, or None."""
    for magic, what in _MAGIC:
        if head.startswith(magic):
            return what
    return None


def check_magic(ctx: ReadContext, head: bytes) -> None:
    """Refuse a file whose content does not match its extension."""
    what = magic_name(head)
    expected = {"csv": None, "csv.gz": "gzip-compressed data",
                "parquet": "a Parquet file"}[ctx.kind]
    if what == expected:
        return
    label = {"csv": "a CSV text file", "csv.gz": "a gzip-compressed CSV",
             "parquet": "a Parquet file"}[ctx.kind]
    if what is not None:
        raise ctx.error(f"file content is {what}, not {label} as its "
                        "extension says")
    if expected is not None:
        raise ctx.error(f"file content is not {label} (magic bytes missing); "
                        "the file is corrupt or misnamed")
