"""Assertions on verdicts shared by the tests (import as ``from verdicts import ...``)."""

from __future__ import annotations

FRICTION_NOT_EXAMINED = "stem friction not examined"
#: Stiction, like stem friction, shows only in command moves large and many enough.
STICTION_NOT_EXAMINED = "stiction not examined"
#: The reason of a valve whose detectors are tuned coarser than the smallest promised fault
#: (rcatool.engine.result.PROMISED_FLOW_FRACTION): noisy logs, a model that fits loosely,
#: a drift tracker that absorbs steps at coarse sampling.
TOO_COARSE = "the detectors are tuned to changes of more than"
#: The reason of a window an alarm opened whose fits could neither confirm nor dismiss the
#: reference change even on an exact model: the noise, not a misfit, stands in the way
#: (rcatool.diagnosis.decision.imitated_by). The move test may alarm on healthy data
#: 1 / CONFIRM_ALPHA times as often as a level rule (detection.DetectionSettings.rate), so
#: a noisy healthy log can leave such a window.
WITHIN_NOISE = ("the data cannot tell", "even an exact model would leave it within the noise here")


def _power_reason(why: str) -> bool:
    """Whether ``why`` says the data lacked the power to judge (not that the model misfit)."""
    return why.startswith((FRICTION_NOT_EXAMINED, STICTION_NOT_EXAMINED, TOO_COARSE)) or (
        why.startswith(WITHIN_NOISE[0]) and why.endswith(WITHIN_NOISE[1]))


def assert_no_change_found(v) -> None:
    """A valve on a healthy log: ``healthy``, or ``undetermined`` only because its commands
    could not show stem friction or stiction (the causes constant or small moves cannot
    examine), its detectors could not see the smallest promised fault (a noisy log), or an
    alarm's window was within the noise even for an exact model."""
    info = (v.valve, v.status, v.detection, v.root_cause, v.notes)
    assert v.status in ("healthy", "undetermined"), info
    if v.status == "undetermined":
        assert v.undetermined and all(_power_reason(why) for _, _, why in v.undetermined), info
