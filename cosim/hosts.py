"""A group of host vehicles: upper controller + lower controller + plant, stepped together.

Pure numpy.  Both worlds use it: the SUMO bridge and the SUMO-free harness.  A group
shares one vehicle preset, one controller parameter set and one plant kind; a string
with mixed vehicles or controllers is several groups (a loop over groups, never over
vehicles).

Timing of one controller step of length dt, starting at t:
  sense at t -> EDACC (mode, a_des) -> LLC (throttle, brake) -> plant integrates
  [t, t+dt] in dt/dt_plant substeps -> the world is told the speed at t+dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .control.edacc import EDACC, Decision, Measurements
from .control.lower import DrivelineLLC, LagLLC
from .control.modes import LABEL_ARRAY
from .control.params import ControllerParams
from .vehicle.driveline import DrivelinePlant, LagPlant
from .vehicle.params import VehicleParams

PLANTS = ("driveline", "lag")


def check_steps(dt: float, dt_plant: float) -> int:
    """The number of plant substeps per controller step; ValueError unless dt_plant divides dt."""
    if dt <= 0 or dt_plant <= 0:
        raise ValueError("steps must be positive")
    k = round(dt / dt_plant)
    if k < 1 or abs(k * dt_plant - dt) > 1e-9 * dt:
        raise ValueError(f"the plant step {dt_plant} s must divide the controller step {dt} s exactly")
    return k


@dataclass
class HostStep:
    """What one step produced for the group (arrays of length n), the log's host columns."""

    decision: Decision
    throttle: np.ndarray  # 0..1, held over the step
    brake_torque: np.ndarray  # N*m, actual at the start of the step
    engine_speed: np.ndarray  # rad/s, at the start of the step
    gear: np.ndarray  # 1-based (0 for the lag plant)
    v_next: np.ndarray  # m/s, speed at t + dt


class HostGroup:
    def __init__(self, vehicle: VehicleParams, controller: ControllerParams, v0, *, plant: str = "driveline",
                 dt_plant: float = 0.01, tau: float = 0.5):
        if plant not in PLANTS:
            raise ValueError(f"plant must be one of {PLANTS}, not {plant!r}")
        v0 = np.atleast_1d(np.asarray(v0, float))
        self.n = v0.size
        self.vehicle = vehicle
        self.controller = controller
        self.ulc = EDACC(controller, self.n)
        if plant == "driveline":
            self.plant = DrivelinePlant(vehicle, v0, dt=dt_plant)
            self.llc = DrivelineLLC(vehicle, self.n)
        else:
            self.plant = LagPlant(vehicle, v0, dt=dt_plant, tau=tau)
            self.llc = LagLLC(vehicle, self.n)

    @property
    def v(self) -> np.ndarray:
        return self.plant.v

    def step(self, m: Measurements, dt: float) -> HostStep:
        plant = self.plant
        plant.flat = m.flat.astype(bool)
        decision = self.ulc.step(m, dt)
        brake_now = plant.brake.copy()
        w_now = plant.engine_speed.copy()
        gear_now = plant.gear + 1
        if isinstance(plant, DrivelinePlant):
            throttle, brake_cmd = self.llc.command(decision.a_des, decision.engaged, plant, m.grade, dt)
            plant.advance(throttle, brake_cmd, m.grade, dt)
        else:
            u = self.llc.command(decision.a_des, decision.engaged, plant, m.grade)
            plant.advance(u, m.grade, dt)
            throttle = np.full(self.n, np.nan)
        return HostStep(decision, throttle, brake_now, w_now, gear_now, plant.v.copy())


def host_columns(hs: HostStep, controller: str) -> dict[str, np.ndarray]:
    """The host-only log columns of one step."""
    d = hs.decision
    n = d.mode.size
    return {
        "controller": np.full(n, controller, dtype=object),
        "state": np.asarray(LABEL_ARRAY, dtype=object)[d.mode],
        "a_des": d.a_des,
        "throttle": hs.throttle,
        "brake_torque": hs.brake_torque,
        "engine_speed": hs.engine_speed,
        "gear": hs.gear,
        "d_des": d.d_des,
        "d_min": d.d_min,
        "d_max": d.d_max,
    }
