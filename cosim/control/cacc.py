"""Predecessor-following CACC of Ploeg et al., with an ACC fallback when V2V goes quiet (beyond the paper).

Pure numpy, vectorised over the N hosts of a group; it mirrors `EDACC.step(m, dt) -> Decision`
with the V2V input added: `CACC.step(m, dt, rx) -> CACCDecision`.

The law (Ploeg, Scheepers, van Nunen, van de Wouw, Nijmeijer, "Design and experimental
evaluation of cooperative adaptive cruise control", IEEE ITSC 2011; Ploeg, Shukla, van de Wouw,
Nijmeijer, "Controller synthesis for string stability of vehicle platoons", IEEE T-ITS 15(2),
2014).  Constant-time-gap spacing policy d_des = d0 + h v, spacing error e = gap - d_des, and
the dynamic controller

    du/dt = (-u + k_p e + k_d de/dt + u_pred(t - theta)) / h,    de/dt = v_l - v - h a,

whose state u is the desired acceleration a_des, u_pred the predecessor's desired acceleration
received over V2V (latency theta), and a the host's acceleration.  In Laplace terms
u = (K e + D u_pred) / H with K = k_p + k_d s, H = h s + 1, D = exp(-theta s): the spacing
policy's H is inverted in the controller, so that without delay Gamma(s) = 1 / H(s) and any
h > 0 is string stable (Ploeg 2014; cosim.analysis.transfer.cacc_continuous).

Gains: k_p = 0.2 1/s^2 and k_d = 0.7 1/s, Ploeg et al. 2011 (the brief's source; chosen there for
their vehicles' lag tau = 0.1 s).  On cosim's lag plant (tau = 0.5 s) the host's loop
tau s^3 + s^2 + k_d s + k_p is still stable (Routh: k_d > tau k_p).

Discrete equivalent (dt, the controller step).  Over a step the input r = k_p e + k_d de/dt +
u_pred is held at its value at t_k, and the filter is integrated exactly:
    u_k = B u_{k-1} + (1 - B) r_k,   B = exp(-dt / h),
and u_k is the command held over [t_k, t_k + dt].  The host's acceleration a is its measured
speed differenced, (v_k - v_{k-1}) / dt (unless `a_meas` is passed).  u_pred is the last beacon
received (cosim.v2v), at least one step old.  The exact transfer function of this loop is
cosim.analysis.transfer.cacc_discrete.

Degradation (Ploeg et al., "Graceful degradation of cooperative adaptive cruise control", IEEE
T-ITS 16(1), 2015, dCACC idea, simplified).  A host whose last beacon is older than `timeout`
(or that never received one, once it has been engaged for `timeout`: a grace period at
engagement) is *degraded*: it drops the
feed-forward (u_pred = 0), i.e. becomes the ACC of the same controller (Ploeg 2011's ACC), and
optionally moves to a larger time gap `degraded_time_headway` (the effective h moves towards its
target at `headway_rate`, so d_des does not jump).  It recovers as soon as a fresh-enough
beacon is held again.  `CACCDecision.degraded`, `.went_degraded` and `.recovered` are per host,
for event logging.  The filter state u is continuous across both switches.

Beyond Ploeg, so that it can run in traffic (cosim's additions, documented in docs/strings.md):
* no leader within radar range: cruise at k_v (v_ref - v) (not below -comfort_decel), through
  the same filter; with a leader the law is min(r_follow, that cruise term), never faster than
  v_ref (the EDACC's Trail cap);
* a safety brake: when the gap falls below d_min, a_des = min(u, -(v^2 - v_l^2) / (2 room), 0)
  (the EDACC's Brake law) bypasses the filter;
* a_des is clipped to [a_min, a_max] = [-4.9, 2.45] m/s^2 (paper Sec. 3.1) and the filter state
  is the clipped value (no windup);
* SET off or Fault: not engaged (a_des = NaN, mode OFF or Standby), filter reset to 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..v2v import Received
from .edacc import Decision, Measurements
from .modes import Mode
from .params import CACCParams


@dataclass
class CACCDecision(Decision):
    """The EDACC's Decision plus the V2V state of each host."""

    degraded: np.ndarray  # bool: following without a fresh beacon (ACC fallback)
    went_degraded: np.ndarray  # bool: degraded at this step, not at the previous one (event)
    recovered: np.ndarray  # bool: not degraded at this step, degraded at the previous one (event)
    a_ff: np.ndarray  # m/s^2, the feed-forward used (0 when degraded or without a leader)
    time_headway: np.ndarray  # s, the effective h

    @property
    def v2v_degraded(self) -> np.ndarray:
        """The log's `v2v_degraded` column (cosim.layout)."""
        return self.degraded


class CACC:
    """Ploeg's CACC for N hosts sharing one CACCParams."""

    def __init__(self, params: CACCParams, n: int):
        self.p = params
        self.n = int(n)
        self.u = np.zeros(self.n)  # m/s^2, filter state (the last a_des; 0 when not engaged)
        self.v_prev = np.full(self.n, np.nan)  # m/s, speed at the previous step
        self.h = np.full(self.n, params.time_headway)  # s, effective time gap
        self.degraded = np.zeros(self.n, bool)
        self.engaged_time = np.zeros(self.n)  # s, since the host engaged (the first timeout is a grace period)

    def engage(self) -> None:
        """Start engaged (cosim.hosts.HostGroup.engage): a no-op, the CACC has no Standby dwell;
        it is engaged whenever SET is on and there is no Fault, from the first step."""

    def distances(self, v, v_leader, h):
        p = self.p
        vl = np.where(np.isnan(v_leader), v, v_leader)
        closing2 = np.maximum(v * v - vl * vl, 0.0)
        d_des = p.standstill_gap + h * v
        d_min = p.min_gap_floor + p.reaction_time * v + closing2 / (2.0 * p.max_decel)
        return d_des, d_min

    def step(self, m: Measurements, dt: float, rx: Received, a_meas: np.ndarray | None = None) -> CACCDecision:
        p, n = self.p, self.n
        v = m.v
        engaged = m.set.astype(bool) & ~m.fault.astype(bool)
        has = np.isfinite(m.gap) & (m.gap <= p.radar_range)
        gap = np.where(has, m.gap, np.inf)
        vl = np.where(has, m.v_leader, np.nan)

        # degraded: engaged for longer than the timeout and no beacon younger than it (leader or not)
        self.engaged_time = np.where(engaged, self.engaged_time + dt, 0.0)
        degraded = engaged & (self.engaged_time > p.timeout + 1e-9) & ~(rx.age <= p.timeout + 1e-9)
        went = degraded & ~self.degraded
        back = engaged & ~degraded & self.degraded
        h_degraded = p.time_headway if p.degraded_time_headway is None else p.degraded_time_headway
        h_target = np.where(degraded, h_degraded, p.time_headway)
        step_h = p.headway_rate * dt
        h = np.clip(h_target, self.h - step_h, self.h + step_h)

        d_des, d_min = self.distances(v, vl, h)
        if a_meas is None:
            a_meas = np.where(np.isnan(self.v_prev), 0.0, (v - self.v_prev) / dt)
        v_ref = np.minimum(m.v_set, m.v_limit)
        a_ff = np.where(has & ~degraded, np.nan_to_num(rx.value), 0.0)
        with np.errstate(invalid="ignore"):
            r_follow = p.kp * (gap - d_des) + p.kd * (vl - v - h * a_meas) + a_ff
            r_speed = np.maximum(p.speed_gain * (v_ref - v), -p.comfort_decel)
            r = np.where(has, np.minimum(r_follow, r_speed), r_speed)
        beta = np.exp(-dt / h)
        u = beta * self.u + (1.0 - beta) * r

        # safety brake (the EDACC's Brake law), bypassing the filter
        too_close = has & (gap < d_min)
        room = np.maximum(gap - 0.5 * p.min_gap_floor, 0.5)
        with np.errstate(invalid="ignore"):
            a_kin = -np.maximum(v * v - vl * vl, 0.0) / (2.0 * room)
        u = np.where(too_close, np.minimum(np.minimum(u, np.nan_to_num(a_kin)), 0.0), u)
        u = np.clip(u, p.a_min, p.a_max)

        mode = np.where(too_close, Mode.BRAKE, np.where(has, Mode.TRAIL, Mode.CRUISE)).astype(np.int8)
        mode = np.where(engaged, mode, np.where(m.set.astype(bool), Mode.STANDBY, Mode.OFF)).astype(np.int8)
        a_des = np.where(engaged, u, np.nan)
        self.u = np.where(engaged, u, 0.0)
        self.v_prev = v.copy()
        self.h = np.where(engaged, h, p.time_headway)
        self.degraded = degraded
        d_max = np.full(n, p.radar_range)
        return CACCDecision(mode=mode, a_des=a_des, engaged=engaged, v_ref=v_ref, d_des=d_des, d_min=d_min,
                            d_max=d_max, degraded=degraded.copy(), went_degraded=went, recovered=back,
                            a_ff=a_ff, time_headway=h.copy())
