"""rcatool: root-cause analysis of control-valve faults from plant temperature logs.

Method: Zhang, Li, Cabassud & Dahhou (2017), "Root cause analysis of actuator
fault based on invertibility of interconnected system", IJMIC 27(4).
"""

from __future__ import annotations

import os as _os

# The linear algebra here is on small matrices (AR fits, 2x2..6x6 filters): a
# multi-threaded BLAS only adds contention (measured: an AR fit of a 1-h
# baseline took 0.43 s with OpenBLAS threads on this 2-core machine, 0.027 s
# single-threaded). Applies when rcatool is imported before numpy, as by the
# command line; set the variables yourself to override.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from rcatool.version import __version__  # noqa: E402

__all__ = ["__version__", "diagnose", "DiagnoseSettings"]


def __getattr__(name):
    # the engine imports numba kernels: load it only when asked for
    if name in ("diagnose", "DiagnoseSettings"):
        from rcatool.engine import api
        return getattr(api, name)
    raise AttributeError(f"module 'rcatool' has no attribute {name!r}")
