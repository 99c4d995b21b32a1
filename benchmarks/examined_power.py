"""How far a valve's "examined for" flow change is from one the CUSUMs detect reliably.

    python benchmarks/examined_power.py

A valve is reported examined for flow changes down to its output-error rule's step
reference: the shift ``2 kappa`` [whitened sigma] whose *expected* CUSUM path, through
the drift tracker, just reaches the decision interval ``h``
(:func:`rcatool.diagnosis.detection.decidable_kappa`), which is the 50 %-power point.
The move test's claims use POWER instead (the expected sum less ``z_0.95 sqrt(n)``
must reach ``h``). For each sample period and tracker (the trend tracker, which the
``inlet`` mode runs too, and the level tracker), with the rule's own ``kappa`` and
``h`` (the default false-alarm budget), this prints the smallest shift reaching ``h``
on the expected path (``mu50``, which equals the claim where the tracker binds) and
with the POWER margin (``mu95``), and ``mu95 / 2 kappa``: how much larger the change
a valve is reliably examined for is than the change it is reported examined for.
Idealised: a sharp step and unit-variance whitened increments; nothing is simulated.
"""

from __future__ import annotations

import math

import numpy as np

from rcatool.diagnosis.chain import tracker_step_response
from rcatool.diagnosis.detection import (CUSUM_CLIP, CUSUM_KAPPA, KAPPA_SPACING,
                                         decidable_kappa, siegmund_h)
from rcatool.diagnosis.settings import DiagnoseSettings

#: One-sided normal quantile of the move test's POWER (0.95).
Z_POWER = 1.645


def smallest_shift(g: np.ndarray, kappa: float, h: float, z: float) -> float:
    """Smallest shift mu [sigma] whose expected CUSUM path ``sum (min(mu g_j, clip) -
    kappa)`` less ``z sqrt(n)`` reaches ``h`` at some sample n (bisection)."""
    n = np.arange(1, g.size + 1)

    def reaches(mu):
        return float(np.max(np.cumsum(np.minimum(mu * g, CUSUM_CLIP) - kappa) - z * np.sqrt(n))) >= h

    lo, hi = 0.0, 50.0
    if not reaches(hi):
        return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if reaches(mid) else (mid, hi)
    return hi


def main() -> int:
    s = DiagnoseSettings()
    rate = s.detection.rate("output_error")
    print("| period s | tracker | kappa | h | claimed 2 kappa | mu50 | mu95 | mu95 / claimed |")
    print("|---|---|---|---|---|---|---|---|")
    for dt in (0.1, 1.0, 5.0, 10.0):
        for kind in ("trend", "level"):
            g = tracker_step_response(kind, dt, s.drift_window_s)
            arl0 = (3600.0 / dt) / (rate / 2.0)
            kappa = decidable_kappa(g, arl0)
            # a reference at least KAPPA_SPACING times CUSUM_KAPPA runs on half the rate
            h = siegmund_h(kappa, 2.0 * arl0 if kappa >= KAPPA_SPACING * CUSUM_KAPPA else arl0)
            m50 = smallest_shift(g, kappa, h, 0.0)
            m95 = smallest_shift(g, kappa, h, Z_POWER)
            print(f"| {dt:g} | {kind} | {kappa:.2f} | {h:.1f} | {2 * kappa:.2f} | {m50:.2f} | "
                  f"{m95:.2f} | {m95 / (2 * kappa):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
