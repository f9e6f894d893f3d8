"""Engine map T_e(throttle, omega_e) as a 2-D lookup table, and its exact monotone inverse.

The paper (Sec. 2.2) obtains the net engine torque "through a look up table ... as a
function of throttle opening percentage and engine rotational speed" but publishes no
table.  cosim builds its tables from published curves (see `build_map` and
docs/model.md):

* full-load torque: the textbook polynomial of a spark-ignition engine's full-load
  power, P(w) = P_max [ w/w_p + (w/w_p)^2 - (w/w_p)^3 ]  (Genta & Morello, *The
  Automotive Chassis*, vol. 2, eq. 20.3; also Gillespie, *Fundamentals of Vehicle
  Dynamics*, ch. 2), with a fuel cut that fades it into the motoring curve between
  0.95 w_max and w_max;
* motoring (drag) torque: the normalised drag-power curve of the TU Graz PHEMlight
  model of an average Euro-4 gasoline passenger car, `PC_G_EU4.PHEMLight.veh`,
  which ships with SUMO (`$SUMO_HOME/data/emissions/PHEMlight/`);
* part load: torque proportional to the pedal between motoring and full load, the
  torque-demand pedal map of drive-by-wire engine controllers.

Any measured map can be used instead: `EngineMap(throttle, speed, torque, ...)`
accepts any table whose torque rises with throttle at every speed.

Interpolation is bilinear.  For a fixed speed the forward map is piecewise linear in
throttle with nodes at the table's throttle points, so `throttle_for` inverts it
exactly (to round-off) wherever the torque is strictly increasing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class EngineMap:
    """A static engine map on a rectangular grid.

    throttle: (n_th,) throttle opening, 0..1, strictly increasing, first 0 and last 1
    speed:    (n_w,)  engine speed, rad/s, strictly increasing
    torque:   (n_th, n_w) net engine torque, N*m; non-decreasing along throttle
    idle_speed: rad/s, lowest engine speed (the converter slips below it)
    max_speed:  rad/s, fuel cut-off speed
    source:   where the numbers come from
    """

    throttle: np.ndarray
    speed: np.ndarray
    torque: np.ndarray
    idle_speed: float  # rad/s
    max_speed: float  # rad/s
    source: str
    _dspeed: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        th = np.asarray(self.throttle, dtype=float)
        w = np.asarray(self.speed, dtype=float)
        tq = np.asarray(self.torque, dtype=float)
        if th.ndim != 1 or w.ndim != 1 or tq.shape != (th.size, w.size):
            raise ValueError(f"engine map: torque must have shape (throttle, speed) = {(th.size, w.size)}, got {tq.shape}")
        if th[0] != 0.0 or th[-1] != 1.0 or np.any(np.diff(th) <= 0):
            raise ValueError("engine map: throttle points must rise strictly from 0 to 1")
        if np.any(np.diff(w) <= 0):
            raise ValueError("engine map: speed points must rise strictly")
        if np.any(np.diff(tq, axis=0) < 0):
            raise ValueError("engine map: torque must not fall as throttle rises (the inverse map needs it)")
        object.__setattr__(self, "throttle", th)
        object.__setattr__(self, "speed", w)
        object.__setattr__(self, "torque", tq)
        object.__setattr__(self, "_dspeed", float(w[1] - w[0]) if np.allclose(np.diff(w), w[1] - w[0]) else 0.0)

    # -- interpolation along speed, shared by both directions ---------------------------
    def _speed_weights(self, speed: np.ndarray):
        w = np.clip(np.asarray(speed, dtype=float), self.speed[0], self.speed[-1])
        if self._dspeed > 0.0:
            j = np.minimum(((w - self.speed[0]) / self._dspeed).astype(np.intp), self.speed.size - 2)
        else:
            j = np.clip(np.searchsorted(self.speed, w, side="right") - 1, 0, self.speed.size - 2)
        f = (w - self.speed[j]) / (self.speed[j + 1] - self.speed[j])
        return j, f

    def column(self, speed: np.ndarray) -> np.ndarray:
        """Torque at every throttle point for each speed: shape (n, n_th)."""
        j, f = self._speed_weights(speed)
        t0 = self.torque[:, j]
        t1 = self.torque[:, j + 1]
        return (t0 + (t1 - t0) * f).T

    def torque_at(self, throttle, speed) -> np.ndarray:
        """Net engine torque, N*m, for throttle 0..1 and engine speed in rad/s (arrays broadcast)."""
        throttle, speed = np.broadcast_arrays(np.asarray(throttle, float), np.asarray(speed, float))
        shape = throttle.shape
        th = np.clip(throttle.ravel(), 0.0, 1.0)
        j, f = self._speed_weights(speed.ravel())
        i = np.minimum(np.searchsorted(self.throttle, th, side="right") - 1, self.throttle.size - 2)
        g = (th - self.throttle[i]) / (self.throttle[i + 1] - self.throttle[i])
        tq = self.torque
        lo = tq[i, j] + (tq[i, j + 1] - tq[i, j]) * f
        hi = tq[i + 1, j] + (tq[i + 1, j + 1] - tq[i + 1, j]) * f
        return (lo + (hi - lo) * g).reshape(shape)

    def throttle_for(self, torque, speed) -> np.ndarray:
        """Inverse map: the smallest throttle 0..1 that gives `torque` at `speed`.

        Torque below the motoring curve gives 0, above full load gives 1.
        """
        torque, speed = np.broadcast_arrays(np.asarray(torque, float), np.asarray(speed, float))
        shape = torque.shape
        tq = torque.ravel()
        col = self.column(speed.ravel())  # (n, n_th), non-decreasing along axis 1
        # index of the last throttle node whose torque is below the demand
        i = np.clip((col < tq[:, None]).sum(axis=1) - 1, 0, self.throttle.size - 2)
        rows = np.arange(tq.size)
        t0 = col[rows, i]
        t1 = col[rows, i + 1]
        span = t1 - t0
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.where(span > 0.0, (tq - t0) / span, 0.0)
        th = self.throttle[i] + np.clip(g, 0.0, 1.0) * (self.throttle[i + 1] - self.throttle[i])
        th = np.where(tq <= col[:, 0], 0.0, np.where(tq >= col[:, -1], 1.0, th))
        return th.reshape(shape)

    def full_load(self, speed) -> np.ndarray:
        """Full-throttle torque, N*m."""
        return self.torque_at(np.ones_like(np.asarray(speed, float)), speed)

    def motoring(self, speed) -> np.ndarray:
        """Zero-throttle (drag) torque, N*m (negative)."""
        return self.torque_at(np.zeros_like(np.asarray(speed, float)), speed)


# PHEMlight PC_G_EU4 motoring curve: normalised speed (n - n_idle)/(n_rated - n_idle) against
# drag power / rated power.  Source: $SUMO_HOME/data/emissions/PHEMlight/PC_G_EU4.PHEMLight.veh
# (TU Graz, shipped with SUMO 1.28, EPL-2.0).
PHEM_DRAG_N_NORM = (0.0, 0.071, 0.128, 0.186, 0.244, 0.302, 0.419, 0.535, 0.651, 0.768, 0.884, 1.0, 1.117, 1.233, 1.349)
PHEM_DRAG_P_NORM = (-0.012, -0.017, -0.022, -0.026, -0.03, -0.034, -0.043, -0.052, -0.06, -0.069, -0.078, -0.086,
                    -0.095, -0.103, -0.112)


def build_map(
    *,
    rated_power: float,  # W, maximum full-load power
    rated_speed: float,  # rad/s, speed of maximum power
    idle_speed: float,  # rad/s
    max_speed: float,  # rad/s, fuel cut-off
    n_throttle: int = 21,
    n_speed: int = 81,
    source: str,
) -> EngineMap:
    """Tabulate an SI engine map from the textbook full-load curve and the PHEMlight drag curve."""
    w = np.linspace(0.0, 1.1 * max_speed, n_speed)
    x = w / rated_speed
    t_full = rated_power / rated_speed * (1.0 + x - x * x)  # N*m, P/w of the Genta polynomial
    n_norm = (w - idle_speed) / (rated_speed - idle_speed)
    p_drag = np.interp(n_norm, PHEM_DRAG_N_NORM, PHEM_DRAG_P_NORM) * rated_power
    # drag torque = drag power / speed; below idle hold the idle value (the engine never runs there)
    t_drag = p_drag / np.maximum(w, idle_speed)
    # fuel cut: full load fades linearly into motoring between 0.95 and 1.0 max_speed
    fade = np.clip((max_speed - w) / (0.05 * max_speed), 0.0, 1.0)
    t_full = t_drag + fade * np.maximum(t_full - t_drag, 0.0)
    th = np.linspace(0.0, 1.0, n_throttle)
    torque = t_drag[None, :] + th[:, None] * (t_full - t_drag)[None, :]
    return EngineMap(th, w, torque, idle_speed=idle_speed, max_speed=max_speed, source=source)
