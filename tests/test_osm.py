"""The OSM networks of the eclipse-sumo wheel (cosim.road.osm) and SUMO's lane-change record
(cosim.sumo.lanechanges): real files, sumolib and libsumo; no mocks.  The cache goes to tmp_path."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.sumo import lanechanges as lc
from cosim.road import networks, osm
from cosim.road.networks import NetworkError

REPO = Path(__file__).resolve().parents[1]
KMH = 1 / 3.6
STEP = 0.1  # s
COSIM_SUMO = ["--step-length", "0.1", "--collision.action", "warn", "--collision.check-junctions", "true",
              "--time-to-teleport", "-1", "--no-step-log", "true", "--duration-log.disable", "true",
              "--default.speeddev", "0", "--step-method.ballistic", "true"]  # as cosim/sumo/bridge.py

# Documented in docs/networks.md (m, rounded to 0.1 m): measured with sumolib, junctions included.
LENGTHS = {"a10_east": 2766.6, "a10_west": 2763.8, "a10_east_ramp": 1613.6, "a10_west_ramp": 1548.1,
           "bremen_main": 2793.1, "bremen_ramp": 2779.3, "bremen_nw": 1220.0, "bremen_se": 1225.7}
LIMITS_KMH = {"a10_east": [100], "a10_west": [100], "a10_east_ramp": [70, 80, 100], "a10_west_ramp": [70, 80, 100],
              "bremen_main": [160], "bremen_ramp": [70, 120, 160], "bremen_nw": [120], "bremen_se": [120]}


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("networks")


@pytest.fixture(scope="module")
def nets(cache):
    return {n: osm.osm_network(n, cache_dir=cache) for n in osm.available()}


def sumolib_net(path):
    import sumolib

    return sumolib.net.readNet(str(path), withInternal=True)


def all_routes(nets):
    return [r for n in nets.values() for r in n.routes]


# ------------------------------------------------------------------------------------- in the wheel


def test_import_is_lazy_and_side_effect_free():
    code = ("import sys, os; before = dict(os.environ); import cosim.road.osm, cosim.sumo.lanechanges; "
            "assert not {'libsumo', 'sumolib', 'sumo'} & set(sys.modules), sys.modules.keys(); "
            "assert dict(os.environ) == before")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_networks_and_demand_are_found_in_the_installed_wheel(nets):
    import sumo

    game = Path(sumo.SUMO_HOME) / "tools" / "game"
    assert nets["A10KW"].net_file == game / "A10KW" / "osm.net.xml"
    assert nets["highway"].net_file == game / "highway" / "highway.net.xml"
    for n in nets.values():
        assert n.net_file.is_file()
        assert not str(n.net_file).startswith(str(REPO))  # never copied into the repository
        for d in n.demand:
            assert d.path.is_file() and d.path.parent == n.net_file.parent
    assert [d.name for d in nets["highway"].demand] == ["highway.rou.xml"]
    assert {d.name for d in nets["A10KW"].demand} == {
        "osm.passenger_mw.rou.xml", "osm.truck_mw.rou.xml", "osm.passenger_mwb.rou.xml", "osm.truck_mwb.rou.xml",
        "osm.passenger.rou.xml", "osm.truck.rou.xml", "extra.rou.xml"}
    with pytest.raises(NetworkError, match="unknown OSM network"):
        osm.osm_network("nowhere")
    with pytest.raises(NetworkError, match="unknown route"):
        osm.find_route("a10_north")


def test_demand_counts_agree_with_a_plain_text_count(nets):
    for n in nets.values():
        for d in n.demand:
            text = d.path.read_text(encoding="utf-8")
            assert d.vehicles == len(re.findall(r"<(?:vehicle|trip)\s", text)), d.name
            assert len(d.flows) == len(re.findall(r"<flow\s", text)), d.name
            departs = [float(x) for x in re.findall(r'<vehicle\s[^>]*depart="([0-9.]+)"', text)]
            if departs:
                assert (d.begin_s, d.end_s) == (min(departs), max(departs))
    a10 = nets["A10KW"]
    assert a10.demand_file("osm.passenger_mw.rou.xml").vehicles == 2558
    assert dict(a10.demand_file("osm.passenger_mw.rou.xml").per_route)["a10_east"] == 1286
    flows = {f.id: f for f in nets["highway"].demand_file("highway.rou.xml").flows}
    assert flows["highway"].veh_per_hour == 7500 and flows["highway"].route == "bremen_main"
    assert flows["ramp"].veh_per_hour == pytest.approx(0.167 * 3600) and flows["ramp"].route == "bremen_ramp"


def test_the_cache_is_written_once_and_a_damaged_one_is_recomputed(tmp_path):
    first = osm.osm_network("highway", cache_dir=tmp_path)
    files = list((tmp_path / "osm").glob("highway-*.json"))
    assert len(files) == 1
    assert osm.osm_network("highway", cache_dir=tmp_path) == first
    files[0].write_text("{ not json", encoding="utf-8")
    assert osm.osm_network("highway", cache_dir=tmp_path) == first
    assert files[0].read_text(encoding="utf-8").startswith("{\n")


# ------------------------------------------------------------------------------------------ routes


def test_routes_are_continuous_with_the_documented_lengths_and_limits(nets):
    assert osm.route_names() == list(LENGTHS)
    for n in nets.values():
        net = sumolib_net(n.net_file)
        for r in n.routes:
            edges = [net.getEdge(e) for e in r.edges]
            for a, b in zip(edges, edges[1:]):
                assert b in a.getOutgoing(), f"{r.name}: {a.getID()} does not lead to {b.getID()}"
                assert any(c.getTo() is b for lane in a.getLanes() for c in lane.getOutgoing())
            plain = sum(e.getLength() for e in edges)
            assert plain < r.length_m < plain + 3.0 * len(edges) + 10.0  # + the junction passages
            assert r.length_m == pytest.approx(LENGTHS[r.name], abs=0.05)
            assert [round(s.value / KMH) for s in r.limits] == LIMITS_KMH[r.name]
            # contiguous spans covering the route, and the edges' own lane speeds
            for spans in (r.lanes, r.limits):
                assert spans[0].start_m == 0 and spans[-1].end_m == r.length_m
                assert all(a.end_m == b.start_m for a, b in zip(spans, spans[1:]))
            for e, s in zip(edges, r.edge_start_m):
                assert r.limit_at(s + 1.0) == pytest.approx(max(la.getSpeed() for la in e.getLanes()), abs=1e-6)
                assert r.lanes_at(s + 1.0) == e.getLaneNumber()


def test_a10_east_is_the_main_route_that_networks_py_measures(nets):
    info = networks.network("A10KW")
    r = nets["A10KW"].route("a10_east")
    assert r.edges == info.main_route
    assert r.length_m == pytest.approx(info.length, abs=0.01)


def test_merges_drops_and_the_traffic_light_are_where_the_net_puts_them(nets):
    east = nets["A10KW"].route("a10_east")
    assert [(m.from_edge, m.edge, m.lanes) for m in east.merges] == [("24498409", "4054057", (0,))]
    assert east.merges[0].accel_lane_m == pytest.approx(195.4, abs=0.05)
    assert [(d.edge, d.kind) for d in east.drops] == [("264308375", "exit"), ("4054057", "merge")]
    assert [d.to_edge for d in east.diverges] == ["151495034"]
    main, ramp = nets["highway"].route("bremen_main"), nets["highway"].route("bremen_ramp")
    assert [(m.from_edge, m.edge, m.lanes) for m in main.merges] == [("201283198.145.16", "E0", (0,))]
    assert main.merges[0].accel_lane_m == pytest.approx(212.6, abs=0.05)
    assert not main.traffic_lights
    assert [(j.id, j.type) for j in ramp.traffic_lights] == [("J2", "traffic_light")]
    assert [d.kind for d in ramp.drops] == ["merge", "merge"]  # zipper J3 (2 -> 1), acceleration lane
    assert nets["highway"].traffic_lights == ("J2",) and "--tls.all-off" in nets["highway"].sumo_args
    # lane 0 of the first A10 edge leads into both lanes 0 (exit lane) and 1 of the next
    assert lc.lanes_downstream(east, "264306385", 0, "264308375") == {0, 1}
    assert lc.lanes_downstream(east, "264306385", 1, "264308376") == {1}
    assert lc.lanes_downstream(east, "264308376", 0, "264306385") == frozenset()


@pytest.mark.sumo
def test_route_positions_and_limits_agree_with_libsumo_driving_the_route(nets):
    """A car driven along each route by libsumo: getDistance is the route position, and the lane's
    limit is Route.limit_at, off the junctions."""
    import libsumo

    for net_name, route_name in (("A10KW", "a10_east_ramp"), ("highway", "bremen_ramp")):
        n = nets[net_name]
        r = n.route(route_name)
        libsumo.start(["sumo", "-n", str(n.net_file), *n.sumo_args, *COSIM_SUMO])
        try:
            libsumo.route.add("r", list(r.edges))
            libsumo.vehicle.add("probe", "r", departPos="0", departSpeed="10")
            libsumo.vehicle.setSpeedMode("probe", 0)
            libsumo.vehicle.setSpeed("probe", 20.0)
            checked, offset = 0, None
            for _ in range(2000):
                libsumo.simulationStep()
                if "probe" not in libsumo.vehicle.getIDList():
                    break
                lane = libsumo.vehicle.getLaneID("probe")
                d = libsumo.vehicle.getDistance("probe")
                if lane.startswith(":"):
                    continue
                pos = r.position(libsumo.vehicle.getRoadID("probe"), libsumo.vehicle.getLanePosition("probe"))
                offset = pos - d if offset is None else offset  # where the odometer started
                assert pos == pytest.approx(d + offset, abs=0.05)
                assert r.limit_at(d) == pytest.approx(libsumo.lane.getMaxSpeed(lane), abs=1e-6)
                checked += 1
            assert checked > 0.9 * r.length_m / (20.0 * STEP)
        finally:
            libsumo.close()


# ------------------------------------------------------------------------------------- penetration


def test_pick_hosts_is_deterministic_exact_and_nested(nets):
    vs = osm.demand_vehicles(nets["A10KW"], ["osm.passenger_mw.rou.xml", "osm.truck_mw.rou.xml"])
    assert len(vs) == 2558 + 446
    assert [v.depart_s for v in vs] == sorted(v.depart_s for v in vs)
    east = [v for v in vs if v.route == "a10_east" and 60 <= v.depart_s < 600]
    a = osm.pick_hosts(vs, 0.3, seed=5, route="a10_east", begin_s=60, end_s=600)
    assert a == osm.pick_hosts(vs, 0.3, seed=5, route="a10_east", begin_s=60, end_s=600)
    assert a != osm.pick_hosts(vs, 0.3, seed=6, route="a10_east", begin_s=60, end_s=600)
    assert len(a) == round(0.3 * len(east)) and set(a) <= {v.id for v in east}
    assert list(a) == [v.id for v in east if v.id in set(a)]  # departure order
    low = osm.pick_hosts(vs, 0.1, seed=5, route="a10_east", begin_s=60, end_s=600)
    assert set(low) < set(a)
    assert osm.pick_hosts(vs, 0.0, seed=5) == ()
    assert set(osm.pick_hosts(vs, 1.0, seed=5)) == {v.id for v in vs}
    with pytest.raises(ValueError):
        osm.pick_hosts(vs, 1.5, seed=5)


def test_is_host_is_deterministic_nested_and_has_the_binomial_share():
    ids = [f"highway.{i}" for i in range(20_000)]
    for rate in (0.1, 0.3):
        share = sum(osm.is_host(v, rate, 42) for v in ids) / len(ids)
        assert abs(share - rate) < 4.0 * math.sqrt(rate * (1 - rate) / len(ids))
    assert [osm.is_host(v, 0.3, 42) for v in ids[:500]] == [osm.is_host(v, 0.3, 42) for v in ids[:500]]
    assert {v for v in ids if osm.is_host(v, 0.1, 42)} < {v for v in ids if osm.is_host(v, 0.3, 42)}
    assert {v for v in ids if osm.is_host(v, 0.3, 1)} != {v for v in ids if osm.is_host(v, 0.3, 2)}


# ------------------------------------------------------------------------------------------- libsumo


@pytest.mark.sumo
def test_shipped_demand_loads_in_libsumo_and_the_ramp_needs_the_light_off(nets):
    """Every demand file loads and departs; on highway the ramp traffic passes J2 only with
    --tls.all-off (J2 is red from 2 s to 10002 s)."""
    import libsumo

    a10 = nets["A10KW"]
    libsumo.start(["sumo", *osm.demand_sumo_args(a10, [d.name for d in a10.demand]), *COSIM_SUMO])
    try:
        departed = set()
        for _ in range(300):
            libsumo.simulationStep()
            departed.update(libsumo.simulation.getDepartedIDList())
        prefixes = {re.sub(r"\d+(\.\d+)?$", "", v) for v in departed}
        assert {"veh_mw", "truck_mw", "veh", "truck", "rampEast.", "rampWest."} <= prefixes
    finally:
        libsumo.close()

    hw = nets["highway"]
    passed = {}
    for light_off in (True, False):
        args = osm.demand_sumo_args(hw, ["highway.rou.xml"])
        if not light_off:
            args = args[: len(args) - len(hw.sumo_args)]
        libsumo.start(["sumo", *args, *COSIM_SUMO])
        try:
            seen = set()
            for _ in range(900):
                libsumo.simulationStep()
                seen.update(v for v in libsumo.edge.getLastStepVehicleIDs("E0") if v.startswith("ramp."))
            passed[light_off] = len(seen)
            assert libsumo.simulation.getStartingTeleportNumber() == 0
        finally:
            libsumo.close()
    assert passed[True] >= 3 and passed[False] == 0


@pytest.mark.sumo
@pytest.mark.slow
def test_sumo_lanechange_record_matches_getleader_cut_ins(nets, tmp_path):
    """SUMO's --lanechange-output against libsumo's getLeader on pseudo-hosts (plain SUMO cars on
    a10_east, behind a closure of 2 of the 3 lanes of its last edge so that cut-ins are many):
    every record cut_in_gap puts within 50 m ahead (given SUMO's gap to the nearest car ahead) is the
    host's new leader at that step with the same gap, and every switch of a host's leader to a car
    that changed lane in that step is such a record."""
    import libsumo

    a10 = nets["A10KW"]
    r = a10.route("a10_east")
    out = tmp_path / "lc.xml"
    libsumo.start(["sumo", *osm.demand_sumo_args(a10, ["osm.passenger_mw.rou.xml", "osm.truck_mw.rou.xml"]),
                   *COSIM_SUMO, "--seed", "42", "--lanechange-output", str(out)])
    tracks: dict[str, dict[int, tuple]] = {}
    lengths, min_gap, lane_of, changed = {}, {}, {}, {}
    try:
        for lane in ("264308376_1", "264308376_2"):
            libsumo.lane.setAllowed(lane, ["authority"])
        for k in range(1, 2201):
            libsumo.simulationStep()
            for v in libsumo.simulation.getDepartedIDList():
                lengths[v] = libsumo.vehicle.getLength(v)
                min_gap[v] = libsumo.vehicle.getMinGap(v)
                if tuple(libsumo.vehicle.getRoute(v)) == r.edges and osm.is_host(v, 0.25, 3):
                    tracks[v] = {}
            for v in libsumo.vehicle.getIDList():
                lane = libsumo.vehicle.getLaneID(v)
                old = lane_of.get(v)
                if old and old != lane and old.rpartition("_")[0] == lane.rpartition("_")[0]:
                    changed.setdefault(k, set()).add(v)
                lane_of[v] = lane
            for h in tracks:
                lane = lane_of.get(h, ":")
                if h not in libsumo.vehicle.getIDList() or lane.startswith(":"):
                    continue
                edge, _, idx = lane.rpartition("_")
                lead = libsumo.vehicle.getLeader(h, 100.0) or ("", -1.0)
                tracks[h][k] = (edge, int(idx), r.position(edge, libsumo.vehicle.getLanePosition(h)), *lead)
    finally:
        libsumo.close()

    by_step: dict[int, list] = {}
    for c in lc.read_lanechanges(out):
        by_step.setdefault(round(c.t / STEP) + 1, []).append(c)  # "time" is the start of the step
    found = matched = record_only = record_only_matched = switches = recorded = 0
    for h, track in tracks.items():
        for k, (edge, idx, front, lead, gap) in track.items():
            ahead = gap + min_gap[h] if lead else None
            for c in by_step.get(k, ()):
                if c.vehicle == h:
                    continue
                g0 = lc.cut_in_gap(r, edge, idx, front, c, lengths[c.vehicle], by_step[k])  # the record alone
                if g0 is not None and g0 <= 50.0:
                    record_only += 1
                    record_only_matched += lead == c.vehicle
                g = lc.cut_in_gap(r, edge, idx, front, c, lengths[c.vehicle], by_step[k], ahead)
                if g is not None and g <= 50.0:
                    found += 1
                    matched += lead == c.vehicle and abs(g - min_gap[h] - gap) < 0.01
            prev = track.get(k - 1)
            own = h in changed.get(k, ())  # the host's own lane change is not a cut-in
            if prev and lead and not own and lead != prev[3] and lead in changed.get(k, ()) and gap <= 50.0:
                switches += 1
                recorded += any(c.vehicle == lead and lc.cut_in_gap(r, edge, idx, front, c, lengths[lead],
                                                                    by_step[k], gap + min_gap[h]) is not None
                                for c in by_step.get(k, ()))
    assert found >= 20
    assert matched == found  # precision 100 %
    assert recorded == switches  # recall 100 %
    assert record_only >= found and record_only_matched >= 0.95 * record_only  # the record alone: >= 95 %


def test_read_lanechanges_parses_sumo_attributes(tmp_path):
    p = tmp_path / "lc.xml"
    p.write_text('<lanechanges>\n'
                 '  <change id="a" type="t" time="2.20" from="e_2" to="e_3" dir="1" speed="25.87" pos="3.55" '
                 'reason="speedGain" leaderGap="15.65" leaderSecureGap="11.47" leaderSpeed="23.79" '
                 'followerGap="None" followerSecureGap="None" followerSpeed="None" origLeaderGap="53.43" '
                 'origLeaderSecureGap="0.00" origLeaderSpeed="29.72"/>\n'
                 '  <changeStarted id="b" type="t" time="3.00" from="e_1" to="e_0" dir="-1" speed="20" pos="9" '
                 'reason="keepRight" leaderGap="None" leaderSpeed="None" followerGap="7.5" followerSpeed="21"/>\n'
                 '</lanechanges>\n', encoding="utf-8")
    a, b = lc.read_lanechanges(p)
    assert (a.vehicle, a.t, a.to_edge, a.to_index, a.direction, a.pos) == ("a", 2.2, "e", 3, 1, 3.55)
    assert a.follower_gap is None and a.leader_gap == 15.65 and a.phase == "change"
    assert (b.phase, b.direction, b.follower_gap, b.leader_gap) == ("started", -1, 7.5, None)
    assert lc.split_lane("26216780#0_1") == ("26216780#0", 1)


def test_cut_in_gap_rejects_a_car_behind_the_leader_and_accepts_a_swap(nets):
    r = nets["A10KW"].route("a10_east")

    def change(vehicle, pos, follower_gap, from_lane="264306385_2", to_lane="264306385_1"):
        return lc.LaneChange(vehicle, "t", 10.0, from_lane, to_lane, -1, 25.0, pos, "keepRight",
                             None, None, follower_gap, None, None, None)

    host = ("264306385", 1, 500.0)
    direct = change("c", 530.0, 25.0)
    assert lc.cut_in_gap(r, *host, direct, 5.0) == pytest.approx(25.0)
    assert lc.cut_in_gap(r, "264306385", 0, 500.0, direct, 5.0) is None  # another lane
    assert lc.cut_in_gap(r, *host, change("c", 504.0, None), 5.0) is None  # ends behind the host's front
    behind_leader = change("c", 530.0, 8.0)  # its follower is 8 m behind it: the host's leader
    assert lc.cut_in_gap(r, *host, behind_leader, 5.0) is None
    left = change("d", 517.0, 40.0, from_lane="264306385_1", to_lane="264306385_0")  # leaves, 8 m behind c
    assert lc.cut_in_gap(r, *host, behind_leader, 5.0, [behind_leader, left]) == pytest.approx(25.0)
    across = change("c", 10.0, None, "264308375_2", "264308375_2")  # on the next edge, across the junction
    g = lc.cut_in_gap(r, "264306385", 1, r.edge_start_m[1] - 20.0, across, 5.0)
    assert g == pytest.approx(20.0 + 10.0 - 5.0)


# ------------------------------------------------------------------------------------------- tables


def test_format_routes_and_the_generated_docs(nets, cache):
    text = osm.format_routes(nets.values())
    for name in LENGTHS:
        assert name in text
    assert "70/120/160" in text
    from cosim.docgen import generated_block

    doc = (REPO / "docs" / "networks.md").read_text(encoding="utf-8")
    assert generated_block(doc, "osm_routes") == osm.markdown_table(cache_dir=cache), \
        "regenerate the osm_routes block of docs/networks.md from cosim.road.osm.markdown_table()"


def test_network_info_hands_a_route_to_the_bridge_as_its_main_route(nets, cache):
    info = osm.network_info("bremen_ramp", cache_dir=cache)
    r = nets["highway"].route("bremen_ramp")
    assert (info.name, info.kind, info.net_file, info.main_route) == ("highway", "osm", nets["highway"].net_file, r.edges)
    assert info.length == r.length_m and info.lanes == (1, 2, 2, 1, 4, 3, 3, 3)
    assert [round(v / KMH) for v in info.speed_limits] == [70, 120, 160]
    assert "ODbL-1.0" in info.licence
