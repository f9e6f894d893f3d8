"""The driver's takeover after a fault: who drives each host.  Pure numpy, used by both worlds.

When a host drops from an Active state to Standby because of a Fault (paper Table 2,
"Active -> Standby: Fault = 1"), the controller commands nothing and the car coasts.  After a
reaction time the driver takes the car over: in the SUMO bridge, SUMO's car-following model
drives it (setSpeed -1; cosim.sumo.bridge), until the controller is engaged again, which needs
the driver to press SET again (cosim.control.plausibility).  The SUMO-free harness has no
human model: there the host keeps coasting in Standby and its `takeover` column stays False
(docs/controller.md, "Takeover").

Reaction time: 1.25 s, the perception-brake time of drivers to an unexpected but common signal
in Green (2000), "How long does it take to stop? Methodological analysis of driver
perception-brake times", Transportation Human Factors 2(3):195-216 (about 0.75 s when fully
expected, 1.25 s unexpected, 1.5 s surprised).  Takeovers from automation that the driver
does not expect take longer (Eriksson & Stanton 2017, Human Factors 59(4): median about 3 s in
non-critical handovers); set `[driver] reaction_time` for such studies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

REACTION_TIME = 1.25  # s, Green (2000), unexpected signal (see the module doc)


@dataclass(frozen=True)
class TakeoverParams:
    enabled: bool = True  # False: the host coasts in Standby after a fault (no driver takes over)
    reaction_time: float = REACTION_TIME  # s

    def __post_init__(self) -> None:
        if not (isinstance(self.reaction_time, (int, float)) and math.isfinite(self.reaction_time)
                and self.reaction_time >= 0):
            raise ValueError(f"TakeoverParams: reaction_time = {self.reaction_time!r} must be a finite number >= 0 s")


class Takeover:
    """Which of n hosts the driver drives.  Call `update(t, fault, engaged)` once per step, after the
    controllers (arrays of length n: the Fault flag each saw, and whether it commands the car)."""

    def __init__(self, n: int, params: TakeoverParams = TakeoverParams()):
        self.p = params
        self.human = np.zeros(n, bool)  # the driver drives (from the step after the reaction time)
        self._was_engaged = np.zeros(n, bool)
        self._since = np.full(n, np.nan)  # s, when the host dropped to Standby by a fault (NaN: it did not)
        # False while no host is driven by the driver or waiting out its reaction time: then a step
        # without any Fault changes nothing but the engaged flags (the fast path of `update`)
        self.busy = False
        self._none = np.zeros(n, bool)
        self._none.flags.writeable = False

    def update(self, t: float, fault: np.ndarray, engaged: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(taken, released): bool arrays of the hosts the driver takes over / hands back at this step
        (read-only: nobody, when nothing changes)."""
        fault, engaged = np.asarray(fault, bool), np.asarray(engaged, bool)
        if not self.p.enabled:
            return self._none, self._none
        if not self.busy and not np.count_nonzero(fault):  # the full rules below would change only this
            self._was_engaged = engaged.copy()
            return self._none, self._none
        dropped = self._was_engaged & ~engaged & fault
        self._since = np.where(dropped, t, self._since)
        self._was_engaged = engaged.copy()
        # back under the controller (SET pressed again, the system Active): the driver lets go
        released = self.human & engaged
        self._since = np.where(engaged, np.nan, self._since)
        due = ~self.human & ~engaged & (t - self._since >= self.p.reaction_time - 1e-9)
        self.human = (self.human & ~released) | due
        self._since = np.where(due, np.nan, self._since)
        self.busy = bool(self.human.any() or not np.isnan(self._since).all())
        return due, released
