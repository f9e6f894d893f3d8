"""Timed host events: flat tyre, Fault on/off, SET on/off.  Pure Python/numpy, used by both worlds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KINDS = ("flat", "fault", "set")


@dataclass(frozen=True)
class HostEvent:
    t: float  # s
    kind: str  # "flat" | "fault" | "set"
    value: bool  # the flag's new value
    host: int | None = None  # string position (0 = first host); None = every host

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"event kind must be one of {KINDS}, not {self.kind!r}")


class HostFlags:
    """The flags of N hosts, updated by events as time passes."""

    def __init__(self, n: int, events: tuple[HostEvent, ...] = ()):
        self.flat = np.zeros(n, dtype=bool)
        self.fault = np.zeros(n, dtype=bool)
        self.set = np.ones(n, dtype=bool)
        self._pending = sorted(events, key=lambda e: e.t)

    def update(self, t: float) -> None:
        while self._pending and self._pending[0].t <= t + 1e-9:
            ev = self._pending.pop(0)
            arr = getattr(self, ev.kind)
            if ev.host is None:
                arr[:] = ev.value
            elif 0 <= ev.host < arr.size:
                arr[ev.host] = ev.value
            else:
                raise ValueError(f"event at t={ev.t}: host {ev.host} does not exist")
