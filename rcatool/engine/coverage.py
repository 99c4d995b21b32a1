"""Which stretches of a valve's record the decision rule judged, and which it could not.

A window the rule decides (a change confirmed, or an alarm dismissed with the
power to see a change) has examined every sample in it: the model, with the
confirmed change if any, explains the data there. A window it cannot decide
leaves its stretch *undetermined*. Windows overlap (a fit window reaches back
before its alarm, a drift window spans minutes), so a stretch one window
could not judge may be judged by an earlier or a later one: what stays
undetermined is each undecided stretch minus the union of the decided
windows, whichever came first. :class:`Coverage` keeps both, in record
seconds [s].
"""

from __future__ import annotations

__all__ = ["Coverage"]


def _minus(t0: float, t1: float, spans: list[tuple[float, float]],
           min_len: float) -> list[tuple[float, float]]:
    """The pieces of ``[t0, t1]`` outside the sorted, disjoint ``spans`` (shorter ones dropped)."""
    out = []
    cur = t0
    for s0, s1 in spans:
        if s1 <= cur:
            continue
        if s0 >= t1:
            break
        if s0 > cur:
            out.append((cur, min(s0, t1)))
        cur = max(cur, s1)
        if cur >= t1:
            break
    if cur < t1:
        out.append((cur, t1))
    return [(a, b) for a, b in out if b - a >= min_len]


class Coverage:
    """Decided windows (merged) and undetermined stretches net of them, in [s].

    ``min_len`` [s] is the shortest piece worth keeping (a sample period: a
    piece shorter than that holds no sample the decided windows missed).
    """

    def __init__(self, min_len: float):
        self.min_len = float(min_len)
        self.judged: list[tuple[float, float]] = []
        self.undetermined: list[tuple[float, float, str]] = []

    def decided(self, t0: float, t1: float) -> None:
        """Window ``[t0, t1]`` was judged: merge it, and trim the stretches it covers."""
        spans = []
        lo, hi = t0, t1
        for s0, s1 in self.judged:
            if s1 < lo or s0 > hi:
                spans.append((s0, s1))
            else:
                lo, hi = min(lo, s0), max(hi, s1)
        spans.append((lo, hi))
        spans.sort()
        self.judged = spans
        self.undetermined = [(a, b, why) for s0, s1, why in self.undetermined
                             for a, b in _minus(s0, s1, [(lo, hi)], self.min_len)]

    def undecided(self, t0: float, t1: float, reason: str) -> None:
        """Window ``[t0, t1]`` could not be judged: keep what no decided window covers,
        merged with the undetermined stretches it overlaps (they keep their first reason)."""
        for a, b in _minus(t0, t1, self.judged, self.min_len):
            keep = []
            for s0, s1, why in self.undetermined:
                if s1 < a or s0 > b:
                    keep.append((s0, s1, why))
                else:
                    a, b, reason = min(a, s0), max(b, s1), why if s0 <= a else reason
            keep.append((a, b, reason))
            keep.sort()
            self.undetermined = keep

    def forget_before(self, t: float) -> None:
        """Drop decided windows ending before ``t`` [s] (no later window reaches back there)."""
        self.judged = [s for s in self.judged if s[1] >= t]
