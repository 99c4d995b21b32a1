"""Imported once by the batch's fork server: load the compiled kernels before forking.

Every local batch worker is forked from the fork server, so JIT-compiled (or
cache-loaded) numba kernels warmed here are ready in each worker, including
the ones started after a crash. Never raises: a failed warm-up only costs time.
"""

from __future__ import annotations


def _warm() -> None:
    try:
        from rcatool.engine.api import diagnose
        from rcatool.model.simulate import FaultSpec, Scenario, simulate
        sim = simulate(Scenario(duration=40.0, noise=0.02, excitation="steps", seed=0,
                                faults=(FaultSpec("process", "pressure_drop", 25.0, 4e4),)))
        diagnose(sim.log)
    except Exception:  # pragma: no cover - warm-up is best effort
        pass


_warm()
