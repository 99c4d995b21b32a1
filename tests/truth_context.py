"""The utility valve's fit context built from a simulation's truth, for the fit tests.

Temperatures and the valve state are the simulator's, so only what a test makes wrong
(an inlet, a dead band the model lacks) differs from the model the fits replay.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rcatool.diagnosis.fits import FluidContext


def utility_truth_context(sim, process, a: int) -> tuple[FluidContext, tuple[float, float]]:
    """(context of the utility fluid over the whole record, the valve's true state (X, X')
    at sample ``a``) of ``sim`` (10 Hz), with ``process``'s constants (the model's)."""
    tr, dt = sim.truth, 0.1
    Tp, Tu = tr["Tp_true"].to_numpy(), tr["Tu_true"].to_numpy()
    ctx = FluidContext(T_meas=sim.log["Tu"].to_numpy(), T0=Tu, Tm0=Tu, T_other=Tp,
                       dT_other=np.gradient(Tp, dt), T_in=np.full(Tu.size, process.Tui),
                       V=process.Vu, a_hx=process.b, tau=0.0, nsub=1, dt=dt)
    x = tr["X2"].to_numpy()
    return ctx, (x[a], (x[a + 1] - x[a - 1]) / (2 * dt))


def friction_month_utility(plant):
    """(utility valve, plant) of ``plant`` with the friction month plant's utility dry
    friction: Fc = 116 N, Fs = 1.2 Fc."""
    v = dataclasses.replace(plant.valve("utility"), coulomb_friction=116.0,
                            static_friction=139.2)
    return v, dataclasses.replace(plant, valves=(plant.valves[0], v))
