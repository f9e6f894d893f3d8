"""SUMO-free harness: a string of hosts behind a scripted lead on one straight lane.

The hosts read their sensors through a cosim.sensors.SensorSuite (`radar`, `faults`; ideal
sensors by default here).  There is no human model: after a Fault the host coasts in Standby
(the `takeover` column stays False; the SUMO bridge hands it to SUMO's driver model).

It returns the same per-step columns as the SUMO co-simulation logs (cosim.layout), built
by the same code: the harness fills a `Snapshot` (cosim.sensing) from its own state, each
group gets its Measurements from it, and cosim.logrows assembles the rows.  It moves
vehicles exactly as SUMO does (its position update, ballistic or Euler, and
bumper-to-bumper gaps from front positions and lengths), so that a single host behind a
scripted lead gives the same speeds and gaps in both worlds.  A step is a fixed number of
numpy calls (per group, not per host).

    from cosim.harness import run_string
    df = run_string(n_hosts=8, lead=Piecewise(16.7, (Phase(50, 11.1, 1.0),)), duration=200)
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np

from .control.params import ControllerParams
from .events import HostEvent, HostFlags
from .hosts import HostBlock, build_groups, group_slices
from .logrows import Collect, LogRows, Motion
from .profiles import LeadProfile, Piecewise
from .road import SpeedZone, ZoneLimits
from .sensing import Labels, Others, Snapshot, measurements, sense
from .sensors import FaultSpec, RadarParams, SensorSuite
from .pages import small_pages
from .stepgc import paused_gc
from .timing import check_steps
from .vehicle.params import VehicleParams, paper_car, preset

Zone = SpeedZone  # start, end (m along the lane), speed (m/s): the zone type scenarios and networks use


@dataclass
class StringRun:
    """Options of a harness run (all SI).

    The string is `blocks` (front first) when given; otherwise one block of `n_hosts` hosts
    from `controller_name`, `controller`, `vehicle`, `plant`, `tau` and `v_set`."""

    lead: LeadProfile
    duration: float  # s
    n_hosts: int = 1
    vehicle: VehicleParams = field(default_factory=paper_car)
    controller: ControllerParams = field(default_factory=ControllerParams)
    controller_name: str = "edacc"
    plant: str = "driveline"  # "driveline" or "lag"
    tau: float = 0.5  # s, lag plant time constant
    dt: float = 0.1  # s, controller (and SUMO) step
    dt_plant: float = 0.01  # s, plant integration step
    v_set: float = 60 / 3.6  # m/s
    v0: float | None = None  # m/s, initial host speed (default: the lead's)
    gap0: float | None = None  # m, initial gaps (default: each follower's d_des at v0)
    lead_length: float = 5.0  # m
    base_limit: float = np.inf  # m/s, legal limit outside zones
    zones: tuple[Zone, ...] = ()
    events: tuple[HostEvent, ...] = ()
    step_method: str = "ballistic"  # SUMO's position update: "ballistic" or "euler"
    variant: str = "harness"
    progress: bool = False
    blocks: tuple[HostBlock, ...] | None = None  # a mixed string, front first
    start: str = "standby"  # "engaged": hosts in Cruise/Trail from the first step (cosim.hosts.build_groups)
    seed: int = 42  # the scenario seed: a cacc block's V2V loss draws (cosim.v2v), noise and dropout faults
    lead_v2v: bool = False  # the lead beacons its acceleration to a cacc host behind it (cosim.hosts.build_groups)
    # sensor models (cosim.sensors): the harness API reads ideal sensors unless told otherwise (a
    # scenario's default is the nominal radar)
    radar: RadarParams = field(default_factory=RadarParams.ideal)
    faults: tuple[FaultSpec, ...] = ()

    def string(self) -> tuple[HostBlock, ...]:
        if self.blocks is not None:
            return tuple(self.blocks)
        return (HostBlock(self.n_hosts, self.controller_name, self.vehicle, self.plant, self.tau,
                          self.controller, self.v_set),)


def _one(value, dtype=None) -> np.ndarray:
    return np.array([value], dtype=dtype)


@paused_gc  # the collector off over the step loop (cosim.stepgc)
@small_pages()  # no huge-page stalls in the log's arrays (cosim.pages)
def simulate(run: StringRun) -> dict[str, np.ndarray]:
    """Run the harness; returns the log as a dict of equal-length column arrays."""
    check_steps(run.dt, run.dt_plant)
    if run.step_method not in ("ballistic", "euler"):
        raise ValueError("step_method must be 'ballistic' or 'euler'")
    blocks = run.string()
    dt = run.dt
    n_steps = int(round(run.duration / dt))
    lead_v = run.lead.sample(dt, n_steps)
    v0 = float(lead_v[0] if run.v0 is None else run.v0)
    lead_accel = np.diff(lead_v) / dt if run.lead_v2v else None  # m/s^2 over each step: the lead's beacons
    groups = build_groups(blocks, v0, run.dt_plant, run.start, seed=run.seed, lead_accel=lead_accel)
    if not all(g.driven for g in groups):
        raise ValueError("the harness drives every host itself: SUMO-driven controllers need the SUMO bridge")
    slices = group_slices(groups)
    n = sum(b.count for b in blocks)
    counts = [b.count for b in blocks]
    length = np.repeat([(preset(b.vehicle) if isinstance(b.vehicle, str) else b.vehicle).length for b in blocks], counts)
    gap0 = np.repeat([run.gap0 if run.gap0 is not None else b.params.standstill_gap + b.params.time_headway * v0
                      for b in blocks], counts)
    radar = np.repeat([b.params.radar_range for b in blocks], counts)
    lengths = np.concatenate([[run.lead_length], length])
    # front-bumper positions: lead first, each host gap0 (its own) behind the one ahead
    x = np.zeros(n + 1)
    for i in range(1, n + 1):
        x[i] = x[i - 1] - lengths[i - 1] - gap0[i - 1]
    x -= x[-1]  # last host starts at 0
    x0 = x.copy()
    v = np.concatenate([[lead_v[0]], np.concatenate([g.v for g in groups])])
    flags = HostFlags(n, run.events)
    suite = SensorSuite.from_seed(n, dt, run.seed, run.radar, run.faults)
    names = np.array(["lead"] + [f"host{i}" for i in range(n)], dtype=object)
    limits = ZoneLimits(run.zones, run.base_limit)
    edge_h, lane_h = np.full(n, "lane", dtype=object), np.zeros(n, dtype=np.int64)
    lead_id, lead_role, lead_edge = _one("lead", object), _one("lead", object), _one("lane", object)
    nan1, none1, lane1 = _one(np.nan), _one("", object), _one(0, np.int64)
    grade = np.zeros(n)
    # the leader column as codes into the IDs (cosim.sensing.Labels), as the bridge hands it out: host i's
    # leader is names[i] (the lead, then the host ahead), "" when out of radar range; no per-step
    # object array of N strings (the sensor suite and the log translate codes through a table)
    words = names.tolist() + [""]
    ahead, no_leader = np.arange(n, dtype=np.intp), np.intp(n + 1)
    writer = Collect()
    log = LogRows(writer, variant=run.variant, host_ids=names[1:], string_pos=np.arange(n),
                  controllers=np.concatenate([np.full(g.n, g.label, dtype=object) for g in groups]),
                  v_set=np.concatenate([g.v_set for g in groups]), others_first=True,
                  chunk_rows=(n + 1) * max(n_steps, 1),  # one chunk: the whole log, nothing to join
                  codes=False)  # the log is returned as object arrays: no codes to turn back into strings
    motion = Motion(n, dt)
    no_override = np.zeros(n, dtype=bool)
    report = max(n_steps // 20, 1)

    for k in range(n_steps + 1):
        t = k * dt
        log.complete(*motion.advance(v[1:], v[:motion.tracked.size]))
        if k == n_steps:
            break
        flags.update(t)
        # sense
        gap_true = x[:-1] - lengths[:-1] - x[1:]
        seen = gap_true <= radar
        v_lim, nxt, dist = limits.at(x)
        # read-only, as the bridge's snapshot hands out its lane limits (cosim/sumo/sensing.py): numba
        # compiles a kernel once per argument type, so the runner's warm-up (this harness) then loads the
        # very kernel each worker calls, instead of each worker loading another one from the disk cache
        v_lim.flags.writeable = nxt.flags.writeable = False
        lead = Others(vehicle=lead_id, role=lead_role, v=v[:1], x=x[:1] - x0[:1], edge=lead_edge, lane=lane1,
                      gap=nan1, leader=none1, v_leader=nan1, v_limit=v_lim[:1])
        snap = Snapshot(t=t, v=v[1:], gap=np.where(seen, gap_true, np.inf), leader=Labels(np.where(seen, ahead, no_leader), words),
                        v_leader=np.where(seen, v[:-1], np.nan), v_limit=v_lim[1:], next_limit=nxt[1:],
                        next_limit_dist=dist[1:], grade=grade, flat=flags.flat.copy(), set=flags.set.copy(),
                        fault=flags.fault.copy(), x=x[1:] - x0[1:], edge=edge_h, lane=lane_h, others=lead)
        motion.track(lead)
        # control
        sensed = sense(suite, snap)  # what the sensors report; the log keeps the truth
        steps = [(sl, g.step(measurements(sensed, sl, g.v_set), dt)) for g, sl in zip(groups, slices)]
        log.record(snap, steps, no_override)
        v_next = np.concatenate([lead_v[k + 1:k + 2]] + [hs.v_next for _, hs in steps])
        # move, as SUMO does
        if run.step_method == "ballistic":
            x = x + 0.5 * (v + v_next) * dt
        else:
            x = x + v_next * dt
        v = v_next
        if run.progress and k % report == 0:
            print(f"\rharness {100 * k // n_steps:3d}%", end="", file=sys.stderr)
    log.close()
    if run.progress:
        print("\rharness 100%", file=sys.stderr)
    return writer.columns()


def run_string(**kw):
    """Run the harness and return the log as a pandas DataFrame (columns of cosim.layout)."""
    import pandas as pd

    return pd.DataFrame(simulate(StringRun(**kw)))


__all__ = ["StringRun", "Zone", "simulate", "run_string", "Piecewise"]
