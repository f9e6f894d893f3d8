"""hosts.placement = "take_over" and the shipped bremen_merge scenario (issue 10): a platoon of the
demand's own cars becomes the string upstream of Bremen's on-ramp, and the ramp traffic merges in
front of it; its cut_in events match SUMO's own lane-change record."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.scenario.model import ScenarioError, load
from cosim.road.osm import front_car, platoon

ROOT = Path(__file__).resolve().parents[1]


def test_front_car_is_the_nearest_at_or_behind_the_position():
    cars = [("a", 10.0), ("b", 55.0), ("c", 50.0), ("d", 80.0)]
    assert front_car(cars, 55.0) == "b"  # at the position counts
    assert front_car(cars, 54.9) == "c"
    assert front_car(cars, 9.0) is None
    assert front_car([], 100.0) is None


def test_platoon_follows_the_chain_and_refuses_a_broken_one():
    chain = {"a": ("b", 20.0), "b": ("c", 35.0), "c": ("d", 200.0), "d": ("", -1.0)}
    assert platoon("a", chain.get, 3) == ("a", "b", "c")
    assert platoon("a", chain.get, 1) == ("a",)
    with pytest.raises(ValueError, match="200 m behind"):  # d is too far behind c for a platoon
        platoon("a", chain.get, 4)
    with pytest.raises(ValueError, match="no follower"):
        platoon("d", chain.get, 2)
    with pytest.raises(ValueError, match="repeats"):
        platoon("x", {"x": ("y", 5.0), "y": ("x", 5.0)}.get, 3)
    with pytest.raises(ValueError):
        platoon("a", chain.get, 0)


@pytest.mark.parametrize("edit, message", [
    (('network = "highway"', 'network = "motorway"'), "take_over needs an OSM network"),
    (('wheel_route_files = ["highway/highway.rou.xml"]', "wheel_route_files = []"), "take_over needs an OSM network"),
    (('placement = "take_over"', 'placement = "teleport"'), "hosts.placement"),
])
def test_take_over_bad_input(tmp_path, edit, message):
    text = (ROOT / "scenarios" / "bremen_merge.toml").read_text()
    assert edit[0] in text
    f = tmp_path / "s.toml"
    f.write_text(text.replace(*edit))
    with pytest.raises(ScenarioError, match=message):
        load(f)


def test_take_over_refuses_a_lead(tmp_path):
    text = (ROOT / "scenarios" / "bremen_merge.toml").read_text() + '\n[lead]\nspeed_kmh = 50\n'
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match="no lead or cut_in"):
        load(f)


@pytest.mark.sumo
def test_bremen_merge_cut_ins_match_sumo_s_lane_change_record(tmp_path):
    """The shipped bremen_merge (edacc): the platoon is taken over where it is (consecutive cars of
    lane 0, front first, each one's leader the host ahead), the ramp traffic cuts in front of it,
    and every lane change into a host's lane ending ahead of it within d_max (SUMO's
    --lanechange-output) is a cut_in event within 0.5 s and vice versa: precision and recall 100 %."""
    from test_events import demand_lengths, host_tracks

    from cosim.results import events as ev
    from cosim.results.writer import read_log
    from cosim.runner import run_scenario
    from cosim.sumo import lanechanges as lc
    from cosim.road import osm

    text = (ROOT / "scenarios" / "bremen_merge.toml").read_text()
    out_xml = tmp_path / "lc.xml"
    text = text.replace('extra_args = [', f'extra_args = ["--lanechange-output", "{out_xml}", ', 1)
    assert str(out_xml) in text
    f = tmp_path / "bremen.toml"
    f.write_text(text)
    sc = load(f)
    res = run_scenario(sc, tmp_path / "out", plot=False, quiet=True, variants=["edacc"], jobs=1)
    assert res.complete
    take = res.summary["variants"]["edacc"]["take_over"]
    log, events = read_log(res.out_dir), ev.read_events(res.out_dir)
    log, events = log[log.variant == "edacc"], events[events.variant == "edacc"]
    hosts = log[log.role == "host"]
    first = hosts[hosts.t == 0].sort_values("string_pos")
    assert list(first.vehicle) == take["hosts"] and len(take["hosts"]) == sc.hosts.count
    assert list(first.leader.iloc[1:]) == take["hosts"][:-1]  # a platoon: each host follows the one ahead
    assert (first.lane == sc.hosts.lane).all() and np.all(np.diff(take["start_m"]) < 0)  # front first
    assert take["start_m"][0] <= sc.hosts.depart_pos
    assert not events[events.type == "collision"].size
    # every host drives bremen_main to its end and leaves (the run ends with the last arrival)
    assert sorted(events[events.type == "arrived"].vehicle) == sorted(take["hosts"])
    assert res.summary["comparison"]["edacc"]["completed"] == sc.hosts.count
    route = osm.find_route("bremen_main")
    # each host's front along the route: its position at t = 0 plus the distance driven since
    depart = np.array(take["start_m"]) - first.x.to_numpy()
    changes = lc.read_lanechanges(out_xml)
    lengths = demand_lengths(sc.route_files)
    lengths = {c.vehicle: lengths[c.vtype] for c in changes if c.vtype in lengths}
    ref = lc.reference_cut_ins(changes, host_tracks(log, depart), route, lengths,
                               t0=sc.hosts.depart + sc.step, step=sc.step)
    cut = events[events.type == "cut_in"]
    precision, recall, unmatched, missed = lc.match_cut_ins(list(zip(cut.vehicle, cut.t, cut.other)), ref)
    print(f"Bremen edacc: {len(ref)} lane changes cut in, {len(cut)} cut_in events; precision {precision:.0%}, "
          f"recall {recall:.0%}")
    assert len(ref) >= 3 and all(c.startswith("ramp.") for _, _, c, _ in ref)  # the ramp's traffic merges
    assert (precision, recall) == (1.0, 1.0), (unmatched, missed)
