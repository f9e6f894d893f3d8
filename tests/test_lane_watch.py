"""cosim.sumo.sensing.LaneWatch: the hosts' lanes from one lane list per lane, exactly getLaneID's.

Against real libsumo: SUMO's own cars on a three-lane motorway, overtaking one another (lane
changes), crossing from edge to edge (and over the junctions' internal lanes) and passed by cars
inserted later; at every step the watch's lanes must be getLaneID's, read per car.  Against a
scripted Calls: each rule that makes it read every host (a change on a watched lane, a host on no
lane, too few hosts, lanes far fuller than the hosts) does so, and only then.
"""

from __future__ import annotations

import pytest

from cosim.road.networks import network
from cosim.sumo.sensing import LaneWatch
from cosim.sumo.session import SumoSession

VTYPES = """<additional>
    <vType id="slow" length="4.5" minGap="2.5" maxSpeed="22" speedFactor="1" speedDev="0" sigma="0"/>
    <vType id="fast" length="4.5" minGap="2.5" maxSpeed="36" speedFactor="1" speedDev="0" sigma="0"/>
</additional>
"""


def test_the_watched_lanes_are_getlaneids_at_every_step_of_overtaking_traffic(tmp_path):
    net = network("motorway", length=3000.0, lanes=3)
    add = tmp_path / "v.add.xml"
    add.write_text(VTYPES)
    args = ["-n", str(net.net_file), "-a", str(add), "--step-length", "0.1", "--no-step-log", "true",
            "--duration-log.disable", "true", "--no-warnings", "true", "--seed", "7"]
    with SumoSession(args) as s:
        api, calls = s.api, s.calls
        route = list(net.main_route)
        api.route.add("r", route)
        hosts = []
        for i in range(24):  # slow and fast cars mixed, all on the first edge, packed into lane 0
            vid = f"h{i}"
            api.vehicle.add(vid, "r", typeID="fast" if i % 3 == 0 else "slow", depart="now", departLane="0",
                            departPos=f"{700.0 - 28.0 * i:.1f}", departSpeed="20")
            hosts.append(vid)
        api.simulationStep()
        watch = LaneWatch(calls, hosts)
        steps, changes, edges = 0, 0, set()
        last = None
        for k in range(900):
            if k % 40 == 0:  # a car that is not watched enters behind the hosts and passes them
                api.vehicle.add(f"t{k}", "r", typeID="fast", depart="now", departLane="2", departSpeed="30")
            api.simulationStep()
            if any(v not in api.vehicle.getIDList() for v in hosts):
                break
            lanes, same = watch.read()
            truth = [api.vehicle.getLaneID(v) for v in hosts]
            assert lanes == truth, k
            if last is not None:
                assert same == (truth == last), k
                changes += truth != last
            last = list(truth)
            edges.update(lane.rsplit("_", 1)[0] for lane in truth)
            steps += 1
    assert steps > 600
    # the run exercised both paths: lanes changed (and were read), and most steps were not read
    assert changes >= 20, changes
    assert len([e for e in edges if e.startswith(":")]) >= 1 and len(edges & set(route)) >= 2, edges
    assert watch.reads < steps / 2, (watch.reads, steps)
    assert watch.reads > changes / 2, (watch.reads, changes)


class FakeCalls:
    """Calls with scripted lanes: `lane_of` maps vehicle -> lane; counts the calls."""

    def __init__(self, lane_of: dict[str, str]):
        self.lane_of = dict(lane_of)
        self.lane_reads = 0
        self.list_reads = 0

    def lane_id(self, vid):
        self.lane_reads += 1
        return self.lane_of[vid]

    def lane_vehicles(self, lane):
        self.list_reads += 1
        return tuple(v for v, ln in self.lane_of.items() if ln == lane)


def _cars(n, lane="a_0"):
    return {f"h{i}": lane for i in range(n)}


def test_a_quiet_string_is_read_once_then_watched():
    c = FakeCalls(_cars(20))
    w = LaneWatch(c, list(c.lane_of))
    first, same = w.read()
    assert first == ["a_0"] * 20 and not same and c.lane_reads == 20
    for _ in range(5):
        lanes, same = w.read()
        assert same and lanes is first
    assert c.lane_reads == 20 and w.reads == 1 and c.list_reads == 1 + 5


@pytest.mark.parametrize("change", ["host moves", "other enters", "other leaves"])
def test_any_change_on_a_watched_lane_reads_every_host(change):
    cars = {**_cars(20), "x": "a_0"}
    c = FakeCalls(cars)
    hosts = [v for v in cars if v != "x"]
    w = LaneWatch(c, hosts)
    w.read()
    w.read()
    if change == "host moves":
        c.lane_of["h3"] = "a_1"
    elif change == "other enters":
        c.lane_of["y"] = "a_0"
    else:
        del c.lane_of["x"]
    lanes, same = w.read()
    assert w.reads == 2
    assert lanes == [c.lane_of[v] for v in hosts]
    assert same == (change != "host moves")
    # and the new lanes are watched from here on
    lanes2, same2 = w.read()
    assert same2 and lanes2 is lanes and w.reads == 2


def test_a_host_on_no_lane_is_read_every_step():
    cars = _cars(20)
    cars["h5"] = ""  # teleporting
    c = FakeCalls(cars)
    w = LaneWatch(c, list(cars))
    for _ in range(4):
        w.read()
    assert w.reads == 4 and c.list_reads == 0


def test_lanes_left_unwatched_are_not_compared_later():
    """A host teleports (on no lane: not watched) and comes back to the very lane lists of before:
    the watch must not take the old lists' word for it."""
    c = FakeCalls(_cars(20))
    w = LaneWatch(c, list(c.lane_of))
    w.read()
    w.read()
    c.lane_of["h5"] = ""
    lanes, same = w.read()
    assert lanes[5] == "" and not same and w.reads == 2
    c.lane_of["h5"] = "a_0"
    lanes, same = w.read()
    assert lanes == ["a_0"] * 20 and not same and w.reads == 3


def test_too_few_hosts_are_never_watched():
    c = FakeCalls(_cars(LaneWatch.MIN_HOSTS - 1))
    w = LaneWatch(c, list(c.lane_of))
    for _ in range(4):
        w.read()
    assert w.reads == 4 and c.list_reads == 0


def test_lanes_full_of_other_cars_are_not_watched_and_tried_again_later():
    cars = {**_cars(20), **{f"o{i}": "a_0" for i in range(LaneWatch.MAX_PER_HOST * 20 - 20 + 1)}}
    c = FakeCalls(cars)
    hosts = [f"h{i}" for i in range(20)]
    w = LaneWatch(c, hosts)
    for _ in range(LaneWatch.RETRY + 1):
        w.read()
    assert w.reads == LaneWatch.RETRY + 1 and c.list_reads == 1  # once, then it waited
    for v in [v for v in cars if v.startswith("o")][:2]:  # the traffic thins out: watched again
        del c.lane_of[v]
    w.read()
    lists = c.list_reads
    w.read()
    assert w.reads == LaneWatch.RETRY + 2 and c.list_reads == lists + 1
