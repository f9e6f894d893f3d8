"""The event detector (cosim.results.events): synthetic log chunks against hand-made expectations,
chunking invariance (hypothesis), and end to end with real libsumo (a scripted cut-in)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim import layout
from cosim.results import events as ev

STATES = ("Cruise", "Cruise", "Trail", "Trail", "Brake", "Trail", "Trail", "Cruise")
LEADERS = ("", "a", "a", "b", "b", "b", "", "c")  # a appears; b cuts in closer; b leaves (none); c far
GAPS = (np.nan, 60.0, 55.0, 20.0, 19.0, 21.0, np.nan, 120.0)
LIMITS = (33.3, 33.3, 33.3, 27.8, 27.8, 27.8, 27.8, 27.8)
OVERRIDE = (False, False, True, True, False, False, False, False)


def log_rows() -> dict[str, np.ndarray]:
    """Two hosts, 8 logged steps, plus one traffic row per step (which the detector ignores)."""
    rows: dict[str, list] = {c.name: [] for c in layout.COLUMNS}
    for k in range(len(STATES)):
        for h in range(3):
            host = h < 2
            r = {c.name: ev_missing(c) for c in layout.COLUMNS}
            r.update(variant="v", t=0.1 * k, vehicle=f"host{h}" if host else "x", role="host" if host else "traffic",
                     string_pos=h if host else -1, edge="e1", lane=1, v=25.0, v_leader=24.0)
            if host:
                r.update(state=STATES[k] if h == 0 else "Cruise", leader=LEADERS[k] if h == 0 else "",
                         gap=GAPS[k] if h == 0 else np.nan, v_limit=LIMITS[k], d_des=42.5, d_min=9.0, d_max=85.0,
                         override=OVERRIDE[k] and h == 0)
            for name, val in r.items():
                rows[name].append(val)
    kinds = {c.name: c.kind for c in layout.COLUMNS}
    return {n: np.array(v, dtype=object if kinds[n] == layout.STR else None) for n, v in rows.items()}


def ev_missing(c):
    return {layout.STR: "", layout.INT: -1, layout.FLOAT: np.nan, layout.BOOL: False}[c.kind]


def detect(chunks) -> list[tuple]:
    d = ev.EventDetector("v")
    for ch in chunks:
        d.add(ch)
    return sorted(d.rows, key=lambda r: (r[1], r[2], r[3]))


def split(cols: dict, at: list[int]) -> list[dict]:
    """The log cut into chunks at row indices `at` (step boundaries)."""
    edges = [0, *at, len(cols["t"])]
    return [{n: a[i:j] for n, a in cols.items()} for i, j in zip(edges[:-1], edges[1:]) if j > i]


def test_events_of_a_hand_made_log():
    got = [(round(t, 3), veh, typ, other, json.loads(d)) for _, t, veh, typ, other, d in detect([log_rows()])]
    by = lambda typ: [(t, veh, o) for t, veh, tp, o, _ in got if tp == typ]
    assert by("cut_in") == [(0.1, "host0", "a"), (0.3, "host0", "b")]  # c at 120 m > d_max: not a cut-in
    assert by("cut_out") == [(0.6, "host0", "b")]  # a -> b: b is closer, a cut-in, not a cut-out
    assert [(t, d["from"], d["to"]) for t, _, tp, _, d in got if tp == "state_change"] == [
        (0.2, "Cruise", "Trail"), (0.4, "Trail", "Brake"), (0.5, "Brake", "Trail"), (0.7, "Trail", "Cruise")]
    assert [(t, veh, d["from"], d["to"]) for t, veh, tp, _, d in got if tp == "limit_change"] == [
        (0.3, "host0", 33.3, 27.8), (0.3, "host1", 33.3, 27.8)]
    assert by("override") == [(0.2, "host0", "")]
    cut = [d for _, _, tp, _, d in got if tp == "cut_in"][1]
    assert cut["closing"] == pytest.approx(1.0) and cut["ttc"] == pytest.approx(20.0) and cut["state"] == "Trail"


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, len(STATES) - 1), max_size=5, unique=True))
def test_chunking_does_not_change_the_events(cuts):
    cols = log_rows()
    whole = detect([cols])
    assert detect(split(cols, [3 * c for c in sorted(cuts)])) == whole


def test_a_host_s_own_lane_change_is_no_cut_in():
    cols = log_rows()
    k = 3 * 3  # host0's row at step 3, where b becomes its leader
    cols["lane"][k:] = 2
    cols["lane"][k + 1:] = 1  # only host0 changes lane
    cols["lane"][k + 3:] = 2  # ... and stays there
    assert not [r for r in detect([cols]) if r[3] == "cut_in" and r[4] == "b"]


def test_flag_table_covers_the_columns_present():
    flags = {f.column for f in ev.active_flags()}
    assert "override" in flags
    assert flags <= set(layout.BY_NAME)
    types = ev.event_types()
    for f in ev.FLAGS:
        assert (f.rise in types) == (f.column in layout.BY_NAME)


def test_write_and_merge_are_atomic_and_keep_the_complete_flag(tmp_path):
    d = ev.EventDetector("a")
    d.add(log_rows())
    d.add_sumo([{"t": 1.0, "collider": "host0", "victim": "x", "type": "collision", "lane": "e1_1", "pos": 3.0}],
               [{"t": 2.0, "vehicle": "y"}, {"t": 2.5, "vehicle": "host1"}], ["host0", "host1"])
    p1 = d.write(tmp_path / "a", complete=True)
    ev.EventDetector("b").write(tmp_path / "b", complete=False)
    out = ev.merge_events([p1, tmp_path / "b" / ev.FILE_NAME, tmp_path / "none.parquet"], tmp_path, complete=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "events.parquet"]
    df = ev.read_events(out)
    assert list(df.columns) == list(ev.EVENT_NAMES) and df.attrs["complete"] is False
    assert df.t.is_monotonic_increasing
    s = d.summary()
    assert (s["host_collisions"], s["host_teleports"], s["background_teleports"]) == (1, 1, 1)
    assert s["counts"]["cut_in"] == 2 and s["cut_in_min_gap"] == 20.0


CUT_IN_SCENARIO = """
[scenario]
name = "cutin_events"
network = "motorway"
duration = 12.0
step = 0.1
seed = 1
[hosts]
count = 2
plant = "lag"
speed_kmh = 72
set_speed_kmh = 72
lane = 0
depart_pos = 100.0
[lead]
speed_kmh = 72
gap = 60.0
[[cut_in]]
at = 4.0
speed_kmh = 72
gap = 25.0
[variants.edacc]
controller = "edacc"
"""


@pytest.mark.sumo
def test_a_scripted_run_writes_events_with_its_cut_in(tmp_path):
    from cosim.runner import run_scenario
    from cosim.scenario.model import load

    f = tmp_path / "s.toml"
    f.write_text(CUT_IN_SCENARIO)
    out = run_scenario(load(f), tmp_path / "out", plot=False, quiet=True, jobs=1)
    assert out.complete
    df = ev.read_events(out.out_dir)
    assert df.attrs["complete"] is True
    cut = df[(df.type == "cut_in") & (df.other == "cut_in0")]
    assert list(cut.vehicle) == ["host0"]
    assert 4.0 <= cut.t.iloc[0] <= 4.5  # SUMO's lane change in the step at 4.0 s; logged within 0.5 s
    assert json.loads(cut.details.iloc[0])["gap"] == pytest.approx(25.0, abs=3.0)
    assert (df.type == "state_change").any()
    assert out.summary["variants"]["edacc"]["events"]["counts"]["cut_in"] == len(df[df.type == "cut_in"])
    assert "events.parquet" in out.summary["files"]
    assert pq.ParquetFile(Path(out.out_dir) / "events.parquet").schema_arrow.names == list(ev.EVENT_NAMES)


# SUMO's default vType lengths by vClass (sumo.dlr.de, "Vehicle Type Parameter Defaults"); the A10KW
# demand's vTypes set none
VCLASS_LENGTH = {"passenger": 5.0, "truck": 7.1}


def demand_lengths(files) -> dict[str, float]:
    """vType ID -> length (m) of the vTypes in the demand files."""
    import xml.etree.ElementTree as ET

    out = {}
    for f in files:
        for el in ET.parse(f).getroot().iter("vType"):
            out[el.get("id")] = float(el.get("length", VCLASS_LENGTH.get(el.get("vClass", "passenger"), 5.0)))
    return out


def host_tracks(log, depart_dist):
    """Per host: the lanechanges.HostStep of every logged row on (or after) a normal edge."""
    from cosim.sumo.lanechanges import HostStep

    out = {}
    for host, h in log[log.role == "host"].groupby("vehicle", sort=False):
        h = h.sort_values("t")
        normal = ~h.edge.str.startswith(":")
        edge, lane = h.edge.where(normal).ffill(), h.lane.where(normal).ffill()
        own = (h.edge == h.edge.shift()) & (h.lane != h.lane.shift())
        front = depart_dist[int(h.string_pos.iloc[0])] + h.x
        d_max = np.where(np.isnan(h.d_max), ev.fallback_d_max(h.v.to_numpy()), h.d_max)
        out[host] = [HostStep(float(t), e, int(ln), float(f), float(g) if np.isfinite(g) else None, float(dm), bool(o))
                     for t, e, ln, f, g, dm, o in zip(h.t, edge, lane, front, h.gap, d_max, own) if isinstance(e, str)]
    return out


@pytest.mark.sumo
@pytest.mark.parametrize("name, at_least", [("a10_traffic", 3), ("a10_jam", 2)])
def test_a10_cut_in_events_match_sumo_s_lane_change_record(tmp_path, name, at_least):
    """Every lane change into a host's lane that ends ahead of it within d_max (SUMO's
    --lanechange-output, cosim.sumo.lanechanges.cut_in_gap) is a cut_in event within 0.5 s, and
    every cut_in event is such a lane change: precision and recall 100 % on the shipped A10
    scenarios (a10_traffic's free flow and a10_jam's queue, each to the route's end)."""

    from cosim.results.writer import read_log
    from cosim.runner import run_scenario
    from cosim.scenario.model import load
    from cosim.sumo import lanechanges as lc
    from cosim.road import osm
    from cosim.sumo.bridge import CoSimulation

    root = Path(__file__).resolve().parents[1]
    text = (root / "scenarios" / f"{name}.toml").read_text()
    out_xml = tmp_path / "lc.xml"
    text = text.replace('extra_args = [', f'extra_args = ["--lanechange-output", "{out_xml}", ', 1)
    assert str(out_xml) in text
    f = tmp_path / "a10.toml"
    f.write_text(text)
    sc = load(f)
    res = run_scenario(sc, tmp_path / "out", plot=False, quiet=True, variants=["edacc"], jobs=1)
    assert res.complete
    log, events = read_log(res.out_dir), ev.read_events(res.out_dir)
    log, events = log[log.variant == "edacc"], events[events.variant == "edacc"]
    route = osm.find_route("a10_east")
    assert route.edges == CoSimulation(sc, sc.variant("edacc"), tmp_path / "w").route
    depart = CoSimulation(sc, sc.variant("edacc"), tmp_path / "w").depart_distances(sc.hosts.speed)
    lengths = demand_lengths(sc.route_files)
    cars = log[log.role != "host"]
    assert len(cars), "the scenario logs the hosts' leaders"
    changes = lc.read_lanechanges(out_xml)
    veh_type = {c.vehicle: c.vtype for c in changes}
    lengths = {v: lengths[t] for v, t in veh_type.items() if t in lengths}
    ref = lc.reference_cut_ins(changes, host_tracks(log, depart), route, lengths,
                               t0=sc.hosts.depart + sc.step, step=sc.step)
    cut = events[events.type == "cut_in"]
    precision, recall, unmatched, missed = lc.match_cut_ins(list(zip(cut.vehicle, cut.t, cut.other)), ref)
    print(f"{name} edacc: {len(ref)} lane changes cut in, {len(cut)} cut_in events; precision {precision:.0%}, "
          f"recall {recall:.0%}")
    assert len(ref) >= at_least
    assert (precision, recall) == (1.0, 1.0), (unmatched, missed)
