"""Complete validation before anything starts: the one function `cosim validate` and `cosim run` call.

    sc, warnings = validate_all("scenarios/paper_fig5.toml")   # ScenarioError on bad input

`validate_all` = `load` (everything that needs no network, cosim.scenario.model) + the checks
against the road network, here:

* the network exists and the speed zones fit its main route; speed-sign edges exist;
* the insertion fits: the string (count x (vehicle length + gap)), the lead's gap and length,
  from hosts.depart_pos, end on the main route; the lead does not reach the end of the route
  before the run ends;
* the hosts' lane exists on every edge a vehicle is inserted on; a cut-in's lane exists;
* the hosts' initial gaps (hosts.gap, lead.gap) are ones SUMO can insert at (:func:`insertion_gap`);
* sumo.closed_lanes name lanes of the network;
* traffic.route_files are XML route files whose edges are edges of the network;
* every path cosim reads or hands to SUMO (the scenario file, the route files) encodes as UTF-8;
* sumo.extra_args: known options, none that cosim sets itself, output files in writable folders,
  and a dry start of SUMO (cosim.scenario.sumo_options);

and the warnings that need the network (a set speed more than 50% above the road's limit;
no lead and a route that the hosts would leave at their set speed).  All are cheap: the
positions are arithmetic over blocks, and a string too long for the route is refused before
anything is built per host.  The warnings are returned and also carried by the scenario
(`sc.warnings`, for summary.json).
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math
import os
from pathlib import Path

from ..kinds import controller_kind
from ..profiles import LeadProfile, Piecewise
from ..road.networks import NetworkError, NetworkInfo, network, network_size
from ..sumo import additional as addl
from ..vehicle.params import preset
from .model import Scenario, load
from .schema import ScenarioError, ScenarioWarning, Validator, excerpt
from .sumo_options import check_extra_args

SET_SPEED_MARGIN = 1.5  # a set speed above this times the road's highest limit is implausible (warning)
# m/s, 250 km/h: no set speed above is physical for the passenger cars cosim models (the paper's car
# and the presets top out far below; production ACCs offer set speeds up to about 180-210 km/h), so
# it is an error: e.g. 600 km/h, or 60 "m/s" meant as km/h (216 km/h stays a warning above a limit)
SET_SPEED_MAX = 250 / 3.6


def validate_all(path: str | Path, *, dry_start: bool = True) -> tuple[Scenario, tuple[ScenarioWarning, ...]]:
    """The scenario in `path`, checked completely; ScenarioError on the first problem.

    Returns the scenario (with `sc.warnings` complete) and its warnings.  `dry_start=False`
    skips the dry start of SUMO for sumo.extra_args (the other checks always run)."""
    sc = check_scenario(load(path), path, dry_start=dry_start)
    return sc, sc.warnings


def check_scenario(sc: Scenario, path: str | Path, *, dry_start: bool = True) -> Scenario:
    """The checks that need the network, on a scenario validated by `load`/`from_dict` (errors name
    `path`); returns it with its warnings complete.  `cosim validate`, `cosim run` and every run of
    a sweep go through here."""
    val = Validator(Path(path))
    utf8_problem = path_problem(path)
    if utf8_problem:
        raise ScenarioError(path, "", utf8_problem)
    net = network_of(sc, val)
    _check_signs(sc, net, val)
    road = _Road.read(net)
    if sc.ring is None:  # the ring places its cars itself (checked in cosim.scenario.model)
        _check_insertion(sc, net, road, val)
        _check_lanes(sc, net, road, val)
        _check_gaps(sc, val)
    _check_closed_lanes(sc, road, val)
    _check_route_files(sc, road, val)
    _warn_set_speeds(sc, net, val)
    if dry_start:
        check_extra_args(sc.sumo.extra_args, net.net_file, path)
    return dataclasses.replace(sc, warnings=sc.warnings + tuple(w for w in val.warnings if w not in sc.warnings))


def network_of(sc: Scenario, val: Validator) -> NetworkInfo:
    """The scenario's network with its zones (built and cached if needed)."""
    try:
        return network(sc.network, sc.zones, **network_size(sc))
    except NetworkError as e:
        key = "speed_zone" if sc.zones and "zone" in str(e) else "scenario.network"
        val.fail(key, str(e))


@dataclasses.dataclass(frozen=True)
class _Road:
    """The main route as the bridge places vehicles on it: edge IDs, lane lengths, lane counts."""

    edges: tuple[str, ...]
    lengths: tuple[float, ...]  # m, each edge's lane length
    ends: tuple[float, ...]  # m, route distance at the end of each edge (no junction lengths)
    lanes: tuple[int, ...]
    all_edges: frozenset[str]
    lane_counts: tuple[tuple[str, int], ...] = ()  # every edge of the network: (ID, number of lanes)

    @classmethod
    def read(cls, net: NetworkInfo) -> _Road:
        return cls._read(net.net_file, net.main_route)

    @classmethod
    @functools.lru_cache(maxsize=8)  # a sweep checks many runs on one network
    def _read(cls, net_file: Path, main_route: tuple[str, ...]) -> _Road:
        lanes = _edge_lanes(net_file)
        lengths = tuple(lanes[e][0] for e in main_route)
        ends, acc = [], 0.0
        for length in lengths:
            acc += length
            ends.append(acc)
        return cls(main_route, lengths, tuple(ends), tuple(len(lanes[e]) for e in main_route),
                   frozenset(lanes), tuple((e, len(ls)) for e, ls in lanes.items()))

    @property
    def length(self) -> float:
        return self.ends[-1]

    def edge_at(self, dist: float) -> int:
        """The index of the edge a front at route distance `dist` is inserted on (as the bridge does)."""
        return min(bisect.bisect_left(self.ends, dist), len(self.edges) - 1)


def _edge_lanes(net_file: Path) -> dict[str, tuple[float, ...]]:
    """Every normal edge of a SUMO network file (what sumolib.net.readNet keeps by default: no
    internal, crossing, walking-area or connector edges), in file order, with its lanes' lengths
    (m) by lane index.  Read with the standard library's XML parser: sumolib's import and its full
    network model cost a run's parent about 0.03 s (and sumolib comes with libsumo in each worker
    anyway); tests/test_networks.py checks the result against sumolib's on the shipped networks."""
    import gzip
    import xml.etree.ElementTree as ET

    out: dict[str, tuple[float, ...]] = {}
    opener = gzip.open if str(net_file).endswith(".gz") else open
    with opener(net_file, "rb") as f:
        for _, el in ET.iterparse(f, events=("end",)):
            if el.tag == "edge":
                if not el.get("function", ""):
                    lanes = sorted((int(ln.get("index")), float(ln.get("length"))) for ln in el.iter("lane"))
                    out[el.get("id")] = tuple(length for _, length in lanes)
                el.clear()
            elif el.tag in ("junction", "connection", "tlLogic", "roundabout"):
                el.clear()
    return out


def _check_signs(sc: Scenario, net: NetworkInfo, val: Validator) -> None:
    if not any(s.edges for s in sc.signs):
        return
    import sumolib

    known = {e.getID() for e in sumolib.net.readNet(str(net.net_file)).getEdges()}
    for i, s in enumerate(sc.signs):
        bad = [e for e in s.edges if e not in known]
        if bad:
            val.fail(f"speed_sign[{i}].edges", f"{excerpt(bad[0])} is not an edge of {sc.network}")


def string_fronts(sc: Scenario, variant_index: int) -> tuple[float, float, list[tuple[int, float]]]:
    """(gap, span, blocks) of a variant's string as the bridge inserts it: the hosts' initial gap (m),
    the route distance from the last host's front to the first's (m), and (count, vehicle length)
    of each block.  Arithmetic over the blocks: its cost does not grow with the host count."""
    v = sc.variants[variant_index]
    h = sc.hosts
    p = v.blocks[0].params
    gap = h.gap if h.gap is not None else p.standstill_gap + p.time_headway * h.speed
    lengths = [(b.count, preset(b.vehicle).length) for b in v.blocks]
    last_length = lengths[-1][1]
    span = sum(c * length for c, length in lengths) - last_length + (h.count - 1) * gap
    return gap, span, lengths


def _check_insertion(sc: Scenario, net: NetworkInfo, road: _Road, val: Validator) -> None:
    h = sc.hosts
    if sc.penetration is not None or h.placement == "take_over":  # no string is inserted: the hosts are cars of
        if h.placement == "take_over" and h.depart_pos > road.length:  # the demand, where they are
            val.fail("hosts.depart_pos", f"{h.depart_pos:g} m is beyond the end of the main route of {sc.network} "
                                         f"({road.length:.0f} m)")
        return
    end = road.length
    if h.depart_pos > end:
        val.fail("hosts.depart_pos", f"{h.depart_pos:g} m is beyond the end of the main route of {sc.network} "
                                     f"({end:.0f} m)")
    for vi, v in enumerate(sc.variants):
        gap, span, _ = string_fronts(sc, vi)
        first = h.depart_pos + span
        if first > end:
            val.fail("hosts.count", f"the string of {h.count} hosts (gaps of {gap:.1f} m) is {span:.0f} m long "
                                    f"from hosts.depart_pos = {h.depart_pos:g} m and does not fit on the main route "
                                    f"of {sc.network} ({end:.0f} m; variant {v.name})"
                                    + ("; [motorway] length sets a longer one" if sc.network == "motorway" else ""))
        if sc.lead is not None:
            lead_front = first + sc.lead.gap_of(v) + sc.lead.length
            if lead_front > end:
                val.fail("hosts.depart_pos", f"the lead's front would be at {lead_front:.0f} m, beyond the end of the "
                                             f"main route of {sc.network} ({end:.0f} m); lower hosts.depart_pos or "
                                             "lead.gap")
            left = net.length - lead_front
            t_end = time_to_drive(sc.lead.profile, left, sc.duration, step=sc.step)
            if t_end is not None:
                val.fail("scenario.duration", f"the lead reaches the end of the main route of {sc.network} "
                                              f"({net.length:.0f} m) at t = {t_end:.1f} s, before the run ends at "
                                              f"t = {sc.duration:g} s; shorten the run or lower hosts.depart_pos")
        elif vi == 0 and not sc.route_files:
            # the hosts leave the network at the route's end and the run ends with the last one
            # (cosim.sumo.arrivals); in demand traffic (traffic.*route_files) that is the point of
            # the run, and duration only an upper bound, so only scripted runs are told
            v_top = max(max(b.set_speed for b in v.blocks), h.speed)
            left = net.length - first
            if v_top * sc.duration > left:
                val.warn("scenario.duration", f"without a lead, the first host would reach the end of the main route "
                                              f"of {sc.network} at about t = {left / v_top:.0f} s at "
                                              f"{v_top * 3.6:.0f} km/h, before the run ends at t = {sc.duration:g} s; "
                                              "the run ends when the last host has arrived there")


def _check_lanes(sc: Scenario, net: NetworkInfo, road: _Road, val: Validator) -> None:
    h = sc.hosts
    widest = max(road.lanes)
    if h.lane >= widest:
        val.fail("hosts.lane", f"lane {h.lane} does not exist: the main route of {sc.network} has at most {widest} "
                               f"lanes (0-{widest - 1})")
    for vi, v in enumerate(sc.variants):
        gap, _, lengths = string_fronts(sc, vi)
        # fronts from the last host forwards: bounded by the route length (checked above)
        fronts, x = [], h.depart_pos
        per_host = [length for c, length in lengths for _ in range(c)]
        for i in range(h.count - 1, -1, -1):
            fronts.append((f"host{i}", x))
            if i > 0:
                x += per_host[i - 1] + gap
        if sc.lead is not None:
            fronts.append(("lead", x + sc.lead.gap_of(v) + sc.lead.length))
        for vid, dist in fronts:
            k = road.edge_at(dist)
            if h.lane >= road.lanes[k]:
                val.fail("hosts.lane", f"lane {h.lane} does not exist on edge {road.edges[k]!r} where {vid} is "
                                       f"inserted: it has {road.lanes[k]} lanes (0-{road.lanes[k] - 1})")
    for i, c in enumerate(sc.cut_ins):
        if c.gap + c.length > road.length:
            val.fail(f"cut_in[{i}].gap", f"{c.gap:g} m ahead of a host (and {c.length:g} m long) does not fit on the "
                                         f"main route of {sc.network} ({road.length:.0f} m)")
        if c.from_lane >= widest:
            given = sc.raw["cut_in"][i].get("from_lane") is not None
            what = "" if given else " (the default: hosts.lane + 1)"
            val.fail(f"cut_in[{i}].from_lane", f"lane {c.from_lane}{what} does not exist: the main route of "
                                               f"{sc.network} has at most {widest} lanes (0-{widest - 1})")


def path_problem(path: str | Path) -> str | None:
    """Why `path` (absolute, as cosim will use it) cannot be written or handed to SUMO or pyarrow, or
    None: it must encode as UTF-8 (a name of bytes that are not UTF-8 reaches Python as surrogates;
    pyarrow's ParquetWriter and the text writers refuse it, after the whole run)."""
    try:
        str(Path(os.path.abspath(path))).encode("utf-8")
    except UnicodeEncodeError:
        return "the path is not UTF-8 (rename the file or folder; cosim and SUMO write UTF-8 paths only)"
    return None


def insertion_gap(follower: addl.HostType | None, v: float, v_leader: float, leader_decel: float) -> float:
    """m, the gap (front to the leader's back) that SUMO needs to insert a host of the vType `follower`
    (None: a cosim-driven host) at speed `v` behind a leader at `v_leader`; a gap at or below it is refused.

    * Every vType: its minGap (SUMO's insertion check, MSLane::isInsertionSuccess, subtracts the
      follower's minGap from the gap before anything else).  The vTypes are cosim's
      (cosim/sumo/additional.py): 2.5 m (HOST_MIN_GAP, SUMO's default), IDM's params.standstill_gap.
    * A cosim-driven host (Krauss, tau HOST_TAU = 0.1 s, decel 4.9 m/s^2, cosim/sumo/additional.py)
      also needs Krauss's secure gap at its departSpeed: SUMO refuses a departSpeed above the model's
      safe speed for gap - minGap, the speed at which MSCFModel::getSecureGap = v tau + v^2 / 2 b -
      v_leader^2 / 2 b_leader (ballistic) fits.  Measured with the wheel's SUMO (1.28): two hosts at
      10 m/s are refused at 3.5 m and inserted at 3.6 m (2.5 + 10 x 0.1 = 3.5).  With step_method =
      "euler" SUMO's brake gaps are discretised, and the formula is a lower bound.
    * A SUMO-driven block (sumo-acc, sumo-cacc, krauss, idm) is checked for its minGap only: each of
      SUMO's models has its own insertion speed rule; a gap it refuses above minGap fails that variant
      at the start (exit 1, recorded in summary.json, the other variants kept)."""
    if follower is None or not follower.car_follow_model:
        min_gap, tau, decel = addl.HOST_MIN_GAP, addl.HOST_TAU, addl._COMMON["decel"]
        secure = v * tau + v * v / (2 * decel) - v_leader * v_leader / (2 * leader_decel)
        return min_gap + max(secure, 0.0)
    return float(addl.vtype_attrs(follower)["minGap"])


def _check_gaps(sc: Scenario, val: Validator) -> None:
    """The string's and the lead's initial gaps are ones SUMO inserts at (:func:`insertion_gap`);
    a gap below is refused (SUMO would leave the host pending: "SUMO could not insert host1")."""
    h = sc.hosts
    if sc.penetration is not None or h.placement == "take_over":
        return
    for vi, v in enumerate(sc.variants):
        gap, _, _ = string_fronts(sc, vi)
        types = _block_types(v)
        per_host = [t for b, t in zip(v.blocks, types) for _ in range(b.count)]
        if h.count > 1:
            # host i+1 behind host i; all at hosts.speed, each block's own vType
            leaders_decel = {id(t): _decel(t) for t in types}
            for i in range(1, len(per_host)):
                if i > 1 and per_host[i] is per_host[i - 1] and per_host[i - 1] is per_host[i - 2]:
                    continue  # the same pair of vTypes as the host ahead: the same rule
                need = insertion_gap(per_host[i], h.speed, h.speed, leaders_decel[id(per_host[i - 1])])
                if gap <= need + 1e-9:
                    key = "hosts.gap" if h.gap is not None else v.blocks[0].key("params.standstill_gap",
                                                                               "hosts.gap")
                    val.fail(key, f"{gap:g} m is too small for SUMO to insert host{i} behind host{i - 1} at "
                                  f"{h.speed:g} m/s (variant {v.name}): it needs more than {need:.2f} m "
                                  f"({_why(per_host[i])})")
        if sc.lead is not None:
            lg = sc.lead.gap_of(v)
            need = insertion_gap(per_host[0], h.speed, sc.lead.v0, addl._COMMON["decel"])
            if lg <= need + 1e-9:
                val.fail("lead.gap", f"{lg:g} m is too small for SUMO to insert host0 behind the lead at "
                                     f"{h.speed:g} m/s (variant {v.name}): it needs more than {need:.2f} m "
                                     f"({_why(per_host[0])})")


def _why(t: addl.HostType) -> str:
    if t.car_follow_model:
        return f"the minGap of its SUMO {t.car_follow_model} vType"
    return "SUMO's minGap of 2.5 m plus the secure gap at that speed"


def _block_types(v) -> list[addl.HostType]:
    """The vType of each block of a variant, as the bridge gives them (cosim.sumo.bridge.host_types)."""
    return [addl.host_type(j, length=preset(b.vehicle).length, car_follow_model=controller_kind(b.controller).sumo_model,
                           time_headway=b.params.time_headway, set_speed=b.set_speed, a_max=b.params.a_max,
                           a_min=b.params.a_min, standstill_gap=b.params.standstill_gap,
                           comfort_decel=b.params.comfort_decel, sumo_params=tuple(getattr(b, "sumo", ())))
            for j, b in enumerate(v.blocks)]


def _decel(t: addl.HostType) -> float:
    return float(addl.vtype_attrs(t)["decel"]) if t.car_follow_model else float(addl._COMMON["decel"])


def _check_closed_lanes(sc: Scenario, road: _Road, val: Validator) -> None:
    counts = dict(road.lane_counts)
    for i, lane in enumerate(sc.sumo.closed_lanes):
        edge, sep, index = lane.rpartition("_")
        key = f"sumo.closed_lanes[{i}]"
        if not sep or not index.isdigit() or edge not in counts:
            val.fail(key, f"{excerpt(lane)} is not a lane of {sc.network} (lane IDs are EDGE_INDEX, e.g. "
                          f"{road.edges[0]}_0)")
        if int(index) >= counts[edge]:
            val.fail(key, f"{excerpt(lane)} is not a lane of {sc.network}: edge {excerpt(edge)} has "
                          f"{counts[edge]} lane(s) (indices 0-{counts[edge] - 1})")


# the elements and attributes of a SUMO route file that name edges
_EDGE_LISTS = {"route": ("edges",), "trip": ("via",), "flow": ("via",)}
_EDGE_ONES = {"trip": ("from", "to"), "flow": ("from", "to"), "vehicle": ("from", "to"), "person": ()}


def _check_route_files(sc: Scenario, road: _Road, val: Validator) -> None:
    """Each of the user's traffic.route_files (not the wheel's) is XML, and names only edges of the
    network: parsed with the standard library's XML parser (SUMO itself would stop the run)."""
    import xml.etree.ElementTree as ET

    own = sc.raw.get("traffic", {}).get("route_files", []) if isinstance(sc.raw.get("traffic"), dict) else []
    for i, f in enumerate(sc.route_files[:len(own)]):
        key = f"traffic.route_files[{i}]"
        problem = path_problem(f)
        if problem:
            val.fail(key, problem)
        try:
            if Path(f).stat().st_size == 0:
                val.fail(key, f"{excerpt(str(f))} is empty (a route file is XML with a <routes> element)")
            for _, el in ET.iterparse(f, events=("end",)):
                tag = el.tag.rsplit("}", 1)[-1]
                for attr in _EDGE_LISTS.get(tag, ()):
                    for e in (el.get(attr) or "").split():
                        if e not in road.all_edges:
                            val.fail(key, f"<{tag}> names edge {excerpt(e)}, which is not an edge of {sc.network}")
                for attr in _EDGE_ONES.get(tag, ()):
                    e = el.get(attr)
                    if e is not None and e not in road.all_edges:
                        val.fail(key, f"<{tag} {attr}=...> names edge {excerpt(e)}, which is not an edge of "
                                      f"{sc.network}")
                el.clear()
        except ET.ParseError as e:
            val.fail(key, f"not a valid XML route file: {e}")
        except OSError as e:
            val.fail(key, f"cannot read: {e.strerror or e}")


def _warn_set_speeds(sc: Scenario, net: NetworkInfo, val: Validator) -> None:
    """A set speed above SET_SPEED_MAX is an error; one more than SET_SPEED_MARGIN above the road's
    highest limit a warning."""
    limit = max(net.speed_limits)
    for v in sc.variants:
        for b in v.blocks:
            if b.set_speed > SET_SPEED_MAX + 1e-9:
                # the key as the warnings below name it (m/s and km/h spellings alike)
                val.fail(b.key("set_speed", "hosts.set_speed"),
                         f"{b.set_speed:g} m/s ({b.set_speed * 3.6:.0f} km/h) is above {SET_SPEED_MAX * 3.6:.0f} km/h, "
                         f"faster than any car's set speed (a value in km/h given in m/s?)")
            if b.set_speed > SET_SPEED_MARGIN * limit + 1e-9:
                val.warn(b.key("set_speed", "hosts.set_speed"),
                         f"{b.set_speed:g} m/s ({b.set_speed * 3.6:.0f} km/h) is more than "
                         f"{SET_SPEED_MARGIN - 1:.0%} above the road's highest limit on {sc.network} "
                         f"({limit * 3.6:.0f} km/h)")


def time_to_drive(profile: LeadProfile, distance: float, duration: float, step: float = 0.1) -> float | None:
    """When a vehicle on `profile` has driven `distance` (m), if that is before `duration` (s); else None.

    Exact for the piecewise ramps (each phase moves the speed towards its target at its rate),
    evaluated in closed form phase by phase, so its cost does not depend on the number of steps.
    Any other lead input is sampled on the grid of `step` (s) and integrated by the trapezoid rule
    (SUMO's ballistic update)."""
    if distance <= 0:
        return 0.0
    if not isinstance(profile, Piecewise):
        import numpy as np

        n = int(round(duration / step))
        v = profile.sample(step, n)
        x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * step)])
        k = int(np.searchsorted(x, distance))
        return None if k > n else k * step
    t, v, x = 0.0, profile.v0, 0.0
    target, rate = v, math.inf
    marks = [(p.at, p) for p in profile.phases] + [(duration, None)]
    for at, phase in marks:
        t_next = min(at, duration)
        # advance from t to t_next: ramp towards target, then hold
        while t < t_next - 1e-12:
            if v != target and rate != math.inf:
                t_ramp = min(abs(target - v) / rate, t_next - t)
                a = math.copysign(rate, target - v)
                dx = v * t_ramp + 0.5 * a * t_ramp * t_ramp
                if x + dx >= distance:  # solve v s + a s^2 / 2 = distance - x
                    rem = distance - x
                    disc = v * v + 2 * a * rem
                    s = (-v + math.sqrt(max(disc, 0.0))) / a if a != 0 else rem / v
                    return t + s
                x, t, v = x + dx, t + t_ramp, v + a * t_ramp
                if abs(v - target) < 1e-12:
                    v = target
                continue
            v = target
            dx = v * (t_next - t)
            if v > 0 and x + dx >= distance:
                return t + (distance - x) / v
            x, t = x + dx, t_next
        if phase is None or at >= duration:
            break
        target, rate = phase.speed, phase.accel
        if rate == math.inf:
            v = target
    return None


__all__ = ["ScenarioError", "ScenarioWarning", "validate_all", "time_to_drive", "string_fronts"]
