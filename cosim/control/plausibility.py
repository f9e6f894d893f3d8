"""The EDACC's plausibility checks: sensor readings that physics does not allow raise Fault.

Paper Table 2: "Active -> Standby: Fault = 1", and every Standby row asks [!Fault].  The paper
does not say where the Fault flag comes from; here it is the external flag (a scripted `fault`
event: an actuator or sensor self-diagnosis) OR a failed plausibility check of the readings the
controller gets (docs/controller.md, "Plausibility checks").  A failed check is latched: the
Fault it raises holds until the driver presses SET again (the SET input goes from 0 to 1; a
scripted `set = false` then `set = true`), which is when the system may return to Active.

Checks, per host and step (thresholds are ControllerParams fields, SI):
* range jump: the radar's gap differs from the gap predicted from the last step and the range
  rates, gap_prev + (rate_prev + rate) dt / 2, by more than `check_range_jump` (m), for the same
  tracked object (a new object ID, e.g. a cut-in, is not a jump);
* range rate against range: the leaky sum (time constant CHECK_DRIFT_TAU) of those one-step
  residuals exceeds `check_rate_drift` (m): the range moves otherwise than its rate says;
* stuck radar: bit-identical readings (gap and leader speed) of a target while the host moves
  relative to them by more than `check_stuck_motion` (m, the integral of |v_leader - v|), or for
  `check_stuck_time` (s, when set: for a radar with a noise floor) while the host drives faster
  than CHECK_MOVING;
* dropouts: the tracked target lost (a finite gap, then none) `check_losses` times within about
  CHECK_LOSS_TAU (a leaky count): a flickering radar (one loss is a cut-out);
* speed limit: a finite map limit outside the plausible range of legal limits, 5-150 km/h
  (LIMIT_MIN, LIMIT_MAX; 160 km/h is SUMO's OSM value for no posted limit); with `check_limit_legal`, also one that is not a legal value (a multiple
  of 5 km/h or of 5 mph, within LIMIT_TOLERANCE); or (when `check_limit_jump` is set) a change of
  the limit by more than `check_limit_jump` (m/s) to a value the map's look-ahead did not announce.

The radar checks need the radar's object IDs (Measurements.new_target, from cosim.sensors);
without them (None) every step may be a new object and only the limit checks run.  Radar
checks are off for controllers that ignore the leader (cc), limit checks for those without
Speed_Limit (acc).  The EDACC runs them before its numpy or compiled step.  Like the EDACC, the
checks exist twice: the numpy code below (the reference) and a numba kernel that loops over the
hosts (cosim/control/plausibility_kernel.py, the default where numba is available; `compiled=`
as in cosim.vehicle.jit); both give the same flags and state (tests/test_plausibility_kernel.py).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..vehicle.jit import as_flags, as_floats, use_compiled

CHECK_DRIFT_TAU = 1.0  # s, memory of the range/range-rate consistency sum
CHECK_LOSS_TAU = 2.0  # s, memory of the count of target losses
CHECK_MOVING = 1.0  # m/s, the stuck-time check needs the host at least this fast
LIMIT_TOLERANCE = 0.05  # km/h (or mph), rounding of limits given in m/s (13.89 m/s = 50.004 km/h)
KMH = 1 / 3.6  # m/s
MPH = 0.44704  # m/s
ANNOUNCED_TOLERANCE = 0.1  # m/s, a new limit equal to the announced next limit within this is expected

# m/s, the range of map limits: signs of 5 to 150 km/h, and 160 km/h, which SUMO's OSM import
# (netconvert's osm typemap, highway.motorway) gives a motorway without a posted limit, e.g. Bremen's
# bremen_main (tools/game/highway): with 150 km/h every EDACC host there latched Fault at its first step
LIMIT_MIN, LIMIT_MAX = 5 * KMH, 160 * KMH
# legal limits: 5..150 km/h in steps of 5 and the 160 km/h "no posted limit" above, and 5..85 mph in
# steps of 5 (US/UK maps)
_LEGAL = np.concatenate([np.arange(5, 151, 5) * KMH, [160 * KMH], np.arange(5, 86, 5) * MPH])


def legal_limit(v_limit: np.ndarray, strict: bool = True) -> np.ndarray:
    """bool: inf (no limit known), or a limit in [LIMIT_MIN, LIMIT_MAX] (within LIMIT_TOLERANCE) that,
    when `strict`, is a legal value (km/h or mph steps of 5)."""
    v = np.asarray(v_limit, float)
    tol = LIMIT_TOLERANCE * KMH
    if not strict:
        return np.isinf(v) | ((v >= LIMIT_MIN - tol) & (v <= LIMIT_MAX + tol))
    near = np.abs(v[..., None] - _LEGAL).min(axis=-1) <= tol if v.size else np.zeros(v.shape, bool)
    return np.isinf(v) | near


CHECKS = ("range_jump", "rate_drift", "stuck", "dropouts", "limit_value", "limit_jump")


def check_record(p, radar: bool) -> np.ndarray:
    """The kernel's parameter record (shape (1,)) of ControllerParams p: the thresholds exactly as the
    numpy code compares them (units as in ControllerParams); `radar`: the radar checks run."""
    from .plausibility_kernel import CHECK_RECORD

    tol = LIMIT_TOLERANCE * KMH
    rec = np.zeros(1, CHECK_RECORD)
    r = rec[0]
    r["radar"], r["limits"], r["strict"] = radar, p.use_speed_limit, p.check_limit_legal
    r["has_stuck_time"], r["has_limit_jump"] = p.check_stuck_time is not None, p.check_limit_jump is not None
    r["range_jump"], r["rate_drift"], r["stuck_motion"] = p.check_range_jump, p.check_rate_drift, p.check_stuck_motion
    r["stuck_time"] = math.inf if p.check_stuck_time is None else p.check_stuck_time - 1e-9
    r["losses"], r["moving"] = p.check_losses - 0.5, CHECK_MOVING
    r["limit_lo"], r["limit_hi"], r["limit_tol"] = LIMIT_MIN - tol, LIMIT_MAX + tol, tol
    r["announced_tol"] = ANNOUNCED_TOLERANCE
    r["limit_jump"] = math.inf if p.check_limit_jump is None else p.check_limit_jump
    return rec


class Plausibility:
    """The checks' state for N hosts; `apply(m, dt)` returns m with its Fault flag raised where they fail.

    `compiled`: run the numba kernel (cosim/control/plausibility_kernel.py) or the numpy code
    below, the reference; None: the default of cosim.vehicle.jit (the EDACC passes its own choice)."""

    def __init__(self, params, n: int, *, compiled: bool | None = None):
        self.p = params
        self.n = n
        self.latched = np.zeros(n, bool)
        self.failed = np.zeros((len(CHECKS), n), bool)  # which check raised each host's latch (for tests, docs)
        self._set_prev = np.ones(n, bool)
        self._reset(np.ones(n, bool))
        self.compiled = use_compiled(compiled)
        if self.compiled:
            from . import plausibility_kernel as pk

            self._kernel = pk.plausibility_step
            self._rec = check_record(params, radar=params.use_leader)
            self._rec_no_ids = check_record(params, radar=False)  # Measurements without radar object IDs
            self._no_ids = np.zeros(n, bool)
            self._out = np.zeros((len(CHECKS), n), bool)  # the kernel's output, reused every step
            self._decays = {}  # dt -> (exp(-dt / CHECK_DRIFT_TAU), exp(-dt / CHECK_LOSS_TAU)), as numpy computes them

    def _reset(self, where: np.ndarray) -> None:
        n = self.n
        if not hasattr(self, "_gap"):
            self._gap, self._vl, self._v = np.full(n, np.inf), np.full(n, np.nan), np.zeros(n)
            self._drift, self._still, self._still_t = np.zeros(n), np.zeros(n), np.zeros(n)
            self._losses = np.zeros(n)
            self._limit, self._next = np.full(n, np.nan), np.full(n, np.nan)
        self._gap = np.where(where, np.inf, self._gap)
        self._vl = np.where(where, np.nan, self._vl)
        self._drift = np.where(where, 0.0, self._drift)
        self._still = np.where(where, 0.0, self._still)
        self._still_t = np.where(where, 0.0, self._still_t)
        self._losses = np.where(where, 0.0, self._losses)
        self._limit = np.where(where, np.nan, self._limit)
        self._next = np.where(where, np.nan, self._next)

    def _run_kernel(self, m, dt: float, latch: bool) -> int:
        """The kernel's apply (`latch`) or detect, into self._out; the number of latched hosts."""
        n, f, b = self.n, as_floats, as_flags
        decays = self._decays.get(dt)
        if decays is None:
            decays = self._decays[dt] = (float(np.exp(-dt / CHECK_DRIFT_TAU)), float(np.exp(-dt / CHECK_LOSS_TAU)))
        if m.new_target is None:
            rec, new_target = self._rec_no_ids, self._no_ids
        else:
            rec, new_target = self._rec, b(m.new_target, n)
        return self._kernel(rec, float(dt), decays[0], decays[1], _LEGAL, latch, self._gap, self._vl, self._v,
                            self._drift, self._still, self._still_t, self._losses, self._limit, self._next,
                            self._set_prev, self.latched, self.failed, f(m.v, n), f(m.gap, n), f(m.v_leader, n),
                            new_target, f(m.v_limit, n), f(m.next_limit, n), b(m.set, n), self._out)

    def detect(self, m, dt: float) -> np.ndarray:
        """(len(CHECKS), N) bool: which checks fail at this step (and advance their state)."""
        if self.compiled:
            self._run_kernel(m, dt, latch=False)
            return self._out.copy()
        return self._detect_numpy(m, dt)

    def _detect_numpy(self, m, dt: float) -> np.ndarray:
        p = self.p
        v, gap, vl = m.v, m.gap, m.v_leader
        out = np.zeros((len(CHECKS), self.n), bool)
        has = np.isfinite(gap)  # the radar reports a target (a noisy range may read a little beyond radar_range)
        if p.use_leader and m.new_target is not None:
            same = has & np.isfinite(self._gap) & ~np.asarray(m.new_target, bool)
            with np.errstate(invalid="ignore"):
                pred = self._gap + 0.5 * ((self._vl - self._v) + (vl - v)) * dt
                e = np.where(same, gap - pred, 0.0)
                out[0] = same & (np.abs(e) > p.check_range_jump)
                self._drift = np.where(same, np.exp(-dt / CHECK_DRIFT_TAU) * self._drift + e, 0.0)
                out[1] = np.abs(self._drift) > p.check_rate_drift
                ident = same & (gap == self._gap) & (vl == self._vl)
                self._still = np.where(ident, self._still + np.abs(vl - v) * dt, 0.0)
                self._still_t = np.where(ident & (v > CHECK_MOVING), self._still_t + dt, 0.0)
            out[2] = self._still > p.check_stuck_motion
            if p.check_stuck_time is not None:
                out[2] |= self._still_t >= p.check_stuck_time - 1e-9
            lost = np.isfinite(self._gap) & ~has
            self._losses = np.exp(-dt / CHECK_LOSS_TAU) * self._losses + lost
            out[3] = self._losses > p.check_losses - 0.5
            self._gap = np.where(has, gap, np.inf)
            self._vl = np.where(has, vl, np.nan)
            self._v = np.asarray(v, float).copy()
        if p.use_speed_limit:
            lim = np.asarray(m.v_limit, float)
            out[4] = ~legal_limit(lim, p.check_limit_legal)
            with np.errstate(invalid="ignore"):
                changed = np.isfinite(self._limit) & np.isfinite(lim) & (np.abs(lim - self._limit) > 1e-6)
                announced = np.abs(lim - self._next) <= ANNOUNCED_TOLERANCE
                if p.check_limit_jump is not None:
                    out[5] = changed & ~announced & (np.abs(lim - self._limit) > p.check_limit_jump)
            self._limit = lim.copy()
            self._next = np.asarray(m.next_limit, float).copy()
        return out

    def apply(self, m, dt: float):
        """m with fault = m.fault | the latched checks; the latch clears where SET goes from 0 to 1."""
        if self.compiled:
            if self._run_kernel(m, dt, latch=True) == 0:
                return m  # nothing latched: m itself, no copy
            return dataclasses.replace(m, fault=as_flags(m.fault, self.n) | self.latched)
        pressed = m.set.astype(bool) & ~self._set_prev
        self._set_prev = m.set.astype(bool).copy()
        if pressed.any():
            self.latched &= ~pressed
            self.failed[:, pressed] = False
            self._reset(pressed)
        fails = self._detect_numpy(m, dt)
        new = fails.any(axis=0) & ~self.latched
        self.failed |= fails & new
        self.latched |= new
        if not self.latched.any():
            return m
        return dataclasses.replace(m, fault=m.fault.astype(bool) | self.latched)
