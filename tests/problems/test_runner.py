"""The loop shared by the pile and the element tests (femdem.problems.runner.run_records):
records where the units reach a multiple of ``every``, whatever the advances' sizes; a
checkpoint offered after each record but the last; a resumed count goes on from its k."""

import pytest

from femdem.problems.runner import run_records


def loop(sizes, every, last, k=0):
    """A run whose advances take ``sizes`` units in turn (cut at the next record, as the pile
    cuts its ramp steps) and which is done at the record at or after ``last`` units."""
    seen = {"advances": [], "records": [], "offers": []}
    it = iter(sizes)

    def advance(k):
        m = min(next(it), every - k % every)
        seen["advances"].append((k, m))
        return m

    def record(k):
        seen["records"].append(k)
        return k >= last

    seen["end"] = run_records(advance, record, every, k, offer=seen["offers"].append)
    return seen


def test_records_fall_on_multiples_of_every_and_the_last_is_not_offered():
    s = loop([1, 1, 1, 10, 10, 10, 10, 10], every=4, last=12)
    assert s["records"] == [4, 8, 12]
    assert s["offers"] == [4, 8]  # not after the record that ended the run
    assert s["end"] == 12
    assert s["advances"] == [(0, 1), (1, 1), (2, 1), (3, 1), (4, 4), (8, 4)]


def test_a_resumed_run_counts_on_from_its_units():
    s = loop([5] * 10, every=5, last=20, k=10)
    assert s["records"] == [15, 20] and s["offers"] == [15] and s["end"] == 20


def test_every_below_one_is_refused():
    with pytest.raises(ValueError, match="'every' must be at least 1"):
        run_records(lambda k: 1, lambda k: True, every=0)
