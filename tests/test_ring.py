"""The ring road (cosim.road.ring), built with netconvert and driven with real libsumo."""

from __future__ import annotations

import pytest

from cosim.road import ring as ringmod
from cosim.road.networks import NetworkError

pytestmark = pytest.mark.sumo
C = 230.0  # m, Sugiyama et al. 2008


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("ring-cache")


@pytest.fixture(scope="module")
def one_lane(cache):
    return ringmod.ring(C, 1, cache_dir=cache)


def _start(info, extra=(), additional=True):
    import libsumo

    args = ["sumo", "-n", str(info.net_file), "--step-length", "0.1", "--no-step-log", "true",
            "--time-to-teleport", "-1", "--collision.action", "warn", "--seed", "7", *extra]
    if additional:
        args += ["-a", str(info.additional_file)]
    libsumo.start(args)
    return libsumo


def test_ring_has_the_circumference_on_every_lane(one_lane, cache):
    import sumolib

    assert one_lane.edges == ("e0", "e1", "e2", "e3")
    assert one_lane.length == pytest.approx(C, abs=1e-3)
    assert one_lane.additional_file.is_file() and one_lane.net_file.is_file()
    two = ringmod.ring(C, 2, cache_dir=cache)
    net = sumolib.net.readNet(str(two.net_file), withInternal=True)
    for e in two.edges:
        assert [round(ln.getLength(), 6) for ln in net.getEdge(e).getLanes()] == [two.edge_length] * 2
    assert two.length == pytest.approx(C, abs=1e-3) and two.net_file != one_lane.net_file
    # cached: the same folder, not rebuilt
    stamp = one_lane.net_file.stat().st_mtime_ns
    again = ringmod.ring(C, 1, cache_dir=cache)
    assert again == one_lane and again.net_file.stat().st_mtime_ns == stamp


def test_positions_round_the_ring(one_lane):
    for s in (0.0, 10.0, 57.4, 100.0, 229.9, 230.0, 260.0):
        e, pos = one_lane.locate(s)
        d = one_lane.distance(e, pos)
        diff = (d - s + C / 2) % C - C / 2  # round the ring
        assert abs(diff) <= max(one_lane.internal_lengths) + 1e-9  # inside a junction: moved to the next edge
        assert (diff == pytest.approx(0.0, abs=1e-9)) or pos == 0.0
    slots = one_lane.slots(22)
    ds = [one_lane.distance(e, p) for e, p in slots]
    gaps = [(ds[k] - ds[k + 1]) % C for k in range(21)]
    assert max(gaps) - min(gaps) < 0.7 and sum(gaps) == pytest.approx(C * 21 / 22, abs=0.7)


@pytest.mark.parametrize("kw,match", [({"circumference": 20.0}, "too small"), ({"lanes": 0}, "lanes"),
                                      ({"n_edges": 2}, "n_edges"), ({"speed": -1.0}, "speed"),
                                      ({"circumference": float("nan")}, "circumference")])
def test_bad_ring_arguments(kw, match, tmp_path):
    args = {"circumference": C, "lanes": 1, **kw}
    with pytest.raises(NetworkError, match=match):
        ringmod.ring(args.pop("circumference"), args.pop("lanes"), cache_dir=tmp_path, **args)


def _add_krauss(lib, info, n):
    lib.vehicletype.copy("DEFAULT_VEHTYPE", "human")
    lib.vehicletype.setLength("human", 4.0)
    lib.vehicletype.setMinGap("human", 1.0)
    for k, (edge, pos) in enumerate(info.slots(n)):
        lib.vehicle.add(f"car{k}", info.route_id(edge), typeID="human", departPos=f"{pos:.3f}", departSpeed="0")


@pytest.mark.parametrize("n", [5, 22])
def test_krauss_cars_circulate_for_600_s(one_lane, n):
    lib = _start(one_lane)
    try:
        _add_krauss(lib, one_lane, n)
        arrived = teleports = collisions = 0
        for _ in range(6000):
            lib.simulationStep()
            arrived += lib.simulation.getArrivedNumber()
            teleports += lib.simulation.getStartingTeleportNumber()
            collisions += lib.simulation.getCollidingVehiclesNumber()
            assert lib.vehicle.getIDCount() == n
        assert lib.simulation.getTime() == pytest.approx(600.0)
        laps = [lib.vehicle.getDistance(v) / C for v in lib.vehicle.getIDList()]
        print(f"\n{n} cars: laps {min(laps):.1f}-{max(laps):.1f}")
        assert arrived == 0 and teleports == 0 and collisions == 0
        assert min(laps) > 5  # they drove round and round
        assert all(lib.vehicle.getRoadID(v) in one_lane.edges or lib.vehicle.getRoadID(v).startswith(":")
                   for v in lib.vehicle.getIDList())
    finally:
        lib.close()


def test_without_the_rerouters_the_cars_leave(one_lane):
    lib = _start(one_lane, additional=False)
    try:
        for e in one_lane.edges:  # the same routes, without the rerouters
            i = one_lane.edges.index(e)
            lib.route.add(one_lane.route_id(e), list(one_lane.edges[i:] + one_lane.edges[:i]))
        _add_krauss(lib, one_lane, 5)
        arrived = 0
        for _ in range(1200):
            lib.simulationStep()
            arrived += lib.simulation.getArrivedNumber()
        assert arrived == 5 and lib.vehicle.getIDCount() == 0
    finally:
        lib.close()


def test_one_lap_in_sumo_is_the_circumference(one_lane):
    # a car at exactly 10 m/s (speedMode 0) is back where it started after C / 10 s = 23 s
    lib = _start(one_lane)
    try:
        lib.vehicle.add("probe", one_lane.route_id("e1"), departPos="5", departSpeed="10")
        lib.simulationStep()
        lib.vehicle.setSpeedMode("probe", 0)
        lib.vehicle.setSpeed("probe", 10.0)
        d0 = lib.vehicle.getDistance("probe")
        edge0, pos0 = lib.vehicle.getRoadID("probe"), lib.vehicle.getLanePosition("probe")
        for _ in range(230):
            lib.simulationStep()
        assert lib.vehicle.getDistance("probe") - d0 == pytest.approx(C, abs=1e-6)
        assert lib.vehicle.getRoadID("probe") == edge0
        assert lib.vehicle.getLanePosition("probe") == pytest.approx(pos0, abs=1e-3)
    finally:
        lib.close()


# ----------------------------------------------------------------- the ring as a scenario network


def test_ring_is_a_network_of_networks_py(cache):
    from cosim.road.networks import SpeedZone, available, network

    assert "ring" in available()
    net = network("ring", length=C, lanes=2, cache_dir=cache)
    assert net.kind == "ring" and net.main_route == ("e0", "e1", "e2", "e3") and net.lanes == (2,) * 4
    assert net.length == pytest.approx(C, abs=1e-3)
    assert [p.name for p in net.additional_files] == ["ring.add.xml"] and net.additional_files[0].is_file()
    with pytest.raises(NetworkError, match="speed zones"):
        network("ring", [SpeedZone(10.0, 20.0, 5.0)], cache_dir=cache)
    with pytest.raises(NetworkError, match="lanes"):
        network("ring", lanes=0, cache_dir=cache)


# -------------------------------------------------------------------- placements (no SUMO needed)


@pytest.mark.parametrize("slots,hosts,expected", [(22, 1, [0]), (22, 2, [0, 11]), (10, 3, [0, 3, 6]), (4, 4, [0, 1, 2, 3])])
def test_hosts_are_spread_evenly(slots, hosts, expected):
    from cosim.road.ring_traffic import host_slots

    assert host_slots(slots, hosts) == expected


def test_plan_places_every_car_once_with_bounded_jitter(one_lane):
    from cosim.road.ring_traffic import HUMAN_TYPE, plan

    ps = plan(one_lane, vehicles=22, lanes=1, host_lane=0, host_types=["h0", "h1"], jitter=1.0, seed=3)
    assert [p.vid for p in ps if p.vtype != HUMAN_TYPE] == ["host0", "host1"] and len({p.vid for p in ps}) == 22
    for k, p in enumerate(ps):
        nominal = (-k * C / 22) % C
        off = (p.s - nominal + C / 2) % C - C / 2
        assert abs(off) <= 0.5 + max(one_lane.internal_lengths) + 1e-9  # jitter/2, or moved out of a junction
        assert one_lane.distance(p.route.removeprefix("ring_from_"), p.pos) == pytest.approx(p.s)
    again = plan(one_lane, vehicles=22, lanes=1, host_lane=0, host_types=["h0", "h1"], jitter=1.0, seed=3)
    assert again == ps  # a pure function of the seed


# ------------------------------------------------------------------------- the metric (synthetic log)


def _synthetic_log():
    """3 human cars and a host, 2 Hz over 0..100 s: humans oscillate with known speeds, the host is constant."""
    import numpy as np
    import pandas as pd

    t = np.arange(0.0, 100.0 + 1e-9, 0.5)
    rows = []
    for i in range(3):
        v = 5.0 + (i + 1) * np.sin(2 * np.pi * t / 20.0) * (t < 50)  # waves before t = 50 s, none after
        rows.append(pd.DataFrame({"variant": "a", "t": t, "vehicle": f"human{i}", "role": "traffic", "v": v,
                                  "x": np.cumsum(v) * 0.5}))
    rows.append(pd.DataFrame({"variant": "a", "t": t, "vehicle": "host0", "role": "host", "v": 9.0, "x": 9.0 * t}))
    return pd.concat(rows, ignore_index=True)


def test_ring_metric_is_the_pooled_std_of_the_human_cars():
    import numpy as np

    from cosim.results.ring_summary import ring_metrics

    df = _synthetic_log()
    m = ring_metrics(df, {"before": (0.0, 40.0), "after": (60.0, 100.0)})
    hum = df[(df.role == "traffic") & (df.t <= 40.0)]["v"].to_numpy()
    assert hum.size == 3 * 81
    # independent reference: sin^2 averages 1/2 over whole periods (0..40 s is two periods of 20 s,
    # sampled 80 times each plus the end point), so the pooled variance is mean((i+1)^2)/2 = 14/6
    assert m["before"]["speed_std"] == pytest.approx(np.sqrt(14.0 / 6.0), rel=0.02)
    assert m["before"]["speed_std"] == pytest.approx(float(np.std(hum)), abs=1e-12)
    assert m["after"]["speed_std"] == pytest.approx(0.0, abs=1e-12) and m["after"]["speed_mean"] == pytest.approx(5.0)
    assert m["reduction"] == pytest.approx(1.0)
    assert m["before"]["cars"] == 3 and m["before"]["host_speed_std"] == pytest.approx(0.0)  # the host is not pooled
    assert m["before"]["speed_max"] == pytest.approx(8.0, abs=0.01) and m["before"]["speed_min"] == pytest.approx(2.0, abs=0.01)


def test_jam_speed_tracks_the_slowest_car_backwards():
    import numpy as np

    from cosim.results.ring_summary import jam_speed

    # 10 cars at 6 m/s spread over a ring of 100 m; the slowest car is the one the jam (moving at -2 m/s) is at
    t = np.repeat(np.arange(0.0, 60.0, 0.5), 10)
    k = np.tile(np.arange(10), t.size // 10)
    s = (k * 10.0 + 6.0 * t) % 100.0
    jam = (50.0 - 2.0 * t) % 100.0
    d = np.abs((s - jam + 50.0) % 100.0 - 50.0)
    v = 1.0 + d / 10.0  # slowest at the jam
    assert jam_speed(t, k, v, s, 100.0) == pytest.approx(-2.0, abs=0.3)
    assert jam_speed(t, k, np.full(t.size, 6.0), s, 100.0) is None  # no jam


# ------------------------------------------------------------------------------ scenario keys


def _ring_doc(**over):
    doc = {"scenario": {"name": "r", "duration": 30.0, "network": "ring", "log_traffic": "all"},
           "hosts": {"speed": 0.0, "set_speed": 8.0},
           "ring": {"engage_at": 10.0, "window": 10.0},
           "variants": {"human": {"controller": "edacc", "human_hosts": True}, "edacc": {"controller": "edacc"}}}
    for k, v in over.items():
        sec, _, key = k.partition("__")
        if v is None:
            doc[sec].pop(key) if key else doc.pop(sec)
        elif key:
            doc.setdefault(sec, {})[key] = v
        else:
            doc[sec] = v
    return doc


@pytest.mark.parametrize("over,key,words", [
    ({"ring__params": {"accel": 0.0}}, "ring.params.accel", "must be > 0"),
    ({"ring__params": {"sigma": 0.5}}, "ring.params.sigma", "not an attribute"),
    ({"ring__model": "Krauss", "ring__params": {"sigma": 1.5}}, "ring.params.sigma", "<= 1"),
    ({"ring__vehicles": 60}, "ring.vehicles", "too close"),
    ({"hosts__count": 23}, "hosts.count", "do not fit"),
    ({"hosts__lane": 1}, "hosts.lane", "does not exist"),
    ({"ring__engage_at": 40.0}, "ring.engage_at", "not before the end"),
    ({"lead": {"speed": 5.0}}, "lead", "has none"),
    ({"scenario__network": "motorway"}, "ring", "only for scenario.network"),
    ({"scenario__network": "motorway", "ring": None}, "variants.human.human_hosts", "only for"),
])
def test_bad_ring_keys_are_errors_naming_the_key(over, key, words, tmp_path):
    from pathlib import Path

    from cosim.scenario.model import from_dict
    from cosim.scenario.schema import ScenarioError

    with pytest.raises(ScenarioError) as e:
        from_dict(_ring_doc(**over), Path(tmp_path / "r.toml"))
    assert e.value.key == key and words in e.value.problem, str(e.value)


def test_ring_defaults_and_windows(tmp_path):
    from pathlib import Path

    from cosim.scenario.model import from_dict

    sc = from_dict(_ring_doc(ring=None), Path(tmp_path / "r.toml"))  # [ring] may be omitted: its defaults
    r = sc.ring
    assert (r.circumference, r.vehicles, r.lanes, r.model) == (230.0, 22, 1, "IDM")
    assert r.params == {"accel": 1.0, "decel": 1.5, "tau": 1.0, "minGap": 2.0, "delta": 4.0, "maxSpeed": 15.0,
                        "emergencyDecel": 9.0}
    assert r.windows(900.0) == {"before": (0.0, 0.0), "after": (600.0, 900.0)}
    sc = from_dict(_ring_doc(), Path(tmp_path / "r.toml"))
    assert sc.ring.windows(30.0) == {"before": (0.0, 10.0), "after": (20.0, 30.0)}
    assert [v.human_hosts for v in sc.variants] == [True, False]


# ------------------------------------------------------------------------ end to end (real libsumo)


def test_shipped_ring_scenario_validates():
    import subprocess
    import sys
    from pathlib import Path

    f = Path(__file__).resolve().parents[1] / "scenarios" / "ring.toml"
    p = subprocess.run([sys.executable, "-m", "cosim", "validate", str(f)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and "variants all_human, edacc, edacc_fast" in p.stdout, p.stderr


def test_cli_ring_run_keeps_the_cars_circulating_and_writes_the_metric(tmp_path):
    import json
    import subprocess
    import sys

    import numpy as np
    import pandas as pd
    import tomli_w

    from cosim.results.ring_summary import positions

    doc = _ring_doc()
    doc["scenario"]["log_every"] = 5
    f = tmp_path / "ring.toml"
    f.write_text(tomli_w.dumps(doc))
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(f), "--out", str(tmp_path / "out"), "--quiet"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    log = pd.read_parquet(tmp_path / "out" / "log.parquet")
    for name in ("human", "edacc"):
        v = s["variants"][name]
        assert v["complete"] and v["collisions"]["count"] == 0 and v["teleports"] == 0
        sub = log[log.variant == name]
        last = sub[sub.t == sub.t.max()]
        assert len(last) == 22 and (last.role == "traffic").sum() == 21  # nobody left the ring
        assert set(sub["edge"]) >= {"e0", "e1", "e2", "e3"}
        edges = sub[sub.edge.str.startswith("e")].groupby("vehicle")["edge"].agg(lambda e: "".join(e))
        assert edges.str.contains("e3e0").sum() >= 5  # round the ring: from its last edge onto its first
        assert (sub.groupby("vehicle")["x"].max() > 40.0).all()
        r = v["ring"]
        hum = sub[(sub.role == "traffic") & (sub.t >= 20.0 - 1e-9)]
        assert r["after"]["speed_std"] == pytest.approx(float(np.std(hum["v"])), abs=1e-9)
        assert r["before"]["t"] == [0.0, 10.0] and r["after"]["cars"] == 21 and len(r["start"]) == 22
        host = sub[sub.role == "host"]
        # the radar sees the human leader on every edge, across the edges' ends
        assert (host["leader"] != "").all() and np.isfinite(host["gap"]).all() and host["gap"].min() > 2.0
        # positions on the ring: the gap to the leader is the difference of ring positions minus a length
        row = host.iloc[-1]
        lead = sub[(sub.vehicle == row["leader"]) & (sub.t == row["t"])]
        d = (positions(lead, r["start"], 230.0)[0] - positions(host.iloc[[-1]], r["start"], 230.0)[0]) % 230.0
        assert d - 4.3 == pytest.approx(row["gap"], abs=0.05)
    h, e = (log[(log.variant == n) & (log.role == "host")] for n in ("human", "edacc"))
    assert (h["state"] == "").all()  # drives as a human car all run
    assert (e[e.t < 10.0]["state"] == "").all() and (e[e.t >= 10.0]["state"] != "").all()  # engaged at 10 s
    # identical up to the engagement (same seed), different after it
    assert np.array_equal(h[h.t < 10.0]["v"].to_numpy(), e[e.t < 10.0]["v"].to_numpy())
    assert s["variants"]["edacc"]["ring"]["engage_at"] == 10.0 and s["variants"]["human"]["ring"]["engage_at"] is None
    assert (tmp_path / "out" / "space_time_ring_edacc.png").stat().st_size > 1000
    # the resolved scenario beside the results is valid again
    p = subprocess.run([sys.executable, "-m", "cosim", "validate", str(tmp_path / "out" / "scenario.toml")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    # too fast to insert 22 cars 10.45 m apart: one line, exit 1 or 2, no traceback
    doc = _ring_doc(hosts__speed=6.0)
    f.write_text(tomli_w.dumps(doc))
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(f), "--out", str(tmp_path / "fast"), "--quiet"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode != 0 and "could not insert" in p.stderr and "Traceback" not in p.stderr
