"""The colours of causes and statuses, shared by the figures and the batch overview page.

Okabe-Ito hues (Okabe & Ito 2008), distinguishable with the common forms of
colour blindness; the statuses that are not a fault are pale or neutral so a
fault's cause colour always stands out against them.
"""

from __future__ import annotations

__all__ = ["CAUSE_COLOURS", "UNKNOWN_CAUSE_COLOUR", "STATUS_COLOURS", "cause_colour"]

#: One colour per root cause (figures' fit lines, the overview's faulty cells and episodes).
CAUSE_COLOURS = {"stem_friction": "#0072b2", "pressure_drop": "#d55e00",
                 "pneumatic_leak": "#009e73", "spring_stiffness": "#cc79a7",
                 "stiction": "#56b4e9"}
#: A detected fault whose cause could not be narrowed.
UNKNOWN_CAUSE_COLOUR = "#e69f00"
#: The overview's statuses other than faulty; "no data" is time no unit covers.
STATUS_COLOURS = {"healthy": "#dce8df", "undetermined": "#f0e442", "error": "#3d3d3d",
                  "no data": "#ffffff"}


def cause_colour(cause: str | None) -> str:
    """The colour of a cause id (the unknown-cause colour for None or an unknown id)."""
    return CAUSE_COLOURS.get(cause or "", UNKNOWN_CAUSE_COLOUR)
