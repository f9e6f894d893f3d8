"""numba kernels of the lower-level controllers and of one plant step (LLC + vehicle, fused).

`llc_host` is DrivelineLLC.command (cosim/control/lower.py) for one host, written
operation by operation in the same order; `driveline_actuate` is
DrivelineVehicle.actuate (cosim/control/plants.py) for all hosts in one call: for each
host the LLC, the 10 plant substeps, the gearbox and the engine state, with no numpy
call in between.  `lag_actuate` is LagVehicle.actuate.  The plant parts are the
kernels of cosim/vehicle/kernels.py.

State arrays are updated in place, except the speed: the new speeds are written to
`v_new`, so that the arrays a caller holds from earlier steps never change.
"""

from __future__ import annotations

import numpy as np

from ..vehicle.jit import njit, source_salt
from ..vehicle.kernels import (
    effective_mass,
    fmax,
    fmin,
    integrate,
    lag_substeps,
    resistance,
    shift_and_refresh,
    throttle_for,
    torque_at,
    tractive_force,
)


@njit(cache=False)  # compiled into the salted kernels below
def llc_host(P, eth, ew, etq, R, band, a_des, engaged, v_plant, brake_plant, torque_plant, gear, grade, flat,
             braking_prev, dt):
    """DrivelineLLC.command for one host: (throttle 0..1, brake command N*m, braking).

    `flat`: the tyre-pressure sensor's flag; the LLC inverts the model with that tyre."""
    want = a_des if engaged else 0.0
    v = fmax(v_plant + 0.5 * dt * want, 0.0)
    Rk = R[gear]
    r = P.r_flat if flat else P.r  # the tyre the tyre-pressure sensor reports
    idle = P.idle
    w_free = v / (Rk * r)
    coupled = w_free >= idle
    w_e = fmax(w_free, idle)
    m_eff = effective_mass(P, Rk, r, coupled)
    f_road = resistance(P, v, grade, flat)
    t_motoring = torque_at(eth, ew, etq, P.dspeed, 0.0, w_e)
    f_motoring = tractive_force(P, t_motoring, Rk, r, coupled)
    a_coast = (f_motoring - f_road) / m_eff
    if v <= 0.0:
        a_coast = fmax(a_coast, 0.0)

    if want < a_coast - band:
        braking = True
    elif want > a_coast + band:
        braking = False
    else:
        braking = braking_prev
    braking = braking and engaged

    eta = P.eta
    f_need = m_eff * want + f_road
    t_need = (f_need / eta if f_need >= 0.0 else f_need * eta) * Rk * r
    throttle = throttle_for(eth, ew, etq, P.dspeed, t_need, w_e)
    if coupled and v_plant / (Rk * r) < idle:  # lock-up within the step: bound by the slipping side too
        m_slip = effective_mass(P, Rk, r, False)
        f_slip = m_slip * want + f_road
        t_slip = (f_slip / eta if f_slip >= 0.0 else f_slip * eta) * Rk * r
        throttle = fmin(throttle, throttle_for(eth, ew, etq, P.dspeed, t_slip, idle))
    if not (engaged and not braking and brake_plant <= 0.0):
        throttle = 0.0

    f_act = f_motoring
    if P.lag != 0:  # the engine's actual torque, mean over the step of its decay towards motoring
        q = w_e * (P.lag_k1 + P.lag_k2 * w_e)
        x = q * dt
        phi = 1.0 / (1.0 + x * (0.5 + x / 12.0))  # as cosim.control.lower: [2/2] Pade, bitwise the numpy path's
        f_act = tractive_force(P, t_motoring + (torque_plant - t_motoring) * phi, Rk, r, coupled)
    t_brake = r * (f_act - f_road - m_eff * want)
    n_sub = int(round(dt / P.h))
    if n_sub > 0 and t_brake < brake_plant:  # releasing: the mean torque over the step is the need
        phi = brake_mean_weight(P.brake_decay, n_sub)
        t_brake = (t_brake - phi * brake_plant) / (1.0 - phi)
    brake = fmax(t_brake, 0.0) if braking else 0.0
    return throttle, brake, braking


@njit(cache=False)  # compiled into llc_host
def brake_mean_weight(decay, n_sub):
    """cosim.control.lower.brake_mean_weight, operation by operation."""
    w = 0.0
    d = 1.0
    for _ in range(n_sub):
        dn = d * decay
        w += 0.5 * (d + dn)
        d = dn
    return w / n_sub


def _kernels(salt: str):
    # Every entry point refers to `salt`, the hash of the modules whose kernels it calls, so
    # that numba's cache recompiles it when those change (see cosim.vehicle.jit.source_salt).

    @njit
    def llc_command(par, eth, ew, etq, R, band, a_des, engaged, v, brake, torque, gear, grade, flat, braking, dt,
                    throttle, brake_cmd):
        """DrivelineLLC.command for all hosts: fills throttle and brake_cmd, updates braking in place.
        flat: the plant's (sensed) flat-tyre flags."""
        salt  # noqa: B018
        P = par[0]
        for k in range(v.size):
            throttle[k], brake_cmd[k], braking[k] = llc_host(P, eth, ew, etq, R, band, a_des[k], engaged[k], v[k],
                                                             brake[k], torque[k], gear[k], grade[k], flat[k],
                                                             braking[k], dt)

    @njit
    def driveline_actuate(par, eth, ew, etq, R, band, a_des, engaged, grade, flat_in, dt, n_sub,
                          v, brake, gear, time_in_gear, engine_speed, engine_torque, flat, braking,
                          v_new, throttle, brake_now, w_now, gear_now):
        """DrivelineVehicle.actuate for all hosts: LLC, n_sub plant substeps, gearbox, engine state.

        Reads v, writes the new speeds to v_new; updates the other state arrays in place;
        fills the actuator columns (throttle held over the step; brake torque, engine speed
        and 1-based gear at the start of the step).  par: cosim.vehicle.kernels.vehicle_record."""
        salt  # noqa: B018
        P = par[0]
        cmd = np.empty(v.size)
        for k in range(v.size):
            flat[k] = flat_in[k]
            brake_now[k] = brake[k]
            w_now[k] = engine_speed[k]
            gear_now[k] = gear[k] + 1
            throttle[k], cmd[k], braking[k] = llc_host(P, eth, ew, etq, R, band, a_des[k], engaged[k], v[k], brake[k],
                                                       engine_torque[k], gear[k], grade[k], flat[k], braking[k], dt)
            v_new[k] = v[k]
        integrate(P, eth, ew, etq, R, v_new, brake, engine_torque, gear, flat, throttle, cmd, grade, n_sub)
        shift_and_refresh(P, eth, ew, etq, R, v_new, gear, time_in_gear, engine_speed, engine_torque, flat, throttle,
                          dt)

    @njit
    def lag_actuate(par, a_des, engaged, grade, flat_in, n_sub, h, tau, e, v, a, flat, v_new):
        """LagVehicle.actuate for all hosts: LagLLC (a_des, or the coast input) and n_sub exact substeps."""
        salt  # noqa: B018
        P = par[0]
        for k in range(v.size):
            flat[k] = flat_in[k]
            u = a_des[k] if engaged[k] else -resistance(P, v[k], grade[k], flat[k]) / P.mass
            v_new[k], a[k] = lag_substeps(v[k], a[k], u, h, tau, e, n_sub)

    return llc_command, driveline_actuate, lag_actuate


llc_command, driveline_actuate, lag_actuate = _kernels(source_salt("cosim.vehicle.kernels", "cosim.vehicle.jit"))
