"""Warnings of a variant's run about its hosts, for the summary's `warnings` (beside the scenario's
validation warnings and SUMO's): what a reader of the summary must know before trusting the numbers.

* **an unscheduled Fault**: a host's `fault` flag rises where the scenario scheduled none (no
  `[[sensors.fault]]` on that host active then, within FAULT_GRACE after its end, and no
  `[[event]] kind = "fault"` then): a plausibility check failed on nominal sensors or the map
  (docs/controller.md), which disengages the host; the check that failed is not logged;
* **a host that never engages**: a host with the EDACC state machine whose state never leaves
  OFF/Standby in the whole run, although the scenario engages it (not a ring's human hosts, nor a
  host whose SET the scenario's last set event switches off);
* **a collision**: SUMO lets collided cars drive on through each other, so a collided vehicle's
  rows after its collision (negative gaps, its followers' reactions) are not physical.

Each warning is a dict {key, message, vehicle, t}, key "run" (not a scenario key).  Pure: reads
the part log's host rows (pyarrow, a few columns) and the scenario; no SUMO.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .arrow_numpy import flags, numeric, parquet_with_labels, strings
from .rowgroups import by_value

from ..control.modes import LABELS, Mode

# s: a plausibility Fault may latch a little after an injected fault ends (the radar's latency,
# the checks' windows, e.g. CHECK_LOSS_TAU of a few tenths of a second); 2 s covers them
FAULT_GRACE = 2.0
IDLE = frozenset(LABELS[m] for m in (Mode.OFF, Mode.STANDBY))
FSM_LABELS = frozenset(LABELS.values())


def _windows(sc, position: int) -> list[tuple[float, float]]:
    """(from, to) s in which the scenario scheduled a Fault for the host at string `position`."""
    out = []
    for f in sc.sensors.faults:
        if f.host is None or f.host == position:
            end = sc.duration if f.duration is None else f.at + f.duration
            out.append((f.at, end + FAULT_GRACE))
    for e in sc.events:
        if e.kind == "fault" and e.value and (e.host is None or e.host == position):
            out.append((e.t, e.t + FAULT_GRACE))
    return out


def host_warnings(sc, variant, hosts: Sequence[str], rows: Mapping[str, np.ndarray],
                  collisions: Sequence[Mapping] = ()) -> list[dict]:
    """The warnings (module doc) of one variant.  `hosts`: the host vehicle ids, in string order
    (hosts[i] is string position i); `rows`: the log's columns vehicle, t, state, fault (numpy
    arrays, rows in time order per vehicle; other vehicles' rows are ignored)."""
    out: list[dict] = []
    veh = np.asarray(rows.get("vehicle", []), dtype=object)
    t = np.asarray(rows.get("t", []), dtype=float)
    state = np.asarray(rows.get("state", [None] * len(veh)), dtype=object)
    fault = rows.get("fault")
    if fault is not None:  # True where raised (None, NaN and False: not), once for every row
        fault = np.asarray(fault)
        if fault.dtype != bool:
            fault = np.array([bool(x) if x is not None and x == x else False for x in fault.tolist()], dtype=bool)
    engages = not getattr(variant, "human_hosts", False) and (sc.ring is None or sc.ring.engage_at < sc.duration)
    rows_of = dict(by_value(veh))  # each host's rows, in one pass (not a comparison of every row per host)
    for pos, h in enumerate(hosts):
        # SET switched off for good by the scenario: not engaging is what it asked for
        sets = sorted((e.t, e.value) for e in sc.events if e.kind == "set" and (e.host is None or e.host == pos))
        set_off = bool(sets) and not sets[-1][1]
        m = rows_of.get(h)
        if m is None:
            continue
        th, sh = t[m], state[m]
        seen = {s for s in sh if isinstance(s, str)}
        if engages and not set_off and seen and seen <= IDLE and seen <= FSM_LABELS:
            names = "/".join(sorted(seen))
            out.append({"key": "run", "vehicle": h, "t": float(th[0]),
                        "message": f"{h} never engaged: its state stayed {names} from {th[0]:g} s to {th[-1]:g} s "
                                   f"(the results of this host are those of a car coasting, not of the controller)"})
        if fault is None:
            continue
        on = fault[m]
        rise = np.flatnonzero(on & ~np.concatenate(([False], on[:-1])))
        wins = _windows(sc, pos) if rise.size else []
        for k in rise:
            tk = float(th[k])
            if any(a - 1e-9 <= tk <= b + 1e-9 for a, b in wins):
                continue
            out.append({"key": "run", "vehicle": h, "t": tk,
                        "message": f"{h} raised Fault at {tk:g} s, where the scenario scheduled none (no "
                                   f"[[sensors.fault]] or fault event): a plausibility check failed, which "
                                   f"disengages the host (docs/controller.md; the check is not logged)"})
    pairs = set()
    for c in sorted(collisions, key=lambda c: float(c.get("t", 0.0))):
        who, other = c.get("collider"), c.get("victim")
        if (who, other) in pairs:
            continue
        pairs.add((who, other))
        tc = float(c.get("t", 0.0))
        out.append({"key": "run", "vehicle": who, "t": tc,
                    "message": f"{who} collided with {other} at {tc:g} s: SUMO lets collided cars drive through "
                               f"each other, so the rows of both after {tc:g} s (negative gaps, the following "
                               f"cars' reactions) are not physical"})
    return out


def read_host_rows(part: Path) -> dict[str, np.ndarray]:
    """The columns host_warnings reads, from a variant's part log (empty when there is none)."""
    part = Path(part)
    if not part.is_file():
        return {}
    f, names = parquet_with_labels(part, ("vehicle", "role", "state"))
    cols = [c for c in ("vehicle", "role", "t", "state", "fault") if c in names]
    tab = f.read(columns=cols)
    read = {"t": numeric, "fault": flags}
    out = {c: read.get(c, strings)(tab, c) for c in cols}
    if "role" in out:
        keep = out.pop("role") == "host"
        out = {c: v[keep] for c, v in out.items()}
    return out


__all__ = ["FAULT_GRACE", "host_warnings", "read_host_rows"]
