"""One engine: the same verdicts however the record arrives (chunk sizes, file or memory).

The issue's equivalence criterion: scorecard-strata logs and a 6-hour record with a
friction fault in the middle, fed in chunks of 1 000 and 7 777 rows and as a single
chunk, give identical verdicts: status, cause, candidate set, onset and size to
1e-6 relative.
"""

from __future__ import annotations

import pandas as pd
import pytest

from rcatool.engine.api import StreamSettings, diagnose, diagnose_log_streamed, diagnose_stream
from rcatool.engine.logs import load_log
from rcatool.model.plant import default_plant
from rcatool.model.simulate import FaultSpec, Scenario, simulate, simulate_chunks

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

PLANT = default_plant()
CHUNKS = (1000, 7777)


def _verdicts(d):
    """Everything the equivalence criterion compares (sizes rounded to 1e-6 relative)."""
    def size(x):
        return float(f"{x:.7g}") if x is not None else None
    out = []
    for v in d.valves:
        r = v.root_cause
        out.append((v.valve, v.status, v.detection.time_s if v.detection else None,
                    None if r is None else (r.cause, tuple(r.ambiguous_with), round(r.onset_s, 6),
                                            size(r.estimated_change)),
                    tuple((a, b) for a, b, _ in v.undetermined)))
    eps = [(e.valve, e.cause, round(e.onset_s, 6), e.end_s, size(e.estimated_change),
            tuple(e.ambiguous_with)) for e in d.episodes]
    return out, eps


def _case(stratum_case: str):
    """A few logs of the scorecard's strata (seeds not the scorecard's)."""
    v = PLANT.valve("utility")
    if stratum_case == "moving-friction":
        f = FaultSpec("process", "stem_friction", 150.0, 1.5 * PLANT.valve("process").mu)
        return Scenario(name="m", duration=300.0, noise=0.03, excitation="prbs", faults=(f,),
                        seed=41)
    if stratum_case == "constant-leak":
        f = FaultSpec("utility", "pneumatic_leak", 110.0, -0.08 * v.pc_nominal)
        return Scenario(name="c", duration=240.0, noise=0.03, excitation="constant",
                        faults=(f,), seed=42)
    if stratum_case == "incipient-spring":
        f = FaultSpec("utility", "spring_stiffness", 100.0, 0.3 * v.k, ramp_s=90.0)
        return Scenario(name="i", duration=300.0, noise=0.03, excitation="steps", faults=(f,),
                        seed=43)
    if stratum_case == "reviewed-leak":
        # a process leak under a constant command, named a spring in its first window and
        # re-identified over the operator's step at 450 s (rcatool.engine.review.review)
        f = FaultSpec("process", "pneumatic_leak", 300.0, -100e3)
        return Scenario(name="r", duration=600.0, noise=0.03, controller="pi",
                        operator_steps=((450.0, 1.08 * PLANT.valve("process").pc_nominal),),
                        faults=(f,), seed=2)
    return Scenario(name="h", duration=600.0, noise=0.05, noise_kind="ar2", excitation="steps",
                    seed=44)


@pytest.mark.parametrize("case", ["moving-friction",
                                  pytest.param("constant-leak", marks=pytest.mark.slow),
                                  pytest.param("incipient-spring", marks=pytest.mark.slow),
                                  pytest.param("reviewed-leak", marks=pytest.mark.slow),
                                  pytest.param("healthy", marks=pytest.mark.slow)])
def test_any_chunking_gives_the_same_verdicts(case):
    log = load_log(simulate(_case(case)).log, PLANT)
    ref = _verdicts(diagnose_log_streamed(log))
    for rows in CHUNKS:
        assert _verdicts(diagnose_log_streamed(log, stream=StreamSettings(chunk_rows=rows))) \
            == ref, rows
    # the in-memory entry point is the same engine with one chunk (plus traces)
    assert _verdicts(diagnose(log)) == ref


@pytest.mark.slow
def test_file_streamed_equals_memory(tmp_path):
    scen = _case("moving-friction")
    path = tmp_path / "m.parquet"
    simulate(scen).log.to_parquet(path, index=False)
    ref = _verdicts(diagnose(str(path)))
    for rows in CHUNKS:
        assert _verdicts(diagnose_stream(str(path), stream=StreamSettings(chunk_rows=rows))) == ref


@pytest.mark.slow
def test_six_hour_record_with_a_friction_fault_in_the_middle(tmp_path):
    f = FaultSpec("utility", "stem_friction", 3 * 3600.0, 1.5 * PLANT.valve("utility").mu)
    scen = Scenario(name="six", duration=6 * 3600.0, noise=0.02, excitation="prbs", faults=(f,),
                    seed=45)
    parts = [log for log, _ in simulate_chunks(scen, chunk_rows=200_000)]
    path = tmp_path / "six.parquet"
    pd.concat(parts, ignore_index=True).to_parquet(path, index=False)
    whole = diagnose_stream(str(path), stream=StreamSettings(chunk_rows=10 ** 9))
    ref = _verdicts(whole)
    for rows in CHUNKS:
        assert _verdicts(diagnose_stream(str(path), stream=StreamSettings(chunk_rows=rows))) \
            == ref, rows
    got = whole.valve("utility")
    assert got.status == "faulty" and got.root_cause.cause == "stem_friction"
    assert got.detection.time_s >= 3 * 3600.0 - 1.0
    assert abs(got.root_cause.onset_s - 3 * 3600.0) < 30.0
    assert whole.valve("process").status == "healthy"


def test_ramp_onset_is_where_the_growth_line_meets_zero():
    """Sizes of a ramp -2 Pa/s from 100 s, then held: the line through the growing ones
    meets zero at 100 s; the held sizes after the ramp are not part of it."""
    from rcatool.diagnosis.result import TrendPoint
    from rcatool.engine.episodes import ramp_onset
    pts = [TrendPoint(t, -2.0 * (t - 100.0), 1.0) for t in (400.0, 700.0, 1000.0)]
    held = [TrendPoint(1300.0, -1800.0, 1.0), TrendPoint(1600.0, -1790.0, 1.0)]
    assert ramp_onset(pts + held) == pytest.approx(100.0)
    assert ramp_onset(pts[:1]) is None
    shrinking = [TrendPoint(400.0, -600.0, 1.0), TrendPoint(700.0, -300.0, 1.0)]
    assert ramp_onset(shrinking) is None


def test_a_repair_is_judged_in_the_unit_of_the_cause_fitted():
    """A -20 000 Pa leak episode: a window that puts the leak at -4 000 +- 100 Pa (a
    fifth of it) ends it, one whose fit is flat in the size (-4 000 +- 10 000 Pa: 3
    sigma reaches past the episode's size, so it cannot tell it from none) does not;
    one that re-identifies the change as a -1 000 +- 100 N/m spring does not (10 sigma
    from none; a quarter of 20 000 Pa is no bound on N/m), one at -250 +- 100 N/m (2.5
    sigma) does."""
    from rcatool.engine.episodes import OpenEpisode, repaired
    ep = OpenEpisode(cause="pneumatic_leak", onset_s=0.0, detection_s=1.0, rule="slow_drift",
                     kind="incipient", ramp_s=0.0, deviation=-20000.0, std=1000.0,
                     confidence=1.0, ambiguous=(), candidates=(), isolation_s=None,
                     moved=True, threshold=1.0, unit="degC", peak=1.0)
    assert repaired(ep, "pneumatic_leak", -4000.0, 100.0)
    assert not repaired(ep, "pneumatic_leak", -6000.0, 100.0)
    assert not repaired(ep, "pneumatic_leak", -4000.0, 10000.0)
    assert not repaired(ep, "spring_stiffness", -1000.0, 100.0)
    assert repaired(ep, "spring_stiffness", -250.0, 100.0)


def test_a_step_re_sized_later_keeps_its_onset():
    """-1795 then -1814 N/m nine thousand seconds later: the line would meet zero days
    before, much further back than the two points span, so it is not a ramp."""
    from rcatool.diagnosis.result import TrendPoint
    from rcatool.engine.episodes import ramp_onset
    assert ramp_onset([TrendPoint(21600.0, -1795.0, 3.6), TrendPoint(30745.0, -1814.0, 5.0)]) \
        is None
