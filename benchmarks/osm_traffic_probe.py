"""Probe how the shipped demand behaves on the OSM networks (A10KW, highway) with cosim's SUMO options.

Not a benchmark and not part of the test suite: a measurement, run by hand, whose numbers are
quoted in docs/networks.md.  Pure SUMO traffic (no cosim host), with the options cosim's bridge
gives every run (cosim/sumo/bridge.py: ``--collision.action warn``, ``--collision.check-junctions``,
``--time-to-teleport -1``, ``--default.speeddev 0``, ballistic update, step 0.1 s) plus each
network's own options (:data:`cosim.road.osm.OsmNetwork.sumo_args`).

For each case it reports:

* demand: vehicles departed, still waiting to be inserted (SUMO's insertion backlog), arrived;
* fill: the time at which the number of vehicles on the network first reaches 90 % of its mean
  over the last third of the run;
* safety: teleports and collisions (distinct pairs);
* congestion on each named route with traffic (a vehicle counts for the named route it shares
  the most length with, at least 500 m): mean speed, share of vehicle-time below 5 m/s,
  "stops" per vehicle (a fall below 2 m/s after being above 8 m/s, hysteresis), the share of
  vehicles with 3 or more stops, travel times (min/mean/max) of their own routes;
* cut-ins from ``--lanechange-output``: lane changes with a new follower within 50 m
  (``followerGap`` <= 50), by reason;
* a check of the lane-change record against libsumo: some vehicles on the probed route act as
  "pseudo-hosts" (their lane, position and ``getLeader`` are recorded every step).  Every record
  that :func:`cosim.sumo.lanechanges.gap_ahead` puts within 50 m ahead of a pseudo-host is
  compared with that host's ``getLeader`` at the same step, and every change of a pseudo-host's
  leader to a vehicle that changed lane in that step is looked up in the record.

    python benchmarks/osm_traffic_probe.py                 # every case
    python benchmarks/osm_traffic_probe.py a10_mw bremen   # some cases
    python benchmarks/osm_traffic_probe.py --json out.json
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.road import osm
from cosim.sumo.lanechanges import cut_in_gap, gap_ahead, read_lanechanges

COSIM_OPTIONS = [
    "--step-length", "0.1", "--collision.action", "warn", "--collision.check-junctions", "true",
    "--time-to-teleport", "-1", "--no-step-log", "true", "--duration-log.disable", "true",
    "--default.speeddev", "0", "--step-method.ballistic", "true",
]
A10_MW = ["osm.passenger_mw.rou.xml", "osm.truck_mw.rou.xml"]
A10_MWB = ["osm.passenger_mwb.rou.xml", "osm.truck_mwb.rou.xml"]
CUT_IN_M = 50.0  # m: a lane change "cuts in" when its new follower is this close
STOP_LOW, STOP_HIGH = 2.0, 8.0  # m/s: hysteresis of a stop


@dataclass
class Case:
    network: str
    files: list[str]
    duration: float  # s
    scale: float = 1.0
    tls_off: bool = True  # use the network's own sumo_args (Bremen: --tls.all-off)
    spread: bool = True  # give unspread demand vTypes SUMO's default speedDev (osm.unspread_vtypes)
    closed: list[str] = field(default_factory=list)  # lane IDs closed to every vehicle class at t = 0
    probe: str = ""  # the route the pseudo-hosts drive
    lc_model: str = "LC2013"
    seed: int = 42


CASES: dict[str, Case] = {
    "a10_mw": Case("A10KW", A10_MW, 600, probe="a10_east"),
    "a10_mw_mwb": Case("A10KW", A10_MW + A10_MWB, 600, probe="a10_east"),
    "a10_all": Case("A10KW", [d for d in ("osm.passenger_mw.rou.xml", "osm.truck_mw.rou.xml",
                                          "osm.passenger_mwb.rou.xml", "osm.truck_mwb.rou.xml",
                                          "osm.passenger.rou.xml", "osm.truck.rou.xml", "extra.rou.xml")],
                    600, probe="a10_east"),
    "a10_mw_x2": Case("A10KW", A10_MW, 600, scale=2, probe="a10_east"),
    "a10_mw_x3": Case("A10KW", A10_MW, 600, scale=3, probe="a10_east"),
    "a10_mw_mwb_x2": Case("A10KW", A10_MW + A10_MWB, 600, scale=2, probe="a10_east"),
    "a10_close1": Case("A10KW", A10_MW + A10_MWB, 600, closed=["264308376_2"], probe="a10_east"),
    "a10_close2": Case("A10KW", A10_MW + A10_MWB, 600, closed=["264308376_1", "264308376_2"], probe="a10_east"),
    "a10_close2_mw": Case("A10KW", A10_MW, 600, closed=["264308376_1", "264308376_2"], probe="a10_east"),
    "a10_mw_extra": Case("A10KW", A10_MW + ["extra.rou.xml"], 600, probe="a10_east"),
    "a10_mw_sl2015": Case("A10KW", A10_MW, 600, probe="a10_east", lc_model="SL2015"),
    "a10_close2_mw_900": Case("A10KW", A10_MW, 900, closed=["264308376_1", "264308376_2"], probe="a10_east"),
    "a10_close1_x2": Case("A10KW", A10_MW + A10_MWB, 600, scale=2, closed=["264308376_2"], probe="a10_east"),
    "a10_close2_x0.75": Case("A10KW", A10_MW + A10_MWB, 600, scale=0.75, closed=["264308376_1", "264308376_2"],
                             probe="a10_east"),
    "bremen_nospread": Case("highway", ["highway.rou.xml"], 600, spread=False, probe="bremen_main"),
    "bremen_x1.5": Case("highway", ["highway.rou.xml"], 600, scale=1.5, probe="bremen_main"),
    "bremen_red": Case("highway", ["highway.rou.xml"], 600, tls_off=False, probe="bremen_main"),
    "bremen": Case("highway", ["highway.rou.xml"], 600, probe="bremen_main"),
    "bremen_x0.5": Case("highway", ["highway.rou.xml"], 600, scale=0.5, probe="bremen_main"),
    "bremen_ramp_probe": Case("highway", ["highway.rou.xml"], 600, probe="bremen_ramp"),
}


def run_case(name: str, case: Case, lc_dir: Path) -> dict:
    import libsumo as ls

    net = osm.osm_network(case.network)
    args = osm.demand_sumo_args(net, case.files, case.scale)
    if not case.tls_off:
        args = args[: len(args) - len(net.sumo_args)]
    lc_file = lc_dir / f"{name}.lc.xml"
    args += COSIM_OPTIONS + ["--seed", str(case.seed), "--lanechange-output", str(lc_file)]
    if case.lc_model == "SL2015":
        args += ["--lateral-resolution", "0.8"]  # the sublane model: SL2015 via the vTypes' default
    routes = {r.name: r for r in net.routes}
    probe = routes.get(case.probe)
    edge_route = {}
    for r in net.routes:
        for e in r.edges:
            edge_route.setdefault(e, r.name)

    ls.start(["sumo", *args])
    if case.spread:
        for t in osm.unspread_vtypes(net, case.files):
            ls.vehicletype.setSpeedDeviation(t, osm.SUMO_SPEED_DEV)
    for lane in case.closed:
        ls.lane.setAllowed(lane, ["authority"])  # closed to passenger cars and trucks
    t_wall = time.perf_counter()
    steps = int(round(case.duration / 0.1))
    counts, departed, arrived, pending = [], 0, 0, 0
    teleports, collisions = 0, set()
    depart_t, arrive_t, route_of, length_of, min_gap_of = {}, {}, {}, {}, {}
    travel = collections.defaultdict(list)
    moving, stops = {}, collections.Counter()
    slow_time = collections.Counter()
    veh_time = collections.Counter()
    speed_sum = collections.Counter()
    hosts: dict[str, dict] = {}
    host_track = collections.defaultdict(dict)  # host -> step -> (edge, lane, front_m, leader, gap)
    lane_of: dict[str, str] = {}
    lc_steps = collections.defaultdict(set)  # step -> vehicles whose lane changed on the same edge
    for k in range(1, steps + 1):
        ls.simulationStep()
        for v in ls.simulation.getDepartedIDList():
            departed += 1
            depart_t[v] = k * 0.1
            edges = set(ls.vehicle.getRoute(v))
            best, shared = "", 0.0
            for rn, r in routes.items():
                s = sum(b - a for e, a, b in zip(r.edges, r.edge_start_m, r.edge_start_m[1:] + (r.length_m,))
                        if e in edges)
                if s > shared:
                    best, shared = rn, s
            route_of[v] = best if shared >= osm.MIN_SHARED_M else ""
            length_of[v] = ls.vehicle.getLength(v)
            min_gap_of[v] = ls.vehicle.getMinGap(v)
            if probe is not None and route_of[v] == probe.name and len(hosts) < 40 and osm.is_host(v, 0.2, 7):
                hosts[v] = {}
        for v in ls.simulation.getArrivedIDList():
            arrived += 1
            arrive_t[v] = k * 0.1
            if route_of.get(v):
                travel[route_of[v]].append(k * 0.1 - depart_t[v])
            moving.pop(v, None)
            lane_of.pop(v, None)
        teleports += ls.simulation.getStartingTeleportNumber()
        for c in ls.simulation.getCollisions():
            collisions.add(tuple(sorted((c.collider, c.victim))))
        ids = ls.vehicle.getIDList()
        for v in ids:
            s = ls.vehicle.getSpeed(v)
            st = moving.get(v, True)
            if st and s < STOP_LOW:
                moving[v] = False
                stops[v] += 1
            elif not st and s > STOP_HIGH:
                moving[v] = True
            else:
                moving.setdefault(v, s > STOP_HIGH)
            r = route_of.get(v, "")
            if r and k % 10 == 0:
                veh_time[r] += 1
                speed_sum[r] += s
                if s < 5.0:
                    slow_time[r] += 1
            lane = ls.vehicle.getLaneID(v)
            old = lane_of.get(v)
            if (old is not None and old != lane and not lane.startswith(":") and not old.startswith(":")
                    and old.rpartition("_")[0] == lane.rpartition("_")[0]):
                lc_steps[k].add(v)
            lane_of[v] = lane
        for h in list(hosts):
            if h not in lane_of:
                continue
            lane = lane_of[h]
            if lane.startswith(":"):
                continue
            edge, _, idx = lane.rpartition("_")
            if edge not in probe.edges:
                continue
            lead = ls.vehicle.getLeader(h, 100.0)
            front = probe.position(edge, ls.vehicle.getLanePosition(h))
            host_track[h][k] = (edge, int(idx), front, lead[0] if lead else "", lead[1] if lead else math.nan)
        if k % 10 == 0:
            counts.append(len(ids))
        pending = len(ls.simulation.getPendingVehicles())
    wall = time.perf_counter() - t_wall
    ls.close()

    # fill time
    tail = counts[len(counts) * 2 // 3:]
    level = sum(tail) / max(len(tail), 1)
    fill = next((i + 1 for i, n in enumerate(counts) if n >= 0.9 * level), math.nan)

    changes = read_lanechanges(lc_file)
    cut = [c for c in changes if c.follower_gap is not None and c.follower_gap <= CUT_IN_M]
    reasons = collections.Counter(c.reason.split("|")[0] for c in cut)
    dirs = collections.Counter(c.direction for c in changes)

    # reference cut-ins in front of pseudo-hosts vs getLeader
    ref_hits, ref_ok, ref_gap_err, follower_gap_err = 0, 0, [], []
    geo_hits, geo_ok = 0, 0  # gap_ahead alone (ahead in the lane, maybe behind the host's leader)
    rec_hits, rec_ok = 0, 0  # cut_in_gap from the record alone (no ahead_gap)
    by_step = collections.defaultdict(list)
    for c in changes:
        by_step[int(round(c.t / 0.1)) + 1].append(c)  # "time" is the start of the step (lanechanges.py)
    for h, track in host_track.items():
        for k, (edge, idx, front, lead, lgap) in track.items():
            for c in by_step.get(k, ()):
                if c.vehicle == h:
                    continue
                g0 = gap_ahead(probe, edge, idx, front, c, length_of.get(c.vehicle, 5.0))
                if g0 is not None and g0 <= CUT_IN_M:
                    geo_hits += 1
                    geo_ok += lead == c.vehicle
                g1 = cut_in_gap(probe, edge, idx, front, c, length_of.get(c.vehicle, 5.0), by_step[k])
                if g1 is not None and g1 <= CUT_IN_M:
                    rec_hits += 1
                    rec_ok += lead == c.vehicle
                ahead = lgap + min_gap_of[h] if lead else None
                g = cut_in_gap(probe, edge, idx, front, c, length_of.get(c.vehicle, 5.0), by_step[k], ahead)
                if g is None or g > CUT_IN_M:
                    continue
                ref_hits += 1
                if lead == c.vehicle:
                    ref_ok += 1
                    ref_gap_err.append(abs((g - min_gap_of[h]) - lgap))  # gap_ahead is bumper to bumper
                    if c.follower_gap is not None:
                        follower_gap_err.append(abs(c.follower_gap - min_gap_of[h] - lgap))
    # leader changes of pseudo-hosts to a vehicle that changed lane in that step
    led_hits, led_in_ref, misses = 0, 0, []
    for h, track in host_track.items():
        ks = sorted(track)
        for a, b in zip(ks, ks[1:]):
            if b != a + 1:
                continue
            new = track[b][3]
            if new and new != track[a][3] and new in lc_steps.get(b, ()) and track[b][4] <= CUT_IN_M:
                led_hits += 1
                edge, idx, front = track[b][0], track[b][1], track[b][2]
                ahead = track[b][4] + min_gap_of[h]
                if any(c.vehicle == new and cut_in_gap(probe, edge, idx, front, c, length_of[new], by_step[b], ahead)
                       is not None
                       for c in by_step.get(b, ())):
                    led_in_ref += 1
                else:
                    misses.append({"t": round(b * 0.1, 1), "host": h, "cutter": new, "host_state": track[b],
                                   "records": [(c.to_lane, c.pos, c.follower_gap, c.reason,
                                                gap_ahead(probe, edge, idx, front, c, length_of[new]))
                                               for c in by_step.get(b, ()) if c.vehicle == new]})

    per_route = {}
    for r in sorted(veh_time):
        n_route = [v for v in route_of if route_of[v] == r]
        tt = travel.get(r, [])
        per_route[r] = {
            "vehicles": len(n_route),
            "mean_speed": round(speed_sum[r] / veh_time[r], 2),
            "slow_share": round(slow_time[r] / veh_time[r], 4),
            "stops_per_vehicle": round(sum(stops[v] for v in n_route) / max(len(n_route), 1), 3),
            "share_3_stops": round(sum(1 for v in n_route if stops[v] >= 3) / max(len(n_route), 1), 4),
            "travel_time": [round(min(tt), 1), round(sum(tt) / len(tt), 1), round(max(tt), 1)] if tt else None,
            "by_depart": _by_depart(n_route, depart_t, stops, arrive_t, case.duration),
        }
    return {
        "case": name, "network": case.network, "files": case.files, "scale": case.scale, "tls_off": case.tls_off,
        "closed": case.closed, "duration": case.duration, "wall_s": round(wall, 1),
        "departed": departed, "arrived": arrived, "pending_at_end": pending,
        "running_mean_last_third": round(level, 1), "fill_s": fill,
        "teleports": teleports, "collision_pairs": len(collisions),
        "lane_changes": len(changes), "dir": dict(dirs), "cut_ins_50m": len(cut), "cut_in_reasons": dict(reasons),
        "cut_ins_20m": sum(1 for c in cut if c.follower_gap <= 20.0),
        "per_route": per_route,
        "pseudo_hosts": len(host_track),
        "geo_ahead_50m": geo_hits, "geo_ahead_is_leader": geo_ok,
        "record_only_cut_ins": rec_hits, "record_only_is_leader": rec_ok,
        "cut_ins_by_to_lane": dict(collections.Counter(c.to_index for c in cut)),
        "cut_ins_along_probe_per_250m": _along(probe, cut),
        "ref_cut_ins": ref_hits, "ref_matched_by_getLeader": ref_ok,
        "ref_gap_err_max": round(max(ref_gap_err), 3) if ref_gap_err else None,
        "followerGap_err_max": round(max(follower_gap_err), 3) if follower_gap_err else None,
        "leader_changes_by_lane_change": led_hits, "of_them_in_ref": led_in_ref, "misses": misses[:10],
    }


def _along(route, changes, bin_m=250.0):
    """Cut-ins on the probed route's edges, counted per bin_m of route position."""
    if route is None:
        return {}
    bins = collections.Counter()
    for c in changes:
        if c.to_edge in route.edges:
            bins[int(route.position(c.to_edge, c.pos) // bin_m) * int(bin_m)] += 1
    return dict(sorted(bins.items()))


def _by_depart(vehicles, depart_t, stops, arrive_t, duration, window=100.0):
    """[window start s, vehicles, mean stops, share with >= 3 stops, mean travel time of the arrived]."""
    out = []
    t0 = 0.0
    while t0 < duration:
        vs = [v for v in vehicles if t0 <= depart_t[v] < t0 + window]
        if vs:
            tt = [arrive_t[v] - depart_t[v] for v in vs if v in arrive_t]
            out.append([t0, len(vs), round(sum(stops[v] for v in vs) / len(vs), 2),
                        round(sum(1 for v in vs if stops[v] >= 3) / len(vs), 3),
                        round(sum(tt) / len(tt), 1) if tt else None])
        t0 += window
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", help=f"cases to run (default all): {', '.join(CASES)}")
    ap.add_argument("--json", type=Path, help="write the results here")
    a = ap.parse_args(argv)
    names = a.cases or list(CASES)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in names:
            r = run_case(n, CASES[n], Path(tmp))
            print(json.dumps(r), flush=True)
            results.append(r)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
