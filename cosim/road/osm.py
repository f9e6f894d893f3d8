"""The OpenStreetMap motorway networks shipped in the eclipse-sumo wheel, as data.

Two networks of SUMO's "game" folder (``<sumo.SUMO_HOME>/tools/game/``) are used.  They are
located through the installed package and never copied into the repository:

* ``A10KW``: the A10 (Berliner Ring) near Koenigs Wusterhausen, with its passenger and truck demand;
* ``highway``: a motorway near Bremen with an on-ramp merge (limits 70/80/120/160 km/h) and a demand
  of 7,500 veh/h on the motorway plus about 600 veh/h on the ramp.

For each network this module gives (:class:`OsmNetwork`):

* its net file and the demand files that ship beside it (:class:`DemandFile`): vehicle counts,
  departure spans, flows and their rates, and how many vehicles drive each named route;
* its usable routes for a host string (:class:`Route`).  These are the long continuous routes along
  the motorway in each direction, and the on-ramp routes into it.  A route is named by data
  (``a10_east``, ``bremen_ramp``, ...) and anchored by its first and last edge.  Its edge list is
  derived from the network with sumolib's router, and checked edge by edge against the net's
  connections.  Its length, lanes, legal limits (by position along the route), merges, diverges,
  lane drops and junctions are all read from the net.

The result is computed once per set of input files and cached as JSON in the per-user cache folder
(:func:`cosim.road.networks.cache_root`, sub-folder ``osm/``).  The key is a sha256 of the net and
demand files, sumolib's version, the route specifications and this module's source.

Hosts can be drawn from the demand's own vehicles:

* :func:`pick_hosts` draws an exact share of the vehicles listed in route files, deterministically
  for a seed;
* :func:`is_host` is a per-ID rule for vehicles only known at run time (flows, ``--scale`` clones).

Positions along a route are in metres from the start of its first edge.  They include the
junction passages (SUMO's internal lanes), so they agree with libsumo's ``getDrivingDistance``.
Speeds are in m/s.  km/h appear only in the text tables.

This module does not import libsumo.  sumolib is imported lazily inside functions.  It has no
import-time side effects and no module-level mutable state.

Licence of the data: the networks are OpenStreetMap data, (c) OpenStreetMap contributors, ODbL-1.0.
The eclipse-sumo wheel ships them (SUMO: EPL-2.0 OR GPL-2.0-or-later).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, NamedTuple, Sequence

from .networks import OSM_LICENCE, NetworkError, NetworkInfo, cache_root, sumo_home

_FORMAT = 1  # bump when the cached JSON changes; it is part of the cache key
KMH = 3.6  # (km/h) / (m/s)
MIN_SHARED_M = 500.0  # m: a demand vehicle belongs to the named route it shares most length with, if >= this


# ------------------------------------------------------------------------------------------- data


class Span(NamedTuple):
    """A quantity that holds over a stretch of a route: [start_m, end_m), value."""

    start_m: float  # m along the route
    end_m: float  # m along the route
    value: float  # lanes (a count) or a limit (m/s)


@dataclass(frozen=True)
class Merge:
    """Another edge joins the route: an on-ramp (or a motorway) feeding a route edge."""

    at_m: float  # m along the route where the joining edge's lanes start (start of `edge`)
    edge: str  # the route edge that is joined
    from_edge: str  # the joining edge
    lanes: tuple[int, ...]  # lane indices of `edge` the joining traffic enters (0 = rightmost)
    accel_lane_m: float  # m: length of the joining lane(s) that end on `edge` (0 if they continue)


@dataclass(frozen=True)
class Diverge:
    """An edge leaves the route: an off-ramp."""

    at_m: float  # m along the route where `edge` ends and the off-ramp begins
    edge: str  # the route edge
    to_edge: str  # the off-ramp
    lanes: tuple[int, ...]  # lane indices of `edge` that lead into the off-ramp


@dataclass(frozen=True)
class LaneDrop:
    """Lanes of a route edge that do not continue on the route (they end, or only lead off it)."""

    at_m: float  # m along the route where the lanes end (end of `edge`)
    edge: str
    lanes: tuple[int, ...]  # lane indices of `edge` with no connection to the next route edge
    kind: str  # "merge" (an acceleration or zipper lane ends: change left before it) or "exit" (leads off)


@dataclass(frozen=True)
class Junction:
    """A junction the route passes through."""

    at_m: float  # m along the route where the passage starts (end of the edge before)
    id: str
    type: str  # SUMO's junction type: priority, traffic_light, zipper, ...
    length_m: float  # m: length of the internal lane(s) driven through it
    speed_mps: float  # m/s: SUMO's speed on that internal lane (netconvert's, not a legal limit)


@dataclass(frozen=True)
class Route:
    """A usable route of a network for a host string, with everything a host meets along it."""

    name: str  # stable name, e.g. "a10_east"
    network: str  # "A10KW" or "highway"
    description: str
    edges: tuple[str, ...]  # edge IDs in driving order
    edge_start_m: tuple[float, ...]  # m along the route where each edge starts
    length_m: float  # m, from the start of the first edge to the end of the last, junctions included
    heading_deg: float  # compass bearing from the route's first point to its last (0 = north, 90 = east)
    lanes: tuple[Span, ...]  # lane count along the route (an edge's count holds to the next edge)
    limits: tuple[Span, ...]  # legal limit (m/s) along the route; a junction keeps the limit of the edge before
    merges: tuple[Merge, ...]
    diverges: tuple[Diverge, ...]
    drops: tuple[LaneDrop, ...]
    junctions: tuple[Junction, ...]
    through_lanes: tuple[tuple[tuple[int, int], ...], ...]  # per edge but the last: (lane, next edge's lane)

    @property
    def traffic_lights(self) -> tuple[Junction, ...]:
        return tuple(j for j in self.junctions if j.type.startswith("traffic_light"))

    def limit_at(self, pos_m: float) -> float:
        """The legal limit (m/s) at `pos_m` along the route."""
        return _span_value(self.limits, pos_m)

    def lanes_at(self, pos_m: float) -> int:
        return int(_span_value(self.lanes, pos_m))

    def edge_at(self, pos_m: float) -> tuple[str, float]:
        """(edge, position on it) at `pos_m` along the route; inside a junction, the edge after it at 0."""
        if not 0.0 <= pos_m <= self.length_m:
            raise ValueError(f"{pos_m} m is outside route {self.name} (0-{self.length_m} m)")
        k = max(i for i, s in enumerate(self.edge_start_m) if s <= pos_m)
        return self.edges[k], pos_m - self.edge_start_m[k]

    def position(self, edge: str, pos_on_edge: float) -> float:
        """m along the route of `pos_on_edge` on route edge `edge`."""
        return self.edge_start_m[self.edges.index(edge)] + pos_on_edge


@dataclass(frozen=True)
class Flow:
    """A <flow> of a demand file."""

    id: str  # SUMO names its vehicles "<id>.<n>", n = 0, 1, ...
    vtype: str
    begin_s: float
    end_s: float
    kind: str  # how the rate is given: "vehsPerHour", "period", "probability" (per second) or "number"
    veh_per_hour: float  # the (mean) rate it gives
    edges: tuple[str, ...]  # its route (for from/to flows: the fastest path, as SUMO's router would take)
    route: str  # the named route it drives ("" if none)


@dataclass(frozen=True)
class DemandFile:
    """A route file shipped beside a network."""

    name: str  # file name, relative to the network's folder
    path: Path  # inside the installed eclipse-sumo wheel
    vehicles: int  # explicit <vehicle>/<trip> elements
    flows: tuple[Flow, ...]
    begin_s: float  # earliest departure (or flow begin)
    end_s: float  # latest departure (or flow end)
    veh_per_hour: float  # explicit vehicles / their departure span + the flows' rates
    vtypes: tuple[tuple[str, str, str], ...]  # (vType id, vClass, speedFactor as written or "")
    per_route: tuple[tuple[str, int], ...]  # (route name, explicit vehicles driving it), every named route
    description: str

    @property
    def wheel_name(self) -> str:
        """The name relative to tools/game/, as a scenario's traffic.wheel_route_files takes it."""
        return f"{self.path.parent.name}/{self.name}"


@dataclass(frozen=True)
class DemandVehicle:
    """One explicit vehicle of a demand file."""

    id: str
    vtype: str
    depart_s: float
    route: str  # the named route it shares the most length with ("" if under MIN_SHARED_M)
    shared_m: float  # m of edges it shares with that route (its edges' lengths, junctions excluded)
    file: str  # its demand file's name


@dataclass(frozen=True)
class OsmNetwork:
    name: str  # "A10KW" or "highway"
    title: str
    net_file: Path
    demand: tuple[DemandFile, ...]
    routes: tuple[Route, ...]
    traffic_lights: tuple[str, ...]  # every traffic light of the net
    sumo_args: tuple[str, ...]  # options this network needs in cosim (see _SPECS)
    notes: tuple[str, ...]
    licence: str

    def route(self, name: str) -> Route:
        for r in self.routes:
            if r.name == name:
                return r
        raise NetworkError(f"{self.name}: unknown route {name!r}; routes: {', '.join(r.name for r in self.routes)}")

    def demand_file(self, name: str) -> DemandFile:
        for d in self.demand:
            if d.name == name or d.wheel_name == name:
                return d
        raise NetworkError(f"{self.name}: no demand file {name!r}; files: {', '.join(d.name for d in self.demand)}")


# ---------------------------------------------------------------------------------------- the specs


@dataclass(frozen=True)
class _RouteSpec:
    name: str
    first: str  # first edge
    last: str  # last edge
    description: str


@dataclass(frozen=True)
class _DemandSpec:
    name: str
    description: str


@dataclass(frozen=True)
class _NetSpec:
    name: str
    folder: str  # under tools/game/
    net: str
    title: str
    routes: tuple[_RouteSpec, ...]
    demand: tuple[_DemandSpec, ...]
    sumo_args: tuple[str, ...]
    notes: tuple[str, ...]


# The demand descriptions quote A10KW/build.sh (randomTrips.py with --seed 42, 0-1800 s, "-p"
# the period in s, a speed exponent of 100 for "motorway only" demand).
_SPECS: tuple[_NetSpec, ...] = (
    _NetSpec(
        "A10KW", "A10KW", "osm.net.xml",
        "A10 (Berliner Ring) near Koenigs Wusterhausen, from OpenStreetMap",
        (
            _RouteSpec("a10_east", "264306385", "264308376",
                       "main carriageway, east-south-east: an exit lane and off-ramp, then an on-ramp merge"),
            _RouteSpec("a10_west", "290296351", "264308373",
                       "main carriageway, west-north-west: an exit lane and off-ramp, then an on-ramp merge"),
            _RouteSpec("a10_east_ramp", "-24498410#1", "264308376",
                       "on-ramp (70 -> 80 km/h) merging into a10_east (100 km/h) over a 195 m acceleration lane"),
            _RouteSpec("a10_west_ramp", "151495020", "264308373",
                       "on-ramp (70 -> 80 km/h) merging into a10_west (100 km/h) over a 173 m acceleration lane"),
        ),
        (
            _DemandSpec("osm.passenger_mw.rou.xml", "motorway passenger cars (randomTrips -p 0.7)"),
            _DemandSpec("osm.truck_mw.rou.xml", "motorway trucks (randomTrips -p 4.0)"),
            _DemandSpec("osm.passenger_mwb.rou.xml", "more motorway passenger cars from 100 s (randomTrips -p 1.6)"),
            _DemandSpec("osm.truck_mwb.rou.xml", "more motorway trucks from 100 s (randomTrips -p 3.0)"),
            _DemandSpec("osm.passenger.rou.xml", "background passenger cars on all roads (randomTrips -p 1)"),
            _DemandSpec("osm.truck.rou.xml", "background trucks on all roads (randomTrips -p 10)"),
            _DemandSpec("extra.rou.xml", "two ramp flows (one car per 8 s each) from local roads, through a "
                                         "traffic light, onto the motorway"),
        ),
        ("--ignore-route-errors", "true"),
        (
            ("Every motorway edge carries 100 km/h; only the ramps are slower (50-80 km/h), so a limit "
             "change for a host on a10_east/a10_west needs a run-time sign (lane.setMaxSpeed or a "
             "variableSpeedSign)."),
            "Both traffic lights are on local roads before the ramps; no named route passes one.",
            "The lane indices shift where a lane is added on the right: see Route.through_lanes.",
        ),
    ),
    _NetSpec(
        "highway", "highway", "highway.net.xml",
        "motorway near Bremen with an on-ramp merge (SUMO's 'Highway Ramp' game), from OpenStreetMap",
        (
            _RouteSpec("bremen_main", "145354574", "153177820",
                       "main carriageway, east-north-east, 160 km/h; the on-ramp's acceleration lane runs from 827 to 1040 m"),
            _RouteSpec("bremen_ramp", "153180751", "153177820",
                       "on-ramp at 70 km/h, traffic light J2, zipper 2 -> 1 lanes at 120 km/h, then a 213 m "
                       "acceleration lane into bremen_main at 160 km/h"),
            _RouteSpec("bremen_nw", "153180750", "4086683",
                       "the other, 2-lane motorway, north-west, 120 km/h; no shipped demand"),
            _RouteSpec("bremen_se", "35136848", "153189949",
                       "the other, 2-lane motorway, south-east, 120 km/h; no shipped demand"),
        ),
        (
            _DemandSpec("highway.rou.xml", "a motorway flow of 7500 veh/h and an on-ramp flow of "
                                           "probability 0.167 per second"),
        ),
        # J2's program is 2 s yellow, 10000 s red, 2 s yellow, 10000 s green: the game's player
        # opens the ramp.  Without this option the ramp is closed for the first 10002 s.
        ("--tls.all-off", "true"),
        (
            ("Traffic light J2 on the ramp is red from 2 s to 10002 s (the game's player switches it); "
             "cosim switches it off with --tls.all-off (J2 is the net's only traffic light)."),
            "Edge E0 (added by hand, no OSM type) carries the acceleration lane: lane 0, 213 m, no successor.",
            "The demand's routes end on 191842213, 925 m before the end of bremen_main.",
        ),
    ),
)


# --------------------------------------------------------------------------------------- public API


def available() -> list[str]:
    """The names of the OSM networks."""
    return [s.name for s in _SPECS]


def route_names() -> list[str]:
    """The names of all usable routes, network by network."""
    return [r.name for s in _SPECS for r in s.routes]


def osm_network(name: str, *, cache_dir: Path | None = None) -> OsmNetwork:
    """The OSM network `name` with its demand and routes, from the cache or computed and cached.

    `cache_dir` is the networks cache folder (default :func:`cosim.road.networks.cache_root`); the
    data goes into its ``osm/`` sub-folder.  Raises NetworkError for an unknown name, a file
    missing from the wheel, or a route that the net does not connect.
    """
    spec = _spec(name)
    folder = sumo_home() / "tools" / "game" / spec.folder
    net_file = folder / spec.net
    files = [net_file] + [folder / d.name for d in spec.demand]
    for f in files:
        if not f.is_file():
            raise NetworkError(f"{spec.name}: {f} not found in the eclipse-sumo package")
    key = _cache_key(spec, files)
    path = cache_root(cache_dir) / "osm" / f"{spec.name}-{key[:16]}.json"
    data = _read_cache(path, key)
    if data is None:
        data = _compute(spec, net_file, folder)
        _write_cache(path, key, data)
    return _from_dict(data, folder)


def all_networks(*, cache_dir: Path | None = None) -> list[OsmNetwork]:
    return [osm_network(n, cache_dir=cache_dir) for n in available()]


def find_route(route_name: str, *, cache_dir: Path | None = None) -> Route:
    """The route `route_name` of whichever OSM network has it."""
    for s in _SPECS:
        if any(r.name == route_name for r in s.routes):
            return osm_network(s.name, cache_dir=cache_dir).route(route_name)
    raise NetworkError(f"unknown route {route_name!r}; routes: {', '.join(route_names())}")


def network_info(route_name: str, *, cache_dir: Path | None = None) -> NetworkInfo:
    """A :class:`cosim.road.networks.NetworkInfo` whose main route is `route_name` (for the bridge)."""
    r = find_route(route_name, cache_dir=cache_dir)
    net = osm_network(r.network, cache_dir=cache_dir)
    limits = tuple(sorted({round(s.value, 6) for s in r.limits}))
    per_edge = tuple(r.lanes_at(s) for s in r.edge_start_m)
    return NetworkInfo(net.name, "osm", net.net_file, r.edges, (), r.length_m, per_edge, limits, net.licence)


def demand_sumo_args(net: OsmNetwork, files: Sequence[str], scale: float = 1.0) -> list[str]:
    """SUMO options for a run on `net` with the demand `files` (names of net.demand) at `scale`.

    SUMO's ``--scale F`` scales every demand file: F = 2 adds one clone per vehicle (ID suffix
    ``.1``, inserted at the same time and place, so it departs when there is room), F = 0.5 drops
    each vehicle with probability 1/2 (drawn from ``--seed``).  Flows are scaled the same way.
    """
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise NetworkError(f"demand scale must be a number > 0, not {scale!r}")
    paths = [str(net.demand_file(f).path) for f in files]
    args = ["-n", str(net.net_file)]
    if paths:
        args += ["-r", ",".join(paths)]
    if scale != 1.0:
        args += ["--scale", repr(float(scale))]
    return args + list(net.sumo_args)


def demand_vehicles(net: OsmNetwork, files: Sequence[str] | None = None) -> list[DemandVehicle]:
    """The explicit vehicles of the demand `files` (default: all of net.demand), by departure then ID."""
    import sumolib  # noqa: PLC0415  (lazy)

    chosen = [net.demand_file(f) for f in files] if files is not None else list(net.demand)
    sn = sumolib.net.readNet(str(net.net_file))
    routes = {r.name: r for r in net.routes}
    out = []
    for d in chosen:
        root = _parse(d.path)
        named = {r.get("id"): tuple(r.get("edges", "").split()) for r in root.findall("route")}
        for v in root:
            if v.tag not in ("vehicle", "trip"):
                continue
            name, shared = _best_route(_vehicle_edges(v, named, sn), routes, sn)
            out.append(DemandVehicle(v.get("id"), v.get("type", "DEFAULT_VEHTYPE"), float(v.get("depart")),
                                     name, round(shared, 3), d.name))
    out.sort(key=lambda v: (v.depart_s, v.id))
    return out


def pick_hosts(vehicles: Sequence[DemandVehicle], rate: float, seed: int, *, route: str | None = None,
               begin_s: float = 0.0, end_s: float = math.inf) -> tuple[str, ...]:
    """Draw a share `rate` (0..1) of `vehicles` as hosts, deterministically for `seed`.

    Only vehicles departing in [begin_s, end_s), and on the named `route` if given, are eligible.
    Exactly round(rate * eligible) of them are hosts: the first ones of one random permutation of
    the eligible vehicles (numpy's default_rng(seed)).  So for one seed the hosts at a lower rate
    are a subset of those at a higher rate, and a penetration sweep changes nothing but the share.
    The IDs come back in departure order.
    """
    import numpy as np  # noqa: PLC0415

    if not (isinstance(rate, (int, float)) and 0.0 <= rate <= 1.0):
        raise ValueError(f"penetration rate must be in [0, 1], not {rate!r}")
    pool = [v for v in vehicles if begin_s <= v.depart_s < end_s and (route is None or v.route == route)]
    n = int(round(rate * len(pool)))
    if n == 0:
        return ()
    order = np.random.default_rng(seed).permutation(len(pool))[:n]
    return tuple(pool[i].id for i in sorted(int(i) for i in order))


def is_host(vehicle_id: str, rate: float, seed: int) -> bool:
    """A per-ID host rule for vehicles known only at run time (flows, ``--scale`` clones).

    True when sha256(f"{seed}:{vehicle_id}"), read as a fraction in [0, 1), is below `rate`:
    deterministic across processes and independent of when the vehicle departs, so every variant
    of a scenario gets the same hosts, and the hosts at a lower rate are a subset of those at a
    higher one.  Over N vehicles the share is binomial(N, rate)/N.
    """
    h = hashlib.sha256(f"{seed}:{vehicle_id}".encode()).digest()
    return int.from_bytes(h[:8], "big") / 2.0**64 < rate


PLATOON_MAX_GAP = 150.0  # m: a taken-over host's follower farther behind than this is no platoon (a 150 m radar)


def front_car(cars: Sequence[tuple[str, float]], at_m: float) -> str | None:
    """The car of `cars` (ID, front position on one lane in m) nearest at or behind `at_m`; None if none."""
    behind = [(pos, vid) for vid, pos in cars if pos <= at_m]
    return max(behind)[1] if behind else None


def platoon(front: str, follower_of: Callable[[str], tuple[str, float] | None], count: int, *,
            max_gap: float = PLATOON_MAX_GAP) -> tuple[str, ...]:
    """`count` cars that follow one another in one lane, front first: `front`, its follower, that
    one's follower, and so on (hosts.placement = "take_over").

    `follower_of(vid)` is SUMO's follower of a car as (ID, gap m), or None when there is none
    (libsumo's ``vehicle.getFollower``).  Raises ValueError when the chain breaks before `count`
    cars: no follower, one farther than `max_gap` (m) behind, or a car seen twice.  Pure: the
    lookup is passed in, so the rule is tested without SUMO."""
    if count < 1:
        raise ValueError(f"a platoon needs at least one car, not {count}")
    out = [front]
    while len(out) < count:
        f = follower_of(out[-1])
        if f is None or not f[0]:
            raise ValueError(f"only {len(out)} of {count} cars follow one another behind {front}: "
                             f"{out[-1]} has no follower")
        vid, gap = f
        if gap > max_gap:
            raise ValueError(f"only {len(out)} of {count} cars follow one another behind {front}: "
                             f"{out[-1]}'s follower {vid} is {gap:.0f} m behind (more than {max_gap:g} m)")
        if vid in out:
            raise ValueError(f"the chain of followers behind {front} repeats {vid}")
        out.append(vid)
    return tuple(out)


def unspread_vtypes(net: OsmNetwork, files: Sequence[str]) -> tuple[str, ...]:
    """vTypes of the demand `files` that set neither speedFactor nor speedDev.

    cosim's bridge passes ``--default.speeddev 0`` (its own vTypes need exact speeds), which gives
    these vTypes a speed factor of exactly 1: every such car then wants exactly the limit, nobody
    overtakes and only strategic lane changes remain (measured on highway: 89 of 89 lane changes
    strategic).  Give them SUMO's own default back with
    ``vehicletype.setSpeedDeviation(t, SUMO_SPEED_DEV)`` right after ``start`` (it applies to every
    vehicle built afterwards, flows included).
    """
    return tuple(t for f in files for t, _c, spread in net.demand_file(f).vtypes if not spread)


SUMO_SPEED_DEV = 0.1  # SUMO's default vType speedDev for cars (sumo.dlr.de/docs/Definition_of_Vehicles...)


# ------------------------------------------------------------------------------------------ tables


def format_routes(networks: Iterable[OsmNetwork]) -> str:
    """A plain-text table of the usable routes (for `cosim networks`)."""
    header = ("route", "network", "length km", "lanes", "limits km/h", "merges", "drops", "lights")
    rows = [header]
    for n in networks:
        for r in n.routes:
            rows.append((r.name, n.name, f"{r.length_m / 1000:.2f}", _lanes_text(r), _limits_text(r, "/"),
                         str(len(r.merges)), str(len(r.drops)), str(len(r.traffic_lights))))
    widths = [max(len(row[c]) for row in rows) for c in range(len(header))]
    right = {2, 5, 6, 7}
    return "\n".join("  ".join(row[c].rjust(w) if c in right else row[c].ljust(w)
                               for c, w in enumerate(widths)).rstrip() for row in rows)


def markdown_table(*, cache_dir: Path | None = None) -> str:
    """The routes and demand of every OSM network as markdown (for docs/networks.md via cosim.docgen)."""
    nets = all_networks(cache_dir=cache_dir)
    lines = [("| route | network | length | lanes along it | legal limits along it | merges | lane drops | "
              "traffic lights | demand on it |"), "|---|---|---:|---|---|---|---|---|---|"]
    for n in nets:
        for r in n.routes:
            lanes = ", ".join(f"{int(s.value)} ({s.start_m:.0f}-{s.end_m:.0f} m)" for s in r.lanes)
            limits = ", ".join(f"{s.value * KMH:.0f} km/h ({s.start_m:.0f}-{s.end_m:.0f} m)" for s in r.limits)
            merges = "; ".join(f"{m.from_edge} at {m.at_m:.0f} m" + (f", {m.accel_lane_m:.0f} m acceleration lane"
                                                                      if m.accel_lane_m else "")
                               for m in r.merges) or "none"
            drops = "; ".join(f"{d.kind} at {d.at_m:.0f} m" for d in r.drops) or "none"
            lights = "; ".join(f"{j.id} at {j.at_m:.0f} m" for j in r.traffic_lights) or "none"
            lines.append(f"| `{r.name}` | {n.name} | {r.length_m:.1f} m | {lanes} | {limits} | {merges} | {drops} | "
                         f"{lights} | {_demand_text(n, r)} |")
    lines += ["", "| network | demand file | vehicles | flows | departures | rate | vehicle types | what it is |",
              "|---|---|---:|---|---|---:|---|---|"]
    for n in nets:
        for d in n.demand:
            flows = "; ".join(f"`{f.id}` {f.veh_per_hour:.0f} veh/h ({f.kind}) on {f.route or 'another route'}"
                              for f in d.flows) or "-"
            types = ", ".join(f"`{t}` ({c}, speedFactor {f or 'not set'})" for t, c, f in d.vtypes) or "-"
            lines.append(f"| {n.name} | `{d.name}` | {d.vehicles} | {flows} | {d.begin_s:.0f}-{d.end_s:.0f} s | "
                         f"{d.veh_per_hour:.0f} veh/h | {types} | {d.description} |")
    lines += ["", "Each route's edges, in driving order:", ""]
    for n in nets:
        for r in n.routes:
            lines.append(f"- `{r.name}` ({n.name}, heading {r.heading_deg:.0f} deg): {r.description}. Edges: "
                         + " ".join(f"`{e}`" for e in r.edges))
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------- compute


def _spec(name: str) -> _NetSpec:
    for s in _SPECS:
        if s.name == name:
            return s
    raise NetworkError(f"unknown OSM network {name!r}; available: {', '.join(available())}")


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise NetworkError(f"cannot read {path}: {exc}") from exc


def _compute(spec: _NetSpec, net_file: Path, folder: Path) -> dict:
    import sumolib  # noqa: PLC0415  (lazy)

    try:
        net = sumolib.net.readNet(str(net_file), withInternal=True)
    except Exception as exc:  # sumolib raises whatever the XML parser raises
        raise NetworkError(f"cannot read {net_file}: {exc}") from exc
    routes = [_route(spec.name, rs, net) for rs in spec.routes]
    by_name = {r.name: r for r in routes}
    demand = [_demand_file(folder / ds.name, ds, by_name, net) for ds in spec.demand]
    tls = sorted(t.getID() for t in net.getTrafficLights())
    return {"name": spec.name, "title": spec.title, "net": spec.net,
            "demand": [_demand_to_dict(d) for d in demand], "routes": [_route_to_dict(r) for r in routes],
            "traffic_lights": tls, "sumo_args": list(spec.sumo_args), "notes": list(spec.notes)}


def _through(net: Any, a: Any, b: Any) -> list[Any]:
    """The connections from edge a to edge b (sumolib Connection objects)."""
    return list(a.getOutgoing().get(b, []))


def _via_chain(net: Any, conn: Any) -> tuple[float, float, list[str]]:
    """(length, min speed, internal lane IDs) of the internal lanes a connection drives through."""
    total, speed, ids = 0.0, math.inf, []
    via = conn.getViaLaneID()
    for _ in range(100):  # internal junctions chain their lanes
        if not via:
            break
        lane = net.getLane(via)
        total += lane.getLength()
        speed = min(speed, lane.getSpeed())
        ids.append(via)
        outs = lane.getOutgoing()
        via = outs[0].getViaLaneID() if outs else ""
    return total, (0.0 if speed == math.inf else speed), ids


def _route(net_name: str, rs: _RouteSpec, net: Any) -> Route:
    for eid in (rs.first, rs.last):
        if not net.hasEdge(eid):
            raise NetworkError(f"{net_name}: edge {eid!r} of route {rs.name} is not in the net")
    path, _cost = net.getShortestPath(net.getEdge(rs.first), net.getEdge(rs.last), vClass="passenger")
    if not path:
        raise NetworkError(f"{net_name}: route {rs.name}: no path from {rs.first} to {rs.last}")
    edges = [e for e in path if e.getFunction() != "internal"]
    starts, junctions, through = [], [], []
    pos = 0.0
    for k, e in enumerate(edges):
        starts.append(pos)
        pos += e.getLength()
        if k + 1 < len(edges):
            conns = _through(net, e, edges[k + 1])
            if not conns:
                raise NetworkError(f"{net_name}: route {rs.name}: {e.getID()} is not connected to {edges[k + 1].getID()}")
            chains = [_via_chain(net, c) for c in conns]
            length = min(c[0] for c in chains)
            node = e.getToNode()
            junctions.append(Junction(round(pos, 3), node.getID(), node.getType(), round(length, 3),
                                      round(min(c[1] for c in chains), 6)))
            through.append(tuple(sorted((c.getFromLane().getIndex(), c.getToLane().getIndex()) for c in conns)))
            pos += length
    length_m = round(pos, 3)
    starts = [round(s, 3) for s in starts]
    ends = starts[1:] + [length_m]

    lanes = _spans([(s, t, float(e.getLaneNumber())) for s, t, e in zip(starts, ends, edges)])
    limits = _spans([(s, t, round(max(la.getSpeed() for la in e.getLanes()), 6)) for s, t, e in zip(starts, ends, edges)])

    ids = {e.getID() for e in edges}
    merges, diverges, drops = [], [], []
    for k, e in enumerate(edges):
        prev = edges[k - 1] if k > 0 else None
        nxt = edges[k + 1] if k + 1 < len(edges) else None
        # merges: other edges feeding e (on the first edge, nothing joins "the route")
        if prev is not None:
            for inc in sorted(e.getIncoming(), key=lambda x: x.getID()):
                if inc is prev or inc.getID() in ids or inc.getFunction() == "internal":
                    continue
                to_lanes = sorted({c.getToLane().getIndex() for c in _through(net, inc, e)})
                ending = [i for i in to_lanes if nxt is not None and not _lane_continues(e, i, nxt)]
                accel = e.getLength() if ending else 0.0
                merges.append(Merge(starts[k], e.getID(), inc.getID(), tuple(to_lanes), round(accel, 3)))
        if nxt is None:
            continue
        for out in sorted(e.getOutgoing(), key=lambda x: x.getID()):
            if out is nxt or out.getID() in ids or out.getFunction() == "internal":
                continue
            from_lanes = sorted({c.getFromLane().getIndex() for c in _through(net, e, out)})
            diverges.append(Diverge(ends[k] - junctions[k].length_m, e.getID(), out.getID(), tuple(from_lanes)))
        dead = [la.getIndex() for la in e.getLanes() if not _lane_continues(e, la.getIndex(), nxt)]
        if dead:
            leads_off = all(any(c.getTo() is not nxt for c in e.getLanes()[i].getOutgoing()) for i in dead)
            drops.append(LaneDrop(ends[k] - junctions[k].length_m, e.getID(), tuple(dead),
                                  "exit" if leads_off else "merge"))
        # a zipper junction on the route narrows it as well: lanes of e that share a target lane
        if e.getToNode().getType() == "zipper":
            targets = [t for _, t in through[k]]
            if len(set(targets)) < len(targets):
                zipped = tuple(f for f, t in through[k] if targets.count(t) > 1)[1:]
                drops.append(LaneDrop(ends[k] - junctions[k].length_m, e.getID(), zipped, "merge"))

    s0, s1 = edges[0].getShape()[0], edges[-1].getShape()[-1]
    heading = math.degrees(math.atan2(s1[0] - s0[0], s1[1] - s0[1])) % 360.0
    return Route(rs.name, net_name, rs.description, tuple(e.getID() for e in edges), tuple(starts), length_m,
                 round(heading, 1), lanes, limits, tuple(merges), tuple(diverges), tuple(drops), tuple(junctions),
                 tuple(through))


def _lane_continues(edge: Any, lane_index: int, nxt: Any) -> bool:
    return any(c.getTo() is nxt for c in edge.getLanes()[lane_index].getOutgoing())


def _spans(pieces: Sequence[tuple[float, float, float]]) -> tuple[Span, ...]:
    out: list[Span] = []
    for s, t, v in pieces:
        if out and out[-1].value == v:
            out[-1] = Span(out[-1].start_m, t, v)
        else:
            out.append(Span(s, t, v))
    return tuple(out)


def _span_value(spans: Sequence[Span], pos: float) -> float:
    for s in spans:
        if s.start_m <= pos < s.end_m:
            return s.value
    if spans and pos == spans[-1].end_m:
        return spans[-1].value
    raise ValueError(f"{pos} m is outside the route")


def _vehicle_edges(v: ET.Element, named: dict[str, tuple[str, ...]], net: Any) -> tuple[str, ...]:
    r = v.find("route")
    if r is not None and r.get("edges"):
        return tuple(r.get("edges").split())
    if v.get("route"):
        return named.get(v.get("route"), ())
    if v.get("from") and v.get("to") and net.hasEdge(v.get("from")) and net.hasEdge(v.get("to")):
        path, _ = net.getShortestPath(net.getEdge(v.get("from")), net.getEdge(v.get("to")), vClass="passenger")
        return tuple(e.getID() for e in path or ())
    return ()


def _best_route(edges: Sequence[str], routes: dict[str, Route], net: Any) -> tuple[str, float]:
    """(name, shared length) of the named route sharing the most length with `edges`; ("", 0) under MIN_SHARED_M."""
    have = set(edges)
    best, best_len = "", 0.0
    for name, r in routes.items():
        shared = sum(net.getEdge(e).getLength() for e in r.edges if e in have)
        if shared > best_len + 1e-9:
            best, best_len = name, shared
    return (best, best_len) if best_len >= MIN_SHARED_M else ("", 0.0)


def _flow_rate(f: ET.Element) -> tuple[str, float]:
    begin, end = float(f.get("begin", 0)), float(f.get("end", 3600))
    if f.get("vehsPerHour") is not None:
        return "vehsPerHour", float(f.get("vehsPerHour"))
    if f.get("period") is not None:
        return "period", 3600.0 / float(f.get("period"))
    if f.get("probability") is not None:
        return "probability", 3600.0 * float(f.get("probability"))  # SUMO: probability per second
    if f.get("number") is not None:
        return "number", float(f.get("number")) * 3600.0 / max(end - begin, 1e-9)
    return "unknown", 0.0


def _demand_file(path: Path, ds: _DemandSpec, routes: dict[str, Route], net: Any) -> DemandFile:
    root = _parse(path)
    named = {r.get("id"): tuple(r.get("edges", "").split()) for r in root.findall("route")}
    vtypes = tuple((t.get("id"), t.get("vClass", "passenger"), t.get("speedFactor") or t.get("speedDev") or "")
                   for t in root.findall("vType"))
    departs, per_route = [], {name: 0 for name in routes}
    flows = []
    for el in root:
        if el.tag in ("vehicle", "trip"):
            departs.append(float(el.get("depart")))
            name, _ = _best_route(_vehicle_edges(el, named, net), routes, net)
            if name:
                per_route[name] += 1
        elif el.tag == "flow":
            kind, rate = _flow_rate(el)
            edges = _vehicle_edges(el, named, net)
            flows.append(Flow(el.get("id"), el.get("type", "DEFAULT_VEHTYPE"), float(el.get("begin", 0)),
                              float(el.get("end", 3600)), kind, round(rate, 3), edges, _best_route(edges, routes, net)[0]))
    begins = departs + [f.begin_s for f in flows]
    ends = departs + [f.end_s for f in flows]
    span = (max(departs) - min(departs)) if len(departs) > 1 else 0.0
    rate = (len(departs) * 3600.0 / span if span > 0 else 0.0) + sum(f.veh_per_hour for f in flows)
    return DemandFile(path.name, path, len(departs), tuple(flows), min(begins) if begins else 0.0,
                      max(ends) if ends else 0.0, round(rate, 3), vtypes, tuple(per_route.items()), ds.description)


# ------------------------------------------------------------------------------------------- cache


def _cache_key(spec: _NetSpec, files: Sequence[Path]) -> str:
    import sumolib  # noqa: PLC0415  (lazy)

    h = hashlib.sha256()
    # This module's own text is part of the key, so a change of how routes are derived recomputes them.
    for part in (f"cosim-osm/{_FORMAT}", repr(spec), getattr(sumolib, "__version__", "?"),
                 Path(__file__).read_text(encoding="utf-8")):
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    for f in files:
        h.update(f.name.encode("utf-8"))
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _read_cache(path: Path, key: str) -> dict | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != _FORMAT or data.get("sha256") != key:
        return None
    return data


def _write_cache(path: Path, key: str, data: dict) -> None:
    """Write atomically (temp file + rename); a read-only cache is not an error."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump({"format": _FORMAT, "sha256": key, **data}, fh, indent=1)
            fh.write("\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except OSError:
        return


def _route_to_dict(r: Route) -> dict:
    d = asdict(r)
    d["lanes"] = [list(s) for s in r.lanes]
    d["limits"] = [list(s) for s in r.limits]
    return d


def _demand_to_dict(d: DemandFile) -> dict:
    out = asdict(d)
    out["path"] = d.path.name
    return out


def _from_dict(data: dict, folder: Path) -> OsmNetwork:
    routes = []
    for r in data["routes"]:
        routes.append(Route(
            r["name"], r["network"], r["description"], tuple(r["edges"]), tuple(r["edge_start_m"]), r["length_m"],
            r["heading_deg"], tuple(Span(*s) for s in r["lanes"]), tuple(Span(*s) for s in r["limits"]),
            tuple(Merge(m["at_m"], m["edge"], m["from_edge"], tuple(m["lanes"]), m["accel_lane_m"]) for m in r["merges"]),
            tuple(Diverge(x["at_m"], x["edge"], x["to_edge"], tuple(x["lanes"])) for x in r["diverges"]),
            tuple(LaneDrop(x["at_m"], x["edge"], tuple(x["lanes"]), x["kind"]) for x in r["drops"]),
            tuple(Junction(**j) for j in r["junctions"]),
            tuple(tuple(tuple(p) for p in t) for t in r["through_lanes"])))
    demand = []
    for d in data["demand"]:
        flows = tuple(Flow(f["id"], f["vtype"], f["begin_s"], f["end_s"], f["kind"], f["veh_per_hour"],
                           tuple(f["edges"]), f["route"]) for f in d["flows"])
        demand.append(DemandFile(d["name"], folder / d["path"], d["vehicles"], flows, d["begin_s"], d["end_s"],
                                 d["veh_per_hour"], tuple(tuple(t) for t in d["vtypes"]),
                                 tuple(tuple(p) for p in d["per_route"]), d["description"]))
    return OsmNetwork(data["name"], data["title"], folder / data["net"], tuple(demand), tuple(routes),
                      tuple(data["traffic_lights"]), tuple(data["sumo_args"]), tuple(data["notes"]), OSM_LICENCE)


def _lanes_text(r: Route) -> str:
    vals = [int(s.value) for s in r.lanes]
    return "-".join(str(v) for v in vals)


def _limits_text(r: Route, sep: str) -> str:
    return sep.join(f"{s.value * KMH:.0f}" for s in r.limits)


def _demand_text(n: OsmNetwork, r: Route) -> str:
    parts = []
    for d in n.demand:
        count = dict(d.per_route).get(r.name, 0)
        if count:
            span = max(d.end_s - d.begin_s, 1e-9)
            parts.append(f"{d.name}: {count} veh ({count * 3600 / span:.0f} veh/h)")
        for f in d.flows:
            if f.route == r.name:
                parts.append(f"{d.name} flow `{f.id}`: {f.veh_per_hour:.0f} veh/h")
    return "; ".join(parts) or "none shipped"
