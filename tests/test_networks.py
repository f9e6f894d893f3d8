"""Road networks: real netconvert, sumolib and libsumo; no mocks.  Every build goes to tmp_path."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.road import networks
from cosim.road.networks import NetworkError, SpeedZone

REPO = Path(__file__).resolve().parents[1]
KMH = 1 / 3.6
V120, V50 = 120 * KMH, 50 * KMH
EXACT = 1e-6  # netconvert writes the net with --precision 6


def read(net_file):
    import sumolib

    return sumolib.net.readNet(str(net_file), withInternal=True)


def lane_speeds_at(net, route, d):
    """The speed limits of all lanes of the route edge at distance d along the route."""
    x = 0.0
    for a, b in zip(route, route[1:] + (None,)):
        edge = net.getEdge(a)
        if x <= d < x + edge.getLength():
            return {lane.getSpeed() for lane in edge.getLanes()}
        x += edge.getLength()
        if b is not None:
            via = edge.getOutgoing()[net.getEdge(b)][0].getViaLaneID()
            x += net.getLane(via).getLength()
    raise AssertionError(f"{d} m is beyond the route")


def warnings_of(info):
    log = (info.net_file.parent / "netconvert.log").read_text()
    return [ln for ln in log.splitlines() if "warning" in ln.lower() or "error" in ln.lower()]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("networks")


@pytest.fixture(scope="module")
def zoned(cache):
    return networks.network("motorway", [SpeedZone(3000.0, 4000.0, V50)], cache_dir=cache)


def test_import_is_lazy_and_side_effect_free():
    code = ("import sys, os; before = dict(os.environ); import cosim.road.networks; "
            "assert not {'libsumo', 'sumolib', 'sumo'} & set(sys.modules), sys.modules.keys(); "
            "assert dict(os.environ) == before")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)


def test_available():
    assert networks.available() == ["motorway", "onramp", "ring", "A10KW", "highway"]
    with pytest.raises(NetworkError, match="unknown network 'nowhere'"):
        networks.network("nowhere")


def test_motorway(cache):
    info = networks.network("motorway", cache_dir=cache)
    assert (info.name, info.kind) == ("motorway", "plain")
    assert info.main_route == ("mw0", "mw1", "mw2", "mw3") and info.ramp_route == ()
    assert info.length == pytest.approx(12000.0, abs=1.0)
    assert info.lanes == (3, 3, 3, 3)
    assert info.speed_limits == pytest.approx((V120,), abs=EXACT)
    assert "MIT" in info.licence
    assert info.net_file.is_file() and info.net_file.is_relative_to(cache)
    assert not info.net_file.is_relative_to(REPO)
    assert warnings_of(info) == []
    net = read(info.net_file)
    assert all(lane.getSpeed() == pytest.approx(V120, abs=EXACT)
               for e in info.main_route for lane in net.getEdge(e).getLanes())


def test_zone_sets_lane_speeds_at_the_right_distances(zoned):
    assert zoned.main_route == ("mw0", "mw1", "mw1.1000", "mw2", "mw3")
    assert zoned.speed_limits == pytest.approx((V50, V120), abs=EXACT)
    assert zoned.length == pytest.approx(12000.0, abs=1.0)
    assert warnings_of(zoned) == []
    net = read(zoned.net_file)
    for d in (3000.5, 3010, 3500, 3990, 3999.5):
        (v,) = lane_speeds_at(net, zoned.main_route, d)
        assert v == pytest.approx(V50, abs=EXACT), d
        assert round(v, 3) == 13.889
    for d in (0, 1500, 2990, 2999.5, 4001, 4010, 6000, 11999):
        (v,) = lane_speeds_at(net, zoned.main_route, d)
        assert v == pytest.approx(V120, abs=EXACT), d
        assert round(v, 2) == 33.33


def test_zoned_motorway_loads_in_libsumo(zoned):
    import libsumo

    libsumo.start(["sumo", "-n", str(zoned.net_file), "--no-step-log", "true"])
    try:
        for i in range(3):
            assert libsumo.lane.getMaxSpeed(f"mw1_{i}") == pytest.approx(50 / 3.6, abs=EXACT)
            assert libsumo.lane.getMaxSpeed(f"mw1.1000_{i}") == pytest.approx(V120, abs=EXACT)
            assert libsumo.lane.getMaxSpeed(f"mw0_{i}") == pytest.approx(V120, abs=EXACT)
        libsumo.route.add("main", list(zoned.main_route))  # connected: a vehicle can use it
        libsumo.simulationStep()
    finally:
        libsumo.close()


def test_zones_across_edges_and_at_nodes(cache):
    zones = [SpeedZone(2500, 3500, 80 * KMH), SpeedZone(6000, 6500, 60 * KMH), SpeedZone(6500, 7000, 100 * KMH)]
    info = networks.network("motorway", zones, cache_dir=cache)
    assert info.main_route == ("mw0", "mw0.2500", "mw1", "mw1.500", "mw2", "mw2.500", "mw2.1000", "mw3")
    net = read(info.net_file)
    expect = {2000: V120, 2600: 80 * KMH, 3400: 80 * KMH, 3600: V120, 6100: 60 * KMH, 6600: 100 * KMH, 7100: V120}
    for d, v in expect.items():
        (got,) = lane_speeds_at(net, info.main_route, d)
        assert got == pytest.approx(v, abs=EXACT), d
    assert warnings_of(info) == []


def test_cache_hit_does_not_rebuild(cache, zoned):
    before = zoned.net_file.stat().st_mtime_ns
    again = networks.network("motorway", [SpeedZone(3000.0, 4000.0, V50)], cache_dir=cache)
    assert again == zoned
    assert again.net_file.stat().st_mtime_ns == before
    other = networks.network("motorway", [SpeedZone(3000.0, 4000.0, 60 * KMH)], cache_dir=cache)
    assert other.net_file.parent != zoned.net_file.parent
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no temp folders left


def test_concurrent_builds_agree(tmp_path):
    zone = [SpeedZone(100, 200, 30 * KMH)]
    with ThreadPoolExecutor(4) as pool:
        infos = list(pool.map(lambda _: networks.network("motorway", zone, cache_dir=tmp_path), range(4)))
    assert len({i.net_file for i in infos}) == 1
    assert [p.name for p in tmp_path.iterdir()] == [infos[0].net_file.parent.name]
    assert read(infos[0].net_file).getEdge("mw0.100")


@pytest.mark.parametrize("zones, message", [
    ([SpeedZone(11500, 12500, V50)], "outside the main route"),
    ([SpeedZone(13000, 14000, V50)], "outside the main route"),
    ([SpeedZone(1000, 3000, V50), SpeedZone(2000, 2500, V50)], "overlap"),
])
def test_bad_zones(tmp_path, zones, message):
    with pytest.raises(NetworkError, match=message):
        networks.network("motorway", zones, cache_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []  # nothing built


def test_netconvert_failure_is_reported(tmp_path, monkeypatch):
    src = tmp_path / "src" / "motorway"
    src.mkdir(parents=True)
    plain = REPO / "sumo_networks" / "motorway"
    (src / "motorway.nod.xml").write_text((plain / "motorway.nod.xml").read_text())
    (src / "motorway.edg.xml").write_text((plain / "motorway.edg.xml").read_text().replace("numLanes", "numLane"))
    monkeypatch.setattr(networks, "NETWORKS_DIR", tmp_path / "src")
    with pytest.raises(NetworkError, match="netconvert failed .*numLane"):
        networks.network("motorway", cache_dir=tmp_path / "cache")
    assert list((tmp_path / "cache").iterdir()) == []  # the temp folder is gone


def test_bad_zone_values():
    for args in ((-1, 10, 10), (10, 10, 10), (10, 5, 10), (0, 10, 0), (0, float("nan"), 10)):
        with pytest.raises(NetworkError):
            SpeedZone(*args)


def test_onramp(cache):
    info = networks.network("onramp", cache_dir=cache)
    assert info.main_route == ("mw_in", "mw_accel", "mw_out")
    assert info.ramp_route == ("ramp", "mw_accel", "mw_out")
    assert info.lanes == (2, 3, 2)
    assert info.length == pytest.approx(4000.0, abs=5.0)
    assert info.speed_limits == pytest.approx((100 * KMH,), abs=EXACT)
    assert warnings_of(info) == []
    net = read(info.net_file)
    ramp, accel = net.getEdge("ramp"), net.getEdge("mw_accel")
    # The ramp feeds the acceleration lane (lane 0), the motorway lanes go on to lanes 1 and 2.
    assert {c.getToLane().getIndex() for c in ramp.getOutgoing()[accel]} == {0}
    assert {c.getToLane().getIndex() for c in net.getEdge("mw_in").getOutgoing()[accel]} == {1, 2}
    # The acceleration lane ends: no successor from lane 0.
    assert [c.getFromLane().getIndex() for c in accel.getOutgoing()[net.getEdge("mw_out")]] == [1, 2]
    k = info.main_route.index(info.ramp_route[1])
    assert info.ramp_route[1:] == info.main_route[k:]


def test_onramp_zone_splits_ramp_route_too(cache):
    info = networks.network("onramp", [SpeedZone(1000, 2000, 60 * KMH)], cache_dir=cache)
    assert info.main_route == ("mw_in", "mw_in.1000", "mw_accel", "mw_out", "mw_out.200")
    assert info.ramp_route == ("ramp", "mw_accel", "mw_out", "mw_out.200")
    assert info.lanes == (2, 2, 3, 2, 2)
    assert warnings_of(info) == []


def test_a10kw():
    import sumo

    info = networks.network("A10KW")
    assert info.kind == "osm"
    assert info.net_file == Path(sumo.SUMO_HOME) / "tools/game/A10KW/osm.net.xml"
    assert not info.net_file.is_relative_to(REPO)
    assert info.main_route == ("264306385", "264308375", "264308383", "4054057", "264308376")
    assert info.length == pytest.approx(2750, rel=0.10)
    assert info.lanes == (3, 4, 3, 4, 3)
    assert "ODbL" in info.licence and "OpenStreetMap" in info.licence
    with pytest.raises(NetworkError, match="use timed speed signs on A10KW"):
        networks.network("A10KW", [SpeedZone(100, 200, V50)])


def test_describe_all_and_table(cache):
    infos = networks.describe_all(cache_dir=cache)
    assert [i.name for i in infos] == ["motorway", "onramp", "ring", "A10KW", "highway"]
    table = networks.format_table(infos)
    for name in networks.available():
        assert name in table
    assert "12.00" in table and "120" in table and "ODbL" in table


def test_cache_dir_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path))
    assert networks.cache_root() == tmp_path / "networks"
    monkeypatch.delenv("COSIM_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert networks.cache_root() == tmp_path / "xdg" / "cosim" / "networks"
    assert networks.cache_root(tmp_path / "x") == tmp_path / "x"


# --- the zone plan (pure Python), against a straightforward model ----------------------------------

EDGES = (("a", 1000.0, 30.0), ("b", 500.0, 20.0), ("c", 2000.0, 30.0))
TOTAL = 3500.0


@st.composite
def zone_sets(draw):
    cuts = sorted(draw(st.lists(st.floats(0, TOTAL), min_size=2, max_size=8, unique=True)))
    zones = []
    for a, b in zip(cuts[::2], cuts[1::2]):
        if b - a >= networks.MIN_ZONE_LENGTH:
            zones.append(SpeedZone(a, b, draw(st.sampled_from([10.0, 15.0, 20.0, 25.0]))))
    return zones


def base_speed(d):
    x = 0.0
    for _, length, v in EDGES:
        if d < x + length:
            return v
        x += length
    return EDGES[-1][2]


@settings(max_examples=300, deadline=None)
@given(zone_sets(), st.floats(0, TOTAL - 1e-3))
def test_zone_plan_matches_model(zones, d):
    plan = networks._zone_plan(EDGES, zones)
    assert len(plan) == len(EDGES)
    x = 0.0
    for (_, length, _), pieces in zip(EDGES, plan):
        assert pieces[0][0] == 0.0
        assert all(p < q for (p, _), (q, _) in zip(pieces, pieces[1:]))
        assert all(u != v for (_, u), (_, v) in zip(pieces, pieces[1:]))
        assert all(networks.SNAP <= p <= length - networks.SNAP for p, _ in pieces[1:])
        if x <= d < x + length:
            planned = [v for p, v in pieces if p <= d - x][-1]
        x += length
    # Away from the snapped margins, the plan gives the zone's speed inside a zone and the edge's outside.
    bounds = [b for z in zones for b in (z.start, z.end)] + [0.0, 1000.0, 1500.0]
    if min(abs(d - b) for b in bounds) > 2 * networks.SNAP:
        expected = next((z.speed for z in zones if z.start <= d < z.end), base_speed(d))
        assert planned == expected


@pytest.mark.parametrize("name", networks.available())
def test_the_checks_road_equals_sumolibs_reading(cache, name):
    # cosim.scenario.check reads every normal edge and its lanes with the standard library's XML
    # parser (no sumolib in a run's parent): the same edges, in the same order, lane counts and lane-0
    # lengths as sumolib.net.readNet (its default: no internal, crossing, walking-area or connector edges)
    import sumolib

    from cosim.scenario.check import _edge_lanes

    info = networks.network(name, cache_dir=cache)
    ref = sumolib.net.readNet(str(info.net_file))
    got = _edge_lanes(info.net_file)
    assert list(got) == [e.getID() for e in ref.getEdges()]
    for e in ref.getEdges():
        assert len(got[e.getID()]) == e.getLaneNumber()
        assert got[e.getID()] == tuple(ln.getLength() for ln in e.getLanes())


def test_sumo_home_is_the_wheel_s_and_sets_what_its_import_sets():
    """cosim.road.sumo_home finds the eclipse-sumo wheel without importing it (its import reads the
    version through importlib.metadata) and leaves the environment as `import sumo` would."""
    import os
    import subprocess
    import sys

    code = ("import os, sys, json\n"
            "from cosim.road import sumo_home\n"
            "home = str(sumo_home()); mine = {k: os.environ.get(k) for k in ('SUMO_HOME', 'PROJ_LIB', 'PROJ_DATA')}\n"
            "imported = 'sumo' in sys.modules\n"
            "for k in mine: os.environ.pop(k, None)\n"
            "import sumo\n"
            "theirs = {k: os.environ.get(k) for k in mine}\n"
            "print(json.dumps([home == sumo.SUMO_HOME, mine == theirs, imported, mine['SUMO_HOME'] is not None]))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("SUMO_HOME", "PROJ_LIB", "PROJ_DATA")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "[true, true, false, true]", out.stdout + out.stderr
