"""A simulated V2V channel: each host receives its predecessor's beacons, late or not at all.

Pure numpy, vectorised over the N links of a group (link i: host i's predecessor -> host i).
It carries one number per beacon, the predecessor's desired acceleration (what Ploeg's CACC
feeds forward), and returns per host the last value received and its age.

Model (per link, independent):
* beacons every `beacon_period` (a whole number of controller steps);
* each beacon is lost with probability `loss` (Bernoulli, independent draws);
* a beacon that gets through arrives `delay` seconds after it was sent; it can be used at the
  first controller step t_j >= t_send + delay with j >= k_send + 1, because the hosts of a group
  decide simultaneously: a beacon holding the predecessor's a_des of step k is never usable at
  step k itself.  The latency in steps is therefore max(1, ceil(delay / dt)), so 0 and 0.1 s
  are the same at dt = 0.1 s (:func:`delay_steps_for`);
* packets arrive in order (the delay is constant).

Random draws come from a numpy Generator.  :meth:`V2VChannel.from_seed` derives it from the
scenario seed through a SeedSequence with its own spawn key (V2V_STREAM), so the channel's
draws neither disturb nor depend on other random streams of the same scenario.  Same seed,
same losses.

Calling order within controller step k (t_k = k dt):
    rx = channel.receive(k)            # what has arrived by t_k
    decision = cacc.step(m, dt, rx)    # uses rx.value where rx.age <= timeout
    channel.send(k, a_des_of_each_hosts_predecessor)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

V2V_STREAM = 0x56325620  # spawn key of the channel's random stream ("V2V ")


def delay_steps_for(delay: float, dt: float) -> int:
    """Steps from a beacon's send step to the first step that can use it: max(1, ceil(delay / dt))."""
    if not (isinstance(delay, (int, float)) and math.isfinite(delay) and delay >= 0):
        raise ValueError(f"delay = {delay!r} must be a finite number >= 0 s")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r} must be a positive number of seconds")
    return max(1, int(math.ceil(delay / dt - 1e-9)))


@dataclass(frozen=True)
class ChannelParams:
    beacon_period: float = 0.1  # s: 10 Hz, the highest rate of ETSI cooperative awareness messages
    # (EN 302 637-2: 1-10 Hz) and the rate of the IEEE 802.11p beacons in Ploeg et al. 2011
    delay: float = 0.1  # s, latency from sending to reception (the study: 0.1 s)
    loss: float = 0.0  # -, probability that a beacon is lost, independently per beacon

    def __post_init__(self) -> None:
        for name in ("beacon_period", "delay", "loss"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val)):
                raise ValueError(f"ChannelParams: {name} = {val!r} must be a finite number")
        if self.beacon_period <= 0:
            raise ValueError(f"ChannelParams: beacon_period = {self.beacon_period!r} must be > 0 s")
        if self.delay < 0:
            raise ValueError(f"ChannelParams: delay = {self.delay!r} must be >= 0 s")
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"ChannelParams: loss = {self.loss!r} must be in [0, 1]")


@dataclass
class Received:
    """What each host holds at step k (arrays of length N)."""

    value: np.ndarray  # the last predecessor value received (m/s^2 for a_des); NaN before the first
    age: np.ndarray  # s, t_k - its send time; inf before the first
    fresh: np.ndarray  # bool, a beacon arrived at this step

    @classmethod
    def nothing(cls, n: int) -> "Received":
        """No channel at all (every host degraded): for a CACC behind a vehicle without V2V."""
        return cls(np.full(n, np.nan), np.full(n, np.inf), np.zeros(n, bool))


class V2VChannel:
    """N independent predecessor -> host links with one ChannelParams."""

    def __init__(self, params: ChannelParams, n: int, dt: float, rng: np.random.Generator):
        self.p = params
        self.n = int(n)
        self.dt = float(dt)
        self.rng = rng
        self.delay_steps = delay_steps_for(params.delay, dt)
        beacon = params.beacon_period / dt
        self.beacon_steps = int(round(beacon))
        if self.beacon_steps < 1 or abs(beacon - self.beacon_steps) > 1e-9 * max(beacon, 1.0):
            raise ValueError(f"ChannelParams: beacon_period = {params.beacon_period!r} s must be a whole number "
                             f"of controller steps ({dt!r} s)")
        d = self.delay_steps
        self._val = np.full((d, self.n), np.nan)  # in flight, slot k % d: sent at step k
        self._ok = np.zeros((d, self.n), bool)
        self._sent = np.full(d, -1, dtype=np.int64)
        self.value = np.full(self.n, np.nan)
        self.sent_step = np.full(self.n, -1, dtype=np.int64)
        self.sent_count = 0  # beacons sent, all links
        self.lost_count = 0  # of which lost

    @classmethod
    def from_seed(cls, params: ChannelParams, n: int, dt: float, seed: int, stream: int = 0) -> "V2VChannel":
        """A channel whose loss draws come from the scenario seed's own V2V stream; `stream`
        (e.g. the host block's index) tells the channels of one scenario apart.  Stream 0 is the
        stream of earlier versions (spawn key (V2V_STREAM,))."""
        key = (V2V_STREAM,) if stream == 0 else (V2V_STREAM, int(stream))
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=key))
        return cls(params, n, dt, rng)

    def receive(self, k: int) -> Received:
        """Deliver the beacons that have arrived by step k; return what every host holds."""
        slot = k % self.delay_steps
        fresh = np.zeros(self.n, bool)
        if self._sent[slot] == k - self.delay_steps:
            fresh = self._ok[slot].copy()
            self.value = np.where(fresh, self._val[slot], self.value)
            self.sent_step = np.where(fresh, self._sent[slot], self.sent_step)
        age = np.where(self.sent_step >= 0, (k - self.sent_step) * self.dt, np.inf)
        return Received(self.value.copy(), age, fresh)

    def forget(self, links) -> None:
        """Links whose sender has changed (bool per link): their beacons in flight and the value held
        are the old sender's, so they are dropped; the host holds nothing until the new sender's
        first beacon arrives (a CAM names its station: a receiver does not take one car's beacon
        for another's)."""
        links = np.asarray(links, bool)
        if links.any():
            self._ok[:, links] = False
            self.value[links] = np.nan
            self.sent_step[links] = -1

    def send(self, k: int, values, present=None) -> None:
        """Each link's sender beacons its value of step k (array of length N), if step k is a beacon step.

        `present` (bool per link, default all): links whose sender sends nothing at this step (no
        V2V radio, or not engaged); their loss draws are still made, so that the other links'
        draws do not depend on it."""
        values = np.broadcast_to(np.asarray(values, float), (self.n,))
        slot = k % self.delay_steps
        self._sent[slot] = k
        self._val[slot] = values
        if k % self.beacon_steps == 0:
            through = self.rng.random(self.n) >= self.p.loss
            sending = np.ones(self.n, bool) if present is None else np.asarray(present, bool)
            through = through & sending
            self._ok[slot] = through
            self.sent_count += int(sending.sum())
            self.lost_count += int(sending.sum() - through.sum())
        else:
            self._ok[slot] = False
