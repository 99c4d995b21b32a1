"""rcatool: root-cause analysis of control-valve faults from plant temperature logs.

Method: Zhang, Li, Cabassud & Dahhou (2017), "Root cause analysis of actuator
fault based on invertibility of interconnected system", IJMIC 27(4).
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__", "diagnose", "DiagnoseSettings"]


def __getattr__(name):
    # the engine imports numba kernels: load it only when asked for
    if name in ("diagnose", "DiagnoseSettings"):
        from rcatool import pipeline
        return getattr(pipeline, name)
    raise AttributeError(f"module 'rcatool' has no attribute {name!r}")
