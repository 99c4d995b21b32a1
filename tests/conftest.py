"""Shared test fixtures and helpers.

* ``tests/reference.py`` holds the independent ``solve_ivp`` reference solver of
  the plant equations (:func:`reference.reference_solution`) and
  :func:`reference.max_temperature_error`; import it as ``from reference import
  ...`` (this file puts ``tests/`` on ``sys.path`` whatever pytest's import mode).
* Fixtures here:

  - ``case_a``: the paper's case (a) simulated with the default step
    (``scenario_preset("case-a")``) and the Radau reference solution of the
    same commands and faults, computed once per session.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)

from reference import reference_solution  # noqa: E402


@pytest.fixture(scope="session")
def case_a():
    """(Simulation, ReferenceSolution) of case (a): 120 s at 10 Hz, two abrupt faults."""
    from rcatool.model.simulate import scenario_preset, simulate
    sim = simulate(scenario_preset("case-a"))
    # Radau: on this constant-command case it is converged to ~1e-10 degC (LSODA
    # at the same tolerances to ~3e-9, Radau at rtol 1e-12 differs by 6e-11)
    ref = reference_solution(sim.plant, sim.scenario.faults,
                             sim.log[["pc1", "pc2"]].to_numpy(), 1.0 / sim.scenario.rate,
                             method="Radau")
    return sim, ref
