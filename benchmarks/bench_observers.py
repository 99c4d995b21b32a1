"""Speed of the observer banks: 2 detection + 8 RCA observers over a 24-hour 10 Hz log.

    python benchmarks/bench_observers.py [--hours 24]

Generates the commands (PRBS +-10 %) and exact valve flows of a 24-hour log
(864,000 rows) with a fault on each valve, then replays the banks as the
diagnosis does (compiled kernels, exact ZOH discretisation) and prints rows/s
and the peak memory. The RCA banks are run over the whole record (worst case;
the diagnosis starts them at the detection time).
"""

from __future__ import annotations

import argparse
import resource
import time
import tracemalloc

import numpy as np

from rcatool.model.actuator import simulate_valve
from rcatool.diagnosis.observers import design_observer, run_detection_observer, run_rca_bank
from rcatool.model.plant import default_plant
from rcatool.model.simulate import make_command


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hours", type=float, default=24.0)
    args = ap.parse_args(argv)
    plant = default_plant()
    dt = 0.1
    n = int(args.hours * 3600 / dt)
    rng = np.random.default_rng(0)
    data = []
    for v in plant.valves:
        pc = make_command("prbs", v.pc_nominal, 0.1, 5.0, n, dt, rng)
        _, F = simulate_valve(pc, dt, v, dk=0.2 * v.k)
        F = F * (1 + 0.01 * rng.standard_normal(n))
        data.append((v, pc, F))
    # compile once on a short slice
    for v, pc, F in data:
        d = design_observer(v, dt)
        run_detection_observer(d, pc[:100], F[:100])
        run_rca_bank(d, pc[:100], F[:100], 0)
    tracemalloc.start()
    t0 = time.perf_counter()
    for v, pc, F in data:
        d = design_observer(v, dt)
        _, X, _ = run_detection_observer(d, pc, F)
    t_det = time.perf_counter() - t0
    t1 = time.perf_counter()
    for v, pc, F in data:
        d = design_observer(v, dt)
        bank = run_rca_bank(d, pc, F, 0)
    t_rca = time.perf_counter() - t1
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    total = t_det + t_rca
    print(f"rows: {n:,} ({args.hours:g} h at 10 Hz), observers: 2 detection + 8 RCA")
    print(f"detection bank: {t_det:.3f} s ({n / t_det:,.0f} rows/s)")
    print(f"RCA banks:      {t_rca:.3f} s ({n / t_rca:,.0f} rows/s)")
    print(f"all 10 observers: {total:.3f} s ({n / total:,.0f} rows/s)")
    print(f"peak traced memory {peak / 2**20:.1f} MiB, max RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    print(f"final v_hat (utility, k) = {bank.v_hat[3, -1]:.1f} N/m (true change {0.2 * 6089:.1f})")


if __name__ == "__main__":
    main()
