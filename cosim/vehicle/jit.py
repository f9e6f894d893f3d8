"""The switch between the numba-compiled kernels and the pure-numpy reference code.

The hot paths (plant substeps, lower-level controller, EDACC state machine and laws,
plausibility checks, the sensor suite's radar) exist twice: as vectorised numpy (the
reference, and the fallback without numba) and as numba kernels that loop over the hosts
of a group (cosim/vehicle/kernels.py, cosim/control/llc_kernel.py,
cosim/control/edacc_kernel.py, cosim/control/plausibility_kernel.py,
cosim/sensors/kernel.py; cosim/control/group_kernel.py composes a group's step from them).  The kernels mirror the
numpy code operation by operation, without fastmath, so both give the same numbers
to round-off (tests/test_kernels.py).

Which one a controller or plant uses is an argument of its constructor,
`compiled: bool | None`; None takes the default, decided once at import from the
environment:

* `COSIM_NO_NUMBA=1` (any value but "" and "0"): numpy, and numba is never imported;
* otherwise the kernels, if numba is importable, else numpy.

`njit` compiles with numba's on-disk cache (`cache=True`: the first run in a fresh
checkout compiles and stores machine code beside the module, or in numba's user cache
folder where that is not writable; later runs load it) and numpy's error model (a
division by zero gives inf or NaN, as in numpy, instead of raising).  numba's cache key
does not include these options: after changing them, delete the *.nbi / *.nbc files.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np

NUMBA_DISABLED = os.environ.get("COSIM_NO_NUMBA", "") not in ("", "0")  # read once, at import
NUMBA_AVAILABLE = not NUMBA_DISABLED and importlib.util.find_spec("numba") is not None
COMPILED_DEFAULT = NUMBA_AVAILABLE  # what `compiled=None` means


def njit(fn=None, *, cache: bool = True, inline: str = "never"):
    """numba.njit where numba is available (no fastmath: results stay bit-comparable), else `fn` itself.

    `cache=False` for helpers of another module's kernels (see `source_salt`): they are
    compiled into their (cached) callers.  `inline="always"`: numba inlines the helper into its
    callers' IR (for a per-host helper with array arguments: a real call increments and
    decrements the reference count of every array argument, atomically, at every call)."""
    if fn is None:
        return lambda f: njit(f, cache=cache, inline=inline)
    if not NUMBA_AVAILABLE:
        return fn
    import numba

    try:
        return numba.njit(cache=cache, error_model="numpy", inline=inline)(fn)
    except RuntimeError:  # no writable cache folder (read-only install, no home): compile in every process
        return numba.njit(cache=False, error_model="numpy", inline=inline)(fn)


def use_compiled(compiled: bool | None) -> bool:
    """Resolve a constructor's `compiled` argument: None -> the default; True without numba -> error."""
    if compiled is None:
        return COMPILED_DEFAULT
    if compiled and not NUMBA_AVAILABLE:
        why = "COSIM_NO_NUMBA is set" if NUMBA_DISABLED else "numba is not installed"
        raise RuntimeError(f"compiled kernels requested, but {why}")
    return bool(compiled)


def source_salt(*modules: str) -> str:
    """A hash of the source files of `modules` (dotted names), for numba's cache key.

    numba's on-disk cache checks only the file that defines a function: a cached kernel
    that calls a kernel of another module keeps the old machine code after that module
    is edited (numba issue #6845).  Kernels that call across modules close over this
    hash; numba's cache key includes a closure's variables, so editing a callee's module
    recompiles its callers.  Their helpers in the same module are not cached
    (`njit(cache=False)`): they are compiled afresh into each caller that recompiles.
    (A closure over another kernel would never hit the cache: a dispatcher does not
    pickle the same way twice.)
    """
    import hashlib

    h = hashlib.sha256()
    for name in modules:
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise ImportError(f"no source for {name}")
        h.update(spec.loader.get_data(spec.origin))  # the file's bytes, also from a zip or another loader
    return h.hexdigest()


def as_floats(x, n: int) -> np.ndarray:
    """A kernel argument: x as a C-contiguous float64 array of length n (no copy when it is one)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    return a if a.shape == (n,) else np.ascontiguousarray(np.broadcast_to(a, (n,)))


def as_flags(x, n: int) -> np.ndarray:
    """A kernel argument: x as a C-contiguous bool array of length n (nonzero is True, as astype(bool))."""
    a = np.ascontiguousarray(x, dtype=np.bool_)
    return a if a.shape == (n,) else np.ascontiguousarray(np.broadcast_to(a, (n,)))
