"""SUMO's own record of lane changes (``--lanechange-output``), and which of them cut in front of a host.

This is the independent reference for checking a host's cut-in detection: SUMO writes one
``<change>`` element per lane change its lane-change model makes (LC2013, or SL2015 with
``--lateral-resolution``).  Its attributes, as SUMO 1.28 writes them:

========================  ==========================================================================
``id``, ``type``          the changing vehicle (the cutter) and its vType
``time``                  s: the start of the step in which the vehicle changed; after that
                          ``simulationStep()``, libsumo's ``getTime()`` is ``time`` + step length
``from``, ``to``          lane IDs ``<edge>_<index>`` (index 0 = rightmost)
``dir``                   +1 = to the left, -1 = to the right (more than 1 with the sublane model)
``speed``                 m/s of the cutter
``pos``                   m: the cutter's front position on the ``to`` lane after the step
                          (libsumo's ``getLanePosition``)
``reason``                ``speedGain``, ``keepRight``, ``strategic``, ``cooperative``, ...
                          (``|urgent`` etc. appended), ``sublane`` with the sublane model
``leaderGap``             m: gap from the cutter to its new leader (``None``: none within range)
``leaderSecureGap``       m: the gap the cutter's model needed
``leaderSpeed``           m/s of the new leader
``followerGap``           m: gap from the new follower to the cutter (``None``: none within range)
``followerSecureGap``     m: the gap the follower's model needed
``followerSpeed``         m/s of the new follower
``origLeaderGap/Speed``   the leader on the lane it left
========================  ==========================================================================

The gaps are pure bumper-to-bumper gaps after the step: libsumo's ``getLeader``/``getFollower`` gap
plus the minGap of the vehicle behind (measured with SUMO 1.28 on A10KW: 306 of 306 leader gaps and
159 of 162 follower gaps agree to 0.01 m; in 3 cases the lane-change model's follower is not the one
``getFollower`` returns).  The record does not name the follower, so
:func:`gap_ahead` decides from the host's own position whether a change ended in the host's lane
ahead of it: the lane is followed along the host's :class:`cosim.road.osm.Route` (its
``through_lanes``), so a change on the next edge, across a junction, is found too.

With ``--lanechange-output.started`` / ``.ended`` SUMO also writes ``<changeStarted>`` /
``<changeEnded>`` for manoeuvres that take time (``--lanechange.duration`` or the sublane model);
they are read as well (``LaneChange.phase``).

No libsumo here: a pure parser and geometry on :mod:`cosim.road.osm` data.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from ..road.osm import Route

_PHASES = {"change": "change", "changeStarted": "started", "changeEnded": "ended"}


@dataclass(frozen=True)
class LaneChange:
    """One element of SUMO's lane-change output."""

    vehicle: str
    vtype: str
    t: float  # s
    from_lane: str
    to_lane: str
    direction: int  # +1 left, -1 right
    speed: float  # m/s
    pos: float  # m, the front's position on to_lane
    reason: str
    leader_gap: float | None  # m, None when SUMO writes "None"
    leader_speed: float | None  # m/s
    follower_gap: float | None  # m
    follower_speed: float | None  # m/s
    orig_leader_gap: float | None  # m
    orig_leader_speed: float | None  # m/s
    phase: str = "change"  # "change", "started" or "ended"

    @property
    def to_edge(self) -> str:
        return split_lane(self.to_lane)[0]

    @property
    def to_index(self) -> int:
        return split_lane(self.to_lane)[1]


def split_lane(lane_id: str) -> tuple[str, int]:
    """('edge', index) of a lane ID 'edge_index'."""
    edge, _, idx = lane_id.rpartition("_")
    return edge, int(idx)


def _num(v: str | None) -> float | None:
    if v is None or v == "None":
        return None
    x = float(v)
    return x if math.isfinite(x) else None


def read_lanechanges(path: Path | str) -> list[LaneChange]:
    """Every lane change in a ``--lanechange-output`` file, in file (time) order."""
    out = []
    for _, el in ET.iterparse(str(path), events=("end",)):
        phase = _PHASES.get(el.tag)
        if phase is None:
            continue
        g = el.get
        out.append(LaneChange(
            g("id"), g("type", ""), float(g("time")), g("from"), g("to"), int(float(g("dir", 0))),
            float(g("speed")), float(g("pos")), g("reason", ""), _num(g("leaderGap")), _num(g("leaderSpeed")),
            _num(g("followerGap")), _num(g("followerSpeed")), _num(g("origLeaderGap")), _num(g("origLeaderSpeed")),
            phase))
        el.clear()
    return out


def lanes_downstream(route: Route, edge: str, lane: int, to_edge: str) -> frozenset[int]:
    """The lanes of route edge `to_edge` that lane `lane` of route edge `edge` leads into.

    Follows ``route.through_lanes`` edge by edge.  A lane that splits (an exit lane added on the
    right) leads into both.  Empty if `to_edge` lies upstream or the lane does not continue.
    """
    i, j = route.edges.index(edge), route.edges.index(to_edge)
    if j < i:
        return frozenset()
    lanes = {lane}
    for k in range(i, j):
        lanes = {t for f, t in route.through_lanes[k] if f in lanes}
    return frozenset(lanes)


def gap_ahead(route: Route, host_edge: str, host_lane: int, host_front_m: float, change: LaneChange,
              cutter_length: float) -> float | None:
    """Bumper-to-bumper gap (m) from the host's front to the cutter's back, if `change` ended in the
    host's lane ahead of the host; else None.

    `host_edge` / `host_lane` are the host's last edge of the route (not a junction's internal lane)
    and its lane index there, and `host_front_m` its front's position along the route, all at
    ``change.t``.  `cutter_length` (m) is the cutter's vType length.  The gap does not subtract
    the host's minGap, so it is ``getLeader``'s gap plus that minGap.
    """
    if change.to_edge not in route.edges or host_edge not in route.edges:
        return None
    if change.to_index not in lanes_downstream(route, host_edge, host_lane, change.to_edge):
        return None
    gap = route.position(change.to_edge, change.pos) - cutter_length - host_front_m
    return gap if gap > 0.0 else None


FOLLOWER_GAP_TOL = 0.05  # m: SUMO writes gaps with 2 decimals; positions agree to ~0.005 m (measured)


def cut_in_gap(route: Route, host_edge: str, host_lane: int, host_front_m: float, change: LaneChange,
               cutter_length: float, same_step: Sequence[LaneChange] = (), ahead_gap: float | None = None,
               tol: float = FOLLOWER_GAP_TOL) -> float | None:
    """The bumper-to-bumper gap (m) if `change` put the cutter directly in front of the host, else None.

    :func:`gap_ahead` says the change ended ahead of the host in its lane.  The record does not name
    the new follower, but it gives its gap:

    * a ``followerGap`` shorter than the host's gap (by more than `tol`) means another vehicle is
      between the host and the cutter: no cut-in in front of the host.  The exception is a vehicle
      that left that lane in the same step (a swap: it is in `same_step`, the other records of
      this step, with ``from_lane`` = the cutter's ``to_lane`` and the recorded follower gap
      behind the cutter); SUMO computed the cutter's follower before it left;
    * a longer ``followerGap``, or ``None``, happens when the lane-change model looked past the
      host across a junction; the host is then the real follower;
    * a vehicle standing on a junction's internal lane between the host and the cutter is in no
      record.  Pass `ahead_gap`, the bumper-to-bumper gap (m) from the host to the nearest vehicle
      ahead in its lane after the step as SUMO has it (``getLeader`` gap + the host's minGap, which
      cosim's log holds), to exclude it: a shorter `ahead_gap` than the cutter's gap means someone
      is between.

    Measured on A10KW (benchmarks/osm_traffic_probe.py, tests/test_osm.py): every lane change that
    made a pseudo-host's ``getLeader`` switch to the cutter within 50 m was found; without
    `ahead_gap` 1 of 67 found (a car queued on the junction between) was not the host's leader,
    with it none.
    """
    g = gap_ahead(route, host_edge, host_lane, host_front_m, change, cutter_length)
    if g is None or (ahead_gap is not None and ahead_gap < g - tol):
        return None
    fg = change.follower_gap
    if fg is not None and fg < g - tol:
        back = change.pos - cutter_length
        swapped = any(o is not change and o.t == change.t and o.from_lane == change.to_lane
                      and abs(back - o.pos - fg) <= tol for o in same_step)
        if not swapped:
            return None
    return g


# ------------------------------------------------------------------ checking a host's cut-in events

@dataclass(frozen=True)
class HostStep:
    """One logged step of a host, as :func:`reference_cut_ins` needs it (all at the log row's t)."""

    t: float  # s, scenario time of the log row
    edge: str  # the host's last normal edge of the route (not a junction's internal lane)
    lane: int  # its lane index there
    front_m: float  # m, the host's front along the route
    ahead_gap: float | None  # m, SUMO's bumper-to-bumper gap to the nearest car ahead (None: none in range)
    d_max: float  # m, the host's d_max
    own_change: bool  # the host itself changed lane into this step


def reference_cut_ins(changes: Sequence[LaneChange], tracks: dict[str, Sequence[HostStep]], route: Route,
                      lengths: dict[str, float], *, t0: float, step: float) -> list[tuple[str, float, str, float]]:
    """SUMO's own record turned into the cut-ins a host should detect: (host, t, cutter, gap).

    A record at SUMO time ``time`` shows in the log row of scenario time ``time + step - t0``; it
    is a cut-in of a host when :func:`cut_in_gap` accepts it at that row (with the row's
    `ahead_gap`) and the gap is within the row's d_max, unless the host changed lane itself then
    (excluded, as the event detector does)."""
    by_step: dict[int, list[LaneChange]] = {}
    for c in changes:
        if c.phase == "change":
            by_step.setdefault(round((c.t + step - t0) / step), []).append(c)
    out = []
    for host, steps in tracks.items():
        for s in steps:
            if s.own_change:
                continue
            recs = by_step.get(round(s.t / step), ())
            for c in recs:
                if c.vehicle == host or c.vehicle not in lengths:
                    continue
                g = cut_in_gap(route, s.edge, s.lane, s.front_m, c, lengths[c.vehicle], recs, s.ahead_gap)
                if g is not None and g <= s.d_max:
                    out.append((host, s.t, c.vehicle, g))
    return out


def match_cut_ins(events: Sequence[tuple[str, float, str]], reference: Sequence[tuple[str, float, str, float]],
                  window: float = 0.5) -> tuple[float, float, list, list]:
    """(precision, recall, unmatched events, missed references): an event (host, t, other) matches a
    reference (host, t_ref, cutter, gap) of the same host and cutter with t_ref <= t <= t_ref + window.
    Precision and recall are 1.0 when there is nothing to match."""
    used_ref: set[int] = set()
    unmatched = []
    for e in events:
        hit = next((i for i, r in enumerate(reference) if i not in used_ref and r[0] == e[0] and r[2] == e[2]
                    and r[1] - 1e-6 <= e[1] <= r[1] + window + 1e-6), None)
        if hit is None:
            unmatched.append(e)
        else:
            used_ref.add(hit)
    missed = [r for i, r in enumerate(reference) if i not in used_ref]
    precision = (len(events) - len(unmatched)) / len(events) if events else 1.0
    recall = len(used_ref) / len(reference) if reference else 1.0
    return precision, recall, unmatched, missed
