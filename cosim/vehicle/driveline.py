"""Longitudinal vehicle and driveline dynamics (paper Sec. 2), as pure vectorised functions.

State and input layout (declared once; the log takes its names from here):

    x = [v, brake_torque]          shape (2, N): m/s, N*m (actual total brake torque)
    u = [throttle, brake_cmd, grade]  shape (3, N): 0..1, N*m, rad (positive uphill)
    p = DrivelineParams(vehicle, gear, flat): the discrete states enter as parameters

`rhs(t, x, u, p) -> dx` and `output(t, x, u, p)` follow python-control's `nlsys`
convention, so the driveline can be simulated, tested and linearised without SUMO.

Physics (see docs/model.md for every interpretation of the paper):
* locked torque converter, zero tyre slip: omega_e = v / (R r_eff), the paper's
  omega_w = R omega_e.  Below idle speed the converter slips: the engine stays at
  idle, passes its (non-negative) torque, and its inertia decouples.
* Eliminating the internal torques of Eq. 5-8 gives Eq. 16, which is, per unit
  vehicle mass,
      m_eff dv/dt = eta T_e / (R r) - C_ad v^2 - C_r m g cos(theta) - m g sin(theta) - T_br / r
      m_eff = J_e / (R r)^2 = m + (I_e + I_t) / (R r)^2 + I_w / r^2.
  With one gear and eta = 1 this is Eq. 16 exactly (a test checks it term by term).
  Eq. 6 (T_p = -6.1e-6 omega_e^2) is a fluid-coupling capacity law that contradicts
  "locked" and has the wrong sign; a locked converter is a rigid coupling, T_p = T_t.
* brakes: first-order lag, dT_br/dt = (T_cmd - T_br) / tau_b, with T_cmd limited to
  what the tyres transmit; below 5 N*m with no command the pads are off (T_br = 0).
* speed never goes negative: at standstill rolling resistance and brakes are
  reaction forces that hold the car.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import VehicleParams

STATES = ("v", "brake_torque")
INPUTS = ("throttle", "brake_cmd", "grade")
BRAKE_RELEASED = 5.0  # N*m, below this and with no command the brake counts as released (= 0.01 m/s^2)


@dataclass(frozen=True, eq=False)
class DrivelineParams:
    vehicle: VehicleParams
    gear: np.ndarray  # int, 0-based engaged gear per vehicle
    flat: np.ndarray  # bool, flat tyre per vehicle


def wheel_radius(p: VehicleParams, flat) -> np.ndarray:
    """Effective rolling radius, m, smaller with a flat tyre."""
    return np.where(flat, p.wheel_radius * p.flat.radius_factor, p.wheel_radius)


def resistance(v, grade, p: VehicleParams, flat) -> np.ndarray:
    """Road load, N: aerodynamic drag (Eq. 2, no wind) + rolling resistance (Eq. 4) + grade (F_g = m g sin theta)."""
    cr = np.where(flat, p.rolling_coefficient * p.flat.rolling_factor, p.rolling_coefficient)
    m, g = p.mass, p.gravity
    return p.c_ad * v * v + cr * m * g * np.cos(grade) + m * g * np.sin(grade)


def max_brake_torque(p: VehicleParams, flat) -> np.ndarray:
    """Usable total brake torque, N*m (lower with a flat tyre)."""
    return np.where(flat, p.max_brake_torque * p.flat.brake_factor, p.max_brake_torque)


def kinematics(v, gear, p: VehicleParams, flat):
    """(R, r, omega_free, omega_e, coupled) for the engaged gear."""
    R = p.gearbox.R[gear]
    r = wheel_radius(p, flat)
    w_free = v / (R * r)  # rad/s, engine speed if the converter is locked
    coupled = w_free >= p.engine.idle_speed
    w_e = np.maximum(w_free, p.engine.idle_speed)
    return R, r, w_free, w_e, coupled


def effective_mass(R, r, coupled, p: VehicleParams) -> np.ndarray:
    """m_eff = J_e / (R r)^2 (Eq. 16), kg; the engine inertia only while the converter is locked."""
    Rr2 = (R * r) ** 2
    return p.mass + (np.where(coupled, p.engine_inertia, 0.0) + p.transmission_inertia) / Rr2 + p.wheel_inertia / (r * r)


def tractive_force(engine_torque, R, r, coupled, p: VehicleParams) -> np.ndarray:
    """Force at the tyres from the engine, N.  A slipping converter passes no engine braking."""
    t = np.where(coupled, engine_torque, np.maximum(engine_torque, 0.0))
    eta = p.driveline_efficiency
    return np.where(t >= 0.0, eta * t, t / eta) / (R * r)


def acceleration(v, brake_torque, throttle, grade, gear, flat, p: VehicleParams):
    """dv/dt, m/s^2, plus the engine speed and torque it used."""
    R, r, _, w_e, coupled = kinematics(v, gear, p, flat)
    t_e = p.engine.torque_at(throttle, w_e)
    f = tractive_force(t_e, R, r, coupled, p) - resistance(v, grade, p, flat) - brake_torque / r
    a = f / effective_mass(R, r, coupled, p)
    # standstill: rolling resistance and brakes hold the car rather than push it backwards
    a = np.where(v <= 0.0, np.maximum(a, 0.0), a)
    return a, w_e, t_e


def coast_acceleration(v, grade, gear, flat, p: VehicleParams) -> np.ndarray:
    """Acceleration with throttle 0 and brakes off, m/s^2 (the LLC's throttle/brake boundary)."""
    z = np.zeros_like(np.asarray(v, float))
    return acceleration(v, z, z, grade, gear, flat, p)[0]


def rhs(t, x, u, p: DrivelineParams) -> np.ndarray:
    """dx/dt for x = [v, brake_torque], u = [throttle, brake_cmd, grade] (nlsys convention)."""
    v, tb = x
    throttle, brake_cmd, grade = u
    a, _, _ = acceleration(v, tb, throttle, grade, p.gear, p.flat, p.vehicle)
    cmd = np.clip(brake_cmd, 0.0, max_brake_torque(p.vehicle, p.flat))
    return np.stack([a, (cmd - tb) / p.vehicle.brake_time_constant])


def output(t, x, u, p: DrivelineParams) -> dict[str, np.ndarray]:
    """Outputs: acceleration (m/s^2), engine speed (rad/s), engine torque (N*m)."""
    v, tb = x
    throttle, _, grade = u
    a, w_e, t_e = acceleration(v, tb, throttle, grade, p.gear, p.flat, p.vehicle)
    return {"a": a, "engine_speed": w_e, "engine_torque": t_e}


def select_gear(v, throttle, gear, time_in_gear, p: VehicleParams, flat):
    """Automatic shift schedule with hysteresis and minimum dwell: the new 0-based gear per vehicle."""
    gb = p.gearbox
    if gb.n_gears == 1:
        return gear
    _, _, w_free, _, _ = kinematics(v, gear, p, flat)
    ready = time_in_gear >= gb.min_dwell
    up = ready & (w_free > gb.upshift_at(throttle)) & (gear < gb.n_gears - 1)
    down = ready & (w_free < gb.downshift_at(throttle)) & (gear > 0)
    return gear + up.astype(gear.dtype) - down.astype(gear.dtype)


def initial_gear(v, p: VehicleParams) -> np.ndarray:
    """0-based: the highest gear whose engine speed at speed v is above the half-throttle downshift speed."""
    v = np.atleast_1d(np.asarray(v, float))
    gb = p.gearbox
    if gb.n_gears == 1:
        return np.zeros(v.size, dtype=np.int64)
    w = v[:, None] / (gb.R[None, :] * p.wheel_radius)  # (N, gears)
    ok = w >= max(float(gb.downshift_at(0.5)), p.engine.idle_speed)
    highest_ok = gb.n_gears - 1 - np.argmax(ok[:, ::-1], axis=1)
    return np.where(ok.any(axis=1), highest_ok, 0).astype(np.int64)


class DrivelinePlant:
    """N vehicles of one preset, integrated at their own substep (structure of arrays).

    `advance(throttle, brake_cmd, grade, duration)` holds the inputs over `duration`
    (the controller step) and integrates `duration / dt` substeps: Heun's method for
    the speed, the exact exponential for the brake lag.  The gearbox controller
    decides once per call (a TCU sampling at the controller rate), after integrating.
    The hot loop is `acceleration()` specialised to inputs held over the step; a test
    checks it against `rhs()`.
    """

    kind = "driveline"

    def __init__(self, params: VehicleParams, v0, dt: float = 0.01):
        self.p = params
        self.v = np.array(v0, dtype=float).ravel()
        self.n = self.v.size
        self.dt = float(dt)
        self.brake = np.zeros(self.n)
        self.flat = np.zeros(self.n, dtype=bool)
        self.gear = initial_gear(self.v, params)
        self.time_in_gear = np.full(self.n, params.gearbox.min_dwell)
        self.engine_speed = np.zeros(self.n)
        self.engine_torque = np.zeros(self.n)
        self._rows = np.arange(self.n)
        self._refresh(np.zeros(self.n), np.zeros(self.n))

    def _refresh(self, throttle, grade) -> None:
        _, w_e, t_e = acceleration(self.v, self.brake, throttle, grade, self.gear, self.flat, self.p)
        self.engine_speed, self.engine_torque = w_e, t_e

    def set_speed(self, v) -> None:
        """The world overrode the speed (e.g. a SUMO safety backstop): take it as the new state."""
        self.v = np.maximum(np.asarray(v, float), 0.0)

    def advance(self, throttle, brake_cmd, grade, duration: float) -> None:
        n_sub = int(round(duration / self.dt))
        h = self.dt
        p, eng = self.p, self.p.engine
        rows = self._rows
        throttle = np.clip(np.asarray(throttle, float), 0.0, 1.0)
        # --- constants over the step --------------------------------------------------
        # torque along the speed grid at this throttle, shape (n, n_speed)
        i = np.minimum(np.searchsorted(eng.throttle, throttle, side="right") - 1, eng.throttle.size - 2)
        g = (throttle - eng.throttle[i]) / (eng.throttle[i + 1] - eng.throttle[i])
        tq_row = eng.torque[i] + (eng.torque[i + 1] - eng.torque[i]) * g[:, None]
        w0, w_last, nw = eng.speed[0], eng.speed[-1], eng.speed.size
        dw = (w_last - w0) / (nw - 1)
        uniform = eng._dspeed > 0.0
        R, r, _, _, _ = kinematics(self.v, self.gear, p, self.flat)
        inv_rr = 1.0 / (R * r)
        idle = eng.idle_speed
        eta = p.driveline_efficiency
        m_c = effective_mass(R, r, True, p)
        m_u = effective_mass(R, r, False, p)
        cr = np.where(self.flat, p.rolling_coefficient * p.flat.rolling_factor, p.rolling_coefficient)
        f_const = cr * p.mass * p.gravity * np.cos(grade) + p.mass * p.gravity * np.sin(grade)
        c_ad = p.c_ad
        cmd = np.clip(brake_cmd, 0.0, max_brake_torque(p, self.flat))
        decay = np.exp(-h / p.brake_time_constant)

        def accel(v, tb):
            w_free = v * inv_rr
            coupled = w_free >= idle
            w_e = np.clip(w_free, idle, w_last)
            if uniform:
                jf = (w_e - w0) / dw
                j = np.minimum(jf.astype(np.intp), nw - 2)
                f = jf - j
            else:
                j = np.clip(np.searchsorted(eng.speed, w_e, side="right") - 1, 0, nw - 2)
                f = (w_e - eng.speed[j]) / (eng.speed[j + 1] - eng.speed[j])
            t0 = tq_row[rows, j]
            t_e = t0 + (tq_row[rows, j + 1] - t0) * f
            t_tx = np.where(coupled, t_e, np.maximum(t_e, 0.0))
            f_t = np.where(t_tx >= 0.0, eta * t_tx, t_tx / eta) * inv_rr
            a = (f_t - c_ad * v * v - f_const - tb / r) / np.where(coupled, m_c, m_u)
            return np.where(v <= 0.0, np.maximum(a, 0.0), a)

        v, tb = self.v, self.brake
        for _ in range(n_sub):
            a1 = accel(v, tb)
            tb_next = cmd + (tb - cmd) * decay
            tb_next = np.where((cmd == 0.0) & (tb_next < BRAKE_RELEASED), 0.0, tb_next)
            a2 = accel(np.maximum(v + h * a1, 0.0), tb_next)
            v = np.maximum(v + 0.5 * h * (a1 + a2), 0.0)
            tb = tb_next
        self.v, self.brake = v, tb
        self.time_in_gear = self.time_in_gear + duration
        new_gear = select_gear(v, throttle, self.gear, self.time_in_gear, p, self.flat)
        self.time_in_gear = np.where(new_gear != self.gear, 0.0, self.time_in_gear)
        self.gear = new_gear
        self._refresh(throttle, grade)


class LagPlant:
    """The paper's design model, Eq. 12: a first-order lag tau from desired to actual acceleration.

    x = [v, a]; da/dt = (u - a) / tau.  Integrated exactly for inputs held over each
    substep.  Speed never goes negative.  Coasting (no command) uses the road load of
    the vehicle's parameters as its input.
    """

    kind = "lag"

    def __init__(self, params: VehicleParams, v0, dt: float = 0.01, tau: float = 0.5):
        self.p = params
        self.v = np.array(v0, dtype=float).ravel()
        self.n = self.v.size
        self.a = np.zeros(self.n)
        self.dt = float(dt)
        self.tau = float(tau)  # s, paper Sec. 3.2: 0.5 s
        self.flat = np.zeros(self.n, dtype=bool)
        self.gear = np.full(self.n, -1, dtype=np.int64)  # logged as 0: no gearbox
        self.brake = np.zeros(self.n)
        self.engine_speed = np.full(self.n, np.nan)
        self.engine_torque = np.full(self.n, np.nan)

    def set_speed(self, v) -> None:
        self.v = np.maximum(np.asarray(v, float), 0.0)

    def coast_input(self, grade) -> np.ndarray:
        return -resistance(self.v, grade, self.p, self.flat) / self.p.mass

    def advance(self, u, grade, duration: float) -> None:
        n_sub = int(round(duration / self.dt))
        h, tau = self.dt, self.tau
        e = np.exp(-h / tau)
        v, a = self.v, self.a
        for _ in range(n_sub):
            v_next = v + u * h + (a - u) * tau * (1.0 - e)
            a = u + (a - u) * e
            stopped = v_next <= 0.0
            v = np.where(stopped, 0.0, v_next)
            a = np.where(stopped, np.maximum(a, 0.0), a)
        self.v, self.a = v, a
