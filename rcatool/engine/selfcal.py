"""The default self-calibration of a diagnosis on the record's own healthy baseline.

:func:`calibrate_on_baseline` fits, by output-error least squares with the
data-sheet uncertainty as a prior (:func:`rcatool.engine.calibrate.self_calibrate`,
a maximum a posteriori fit), what the baseline identifies: hA, the valves'
flow gains and command offsets, the inlet temperatures that are not logged, the
sensor lag, and the valves' dry-friction dead bands as nuisance parameters
(fitted so that the lag and the flow gains do not absorb them, not applied:
BAND_NUISANCE). Its posterior covariance is then the prior of the decision
rule's nuisance parameters (:func:`nuisance_rows`).

A fitted value is applied only when it is more than SELF_CAL_SIGMA standard
deviations and the model's stated accuracy away from nominal (an exact plant
keeps its nominal model). A fit that would move a constant more than
SELF_CAL_MAX_PRIOR prior standard deviations from its data sheet is a misfit
of the model, not a calibration: it is refused, and the report says that the
model does not fit this plant. A command offset is exempt
(FAULT_STATES): a pneumatic leak already present when the record begins moves
it as far as the fault goes, and the record is then diagnosed relative to that
faulty valve, with a drift warning that names it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rcatool.engine.calibrate import DEFAULT_FIT, PRIOR_SD, self_calibrate
from rcatool.errors import ConfigError, InputError
from rcatool.model.plant import Plant

__all__ = ["BaselineCalibration", "calibrate_on_baseline", "SELF_CAL_SIGMA", "FAULT_STATES",
           "BAND_NUISANCE", "BAND_AT_BOUND_PERCENT",
           "SELF_CAL_MAX_PRIOR", "SELF_CAL_MAX_S"]

#: Applied only when more than this many standard deviations from nominal ...
SELF_CAL_SIGMA = 3.0
#: ... and by more than the model's stated accuracy: hA and the valve coefficients to
#: this fraction, the inlet temperatures to SELF_CAL_FLOOR_K [K], the sensor lag to
#: SELF_CAL_FLOOR_TAU_S [s] (on a quiet log the standard deviations shrink to the
#: replay's numerical error, and "correcting" hA by 0.2 % only moves the model away
#: from a plant that matches it).
SELF_CAL_FLOOR_REL = 0.01
SELF_CAL_FLOOR_K = 0.1
SELF_CAL_FLOOR_TAU_S = 0.05
#: A fit further than this many data-sheet standard deviations from nominal is refused.
SELF_CAL_MAX_PRIOR = 4.0
#: Parameters a fault moves (a leak is a command offset), so no data sheet bounds them: a
#: large fitted value is a fault the record begins with, reported by a drift warning, not
#: a misfit of the model.
FAULT_STATES = ("pc_offset_process", "pc_offset_utility")
#: Fitted, never applied: the dry friction (dead band and Fs / Fc). A band the model does
#: not know delays the response at every reversal of the command as a sensor lag does,
#: so a fit without it moves the lag to imitate it (a 0.91 % band fitted as a 1.97 s lag
#: for a true 1.07 s); fitted with it, the lag is the lag. The band itself is not
#: trustworthy enough on a baseline of a minute or two to diagnose with (a plant file's
#: correct 0.5 % band came out at 0.1-0.2 % on 75-s baselines of +-10 % steps): the
#: plant file's friction is kept, the decision rule replays the healthy bands it does not
#: know (:func:`rcatool.diagnosis.decision.healthy_band`), and ``rcatool calibrate`` on a
#: long healthy log learns them.
FRICTION_FIT = ("dead_band", "friction_ratio")
BAND_NUISANCE = tuple(f"{f}_{v}" for f in FRICTION_FIT for v in ("process", "utility"))
#: A dead band fitted within this much of its lower bound 0 [% of travel] is held there
#: and the baseline fitted again without it (the active constraint of a bounded fit: the
#: others' optimum is then the fit without it, and its one-sided uncertainty is no
#: Gaussian to widen their posterior with; on a frictionless plant a band fitted at 0
#: +- 0.2 % had widened the flow gains' uncertainty, and sized a leak ramp 9 % small).
BAND_AT_BOUND_PERCENT = 1e-3

#: Longest stretch of the baseline the self-calibration fits [s] (its cost grows with
#: the window; ten minutes identify what a baseline can).
SELF_CAL_MAX_S = 600.0


def _baseline_fit(log, plant: Plant, window: tuple[int, int], command_timing: str):
    """The self-calibration's fit (module doc): :data:`DEFAULT_FIT`, then again without the
    friction of each valve whose dead band came out at its bound (BAND_AT_BOUND_PERCENT)."""
    cal = self_calibrate(log, plant, window, fit=DEFAULT_FIT, command_timing=command_timing)
    at_bound = [v.name for v in plant.valves
                if (p := cal.parameter(f"dead_band_{v.name}")).get("status") == "fitted"
                and p["value"] <= BAND_AT_BOUND_PERCENT]
    if not at_bound:
        return cal
    fit = [f for f in DEFAULT_FIT if f not in FRICTION_FIT]
    fit += [f"{f}.{v.name}" for f in FRICTION_FIT for v in plant.valves
            if v.name not in at_bound]
    return self_calibrate(log, plant, window, fit=fit, command_timing=command_timing)


def _scale(p: dict, plant: Plant) -> float:
    """What parameter ``p``'s relative uncertainties are fractions of, in its unit: its
    nominal value (hA, Cv), the valve's nominal command (a command offset), else 1."""
    if p["name"] in ("hA", "Cv_process", "Cv_utility"):
        return abs(p["nominal"])
    if p["name"].startswith("pc_offset_"):
        return plant.valve(p["name"][len("pc_offset_"):]).pc_nominal
    return 1.0


def _floor(p: dict, plant: Plant) -> float:
    """Smallest deviation from nominal self-calibration applies for parameter ``p``."""
    if p["name"] in ("Tpi", "Tui"):
        return SELF_CAL_FLOOR_K
    if p["name"] == "sensor_tau":
        return SELF_CAL_FLOOR_TAU_S
    return SELF_CAL_FLOOR_REL * _scale(p, plant)


def _prior_sd(p: dict, plant: Plant) -> float:
    """The data-sheet 1-sigma of parameter ``p`` in its own unit."""
    return PRIOR_SD[p["name"]] * _scale(p, plant)


def _apply(plant: Plant, params: list[dict]) -> Plant:
    """The plant with the calibrated values of ``params`` (names of rcatool.engine.calibrate)."""
    dc = dataclasses
    proc = plant.process
    valves = {v.name: v for v in plant.valves}
    for p in params:
        name, value = p["name"], float(p["value"])
        if name in ("hA", "Tpi", "Tui", "sensor_tau"):
            proc = dc.replace(proc, **{name: value})
        elif name.startswith("Cv_") and name[3:] in valves:
            valves[name[3:]] = dc.replace(valves[name[3:]], Cv=value)
        elif name.startswith("pc_offset_") and name[10:] in valves:
            valves[name[10:]] = dc.replace(valves[name[10:]], pc_offset=value)
        else:
            raise ValueError(f"self-calibration cannot apply {name!r}")
    return dc.replace(plant, process=proc, valves=tuple(valves[v.name] for v in plant.valves))


@dataclasses.dataclass(frozen=True)
class BaselineCalibration:
    """What the baseline calibration did: the ``plant`` to diagnose with, the
    :class:`rcatool.engine.calibrate.Calibration` (None when not run), the names of the
    parameters ``applied``, and whether the fit was ``refused`` (a model misfit)."""

    plant: Plant
    cal: object = None
    applied: tuple = ()
    refused: bool = False

    def nuisance_rows(self) -> tuple[list[dict] | None, str]:
        """The calibrated parameters the decision rule's nuisance prior starts from, and
        their source: this self-calibration's, else a stored calibration's, else None."""
        if self.cal is not None and not self.refused:
            return list(self.cal.parameters), "baseline self-calibration"
        table = (self.plant.calibration or {}).get("parameters")
        if table:
            return [{"name": k, **v} for k, v in table.items()], "plant file calibration"
        return None, "data sheet"

    def summary(self) -> dict:
        """What was calibrated, for the report: source, and per parameter value/std/drift
        (for a self-calibration each with ``applied``)."""
        if self.cal is not None:
            keep = ("name", "unit", "nominal", "value", "std", "status", "identifiable",
                    "drift_pct", "reason")
            params = [{**{k: p.get(k) for k in keep}, "applied": p["name"] in self.applied}
                      for p in self.cal.parameters]
            return {"source": "baseline self-calibration", "applied": list(self.applied),
                    "refused": self.refused, "parameters": params,
                    "drift_warnings": list(self.cal.drift_warnings)}
        if self.plant.calibration:
            return {"source": "plant file", "table": dict(self.plant.calibration)}
        return {"source": "none (nominal plant)"}


def calibrate_on_baseline(log, plant: Plant, window: tuple[int, int], enabled: bool,
                          faulty: bool, warnings: list,
                          command_timing: str = "auto") -> BaselineCalibration:
    """Self-calibrate on samples ``window`` of ``log`` (module doc), with the commands
    between samples as ``command_timing`` says (DiagnoseSettings.command_timing).

    Not run when ``enabled`` is off or the plant file carries a stored
    calibration; skipped, with a warning, when the baseline looks ``faulty``.
    """
    if not enabled or plant.calibration:
        return BaselineCalibration(plant)
    if faulty:
        warnings.append("self-calibration skipped: the baseline looks faulty")
        return BaselineCalibration(plant)
    a, b = window
    a = max(a, b - int(round(SELF_CAL_MAX_S / log.dt)))
    try:
        cal = _baseline_fit(log, plant, (a, b), command_timing)
    except (ConfigError, InputError, ValueError, np.linalg.LinAlgError) as exc:
        warnings.append(f"self-calibration on the baseline skipped: {exc}")
        return BaselineCalibration(plant)
    fitted = [p for p in cal.parameters if p.get("status") == "fitted" and p.get("std")
              and p["name"] not in BAND_NUISANCE]
    far = [p for p in fitted if p["name"] not in FAULT_STATES
           and abs(p["value"] - p["nominal"]) > SELF_CAL_MAX_PRIOR * _prior_sd(p, plant)]
    if far:
        what = ", ".join(f"{p['name']} {p['value'] - p['nominal']:+.3g} {p['unit']} (data sheet "
                         f"+-{_prior_sd(p, plant):.3g})" for p in far)
        warnings.append("the model does not fit this plant: the baseline asks " + what +
                        "; self-calibration refused, the nominal model kept (calibrate the "
                        "plant on a longer healthy log, or check the plant file)")
        return BaselineCalibration(plant, cal, (), refused=True)
    used = [p for p in fitted
            if abs(p["value"] - p["nominal"]) > max(SELF_CAL_SIGMA * p["std"], _floor(p, plant))]
    if not used:
        return BaselineCalibration(plant, cal)
    warnings.extend(f"calibration: {w}" for w in cal.drift_warnings)
    return BaselineCalibration(_apply(plant, used), cal, tuple(p["name"] for p in used))
