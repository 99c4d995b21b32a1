"""The tool's version (one place; the package, reports and batch records read it here)."""

__version__ = "0.1.0"
