"""The real-traffic scenario pieces of issue 10: lane closures (sumo.closed_lanes), the Bremen
network, and the shipped traffic scenarios' validity.  Short runs with real libsumo."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from cosim.runner import run_scenario
from cosim.scenario.model import load

ROOT = Path(__file__).resolve().parents[1]

SHORT = """
[scenario]
name = "closure"
network = "motorway"
duration = 1.0
step = 0.1
[hosts]
count = 1
plant = "lag"
speed_kmh = 72
set_speed_kmh = 72
lane = {lane}
depart_pos = 100.0
[sumo]
closed_lanes = [{closed}]
[variants.edacc]
controller = "edacc"
"""


def run(tmp_path, lane: int, closed: str):
    tmp_path.mkdir(parents=True, exist_ok=True)
    f = tmp_path / "s.toml"
    f.write_text(SHORT.format(lane=lane, closed=closed))
    return run_scenario(load(f), tmp_path / "out", plot=False, quiet=True, jobs=1)


@pytest.mark.sumo
def test_a_closed_lane_takes_no_vehicle(tmp_path):
    """A host cannot be inserted into a closed lane; the lane beside it is open."""
    out = run(tmp_path, 1, '"mw0_1"')
    assert out.failed == ("edacc",)
    assert "host0" in (err := out.summary["variants"]["edacc"]["error"]) and "departLane" in err  # SUMO: not allowed
    ok = run(tmp_path / "b", 0, '"mw0_1"')
    assert ok.complete and not ok.failed


@pytest.mark.sumo
def test_an_unknown_closed_lane_is_an_error_that_names_the_key(tmp_path):
    out = run(tmp_path, 0, '"nope_7"')
    assert "sumo.closed_lanes" in out.summary["variants"]["edacc"]["error"]


@pytest.mark.parametrize("name", ["a10_traffic", "a10_jam", "bremen_merge"])
def test_shipped_traffic_scenarios_load(name):
    sc = load(ROOT / "scenarios" / f"{name}.toml")
    assert sc.route_files and {"edacc", "acc", "sumo-acc"} <= {v.name for v in sc.variants}


def test_the_bremen_network_is_its_motorway_route():
    from cosim.road import osm
    from cosim.road.networks import network

    net = network("highway")
    assert net.net_file.name == "highway.net.xml" and net.net_file.is_file()
    assert net.main_route == osm.find_route("bremen_main").edges
    assert net.ramp_route == osm.find_route("bremen_ramp").edges


ROUTE_END_M = 2766.6  # m, a10_east's length (docs/networks.md)


@pytest.mark.sumo
@pytest.mark.slow
def test_every_host_of_a10_traffic_completes_its_route(tmp_path):
    """The shipped a10_traffic, all five variants: every host drives a10_east to its end and leaves
    the network (an `arrived` event, no log row from then on, no bridge error); the run ends at the
    last arrival, before `duration`; the comparison table has each host's travel time."""
    from cosim.results.events import read_events
    from cosim.results.writer import read_log
    from cosim.sumo.bridge import CoSimulation

    sc = load(ROOT / "scenarios" / "a10_traffic.toml")
    names = [v.name for v in sc.variants]
    assert set(names) == {"edacc", "acc", "cacc", "sumo-acc", "krauss"}
    out = run_scenario(sc, tmp_path / "out", plot=True, quiet=True, jobs=2)
    assert out.complete and not out.failed
    assert (out.out_dir / "comparison.png").is_file()
    log, ev = read_log(out.out_dir), read_events(out.out_dir)
    depart = CoSimulation(sc, sc.variant("edacc"), tmp_path / "w").depart_distances(sc.hosts.speed)
    for name in names:
        row = out.summary["comparison"][name]
        assert (row["completed"], row["hosts"]) == (3, 3), (name, row["per_host"])
        arrived = ev[(ev.variant == name) & (ev.type == "arrived")].set_index("vehicle")
        assert sorted(arrived.index) == ["host0", "host1", "host2"]
        hosts = log[(log.variant == name) & (log.string_pos >= 0)]
        assert hosts.t.max() < sc.duration - 10.0  # the run ended with the last arrival
        for i, h in enumerate(["host0", "host1", "host2"]):
            t_arr = float(arrived.loc[h, "t"])
            mine = hosts[hosts.vehicle == h]
            assert mine.t.max() < t_arr and mine.t.max() >= t_arr - 0.1 - 1e-9  # rows until the step before
            p = row["per_host"][h]
            assert p["completed"] and p["travel_time"] == pytest.approx(t_arr)
            # its front was within one step (v dt, plus rounding) of the route's end at its last row
            end = depart[i] + float(mine.x.iloc[-1])
            assert ROUTE_END_M - float(mine.v.iloc[-1]) * sc.step - 0.5 <= end <= ROUTE_END_M + 0.5, (name, h, end)
        assert row["travel_time_max"] == pytest.approx(float(arrived.t.max()))
        assert row["collisions"] == 0
    # the A10 is 100 km/h throughout and the set speed 100 km/h: the EDACC never exceeds it by 2 km/h
    assert out.summary["comparison"]["edacc"]["speeding_time"] == 0.0
    assert out.summary["comparison"]["edacc"]["zone_excess_max"] is None  # no lower-limit zone on the A10


LOOKAHEAD_ZONE = """
[[speed_sign]]
at = 0.0
speed_kmh = 80
edges = ["264308376"]

[variants.edacc]
controller = "edacc"

[variants.edacc-no-lookahead]
controller = "edacc"
params = { limit_lookahead = false }
"""


@pytest.mark.sumo
@pytest.mark.slow
def test_with_look_ahead_the_edacc_keeps_a_lower_limit_from_1_s_into_the_zone(tmp_path):
    """a10_traffic with an 80 km/h zone on a10_east's last edge (1771 m to the end;
    benchmarks/lookahead_study.py): with look-ahead, no EDACC host is above 80 + 2 km/h once 1 s
    into the zone; without it (the paper's Speed_Limit) the hosts that meet the sign at speed are
    (docs/traffic.md: 16 km/h over), so the check can fail."""
    text = (ROOT / "scenarios" / "a10_traffic.toml").read_text()
    f = tmp_path / "a10_zone.toml"
    f.write_text(text.partition("[variants.edacc]")[0] + LOOKAHEAD_ZONE)
    out = run_scenario(load(f), tmp_path / "out", plot=False, quiet=True, jobs=2)
    assert out.complete and not out.failed
    on, off = out.summary["comparison"]["edacc"], out.summary["comparison"]["edacc-no-lookahead"]
    assert on["completed"] == off["completed"] == 3
    assert on["zone_excess_max"] is not None and on["zone_excess_max"] <= 2.0 / 3.6
    assert on["zone_speeding_time"] == 0.0
    assert off["zone_excess_max"] > 2.0 / 3.6 and off["zone_speeding_time"] > 0.0
    assert on["collisions"] == off["collisions"] == 0


def stop_and_go_cycles(v, stop: float = 0.1, moving: float = 1.0) -> int:
    """Standstill-and-move-off cycles of a speed trace: below `stop` m/s, then above `moving` m/s."""
    n, stopped = 0, False
    for x in v:
        if x < stop and not stopped:
            stopped = True
        elif x > moving and stopped:
            stopped, n = False, n + 1
    return n


@pytest.mark.sumo
@pytest.mark.slow
def test_a10_jam_every_edacc_host_stops_and_moves_off_three_times(tmp_path):
    """The shipped a10_jam, edacc, to the route's end (about 580 s of SUMO time, 10 s of wall time):
    every EDACC host comes to a standstill (< 0.1 m/s) and moves off (> 1 m/s) at least 3 times
    (measured 6 / 6 / 5), without SET action, without collision, never drops to Standby or OFF after
    its engagement, and completes its route.  (A 300 s cut of the run, the first version of this
    test, gave 2 cycles per host after the LLC's brake-release change: too close to its edge.)"""
    f = ROOT / "scenarios" / "a10_jam.toml"
    out = run_scenario(load(f), tmp_path / "out", plot=False, quiet=True, variants=["edacc"], jobs=1)
    assert out.complete and not out.failed
    from cosim.results.writer import read_log

    log = read_log(out.out_dir)
    hosts = log[log.string_pos >= 0]
    assert sorted(hosts.vehicle.unique()) == ["host0", "host1", "host2"]
    for h, g in hosts.groupby("vehicle"):
        g = g.sort_values("t")
        assert stop_and_go_cycles(g.v.to_numpy()) >= 3, h
        state = g.state.to_numpy()
        engaged = (~np.isin(state, ["Standby", "OFF"])).nonzero()[0]
        assert engaged.size and engaged[0] <= 10  # engaged within 1 s (the Standby dwell after SET)
        assert not np.isin(state[engaged[0]:], ["Standby", "OFF"]).any(), h
        assert g.gap.min() > 2.5  # never closer than SUMO's collision test (the host vType's minGap)
    assert out.summary["comparison"]["edacc"]["collisions"] == 0
    assert out.summary["variants"]["edacc"]["collisions"]["count"] == 0
    assert out.summary["comparison"]["edacc"]["completed"] == 3  # every host reached the route's end
