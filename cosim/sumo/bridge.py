"""The SUMO bridge: one variant of a scenario, stepped in a SumoSession (cosim.sumo.session).

`CoSimulation` runs the string of a variant: a list of host groups (cosim.hosts), one per
block of consecutive string positions, front first.  Groups that cosim drives get their
speed commanded; groups that SUMO drives (sumo-acc) are only observed and logged.  Each
step, in this order:
1. sense: cosim.sumo.sensing reads SUMO once into a `Snapshot` (cosim.sensing): radar
   (leader ID, true bumper gap = getLeader gap + host minGap, leader speed, within the
   radar range; plus getNeighbors for a car entering the lane before its centre crosses),
   GPS (the lane's limit, and the next limit change ahead via getBestLanes +
   getDrivingDistance), slope, tyre pressure;
2. control: each cosim-driven group gets its Measurements from the snapshot and steps its
   controller and plant (one call per group);
3. actuate: setSpeed(v(t+dt)) of each driven host, with speedMode 0 (or 65 as a backstop,
   whose interventions are counted as overrides);
4. log: on logged steps (log_every), cosim.logrows writes the rows into preallocated
   column buffers and hands them to the writer in chunks.
Scripted actors (lead, cut-ins) get setSpeed with speedMode 0 too: the lead every step (its
profile), a cut-in once, when SUMO has inserted it (its speed is constant, and at speedMode 0 a
setSpeed holds until setSpeed -1); the cut-ins are looked at only at the steps where one of them
may act.  SUMO is stepped through `session.calls` (the `_libsumo` functions: libsumo's
simulationStep wrapper only adds a loop over step listeners, and cosim registers none).
A host that reaches the end of its route leaves SUMO (its arrived list): from the next step it is
parked (cosim.sumo.arrivals: not read, not commanded, not logged), and the run ends once every
host has arrived.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..events import HostFlags
from ..hosts import Block, Group, HostStep, build_group, build_groups, group_kind, group_slices, radar_partners
from ..logrows import CHUNK_ROWS, LogRows, Motion
from ..road import ring_traffic
from ..road.networks import NetworkInfo, network, network_size
from ..scenario.model import Scenario, Variant
from ..sensing import measurements, sense
from ..sensors import SensorSuite
from ..stepgc import StepGC
from ..takeover import Takeover
from ..vehicle.params import preset
from . import additional as addl
from . import sumolog
from .arrivals import Arrivals, DropArrived, LiveFlags, widen
from .sensing import Sensors, road_facts
from .session import Calls, SumoSession, api_errors

__all__ = ["BridgeError", "CoSimulation", "SumoSession", "VariantResult", "run_variant", "sumo_args"]


class BridgeError(RuntimeError):
    """SUMO refused the scenario (bad insertion, a host left the network, ...)."""


@dataclass
class VariantResult:
    variant: str
    complete: bool
    steps: int
    collisions: list[dict] = field(default_factory=list)
    teleports: int = 0
    teleport_list: list[dict] = field(default_factory=list)  # {"t": s, "vehicle": ID} per teleport start
    overrides: int = 0
    sumo_version: str = ""
    error: str = ""
    hosts: list[str] = field(default_factory=list)  # the hosts' SUMO IDs, string position 0 first
    taken_over: list[str] = field(default_factory=list)  # traffic.penetration: the demand cars taken over
    # the hosts that reached their route's end (SUMO's arrived list): {"t": s, "vehicle": ID,
    # "travel_time": s from the start of the run, "distance": m driven until its last step}
    arrivals: list[dict] = field(default_factory=list)
    start_m: list[float] = field(default_factory=list)  # hosts.placement = take_over: each host's front at t = 0, m along the route


def sumo_args(sc: Scenario, net: NetworkInfo, add_file: Path, log_file: Path | None = None) -> list[str]:
    """SUMO's command line for a variant.  SUMO's warnings go to `log_file` (default: sumo.log
    beside `add_file`) and never to the terminal (cosim.sumo.sumolog)."""
    opts = sc.sumo
    log_file = Path(add_file).parent / sumolog.LOG_NAME if log_file is None else log_file
    args = [
        "-n", str(net.net_file),
        "-a", ",".join([str(add_file), *map(str, net.additional_files)]),
        "--step-length", repr(sc.step),
        "--seed", str(sc.seed),
        "--collision.action", "warn",
        "--collision.check-junctions", "true",
        "--time-to-teleport", "-1",
        "--no-step-log", "true",
        "--duration-log.disable", "true",
        "--default.speeddev", "0",
        *sumolog.log_args(log_file),
    ]
    if sc.step_method == "ballistic":
        args += ["--step-method.ballistic", "true"]
    if sc.route_files:
        args += ["-r", ",".join(str(p) for p in sc.route_files)]
    args += list(opts.extra_args)
    if opts.lanechange_duration > 0:
        args += ["--lanechange.duration", repr(opts.lanechange_duration)]
    return args


class _Presence:
    """Which vehicles are in the network, from SUMO's departed/arrived lists (not getIDList every step).

    `arrived`: the hosts that reached their route's end in the last step (string order; the bridge
    takes them); `lost`: hosts gone otherwise (an error)."""

    def __init__(self, api, hosts: Sequence[str], calls=None):
        self.api = api
        self.calls = calls if calls is not None else Calls(api)
        self.hosts = set(hosts)  # the hosts still driving
        self.order = {v: i for i, v in enumerate(hosts)}  # string position (hosts may be demand cars)
        self.ids = set(api.vehicle.getIDList())
        self.exact = False  # after a teleport: read getIDList every step (a teleporting car is off the road)
        self.lost: list[str] = [v for v in hosts if v not in self.ids]
        self.arrived: list[str] = []

    def after_step(self, teleported: bool) -> None:
        c = self.calls
        gone = c.arrived()
        if gone and self.hosts.intersection(gone):
            self.arrived = sorted(self.hosts.intersection(gone), key=self.order.__getitem__)
            self.hosts.difference_update(gone)
        if teleported:
            self.exact = True
        if self.exact:
            self.ids = set(self.api.vehicle.getIDList())
            self.lost = sorted(self.hosts - self.ids, key=self.order.__getitem__)
            return
        departed = c.departed()
        if departed:
            self.ids.update(departed)
        if gone:
            self.ids.difference_update(gone)


class CoSimulation:
    """One variant of a scenario, stepped in a SumoSession.

    `blocks` (default: the variant's) is the string, front first; `net` (default: the scenario's
    network with its zones) lets a caller run it on another road, e.g. a long one-lane motorway."""

    def __init__(self, sc: Scenario, variant: Variant, work_dir: Path, *, blocks: Sequence[Block] | None = None,
                 net: NetworkInfo | None = None):
        self.sc = sc
        self.var = variant
        self.work_dir = Path(work_dir)
        self.net = net if net is not None else network(sc.network, sc.zones, **network_size(sc))
        self.route = self.net.main_route
        self.dt = sc.step
        self._set_blocks(tuple(blocks) if blocks is not None else variant.blocks)
        self.vehicles = [preset(b.vehicle) if isinstance(b.vehicle, str) else b.vehicle for b in self.blocks]
        self.n_steps = int(round(sc.duration / sc.step))
        self.lead_v = sc.lead.profile.sample(self.dt, self.n_steps) if sc.lead else None
        self.groups: list[Group] = []
        self.t0 = 0.0  # SUMO time of scenario time 0
        # the step at which the hosts engage (0: from the start; None: never); before it, on the ring,
        # they drive as human cars (cosim.road.ring_traffic)
        self.k_engage = ring_traffic.engage_step(sc, variant)

    def _set_blocks(self, blocks: Sequence[Block]) -> None:
        """The string's blocks, and everything sized by its host count: IDs, scheduled flags, the
        hosts' sensor models (cosim.sensors) and the driver who takes over after a fault."""
        sc = self.sc
        self.blocks = tuple(blocks)
        self.n = sum(b.count for b in self.blocks)
        self.block_of = np.repeat(np.arange(len(self.blocks)), [b.count for b in self.blocks])  # per host
        self.host_ids = [f"host{i}" for i in range(self.n)]
        self.flags = HostFlags(self.n, sc.events)
        self.suite = SensorSuite.from_seed(self.n, self.dt, sc.seed, sc.sensors.radar, sc.sensors.faults)
        self.takeover = Takeover(self.n, sc.driver)
        self._no_fault = np.zeros(self.n, bool)  # the Fault flags of a decision that has none

    # ------------------------------------------------------------------ setup
    def host_types(self) -> tuple[addl.HostType, ...]:
        """The vType of each block: its vehicle's length, and SUMO's model for SUMO-driven blocks."""
        return tuple(addl.host_type(j, length=veh.length, car_follow_model=group_kind(b.controller).sumo_model,
                                    time_headway=b.params.time_headway, set_speed=b.set_speed,
                                    a_max=b.params.a_max, a_min=b.params.a_min,
                                    standstill_gap=b.params.standstill_gap, comfort_decel=b.params.comfort_decel,
                                    sumo_params=tuple(getattr(b, "sumo", ())))
                     for j, (b, veh) in enumerate(zip(self.blocks, self.vehicles)))

    def additional_file(self) -> Path:
        sc = self.sc
        vss = []
        if sc.signs:
            t_ins = sc.hosts.depart + sc.step
            edges: dict[str, list] = {}
            for s in sc.signs:
                for e in (s.edges or self.route):
                    edges.setdefault(e, []).append((s.at + t_ins, s.speed))
            lane_counts = self._lane_counts(tuple(edges))
            for e, steps in edges.items():
                lanes = tuple(f"{e}_{k}" for k in range(lane_counts[e]))
                vss.append(addl.VSS(f"vss_{e}", lanes, tuple(steps)))
        xml = addl.additional_xml(hosts=self.host_types(), lead_length=sc.lead.length if sc.lead else 5.0,
                                  cutin_length=sc.cut_ins[0].length if sc.cut_ins else 5.0, signs=tuple(vss))
        if sc.ring is not None:  # the ring's human cars, and the hosts' human-driven twins
            xml = xml.replace("</additional>", ring_traffic.vtypes_xml(sc.ring, [v.length for v in self.vehicles])
                              + "</additional>")
        self.work_dir.mkdir(parents=True, exist_ok=True)
        path = self.work_dir / "cosim.add.xml"
        path.write_text(xml, encoding="utf-8")
        return path

    def _lane_counts(self, edges: tuple[str, ...]) -> dict[str, int]:
        import sumolib

        net = sumolib.net.readNet(str(self.net.net_file))
        for e in edges:
            if not net.hasEdge(e):
                raise BridgeError(f"speed_sign: edge {e!r} is not in network {self.sc.network}")
        return {e: net.getEdge(e).getLaneNumber() for e in edges}

    def _place(self, api, dist: float) -> tuple[int, float]:
        """Route distance -> (edge index on the main route, position on that edge)."""
        acc = 0.0
        for i, e in enumerate(self.route):
            length = api.lane.getLength(f"{e}_0")
            if dist <= acc + length or i == len(self.route) - 1:
                return i, min(max(dist - acc, 0.0), length)
            acc += length
        raise AssertionError("unreachable")

    def _add(self, api, vid: str, vtype: str, dist: float, lane: int, speed: float) -> None:
        """Insert `vid` now at route distance `dist` (m) of the main route, at `speed` (m/s)."""
        i, pos = self._place(api, dist)
        rid = f"cosim_route_{i}"
        if rid not in self._routes:
            api.route.add(rid, list(self.route[i:]))
            self._routes.add(rid)
        _add_on(api, vid, rid, vtype, lane, pos, speed)

    def depart_distances(self, v0: float) -> np.ndarray:
        """Route distance of each host's front at insertion: host 0 first, the last at depart_pos.

        Each host starts `hosts.gap` (default: its own d_des at v0) behind the host ahead."""
        h = self.sc.hosts
        blocks = [self.blocks[j] for j in self.block_of]
        gap = np.array([h.gap if h.gap is not None else b.params.standstill_gap + b.params.time_headway * v0
                        for b in blocks])
        length = np.array([self.vehicles[j].length for j in self.block_of])
        step = length[:-1] + gap[1:]  # from host i+1's front to host i's front
        return h.depart_pos + np.concatenate([np.cumsum(step[::-1])[::-1], [0.0]])

    def insert(self, api) -> None:
        sc, h = self.sc, self.sc.hosts
        self._routes: set[str] = set()
        for lane in sc.sumo.closed_lanes:  # a bottleneck, from the start (sumo.closed_lanes)
            try:
                api.lane.setAllowed(lane, ["authority"])
            except api_errors(api) as e:  # no such lane
                raise BridgeError(f"sumo.closed_lanes: cannot close {lane!r}: {e}") from None
        while api.simulation.getTime() < h.depart - 1e-9:
            api.simulationStep()
        v0 = h.speed
        types = self.host_types()
        if sc.penetration is not None:  # the drawn cars of the demand become the hosts, here and now
            v0 = self._take_over(api, types[0].id)
        elif h.placement == "take_over":  # a platoon of the demand's cars becomes the string, here and now
            v0 = self._take_over_platoon(api, [types[j].id for j in self.block_of])
        elif sc.ring is not None:
            # hosts that are not engaged yet drive as their block's human twin
            ring_types = ([types[j].id for j in self.block_of] if self.k_engage == 0
                          else [ring_traffic.host_human_type(int(j)) for j in self.block_of])
            self.ring_placements = ring_traffic.placements(sc, ring_types)
            for p in self.ring_placements:  # every car of the ring, now, at hosts.speed
                _add_on(api, p.vid, p.route, p.vtype, p.lane, p.pos, h.speed)
        else:
            self.depart_dist = self.depart_distances(v0)
            for vid, p, j in zip(self.host_ids, self.depart_dist, self.block_of):
                self._add(api, vid, types[j].id, float(p), h.lane, v0)
        if sc.lead:
            self._add(api, "lead", addl.LEAD_TYPE, float(self.depart_dist[0]) + sc.lead.gap_of(self.var)
                      + sc.lead.length, h.lane, float(self.lead_v[0]))
        api.simulationStep()
        self.t0 = api.simulation.getTime()
        pending = set(api.simulation.getPendingVehicles())
        if sc.penetration is not None or h.placement == "take_over":  # the hosts' speeds after the take-over step
            v0 = np.array([api.vehicle.getSpeed(v) for v in self.host_ids])
        if h.placement == "take_over":
            self.start_m = self._route_positions(api)
        if self.n == 0:  # traffic.penetration = 0 (or nothing drawn could be replaced): the demand alone
            self.groups, self.slices, self.min_gap = [], [], np.zeros(0)
            return
        ours = [v for v in self.host_ids + (["lead"] if sc.lead else []) if v in pending]
        if sc.ring is not None and pending:  # every car of the ring must be there from the first step
            ours = [p.vid for p in self.ring_placements if p.vid in pending]
            if ours:
                raise BridgeError(f"SUMO could not insert {', '.join(ours[:5])}{' ...' if len(ours) > 5 else ''} "
                                  f"on the ring at {h.speed:g} m/s (left pending): lower hosts.speed or ring.vehicles")
        if ours:
            raise BridgeError(f"SUMO could not insert {', '.join(ours)} at t={self.t0:g} s (left pending): "
                              "check hosts.depart_pos, gaps and lane")
        # V2V (cacc blocks): loss draws from the scenario seed; the lead beacons its acceleration if v2v.lead
        lead_accel = np.diff(self.lead_v) / self.dt if sc.lead and self.var.lead_v2v else None
        self.groups = build_groups(self.blocks, v0, sc.plant_step, h.start, seed=sc.seed, lead_accel=lead_accel)
        self.slices = group_slices(self.groups)
        for g, sl in zip(self.groups, self.slices):
            for vid in self.host_ids[sl]:
                if g.driven and self.k_engage == 0:
                    api.vehicle.setSpeedMode(vid, 65 if h.backstop else 0)
                if sc.penetration is None:  # a car taken over keeps SUMO's lane changing (it may sit in a lane that ends)
                    api.vehicle.setLaneChangeMode(vid, 0b000000000001)  # strategic changes only, no lateral control
        if sc.lead:
            api.vehicle.setSpeedMode("lead", 0)
            api.vehicle.setLaneChangeMode("lead", 0)
        self.min_gap = np.array([api.vehicle.getMinGap(v) for v in self.host_ids])

    def _take_over(self, api, vtype: str) -> np.ndarray:
        """traffic.penetration: each drawn car of the demand that is on an edge of the main route now,
        and at least traffic.penetration_margin before its end, becomes a host where it is: it keeps
        its SUMO ID, lane, position and speed, takes the host's vType (vehicle.setType: no new
        insertion, so nothing is refused or removed) and the rest of the main route as its route.
        The frontmost is string position 0.  The other drawn cars (departed late, on an internal lane,
        gone, or too close to the end) stay human.  Returns the hosts' speeds (m/s)."""
        index = {e: i for i, e in enumerate(self.route)}
        start = np.concatenate([[0.0], np.cumsum([api.lane.getLength(f"{e}_0") for e in self.route])])
        present = set(api.vehicle.getIDList())
        margin = self.sc.penetration.margin
        cars = []
        for vid in self.sc.penetration.drawn:
            edge = api.vehicle.getRoadID(vid) if vid in present else ""
            if edge in index:
                at = start[index[edge]] + api.vehicle.getLanePosition(vid)
                if start[-1] - at >= margin:
                    cars.append((at, vid, index[edge]))
        cars.sort(key=lambda c: -c[0])  # front first: string position 0 is the frontmost host
        self._resize(len(cars))
        self.host_ids = [c[1] for c in cars]
        self.taken_over = list(self.host_ids)
        self.depart_dist = np.array([c[0] for c in cars])
        for at, vid, i in cars:
            api.vehicle.setType(vid, vtype)
            api.vehicle.setRoute(vid, list(self.route[i:]))
        return np.array([api.vehicle.getSpeed(c[1]) for c in cars])

    def _take_over_platoon(self, api, vtypes: Sequence[str]) -> np.ndarray:
        """hosts.placement = "take_over": the demand car in lane hosts.lane of the route edge at
        hosts.depart_pos that is nearest at or behind that position, and its followers (SUMO's
        getFollower, cosim.road.osm.platoon), become the string's hosts where they are: they keep
        their IDs, lanes, positions and speeds, take their block's vType and the rest of the main
        route.  So host i's leader is host i-1, as in an inserted string.  Returns their speeds (m/s)."""
        from ..road.osm import front_car, platoon

        h = self.sc.hosts
        i, pos = self._place(api, h.depart_pos)
        lane = f"{self.route[i]}_{h.lane}"
        try:
            on_lane = api.lane.getLastStepVehicleIDs(lane)
        except api_errors(api) as e:  # no such lane
            raise BridgeError(f"hosts.lane: no lane {lane!r} at hosts.depart_pos: {e}") from None
        front = front_car([(v, api.vehicle.getLanePosition(v)) for v in on_lane], pos)
        if front is None:
            raise BridgeError(f"hosts.placement = take_over: no car on {lane} at or behind {pos:.0f} m "
                              f"at t={api.simulation.getTime():g} s")

        def follower(v: str):
            f = api.vehicle.getFollower(v, 0.0)
            return (f[0], f[1] + api.vehicle.getMinGap(f[0])) if f and f[0] else None

        try:
            ids = platoon(front, follower, self.n)
        except ValueError as e:
            raise BridgeError(f"hosts.placement = take_over at t={api.simulation.getTime():g} s: {e}") from None
        index = {e: k for k, e in enumerate(self.route)}
        for vid, vtype in zip(ids, vtypes):
            edge = api.vehicle.getRoute(vid)[api.vehicle.getRouteIndex(vid)]
            if edge not in index:
                raise BridgeError(f"hosts.placement = take_over: {vid} is on {edge}, not on the main route")
            api.vehicle.setType(vid, vtype)
            api.vehicle.setRoute(vid, list(self.route[index[edge]:]))
        self.host_ids = list(ids)
        self.taken_over = list(ids)
        self.depart_dist = self._route_positions(api)
        return np.array([api.vehicle.getSpeed(v) for v in ids])

    def _route_positions(self, api) -> np.ndarray:
        """Each host's front, m along the main route (junction passages included, as getDistance):
        the route's length minus its driving distance to the route's end."""
        last = self.route[-1]
        end = api.lane.getLength(f"{last}_0")
        return np.array([self.net.length - api.vehicle.getDrivingDistance(v, last, end) for v in self.host_ids])

    def _resize(self, n: int) -> None:
        """The string holds `n` hosts of the (one) block (traffic.penetration)."""
        import dataclasses

        self._set_blocks((dataclasses.replace(self.blocks[0], count=n),) if n else ())

    def sensors(self, session: SumoSession, live: np.ndarray | None = None) -> Sensors:
        """The reader of this string's sensors (after `insert`); of the hosts `live` (string positions)
        only, when given (the others have arrived: cosim.sumo.arrivals)."""
        live = np.arange(self.n) if live is None else live
        ranges = np.array([self.blocks[j].params.radar_range for j in self.block_of[live]])
        # a lane's limit changes only by a speed sign: cosim's (sc.signs), or one that sumo.extra_args may
        # load (an additional or configuration file); otherwise each lane's limit is read once
        dynamic = bool(self.sc.signs) or bool(self.sc.sumo.extra_args)
        return Sensors(session.api, session.calls, [self.host_ids[i] for i in live], radar_range=ranges,
                       min_gap=self.min_gap[live],
                       facts=road_facts(self.net.net_file), neighbor_radar=self.sc.sumo.neighbor_radar,
                       other_range=float(ranges.max(initial=0.0)), dynamic_limits=dynamic)

    # ------------------------------------------------------------------ main loop
    def run(self, session: SumoSession, writer, progress: Callable[[int, int], None] | None = None) -> VariantResult:
        api, calls = session.api, session.calls
        sc, n, dt = self.sc, self.n, self.dt
        res = VariantResult(self.var.name, complete=False, steps=0, sumo_version=session.version)
        self.taken_over: list[str] = []
        self.insert(api)
        n = self.n  # traffic.penetration: the cars replaced
        res.hosts, res.taken_over = list(self.host_ids), list(self.taken_over)
        res.start_m = [round(float(x), 3) for x in getattr(self, "start_m", ())]
        sensors = self.sensors(session)
        presence = _Presence(api, self.host_ids, calls)
        arrivals = Arrivals(n)  # hosts that completed their route: parked, not commanded, not logged
        live = last = None  # the string positions still driving (None: all), the last n-row snapshot
        # a chunk no larger than the whole log of the hosts and the scripted actors (traffic rows, if
        # logged, open more chunks): a chunk's prefilled columns are written in full when it is made,
        # and a short run's 65,536-row chunk cost each Fig. 5 worker 1,400 page faults (fifth session)
        rows = (self.n_steps // sc.log_every + 1) * (n + (1 if sc.lead else 0) + len(sc.cut_ins))
        log = LogRows(DropArrived(writer, self.host_ids, arrivals), variant=self.var.name, host_ids=self.host_ids,
                      string_pos=np.arange(n),
                      controllers=np.concatenate([np.empty(0, object)] + [np.full(g.n, g.label, dtype=object) for g in self.groups]),
                      v_set=np.concatenate([np.empty(0)] + [g.v_set for g in self.groups]), background=True,
                      chunk_rows=min(CHUNK_ROWS, rows))
        motion = Motion(n, dt)
        # the groups cosim drives: (index, group, its string positions, its host IDs); none before they engage
        driven = self._driven() if self.k_engage == 0 else []
        sign_steps = {int(round(s.at / dt)) for s in sc.signs}
        cut_state = [dict(added=False, cut=False, left=False) for _ in sc.cut_ins]
        scripted = (["lead"] if sc.lead else []) + [f"cut_in{i}" for i in range(len(sc.cut_ins))]
        roles = {v: ("lead" if v == "lead" else "cut_in") for v in scripted}
        active_pairs: set[tuple[str, str]] = set()
        commanded = np.full(n, np.nan)  # m/s, the speed each driven host was told last step (NaN: SUMO drives it)
        every = sc.log_every
        report = max(self.n_steps // 100, 1)
        senses = any(not group_kind(b.controller).sumo_model for b in self.blocks)  # cosim drives some host
        radar_v2v = sc.penetration is not None  # a CACC host's V2V partner: its radar leader, if a host
        no_steps = [(sl, None) for sl in self.slices]  # each group's (slice, HostStep), None until it steps
        cut_wake = -math.inf if cut_state else math.inf
        lead_v = self.lead_v.tolist() if sc.lead else None  # m/s, the lead's speed per step
        sumo_step = calls.step  # simulationStep (without libsumo's step-listener loop: cosim adds none)
        pause = StepGC().__enter__()  # the collector looks at young objects only, every few steps (cosim.stepgc)
        try:
            for k in range(self.n_steps + 1):
                pause.tick(k)
                t = k * dt
                if presence.lost:
                    raise BridgeError(f"{presence.lost[0]} left the network at t={t:g} s without reaching its "
                                      f"route's end (network {self.net.name})")
                if presence.arrived:  # reached the route's end in the last step: parked from now on
                    live = self._arrive(presence, arrivals, t, last, res)
                    sensors = self.sensors(session, live)
                    commanded[arrivals.gone] = np.nan
                if live is None:
                    hv = sensors.speeds()
                    hv_log = hv
                else:  # the parked hosts keep their last speed for their controllers, NaN for the log
                    hv = last.v.copy()
                    hv[live] = sensors.speeds()
                    hv_log = np.where(arrivals.gone, np.nan, hv)
                # --- the previous step's acceleration, now that v(t) is known
                read: dict[str, float] = {}  # the others' speeds read at t: the snapshot reads them once
                log.complete(*motion.advance(hv_log, sensors.speeds_of(motion.tracked, presence.ids, read)))
                if k == self.n_steps or arrivals.all:
                    break
                if k == self.k_engage and k > 0:  # ring: the hosts stop driving as human cars
                    driven = self._engage(api, hv, sensors)
                logged = k % every == 0
                tracked = logged or (k + 1) % every == 0  # the next step's jerk needs this step's speeds
                self.flags.update(t)
                if t >= cut_wake - 1e-9:  # a cut-in has something to do (cut_wake: when it may next)
                    cut_wake = self._cut_ins(api, calls, t, cut_state, presence.ids)
                others = [(v, roles[v]) for v in scripted if v in presence.ids] if tracked else None
                if live is None:
                    snap = sensors.snapshot(t, hv, self.flags, refresh_gps=k in sign_steps, others=others,
                                            traffic=sc.log_traffic, speeds=read)
                else:
                    snap = widen(sensors.snapshot(t, hv[live], LiveFlags(self.flags, live),
                                                  refresh_gps=k in sign_steps, others=others, traffic=sc.log_traffic,
                                                  speeds=read),
                                 live, last, self.flags, no_leader=sensors.vids[""], no_edge=sensors.lanes.edges[""])
                last = snap
                # --- SUMO's backstop may have changed a commanded speed: the plant takes it as its state
                override = np.abs(hv - commanded) > 1e-6
                n_over = np.count_nonzero(override)  # (cheaper than .any() on a few hosts)
                if n_over:
                    res.overrides += n_over
                    for _, g, sl, _ in driven:
                        if override[sl].any():
                            g.plant.set_speed(hv[sl])
                # --- control and actuation, one call per group (SUMO-driven groups: nothing to do)
                # what the sensors report (the log keeps the truth); nothing to read for a string that
                # SUMO drives alone (no controller of cosim's reads it, and the suite's state and noise
                # draws feed nothing else)
                sensed = sense(self.suite, snap) if senses else snap
                human = self.takeover.human
                if self.takeover.busy and human.any():  # the driver drives these: their plants take SUMO's speed
                    for _, g, sl, _ in driven:
                        if human[sl].any():
                            g.plant.set_speed(np.where(human[sl], hv[sl], g.plant.v))
                steps: list[tuple[slice, HostStep | None]] = no_steps.copy()
                for j, g, sl, ids in driven:
                    if radar_v2v and hasattr(g, "set_partners"):  # penetration: V2V with the radar leader if a host
                        g.set_partners(radar_partners(np.asarray(snap.leader)[sl], ids))
                    steps[j] = (sl, g.step(measurements(sensed, sl, g.v_set), dt))
                self._handover(api, t, steps)
                human = self.takeover.human
                # not commanded: driven by SUMO's driver, or arrived (cosim.sumo.arrivals)
                anyone = (self.takeover.busy and human.any()) or arrivals.count > 0
                off = (human | arrivals.gone) if anyone else human
                for j, g, sl, ids in driven:
                    v_next = steps[j][1].v_next
                    if anyone and off[sl].any():
                        mine = ~off[sl]
                        list(map(calls.set_speed, [i for i, c in zip(ids, mine) if c], v_next[mine].tolist()))
                        commanded[sl] = np.where(mine, v_next, np.nan)
                    else:
                        list(map(calls.set_speed, ids, v_next.tolist()))
                        commanded[sl] = v_next
                if lead_v is not None and "lead" in presence.ids:
                    calls.set_speed("lead", lead_v[k + 1])
                if logged:
                    log.record(snap, steps, override, self.takeover.human)
                motion.track(snap.others)
                # collisions and teleports of this step happen in simulationStep
                sumo_step()
                collisions = calls.collisions()
                if collisions or active_pairs:
                    for c in collisions:
                        pair = (c.collider, c.victim)
                        if pair not in active_pairs:
                            res.collisions.append({"t": round(t + dt, 6), "collider": c.collider, "victim": c.victim,
                                                   "type": c.type, "lane": c.lane, "pos": round(c.pos, 3)})
                        active_pairs.add(pair)
                    active_pairs &= {(c.collider, c.victim) for c in collisions}
                teleports = calls.teleports()
                res.teleports += teleports
                if teleports:
                    res.teleport_list += [{"t": round(t + dt, 6), "vehicle": v}
                                          for v in api.simulation.getStartingTeleportIDList()]
                presence.after_step(teleports > 0)
                res.steps = k + 1
                if progress is not None and k % report == 0:
                    progress(k, self.n_steps)
            res.complete = True  # every step, or every host has completed its route
        except KeyboardInterrupt:
            res.complete = False
        finally:
            pause.__exit__()
            log.close()
        if progress is not None:
            progress(self.n_steps if res.complete else res.steps, self.n_steps)
        return res

    def _arrive(self, presence: _Presence, arrivals: Arrivals, t: float, last, res: VariantResult) -> np.ndarray:
        """The hosts SUMO reported arrived after the last step: their time, the record, and the
        string positions still driving."""
        for vid in presence.arrived:
            i = presence.order[vid]
            arrivals.arrive(i, t)
            res.arrivals.append({"t": round(t, 6), "vehicle": vid, "travel_time": round(t, 6),
                                 "distance": None if last is None else round(float(last.x[i]), 3)})
        presence.arrived = []
        return arrivals.live

    def _driven(self) -> list:
        return [(j, g, sl, self.host_ids[sl]) for j, (g, sl) in enumerate(zip(self.groups, self.slices)) if g.driven]

    def _engage(self, api, hv: np.ndarray, sensors: Sensors) -> list:
        """The hosts take over from their human twins: controller and plant built at their speeds now
        (engaged at once with hosts.start = engaged), commanded (speedMode 0) from this step on.

        They keep their human twin's vType: at speedMode 0 its car-following model no longer acts,
        and the cosim vType's larger minGap (2.5 m against the model's s0) would make SUMO report
        a collision for a host standing closer than that in the jam."""
        h = self.sc.hosts
        self.groups = [build_group(b, hv[sl], self.sc.plant_step) for b, sl in zip(self.blocks, self.slices)]
        for g, sl in zip(self.groups, self.slices):
            if not g.driven:
                continue
            if h.start == "engaged":
                g.engage()
            for vid in self.host_ids[sl]:
                api.vehicle.setSpeedMode(vid, 65 if h.backstop else 0)
        sensors.min_gap[:] = [api.vehicle.getMinGap(v) for v in self.host_ids]
        return self._driven()

    def _handover(self, api, t: float, steps) -> None:
        """The driver takes over the hosts that a Fault dropped to Standby a reaction time ago (SUMO's
        car-following model drives them: setSpeed -1, speedMode 31, the human tau) and hands back
        those whose controller is engaged again (cosim.takeover)."""
        if len(steps) == 1 and steps[0][1] is not None:  # one group, cosim drives it: its own arrays
            d = steps[0][1].decision
            engaged = d.engaged
            fault = getattr(d, "fault", None)
            if fault is None:
                fault = self._no_fault
        else:
            fault, engaged = np.zeros(self.n, bool), np.zeros(self.n, bool)
            for sl, hs in steps:
                if hs is not None:
                    engaged[sl] = hs.decision.engaged
                    if getattr(hs.decision, "fault", None) is not None:
                        fault[sl] = hs.decision.fault
        taken, released = self.takeover.update(t, fault, engaged)
        if taken is released:  # nobody (the fast path of Takeover.update)
            return
        for i in np.flatnonzero(taken):
            vid = self.host_ids[i]
            api.vehicle.setSpeed(vid, -1)
            api.vehicle.setSpeedMode(vid, addl.HUMAN_SPEED_MODE)
            api.vehicle.setTau(vid, addl.HUMAN_TAU)
        for i in np.flatnonzero(released):
            vid = self.host_ids[i]
            api.vehicle.setSpeedMode(vid, 65 if self.sc.hosts.backstop else 0)
            api.vehicle.setTau(vid, addl.HOST_TAU)

    def _cut_ins(self, api, calls, t: float, state: list[dict], present: set[str]) -> float:
        """The cut-ins' actions due at t; returns the earliest time (s) at which one may act next
        (before it, a call would do nothing)."""
        h = self.sc.hosts
        eps = 1e-9
        for i, (c, st) in enumerate(zip(self.sc.cut_ins, state)):
            if t < st.get("wake", -math.inf) - eps:
                continue
            self._cut_in(api, calls, t, i, c, st, present, h, eps)
            if not st["added"]:
                st["wake"] = c.at - c.lead_time
            elif st.get("pending") or not st.get("speed_set"):
                st["wake"] = -math.inf  # the next step
            elif not st["cut"]:
                st["wake"] = c.at
            elif c.leave_at is not None and not st["left"]:
                st["wake"] = c.leave_at
            else:
                st["wake"] = math.inf
        return min(st["wake"] for st in state)

    def _cut_in(self, api, calls, t: float, i: int, c, st: dict, present: set[str], h, eps: float) -> None:
        """One cut-in's actions due at t: insertion (c.lead_time before its cut), speedMode and lane-change
        mode once SUMO has inserted it, its speed (once: it holds), the cut, the change back."""
        vid = f"cut_in{i}"
        if not st["added"] and t >= c.at - c.lead_time - eps:
            host = self.host_ids[c.host]
            x_host = self.depart_dist[c.host] + api.vehicle.getDistance(host)
            v_host = api.vehicle.getSpeed(host)
            x_front = x_host + c.gap + c.length + (v_host - c.speed) * (c.at - t)
            self._add(api, vid, addl.CUTIN_TYPE, x_front, c.from_lane, c.speed)
            st["added"] = True
            st["pending"] = True
            return
        if st.get("pending"):
            if vid in api.simulation.getPendingVehicles():
                raise BridgeError(f"SUMO could not insert {vid} at t={t:g} s (left pending): "
                                  "choose a larger cut_in gap or an empty lane")
            api.vehicle.setSpeedMode(vid, 0)
            api.vehicle.setLaneChangeMode(vid, 0)
            st["pending"] = False
        if st["added"] and vid in present:
            if not st.get("speed_set"):  # at speedMode 0 a setSpeed holds until setSpeed -1: once is enough
                calls.set_speed(vid, c.speed)
                st["speed_set"] = True
            if not st["cut"] and t >= c.at - eps:
                api.vehicle.setLaneChangeMode(vid, c.lane_change_mode)
                api.vehicle.changeLane(vid, h.lane, 1e6)
                st["cut"] = True
            if c.leave_at is not None and not st["left"] and t >= c.leave_at - eps:
                api.vehicle.changeLane(vid, c.from_lane, 1e6)
                st["left"] = True


def _add_on(api, vid: str, route: str, vtype: str, lane: int, pos: float, speed: float) -> None:
    """Insert `vid` now on `route`, `pos` m along its first edge, at `speed` (m/s); SUMO refusing it
    is a BridgeError."""
    try:
        api.vehicle.add(vid, route, typeID=vtype, depart="now", departLane=str(lane),
                        departPos=f"{pos:.6f}", departSpeed=f"{speed:.6f}")
    except api_errors(api) as e:
        raise BridgeError(f"cannot add {vid}: {e}") from None


def run_variant(sc: Scenario, variant: Variant, work_dir: Path, writer, *, gui: bool = False,
                progress: Callable[[int, int], None] | None = None) -> VariantResult:
    """Run one variant in this process: start SUMO, step it, close it."""
    cosim = CoSimulation(sc, variant, work_dir)
    add_file = cosim.additional_file()
    args = sumo_args(sc, cosim.net, add_file)
    session = SumoSession(args, gui=gui)
    try:
        with session as s:
            return cosim.run(s, writer, progress)
    except session.errors as e:  # SUMO's own errors (its start included); any other exception is cosim's
        raise BridgeError(f"SUMO: {e}") from None
