"""The upper-level EDACC controller (paper Sec. 3.2 and 4): state machine plus the law of each mode.

It consumes `Measurements` (what the host's sensors report) and knows nothing of SUMO.
One call of `EDACC.step` advances all N hosts of a group, with the numba kernel of
cosim/control/edacc_kernel.py or with the numpy code here (the reference).  It returns `Decision`:
the mode, the desired acceleration a_des (NaN where the driver has the car) and the
spacing distances.

Laws (all vectorised, all limited to [a_min, a_max] = [-4.9, 2.45] m/s^2):
* Cruise, Speed_Limit: PI on the speed error (Eq. 13) with a reference prefilter and
  conditional-integration anti-windup, reference v_ref = min(v_set, v_GPS); the GPS
  look-ahead profile before a lower limit bypasses the prefilter, with feed-forward;
  capped by the gap law whenever a leader is within d_max (never closes in blindly).
* Trail (Gap_Reduction + Adaptive_Speed): constant time headway, Rajamani's
  a_des = ((v_l - v) + lambda (gap - d0 - h v)) / h, or the paper's PID on spacing;
  capped by k_p (v_ref - v) (not below -comfort_decel) so the host never exceeds v_ref.
* Brake: the stronger of the gap law and the kinematic term (`stopping_decel`: d_min solved
  for the deceleration, the host's delay counted), never positive.
* Flat: hold the command for `flat_hold`, then reduce it at `flat_jerk` to a gentle
  stop at -flat_decel; when the gap or Brake law asks for more than flat_decel it follows
  them down to flat_emergency_decel, and harder only where even the leader's measured motion
  (its speed and deceleration: the Brake law's `following_decel`) needs more (`flat_emergency`).
* d_min counts the actuator's lag (ControllerParams.lag) with the reaction time; the
  jerk limit (default 2.5 m/s^3) applies outside Brake and Flat.
* OFF, Standby: no command (a_des = NaN); the car coasts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..vehicle.jit import as_flags, as_floats, use_compiled
from .fsm import Predicates, StateMachine, table_arrays
from .modes import SPEED_CONTROL, Mode
from .params import ControllerParams
from .plausibility import Plausibility

# lookup by mode value: is the mode a speed-control mode (PI law)?
_IS_SPEED_MODE = np.array([Mode(i) in SPEED_CONTROL for i in range(len(Mode))])


@dataclass
class Measurements:
    """What the host's sensors report at one step: arrays of length N (SI units)."""

    v: np.ndarray  # m/s, host speed (wheel speed sensor)
    gap: np.ndarray  # m, radar: bumper-to-bumper gap to the leader, inf when none in range
    v_leader: np.ndarray  # m/s, radar: leader speed, NaN when none
    v_set: np.ndarray  # m/s, driver's set speed
    v_limit: np.ndarray  # m/s, GPS: legal limit here (inf when unknown)
    next_limit: np.ndarray  # m/s, GPS: the next different limit ahead (inf when none)
    next_limit_dist: np.ndarray  # m, distance to it (inf when none)
    grade: np.ndarray  # rad, road slope, positive uphill
    flat: np.ndarray  # bool, tyre-pressure sensor
    set: np.ndarray  # bool, SET button
    fault: np.ndarray  # bool, Fault flag
    new_target: np.ndarray | None = field(default=None, kw_only=True)  # bool, the radar tracks a new object
    # this step (None: unknown; cosim.sensors sets it)
    full_load: np.ndarray | None = field(default=None, kw_only=True)  # bool, the powertrain was at full
    # throttle over the last step: it could not deliver more acceleration (None: unknown, as False;
    # cosim.hosts.HostGroup sets it from the plant's last actuation)

    @classmethod
    def free_road(cls, n: int, v, v_set, **kw) -> "Measurements":
        """Measurements with no leader, no limit, flat road, SET on; override fields by keyword."""
        base = dict(
            v=np.broadcast_to(np.asarray(v, float), (n,)).copy(),
            gap=np.full(n, np.inf), v_leader=np.full(n, np.nan),
            v_set=np.broadcast_to(np.asarray(v_set, float), (n,)).copy(),
            v_limit=np.full(n, np.inf), next_limit=np.full(n, np.inf), next_limit_dist=np.full(n, np.inf),
            grade=np.zeros(n), flat=np.zeros(n, bool), set=np.ones(n, bool), fault=np.zeros(n, bool),
        )
        base.update({k: np.broadcast_to(np.asarray(val), (n,)).copy() for k, val in kw.items()})
        return cls(**base)


@dataclass
class Decision:
    mode: np.ndarray  # int8, Mode values
    a_des: np.ndarray  # m/s^2, NaN where not engaged
    engaged: np.ndarray  # bool: the controller commands the car (Active states)
    v_ref: np.ndarray  # m/s, reference speed of the speed modes
    d_des: np.ndarray  # m
    d_min: np.ndarray  # m
    d_max: np.ndarray  # m
    # bool, the Fault flag the state machine saw (external or plausibility); keyword-only, so that
    # subclasses (cosim.control.cacc.CACCDecision) may add fields without defaults
    fault: np.ndarray | None = field(default=None, kw_only=True)


def stopping_decel(v, vl, gap, p: ControllerParams) -> np.ndarray:
    """m/s^2 (<= 0; NaN without a leader): the Brake law's kinematic term, d_min solved for the deceleration.

    d_min = floor + T v + (v^2 - v_l^2) / (2 b) is the gap that leaves `floor` when the leader
    brakes at b from now and the host brakes at b after its delay T = reaction_time + lag.
    Solved for b with the gap there is (keeping half the floor):
    b = (v^2 - v_l^2) / (2 (gap - floor/2 - T v)).  Below d_min - floor/2 this asks for more
    than max_decel (full braking, clipped at a_min: the premise of d_min); in Brake's
    hysteresis band it eases off.  Without the T v term (before issue 9's lag-string case)
    the law braked as if its deceleration took hold at once, and at Brake entry asked for
    3.3 m/s^2 where d_min's premise is 4.9 (docs/controller.md, Brake)."""
    room = np.maximum(gap - 0.5 * p.min_gap_floor - (p.reaction_time + p.lag) * v, 0.5)  # m
    with np.errstate(invalid="ignore"):
        return -np.maximum(v * v - vl * vl, 0.0) / (2.0 * room)


def leader_accel(a_prev, vl_prev, vl, dt: float, p: ControllerParams) -> np.ndarray:
    """m/s^2: the leader's acceleration, estimated from consecutive radar readings of its speed.

    The difference quotient (v_l(k) - v_l(k-1)) / dt through a first-order low-pass of time constant
    `leader_accel_filter` (weight 1 - exp(-dt / T_a) on the new value; T_a = 0: no filter).  Without
    a reading now or at the last step, or where the quotient exceeds `leader_accel_bound` (1 g: a new
    radar target, not a car's motion), the estimate is 0 (the leader holds its speed)."""
    w = 1.0 - np.exp(-dt / p.leader_accel_filter) if p.leader_accel_filter > 0 else 1.0
    with np.errstate(invalid="ignore"):
        raw = (vl - vl_prev) / dt  # m/s^2, NaN without either reading
        ok = np.abs(raw) <= p.leader_accel_bound  # False for NaN
    return np.where(ok, a_prev + w * (raw - a_prev), 0.0)


def following_decel(v, vl, gap, b_l, p: ControllerParams) -> np.ndarray:
    """m/s^2 (<= 0; NaN without a leader): the Brake law's kinematic term, the constant deceleration b
    that keeps half the floor to a leader braking at its measured deceleration b_l (>= 0) until it stops,
    the host braking at b after its delay T = reaction_time + lag (d_min's delays).

    Two conditions, both exact for that motion (docs/controller.md, Brake):
    * the final gap, both stopped: T v + v^2 / (2 b) <= gap - floor/2 + v_l^2 / (2 b_l), i.e.
      b_stop = v^2 / (2 (gap - floor/2 - T v + v_l^2 / (2 b_l)));
    * where the host is still faster after its delay (dv1 = v - v_l + b_l T > 0), the gap at the
      moment the speeds match, if the leader is still moving then: the delay closes
      (v - v_l) T + b_l T^2 / 2, braking at b > b_l closes dv1^2 / (2 (b - b_l)) more, so
      b_match = b_l + dv1^2 / (2 (gap - floor/2 - (v - v_l) T - b_l T^2 / 2)).
    b = max(b_match, b_stop) where the match comes first, b_stop elsewhere.  With b_l = max_decel this
    is d_min solved for the deceleration (full braking at d_min - floor/2, issue 9's lag string);
    behind a leader holding its speed (b_l = 0) it is the relative kinematics of the present motion."""
    T = p.reaction_time + p.lag  # s
    f2 = 0.5 * p.min_gap_floor  # m
    with np.errstate(invalid="ignore", divide="ignore"):
        # m, the leader's stopping distance: inf where it does not brake (b_l = 0), also where v_l^2
        # underflows to 0 (v_l < 1e-154 m/s: 0/0 would be NaN), as the kernel computes it
        run_l = np.where(vl > 0.0, np.where(b_l > 0.0, vl * vl / (2.0 * b_l), np.inf), 0.0)
        room_s = np.maximum(gap - f2 - T * v + run_l, 0.5)  # m
        b_stop = v * v / (2.0 * room_s)
        dv0 = v - vl  # m/s
        dv1 = np.maximum(dv0 + b_l * T, 0.0)  # m/s, closing speed when the host begins to brake
        room_m = np.maximum(gap - f2 - dv0 * T - 0.5 * b_l * T * T, 0.5)  # m
        b_match = b_l + dv1 * dv1 / (2.0 * room_m)
        t_m = T + dv1 / np.maximum(b_match - b_l, 1e-9)  # s, when the speeds match
        first = (dv1 > 0.0) & (vl - b_l * t_m > 0.0)  # ... with the leader still moving
        return -np.where(first, np.maximum(b_match, b_stop), b_stop)


def flat_emergency(a_flat, a_fol, p: ControllerParams) -> np.ndarray:
    """The Flat law's emergency: where even the leader's measured motion needs more than
    flat_emergency_decel (a_fol, the Brake law's kinematic term `following_decel`, below
    -flat_emergency_decel), brake as hard as it needs (up to a_min, by the common clip); elsewhere
    a_flat.  "Hard braking is disallowed" (paper Sec. 4) gives way only where 3 m/s^2 cannot avoid
    the collision: issue 9's flat-d_min case (19 m/s, 66 m behind a stopped car, needs 3.6 m/s^2
    through the 0.5 s lag) and its flat-hard-leader case (a leader braking at 4 m/s^2, which the
    leader's present speed alone, the emergency's first reading, did not see in time)."""
    a_f = np.nan_to_num(a_fol)
    return np.where(a_f < -p.flat_emergency_decel, a_f, a_flat)


class EDACC:
    """Upper-level controller for N hosts sharing one ControllerParams.

    `compiled`: step with the numba kernel (cosim/control/edacc_kernel.py) or with the
    numpy code below, which is the reference; None: the default of cosim.vehicle.jit
    (the kernel where numba is available, unless COSIM_NO_NUMBA=1).  Both keep the same
    state arrays and give the same results to round-off."""

    def __init__(self, params: ControllerParams, n: int, *, compiled: bool | None = None):
        self.p = params
        self.n = n
        self.fsm = StateMachine(n, params.dwell)
        self.integral = np.zeros(n)  # m, integral of the speed error
        self.v_ref_f = np.full(n, np.nan)  # m/s, prefiltered reference (NaN: re-initialise from v)
        self.a_prev = np.full(n, np.nan)  # m/s^2, last a_des
        self.flat_hold = np.zeros(n)  # m/s^2, command held when Flat began
        self.gap_integral = np.zeros(n)  # m*s, for the PID trail law
        # cut-in handling (cut_in_offset): the last radar gap (NaN: no history yet, inf: no leader)
        # and the re-initialised spacing reference after a cut-in (NaN: none, the reference is d_des)
        self.prev_gap = np.full(n, np.nan)  # m
        self.ref_gap = np.full(n, np.nan)  # m
        # the leader's acceleration (leader_accel): the last radar speed reading and the estimate
        self.vl_prev = np.full(n, np.nan)  # m/s (NaN: no reading)
        self.a_lead = np.zeros(n)  # m/s^2
        if params.reference_filter and params.ki > 0:
            self._tf = params.kp / params.ki  # s, prefilter time constant T_f = k_p / k_I
        else:
            self._tf = 0.0
        self.compiled = use_compiled(compiled)
        # the plausibility checks (cosim.control.plausibility): run before either step, compiled with it
        self.checks = Plausibility(params, n, compiled=self.compiled) if params.plausibility else None
        if self.compiled:
            from . import edacc_kernel

            edacc_kernel.check_layout()
            self._kernel = edacc_kernel.edacc_step
            self._rec = edacc_kernel.controller_record(params)
            self._table = table_arrays(self.fsm.table)
            self._decay = {}  # dt -> prefilter decay exp(-dt / T_f), as the numpy step computes it

    def engage(self) -> None:
        """Start engaged: the next step leaves Standby at once, for the mode the transition table
        gives from the measurements (Cruise, Trail, or Brake/Speed_Limit/Flat where those apply).

        The state machine is put in Standby with its dwell served, so the first step takes the
        table's Standby row and the mode's law acts in that same step.  Entering a speed mode from
        Standby re-initialises the PI as at every engagement (prefilter from the measured speed,
        integrator 0), so a host at equilibrium (v = v_set in Cruise; gap = d_des and v = v_leader
        in Trail) gets a_des = 0 from the first step: no coasting pulse.  Both paths (numpy and
        the numba kernel) read this state."""
        self.fsm.mode[:] = int(Mode.STANDBY)
        self.fsm.time_in_mode[:] = self.fsm.dwell
        self.integral[:] = 0.0
        self.v_ref_f[:] = np.nan
        self.a_prev[:] = np.nan
        self.gap_integral[:] = 0.0
        self.prev_gap[:] = np.nan
        self.ref_gap[:] = np.nan
        self.vl_prev[:] = np.nan
        self.a_lead[:] = 0.0

    def step(self, m: Measurements, dt: float) -> Decision:
        """Advance all hosts by one controller step of dt seconds: the mode, a_des and the distances."""
        m = self._plausible(m, dt)
        d = self._step_compiled(m, dt) if self.compiled else self._step_numpy(m, dt)
        d.fault = np.asarray(m.fault, bool)
        return d

    def _plausible(self, m: Measurements, dt: float) -> Measurements:
        """m with its Fault flag raised (and latched until SET again) where a plausibility check fails."""
        return m if self.checks is None else self.checks.apply(m, dt)

    def _step_compiled(self, m: Measurements, dt: float) -> Decision:
        n = self.n
        decay = self._decay.get(dt)
        if decay is None:
            decay = self._decay[dt] = float(np.exp(-dt / self._tf) if self._tf > 0 else 0.0)
        out = np.empty((6, n))
        mode = np.empty(n, np.int8)
        engaged = np.empty(n, bool)
        t, fsm = self._table, self.fsm
        f, b = as_floats, as_flags
        self._kernel(self._rec, float(dt), decay, _IS_SPEED_MODE, t.src, t.dst, t.urgent, t.n_lits, t.lit_pred,
                     t.lit_want, fsm.mode, fsm.time_in_mode, self.integral, self.v_ref_f, self.a_prev,
                     self.flat_hold, self.gap_integral, self.prev_gap, self.ref_gap, self.vl_prev, self.a_lead,
                     f(m.v, n), f(m.gap, n), f(m.v_leader, n), f(m.v_set, n), f(m.v_limit, n), f(m.next_limit, n),
                     f(m.next_limit_dist, n), b(m.flat, n), b(m.set, n), b(m.fault, n),
                     b(False if m.full_load is None else m.full_load, n),
                     mode, out[0], engaged, out[1], out[2], out[3], out[4])
        return Decision(mode=mode, a_des=out[0], engaged=engaged, v_ref=out[1], d_des=out[2], d_min=out[3],
                        d_max=out[4])

    # ---------------------------------------------------------------- distances (Eq. 11)
    def distances(self, v, v_leader):
        p = self.p
        vl = np.where(np.isnan(v_leader), v, v_leader)
        closing2 = np.maximum(v * v - vl * vl, 0.0)  # m^2/s^2, only when the host is faster
        d_des = p.standstill_gap + p.time_headway * v  # m: Eq. 11's d_c less the vehicle length l
        # the actuator's lag adds to the reaction time: a first-order lag tau behind a_des
        # brakes, after the transient, like a dead time tau (v(t) -> v0 - b (t - tau))
        d_min = p.min_gap_floor + (p.reaction_time + p.lag) * v + closing2 / (2.0 * p.max_decel)
        d_max = np.maximum.reduce([
            d_des + p.max_gap_margin,
            p.standstill_gap + p.max_headway * v,
            d_des + closing2 / (2.0 * p.comfort_decel),
        ])
        return d_des, d_min, d_max

    def lookahead(self, m: Measurements) -> np.ndarray:
        """m/s: the planned profile sqrt(v_next^2 + 2 b d) before a lower limit ahead (inf where none).

        Decelerating at b = limit_decel along it reaches the next limit exactly at its sign.
        (A higher limit ahead needs no plan: its profile would lie above the present limit.)"""
        p = self.p
        if not (p.use_speed_limit and p.limit_lookahead):
            return np.full(self.n, np.inf)
        with np.errstate(invalid="ignore"):
            ahead = np.sqrt(m.next_limit ** 2 + 2.0 * p.limit_decel * np.maximum(m.next_limit_dist, 0.0))
        return np.where(np.isfinite(m.next_limit) & (m.next_limit < m.v_limit), ahead, np.inf)

    def reference(self, m: Measurements) -> tuple[np.ndarray, np.ndarray]:
        """(v_ref, zone): the speed limit with look-ahead, where Speed_Limit is on."""
        p = self.p
        if not p.use_speed_limit:
            return m.v_set, np.zeros(self.n, bool)
        v_gps = np.minimum(m.v_limit, self.lookahead(m))
        zone = v_gps < m.v_set
        return np.minimum(m.v_set, v_gps), zone

    def cut_in_offset(self, has, gap, v, vl, d_des, d_min, dt) -> np.ndarray:
        """m: how far below d_des the spacing reference lies (cut-in handling; updates the state).

        A new radar target (a leader where there was none, or the gap `cutin_gap_jump` below what
        the last gap and the closing speed predict) inside [d_min, d_des) and not closing in
        (v_l >= v - cutin_closing_tol) re-initialises the spacing reference to the measured gap:
        ref_gap = gap.  Then ref_gap grows by cutin_recovery_rate * dt per step, and the reference
        is min(d_des, ref_gap), until it reaches d_des (ref_gap NaN again: none).  It is dropped
        with the leader, and a closing or too-close new target gets none (the unchanged laws, Brake
        below d_min).  No history (the first step after engage) detects nothing.  The offset
        d_des - ref_gap is never more than d_des - gap at the cut-in, and shrinks with d_des when
        the host slows: the reference never falls below the gap that was accepted."""
        p = self.p
        pg = self.prev_gap
        self.prev_gap = gap.copy()
        if not p.cut_in_handling:
            self.ref_gap = np.full(self.n, np.nan)
            return np.zeros(self.n)
        with np.errstate(invalid="ignore"):
            predicted = pg + (vl - v) * dt
            new = has & ~np.isnan(pg) & (~np.isfinite(pg) | (predicted - gap > p.cutin_gap_jump))
            gentle = new & (gap >= d_min) & (gap < d_des) & (vl >= v - p.cutin_closing_tol)
            rg = np.where(gentle, gap, np.where(new | ~has, np.nan, self.ref_gap + p.cutin_recovery_rate * dt))
            rg = np.where(rg >= d_des, np.nan, rg)  # recovered
        self.ref_gap = rg
        return np.where(np.isnan(rg), 0.0, d_des - rg)

    # ---------------------------------------------------------------- one step (numpy reference)
    def _step_numpy(self, m: Measurements, dt: float) -> Decision:
        p = self.p
        v = m.v
        has = np.isfinite(m.gap) & (m.gap <= p.radar_range) & p.use_leader
        gap = np.where(has, m.gap, np.inf)
        vl = np.where(has, m.v_leader, np.nan)
        d_des, d_min, d_max = self.distances(v, vl)
        v_ref, zone = self.reference(m)
        v_plan = self.lookahead(m)
        hyst_v, hyst_d = p.speed_hysteresis, p.gap_hysteresis

        with np.errstate(invalid="ignore"):
            too_close = has & (gap < d_min)
            pred = Predicates(
                set=m.set.astype(bool),
                fault=m.fault.astype(bool),
                flat=m.flat.astype(bool) & p.use_flat,
                too_close=too_close,
                too_close_stay=has & (gap < d_min + hyst_d),
                follow=has & (gap < d_max) & (vl < v_ref - hyst_v) & ~too_close,
                follow_stay=has & (gap < d_max + hyst_d) & (vl < v_ref + hyst_v),
                zone=zone,
                stopped=v < p.standstill_speed,
            )
        was = self.fsm.mode.copy()
        moved = self.fsm.step(pred, dt)
        mode = self.fsm.mode

        # --- cruise PI with prefiltered reference --------------------------------------
        fresh = ~_IS_SPEED_MODE[was] | np.isnan(self.v_ref_f)
        r_f = np.where(fresh, v, self.v_ref_f)
        r_f = v_ref + (r_f - v_ref) * (np.exp(-dt / self._tf) if self._tf > 0 else 0.0)
        # The look-ahead profile is a planned deceleration already: through the prefilter
        # (a ramp lags it by T_f = 4.5 s) the host reached the sign ~15 km/h too fast.  It is
        # tracked directly, its slope d/dt sqrt(v_n^2 + 2 b d) = -b v / v_plan fed forward.
        on_plan = v_plan <= r_f
        r_f = np.minimum(r_f, v_plan)
        with np.errstate(invalid="ignore", divide="ignore"):
            a_ff = np.where(on_plan, -p.limit_decel * np.minimum(v / np.maximum(v_plan, 0.1), 1.0), 0.0)
        integral = np.where(fresh, 0.0, self.integral)
        e = r_f - v
        a_cruise = p.kp * e + p.ki * integral + a_ff

        # --- gap law -----------------------------------------------------------------
        in_range = has & (gap < d_max + hyst_d)
        offset = self.cut_in_offset(has, gap, v, vl, d_des, d_min, dt)
        spacing = gap - d_des + np.where(mode == Mode.BRAKE, 0.0, offset)  # Brake: the raw reference
        if p.trail_law == "rajamani":
            a_gap = ((vl - v) + p.lam * spacing) / p.time_headway
        else:
            a_prev0 = np.nan_to_num(self.a_prev)
            self.gap_integral = np.where(in_range, self.gap_integral + spacing * dt, 0.0)
            a_gap = p.pid_kp * spacing + p.pid_kd * (vl - v - p.time_headway * a_prev0) + p.pid_ki * self.gap_integral
        a_gap = np.where(in_range, a_gap, np.inf)

        # --- brake law ---------------------------------------------------------------
        self.a_lead = leader_accel(self.a_lead, self.vl_prev, vl, dt, p)
        self.vl_prev = vl.copy()
        b_lead = np.maximum(-self.a_lead, 0.0)  # m/s^2, the leader's measured deceleration
        a_fol = following_decel(v, vl, gap, b_lead, p)  # NaN without a leader
        a_brake = np.minimum(np.minimum(a_gap, np.nan_to_num(a_fol)), 0.0)
        a_kin = stopping_decel(v, vl, gap, p)  # the Flat law's: d_min solved for the deceleration

        # --- flat law ----------------------------------------------------------------
        entered_flat = moved & (mode == Mode.FLAT)
        self.flat_hold = np.where(entered_flat, np.minimum(np.nan_to_num(self.a_prev), 0.0), self.flat_hold)
        t_flat = np.where(entered_flat, 0.0, self.fsm.time_in_mode)
        ramp = np.maximum(self.flat_hold - p.flat_jerk * np.maximum(t_flat - p.flat_hold, 0.0), -p.flat_decel)
        # what the leader asks for: the gap law or the Brake law's kinematic term, whichever is
        # stronger.  The ramp alone ends at -flat_decel (the gentle stop, road ahead clear);
        # when the leader asks for more, the floor is -flat_emergency_decel, close or not
        a_need = np.minimum(a_gap, np.nan_to_num(a_kin))
        a_flat = np.maximum(np.minimum(ramp, a_need), -p.flat_emergency_decel)
        a_flat = flat_emergency(a_flat, a_fol, p)  # the leader's measured motion (a_fol, above)

        # --- speed cap of Trail: never faster than v_ref ---------------------------------
        # A proportional law on the raw reference, not the PI: the PI's prefilter and
        # integrator restart from v at every step outside the speed modes, which made the
        # cap k_p (v_ref - v)(1 - exp(-dt/T_f)), i.e. almost 0 and dependent on dt, so
        # that a host slower than its leader crawled up to it.  Slowing down to a lower
        # v_ref is done at no more than comfort_decel (safety braking is the gap law's job).
        a_cap = np.maximum(p.kp * (v_ref - v), -p.comfort_decel)

        a_speed = np.minimum(a_cruise, a_gap)
        a = np.select(
            [mode == Mode.CRUISE, mode == Mode.SPEED_LIMIT, mode == Mode.TRAIL, mode == Mode.BRAKE, mode == Mode.FLAT],
            [a_speed, a_speed, np.minimum(a_gap, a_cap), a_brake, a_flat],
            default=np.nan,
        )
        engaged = ~np.isnan(a)
        a = np.clip(a, p.a_min, p.a_max)
        if p.jerk_limit is not None:
            lim = p.jerk_limit * dt
            prev = self.a_prev
            limited = engaged & ~np.isnan(prev) & (mode != Mode.BRAKE) & (mode != Mode.FLAT)
            a = np.where(limited, np.clip(a, prev - lim, prev + lim), a)

        # --- anti-windup: integrate only while the PI is the law that acts ----------------
        speed_mode = _IS_SPEED_MODE[mode]
        pi_acts = speed_mode & (a_cruise <= a_gap)
        # the PI's own limit, or the powertrain's: at full throttle more a_des gives no more acceleration
        sat_hi = (a_cruise >= p.a_max) | (False if m.full_load is None else np.asarray(m.full_load, bool))
        sat_lo = a_cruise <= p.a_min
        integrate = pi_acts & ~(sat_hi & (e > 0)) & ~(sat_lo & (e < 0))
        self.integral = np.where(integrate, integral + e * dt, np.where(pi_acts, integral, 0.0))
        self.v_ref_f = np.where(pi_acts, r_f, np.nan)  # re-initialise from v when the PI takes over again
        self.a_prev = a
        return Decision(mode=mode.copy(), a_des=a, engaged=engaged, v_ref=v_ref, d_des=d_des, d_min=d_min, d_max=d_max)
