"""The lengths of the windows the engine judges alarms on [s], and of the history that holds
them: one place, since the confirmation (:mod:`rcatool.engine.valve`), the ranking again
(:mod:`rcatool.engine.review`), the batch's segment overlaps and the report's young-change
rule all depend on them.
"""

__all__ = ["FIT_BEFORE_S", "FIT_AFTER_S", "FIT_MARGIN_S", "FIT_MAX_BEFORE_S", "SLOW_WINDOW_S",
           "MIN_AFTER_ONSET_S", "HISTORY_S", "REVIEW_FIRST_S", "REVIEW_MAX_S"]

#: A fit window reaches this long before the alarm [s] ...
FIT_BEFORE_S = 60.0
#: ... and this long after it [s] (the data that size and name the change).
FIT_AFTER_S = 120.0
#: ... and at least this long before the detector's own onset estimate, or before a
#: stretch the rule could not judge [s] (a healthy stretch to compare with) ...
FIT_MARGIN_S = 20.0
#: ... but never more than this before the alarm [s] (slow-drift alarms: SLOW_WINDOW_S).
FIT_MAX_BEFORE_S = 600.0
#: The window a slow-drift alarm, or a growing episode's update, is judged on [s].
SLOW_WINDOW_S = 1200.0
#: A change is fitted with at least this much data after its onset [s].
MIN_AFTER_ONSET_S = 1.0
#: History kept for the fits, re-scans and move windows [s] (covers every window).
HISTORY_S = 1800.0
#: An open abrupt episode whose first window left rivals in its candidate set is ranked
#: again on that window extended by this much more data [s] (as much as it had after its
#: alarm) ...
REVIEW_FIRST_S = FIT_AFTER_S
#: ... and again each time the extension has doubled, while it stays within the longest
#: window a fit takes [s] (so at most four times, 120-960 s after the first window; the
#: history holds every such window: FIT_MAX_BEFORE_S + 960 s < HISTORY_S).
REVIEW_MAX_S = SLOW_WINDOW_S
