"""Public entry point for long records: :func:`diagnose_stream` (kept at this path).

The engine lives in :mod:`rcatool.engine`; this module only re-exports it.
"""

from rcatool.engine.api import StreamSettings, diagnose_log_streamed, diagnose_stream

__all__ = ["StreamSettings", "diagnose_stream", "diagnose_log_streamed"]
