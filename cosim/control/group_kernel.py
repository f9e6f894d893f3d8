"""numba kernels of one whole host-group step: plausibility checks -> EDACC -> LLC + plant, one call.

A host group of EDACC hosts (cosim.hosts.HostGroup) on the compiled path made three kernel
calls a step (`plausibility_step`, `edacc_step`, `driveline_actuate` or `lag_actuate`), each
behind a Python wrapper that checked its arguments and built its outputs.  At N = 1 those
wrappers and numba's dispatch of ~90 arguments cost more than the arithmetic.  The kernels
here call the same three kernels, unchanged and in the same order, from one compiled call
(cosim/control/fused.py gathers their arrays):

1. `plausibility_step` with latching (Plausibility.apply), when `checks_on`;
2. the Fault flag the EDACC sees: fault_in | latched where any host is latched (else fault_in);
3. `edacc_step`, whose `fault_in` argument is that array;
4. `driveline_actuate` (or `lag_actuate` and the lag plant's constant actuator columns),
   whose `a_des` and `engaged` arguments are the arrays `edacc_step` just filled.

Each array comes in once, in one of a few tuples by owner (the Measurements, the checks', the
controller's and the plant's state, the outputs' blocks), and the kernel hands the same object
to every law that reads or writes it: numba unboxes every array it is passed, about 75 ns each,
and passing each law its own argument tuple (107 arrays and numbers, the Measurements three
times over) cost more than the arithmetic at N = 1 (benchmarks/README.md, "Eighth session").
The laws are composed here, never rewritten.  The inputs' lengths are checked once per call in
compiled code (`check_lengths`), not per argument in Python.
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


def _kernels(salt: str):
    # `salt`: the hash of the modules whose kernels these call (cosim.vehicle.jit.source_salt)

    @njit
    def edacc_driveline_step(n, meas, full_load, checks_on, scal, chk, ctl, plant, fl, fb, mode, gear_now):
        """One step of EDACC hosts on the driveline: checks, EDACC, LLC + plant (see the module doc)."""
        salt  # noqa: B018 - part of numba's cache key
        fault = effective_fault(n, meas, checks_on, scal, chk, fb[1])
        control(meas, full_load, scal, ctl, fault, fl, fb, mode)
        v, gap, vl, v_set, v_limit, next_limit, next_dist, grade, flat, set_, fault_in, new_target = meas
        dt, decay, d_drift, d_loss, n_sub = scal
        rec, eth, ew, etq, R, band, pv, brake, gear, time_in_gear, engine_speed, engine_torque, pflat, braking = plant
        driveline_actuate(rec, eth, ew, etq, R, band, fl[0], fb[0], grade, flat, dt, n_sub, pv, brake, gear,
                          time_in_gear, engine_speed, engine_torque, pflat, braking, fl[9], fl[6], fl[7], fl[8],
                          gear_now)
        fl[5, :] = fl[9]  # v_next: a copy of the plant's new speed (fl[9] becomes the plant's state)

    @njit
    def edacc_lag_step(n, meas, full_load, checks_on, scal, chk, ctl, plant, fl, fb, mode, gear_now):
        """One step of EDACC hosts on the lag plant (Eq. 12), with its constant actuator columns
        (brake torque, engine speed and 1-based gear as the plant holds them; no throttle: NaN)."""
        salt  # noqa: B018
        fault = effective_fault(n, meas, checks_on, scal, chk, fb[1])
        control(meas, full_load, scal, ctl, fault, fl, fb, mode)
        v, gap, vl, v_set, v_limit, next_limit, next_dist, grade, flat, set_, fault_in, new_target = meas
        dt, decay, d_drift, d_loss, n_sub = scal
        rec, h, tau, e, pv, a, pflat, brake, engine_speed, gear = plant
        lag_actuate(rec, fl[0], fb[0], grade, flat, n_sub, h, tau, e, pv, a, pflat, fl[9])
        throttle, brake_now, w_now = fl[6], fl[7], fl[8]
        for k in range(n):
            throttle[k] = np.nan
            brake_now[k] = brake[k]
            w_now[k] = engine_speed[k]
            gear_now[k] = gear[k] + 1
        fl[5, :] = fl[9]

    return edacc_driveline_step, edacc_lag_step


@njit(cache=False)  # compiled into the group kernels
def effective_fault(n, meas, checks_on, scal, chk, fault_eff):
    """The inputs' lengths, Plausibility.apply (step 1) and the Fault flag the EDACC sees (step 2),
    into fault_eff; returns fault_eff."""
    check_lengths(n, meas)
    v, gap, vl, v_set, v_limit, next_limit, next_dist, grade, flat, set_, fault_in, new_target = meas
    dt, decay, d_drift, d_loss, n_sub = scal
    rec, legal, s_gap, s_vl, s_v, s_drift, s_still, s_still_t, s_losses, s_limit, s_next, set_prev, latched, \
        failed, out = chk
    n_latched = 0
    if checks_on:
        n_latched = plausibility_step(rec, dt, d_drift, d_loss, legal, True, s_gap, s_vl, s_v, s_drift, s_still,
                                      s_still_t, s_losses, s_limit, s_next, set_prev, latched, failed, v, gap, vl,
                                      new_target, v_limit, next_limit, set_, out)
    for k in range(fault_in.size):
        fault_eff[k] = fault_in[k] or (n_latched > 0 and latched[k])
    return fault_eff


@njit(cache=False)  # compiled into the group kernels
def control(meas, full_load, scal, ctl, fault, fl, fb, mode):
    """EDACC.step (step 3): the Decision into mode, fl[0:5] (a_des v_ref d_des d_min d_max) and fb[0] (engaged)."""
    v, gap, vl, v_set, v_limit, next_limit, next_dist, grade, flat, set_, fault_in, new_target = meas
    dt, decay, d_drift, d_loss, n_sub = scal
    rec, is_speed, src, dst, urgent, n_lits, lit_pred, lit_want, s_mode, time_in_mode, integral, v_ref_f, a_prev, \
        flat_hold, gap_integral, prev_gap, ref_gap, vl_prev, a_lead = ctl
    edacc_step(rec, dt, decay, is_speed, src, dst, urgent, n_lits, lit_pred, lit_want, s_mode, time_in_mode,
               integral, v_ref_f, a_prev, flat_hold, gap_integral, prev_gap, ref_gap, vl_prev, a_lead, v, gap, vl,
               v_set, v_limit, next_limit, next_dist, flat, set_, fault, full_load, mode, fl[0], fb[0], fl[1], fl[2],
               fl[3], fl[4])


edacc_driveline_step, edacc_lag_step = _kernels(source_salt(
    "cosim.control.edacc_kernel", "cosim.control.llc_kernel", "cosim.control.plausibility_kernel",
    "cosim.vehicle.kernels", "cosim.vehicle.jit"))
