"""Assertions on verdicts shared by the tests (import as ``from verdicts import ...``)."""

from __future__ import annotations

FRICTION_NOT_EXAMINED = "stem friction not examined"


def assert_no_change_found(v) -> None:
    """A valve on a healthy log: ``healthy``, or ``undetermined`` only because its commands
    could not show stem friction (the one cause constant or small moves cannot examine)."""
    info = (v.valve, v.status, v.detection, v.root_cause, v.notes)
    assert v.status in ("healthy", "undetermined"), info
    if v.status == "undetermined":
        assert v.undetermined and all(why.startswith(FRICTION_NOT_EXAMINED)
                                      for _, _, why in v.undetermined), info
