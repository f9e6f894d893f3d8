"""Python's cyclic garbage collector paused over a step loop (the SUMO bridge, the harness), and
over a start-up (:func:`start_up`).

A step allocates thousands of small tracked objects (the tuples libsumo returns, one per
host and call; lists; dataclasses), and with the collector on, these set off two to three
collections per step at N = 1000.  Each pass walks the young objects and, now and then, every
long-lived one: numba's compiled-code registries, libsumo's wrappers, the scenario.  Measured
(benchmarks/README.md, CPU time on the project's 2-core machine): 0.2 CPU-s of a 300-step
run of 1000 EDACC hosts (about 0.7 us per host-step) and 0.09 CPU-s with 1000 SUMO-ACC hosts.
The step loop makes no reference cycles that live on (its objects are freed by their
reference counts), so inside the block the collector only looks at the young objects every
`every` steps (`tick`), in case something did make a cycle; the automatic collection is
restored, as it was, when the block ends (an error included).  Pure Python.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager


class StepGC:
    """``with StepGC(every) as g: for k in ...: ...; g.tick(k)``: see the module doc."""

    def __init__(self, every: int = 256):
        self.every = max(int(every), 1)
        self._was_enabled = False

    def __enter__(self) -> "StepGC":
        self._was_enabled = gc.isenabled()
        gc.disable()
        return self

    def tick(self, k: int) -> None:
        if k % self.every == 0:
            gc.collect(0)

    def __exit__(self, *exc) -> None:
        if self._was_enabled:
            gc.enable()


def paused_gc(fn):
    """`fn` run inside a StepGC block (without its periodic young collections: for bounded loops)."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with StepGC():
            return fn(*args, **kwargs)

    return wrapper


@contextmanager
def start_up():
    """``with start_up(): ...``: the collector off inside, and everything tracked frozen at the end
    (``gc.freeze``: no later collection walks it); then the collector is as it was.

    For a start-up whose objects live as long as the process: imports, a scenario's checks, the
    compiled kernels.  Collecting them only costs time: the cosim command's parent spent 0.04 s of a
    Fig. 5 run in about 150 collections, one a full one, before its workers started (tenth session;
    cosim.cli.cmd_run, cosim.procs.run_tasks).  Frozen, they are also never walked by a forked
    worker's collections (each walk writes to every object's header, and so copies its page).  This
    is the Python docs' recipe for a process that forks (gc.freeze): disable early, freeze before the
    fork.  ``gc.unfreeze()`` gives them back to the collector."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if was_enabled:
            gc.enable()


@contextmanager
def frozen_while_inside():
    """``with frozen_while_inside(): ...``: what a `start_up` inside froze goes back to the collector when
    the block ends (an error included), unless something was frozen before it began (``gc.unfreeze``
    releases everything: the caller's frozen objects would go too, so they all stay frozen)."""
    release = gc.get_freeze_count() == 0
    try:
        yield
    finally:
        if release:
            gc.unfreeze()


__all__ = ["StepGC", "frozen_while_inside", "paused_gc", "start_up"]
