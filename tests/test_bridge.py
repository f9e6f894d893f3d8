"""The SUMO bridge with the real libsumo: sensing, cut-ins, speed limits, events, backstop."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.runner import run_variant_to_parquet
from cosim.scenario.model import load
from cosim.sumo.bridge import CoSimulation, SumoSession, sumo_args

pytestmark = pytest.mark.sumo

BASE = """
[scenario]
name = "bridge"
network = "motorway"
duration = {duration}

[hosts]
count = {count}
speed_kmh = 60
set_speed_kmh = 60
{hosts}

[lead]
speed_kmh = 60
gap = 40.0
{lead}

{extra}

[variants.v]
controller = "{controller}"
{vextra}
"""


def run(tmp_path: Path, duration=40.0, count=1, hosts="", lead="", extra="", controller="edacc", vextra=""):
    f = tmp_path / "s.toml"
    f.write_text(BASE.format(duration=duration, count=count, hosts=hosts, lead=lead, extra=extra,
                             controller=controller, vextra=vextra))
    sc = load(f)
    res = run_variant_to_parquet(sc, "v", str(tmp_path / "part"))
    assert not res["error"], res["error"]
    df = pd.read_parquet(tmp_path / "part" / "log.parquet")
    return df, res


def test_radar_gap_is_true_bumper_gap(tmp_path):
    """getLeader's gap excludes the host's minGap; the bridge adds it back (checked against lane positions)."""
    f = tmp_path / "s.toml"
    f.write_text(BASE.format(duration=5.0, count=2, hosts="gap = 17.0", lead="", extra="", controller="edacc",
                             vextra=""))
    sc = load(f)
    cs = CoSimulation(sc, sc.variant("v"), tmp_path / "w")
    with SumoSession(sumo_args(sc, cs.net, cs.additional_file())) as s:
        cs.insert(s.api)
        sensors = cs.sensors(s)
        V = s.api.vehicle
        for _ in range(20):
            s.api.simulationStep()
            snap = sensors.snapshot(0.0, sensors.speeds(), cs.flags, refresh_gps=False)
            assert snap.leader[1] == "host0"
            gap, vl = snap.gap[1], snap.v_leader[1]
            true = V.getLanePosition("host0") - V.getLength("host0") - V.getLanePosition("host1")
            assert gap == pytest.approx(true, abs=1e-9)
            assert vl == pytest.approx(V.getSpeed("host0"), abs=1e-12)
        assert V.getMinGap("host1") > 0  # so the test would fail without the correction


def test_a_step_reads_each_other_vehicles_speed_and_lane_once(tmp_path, monkeypatch):
    """The others' speeds read for the log's acceleration (speeds_of) are the snapshot's too, and a
    neighbour's lane read by the neighbour radar is its log lane: each is read once a step, and the
    snapshot says what a snapshot that reads them all again says."""
    f = tmp_path / "s.toml"
    f.write_text(BASE.format(duration=5.0, count=1, hosts="", lead="", extra="", controller="edacc", vextra=""))
    sc = load(f)
    cs = CoSimulation(sc, sc.variant("v"), tmp_path / "w")
    with SumoSession(sumo_args(sc, cs.net, cs.additional_file())) as s:
        cs.insert(s.api)
        V = s.api.vehicle
        V.add("car", V.getRouteID("host0"), typeID=V.getTypeID("host0"), depart="now", departLane="1",
              departPos=str(V.getLanePosition("host0") + 10.0), departSpeed=str(V.getSpeed("host0")))
        s.api.simulationStep()
        sensors = cs.sensors(s)
        c = sensors.c
        reads: list[tuple[str, str]] = []
        speed, lane_id = c.speed, c.lane_id
        c.speed = lambda vid: reads.append(("speed", vid)) or speed(vid)
        c.lane_id = lambda vid: reads.append(("lane", vid)) or lane_id(vid)
        lateral = V.getLateralLanePosition  # read by the neighbour radar alone (Sensors._entering)
        monkeypatch.setattr(V, "getLateralLanePosition", lambda vid: reads.append(("lateral", vid)) or lateral(vid))
        looked = 0  # steps at which the neighbour radar read the car's lane before the log did
        others = [("lead", "lead"), ("car", "traffic")]
        for k in range(30):
            s.api.simulationStep()
            present = set(s.api.vehicle.getIDList())
            v_host = sensors.speeds()
            reads.clear()
            read: dict[str, float] = {}
            v_others = sensors.speeds_of(["lead", "car", "gone"], present, read)
            assert set(read) == {"lead", "car"} and np.isnan(v_others[2])
            snap = sensors.snapshot(0.1 * k, v_host, cs.flags, refresh_gps=False, others=others, speeds=read)
            for vid in ("lead", "car"):
                assert reads.count(("speed", vid)) == 1, reads
                assert reads.count(("lane", vid)) <= 1, reads
            looked += ("lateral", "car") in reads and ("lane", "car") in reads
            again = sensors.snapshot(0.1 * k, v_host, cs.flags, refresh_gps=False, others=others)
            np.testing.assert_array_equal(snap.others.v, v_others[:2])
            for name in ("v", "x", "gap", "v_leader", "lane", "v_limit"):
                np.testing.assert_array_equal(getattr(snap.others, name), getattr(again.others, name))
            np.testing.assert_array_equal(snap.gap, again.gap)
        assert looked >= 10  # (so the lane count above could fail: two readers of that lane at those steps)


def test_cut_in_and_cut_out(tmp_path):
    extra = """
[[cut_in]]
at = 10.0
speed_kmh = 45
gap = 20.0
leave_at = 25.0
"""
    df, res = run(tmp_path, duration=45.0, extra=extra)
    h = df[df.role == "host"]
    c = df[df.role == "cut_in"]
    assert len(c) > 0 and res["collisions"] == []
    t_seen = h.t[h.leader == "cut_in0"]
    assert 9.9 <= t_seen.min() <= 10.3  # seen when it changes lane at 10 s
    assert t_seen.max() <= 25.3  # and gone after the cut-out at 25 s
    gap_at_cut = h.gap[np.isclose(h.t, t_seen.min())].iloc[0]
    assert gap_at_cut == pytest.approx(20.0, abs=2.0)  # the stated gap (the host's speed is predicted 3 s ahead)
    assert "Trail" in set(h.state[(h.t > 11) & (h.t < 25)])
    assert h.v[(h.t > 20) & (h.t < 25)].min() * 3.6 < 50  # slowed for the 45 km/h intruder
    assert (h.leader[h.t > 27] == "lead").all()


def test_neighbor_radar_sees_a_car_entering_before_its_centre_crosses(tmp_path):
    extra = """
[sumo]
lanechange_duration = 3.0
neighbor_radar = {nb}

[[cut_in]]
at = 10.0
speed_kmh = 55
gap = 25.0
"""
    first = {}
    for nb in ("true", "false"):
        d = tmp_path / nb
        d.mkdir()
        df, _ = run(d, duration=20.0, extra=extra.format(nb=nb))
        h = df[df.role == "host"]
        first[nb] = h.t[h.leader == "cut_in0"].min()
    assert first["true"] + 0.5 <= first["false"]  # getNeighbors sees the body overlap earlier


def test_timed_speed_sign(tmp_path):
    extra = """
[[speed_sign]]
at = 10.0
speed_kmh = 40
"""
    df, _ = run(tmp_path, duration=40.0, lead="[[lead.profile]]\nat = 0.0\nspeed_kmh = 80", extra=extra)
    h = df[df.role == "host"]
    lim = h.v_limit.to_numpy() * 3.6
    t = h.t.to_numpy()
    assert np.allclose(lim[t < 9.9], 120, atol=1e-3) and np.allclose(lim[t > 10.2], 40, atol=1e-3)
    assert "Speed_Limit" in set(h.state)
    assert abs(h.v.iloc[-1] * 3.6 - 40) < 1.0


def test_position_zone_with_lookahead(tmp_path):
    extra = """
[[speed_zone]]
start = 800.0
end = 2000.0
speed_kmh = 40
"""
    df, _ = run(tmp_path, duration=60.0, lead="[[lead.profile]]\nat = 0.0\nspeed_kmh = 90", extra=extra)
    h = df[df.role == "host"]
    inside = h.v_limit.to_numpy() * 3.6 < 41
    k = np.argmax(inside)
    assert k > 0
    assert h.v.iloc[k] * 3.6 <= 40 + 1.0  # slowed before the sign, from the GPS look-ahead
    assert h.state.iloc[k - 20] == "Speed_Limit"  # already in Speed_Limit 2 s before the zone


def test_fault_set_and_flat_events(tmp_path):
    extra = """
[[event]]
at = 5.0
kind = "fault"
[[event]]
at = 10.0
kind = "fault"
value = false
[[event]]
at = 20.0
kind = "set"
value = false
[[event]]
at = 25.0
kind = "set"
value = true
[[event]]
at = 30.0
kind = "flat"
host = 1
"""
    df, _ = run(tmp_path, duration=60.0, count=3, extra=extra)
    h = df[df.role == "host"]

    def states(pos, a, b):
        return set(h.state[(h.string_pos == pos) & (h.t >= a) & (h.t < b)])

    assert states(0, 5.2, 10.0) == {"Standby"}
    assert states(0, 20.1, 25.0) == {"OFF"}
    off = h[(h.string_pos == 0) & (h.t > 20.1) & (h.t < 25)]
    assert off.a_des.isna().all() and (off.throttle == 0).all() and (off.brake_torque == 0).all()  # coasting
    assert states(0, 12.0, 20.0) <= {"Cruise", "Trail"}
    assert states(1, 30.1, 60.0) == {"Flat"}
    assert "Flat" not in states(0, 0, 60) | states(2, 0, 60)


def test_backstop_overrides_are_reported(tmp_path):
    df, res = run(tmp_path, duration=40.0, controller="cc", hosts="backstop = true",
                  lead="[[lead.profile]]\nat = 2.0\nspeed_kmh = 20\naccel = 3.0")
    assert res["overrides"] > 0  # SUMO's safe speed clipped the blind cruise controller
    assert res["collisions"] == []
    assert df.override.sum() == res["overrides"]


def test_sumo_acc_variant(tmp_path):
    df, res = run(tmp_path, duration=60.0, count=2, controller="sumo-acc",
                  lead="[[lead.profile]]\nat = 5.0\nspeed_kmh = 40\naccel = 1.0")
    h = df[df.role == "host"]
    assert res["collisions"] == [] and (h.gap > 0).all()
    assert h.v.iloc[-1] * 3.6 == pytest.approx(40, abs=2.0)
    assert (h.state == "").all() and h.a_des.isna().all() and (h.controller == "sumo-acc").all()
