"""numba kernels of the vehicle models: engine map, driveline substeps, gearbox, lag plant.

Each function here is the per-host (scalar) form of a numpy function in
cosim/vehicle/engine.py and cosim/vehicle/driveline.py, written operation by
operation in the same order, so that compiled and numpy results agree to round-off
(no fastmath; the only differences can come from libm's cos/sin against numpy's SIMD
versions, on non-zero grades).  The mirrored function is named in each docstring.
The lower-level controller and the fused "LLC + plant" step are in
cosim/control/llc_kernel.py, which calls these.

Parameters travel as one structured record (`vehicle_record`), arrays as arrays:
    eth (n_th,) throttle grid, ew (n_w,) speed grid, etq (n_th, n_w) torque table,
    R (n_gears,) the paper's R of each gear.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit
from .params import VehicleParams

BRAKE_RELEASED = 5.0  # N*m, as cosim.vehicle.driveline.BRAKE_RELEASED (checked by a test)

VEHICLE_RECORD = np.dtype([
    ("mass", "f8"),  # kg
    ("c_ad", "f8"),  # kg/m, rho A_F C_d / 2
    ("cr", "f8"),  # -, C_r
    ("cr_flat", "f8"),  # -, C_r with a flat tyre
    ("r", "f8"),  # m, r_eff
    ("r_flat", "f8"),  # m, r_eff with a flat tyre
    ("i_e", "f8"),  # kg*m^2
    ("i_t", "f8"),  # kg*m^2
    ("i_w", "f8"),  # kg*m^2
    ("eta", "f8"),  # -, driveline efficiency
    ("g", "f8"),  # m/s^2
    ("brake_max", "f8"),  # N*m, mu m g r_eff
    ("brake_max_flat", "f8"),  # N*m, with a flat tyre
    ("idle", "f8"),  # rad/s
    ("dspeed", "f8"),  # rad/s, uniform spacing of the map's speed grid (0: not uniform), EngineMap._dspeed
    ("n_gears", "i8"),
    ("min_dwell", "f8"),  # s
    ("up0", "f8"),  # rad/s, upshift speed at throttle 0
    ("up_span", "f8"),  # rad/s, upshift(1) - upshift(0)
    ("down0", "f8"),  # rad/s
    ("down_span", "f8"),  # rad/s
    ("h", "f8"),  # s, plant substep
    ("brake_decay", "f8"),  # -, exp(-h / tau_b)
    ("lag", "i8"),  # 1: the engine torque lags the map (EngineLag), 0: instant
    ("lag_k1", "f8"),  # 1/rad, EngineLag.k1
    ("lag_k2", "f8"),  # s/rad^2, EngineLag.k2
], align=True)


def vehicle_record(p: VehicleParams, dt_plant: float) -> np.ndarray:
    """The kernels' parameter record (shape (1,)) of vehicle p integrated at dt_plant (s).

    Every derived value is computed with the same expression as the numpy code."""
    gb, eng = p.gearbox, p.engine
    rec = np.zeros(1, VEHICLE_RECORD)
    r = rec[0]
    r["mass"] = p.mass
    r["c_ad"] = p.c_ad
    r["cr"] = p.rolling_coefficient
    r["cr_flat"] = p.rolling_coefficient * p.flat.rolling_factor
    r["r"] = p.wheel_radius
    r["r_flat"] = p.wheel_radius * p.flat.radius_factor
    r["i_e"] = p.engine_inertia
    r["i_t"] = p.transmission_inertia
    r["i_w"] = p.wheel_inertia
    r["eta"] = p.driveline_efficiency
    r["g"] = p.gravity
    r["brake_max"] = p.max_brake_torque
    r["brake_max_flat"] = p.max_brake_torque * p.flat.brake_factor
    r["idle"] = eng.idle_speed
    r["dspeed"] = eng._dspeed
    r["n_gears"] = gb.n_gears
    r["min_dwell"] = gb.min_dwell
    r["up0"] = gb.upshift[0]
    r["up_span"] = gb.upshift[1] - gb.upshift[0]
    r["down0"] = gb.downshift[0]
    r["down_span"] = gb.downshift[1] - gb.downshift[0]
    r["h"] = float(dt_plant)
    r["brake_decay"] = np.exp(-float(dt_plant) / p.brake_time_constant)
    lag = p.engine_lag
    r["lag"] = 0 if lag is None else 1
    r["lag_k1"] = 0.0 if lag is None else lag.k1
    r["lag_k2"] = 0.0 if lag is None else lag.k2
    return rec


def engine_arrays(p: VehicleParams):
    """(eth, ew, etq, R): the map's grids and table and the gears' R, C-contiguous float64."""
    c = np.ascontiguousarray
    return c(p.engine.throttle, float), c(p.engine.speed, float), c(p.engine.torque, float), c(p.gearbox.R, float)


# ------------------------------------------------------------------ numpy's scalar semantics
@njit
def fmax(a, b):
    """np.maximum for one pair: NaN propagates."""
    return a if (a >= b or a != a) else b


@njit
def fmin(a, b):
    """np.minimum for one pair: NaN propagates."""
    return a if (a <= b or a != a) else b


@njit
def fclip(a, lo, hi):
    """np.clip(a, lo, hi) for one value."""
    return fmin(fmax(a, lo), hi)


@njit
def last_le(grid, x):
    """np.searchsorted(grid, x, side='right') - 1 for one x (grid rising)."""
    lo, hi = 0, grid.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if x < grid[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo - 1


# ------------------------------------------------------------------ engine map (engine.py)
@njit
def speed_weights(ew, dspeed, speed):
    """EngineMap._speed_weights for one speed: (j, f)."""
    nw = ew.size
    w = fclip(speed, ew[0], ew[nw - 1])
    if dspeed > 0.0:
        j = min(int((w - ew[0]) / dspeed), nw - 2)
    else:
        j = min(max(last_le(ew, w), 0), nw - 2)
    f = (w - ew[j]) / (ew[j + 1] - ew[j])
    return j, f


@njit
def torque_at(eth, ew, etq, dspeed, throttle, speed):
    """EngineMap.torque_at for one point, N*m."""
    th = fclip(throttle, 0.0, 1.0)
    j, f = speed_weights(ew, dspeed, speed)
    i = min(last_le(eth, th), eth.size - 2)
    g = (th - eth[i]) / (eth[i + 1] - eth[i])
    lo = etq[i, j] + (etq[i, j + 1] - etq[i, j]) * f
    hi = etq[i + 1, j] + (etq[i + 1, j + 1] - etq[i + 1, j]) * f
    return lo + (hi - lo) * g


@njit
def throttle_for(eth, ew, etq, dspeed, torque, speed):
    """EngineMap.throttle_for for one point: the smallest throttle 0..1 that gives `torque`."""
    j, f = speed_weights(ew, dspeed, speed)
    nth = eth.size
    # the column of the map at this speed rises along throttle: the nodes below the demand are a prefix
    below = 0
    for k in range(nth):
        if etq[k, j] + (etq[k, j + 1] - etq[k, j]) * f < torque:
            below += 1
        else:
            break
    i = min(max(below - 1, 0), nth - 2)
    t0 = etq[i, j] + (etq[i, j + 1] - etq[i, j]) * f
    t1 = etq[i + 1, j] + (etq[i + 1, j + 1] - etq[i + 1, j]) * f
    span = t1 - t0
    g = (torque - t0) / span if span > 0.0 else 0.0
    th = eth[i] + fclip(g, 0.0, 1.0) * (eth[i + 1] - eth[i])
    c0 = etq[0, j] + (etq[0, j + 1] - etq[0, j]) * f
    c1 = etq[nth - 1, j] + (etq[nth - 1, j + 1] - etq[nth - 1, j]) * f
    if torque <= c0:
        return 0.0
    if torque >= c1:
        return 1.0
    return th


# ------------------------------------------------------------------ driveline (driveline.py)
@njit
def trig(grade):
    """(cos, sin) of the grade; exact 1, 0 on the level (as numpy)."""
    if grade == 0.0:
        return 1.0, 0.0
    return math.cos(grade), math.sin(grade)


@njit
def effective_mass(P, R, r, coupled):
    """driveline.effective_mass for one host, kg."""
    Rr = R * r
    return P.mass + ((P.i_e if coupled else 0.0) + P.i_t) / (Rr * Rr) + P.i_w / (r * r)


# e^(-x) for x >= 0 from +, -, * and / only, so that the numpy reference and the numba kernels agree bit for bit.
#
# numpy's `np.exp` (its SIMD loops) and libm's `exp` (which numba calls) differ in the last bit
# for about 5 % of arguments on an AVX-512 machine.  The plant's engine-lag step needs e^(-h q)
# of a state-dependent rate q, inside the substep loop, in both paths: a one-ulp difference there
# grows through the closed loop past the 1e-12 that tests/test_kernels.py allows between them.
#
# Method: scaling and squaring.  e^(-x) = (e^(-x/16))^16, and e^(-y) for y = x/16 from its [6/6]
# Padé approximant (Moler & Van Loan, "Nineteen dubious ways to compute the exponential of a
# matrix", SIAM Review 45(1), 2003, Sec. 3): e^(-y) ~ N(-y) / N(y) with
#
#     N(y) = 1 + y/2 + 5 y^2/44 + y^3/66 + y^4/792 + y^5/15840 + y^6/665280,
#
# whose truncation error is about 1.7e-13 y^13 (1e-20 at y = 0.25, i.e. x = 4); the rounding of
# the four squarings dominates: measured within 5e-15 relative for x <= 4 (the engine lag at the
# default 0.01 s substep has x <= 0.4) and 3e-12 up to x = 16 (tests/test_driveline.py, against
# math.exp).  The argument is clipped to [0, 50] (e^-50 ~ 2e-22).
def exp_neg(x):
    """e^(-x) for float or ndarray x (clipped to [0, 50]), identical in numpy and under numba."""
    y = np.minimum(np.maximum(x, 0.0), 50.0) * 0.0625
    y2 = y * y
    even = 1.0 + y2 * (5.0 / 44.0 + y2 * (1.0 / 792.0 + y2 * (1.0 / 665280.0)))
    odd = y * (0.5 + y2 * (1.0 / 66.0 + y2 * (1.0 / 15840.0)))
    e = (even - odd) / (even + odd)
    e = e * e
    e = e * e
    e = e * e
    return e * e


_exp_neg = njit(exp_neg)  # the same arithmetic, compiled; exp_neg itself is the numpy reference's


@njit
def tractive_force(P, t_e, R, r, coupled):
    """driveline.tractive_force for one host, N."""
    t = t_e if coupled else fmax(t_e, 0.0)
    return (P.eta * t if t >= 0.0 else t / P.eta) / (R * r)


@njit
def resistance(P, v, grade, flat):
    """driveline.resistance for one host, N."""
    cr = P.cr_flat if flat else P.cr
    c, s = trig(grade)
    return P.c_ad * v * v + cr * P.mass * P.g * c + P.mass * P.g * s


@njit(inline="always")
def _accel(v, tb, te, lagged, ew, etq, i, g, inv_rr, r, m_c, m_u, f_const, idle, eta, c_ad, dw, uniform):
    """The `accel` closure of DrivelinePlant.advance for one host: (dv/dt m/s^2, map torque N*m,
    engine speed rad/s) at (v, tb), the engine at `te` if `lagged`, else at the map.

    The hot loop: plain comparisons instead of fmax/fmin (1.5x faster).  They differ from
    numpy's only for a NaN speed, where the result is NaN either way (through C_ad v^2)."""
    nw = ew.size
    w_free = v * inv_rr
    coupled = w_free >= idle
    w_e = w_free if w_free > idle else idle  # the engine speed (the lag's rate uses it)
    w_last = ew[nw - 1]
    w_t = w_last if w_e > w_last else w_e  # the map's speed: np.clip(w_free, idle, w_last)
    if uniform:
        jf = (w_t - ew[0]) / dw
        j = int(jf)
        if j > nw - 2:
            j = nw - 2
        f = jf - j
    else:
        j = min(max(last_le(ew, w_t), 0), nw - 2)
        f = (w_t - ew[j]) / (ew[j + 1] - ew[j])
    t0 = etq[i, j] + (etq[i + 1, j] - etq[i, j]) * g  # the map's row at this throttle, node j
    t1 = etq[i, j + 1] + (etq[i + 1, j + 1] - etq[i, j + 1]) * g
    t_map = t0 + (t1 - t0) * f
    t_e = te if lagged else t_map
    t_tx = t_e if (coupled or t_e > 0.0) else 0.0  # a slipping converter passes no engine braking
    f_t = (eta * t_tx if t_tx >= 0.0 else t_tx / eta) * inv_rr
    a = (f_t - c_ad * v * v - f_const - tb / r) / (m_c if coupled else m_u)
    if v <= 0.0 and a < 0.0:
        a = 0.0
    return a, t_map, w_e


@njit
def throttle_row(eth, throttle):
    """(i, g): the throttle interval and weight of DrivelinePlant.advance (and of EngineMap.torque_at)."""
    th = fclip(throttle, 0.0, 1.0)
    i = min(last_le(eth, th), eth.size - 2)
    return i, (th - eth[i]) / (eth[i + 1] - eth[i])


@njit
def integrate(P, eth, ew, etq, R, v, brake, torque, gear, flat, throttle, brake_cmd, grade, n_sub):
    """The integration loop of DrivelinePlant.advance, in place on v, brake and (with an engine lag) torque.

    The constants of the step are computed per host first; then each substep runs over
    all hosts (hosts innermost, as the numpy code), so that the CPU overlaps the hosts'
    independent Heun stages instead of waiting on one host's chain of dependent ones."""
    n = v.size
    h = P.h
    nw = ew.size
    dw = (ew[nw - 1] - ew[0]) / (nw - 1)
    uniform = P.dspeed > 0.0
    idle, eta, c_ad, decay = P.idle, P.eta, P.c_ad, P.brake_decay
    row = np.empty(n, np.int64)
    c = np.empty((7, n))  # g, inv_rr, r, m_c, m_u, f_const, cmd
    for k in range(n):
        i, g = throttle_row(eth, throttle[k])
        fl = flat[k]
        Rk = R[gear[k]]
        r = P.r_flat if fl else P.r
        cr = P.cr_flat if fl else P.cr
        cs, sn = trig(grade[k])
        row[k] = i
        c[0, k] = g
        c[1, k] = 1.0 / (Rk * r)
        c[2, k] = r
        c[3, k] = effective_mass(P, Rk, r, True)
        c[4, k] = effective_mass(P, Rk, r, False)
        c[5, k] = cr * P.mass * P.g * cs + P.mass * P.g * sn
        c[6, k] = fclip(brake_cmd[k], 0.0, P.brake_max_flat if fl else P.brake_max)
    lagged = P.lag != 0
    k1, k2 = P.lag_k1, P.lag_k2
    for _ in range(n_sub):
        for k in range(n):
            i, g, inv_rr, r, m_c, m_u, f_const, cmd = row[k], c[0, k], c[1, k], c[2, k], c[3, k], c[4, k], c[5, k], c[6, k]
            vk, tb, te = v[k], brake[k], torque[k]
            a1, tm1, w1 = _accel(vk, tb, te, lagged, ew, etq, i, g, inv_rr, r, m_c, m_u, f_const, idle, eta, c_ad,
                                 dw, uniform)
            tb_next = cmd + (tb - cmd) * decay
            if cmd == 0.0 and tb_next < BRAKE_RELEASED:
                tb_next = 0.0
            q1 = 0.0
            te_p = te
            if lagged:
                q1 = w1 * (k1 + k2 * w1)  # 1/tau_m, EngineLag.rate
                te_p = tm1 + (te - tm1) * _exp_neg(h * q1)
            a2, tm2, w2 = _accel(fmax(vk + h * a1, 0.0), tb_next, te_p, lagged, ew, etq, i, g, inv_rr, r, m_c, m_u,
                                 f_const, idle, eta, c_ad, dw, uniform)
            v[k] = fmax(vk + 0.5 * h * (a1 + a2), 0.0)
            brake[k] = tb_next
            if lagged:
                q2 = w2 * (k1 + k2 * w2)
                tm = 0.5 * (tm1 + tm2)
                torque[k] = tm + (te - tm) * _exp_neg(h * (0.5 * (q1 + q2)))


@njit
def next_gear(P, R, v, throttle, gear, time_in_gear, flat):
    """driveline.select_gear for one host: the new 0-based gear."""
    if P.n_gears == 1:
        return gear
    w_free = v / (R[gear] * (P.r_flat if flat else P.r))
    ready = time_in_gear >= P.min_dwell
    up = ready and w_free > P.up0 + throttle * P.up_span and gear < P.n_gears - 1
    down = ready and w_free < P.down0 + throttle * P.down_span and gear > 0
    return gear + (1 if up else 0) - (1 if down else 0)


@njit
def shift_and_refresh(P, eth, ew, etq, R, v, gear, time_in_gear, engine_speed, engine_torque, flat, throttle,
                      duration):
    """The end of DrivelinePlant.advance, in place: the TCU's decision, then the engine state.

    With an engine lag, engine_torque is the lag's state: a downshift scales it by R_new / R_old
    while it is positive (the wheel torque stays continuous); without one it is the map's torque."""
    lagged = P.lag != 0
    for k in range(v.size):
        th = fclip(throttle[k], 0.0, 1.0)
        tig = time_in_gear[k] + duration
        old = gear[k]
        new = next_gear(P, R, v[k], th, old, tig, flat[k])
        if new != old:
            tig = 0.0
        time_in_gear[k] = tig
        gear[k] = new
        # driveline.acceleration's kinematics and torque_at
        w_e = fmax(v[k] / (R[new] * (P.r_flat if flat[k] else P.r)), P.idle)
        engine_speed[k] = w_e
        if lagged:
            if new < old and engine_torque[k] > 0.0:
                engine_torque[k] = engine_torque[k] * (R[new] / R[old])
        else:
            engine_torque[k] = torque_at(eth, ew, etq, P.dspeed, th, w_e)


@njit
def driveline_advance(par, eth, ew, etq, R, v, brake, gear, time_in_gear, engine_speed, engine_torque, flat,
                      throttle, brake_cmd, grade, n_sub, duration):
    """DrivelinePlant.advance for all hosts, in place (state arrays as DrivelinePlant's attributes); par: vehicle_record."""
    P = par[0]
    integrate(P, eth, ew, etq, R, v, brake, engine_torque, gear, flat, throttle, brake_cmd, grade, n_sub)
    shift_and_refresh(P, eth, ew, etq, R, v, gear, time_in_gear, engine_speed, engine_torque, flat, throttle,
                      duration)


# ------------------------------------------------------------------ lag plant (Eq. 12)
@njit
def lag_substeps(v, a, u, h, tau, e, n_sub):
    """LagPlant.advance for one host: (v, a) after n_sub exact substeps; e = exp(-h / tau)."""
    for _ in range(n_sub):
        v_next = v + u * h + (a - u) * tau * (1.0 - e)
        a = u + (a - u) * e
        if v_next <= 0.0:
            v = 0.0
            a = fmax(a, 0.0)
        else:
            v = v_next
    return v, a
