"""Assertions on verdicts shared by the tests (import as ``from verdicts import ...``)."""

from __future__ import annotations

FRICTION_NOT_EXAMINED = "stem friction not examined"
#: Stiction, like stem friction, shows only in command moves large and many enough.
STICTION_NOT_EXAMINED = "stiction not examined"
#: The reason of a valve whose detectors are tuned coarser than the smallest promised fault
#: (rcatool.engine.result.PROMISED_FLOW_FRACTION): noisy logs, a model that fits loosely,
#: a drift tracker that absorbs steps at coarse sampling.
TOO_COARSE = "the detectors are tuned to changes of more than"


def assert_no_change_found(v) -> None:
    """A valve on a healthy log: ``healthy``, or ``undetermined`` only because its commands
    could not show stem friction or stiction (the causes constant or small moves cannot
    examine) or its detectors could not see the smallest promised fault (a noisy log)."""
    info = (v.valve, v.status, v.detection, v.root_cause, v.notes)
    assert v.status in ("healthy", "undetermined"), info
    if v.status == "undetermined":
        assert v.undetermined and all(why.startswith((FRICTION_NOT_EXAMINED,
                                                      STICTION_NOT_EXAMINED, TOO_COARSE))
                                      for _, _, why in v.undetermined), info
