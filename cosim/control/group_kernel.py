"""numba kernels of one whole host-group step: plausibility checks -> EDACC -> LLC + plant, one call.

A host group of EDACC hosts (cosim.hosts.HostGroup) on the compiled path made three kernel
calls a step (`plausibility_step`, `edacc_step`, `driveline_actuate` or `lag_actuate`), each
behind a Python wrapper that checked its arguments and built its outputs.  At N = 1 those
wrappers and numba's dispatch of ~90 arguments cost more than the arithmetic.  The kernels
here call the same three kernels, unchanged and in the same order, from one compiled call
(cosim/control/fused.py builds their argument tuples):

1. `plausibility_step(*checks)` with latching (Plausibility.apply), when `checks_on`;
2. the Fault flag the EDACC sees: fault_in | latched where any host is latched (else fault_in);
3. `edacc_step(*ctrl)`, whose `fault_in` argument is that array;
4. `driveline_actuate(*act)` (or `lag_actuate(*act)` and the lag plant's constant actuator
   columns), whose `a_des` and `engaged` arguments are the arrays `edacc_step` just filled.

The data flow between the calls goes through arrays that appear in two tuples (the caller
passes the same objects), so the laws are composed here, never rewritten.  The inputs'
lengths are checked once per call in compiled code (`check_lengths`), not per argument in Python.
"""

from __future__ import annotations

import numpy as np
from numba import literal_unroll  # this module is imported only where numba is (cosim/control/fused.py)

from ..vehicle.jit import njit, source_salt
from .edacc_kernel import edacc_step
from .llc_kernel import driveline_actuate, lag_actuate
from .plausibility_kernel import plausibility_step


@njit(cache=False)  # compiled into the group kernels
def check_lengths(n, inputs):
    """ValueError unless every array of the tuple `inputs` (any dtypes and layouts) has n entries."""
    for a in literal_unroll(inputs):
        if a.shape[0] != n:
            raise ValueError("a Measurements array does not have one entry per host of the group")


@njit(cache=False)  # compiled into the group kernels
def effective_fault(checks_on, checks, fault_in, latched, fault_eff):
    """Plausibility.apply (step 1) and the Fault flag the EDACC sees (step 2), into fault_eff."""
    n_latched = 0
    if checks_on:
        n_latched = plausibility_step(*checks)
    for k in range(fault_in.size):
        fault_eff[k] = fault_in[k] or (n_latched > 0 and latched[k])


def _kernels(salt: str):
    # `salt`: the hash of the modules whose kernels these call (cosim.vehicle.jit.source_salt)

    @njit
    def edacc_driveline_step(n, inputs, checks_on, checks, fault_in, latched, fault_eff, ctrl, act):
        """One step of EDACC hosts on the driveline: checks, EDACC, LLC + plant (see the module doc)."""
        salt  # noqa: B018 - part of numba's cache key
        check_lengths(n, inputs)
        effective_fault(checks_on, checks, fault_in, latched, fault_eff)
        edacc_step(*ctrl)
        driveline_actuate(*act)

    @njit
    def edacc_lag_step(n, inputs, checks_on, checks, fault_in, latched, fault_eff, ctrl, act,
                       brake, engine_speed, gear, brake_now, w_now, gear_now, throttle):
        """One step of EDACC hosts on the lag plant (Eq. 12), with its constant actuator columns
        (brake torque, engine speed and 1-based gear as the plant holds them; no throttle: NaN)."""
        salt  # noqa: B018
        check_lengths(n, inputs)
        effective_fault(checks_on, checks, fault_in, latched, fault_eff)
        edacc_step(*ctrl)
        lag_actuate(*act)
        for k in range(n):
            throttle[k] = np.nan
            brake_now[k] = brake[k]
            w_now[k] = engine_speed[k]
            gear_now[k] = gear[k] + 1

    return edacc_driveline_step, edacc_lag_step


edacc_driveline_step, edacc_lag_step = _kernels(source_salt(
    "cosim.control.edacc_kernel", "cosim.control.llc_kernel", "cosim.control.plausibility_kernel",
    "cosim.vehicle.kernels", "cosim.vehicle.jit"))
