"""Hosts that complete their route (cosim.sumo.arrivals): the parked rows of the string's snapshot,
and the writer filter that drops an arrived host's rows.  Pure numpy; the end-to-end check with
real libsumo is tests/test_traffic_scenarios.py::test_every_host_of_a10_traffic_completes_its_route."""

from __future__ import annotations

import math

import numpy as np

from cosim.events import HostFlags
from cosim.sensing import Labels, Snapshot
from cosim.sumo.arrivals import Arrivals, DropArrived, LiveFlags, widen


def snapshot(n, v, x, words_leader, codes_leader, words_edge, codes_edge):
    f = np.zeros(n, bool)
    return Snapshot(t=1.0, v=np.asarray(v, float), gap=np.full(n, 30.0), leader=Labels(np.asarray(codes_leader), words_leader),
                    v_leader=np.full(n, 20.0), v_limit=np.full(n, 27.78), next_limit=np.full(n, 22.0),
                    next_limit_dist=np.full(n, 100.0), grade=np.full(n, 0.01), flat=f, set=~f, fault=f,
                    x=np.asarray(x, float), edge=Labels(np.asarray(codes_edge), words_edge), lane=np.ones(n, np.int64))


def test_widen_keeps_the_live_rows_and_parks_the_others():
    last = snapshot(3, [25.0, 24.0, 23.0], [100.0, 90.0, 80.0], ["host0", "host1", "host2", ""], [3, 0, 1],
                    ["e1"], [0, 0, 0])
    live = np.array([1, 2])  # host0 has arrived
    words = ["host1", "host2", "", "car7"]  # the Sensors of host1 and host2 only
    now = snapshot(2, [24.5, 23.5], [92.0, 82.0], words, [3, 0], ["e1", "e2"], [1, 1])
    flags = HostFlags(3)
    flags.set[2] = False
    w = widen(now, live, last, flags, no_leader=2, no_edge=len(now.edge.words))
    assert w.n == 3
    np.testing.assert_array_equal(w.v, [25.0, 24.5, 23.5])  # host0 keeps its last speed for its controller
    np.testing.assert_array_equal(w.x, [100.0, 92.0, 82.0])
    np.testing.assert_array_equal(w.gap, [math.inf, 30.0, 30.0])
    assert np.isnan(w.v_leader[0]) and w.v_leader[1] == 20.0
    assert list(np.asarray(w.leader)) == ["", "car7", "host1"]
    assert w.next_limit[0] == math.inf and w.next_limit[1] == 22.0 and w.grade[0] == 0.0 and w.lane[0] == -1
    np.testing.assert_array_equal(w.set, [True, True, False])  # the string's flags, n rows
    lf = LiveFlags(flags, live)
    np.testing.assert_array_equal(lf.set, [True, False])


class Sink:
    def __init__(self):
        self.chunks = []

    def append(self, columns):
        self.chunks.append(columns)


def test_an_arrived_host_s_rows_from_its_arrival_on_are_dropped():
    arr = Arrivals(2)
    sink = Sink()
    w = DropArrived(sink, ["host0", "host1"], arr)
    t = np.repeat([0.0, 0.1, 0.2], 3)
    veh = Labels(np.tile(np.array([0, 1, 2], np.int32), 3), ("host0", "host1", "host0x"))  # host0x: not a host
    cols = {"t": t, "vehicle": veh, "string_pos": np.tile([0, 1, -1], 3), "v": np.arange(9.0)}
    w.append(cols)  # nobody has arrived: the chunk as it is
    assert sink.chunks[-1] is cols
    arr.arrive(0, 0.1)
    assert not arr.all and list(arr.live) == [1]
    w.append(cols)
    out = sink.chunks[-1]
    assert list(np.asarray(out["vehicle"])) == ["host0", "host1", "host0x", "host1", "host0x", "host1", "host0x"]
    np.testing.assert_array_equal(out["t"], [0.0, 0.0, 0.0, 0.1, 0.1, 0.2, 0.2])
    arr.arrive(1, 0.2)
    assert arr.all
    w.append({**cols, "vehicle": np.asarray(veh)})  # object IDs work too
    assert list(sink.chunks[-1]["v"]) == [0.0, 1.0, 2.0, 4.0, 5.0, 8.0]
