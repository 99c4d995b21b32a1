"""Compiled kernels: numba's ``njit``, or plain Python when ``RCATOOL_NO_JIT=1``.

The hot loops (valve simulation, Kalman recursions, observer banks) are written
as small scalar loops and compiled with numba; ``RCATOOL_NO_JIT=1`` runs the
same code uncompiled, for debugging (slow).
"""

from __future__ import annotations

import os

__all__ = ["njit"]

if os.environ.get("RCATOOL_NO_JIT") == "1":  # pragma: no cover - debugging aid
    def njit(*args, **kwargs):
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f
else:
    import numba

    def njit(*args, **kwargs):
        """``numba.njit`` releasing the GIL (``nogil=True`` unless told otherwise): the
        kernels touch no Python object, so the engine's per-valve threads run them in
        parallel."""
        kwargs.setdefault("nogil", True)
        return numba.njit(*args, **kwargs)
