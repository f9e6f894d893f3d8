"""numba kernel of the EDACC upper-level controller: one call steps the state machine and the laws of N hosts.

`edacc_step` is EDACC.step (cosim/control/edacc.py) for all hosts, written operation by
operation in the same order, so that both give the same numbers to round-off.  The
state machine is not written here: `fsm_host` evaluates the rows of
`cosim.control.fsm.TABLE`, compiled to arrays by `fsm.table_arrays`, in table order.

The mode values and the predicate order are written here literally, because numba's
cache is keyed on this file; `check_layout()` compares them with cosim.control.modes
and cosim.control.fsm (EDACC calls it, and a test does).
"""

from __future__ import annotations

import math

import numpy as np

from ..vehicle.jit import njit, source_salt
from ..vehicle.kernels import fclip, fmax, fmin
from .params import ControllerParams

# Mode values (cosim.control.modes.Mode)
OFF, STANDBY, CRUISE, TRAIL, BRAKE, SPEED_LIMIT, FLAT = 0, 1, 2, 3, 4, 5, 6
# the predicates in cosim.control.fsm.PREDICATES order
PREDICATE_ORDER = ("set", "fault", "flat", "too_close", "too_close_stay", "follow", "follow_stay", "zone", "stopped")
P_SET, P_FAULT, P_FLAT, P_TOO_CLOSE, P_TOO_CLOSE_STAY, P_FOLLOW, P_FOLLOW_STAY, P_ZONE, P_STOPPED = range(9)
N_PREDICATES = 9


def check_layout() -> None:
    """RuntimeError unless the literal mode values and predicate order above match modes.py and fsm.py."""
    from .fsm import PREDICATES
    from .modes import Mode

    modes = {m.name: int(m) for m in Mode}
    mine = dict(OFF=OFF, STANDBY=STANDBY, CRUISE=CRUISE, TRAIL=TRAIL, BRAKE=BRAKE, SPEED_LIMIT=SPEED_LIMIT, FLAT=FLAT)
    if modes != mine or PREDICATES != PREDICATE_ORDER or len(PREDICATE_ORDER) != N_PREDICATES:
        raise RuntimeError("cosim/control/edacc_kernel.py: mode values or predicate order differ from modes.py/fsm.py")


CONTROLLER_RECORD = np.dtype([
    ("use_leader", "b1"), ("use_speed_limit", "b1"), ("use_flat", "b1"), ("limit_lookahead", "b1"),
    ("pid", "b1"),  # trail_law == "pid"
    ("has_jerk_limit", "b1"),
    ("time_headway", "f8"), ("standstill_gap", "f8"), ("max_decel", "f8"), ("reaction_time", "f8"),
    ("actuator_lag", "f8"),  # ControllerParams.lag (None -> 0)
    ("min_gap_floor", "f8"), ("max_headway", "f8"), ("max_gap_margin", "f8"), ("comfort_decel", "f8"),
    ("radar_range", "f8"), ("kp", "f8"), ("ki", "f8"), ("lam", "f8"), ("pid_kp", "f8"), ("pid_kd", "f8"),
    ("pid_ki", "f8"), ("a_min", "f8"), ("a_max", "f8"), ("jerk_limit", "f8"), ("limit_decel", "f8"),
    ("dwell", "f8"), ("gap_hysteresis", "f8"), ("speed_hysteresis", "f8"), ("standstill_speed", "f8"),
    ("flat_hold", "f8"), ("flat_jerk", "f8"), ("flat_decel", "f8"), ("flat_emergency_decel", "f8"),
    ("cut_in_handling", "b1"), ("cutin_recovery_rate", "f8"), ("cutin_gap_jump", "f8"), ("cutin_closing_tol", "f8"),
    ("leader_accel_filter", "f8"), ("leader_accel_bound", "f8"),
], align=True)


def controller_record(p: ControllerParams) -> np.ndarray:
    """The kernel's parameter record (shape (1,)) of p; units as in ControllerParams."""
    rec = np.zeros(1, CONTROLLER_RECORD)
    r = rec[0]
    for name in CONTROLLER_RECORD.names:
        if name == "pid":
            r[name] = p.trail_law == "pid"
        elif name == "has_jerk_limit":
            r[name] = p.jerk_limit is not None
        elif name == "jerk_limit":
            r[name] = 0.0 if p.jerk_limit is None else p.jerk_limit
        elif name == "actuator_lag":
            r[name] = p.lag
        else:
            r[name] = getattr(p, name)
    return rec


@njit(cache=False)  # compiled into edacc_step
def fsm_host(mode, time_in_mode, pv, dwell, src, dst, urgent, n_lits, lit_pred, lit_want):
    """StateMachine.step for one vehicle: (new mode, moved).  pv: its predicate values, PREDICATES order."""
    dwelt = time_in_mode >= dwell
    for row in range(dst.size):
        if not src[row, mode]:
            continue
        if not urgent[row] and not dwelt:
            continue
        fire = True
        for j in range(n_lits[row]):
            if pv[lit_pred[row, j]] != lit_want[row, j]:
                fire = False
                break
        if fire:
            return dst[row], True
    return mode, False


@njit(cache=False)  # compiled into edacc_step
def cut_in_ref_gap(handling, rate, jump, tol, prev_gap, ref_gap, has, gap, v, vl, d_des, d_min, dt):
    """EDACC.cut_in_offset's new ref_gap (m, NaN: none) for one host, operation by operation as there."""
    nan = np.nan
    if not handling:
        return nan
    new = False
    if has and prev_gap == prev_gap:  # a leader now, and a history
        if not math.isfinite(prev_gap):
            new = True
        else:
            new = (prev_gap + (vl - v) * dt) - gap > jump
    gentle = new and gap >= d_min and gap < d_des and vl >= v - tol
    if gentle:
        rg = gap
    elif new or not has:
        rg = nan
    else:
        rg = ref_gap + rate * dt
    if rg >= d_des:  # recovered (False for NaN)
        rg = nan
    return rg


def _kernels(salt: str):
    # Every entry point refers to `salt`, the hash of the modules whose kernels it calls, so
    # that numba's cache recompiles it when those change (see cosim.vehicle.jit.source_salt).

    @njit
    def fsm_step(mode, time_in_mode, pred, dwell, dt, src, dst, urgent, n_lits, lit_pred, lit_want, moved):
        """StateMachine.step for all vehicles, in place; pred: (PREDICATES, N) bool; fills moved."""
        salt  # noqa: B018 - part of numba's cache key
        for k in range(mode.size):
            new, mv = fsm_host(mode[k], time_in_mode[k], pred[:, k], dwell, src, dst, urgent, n_lits, lit_pred,
                               lit_want)
            mode[k] = new
            moved[k] = mv
            time_in_mode[k] = 0.0 if mv else time_in_mode[k] + dt

    @njit
    def edacc_step(par, dt, decay_f, is_speed, src, dst, urgent, n_lits, lit_pred, lit_want,
                   mode, time_in_mode, integral, v_ref_f, a_prev, flat_hold, gap_integral, prev_gap, ref_gap,
                   vl_prev, a_lead,
                   v_in, gap_in, v_leader_in, v_set, v_limit, next_limit, next_limit_dist, flat_in, set_in, fault_in,
                   full_load_in,
                   mode_out, a_out, engaged_out, v_ref_out, d_des_out, d_min_out, d_max_out):
        """EDACC.step for all hosts: state arrays in place, the Decision into the *_out arrays.

        par: controller_record; decay_f = exp(-dt / T_f) of the reference prefilter (0 without
        it), computed by the caller as EDACC.step does."""
        salt  # noqa: B018
        P = par[0]
        inf = np.inf
        nan = np.nan
        hyst_v, hyst_d = P.speed_hysteresis, P.gap_hysteresis
        pv = np.empty(N_PREDICATES, dtype=np.bool_)
        w_lead = 1.0 - math.exp(-dt / P.leader_accel_filter) if P.leader_accel_filter > 0 else 1.0
        for k in range(v_in.size):
            v = v_in[k]
            g_raw = gap_in[k]
            has = math.isfinite(g_raw) and g_raw <= P.radar_range and P.use_leader
            gap = g_raw if has else inf
            vl = v_leader_in[k] if has else nan

            # --- distances (Eq. 11) -------------------------------------------------------
            vl_d = v if vl != vl else vl
            closing2 = fmax(v * v - vl_d * vl_d, 0.0)
            d_des = P.standstill_gap + P.time_headway * v
            d_min = P.min_gap_floor + (P.reaction_time + P.actuator_lag) * v + closing2 / (2.0 * P.max_decel)
            d_max = fmax(fmax(d_des + P.max_gap_margin, P.standstill_gap + P.max_headway * v),
                         d_des + closing2 / (2.0 * P.comfort_decel))

            # --- reference: speed limit with look-ahead ------------------------------------
            v_plan = inf
            if P.use_speed_limit and P.limit_lookahead:
                nl = next_limit[k]
                ahead = math.sqrt(nl * nl + 2.0 * P.limit_decel * fmax(next_limit_dist[k], 0.0))
                if math.isfinite(nl) and nl < v_limit[k]:
                    v_plan = ahead
            if P.use_speed_limit:
                v_gps = fmin(v_limit[k], v_plan)
                zone = v_gps < v_set[k]
                v_ref = fmin(v_set[k], v_gps)
            else:
                zone = False
                v_ref = v_set[k]

            # --- predicates and the state machine --------------------------------------------
            too_close = has and gap < d_min
            pv[P_SET] = set_in[k]
            pv[P_FAULT] = fault_in[k]
            pv[P_FLAT] = flat_in[k] and P.use_flat
            pv[P_TOO_CLOSE] = too_close
            pv[P_TOO_CLOSE_STAY] = has and gap < d_min + hyst_d
            pv[P_FOLLOW] = has and gap < d_max and vl < v_ref - hyst_v and not too_close
            pv[P_FOLLOW_STAY] = has and gap < d_max + hyst_d and vl < v_ref + hyst_v
            pv[P_ZONE] = zone
            pv[P_STOPPED] = v < P.standstill_speed
            was = mode[k]
            md, moved = fsm_host(was, time_in_mode[k], pv, P.dwell, src, dst, urgent, n_lits, lit_pred, lit_want)
            tim = 0.0 if moved else time_in_mode[k] + dt
            mode[k] = md
            time_in_mode[k] = tim

            # --- cruise PI with prefiltered reference -------------------------------------------
            fresh = (not is_speed[was]) or v_ref_f[k] != v_ref_f[k]
            r_f = v if fresh else v_ref_f[k]
            r_f = v_ref + (r_f - v_ref) * decay_f
            on_plan = v_plan <= r_f
            r_f = fmin(r_f, v_plan)
            a_ff = -P.limit_decel * fmin(v / fmax(v_plan, 0.1), 1.0) if on_plan else 0.0
            integ = 0.0 if fresh else integral[k]
            e = r_f - v
            a_cruise = P.kp * e + P.ki * integ + a_ff

            # --- gap law -------------------------------------------------------------------
            in_range = has and gap < d_max + hyst_d
            rg = cut_in_ref_gap(P.cut_in_handling, P.cutin_recovery_rate, P.cutin_gap_jump, P.cutin_closing_tol,
                                prev_gap[k], ref_gap[k], has, gap, v, vl, d_des, d_min, dt)
            ref_gap[k] = rg
            prev_gap[k] = gap
            off = 0.0 if rg != rg else d_des - rg
            spacing = gap - d_des + (0.0 if md == BRAKE else off)
            if P.pid:
                ap = a_prev[k]
                a_prev0 = 0.0 if ap != ap else ap  # np.nan_to_num (a_des is never infinite)
                gap_integral[k] = gap_integral[k] + spacing * dt if in_range else 0.0
                a_gap = P.pid_kp * spacing + P.pid_kd * (vl - v - P.time_headway * a_prev0) + P.pid_ki * gap_integral[k]
            else:
                a_gap = ((vl - v) + P.lam * spacing) / P.time_headway
            if not in_range:
                a_gap = inf

            # --- brake law (edacc.leader_accel, edacc.following_decel) ---------------------------
            raw = (vl - vl_prev[k]) / dt
            if abs(raw) <= P.leader_accel_bound:  # False for NaN
                a_lead[k] = a_lead[k] + w_lead * (raw - a_lead[k])
            else:
                a_lead[k] = 0.0
            vl_prev[k] = vl
            b_l = fmax(-a_lead[k], 0.0)
            delay = P.reaction_time + P.actuator_lag
            f2 = 0.5 * P.min_gap_floor
            run_l = 0.0
            if vl > 0.0:
                run_l = inf if b_l <= 0.0 else vl * vl / (2.0 * b_l)
            room_s = fmax(gap - f2 - delay * v + run_l, 0.5)
            b_stop = v * v / (2.0 * room_s)
            dv0 = v - vl
            dv1 = fmax(dv0 + b_l * delay, 0.0)
            room_f = fmax(gap - f2 - dv0 * delay - 0.5 * b_l * delay * delay, 0.5)
            b_match = b_l + dv1 * dv1 / (2.0 * room_f)
            t_m = delay + dv1 / fmax(b_match - b_l, 1e-9)
            if dv1 > 0.0 and vl - b_l * t_m > 0.0:
                a_fol = -fmax(b_match, b_stop)
            else:
                a_fol = -b_stop
            a_brake = fmin(fmin(a_gap, 0.0 if a_fol != a_fol else a_fol), 0.0)
            # edacc.stopping_decel (the Flat law's kinematic term)
            room = fmax(gap - f2 - delay * v, 0.5)
            a_kin = -fmax(v * v - vl * vl, 0.0) / (2.0 * room)

            # --- flat law ------------------------------------------------------------------
            entered_flat = moved and md == FLAT
            if entered_flat:
                ap = a_prev[k]
                flat_hold[k] = fmin(0.0 if ap != ap else ap, 0.0)
            t_flat = 0.0 if entered_flat else tim
            ramp = fmax(flat_hold[k] - P.flat_jerk * fmax(t_flat - P.flat_hold, 0.0), -P.flat_decel)
            a_need = fmin(a_gap, 0.0 if a_kin != a_kin else a_kin)
            a_flat = fmax(fmin(ramp, a_need), -P.flat_emergency_decel)
            # edacc.flat_emergency: the leader's measured motion (a_fol, the Brake law's term)
            if a_fol == a_fol and a_fol < -P.flat_emergency_decel:
                a_flat = a_fol

            # --- speed cap of Trail ----------------------------------------------------------
            a_cap = fmax(P.kp * (v_ref - v), -P.comfort_decel)

            a_speed = fmin(a_cruise, a_gap)
            if md == CRUISE or md == SPEED_LIMIT:
                a = a_speed
            elif md == TRAIL:
                a = fmin(a_gap, a_cap)
            elif md == BRAKE:
                a = a_brake
            elif md == FLAT:
                a = a_flat
            else:
                a = nan
            engaged = a == a
            a = fclip(a, P.a_min, P.a_max)
            if P.has_jerk_limit:
                lim = P.jerk_limit * dt
                prev = a_prev[k]
                if engaged and prev == prev and md != BRAKE and md != FLAT:
                    a = fclip(a, prev - lim, prev + lim)

            # --- anti-windup ---------------------------------------------------------------
            pi_acts = is_speed[md] and a_cruise <= a_gap
            sat_hi = a_cruise >= P.a_max or full_load_in[k]
            sat_lo = a_cruise <= P.a_min
            integrate = pi_acts and not (sat_hi and e > 0) and not (sat_lo and e < 0)
            if integrate:
                integral[k] = integ + e * dt
            else:
                integral[k] = integ if pi_acts else 0.0
            v_ref_f[k] = r_f if pi_acts else nan
            a_prev[k] = a

            mode_out[k] = md
            a_out[k] = a
            engaged_out[k] = engaged
            v_ref_out[k] = v_ref
            d_des_out[k] = d_des
            d_min_out[k] = d_min
            d_max_out[k] = d_max

    return fsm_step, edacc_step


fsm_step, edacc_step = _kernels(source_salt("cosim.vehicle.kernels", "cosim.vehicle.jit"))
