"""Every setting that changes a diagnosis (all recorded in the report).

How the record is read (chunk size, threads) never changes a verdict and is
not here: see :class:`rcatool.engine.engine.StreamSettings`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from rcatool.diagnosis.detection import DetectionSettings
from rcatool.diagnosis.observers import DEFAULT_GAMMA, DEFAULT_SPEEDUP
from rcatool.errors import ConfigError
from rcatool.model.process import DEFAULT_MIN_DRIVE_K
from rcatool.model.replay import COMMAND_TIMINGS, command_ramps

__all__ = ["DiagnoseSettings", "DRIFT_MODELS"]

#: Drift trackers (see DiagnoseSettings.drift_model).
DRIFT_MODELS = ("auto", "trend", "level", "inlet")


@dataclass(frozen=True)
class DiagnoseSettings:
    """Every setting of a diagnosis run.

    Attributes
    ----------
    baseline_until_s : float or None
        End of the healthy baseline window [s since the first sample]; None =
        25 % of the record's first segment (of the record's length when it is
        known in advance), between 10 s and 1 h.
    estimator_model : str
        ``auto``, ``cv`` or ``ca`` (Kalman derivative estimator).
    estimator_q, estimator_r : float or None
        Fix the estimator's process-noise density / measurement variance
        (None = from the data).
    detection : DetectionSettings
    observer_speedup : float
        Slow observer pole as a multiple of the valve's slow pole.
    gamma : float
        RCA adaptation gain (the paper's adaptive observers, drawn in reports).
    min_drive_K : float
        Conditioning guard of the flow reconstruction [K].
    estimator_min_bandwidth : float
        Lowest bandwidth of the derivative estimator [rad/s]: the temperatures
        answer a valve fault within about a second (process poles -2.56 and
        -0.33 1/s), so the estimator must follow at least that fast.
    calibrate : bool
        Self-calibrate the plant on the healthy baseline (skipped when the
        plant file carries a stored calibration); its covariance becomes the
        prior of the decision rule's nuisance parameters.
    drift_window_s : float
        Memory of the slow-drift trackers of the fast detectors [s].
    drift_model : str
        ``trend`` (follows the wander of unlogged inlet temperatures, and
        ramps with it), ``inlet`` (as trend, and the temperature residual's
        drift is taken for an inlet offset whose effect follows the flow),
        ``level`` (offsets only: ramps stay visible), or ``auto`` (``level``
        when the log records both inlet temperatures, else ``inlet``).
    replay_step_s : float
        Integration step of the decision rule's replays [s] (RK4 with exact
        valve sub-steps; at 0.1 s the local error is ~1e-5 of the temperature
        differences).
    kernel_step_s : float
        Integration step of the per-sample detection replays [s].
    slow_block_s : float
        Block length of the slow-drift detector [s].
    command_timing : str
        How the logged commands behave between samples in every replay: ``held`` (the
        log is on the controller's clock), ``ramp`` (a straight line between samples:
        the expected path of a command that changed at an unknown time in the period,
        as in a historian's export) or ``auto`` (``ramp`` when the sample period exceeds
        a controller's scan; :func:`rcatool.model.replay.command_ramps`). A diagnosis
        against a stored calibration resolves ``auto`` to the path the calibration took;
        after a self-calibration, a slow log is taken as held when its baseline readings
        show the moves at their samples (:mod:`rcatool.diagnosis.command_timing`).
    """

    baseline_until_s: float | None = None
    estimator_model: str = "auto"
    estimator_q: float | None = None
    estimator_r: float | None = None
    detection: DetectionSettings = DetectionSettings()
    observer_speedup: float = DEFAULT_SPEEDUP
    gamma: float = DEFAULT_GAMMA
    min_drive_K: float = DEFAULT_MIN_DRIVE_K
    estimator_min_bandwidth: float = 2.0
    calibrate: bool = True
    drift_window_s: float = 120.0
    drift_model: str = "auto"
    replay_step_s: float = 0.1
    kernel_step_s: float = 0.1
    slow_block_s: float = 30.0
    command_timing: str = "auto"

    def __post_init__(self):
        if self.drift_model not in DRIFT_MODELS:
            raise ConfigError(f"drift model {self.drift_model!r}: expected one of "
                              f"{', '.join(DRIFT_MODELS)}")
        if self.command_timing not in COMMAND_TIMINGS:
            raise ConfigError(f"command timing {self.command_timing!r}: expected one of "
                              f"{', '.join(COMMAND_TIMINGS)}")

    def ramps(self, dt: float) -> bool:
        """Whether the replays ramp the commands between samples at sample period ``dt``
        [s] (:attr:`command_timing`)."""
        return command_ramps(self.command_timing, dt)

    def command_path(self, dt: float) -> str:
        """``"ramp"`` or ``"held"``: :meth:`ramps` as the report and a calibration name it."""
        return "ramp" if self.ramps(dt) else "held"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)
