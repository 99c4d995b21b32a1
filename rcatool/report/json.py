"""The JSON report (schema ``rcatool.report/1``, shipped as package data)."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from rcatool.atomic import atomic_write_text

__all__ = ["report_json", "write_report_json", "load_schema", "SCHEMA_FILE", "EXTENSIONS_FILE"]

SCHEMA_FILE = "report.schema.json"            # the documented contract, kept byte-identical
EXTENSIONS_FILE = "report.extensions.schema.json"   # rcatool's compatible additions to it


def _schema_file(name: str) -> dict:
    return json.loads(resources.files("rcatool").joinpath("schema", name).read_text("utf-8"))


def load_schema(extended: bool = True) -> dict:
    """The report's JSON Schema (2020-12), as shipped in ``rcatool/schema/``.

    ``report.schema.json`` is the documented contract unchanged. rcatool's
    additions (new top-level fields such as ``episodes``; see
    ``docs/interface.md``) live in ``report.extensions.schema.json`` and are
    merged into its ``properties`` here, so the extended schema accepts only
    reports the contract accepts too (the contract allows extra fields; the
    extension only constrains them). ``extended=False`` gives the contract alone.
    """
    schema = _schema_file(SCHEMA_FILE)
    if extended:
        added = _schema_file(EXTENSIONS_FILE)["properties"]
        clash = set(added) & set(schema["properties"])
        if clash:
            raise ValueError(f"{EXTENSIONS_FILE} redefines contract fields {sorted(clash)}")
        schema["properties"].update(added)
    return schema


def report_json(report: dict) -> str:
    """The report as indented JSON text (NaN is never written: values are None)."""
    return json.dumps(report, indent=2, allow_nan=False) + "\n"


def write_report_json(report: dict, path: str | Path) -> Path:
    """Write ``report.json`` atomically."""
    atomic_write_text(path, report_json(report))
    return Path(path)
