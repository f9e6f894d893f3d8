"""numpy's huge-page advice switched off over a run (the harness, a variant's worker, run_scenario's parent).

On Linux, numpy asks the kernel to back every array of 4 MiB or more with transparent huge
pages (``madvise(MADV_HUGEPAGE)``; numpy's ``NUMPY_MADVISE_HUGEPAGE``, on by default).  Where
the kernel's THP defrag setting is ``madvise`` (this project's machines:
/sys/kernel/mm/transparent_hugepage/defrag), a page fault in such an array may stop to compact
memory first.  A run's log is tens to hundreds of MB of fresh arrays, and those stalls were
most of the variance of the harness benchmark.  Measured on the project's 2-core VM
(benchmarks/README.md, "Eighth session"; `bench_core.py --only harness`, N = 1000, 60 s, three
runs each): with the advice, 1.95, 1.48 and 0.91 us per host-step at 0.74, 0.44 and 0.13 s of
system time; without, 0.89, 0.97 and 0.88 us at 0.13-0.21 s.  Fig. 5's arrays are smaller than
4 MiB, and its runs were unchanged.

Inside the block the advice is off and afterwards it is as it was.  The setting is the
process's: blocks that overlap in two threads may restore it early (which costs speed only).  A user who sets
NUMPY_MADVISE_HUGEPAGE chose: then nothing is changed.  Where numpy has no such switch (not
Linux, or a numpy without it), nothing is done.
"""

from __future__ import annotations

import os
from contextlib import contextmanager


def _switch():
    """numpy's ``_set_madvise_hugepage(enabled) -> previous``, or None where there is none."""
    try:
        from numpy._core import multiarray  # numpy 2
    except ImportError:  # an older numpy
        from numpy.core import multiarray
    return getattr(multiarray, "_set_madvise_hugepage", None)


@contextmanager
def small_pages():
    """``with small_pages(): ...``, or ``@small_pages()`` on a function: numpy gives no huge-page
    advice inside (see the module doc)."""
    switch = _switch() if "NUMPY_MADVISE_HUGEPAGE" not in os.environ else None
    before = None if switch is None else bool(switch(False))
    try:
        yield
    finally:
        if before is not None:
            switch(before)


__all__ = ["small_pages"]
