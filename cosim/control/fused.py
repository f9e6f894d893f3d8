"""One compiled call per host-group step: the EDACC (with its plausibility checks) and its plant, fused.

`fuse(controller, plant)` returns a `FusedEDACC` for the pairs whose kernels can be composed
(an `EDACC` on a `DrivelineVehicle` or a `LagVehicle`, all on the compiled path), or None:
the group then steps `controller.step` and `plant.actuate` as before (the numpy reference
path, and any other controller or plant).  `FusedEDACC.step(m, dt)` gives the same Decision and
Actuation, to the bit, as

    decision = controller.step(m, dt); actuation = plant.actuate(decision.a_des, decision.engaged,
                                                                  m.grade, m.flat, dt)

because it calls the same three kernels in the same order on the same state arrays
(cosim/control/group_kernel.py), from one compiled call instead of three Python wrappers.

What it does not do per step, measured at N = 1 (benchmarks/README.md, "Third session"):
* no per-argument conversion (`as_floats`/`as_flags`): the Measurements arrays go to the kernel
  as they are, and the kernel checks their lengths (compiled); numba compiles a variant for
  another dtype or memory layout, so any array of length n gives the same numbers;
* no per-dt recomputation: exp(-dt/T_f), the checks' decays and the substep count are computed
  once per distinct dt;
* outputs: one float block and three small arrays per step, handed out as the Decision's and
  Actuation's arrays (fresh every step, as the unfused path gives them: a caller may keep them).

The state stays in the controller's and the plant's own arrays (read from them every step, so
that `engage`, `set_speed` and a test that replaces an array are seen), so both paths can be
mixed step by step.
"""

from __future__ import annotations

import numpy as np

from .base import Actuation
from .edacc import _IS_SPEED_MODE, EDACC, Decision, Measurements
from .plants import DrivelineVehicle, LagVehicle
from .plausibility import _LEGAL, CHECK_DRIFT_TAU, CHECK_LOSS_TAU, Plausibility


class FusedEDACC:
    """The fused step of one `EDACC` controller and its plant (`DrivelineVehicle` or `LagVehicle`)."""

    def __init__(self, controller: EDACC, plant: DrivelineVehicle | LagVehicle):
        from . import group_kernel

        if controller.n != plant.n:
            raise ValueError(f"controller has {controller.n} hosts, plant {plant.n}")
        self.controller, self.plant, self.n = controller, plant, plant.n
        self.lag = type(plant) is LagVehicle
        self._kernel = group_kernel.edacc_lag_step if self.lag else group_kernel.edacc_driveline_step
        t = controller._table
        self._table = (_IS_SPEED_MODE, t.src, t.dst, t.urgent, t.n_lits, t.lit_pred, t.lit_want)
        checks = controller.checks
        self._checks_on = checks is not None
        if checks is None:  # never run (checks_on False); only gives the kernel its argument types
            checks = Plausibility(controller.p, self.n, compiled=True)
        self.checks = checks
        self._per_dt: dict[float, tuple] = {}
        self._no_load = np.zeros(self.n, np.bool_)  # Measurements.full_load None: never at full load

    def _constants(self, dt) -> tuple:
        """(dt as float, prefilter decay, the checks' two decays, plant substeps) for this dt, as the
        unfused wrappers compute them (EDACC._step_compiled, Plausibility._run_kernel, the plants)."""
        c = self.controller
        decay = float(np.exp(-dt / c._tf) if c._tf > 0 else 0.0)
        d_drift, d_loss = float(np.exp(-dt / CHECK_DRIFT_TAU)), float(np.exp(-dt / CHECK_LOSS_TAU))
        n_sub = int(round(dt / self.plant.model.dt))
        k = self._per_dt[dt] = (float(dt), decay, d_drift, d_loss, n_sub)
        return k

    def step(self, m: Measurements, dt) -> tuple[Decision, Actuation]:
        """One controller step of dt seconds for all hosts: (Decision, Actuation), as the unfused pair."""
        k = self._per_dt.get(dt)
        if k is None:
            k = self._constants(dt)
        n, c, ch, pl = self.n, self.controller, self.checks, self.plant
        fl = np.empty((10, n))  # a_des v_ref d_des d_min d_max | v_next throttle brake w_e v(state)
        fb = np.empty((2, n), np.bool_)  # engaged, the Fault flag seen
        mode = np.empty(n, np.int8)
        gear_now = np.empty(n, np.int64)
        a_des, engaged, fault = fl[0], fb[0], fb[1]
        nt = m.new_target
        if nt is None:  # no radar object IDs: the limit checks only (Plausibility._run_kernel)
            rec, nt = ch._rec_no_ids, ch._no_ids
        else:
            rec = ch._rec
        # every array once (numba unboxes each argument it is given, about 75 ns apiece): the kernel
        # hands the same objects to the three kernels (cosim/control/group_kernel.py)
        meas = (m.v, m.gap, m.v_leader, m.v_set, m.v_limit, m.next_limit, m.next_limit_dist, m.grade, m.flat, m.set,
                m.fault, nt)
        chk = (rec, _LEGAL, ch._gap, ch._vl, ch._v, ch._drift, ch._still, ch._still_t, ch._losses, ch._limit,
               ch._next, ch._set_prev, ch.latched, ch.failed, ch._out)
        fsm = c.fsm
        ctl = (c._rec,) + self._table + (fsm.mode, fsm.time_in_mode, c.integral, c.v_ref_f, c.a_prev, c.flat_hold,
                                         c.gap_integral, c.prev_gap, c.ref_gap, c.vl_prev, c.a_lead)
        p = pl.model
        if self.lag:
            plant = (pl._rec, p.dt, p.tau, pl._e, p.v, p.a, p.flat, p.brake, p.engine_speed, p.gear)
        else:
            eth, ew, etq, R = pl._arrays
            plant = (pl._rec, eth, ew, etq, R, pl.llc.band, p.v, p.brake, p.gear, p.time_in_gear, p.engine_speed,
                     p.engine_torque, p.flat, pl.llc.braking)
        self._kernel(n, meas, self._no_load if m.full_load is None else m.full_load, self._checks_on, k, chk, ctl,
                     plant, fl, fb, mode, gear_now)  # (k: dt, decay, d_drift, d_loss, n_sub)
        v_next, p.v = fl[5], fl[9]  # (the kernel copied the plant's new speed into v_next)
        d = Decision(mode=mode, a_des=a_des, engaged=engaged, v_ref=fl[1], d_des=fl[2], d_min=fl[3], d_max=fl[4],
                     fault=fault)
        return d, Actuation(fl[6], fl[7], fl[8], gear_now, v_next)


def fuse(controller, plant) -> FusedEDACC | None:
    """The fused step of this controller and plant, or None where it does not apply: another
    controller or plant class (subclasses too: they may step otherwise), or a numpy path."""
    if type(controller) is not EDACC or type(plant) not in (DrivelineVehicle, LagVehicle):
        return None
    if not (controller.compiled and plant.compiled):
        return None
    if controller.checks is not None and not controller.checks.compiled:
        return None
    return FusedEDACC(controller, plant)


__all__ = ["FusedEDACC", "fuse"]
