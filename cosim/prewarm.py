"""What the runner's parent loads before it forks its workers, so that each worker inherits it
instead of loading it again: the compiled kernels the variants call, and libsumo's shared library.

    from cosim.prewarm import warm_kernels
    warm_kernels(sc, ["acc", "edacc"])  # every kernel those variants call, loaded in this process

The kernels are loaded by stepping the SUMO-free harness twice with one host of every distinct
block (:func:`warm_kernels`).  Three of numba's first-use costs are cut on the way, all measured on
the 2-core machine (benchmarks/README.md):

* its BLAS probe, which imports scipy.linalg (:func:`_scipy_deferred`);
* the full refresh of its compiler registries before it loads a cached kernel
  (:func:`_cache_loads_without_refresh`);
* numpy.ma, imported to ask whether an argument is a masked array (:func:`_no_masked_arrays_yet`).

All apply only inside the warm-up: anything numba compiles, there or later, is compiled as
numba always does.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import TYPE_CHECKING, Sequence

if TYPE_CHECKING:
    from .scenario.model import Scenario


def warm_kernels(sc: Scenario, names: Sequence[str]) -> None:
    """Load the compiled kernels the variants `names` use, in this process: two steps of the
    SUMO-free harness with one host of every distinct block.

    With fork, the runner calls it in the parent before the workers start, so that importing
    numba, its first-use set-up and loading each kernel from numba's on-disk cache are paid once
    per run instead of once per worker.  The harness builds its groups with the same code as the
    bridge (cosim.hosts), so its kernels are called with the same argument types.  Nothing is done
    without numba (cosim.vehicle.jit) or when no block is driven by cosim."""
    from .vehicle.jit import COMPILED_DEFAULT

    if not COMPILED_DEFAULT:
        return
    with _cache_loads_without_refresh(), _no_masked_arrays_yet():
        try:
            with _scipy_deferred():
                _warm(sc, names)
        except ModuleNotFoundError as e:  # something on the way needs scipy after all: load it as usual
            if not str(e).endswith("deferred while numba loads cosim's kernels"):
                raise
            _warm(sc, names)


def warm_parent(sc: Scenario, names: Sequence[str], gui: bool) -> None:
    """What the parent loads for its forked workers: the kernels, and meanwhile libsumo's shared
    library (cosim.sumo.session.preload_library; not for sumo-gui, which runs through traci)."""
    join = lambda: None  # noqa: E731
    if not gui:
        from .sumo.session import preload_library

        join = preload_library()
    try:
        warm_kernels(sc, names)
    finally:
        join()


@contextmanager
def _cache_loads_without_refresh():
    """Inside the block, numba loads cosim's own kernels from its disk cache without first
    refreshing every compiler registry.

    Before each cache load, numba's ``Cache.load_overload`` calls the target context's
    ``refresh()``.  That imports and installs the typing and lowering registries of everything
    numba can compile (its array, string, list, dict, set, random and linalg implementations), to
    compile with.  Cached machine code is not compiled: it only needs the symbols it calls to be
    there when it is linked.  Those are numba's C helpers and the C math functions, installed when
    the target context is made; the runtime's allocation functions (NRT), installed by
    ``rtsys.initialize``; and the string hash secret, which ``numba.cpython.hashing`` installs when
    it is imported.  So the load here does just those two things.  The rest of what a cached
    kernel needs, its environment and the set-up it registered (``reload_init``: the parallel
    threading layer, for one), is restored by the load itself (``CompileResult._rebuild``), with or
    without the refresh.  (Skipping the refresh without initialising NRT segfaults: sixth session.)
    Measured on the 2-core machine: the parent's warm-up for Fig. 5 0.20 -> 0.11-0.14 s.

    Only cosim's njit kernels (a FunctionCache of a function in a cosim module) load this way; any
    other cache, such as a ufunc's whose wrapper is built after the load, loads as numba does.  A
    cache miss still compiles as usual: the compiler refreshes the registries itself.  So does a
    worker that loads a kernel the warm-up did not.  Where numba's ``load_overload`` is not the
    one this was written against (numba 0.68.1's: refresh, then the guarded ``_load_overload``),
    the block changes nothing.  tests/test_warm_kernels.py checks, in fresh processes, that the
    kernels loaded this way are cache hits that give the same log, byte for byte, as after a full
    refresh."""
    try:
        from numba.core import caching
        from numba.core.runtime import rtsys
    except ImportError:
        yield
        return
    full = caching.Cache.__dict__.get("load_overload")
    code = getattr(full, "__code__", None)
    if code is None or set(code.co_names) != _LOAD_OVERLOAD_NAMES or not callable(getattr(rtsys, "initialize", None)):
        yield
        return

    def load_overload(self, sig, target_context):
        py_func = getattr(self, "_py_func", None)
        if type(self) is not caching.FunctionCache or not getattr(py_func, "__module__", "").startswith("cosim."):
            return full(self, sig, target_context)
        rtsys.initialize(target_context)  # once per process; later calls return at once
        import numba.cpython.hashing  # noqa: F401 (its import installs the hash secret's symbols)

        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    caching.Cache.load_overload = load_overload
    try:
        yield
    finally:
        caching.Cache.load_overload = full


# the names numba's Cache.load_overload uses (0.68.1): a refresh, then the guarded load; another
# body (a later numba doing more before a load) leaves the load as it is
_LOAD_OVERLOAD_NAMES = {"refresh", "_guard_against_spurious_io_errors", "_load_overload"}


@contextmanager
def _scipy_deferred():
    """Load numba without its BLAS probe.  When numba loads its array registries (at the first
    kernel call) it imports scipy.linalg to see whether a BLAS is there: about 0.13 CPU-s of the
    parent's start-up (scipy.linalg, numpy.f2py), for a flag that only np.correlate/np.convolve
    read, and cosim's kernels call neither (nor anything of np.linalg).  Inside the block scipy.linalg
    cannot be imported; afterwards numba's flag is set as the probe would have set it (scipy
    installed or not), so compiled code behaves as before and np.dot/np.linalg still import
    scipy when they compile.  Without effect when scipy.linalg or numba's registries are loaded already
    (numba's own import loads the top-level scipy package for a version check; until the fix of the
    third session that disabled this deferral, measured 0.13-0.25 s of the parent's start-up)."""
    # numba's own import loads the top-level scipy package (a version check) but not scipy.linalg
    if "scipy.linalg" in sys.modules or "numba.np.arraymath" in sys.modules:
        yield
        return
    from .refuse import RefuseImport

    finder = RefuseImport("scipy.linalg", "is deferred while numba loads cosim's kernels")
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        sys.meta_path.remove(finder)
        arraymath = sys.modules.get("numba.np.arraymath")
        if arraymath is not None and hasattr(arraymath, "_HAVE_BLAS"):
            import importlib.util

            arraymath._HAVE_BLAS = importlib.util.find_spec("scipy") is not None


class _NotAMaskedArray:
    """A class without instances (none is ever made): ``isinstance(x, _NotAMaskedArray)`` is False."""


class _MaskedArraysNotLoaded:
    """What ``numpy.ma`` is inside :func:`_no_masked_arrays_yet`: its ``MaskedArray`` is a class of
    which nothing is an instance while the real numpy.ma is not imported; any other attribute (or
    ``MaskedArray`` once numpy.ma is imported) comes from the real module, imported then."""

    def __getattr__(self, name: str):
        real = sys.modules.get("numpy.ma")
        if name == "MaskedArray" and real is None:
            return _NotAMaskedArray
        if real is None:
            import importlib

            real = importlib.import_module("numpy.ma")  # (sets numpy.ma to the real module too)
        return getattr(real, name)


@contextmanager
def _no_masked_arrays_yet():
    """Inside the block, asking ``isinstance(x, np.ma.MaskedArray)`` does not import numpy.ma.

    Before numba types an array argument (at the first call of a kernel, in the warm-up) it asks
    ``isinstance(val, np.ma.MaskedArray)``, and numpy's lazy ``np.ma`` imports numpy.ma, numpy.ma.core
    and numpy.ma.extras for that: 0.01 s of the parent's start-up (tenth session), in a run that imports numpy.ma
    for nothing else (``--no-plot``: matplotlib imports it when it plots).  While numpy.ma is not
    imported no masked array exists (its class is defined there), so the answer is False, and inside
    the block ``np.ma.MaskedArray`` is a class of which nothing is an instance.  Anything else of
    ``np.ma``, or anyone importing numpy.ma, gets the real module, which from then on answers.
    Afterwards ``np.ma`` is numpy's own again.  Nothing changes where numpy.ma is imported already or
    numpy has no lazy ``ma`` (an older numpy imports it with numpy)."""
    import numpy as np

    if "numpy.ma" in sys.modules or "ma" in vars(np):
        yield
        return
    stand_in = _MaskedArraysNotLoaded()
    np.ma = stand_in
    try:
        yield
    finally:
        if vars(np).get("ma") is stand_in:
            del np.ma


def _warm(sc: Scenario, names: Sequence[str]) -> None:
    from .harness import StringRun, simulate
    from .hosts import HostBlock, group_kind
    from .profiles import Piecewise

    blocks = {}
    for name in names:
        for b in sc.variant(name).blocks:
            if group_kind(b.controller).sumo_model:
                continue  # SUMO drives it: no kernel
            hb = HostBlock(1, b.controller, b.vehicle, b.plant, b.tau, b.params, b.set_speed)
            blocks.setdefault(repr(hb), hb)
    if blocks:
        # the scenario's radar: its model's kernel (cosim/sensors/kernel.py) is loaded too
        simulate(StringRun(lead=Piecewise(sc.hosts.speed, ()), duration=2 * sc.step, dt=sc.step,
                           dt_plant=sc.plant_step, blocks=tuple(blocks.values()), step_method=sc.step_method,
                           radar=sc.sensors.radar))
