"""Find the log files of a batch: files, globs, directories, hive-partitioned datasets.

:func:`discover` turns the command line's ``INPUT...`` into a sorted list of
:class:`InputFile` (each with its hive partition values and a file-system-safe
name for its report directory). Directories are searched recursively for
``*.parquet``, ``*.pq``, ``*.csv`` and ``*.csv.gz``; skipped are simulation truth files
(``*.truth.*``), hidden and hive metadata entries (names starting with ``.`` or
``_``) and rcatool's own batch outputs (any directory holding the
:data:`OUTPUT_MARKER` file, and the current output directory).
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

__all__ = ["InputFile", "discover", "file_sha256", "safe_name", "partitions_of", "input_root",
           "LOG_SUFFIXES", "OUTPUT_MARKER"]

#: File name endings read as logs when searching a directory.
LOG_SUFFIXES = (".parquet", ".pq", ".csv", ".csv.gz")
#: Marker file a batch writes into its output directory (never searched for inputs).
OUTPUT_MARKER = ".rcatool-batch"

_GLOB_CHARS = re.compile(r"[*?\[]")
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


@dataclass(frozen=True)
class InputFile:
    """One log file of a batch.

    Attributes
    ----------
    path : str
        The file, as found (relative paths stay relative to the working directory).
    name : str
        File-system-safe unique name (report directory ``reports/<name>/``).
    partitions : dict of str to str
        Hive partition values from ``key=value`` directories of the path.
    exists : bool
        False for a literal input that does not exist (it becomes an error row).
    """

    path: str
    name: str
    partitions: dict = field(default_factory=dict)
    exists: bool = True

    @property
    def abspath(self) -> str:
        return os.path.abspath(self.path)


def is_log_name(name: str) -> bool:
    low = name.lower()
    return (low.endswith(LOG_SUFFIXES) and ".truth." not in low
            and not name.startswith((".", "_")))


def partitions_of(path: str) -> dict[str, str]:
    """``key=value`` directory components of ``path`` (hive layout), URL-unescaped."""
    out: dict[str, str] = {}
    for part in Path(path).parent.parts:
        if "=" in part and not part.startswith("="):
            k, v = part.split("=", 1)
            out[unquote(k)] = unquote(v)
    return out


def safe_name(rel: str) -> str:
    """A relative path as one file-system- and URL-safe name (``a/b.csv`` -> ``a__b.csv``)."""
    parts = [p for p in Path(rel).parts if p not in ("", ".", "..", os.sep)]
    name = "__".join(_UNSAFE.sub("_", p) for p in parts).strip("._") or "input"
    return name[:150]


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str | None:
    """SHA-256 (hex) of a file's bytes; None when it cannot be read."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            while block := fh.read(chunk):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


def _walk(root: Path, skip: set[Path]) -> list[Path]:
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        if OUTPUT_MARKER in filenames or d.resolve() in skip:
            dirnames[:] = []
            continue
        dirnames[:] = sorted(n for n in dirnames if not n.startswith((".", "_")))
        found.extend(d / f for f in sorted(filenames) if is_log_name(f))
    return found


def discover(inputs, *, exclude: list[str | os.PathLike] = ()) -> list[InputFile]:
    """The log files named by ``inputs`` (files, globs, directories), sorted and unique.

    ``exclude`` lists directories never searched (the batch's output directory).
    A literal path that does not exist is kept (``exists=False``) so the batch
    reports it; a glob matching nothing contributes nothing.
    """
    skip = {Path(p).resolve() for p in exclude}
    items: list[tuple[str, str]] = []   # (path, path relative to its root for the name)
    missing: list[str] = []
    for arg in inputs:
        arg = str(arg)
        if os.path.exists(arg):
            matches = [arg]
        elif _GLOB_CHARS.search(arg):
            matches = sorted(glob.glob(arg, recursive=True))
        else:
            missing.append(arg)
            continue
        for m in matches:
            p = Path(m)
            if p.is_dir():
                for f in _walk(p, skip):
                    items.append((str(f), str(f.relative_to(p))))
            elif p.is_file():
                if any(parent in skip for parent in p.resolve().parents):
                    continue
                if m is arg or is_log_name(p.name):
                    items.append((m, p.name))
    seen: dict[str, tuple[str, str]] = {}
    for path, rel in items:
        seen.setdefault(os.path.abspath(path), (path, rel))
    for path in missing:
        seen.setdefault(os.path.abspath(path), (path, Path(path).name))
    ordered = sorted(seen.items(), key=lambda kv: kv[0])
    names: dict[str, int] = {}
    for _, (_, rel) in ordered:
        n = safe_name(rel)
        names[n] = names.get(n, 0) + 1
    out = []
    missing_abs = {os.path.abspath(p) for p in missing}
    for absp, (path, rel) in ordered:
        n = safe_name(rel)
        if names[n] > 1:  # same relative name under two roots: disambiguate by path hash
            n = f"{n}-{hashlib.sha256(absp.encode()).hexdigest()[:8]}"
        out.append(InputFile(path=path, name=n, partitions=partitions_of(path),
                             exists=absp not in missing_abs))
    return out


def input_root(inputs, files) -> str:
    """The common root directory of a batch's inputs (absolute), for showing paths relative to it.

    A directory given as input is its own root; a file or glob contributes the
    directories of the files it found. So ``batch plant/`` shows
    ``date=2026-03-01/part-0.parquet``, and ``batch a/x.csv b/y.csv`` shows
    ``a/x.csv`` and ``b/y.csv``.
    """
    dirs = [os.path.abspath(str(a)) for a in inputs if os.path.isdir(str(a))]
    dirs += [os.path.dirname(f.abspath) for f in files]
    if not dirs:
        return os.path.abspath(os.curdir)
    return os.path.commonpath(dirs)

