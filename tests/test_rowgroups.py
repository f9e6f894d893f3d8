"""cosim.results.rowgroups.by_value: each value's rows in one pass, as a comparison per value finds them."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.results.rowgroups import by_value
from cosim.sensing import Labels


def _naive(values, rows=None):
    arr = np.asarray(values, dtype=object)
    if rows is not None:
        arr = arr[rows]
    return [(v, np.flatnonzero(arr == v)) for v in dict.fromkeys(arr.tolist())]


def _same(got, want):
    assert [v for v, _ in got] == [v for v, _ in want]
    for (_, a), (_, b) in zip(got, want):
        assert a.dtype.kind == "i" and a.tolist() == b.tolist()


@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.sampled_from(["host0", "host1", "lead", "", "cut_in0", "é"]), max_size=60),
       pick=st.lists(st.integers(0, 59), max_size=40), subset=st.booleans())
def test_by_value_equals_one_comparison_per_value(values, pick, subset):
    rows = np.array(sorted({p for p in pick if p < len(values)}), dtype=np.intp) if subset else None
    want = _naive(values, rows)
    _same(by_value(values, rows), want)
    _same(by_value(np.array(values, dtype=object), rows), want)
    words = list(dict.fromkeys(values)) + ["unused"]
    labels = Labels(np.array([words.index(v) for v in values], dtype=np.int32), tuple(words))
    _same(by_value(labels, rows), want)  # the codes a Labels has, without a string per row


def test_by_value_of_nothing():
    assert by_value([]) == [] and by_value(np.array(["a"], dtype=object), np.array([], dtype=np.intp)) == []
