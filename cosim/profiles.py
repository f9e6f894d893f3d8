"""Scripted speed profiles for lead (and cut-in) vehicles, sampled once on the step grid.

Pure numpy.  Both worlds read the same samples, so the SUMO co-simulation and the
SUMO-free harness drive the lead identically.

* `Piecewise`: from time `at`, the speed moves towards `speed` at `accel` (a ramp at a
  stated acceleration, m/s^2); `accel = inf` is a step.  Stop-and-go is a piecewise
  profile with speed 0 phases.
* `Sine`: v(t) = mean + amplitude sin(2 pi f t), for string-stability tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Phase:
    at: float  # s, when the vehicle starts moving towards `speed`
    speed: float  # m/s, target speed
    accel: float = 1.0  # m/s^2, magnitude of the ramp (both directions); inf for a step


@dataclass(frozen=True)
class Piecewise:
    v0: float  # m/s, speed at t = 0
    phases: tuple[Phase, ...] = ()

    def __post_init__(self) -> None:
        ats = [p.at for p in self.phases]
        if ats != sorted(ats):
            raise ValueError("profile phases must be in time order")
        if self.v0 < 0 or any(p.speed < 0 or p.accel <= 0 for p in self.phases):
            raise ValueError("profile speeds must be >= 0 and ramps > 0")

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        """Speeds at t = 0, dt, ..., n_steps*dt (n_steps + 1 values)."""
        v = np.empty(n_steps + 1)
        cur = float(self.v0)
        target, rate = cur, np.inf
        phases = list(self.phases)
        for k in range(n_steps + 1):
            t = k * dt
            while phases and phases[0].at <= t + 1e-9:
                ph = phases.pop(0)
                target, rate = ph.speed, ph.accel
            if k > 0:
                step = rate * dt
                cur = target if abs(target - cur) <= step else cur + np.sign(target - cur) * step
            v[k] = cur
        return v


@dataclass(frozen=True)
class Sine:
    mean: float  # m/s
    amplitude: float  # m/s
    frequency: float  # Hz

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        t = np.arange(n_steps + 1) * dt
        return self.mean + self.amplitude * np.sin(2.0 * np.pi * self.frequency * t)


Profile = Piecewise | Sine
