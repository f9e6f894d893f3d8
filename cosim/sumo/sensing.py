"""Reading SUMO into a Snapshot (cosim.sensing): the hosts' sensors, and the other vehicles to log.

Per host and step it makes only the calls that are needed (direct getters through
`session.calls`):

* getSpeed, getLeader (radar) and getDistance (odometer, the GPS distance to the next limit
  and the log's x): three reads;
* getLaneID (edge and lane index, and the GPS lane): from 16 hosts on, only on a step after
  which the lanes the hosts were on do not list the same vehicles as before (`LaneWatch`: one
  call per lane otherwise); at every step for fewer hosts, on lanes with more than two vehicles
  per host, and while a host is on no lane;
* getNeighbors (the radar also sees a car entering the lane before its centre crosses)
  only on a lane that has a lane beside it on that side;
* getSlope only on a network with elevation (its lane shapes have z);
* the leader's speed of a host leader is the speed already read; other leaders' once each;
* the GPS look-ahead (getBestLanes + getDrivingDistance) only when the host's lane changes
  (and at the scenario's speed-sign times);
* the lanes' limits (lane.getMaxSpeed) once per occupied lane and step, not per host.

What does not change from step to step is worked out when it changes, not every step: what the
hosts' leader IDs say (a host, another vehicle, none) while the same IDs come back, the hosts
beside another lane while no host changes lanes, and the other vehicles' ID, role, leader,
edge, lane and limit arrays (read-only, kept per set of values) while the same vehicles come
back; cosim.logrows reuses its codes for such arrays.

The values are exactly those of the per-host getters they replace (tests/test_bridge.py,
tests/test_lane_watch.py).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from itertools import repeat
from operator import itemgetter
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..sensing import Labels, Others, Snapshot, Vocabulary
from .session import Calls

_first, _second = itemgetter(0), itemgetter(1)
_SHAPE_3D = re.compile(r'shape="[^"]*?[^ ",]+,[^ ",]+,[^ ",]+')  # a shape point with x, y and z


@dataclass(frozen=True)
class RoadFacts:
    """What a step needs to know of the network to skip calls that would return nothing."""

    elevation: bool  # some shape has z: getSlope may be non-zero
    opposite: bool  # some lane has an opposite-direction neighbour (<neigh>): a left lane beyond the edge


def road_facts(net_file: Path) -> RoadFacts:
    """Scan a .net.xml for z coordinates and <neigh> lanes (tens of ms for A10KW's 1 MB; no sumolib)."""
    text = Path(net_file).read_text(encoding="utf-8", errors="replace")
    return RoadFacts(elevation=bool(_SHAPE_3D.search(text)), opposite="<neigh " in text)


class LaneTable(dict):
    """Lane ID -> row of per-lane arrays: edge ID, lane index, has a lane to its left/right, legal limit.

    A row is added the first time a lane is seen (two calls); limits are re-read with `refresh`."""

    def __init__(self, calls: Calls, facts: RoadFacts):
        super().__init__()
        self.calls = calls
        self.facts = facts
        self._edge: list[str] = []
        self.edges = Vocabulary()  # edge ID -> code (the log's edge column as Labels)
        self._index: list[int] = []
        self._left: list[bool] = []
        self._right: list[bool] = []
        self._limit: list[float] = []
        self.edge = np.empty(0, dtype=object)
        self.index = np.empty(0, dtype=np.int64)
        self.left = np.empty(0, dtype=bool)
        self.right = np.empty(0, dtype=bool)
        self.side = np.empty(0, dtype=bool)  # a lane on either side
        self.limit = np.empty(0)
        self.ids: list[str] = []
        self.modes: list[tuple[int, ...]] = []  # per row, the getNeighbors modes of the lanes beside it

    def __missing__(self, lane: str) -> int:
        c = self.calls
        if lane == "":  # not on a lane (teleporting): nothing beside it, no limit
            edge, index, lanes, limit = "", -1, 0, math.inf
        else:
            edge = c.lane_edge(lane)
            index = int(lane[len(edge) + 1:])
            lanes = c.edge_lanes(edge)
            limit = c.lane_max_speed(lane)
        row = len(self.ids)
        self.ids.append(lane)
        self._edge.append(edge)
        self._index.append(index)
        self._left.append(index < lanes - 1 or (self.facts.opposite and index >= 0))
        self._right.append(index > 0)
        self.modes.append((2,) * self._left[-1] + (3,) * self._right[-1])  # getNeighbors modes: left-, right-ahead
        self._limit.append(limit)
        self.edge = np.array(self._edge, dtype=object)
        self.edge_code = np.array([self.edges[e] for e in self._edge], dtype=np.int32)  # into edges.words
        self.index = np.array(self._index, dtype=np.int64)
        self.left = np.array(self._left, dtype=bool)
        self.right = np.array(self._right, dtype=bool)
        self.side = self.left | self.right
        self.limit = np.array(self._limit)
        self[lane] = row
        return row

    def codes(self, lanes: Sequence[str]) -> np.ndarray:
        return np.fromiter(map(self.__getitem__, lanes), dtype=np.intp, count=len(lanes))

    def refresh(self, rows) -> None:
        """Re-read the legal limit of the lanes `rows` (a set of rows: speed signs change limits over time)."""
        get, ids, limit = self.calls.lane_max_speed, self.ids, self.limit
        for r in rows:
            if ids[r]:
                limit[r] = get(ids[r])


class LaneWatch:
    """The hosts' lane IDs after a step: getLaneID per host, or, while nothing has moved between
    lanes, the last step's, known from one lane.getLastStepVehicleIDs per lane.

    SUMO lists each vehicle on exactly one lane, the one getLaneID names (the lane its front is on;
    a vehicle overlapping a lane behind or beside is not on that lane's list).  So if every lane
    that held a host lists the same vehicles in the same order as at the last read, every host is
    still on its lane.  Any change on those lanes -- a host or any other car entering, leaving,
    passing or changing lanes -- reads every host again.  Watching pays on a string (two lane lists
    instead of a thousand reads); it is not done for fewer than `MIN_HOSTS` hosts, nor while the
    lanes list many more vehicles than hosts (dense traffic: the lists would change at almost
    every step), nor while a host is on no lane (teleporting).  tests/test_lane_watch.py checks
    the lanes against getLaneID at every step of overtaking traffic that crosses edges and
    changes lanes."""

    MIN_HOSTS = 16
    MAX_PER_HOST = 2  # watched only while the lanes list at most this many vehicles per host
    RETRY = 64  # steps before watching is tried again after MAX_PER_HOST stopped it

    def __init__(self, calls: Calls, ids: Sequence[str]):
        self.calls = calls
        self.ids = list(ids)
        self.on = len(self.ids) >= self.MIN_HOSTS
        self.lanes: list[str] | None = None  # the hosts' lanes at the last read
        self.lists: dict[str, tuple] = {}  # lane -> the vehicles it listed then ({}: not watching)
        self._wait = 0  # steps until watching may be tried again
        self.reads = 0  # steps that read every host (a measure for tests and benchmarks)

    def read(self) -> tuple[list[str], bool]:
        """(the hosts' lane IDs, whether they are the last read's: the same list object)."""
        c = self.calls
        now = None
        if self.lists:
            get = c.lane_vehicles
            now = {lane: get(lane) for lane in self.lists}
            if now == self.lists:
                return self.lanes, True
        lanes = list(map(c.lane_id, self.ids))
        self.reads += 1
        same = lanes == self.lanes
        if same:
            lanes = self.lanes
        else:
            self.lanes = lanes
        if self.on:
            self._watch(lanes, now or {})
        return lanes, same

    def _watch(self, lanes: list[str], now: dict[str, tuple]) -> None:
        """Watch the lanes `lanes` from here on (their lists: those of `now`, read already, or read)."""
        self.lists = {}
        if self._wait > 0:
            self._wait -= 1
        elif "" not in now and "" not in lanes:
            get = self.calls.lane_vehicles
            lists = {lane: now[lane] if lane in now else get(lane) for lane in set(lanes)}
            if sum(map(len, lists.values())) <= self.MAX_PER_HOST * len(lanes):
                self.lists = lists
            else:
                self._wait = self.RETRY


class Sensors:
    """Reads the hosts' sensors (and the other vehicles' log values) from a running SUMO into Snapshots."""

    def __init__(self, api: Any, calls: Calls, host_ids: Sequence[str], *, radar_range: np.ndarray,
                 min_gap: np.ndarray, facts: RoadFacts, neighbor_radar: bool, other_range: float,
                 dynamic_limits: bool = True):
        self.api = api
        self.c = calls
        self.ids = list(host_ids)
        self.id_set = frozenset(self.ids)  # hosts taken over from the demand keep their IDs (traffic.penetration)
        self.n = len(self.ids)
        self.ids_obj = np.array(self.ids, dtype=object)
        self.pos = {vid: i for i, vid in enumerate(self.ids)}  # host ID -> string position
        self.pos[""] = -2
        self.vids = Vocabulary(self.ids + [""])  # the leader column's codes: host i is code i, then "", others
        self._no_leader = self.n
        self.radar_range = np.asarray(radar_range, float)
        self._ranges = self.radar_range.tolist()
        self.min_gap = np.asarray(min_gap, float)
        self.facts = facts
        self.neighbor_radar = neighbor_radar
        self.other_range = float(other_range)
        self.lanes = LaneTable(calls, facts)
        self.watch = LaneWatch(calls, self.ids)
        # False when nothing can change a lane's limit during the run (no speed sign, no additional
        # file but cosim's): each lane's limit is then read once, when it is first seen
        self.dynamic_limits = dynamic_limits
        self._width: dict[str, float] = {}  # m, vehicle and lane widths (constant) for _entering
        self._gps_lane = np.full(self.n, -1, dtype=np.intp)  # lane row of the cached look-ahead
        self._gps_next = np.full(self.n, math.inf)  # m/s, next different limit
        self._gps_at = np.full(self.n, math.inf)  # m, odometer reading where it starts
        # the hosts' lanes of the last step, their rows, and what the snapshot took from them (v_limit,
        # edge, lane, next_limit): reused while no host changes lanes (and limits and look-ahead cannot change)
        self._lane_codes = np.empty(0, dtype=np.intp)
        self._lane_view: tuple | None = None
        self._min_gap_of: dict[str, float] = {}
        self._others_named: dict[tuple, tuple] = {}  # (IDs, roles, leaders) -> their (read-only) object arrays
        self._zeros = np.zeros(self.n)
        self._no_speeds = np.full(self.n, math.nan)  # templates: no leader's speed, no leader's code
        self._no_leaders = np.full(self.n, self._no_leader, dtype=np.intp)
        self._side: list[int] = []  # the hosts on a lane with a lane beside it (getNeighbors)
        self._last_lid: list[str] | None = None  # the hosts' leader IDs of the last step, and what they say
        self._leader_ids: tuple = ()
        self._others_lanes: dict[tuple, tuple] = {}  # the others' lane rows -> their (edge, lane, v_limit)

    # ------------------------------------------------------------------ reads
    def speeds(self) -> np.ndarray:
        """m/s, the hosts' speeds (the one getSpeed of each host this step)."""
        return np.fromiter(map(self.c.speed, self.ids), dtype=float, count=self.n)

    def speeds_of(self, vids, present, read: dict[str, float]) -> np.ndarray:
        """m/s, the speeds of other vehicles, NaN for those no longer in the network.  `read` gets the
        speeds read ({ID: m/s}, the present vehicles only): the same step's `snapshot(speeds=read)`
        takes them instead of reading them again."""
        get = self.c.speed
        if type(vids) is np.ndarray:  # (a list iterates faster than an object array)
            vids = vids.tolist()
        for v in vids:
            if v in present:
                read[v] = get(v)
        return np.array([read.get(v, math.nan) for v in vids], dtype=float)

    def snapshot(self, t: float, v: np.ndarray, flags, *, refresh_gps: bool,
                 others: Sequence[tuple[str, str]] | None = None, traffic: str = "none",
                 speeds: dict[str, float] | None = None) -> Snapshot:
        """The hosts' Snapshot at t from their speeds v (read by `speeds`), and the other vehicles when
        `others` (the scripted actors present, (ID, role)) is given; `traffic` adds traffic vehicles:
        "leaders" (those a host follows), "all" or "none".  `speeds`: other vehicles' speeds already
        read at t ({ID: m/s}, `speeds_of`), which are not read again (the dict is added to)."""
        c, n, ids = self.c, self.n, self.ids
        lane_ids, same_lanes = self.watch.read()  # (same_lanes: the usual step, no host changed lanes)
        x = np.fromiter(map(c.distance, ids), dtype=float, count=n)
        radar = list(map(c.leader, ids, self._ranges))
        if same_lanes:
            codes = self._lane_codes
        else:
            codes = self.lanes.codes(lane_ids)
            codes.flags.writeable = False
            self._lane_codes = codes
            self._side = self.lanes.side[codes].nonzero()[0].tolist()  # the hosts with a lane beside theirs

        # --- radar: getLeader's gap excludes the host's minGap; add it back for the true bumper gap
        lid = list(map(_first, radar))
        gap = np.fromiter(map(_second, radar), dtype=float, count=n) + self.min_gap  # (cheaper than zip(*radar))
        lane_of: dict[str, str] = {}  # other vehicles' lanes read at t (the neighbour radar, then the log)
        if self.neighbor_radar and self._side:
            self._neighbours(self._side, codes, lid, gap, lane_of)
        if lid != self._last_lid:  # the hosts' leaders change rarely: what their IDs say, once
            pos = np.array(list(map(self.pos.get, lid, repeat(-1))), dtype=np.intp)
            is_host, is_other = pos >= 0, pos == -1
            # a leader at all, a host, another vehicle; the host's index (0 for others), its code; whether
            # any leader is a host; the hosts whose leader is another vehicle
            self._leader_ids = (pos != -2, is_host, is_other, np.maximum(pos, 0), np.where(is_host, pos, self._no_leader),
                                bool(np.count_nonzero(is_host)), is_other.nonzero()[0].tolist())
            self._last_lid = lid
        seen, is_host, is_other, host_at, host_code, any_host, other_at = self._leader_ids
        in_range = (gap <= self.radar_range) & seen  # (an in-place &= costs more on a few hosts)
        n_in = np.count_nonzero(in_range)
        if n_in < n:  # (every host sees its leader in range: gap stays as it is)
            gap = np.where(in_range, gap, np.inf)
        if any_host:
            host_leader = in_range & is_host
            v_leader = np.where(host_leader, v[host_at], np.nan)
            leader = np.where(host_leader, host_code, self._no_leader)  # codes into self.vids
        else:  # no host follows a host: filled in below where the leader is in range
            v_leader = self._no_speeds.copy()  # (a copy of a template costs less than np.full)
            leader = self._no_leaders.copy()
        foreign = other_at if n_in == n else (in_range & is_other).nonzero()[0].tolist()
        speed_of: dict[str, float] = {} if speeds is None else speeds
        for i in foreign:  # leaders that are not hosts (lead, cut-ins, traffic): one read each
            vid = lid[i]
            if vid not in speed_of:
                speed_of[vid] = c.speed(vid)
            leader[i] = self.vids[vid]
            v_leader[i] = speed_of[vid]

        # --- the other vehicles to log
        other = None
        if others is not None:
            vids = [vid for vid, _ in others]
            roles = [role for _, role in others]
            if traffic == "leaders" and foreign:
                new = {lid[i] for i in foreign}
                new.difference_update(vids)  # (usually empty: the lead or a cut-in)
                extra = [vid for vid in sorted(new) if not vid.startswith(("host", "lead", "cut_in"))
                         and vid not in self.id_set] if new else []
            elif traffic == "all":
                extra = [vid for vid in self.api.vehicle.getIDList()
                         if not vid.startswith(("host", "lead", "cut_in")) and vid not in self.id_set]
            else:
                extra = []
            if extra:
                vids += extra
                roles += ["traffic"] * len(extra)
            other = self._others(vids, roles, v, speed_of, lane_of)

        # --- GPS: the lane's limit, and the next different limit ahead (looked up when the lane changes)
        if self.dynamic_limits:
            occupied = set(codes.tolist())
            if other is not None:
                occupied.update(other[1])
            self.lanes.refresh(occupied)
        lanes = self.lanes
        if same_lanes and not self.dynamic_limits and not refresh_gps and self._lane_view is not None:
            # nothing of the lanes changed: the same (read-only) arrays as the step before
            v_limit, edge, lane, next_limit = self._lane_view
        else:
            v_limit = lanes.limit[codes]
            stale = (codes != self._gps_lane).nonzero()[0] if not refresh_gps else np.arange(n)
            for i in stale.tolist():
                self._gps_next[i], self._gps_at[i] = self._look_ahead(ids[i], lane_ids[i], float(v_limit[i]),
                                                                      float(x[i]))
            self._gps_lane = codes
            edge, lane, next_limit = Labels(lanes.edge_code[codes], lanes.edges.words), lanes.index[codes], self._gps_next.copy()
            for a in (v_limit, edge.codes, lane, next_limit):
                a.flags.writeable = False
            self._lane_view = (v_limit, edge, lane, next_limit)
        grade = np.radians(np.fromiter(map(c.slope, ids), dtype=float, count=n)) if self.facts.elevation else self._zeros

        snap = Snapshot(t=t, v=v, gap=gap, leader=Labels(leader, self.vids.words), v_leader=v_leader,
                        v_limit=v_limit, next_limit=next_limit, next_limit_dist=self._gps_at - x,
                        grade=grade, flat=flags.flat.copy(), set=flags.set.copy(), fault=flags.fault.copy(),
                        x=x, edge=edge, lane=lane)
        if other is not None:
            o, o_rows = other
            key = tuple(o_rows)
            cols = self._others_lanes.get(key)  # the same few lanes step after step: read-only arrays, once
            if cols is None or self.dynamic_limits:
                o_codes = np.array(o_rows, dtype=np.intp)
                cols = (lanes.edge[o_codes], lanes.index[o_codes], lanes.limit[o_codes])
                if not self.dynamic_limits:  # a lane's limit never changes: keep them
                    if len(self._others_lanes) > 64:
                        self._others_lanes.clear()
                    for a in cols:
                        a.flags.writeable = False
                    self._others_lanes[key] = cols
            o.edge, o.lane, o.v_limit = cols
            snap.others = o
        return snap

    def _neighbours(self, side: list[int], codes: np.ndarray, lid: list, gap: np.ndarray,
                    lane_of: dict[str, str]) -> None:
        """A car in the next lane whose body already overlaps the host's lane is seen by the radar too.
        `lane_of` gets the lanes it reads ({ID: lane ID})."""
        nb, modes, ids, min_gap = self.c.neighbors, self.lanes.modes, self.ids, self.min_gap
        for i in side:
            vid = ids[i]
            best_id, best = (lid[i], gap[i]) if lid[i] else ("", math.inf)
            found = False
            for mode in modes[codes[i]]:  # 2: left-ahead, 3: right-ahead, where there is such a lane
                for nid, dist in nb(vid, mode):
                    g = dist + min_gap[i]
                    if g < best and self._entering(nid, mode, lane_of):
                        best_id, best, found = nid, g, True
            if found or not lid[i]:
                lid[i] = best_id
                gap[i] = best

    def _entering(self, nid: str, mode: int, lane_of: dict[str, str]) -> bool:
        """A neighbour whose body already overlaps the host's lane (it is changing into it)."""
        V, widths = self.api.vehicle, self._width
        lat = V.getLateralLanePosition(nid)
        lane = lane_of.get(nid)
        if lane is None:
            lane = lane_of[nid] = self.c.lane_id(nid)
        half = widths.get(lane)
        if half is None:
            half = widths[lane] = 0.5 * self.api.lane.getWidth(lane)
        w = widths.get(nid)
        if w is None:
            w = widths[nid] = 0.5 * V.getWidth(nid)
        return (lat - w < -half) if mode == 2 else (lat + w > half)

    def _look_ahead(self, vid: str, lane: str, limit: float, odo: float) -> tuple[float, float]:
        """(next different limit m/s, odometer m where it starts) along the host's best lanes; inf when none."""
        if lane.startswith(":") or lane == "":
            return math.inf, math.inf
        api = self.api
        for info in api.vehicle.getBestLanes(vid):
            if info[0] != lane:
                continue
            for ln in info[5][1:]:
                lim = api.lane.getMaxSpeed(ln)
                if abs(lim - limit) > 1e-6:
                    d = api.vehicle.getDrivingDistance(vid, api.lane.getEdgeID(ln), 0.0, int(ln.rsplit("_", 1)[1]))
                    if d >= 0:
                        return lim, odo + d
                    break
            break
        return math.inf, math.inf

    def _others(self, vids: list[str], roles: list[str], v_hosts: np.ndarray, speed_of: dict[str, float],
                lane_of: dict[str, str]):
        """Others (edge, lane and limit filled in by the caller) and their lane rows.  `speed_of` and
        `lane_of`: what was read at t already ({ID: m/s}, {ID: lane ID})."""
        c, lanes, pos = self.c, self.lanes, self.pos
        m = len(vids)
        nan = math.nan
        v, x, gap, v_leader = [nan] * m, [nan] * m, [nan] * m, [nan] * m
        leader, rows = [""] * m, [0] * m
        for j, vid in enumerate(vids):
            v[j] = speed_of[vid] if vid in speed_of else c.speed(vid)
            x[j] = c.distance(vid)
            rows[j] = lanes[lane_of[vid] if vid in lane_of else c.lane_id(vid)]
            lead, g = c.leader(vid, self.other_range)
            if lead:
                mg = self._min_gap_of.get(vid)
                if mg is None:
                    mg = self._min_gap_of[vid] = self.api.vehicle.getMinGap(vid)
                p = pos.get(lead, -1)
                gap[j] = g + mg
                leader[j] = lead
                v_leader[j] = v_hosts[p] if p >= 0 else (speed_of[lead] if lead in speed_of else c.speed(lead))
        num = np.array((v, x, gap, v_leader), dtype=float)  # (4, m), m = 0 included
        # the same few vehicles (and leaders) step after step: their ID, role and leader arrays once
        key = (tuple(vids), tuple(roles), tuple(leader))
        named = self._others_named.get(key)
        if named is None:
            if len(self._others_named) > 64:
                self._others_named.clear()
            named = self._others_named[key] = (np.array(vids, dtype=object), np.array(roles, dtype=object),
                                               np.array(leader, dtype=object))
            for a in named:
                a.flags.writeable = False
        o = Others(vehicle=named[0], role=named[1], v=num[0], x=num[1], edge=None, lane=None, gap=num[2],
                   leader=named[2], v_leader=num[3], v_limit=None)
        return o, rows


__all__ = ["LaneTable", "RoadFacts", "Sensors", "road_facts"]
