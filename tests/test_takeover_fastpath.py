"""Takeover.update's fast path (no host busy, no Fault this step) gives what the full rules give."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.takeover import Takeover, TakeoverParams


class _Always(Takeover):
    """The full rules at every step: `busy` is forced on, so the fast path is never taken."""

    @property
    def busy(self):
        return True

    @busy.setter
    def busy(self, value):
        pass


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 4).flatmap(lambda n: st.lists(
    st.tuples(st.lists(st.booleans(), min_size=n, max_size=n), st.lists(st.booleans(), min_size=n, max_size=n)),
    min_size=1, max_size=40)), st.sampled_from([0.0, 0.25, 1.25]))
def test_fast_path_equals_the_full_rules(seq, reaction):
    n = len(seq[0][0])
    p = TakeoverParams(reaction_time=reaction)
    fast, full = Takeover(n, p), _Always(n, p)
    for k, (fault, engaged) in enumerate(seq):
        # faults are rare: only every third step may carry one, so that steps of the fast path occur
        f = np.array(fault) & (k % 3 == 0)
        e = np.array(engaged)
        a, b = fast.update(0.1 * k, f, e), full.update(0.1 * k, f, e)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(fast.human, full.human)
    assert fast.busy == bool(fast.human.any() or not np.isnan(fast._since).all())
