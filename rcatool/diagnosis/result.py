"""Diagnosis results as plain data; every writer reads these, never the engine.

:meth:`Diagnosis.to_report` builds the JSON report of the interface contract
(schema ``rcatool.report/1``, ``rcatool/schema/report.schema.json``), with
these extensions (all optional for readers): ``root_cause.onset_s`` /
``onset_at`` (fitted onset), ``root_cause.ramp_s`` (0 = abrupt),
``root_cause.change_std`` (1-sigma of the size), ``root_cause.relative_change``
(change / nominal), ``root_cause.explanation`` (why rivals remain),
``detection.scale_s`` (time scale that fired), ``valves[].notes``, and the
top-level ``settings``, ``baseline`` and ``episodes`` blocks (``episodes`` is
in the schema; ``valves[]`` describe the latest state, ``episodes`` the history).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rcatool.version import __version__
from rcatool.model.faults import CAUSES

__all__ = ["Detection", "RootCause", "Candidate", "ValveDiagnosis", "ValveTraces", "FrontEnd",
           "Diagnosis", "SCHEMA_ID", "jsonable", "RecordInfo", "Episode", "TrendPoint", "EpisodeWindow", "Timeline"]

SCHEMA_ID = "rcatool.report/1"


def _num(x) -> float | None:
    """A JSON-safe float: None for NaN/inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class Detection:
    """When a valve's detection residual crossed its threshold."""

    index: int
    time_s: float
    threshold: float        # alarm level of the rule that fired, in ``unit``
    peak_residual: float    # largest residual after the alarm, in ``unit``
    scale_s: float          # running-median window that fired [s] (0 for the CUSUM)
    rule: str = "median"    # "median" (multi-scale), "cusum" or "output_error"
    alarm_time_s: float | None = None  # when the rule raised the alarm [s]
    #: unit of threshold and peak_residual: "m^3/s" for the flow-residual rules
    #: ("median": running-median level; "cusum": the persistent shift it is tuned
    #: to), "K" for "output_error" (temperature shift), "-" for "move_test"
    #: (CUSUM decision interval and largest per-move score, in standard deviations)
    unit: str = "m^3/s"


@dataclass(frozen=True)
class RootCause:
    """The named cause of a detected fault, with its size and the rivals not ruled out."""

    cause: str
    parameter: str
    unit: str
    nominal: float
    estimated_change: float
    change_std: float
    isolation_time_s: float | None
    confidence: float
    ambiguous_with: tuple[str, ...]
    onset_s: float
    ramp_s: float
    commands_moved: bool
    dead_band_pct: tuple[float, float] | None = None   # stiction: (nominal, now) [% of travel]

    @property
    def relative_change(self) -> float:
        """Change as a fraction of the nominal value [-] (NaN when the nominal is 0, as a
        data sheet's unstated Coulomb friction is)."""
        return self.estimated_change / self.nominal if self.nominal else float("nan")


@dataclass(frozen=True)
class Candidate:
    """One cause's best fit (see :mod:`rcatool.diagnosis.fits`)."""

    cause: str
    estimated_change: float
    residual_rms: float
    score: float
    bic: float
    onset_s: float
    ramp_s: float
    change_std: float


@dataclass(frozen=True)
class ValveDiagnosis:
    """Verdict for one valve."""

    valve: str
    status: str
    detection: Detection | None
    root_cause: RootCause | None
    candidates: tuple[Candidate, ...]
    notes: tuple[str, ...] = ()
    baseline: Any = None
    #: stretches the data could not judge: (from [s], to [s], reason)
    undetermined: tuple[tuple[float, float, str], ...] = ()


@dataclass(frozen=True)
class ValveTraces:
    """Per-sample signals of one valve, for figures (whole-record arrays)."""

    F_tilde: np.ndarray
    F_hat: np.ndarray
    residual: np.ndarray
    ok: np.ndarray
    threshold: Any
    rca: Any
    F_causal: np.ndarray | None = None
    T_residual: np.ndarray | None = None
    move_test: Any = None
    fit_window: tuple[float, float] | None = None   # last fit window [s]


@dataclass(frozen=True)
class FrontEnd:
    """Smoothed temperatures [degC] and reconstructed flows [m^3/s]."""

    Tp_smooth: np.ndarray
    Tu_smooth: np.ndarray
    Fp: np.ndarray
    Fu: np.ndarray
    estimator: list


@dataclass(frozen=True)
class TrendPoint:
    """Size of an episode's fault at one time: the cumulative change since nominal."""

    time_s: float
    estimated_change: float   # [unit of the episode's parameter]
    change_std: float         # 1-sigma [same unit]


@dataclass(frozen=True)
class EpisodeWindow:
    """Traces around an episode's detection, for its zoomed figure (window-local arrays).

    ``T_meas`` is the raw reading of the valve's fluid, ``T_model`` the model
    replay the detector compared it with (the valve's model before the
    change), ``T_fit`` the replay with the fitted cause [degC]; ``pc`` the
    command [Pa]; ``F_tilde`` the causal reconstructed flow and ``F_hat`` the
    detection observer's flow [m^3/s].
    """

    time_s: np.ndarray
    fluid: str                 # "Tp" or "Tu"
    T_meas: np.ndarray
    T_model: np.ndarray
    T_fit: np.ndarray
    pc: np.ndarray
    F_tilde: np.ndarray
    F_hat: np.ndarray


@dataclass(frozen=True)
class Episode:
    """One fault episode of one valve: from onset to return-to-healthy (or the end).

    ``estimated_change`` / ``change_std`` are the latest cumulative size since
    the nominal value; ``trend`` lists every size estimate in time order (an
    incipient fault is re-estimated each time it grows past the detector's
    threshold). ``end_s`` is the fitted onset of the change that brought the
    valve back to its nominal behaviour (a repair), None while still active.
    """

    valve: str
    cause: str
    parameter: str
    unit: str
    nominal: float
    onset_s: float
    detection_s: float
    rule: str
    estimated_change: float
    change_std: float
    confidence: float
    ambiguous_with: tuple[str, ...]
    kind: str = "abrupt"            # "abrupt" or "incipient"
    ramp_s: float = 0.0
    end_s: float | None = None
    trend: tuple[TrendPoint, ...] = ()
    window: EpisodeWindow | None = None
    dead_band_pct: tuple[float, float] | None = None   # stiction: (nominal, now) [% of travel]

    @property
    def active(self) -> bool:
        return self.end_s is None

    @property
    def relative_change(self) -> float:
        return self.estimated_change / self.nominal if self.nominal else float("nan")


@dataclass(frozen=True)
class Timeline:
    """Coarse envelope of a whole record, bounded in size (for long logs' figures).

    ``time_s`` are bucket starts [s since the first sample], ``step_s`` the
    bucket length [s]; ``series`` maps a name (``Tp``, ``Tu`` [degC], ``pc1``,
    ``pc2`` [Pa], ``e_T:process``, ``e_T:utility`` [K]: output-error residual
    against the current model) to (min, mean, max) arrays per bucket (NaN for
    an empty bucket).
    """

    time_s: np.ndarray
    step_s: float
    series: dict


@dataclass(frozen=True)
class RecordInfo:
    """What a report needs of a streamed record that was never held in memory.

    Stands in for :class:`rcatool.io.reader.LogData` in :class:`Diagnosis` (same
    attribute names): ``time_s`` holds only the first and last sample times
    [s], ``signals`` is empty.
    """

    path: Any
    sha256: str | None
    rows: int
    time_s: np.ndarray
    dt: float
    t0: Any = None
    gaps: tuple = ()
    warnings: tuple = ()
    segments: tuple = ()
    signals: dict = field(default_factory=dict)
    sources: tuple = ()
    units_from_headers: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.rows)


@dataclass(frozen=True)
class Diagnosis:
    """Result of :func:`rcatool.diagnose`.

    Attributes
    ----------
    log : LogData or RecordInfo
        The canonical record that was analysed (a :class:`RecordInfo` for a
        streamed record: no samples in memory).
    plant : Plant
    settings : DiagnoseSettings
    valves : tuple of ValveDiagnosis
        Process valve first.
    traces : dict
        Valve name -> :class:`ValveTraces`.
    front : FrontEnd or None
        None for a streamed record (no whole-record arrays).
    warnings : tuple of str
        Data-quality notes (reader repairs and analysis warnings).
    baseline : (float, float)
        Healthy baseline window used [s].
    episodes : tuple of Episode
        Every fault episode found, in onset order (a short log has at most
        one per valve, still active at its end).
    timeline : Timeline or None
        Whole-record envelope (streamed long logs; their ``traces`` are empty).
    """

    log: Any
    plant: Any
    settings: Any
    valves: tuple[ValveDiagnosis, ...]
    traces: dict
    front: FrontEnd | None
    warnings: tuple[str, ...] = ()
    baseline: tuple[float, float] = (0.0, 0.0)
    extra: dict = field(default_factory=dict)
    episodes: tuple = ()
    timeline: Any = None

    def valve(self, name: str) -> ValveDiagnosis:
        return next(v for v in self.valves if v.valve == name)

    @property
    def any_fault(self) -> bool:
        return any(v.status == "faulty" for v in self.valves)

    def timestamp(self, t_s: float | None) -> str | None:
        """ISO timestamp of a time [s since the first sample] to the millisecond, None without
        timestamps."""
        if t_s is None or self.log.t0 is None:
            return None
        import pandas as pd
        return (self.log.t0 + pd.Timedelta(seconds=round(float(t_s), 3))).isoformat()

    # ------------------------------------------------------------------ report
    def to_report(self) -> dict[str, Any]:
        """The JSON report (interface contract, schema rcatool.report/1, extended)."""
        log = self.log
        n = len(log.time_s)
        source = {"path": str(log.path) if log.path is not None else "<frame>",
                  "sha256": log.sha256 or _frame_sha(log),
                  "rows": int(log.rows), "t_start_s": float(log.time_s[0]) if n else 0.0,
                  "t_end_s": float(log.time_s[-1]) if n else 0.0,
                  "sample_period_s": float(log.dt)}
        if log.t0 is not None:
            source["t_start_at"] = self.timestamp(0.0)
        warnings = list(self.warnings)
        for v in self.valves:
            warnings.extend(f"{v.valve} valve: {note}" for note in v.notes)
        quality = {"warnings": warnings,
                   "gaps": [{"from_s": float(a), "to_s": float(b)} for a, b in log.gaps]}
        if log.units_from_headers:   # signal -> unit read from its column header
            quality["units_from_headers"] = dict(log.units_from_headers)
        if self.extra.get("commands_between_samples"):   # held | ramp (command_timing)
            quality["commands_between_samples"] = self.extra["commands_between_samples"]
        if self.extra.get("compression_deviation"):   # tag -> value, unit, source
            quality["compression_deviation"] = {
                k: {**v, "value": v["value"] if math.isfinite(v["value"]) else None}
                for k, v in self.extra["compression_deviation"].items()}
        return {
            "schema": SCHEMA_ID,
            "tool_version": __version__,
            "source": source,
            "plant": {"name": self.plant.name, "config_sha256": self.plant.config_sha256},
            "data_quality": quality,
            "baseline": {"from_s": self.baseline[0], "to_s": self.baseline[1]},
            "settings": jsonable(self.settings.to_dict()),
            "estimator": jsonable(self.extra.get("estimator", self.front.estimator
                                                  if self.front is not None else [])),
            "calibration": jsonable(self.extra.get("calibration", {"source": "none"})),
            "valves": [self._valve_report(v) for v in self.valves],
            "episodes": [self._episode_report(e) for e in self.episodes],
            "undetermined": [{"valve": v.valve, "from_s": round(a, 3), "to_s": round(b, 3),
                              "from_at": self.timestamp(a), "to_at": self.timestamp(b),
                              "reason": why} for v in self.valves for a, b, why in v.undetermined],
        }

    def _episode_report(self, e: Episode) -> dict[str, Any]:
        return {"valve": e.valve, "cause": e.cause, "parameter": e.parameter, "unit": e.unit,
                "nominal": e.nominal, "kind": e.kind, "status": "active" if e.active else "ended",
                "onset_s": e.onset_s, "onset_at": self.timestamp(e.onset_s),
                "detection_s": e.detection_s, "detection_at": self.timestamp(e.detection_s),
                "rule": e.rule, "end_s": e.end_s, "end_at": self.timestamp(e.end_s),
                "estimated_change": e.estimated_change, "change_std": _num(e.change_std),
                "relative_change": _num(e.relative_change), "confidence": float(e.confidence),
                "ambiguous_with": list(e.ambiguous_with), "ramp_s": e.ramp_s,
                **_dead_band(e.dead_band_pct),
                "trend": [{"time_s": p.time_s, "at": self.timestamp(p.time_s),
                           "estimated_change": p.estimated_change,
                           "change_std": _num(p.change_std)} for p in e.trend]}

    def _valve_report(self, v: ValveDiagnosis) -> dict[str, Any]:
        out: dict[str, Any] = {"valve": v.valve, "status": v.status, "detection": None,
                               "root_cause": None, "candidates": [], "notes": list(v.notes)}
        if v.detection is not None:
            d = v.detection
            out["detection"] = {"time_s": d.time_s, "at": self.timestamp(d.time_s),
                                "threshold": d.threshold, "peak_residual": d.peak_residual,
                                "rule": d.rule, "unit": d.unit, "scale_s": d.scale_s,
                                "alarm_time_s": d.alarm_time_s}
        if v.root_cause is not None:
            r = v.root_cause
            out["root_cause"] = {
                "cause": r.cause, "parameter": r.parameter, "unit": r.unit,
                "nominal": r.nominal, "estimated_change": r.estimated_change,
                "change_std": _num(r.change_std), "relative_change": _num(r.relative_change),
                **_dead_band(r.dead_band_pct),
                "isolation_time_s": r.isolation_time_s, "confidence": r.confidence,
                "ambiguous_with": list(r.ambiguous_with), "onset_s": r.onset_s,
                "onset_at": self.timestamp(r.onset_s), "ramp_s": r.ramp_s,
                "explanation": explain_ambiguity(r),
                "action": CAUSES[r.cause].action,
            }
        out["candidates"] = [{"cause": c.cause, "estimated_change": _num(c.estimated_change),
                              "residual_rms": _num(c.residual_rms), "score": float(c.score),
                              "onset_s": c.onset_s, "ramp_s": c.ramp_s}
                             for c in v.candidates]
        return out

    def summary(self) -> dict[str, Any]:
        """Plain-dict summary: per valve status, cause, size, times, confidence."""
        out = {}
        for v in self.valves:
            item: dict[str, Any] = {"status": v.status}
            if v.detection is not None:
                item["detection_time_s"] = v.detection.time_s
            if v.root_cause is not None:
                r = v.root_cause
                item.update(cause=r.cause, parameter=r.parameter, unit=r.unit,
                            estimated_change=r.estimated_change,
                            relative_change=_num(r.relative_change), onset_s=r.onset_s,
                            confidence=r.confidence, ambiguous_with=list(r.ambiguous_with))
            out[v.valve] = item
        return out


def _dead_band(pct: tuple[float, float] | None) -> dict[str, float]:
    """A stiction size's dead bands [% of travel] as report keys (none for other causes)."""
    if pct is None:
        return {}
    return {"dead_band_nominal_pct": float(pct[0]), "dead_band_pct": float(pct[1])}


def explain_ambiguity(r: RootCause) -> str | None:
    """Why rival causes could not be ruled out, and what would separate them."""
    if not r.ambiguous_with:
        return None
    rivals = ", ".join(CAUSES[c].title for c in r.ambiguous_with)
    if not r.commands_moved:
        return (f"{rivals} cannot be ruled out: the valve command stayed constant, so these "
                "causes end in the same flow step and only the first ~1 s of the transient "
                "differs. A step test on this valve (a few +-10 % command steps) would "
                "separate them.")
    return (f"{rivals} cannot be ruled out at this noise level; more command movement "
            "(a step test on this valve) or a longer record after the fault would separate them.")


def _frame_sha(log) -> str:
    """sha256 of an in-memory log's canonical content (for frames with no file)."""
    import hashlib
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(log.time_s).tobytes())
    for k in sorted(log.signals):
        h.update(k.encode())
        h.update(np.ascontiguousarray(log.signals[k]).tobytes())
    return h.hexdigest()


def jsonable(x):
    """``x`` with numpy scalars as Python numbers and NaN/inf as None (JSON-safe), recursively."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return _num(x)
    if isinstance(x, np.integer):
        return int(x)
    return x
