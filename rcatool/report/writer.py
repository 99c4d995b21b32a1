"""Write the report files of a diagnosis into a directory, all or nothing.

``write_reports(diagnosis, out_dir, formats)`` writes ``report.json`` (exactly
what ``rcatool diagnose --json`` prints), ``report.md`` with its figures in
``figures/<id>.svg``, and ``report.html`` (self-contained).

Everything is rendered in memory first, so a failure while computing a figure
or rendering a page writes nothing. The files are then written atomically
(temporary file beside the target, then rename: :mod:`rcatool.atomic`),
figures first and the report pages last, so a page never references a figure
that is not there yet; if a write still fails, the files this run created are
removed again and no temporary file is left behind.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterable

from rcatool.atomic import atomic_write_text

__all__ = ["write_reports", "parse_formats", "FORMATS", "REPORT_FILES"]

#: Formats in writing order, and their file names.
FORMATS: tuple[str, ...] = ("json", "md", "html")
REPORT_FILES = {"json": "report.json", "md": "report.md", "html": "report.html"}
_ALIASES = {"markdown": "md", "htm": "html"}


def parse_formats(values: Iterable[str] | str | None) -> tuple[str, ...]:
    """Formats from ``--format`` values (comma lists, repeatable); all when empty.

    Raises ValueError naming the unknown format and the allowed ones.
    """
    if values is None:
        return FORMATS
    if isinstance(values, str):
        values = [values]
    chosen = []
    for value in values:
        for part in str(value).split(","):
            p = part.strip().lower()
            if not p:
                continue
            p = _ALIASES.get(p, p)
            if p not in FORMATS:
                raise ValueError(f"unknown report format {part.strip()!r}; expected a comma "
                                 f"list of {', '.join(FORMATS)}")
            if p not in chosen:
                chosen.append(p)
    if not chosen:
        return FORMATS
    return tuple(f for f in FORMATS if f in chosen)


def render_reports(diagnosis, formats: Iterable[str] = FORMATS) -> dict[str, str]:
    """Relative path -> file text of every file of the chosen formats (nothing written)."""
    from rcatool.report.json import report_json
    formats = parse_formats(list(formats))
    report = diagnosis.to_report()
    files: dict[str, str] = {}
    figures = []
    if "md" in formats or "html" in formats:
        from rcatool.report.figures import make_figures
        figures = make_figures(diagnosis)
    if "md" in formats:
        from rcatool.report.markdown import FIGURE_DIR, render_markdown
        for f in figures:
            files[f"{FIGURE_DIR}/{f.filename}"] = f.svg
    if "json" in formats:
        files[REPORT_FILES["json"]] = report_json(report)
    if "md" in formats:
        files[REPORT_FILES["md"]] = render_markdown(diagnosis, report, figures)
    if "html" in formats:
        from rcatool.report.html import render_html
        files[REPORT_FILES["html"]] = render_html(diagnosis, report, figures)
    return files


def write_reports(diagnosis, out_dir: str | os.PathLike,
                  formats: Iterable[str] = FORMATS) -> list[Path]:
    """Render and write the chosen report formats into ``out_dir``; the paths written.

    All or nothing: see the module docstring. ``out_dir`` (and ``figures/``) are
    created when missing.
    """
    out = Path(out_dir)
    files = render_reports(diagnosis, formats)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out} exists and is not a directory")
    created_dirs = []
    for sub in sorted({Path(rel).parent for rel in files}, key=lambda p: len(p.parts)):
        target = out / sub
        missing = [p for p in [target, *target.parents] if not p.exists()]
        target.mkdir(parents=True, exist_ok=True)
        created_dirs.extend(sorted(missing, key=lambda p: -len(p.parts)))
    written: list[Path] = []
    created: list[Path] = []
    try:
        # figures first, pages last (a page never points at a missing figure)
        for rel in sorted(files, key=lambda r: (not r.startswith("figures/"), r)):
            path = out / rel
            existed = path.exists()
            atomic_write_text(path, files[rel])
            written.append(path)
            if not existed:
                created.append(path)
    except BaseException:
        for p in created:
            with contextlib.suppress(OSError):
                p.unlink()
        for dpath in created_dirs:
            with contextlib.suppress(OSError):
                dpath.rmdir()
        raise
    return [p for p in written if p.parent == out] + [p for p in written if p.parent != out]
