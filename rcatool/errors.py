"""Exception types of rcatool.

Every error the library raises on purpose is a subclass of :class:`RcaError`
*and* of a matching built-in (``ValueError``, ``OSError``), so callers can catch
either. Only :mod:`rcatool.cli` turns them into exit codes:

===========================  =========  ===========================================
exception                    exit code  meaning
===========================  =========  ===========================================
:class:`ConfigError`         2          bad plant configuration / bad arguments
:class:`InputError`          3          unreadable or invalid log file
:class:`InternalError`       4          a bug: please report it
===========================  =========  ===========================================
"""

from __future__ import annotations

__all__ = ["RcaError", "ConfigError", "InputError", "InternalError"]


class RcaError(Exception):
    """Base class of every error rcatool raises on purpose."""

    exit_code = 4


class ConfigError(RcaError, ValueError):
    """A plant configuration or a setting is invalid (exit code 2).

    The message names the key, the bad value and what is allowed.
    """

    exit_code = 2


class InputError(RcaError, ValueError):
    """A log file cannot be read or is not a valid log (exit code 3).

    Parameters
    ----------
    message : str
        What is wrong and what was expected.
    path : str, optional
        The file concerned.
    column : str, optional
        The column concerned.
    row : int, optional
        The first offending data row, counted from 1 (the first data row
        after the header is row 1).
    """

    exit_code = 3

    def __init__(self, message: str, *, path: str | None = None,
                 column: str | None = None, row: int | None = None):
        self.path = path
        self.column = column
        self.row = row
        self.reason = message
        parts = []
        if path is not None:
            parts.append(str(path))
        if column is not None:
            parts.append(f"column {column!r}")
        if row is not None:
            parts.append(f"row {row}")
        prefix = ": ".join([", ".join(parts)]) if parts else ""
        super().__init__(f"{prefix}: {message}" if prefix else message)


class InternalError(RcaError, RuntimeError):
    """An unexpected internal failure (exit code 4)."""

    exit_code = 4
