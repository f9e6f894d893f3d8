"""Lower-level controllers (paper Sec. 3.3): desired acceleration -> actuator commands.

`DrivelineLLC` inverts the nominal vehicle model:
* throttle (Eq. 17): the engine torque that gives a_des at the present speed and gear,
      T_e = (J_e / (R r)) a_des + C_ad R^3 r^3 w_e^2 + R (r R_x + r m g sin(theta)),
  written per unit force, T_e = (m_eff a_des + F_road) R r / eta, then the throttle
  from the inverse engine map;
* brake (Eq. 18, sign corrected: the road load *helps* braking, so it is subtracted),
      T_br = r (F_engine(T_e,act) - F_road - m_eff a_des),
  with T_e,act the engine's actual torque at zero throttle: the motoring torque, or, for an
  engine with a manifold lag, the mean over the coming step of its torque decaying from its
  present value towards the motoring torque.
* The engine lag (cosim.vehicle.params.EngineLag) is not inverted: the LLC commands the
  torque that gives a_des in steady state (through the throttle), and the engine delivers
  it with the manifold's lag (docs/model.md, Sec. 7).
* The brake's first-order lag (brake_time_constant) is inverted where the brake is being
  released: the command is the torque whose mean over the step is the one a_des needs (without
  it, the torque lingering above a falling command braked up to 0.02 m/s^2 beyond a_des = a_min
  when the converter unlocks near standstill, issue 9's `flat-llc-a_min` case).  Where it is
  being applied the lag is not inverted, as the engine lag: the mean then stays below the need.
* The throttle/brake boundary is the coast-down acceleration at the present speed and
  gear (throttle 0, no brake), with a hysteresis band so the pedals never chatter;
  a brake-throttle interlock keeps the throttle at 0 until the brake is released,
  so throttle and brake are never applied together.
* The model is the tyre the tyre-pressure sensor reports (`plant.flat`, the flag the EDACC
  gets in its Measurements): with a flat tyre, its rolling resistance (FlatTyre.rolling_factor
  x C_r) and its smaller rolling radius (radius_factor x r_eff: gear kinematics, effective
  mass, brake force per N*m) are inverted too.  Before (issue 9's `flat-llc-a_min`, found by the
  fuzz) the LLC inverted the nominal tyre, and in the Flat emergency at a_des = a_min = -4.9 m/s^2
  the flat tyre's extra drag and the 2 % more brake force per N*m gave -5.07 m/s^2.  The brake
  torque the flat car can transmit (brake_factor) is the plant's limit, not inverted: a command
  beyond it brakes less than asked, never more.

`LagLLC` is the pass-through for the lag plant (Eq. 12): u = a_des, or the coast-down
acceleration when the controller is not engaged.
"""

from __future__ import annotations

import numpy as np

from ..vehicle.driveline import (
    DrivelinePlant,
    LagPlant,
    effective_mass,
    kinematics,
    resistance,
    tractive_force,
)
from ..vehicle.params import VehicleParams


class DrivelineLLC:
    def __init__(self, vehicle: VehicleParams, n: int, band: float = 0.05):
        self.p = vehicle
        self.band = float(band)  # m/s^2, hysteresis half-width around the coast-down boundary
        self.braking = np.zeros(n, dtype=bool)

    def command(self, a_des, engaged, plant: DrivelinePlant, grade, dt: float = 0.0):
        """(throttle 0..1, brake torque command N*m) for each host, held over the next dt seconds.

        The model is inverted at the speed the car will have half-way through the step,
        v + a_des dt / 2, so that the held throttle gives a_des on average over the step
        (at the start-of-step speed a rising engine torque overshoots a_des slightly).
        """
        p = self.p
        want = np.where(engaged, a_des, 0.0)
        v = np.maximum(plant.v + 0.5 * dt * want, 0.0)
        flat = np.asarray(plant.flat, dtype=bool)  # the tyre-pressure sensor (the plant takes it before the LLC)
        R, r, _, w_e, coupled = kinematics(v, plant.gear, p, flat)
        m_eff = effective_mass(R, r, coupled, p)
        f_road = resistance(v, grade, p, flat)
        t_motoring = p.engine.motoring(w_e)
        f_motoring = tractive_force(t_motoring, R, r, coupled, p)
        a_coast = (f_motoring - f_road) / m_eff
        a_coast = np.where(v <= 0.0, np.maximum(a_coast, 0.0), a_coast)

        braking = np.where(want < a_coast - self.band, True, np.where(want > a_coast + self.band, False, self.braking))
        braking &= engaged
        self.braking = braking

        # throttle, Eq. 17
        f_need = m_eff * want + f_road
        eta = p.driveline_efficiency
        t_need = np.where(f_need >= 0.0, f_need / eta, f_need * eta) * R * r
        throttle = p.engine.throttle_for(t_need, w_e)
        # Lock-up within the step: the converter slips now but the mid-step speed is above
        # the launch speed, so the inversion above used the coupled model.  Held over the
        # slipping part of the step, that throttle over-accelerates the lighter, decoupled
        # car (m_eff without I_e/(R r)^2, 18 % less in 1st gear).  Invert the slipping
        # side too (engine at idle, positive torque only) and hold the smaller throttle, so
        # that neither side of the lock-up exceeds a_des.
        locking = coupled & (plant.v / (R * r) < p.engine.idle_speed)
        if locking.any():
            m_slip = effective_mass(R, r, False, p)
            f_slip = m_slip * want + f_road
            t_slip = np.where(f_slip >= 0.0, f_slip / eta, f_slip * eta) * R * r
            idle = np.full(v.shape, p.engine.idle_speed)
            throttle = np.where(locking, np.minimum(throttle, p.engine.throttle_for(t_slip, idle)), throttle)
        throttle = np.where(engaged & ~braking & (plant.brake <= 0.0), throttle, 0.0)

        # brake, Eq. 18 (corrected), with the engine's actual torque over the step
        f_act = f_motoring
        lag = p.engine_lag
        if lag is not None:
            q = w_e * (lag.k1 + lag.k2 * w_e)  # 1/tau_m, EngineLag.rate
            # mean of e^(-q t) over the step, (1 - e^-x)/x with x = q dt, from the [2/2] Pade form of e^-x:
            # 1/(1 + x/2 + x^2/12), within 0.1 % for x <= 1 (engine below ~4000 rpm) and 3 % at x = 3
            # (6000 rpm).  Only +, * and / so that this numpy path and the numba kernel agree bit for bit
            # (numpy's expm1 and libm's differ in the last bit for ~8 % of arguments).
            x = q * dt
            phi = 1.0 / (1.0 + x * (0.5 + x / 12.0))
            f_act = tractive_force(t_motoring + (plant.engine_torque - t_motoring) * phi, R, r, coupled, p)
        t_brake = r * (f_act - f_road - m_eff * want)
        # The brake's lag, releasing: the torque decays from its present value towards the command
        # (tau_b = brake_time_constant), so a command just below it brakes harder than asked over the
        # step.  Where the present torque is above the need, command the torque whose mean over the
        # step is the need (the plant's substeps exactly, brake_mean_weight).  Applying, the lag is
        # not inverted (that overshoots and oscillates): the mean stays below the need, braking less.
        n_sub = int(round(dt / plant.dt))
        if n_sub > 0:
            phi = brake_mean_weight(float(np.exp(-plant.dt / p.brake_time_constant)), n_sub)
            t_brake = np.where(t_brake < plant.brake, (t_brake - phi * plant.brake) / (1.0 - phi), t_brake)
        brake = np.where(braking, np.maximum(t_brake, 0.0), 0.0)
        return throttle, brake


def brake_mean_weight(decay: float, n_sub: int) -> float:
    """-: the weight phi of the present brake torque T0 in the mean torque over a step of n_sub
    plant substeps, mean = cmd + (T0 - cmd) phi, for the plant's brake lag (per substep
    T <- cmd + (T - cmd) decay, decay = exp(-h / tau_b)) and its Heun stages (the mean of T at both
    ends of each substep): phi = (1/n) sum_j (decay^j + decay^(j+1)) / 2.  A plain loop, written
    the same in cosim.control.llc_kernel, so both paths agree bit for bit."""
    w = 0.0
    d = 1.0
    for _ in range(n_sub):
        dn = d * decay
        w += 0.5 * (d + dn)
        d = dn
    return w / n_sub


class LagLLC:
    def __init__(self, vehicle: VehicleParams, n: int):
        self.p = vehicle

    def command(self, a_des, engaged, plant: LagPlant, grade):
        return np.where(engaged, a_des, plant.coast_input(grade))
