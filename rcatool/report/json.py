"""The JSON report (schema ``rcatool.report/1``, shipped as package data)."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from rcatool.atomic import atomic_write_text

__all__ = ["report_json", "write_report_json", "load_schema", "SCHEMA_FILE"]

SCHEMA_FILE = "report.schema.json"


def load_schema() -> dict:
    """The report's JSON Schema (2020-12), as shipped in ``rcatool/schema/``."""
    return json.loads(resources.files("rcatool").joinpath("schema", SCHEMA_FILE).read_text("utf-8"))


def report_json(report: dict) -> str:
    """The report as indented JSON text (NaN is never written: values are None)."""
    return json.dumps(report, indent=2, allow_nan=False) + "\n"


def write_report_json(report: dict, path: str | Path) -> Path:
    """Write ``report.json`` atomically."""
    atomic_write_text(path, report_json(report))
    return Path(path)
