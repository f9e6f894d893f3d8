"""Plants behind the `Plant` interface: a vehicle model paired with its lower-level controller.

* `DrivelineVehicle`: the full driveline (cosim.vehicle.driveline.DrivelinePlant)
  driven by the model-inverting LLC (cosim.control.lower.DrivelineLLC), paper Sec. 2-3.3.
* `LagVehicle`: the paper's design model, Eq. 12 (a first-order lag tau from a_des to
  a), driven by the pass-through LagLLC.

The actuator columns are taken at the start of the step (brake torque, engine speed,
gear) and the throttle is the one held over the step, as the log documents.
"""

from __future__ import annotations

import numpy as np

from ..kinds import PLANT_KINDS, PLANTS
from ..vehicle.driveline import DrivelinePlant, LagPlant
from ..vehicle.jit import as_flags, as_floats, use_compiled
from ..vehicle.params import VehicleParams
from .base import Actuation
from .lower import DrivelineLLC, LagLLC


class _ModelPlant:
    """What both plants share: the vehicle model in `self.model`, its speed, and the actuator
    columns taken at the start of a step (the log's convention)."""

    model: DrivelinePlant | LagPlant

    @property
    def v(self) -> np.ndarray:
        return self.model.v

    def set_speed(self, v) -> None:
        self.model.set_speed(v)

    def _start_of_step(self, flat) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(brake torque, engine speed, 1-based gear) at the start of the step, after taking `flat`."""
        plant = self.model
        plant.flat = np.asarray(flat, dtype=bool)
        return plant.brake.copy(), plant.engine_speed.copy(), plant.gear + 1


class DrivelineVehicle(_ModelPlant):
    """N vehicles of one preset on the full driveline, integrated at dt_plant (s).

    `compiled`: one numba kernel call per step (cosim/control/llc_kernel.py: LLC, plant
    substeps, gearbox, for every host) or the numpy reference (DrivelineLLC.command, then
    DrivelinePlant.advance); None: the default of cosim.vehicle.jit.  Both use the state
    arrays of `model` and `llc`; the kernel updates them in place (except the speed, which
    is a new array every step), so they must stay C-contiguous arrays of length n of their
    dtype (float64; gear int64; flat, braking bool), as the constructors make them.  With the
    vehicle's engine lag (the default), `model.engine_torque` is a state of the plant (the
    actual engine torque, docs/model.md Sec. 3.6), read by the LLC's Eq. 18."""

    kind = "driveline"
    actuator_lag = 0.0  # s, d_min's extra lag: none beyond ControllerParams.reaction_time (its brake lag)

    def __init__(self, vehicle: VehicleParams, v0, *, dt_plant: float = 0.01, compiled: bool | None = None):
        self.vehicle = vehicle
        self.model = DrivelinePlant(vehicle, v0, dt=dt_plant)
        self.n = self.model.n
        self.llc = DrivelineLLC(vehicle, self.n)
        self.compiled = use_compiled(compiled)
        if self.compiled:
            from . import llc_kernel
            from ..vehicle import kernels

            self._kernel = llc_kernel.driveline_actuate
            self._rec = kernels.vehicle_record(vehicle, dt_plant)
            self._arrays = kernels.engine_arrays(vehicle)

    def actuate(self, a_des, engaged, grade, flat, dt: float) -> Actuation:
        if self.compiled:
            return self._actuate_compiled(a_des, engaged, grade, flat, dt)
        plant = self.model
        brake_now, w_now, gear_now = self._start_of_step(flat)
        throttle, brake_cmd = self.llc.command(a_des, engaged, plant, grade, dt)
        plant.advance(throttle, brake_cmd, grade, dt)
        return Actuation(throttle, brake_now, w_now, gear_now, plant.v.copy())

    def _actuate_compiled(self, a_des, engaged, grade, flat, dt: float) -> Actuation:
        plant, n = self.model, self.n
        out = np.empty((5, n))  # v_next, throttle, brake_now, w_now, v (the new state: not v_next's memory)
        gear_now = np.empty(n, np.int64)
        eth, ew, etq, R = self._arrays
        self._kernel(self._rec, eth, ew, etq, R, self.llc.band, as_floats(a_des, n), as_flags(engaged, n),
                     as_floats(grade, n), as_flags(flat, n), float(dt), int(round(dt / plant.dt)),
                     plant.v, plant.brake, plant.gear, plant.time_in_gear, plant.engine_speed, plant.engine_torque,
                     plant.flat, self.llc.braking, out[4], out[1], out[2], out[3], gear_now)
        out[0] = out[4]
        plant.v = out[4]
        return Actuation(out[1], out[2], out[3], gear_now, out[0])


class LagVehicle(_ModelPlant):
    """N vehicles on the paper's design model (Eq. 12), time constant tau (s, paper Sec. 3.2: 0.5).

    `compiled` as for DrivelineVehicle (kernel: cosim/control/llc_kernel.py, lag_actuate)."""

    kind = "lag"

    def __init__(self, vehicle: VehicleParams, v0, *, dt_plant: float = 0.01, tau: float = 0.5,
                 compiled: bool | None = None):
        self.vehicle = vehicle
        self.model = LagPlant(vehicle, v0, dt=dt_plant, tau=tau)
        self.n = self.model.n
        self.llc = LagLLC(vehicle, self.n)
        self.compiled = use_compiled(compiled)
        if self.compiled:
            from . import llc_kernel
            from ..vehicle import kernels

            self._kernel = llc_kernel.lag_actuate
            self._rec = kernels.vehicle_record(vehicle, dt_plant)
            self._e = np.exp(-self.model.dt / self.model.tau)  # as LagPlant.advance computes it

    @property
    def actuator_lag(self) -> float:
        return PLANT_KINDS["lag"].lag_for(self.model.tau)  # s: the time constant tau (Eq. 12; cosim.kinds)

    def actuate(self, a_des, engaged, grade, flat, dt: float) -> Actuation:
        if self.compiled:
            return self._actuate_compiled(a_des, engaged, grade, flat, dt)
        plant = self.model
        brake_now, w_now, gear_now = self._start_of_step(flat)
        u = self.llc.command(a_des, engaged, plant, grade)
        plant.advance(u, grade, dt)
        return Actuation(np.full(self.n, np.nan), brake_now, w_now, gear_now, plant.v.copy())

    def _actuate_compiled(self, a_des, engaged, grade, flat, dt: float) -> Actuation:
        plant, n = self.model, self.n
        out = np.empty((5, n))  # v_next, throttle, brake_now, w_now, v (the new state)
        m = plant
        self._kernel(self._rec, as_floats(a_des, n), as_flags(engaged, n), as_floats(grade, n), as_flags(flat, n),
                     int(round(dt / m.dt)), m.dt, m.tau, self._e, m.v, m.a, m.flat, out[4])
        out[0] = out[4]
        out[1] = np.nan
        out[2] = m.brake
        out[3] = m.engine_speed
        plant.v = out[4]
        return Actuation(out[1], out[2], out[3], m.gear + 1, out[0])


PLANT_TYPES: dict[str, type] = {"driveline": DrivelineVehicle, "lag": LagVehicle}  # one for each of PLANTS


def make_plant(kind: str, vehicle: VehicleParams, v0, *, dt_plant: float = 0.01, tau: float = 0.5,
               compiled: bool | None = None):
    """The plant named `kind` (a key of PLANT_TYPES) for hosts starting at speeds v0 (m/s).

    `tau` (s) is the lag plant's time constant; the driveline ignores it.  `compiled`: see
    DrivelineVehicle (None: numba kernels where available)."""
    try:
        cls = PLANT_TYPES[kind]
    except KeyError:
        raise ValueError(f"plant must be one of {PLANTS}, not {kind!r}") from None
    kw = {"tau": tau} if cls is LagVehicle else {}
    return cls(vehicle, v0, dt_plant=dt_plant, compiled=compiled, **kw)
