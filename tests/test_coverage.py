"""Undetermined stretches net of the windows the decision rule decided (hand cases)."""

from rcatool.engine.coverage import Coverage


def test_a_later_decided_window_trims_an_undetermined_stretch():
    c = Coverage(0.1)
    c.undecided(10.0, 20.0, "misfit")
    c.decided(15.0, 30.0)
    assert c.undetermined == [(10.0, 15.0, "misfit")]


def test_an_earlier_decided_window_covers_the_start_of_a_later_stretch():
    c = Coverage(0.1)
    c.decided(0.0, 12.0)
    c.undecided(10.0, 20.0, "misfit")
    assert c.undetermined == [(12.0, 20.0, "misfit")]


def test_windows_on_both_sides_leave_nothing_and_a_middle_one_splits():
    c = Coverage(0.1)
    c.decided(0.0, 12.0)
    c.undecided(10.0, 20.0, "a")
    c.decided(11.0, 20.0)
    assert c.undetermined == []
    c.undecided(30.0, 40.0, "b")
    c.decided(33.0, 35.0)
    assert c.undetermined == [(30.0, 33.0, "b"), (35.0, 40.0, "b")]


def test_decided_windows_merge_and_slivers_shorter_than_a_sample_are_dropped():
    c = Coverage(0.1)
    c.decided(0.0, 5.0)
    c.decided(4.0, 9.0)
    c.decided(20.0, 25.0)
    assert c.judged == [(0.0, 9.0), (20.0, 25.0)]
    c.undecided(8.95, 20.05, "x")
    assert c.undetermined == [(9.0, 20.0, "x")]
    c.undecided(8.0, 9.05, "y")      # 0.05 s outside: no sample there
    assert c.undetermined == [(9.0, 20.0, "x")]
    c.forget_before(10.0)
    assert c.judged == [(20.0, 25.0)]


def test_overlapping_undetermined_stretches_merge_and_keep_the_first_reason():
    c = Coverage(0.1)
    c.undecided(10.0, 20.0, "first")
    c.undecided(15.0, 25.0, "second")
    c.undecided(40.0, 50.0, "third")
    assert c.undetermined == [(10.0, 25.0, "first"), (40.0, 50.0, "third")]
    c.undecided(5.0, 12.0, "earlier")
    assert c.undetermined[0] == (5.0, 25.0, "earlier")
