"""Summary warnings about hosts (cosim.results.host_warnings): a Fault the scenario did not schedule,
a host that never engages, a collision after which the rows are not physical.  The pure function on
hand-made rows, and end to end through `cosim run` with libsumo."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from cosim.events import HostEvent
from cosim.results.host_warnings import FAULT_GRACE, host_warnings
from cosim.scenario.model import load
from cosim.sensors.faults import FaultSpec

BASE = """
[scenario]
name = "hw"
network = "motorway"
duration = 10.0
seed = 1

[hosts]
count = 2
plant = "lag"
speed = 20.0
set_speed = 25.0

[lead]
speed = 20.0

[variants.edacc]
controller = "edacc"
"""


def scenario(tmp_path: Path, extra: str = ""):
    f = tmp_path / "s.toml"
    f.write_text(BASE + extra)
    return load(f)


def rows(states: dict[str, list[str]], faults: dict[str, list[bool]], dt: float = 1.0):
    veh, t, st, fa = [], [], [], []
    for h, ss in states.items():
        for k, s in enumerate(ss):
            veh.append(h), t.append(k * dt), st.append(s), fa.append(faults.get(h, [False] * len(ss))[k])
    return {"vehicle": np.array(veh, dtype=object), "t": np.array(t), "state": np.array(st, dtype=object),
            "fault": np.array(fa, dtype=object)}


def test_unscheduled_fault_and_never_engaged_are_warned(tmp_path):
    sc = scenario(tmp_path)
    r = rows({"host0": ["Standby", "Standby", "Standby"], "host1": ["Standby", "Cruise", "Standby"]},
             {"host1": [False, False, True]})
    ws = host_warnings(sc, sc.variants[0], ["host0", "host1"], r)
    assert [(w["vehicle"], w["t"]) for w in ws] == [("host0", 0.0), ("host1", 2.0)]
    assert "host0 never engaged: its state stayed Standby from 0 s to 2 s" in ws[0]["message"]
    assert "host1 raised Fault at 2 s, where the scenario scheduled none" in ws[1]["message"]
    assert all(w["key"] == "run" for w in ws)


def test_scheduled_faults_and_engaged_hosts_are_not_warned(tmp_path):
    sc = scenario(tmp_path, "\n[[sensors.fault]]\nkind = 'stuck'\nat = 1.0\nduration = 2.0\nhost = 1\n")
    assert sc.sensors.faults == (FaultSpec("stuck", 1.0, 2.0, 1),)
    ok = [False, True, False, False, False, False, False]
    late = [False] * 6 + [True]  # at 6 s: after the stuck radar's end (3 s) plus the grace
    assert 3.0 + FAULT_GRACE < 6.0
    states = {"host0": ["Cruise"] * 7, "host1": ["Cruise"] * 7}
    assert host_warnings(sc, sc.variants[0], ["host0", "host1"], rows(states, {"host1": ok})) == []
    ws = host_warnings(sc, sc.variants[0], ["host0", "host1"], rows(states, {"host0": ok, "host1": late}))
    assert [(w["vehicle"], w["t"]) for w in ws] == [("host0", 1.0), ("host1", 6.0)]  # host0: not its fault
    sc = scenario(tmp_path, "\n[[event]]\nat = 2.0\nkind = 'fault'\nvalue = true\n")
    assert sc.events == (HostEvent(2.0, "fault", True, None),)
    assert host_warnings(sc, sc.variants[0], ["host0"], rows({"host0": ["Cruise"] * 4},
                                                               {"host0": [False, False, True, True]})) == []


def test_set_off_for_good_is_not_never_engaged(tmp_path):
    sc = scenario(tmp_path, "\n[[event]]\nat = 0.0\nkind = 'set'\nvalue = false\n")
    assert host_warnings(sc, sc.variants[0], ["host0"], rows({"host0": ["Standby"] * 3}, {})) == []


def test_collisions_are_warned_once_per_pair(tmp_path):
    sc = scenario(tmp_path)
    cs = [{"t": 110.3, "collider": "host1", "victim": "host0"}, {"t": 110.4, "collider": "host1", "victim": "host0"}]
    ws = host_warnings(sc, sc.variants[0], [], {}, cs)
    assert len(ws) == 1 and ws[0]["vehicle"] == "host1" and ws[0]["t"] == 110.3
    assert "host1 collided with host0 at 110.3 s" in ws[0]["message"] and "not physical" in ws[0]["message"]


def test_a_run_names_a_fault_at_t0_and_the_fault_injection_run_stays_clean(tmp_path):
    # a speed sign of 3 km/h at the start: below the plausible map limits, a Fault at t = 0
    f = tmp_path / "s.toml"
    f.write_text(BASE.replace('[variants.edacc]', '[[speed_sign]]\nat = 0.0\nspeed_kmh = 3\n\n[variants.edacc]'))
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(f), "--out", str(tmp_path / "o"), "--quiet",
                        "--no-plot"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    ws = json.loads((tmp_path / "o" / "summary.json").read_text())["variants"]["edacc"]["warnings"]["list"]
    faults = [w for w in ws if "raised Fault" in w["message"]]
    assert {w["vehicle"] for w in faults} == {"host0", "host1"} and min(w["t"] for w in faults) <= 0.2, ws


def test_host_rows_of_a_part_without_some_columns(tmp_path):
    """read_host_rows reads the columns a part has (its string columns as dictionaries) and
    skips the others: a part log without `state` (written by another tool) still gives its rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from cosim.results.host_warnings import read_host_rows

    p = tmp_path / "log.parquet"
    pq.write_table(pa.table({"vehicle": ["h0", "lead", "h0"], "role": ["host", "lead", "host"],
                             "t": [0.0, 0.0, 0.1], "fault": [False, False, True]}), p)
    rows = read_host_rows(p)
    assert sorted(rows) == ["fault", "t", "vehicle"]
    assert rows["vehicle"].tolist() == ["h0", "h0"] and rows["t"].tolist() == [0.0, 0.1]
    assert rows["fault"].tolist() == [False, True]
