"""Hosts that complete their route: SUMO removes a vehicle at its route's end (its arrived list).

The host groups (controllers, plants, V2V) are built once for the whole string and step all n
hosts vectorised, so a host that has arrived keeps its row there, *parked*: its sensors are no
longer read (SUMO no longer knows it), it gets no command, and its log rows from the arrival on
are dropped before they reach the writer.  This module holds the pure-numpy parts of that (no
libsumo): the `Arrivals` record, `widen` (the Snapshot of the hosts still driving, read by a
`cosim.sumo.sensing.Sensors` of those hosts only, widened to the n rows of the string with the
parked hosts' last values), and `DropArrived`, the writer filter.  Nothing here runs before the
first arrival; after it, a step costs a few array scatters, no Python loop per vehicle.

A parked host's controller keeps stepping on its last speed with no leader.  Its commands go
nowhere, and its rows never reach the log; a CACC follower whose V2V predecessor has arrived
still hears that predecessor's beacons until it arrives itself (a few seconds on the shipped
routes, which end on a straight motorway edge): the bridge does not rewire the V2V chain.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from ..sensing import Labels, Snapshot


class Arrivals:
    """Which hosts (string positions) have arrived, and when (scenario time, s).

    `t` is inf while a host drives; `arrive` records one.  `gone` (bool per host) and `all` are
    kept up to date by `arrive`, so that a step reads them without computing anything."""

    def __init__(self, n: int):
        self.n = int(n)
        self.t = np.full(self.n, math.inf)  # s, time of arrival per host
        self.gone = np.zeros(self.n, dtype=bool)
        self.count = 0

    def arrive(self, i: int, t: float) -> None:
        if not self.gone[i]:
            self.t[i] = t
            self.gone = np.isfinite(self.t)  # a new array: a caller's earlier view stays as it was
            self.count += 1

    @property
    def live(self) -> np.ndarray:
        """String positions of the hosts still in the network (intp)."""
        return np.flatnonzero(~self.gone)

    @property
    def all(self) -> bool:
        return self.n > 0 and self.count == self.n


def widen(snap: Snapshot, live: np.ndarray, last: Snapshot, flags, *, no_leader: int, no_edge: int) -> Snapshot:
    """The n-row Snapshot of the string from `snap`, the rows of the hosts `live` only.

    The other (parked) hosts keep `last`'s speed, distance and limit (`last`: the previous n-row
    snapshot) and see no leader, no limit change ahead, a flat road, no edge (lane -1).  `flags`
    is the string's cosim.events.HostFlags (n rows); `no_leader` / `no_edge` are the codes of ""
    in `snap.leader.words` / `snap.edge.words`."""
    n = last.v.size

    def wide(a, fill):
        a = np.asarray(a)
        out = np.empty(n, dtype=a.dtype)
        out[:] = fill
        out[live] = a
        return out

    def wide_labels(lab, fill_code):
        codes = np.full(n, fill_code, dtype=np.asarray(lab.codes).dtype)
        codes[live] = lab.codes
        return Labels(codes, lab.words)

    return dataclasses.replace(
        snap, v=wide(snap.v, last.v), gap=wide(snap.gap, math.inf), leader=wide_labels(snap.leader, no_leader),
        v_leader=wide(snap.v_leader, math.nan), v_limit=wide(snap.v_limit, last.v_limit),
        next_limit=wide(snap.next_limit, math.inf), next_limit_dist=wide(snap.next_limit_dist, math.inf),
        grade=wide(snap.grade, 0.0), flat=flags.flat.copy(), set=flags.set.copy(), fault=flags.fault.copy(),
        x=wide(snap.x, last.x), edge=wide_labels(snap.edge, no_edge), lane=wide(snap.lane, -1),
        new_target=None)


class LiveFlags:
    """The `flags` a Sensors of the live hosts reads: HostFlags' flat, set and fault of those hosts."""

    __slots__ = ("flags", "live")

    def __init__(self, flags, live: np.ndarray):
        self.flags, self.live = flags, live

    @property
    def flat(self):
        return self.flags.flat[self.live]

    @property
    def set(self):
        return self.flags.set[self.live]

    @property
    def fault(self):
        return self.flags.fault[self.live]


class DropArrived:
    """The writer the log rows go through: a host's rows at or after its arrival are dropped.

    `host_ids` are the hosts' IDs in string order, `arrivals` the run's Arrivals (read at every
    chunk).  A chunk's `vehicle` column is a cosim.sensing.Labels (or an object array of IDs)."""

    def __init__(self, writer, host_ids, arrivals: Arrivals):
        self.writer = writer
        self.pos = {v: i for i, v in enumerate(host_ids)}
        self.arrivals = arrivals

    def append(self, columns: Mapping[str, np.ndarray]) -> None:
        t_arr = self.arrivals.t
        if self.arrivals.count:
            veh = columns["vehicle"]
            if isinstance(veh, Labels):  # the arrival time of each word, then one gather
                by_word = np.array([t_arr[self.pos[w]] if w in self.pos else math.inf for w in veh.words])
                t_row = by_word[veh.codes] if by_word.size else np.full(len(veh), math.inf)
            else:
                t_row = np.array([t_arr[self.pos[w]] if w in self.pos else math.inf for w in np.asarray(veh)])
            pos = np.asarray(columns["string_pos"])
            keep = ~((pos >= 0) & (np.asarray(columns["t"], dtype=float) >= t_row - 1e-9))
            if not keep.all():
                columns = {k: (c[keep] if isinstance(c, (np.ndarray, Labels)) else c) for k, c in columns.items()}
        self.writer.append(columns)

    def __getattr__(self, name):  # anything else of the writer (close, ...)
        return getattr(self.writer, name)


__all__ = ["Arrivals", "DropArrived", "LiveFlags", "widen"]
