"""The events of a run, derived while the log streams: ``DIR/events.parquet``.

One row per event, columns :data:`EVENT_COLUMNS` (``variant``, ``t``, ``vehicle``, ``type``,
``other``, ``details``; ``details`` is a short JSON object).  The detector never reads the log
back: :class:`EventDetector` takes the same chunks as the log writer (``add(columns)``, the
dict of numpy columns that cosim.logrows hands over), keeps only the host rows, and compares
each host's row with its previous one, a vectorised diff per chunk (one numpy pass per column,
no Python loop per row; the carry of the last row per host across chunks is a loop over the
hosts of the chunk).  What SUMO reports after the step loop (collisions, teleports) comes in by
:meth:`EventDetector.add_sumo`.

Event types, and the log column each comes from (:data:`TRANSITIONS` and :data:`FLAGS`: adding a
bool column to cosim.layout that should make events is one line in :data:`FLAGS`):

==================  =====================  =========================================================
type                from                   rule
==================  =====================  =========================================================
``cut_in``          ``leader``, ``gap``    the leader changes to a new vehicle whose gap is within
                                           d_max (the host's own ``d_max``; for SUMO-driven hosts
                                           :func:`fallback_d_max`), and the host did not change lane
                                           itself in that step (same edge, another lane index)
``cut_out``         ``leader``, ``gap``    the leader changes, and the new one is farther than the
                                           old one was, or there is none
``limit_change``    ``v_limit``            the legal limit at the host changes
``state_change``    ``state``              the controller mode changes (details: from, to)
``override``        ``override``           SUMO's safety backstop changed the commanded speed
                                           (the step it starts)
``v2v_degraded``,   ``v2v_degraded``       when the column exists in cosim.layout: rising and
``v2v_restored``                           falling edge
``fault``,          ``fault``,             when the column exists: the rising edge (details
``takeover``        ``takeover``           ``{"active": true}``) and the falling edge (``false``)
``collision``       SUMO                   ``getCollisions``: vehicle = collider, other = victim
``teleport``        SUMO                   ``getStartingTeleportIDList``: vehicle = the teleported
                                           car, host or not (details ``{"host": bool}``)
``arrived``         SUMO                   ``getArrivedIDList``: a host reached its route's end and
                                           left the network (details ``travel_time``, s from the
                                           start of the run, and ``distance``, m driven); it has
                                           no log rows from then on
==================  =====================  =========================================================

A host's first row makes no transition event (there is nothing before it); a flag that is
already on at the first row is an event (its rising edge is at or before that row).  Times are
those of the logged rows (``scenario.log_every``): an event is at the first logged row that
shows it.

Writing is atomic like the log (a temporary file, fsync, rename), and the parquet metadata key
``cosim.complete`` says whether the run finished; :func:`merge_events` joins the per-variant
parts like cosim.results.merge does the logs.  numpy and pyarrow only; no pandas.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import layout

FILE_NAME = "events.parquet"
COMPLETE_KEY = "cosim.complete"  # as in cosim.results.writer

EVENT_COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    # (name, kind, unit, meaning)
    ("variant", layout.STR, "", "name of the scenario variant"),
    ("t", layout.FLOAT, "s", "simulation time of the (first logged) row that shows the event"),
    ("vehicle", layout.STR, "", "the host it happened to (collision: the collider; teleport: the car)"),
    ("type", layout.STR, "", "event type (table below)"),
    ("other", layout.STR, "", ("the other vehicle: the new leader of a cut_in, the old one of a cut_out, "
                               "the victim of a collision; empty when none")),
    ("details", layout.STR, "", "a short JSON object, SI units (table below)"),
)
EVENT_NAMES = tuple(c[0] for c in EVENT_COLUMNS)


@dataclass(frozen=True)
class Flag:
    """A bool log column that makes events: `rise` when it turns on, `fall` when it turns off
    (None: `rise` again, with details ``{"active": false}``)."""

    column: str
    rise: str
    fall: str | None = None


# bool columns -> event types.  Used when the column exists in cosim.layout (other features add
# them); adding one is a line here.
FLAGS: tuple[Flag, ...] = (
    Flag("override", "override", ""),  # "": no event when the backstop lets go
    Flag("v2v_degraded", "v2v_degraded", "v2v_restored"),
    Flag("fault", "fault"),
    Flag("takeover", "takeover"),
)
# the transition types derived from value columns (for the docs and the summary's counts)
TRANSITIONS = ("cut_in", "cut_out", "limit_change", "state_change")
SUMO_TYPES = ("collision", "teleport", "arrived")


def event_types() -> tuple[str, ...]:
    """Every type an event can have with the present cosim.layout."""
    out = list(TRANSITIONS)
    for f in active_flags():
        out += [f.rise] + ([f.fall] if f.fall else [])
    return tuple(dict.fromkeys(out + list(SUMO_TYPES)))


def active_flags() -> tuple[Flag, ...]:
    return tuple(f for f in FLAGS if f.column in layout.BY_NAME and layout.BY_NAME[f.column].kind == layout.BOOL)


def fallback_d_max(v: np.ndarray) -> np.ndarray:
    """m: d_max of cosim's default EDACC (cosim.control.params, Eq. 11's band without closing term)
    at speed v, for hosts that log none (SUMO drives them: sumo-acc, krauss)."""
    from ..control.params import ControllerParams

    p = ControllerParams()
    return np.maximum(p.standstill_gap + p.time_headway * v + p.max_gap_margin, p.standstill_gap + p.max_headway * v)


_USED = ("t", "vehicle", "string_pos", "state", "edge", "lane", "v", "gap", "leader", "v_leader",
         "v_limit", "d_des", "d_min", "d_max")


def _num(x) -> float | None:
    x = float(x)
    return round(x, 3) if math.isfinite(x) else None


class EventDetector:
    """The events of one variant from its log chunks (see the module doc)."""

    def __init__(self, variant: str = ""):
        self.variant = variant
        self.flags = active_flags()
        self._carry: dict[str, dict] = {}  # vehicle -> its last row (column -> value)
        self.rows: list[tuple[str, float, str, str, str, str]] = []

    # ------------------------------------------------------------------ log chunks
    def add(self, columns: Mapping[str, np.ndarray]) -> None:
        """Take in a chunk of log rows (every host row of a step in the same chunk, chunks in time order)."""
        pos = np.asarray(columns["string_pos"])
        idx = np.flatnonzero(pos >= 0)
        if not idx.size:
            return
        if not self.variant:
            self.variant = str(columns["variant"][idx[0]])
        veh = np.asarray(columns["vehicle"], dtype=object)[idx]
        order = np.argsort(veh, kind="stable")  # by host, each host's rows stay in time order
        idx, veh = idx[order], veh[order]
        names = list(_USED) + [f.column for f in self.flags if f.column in columns]
        cur = {c: np.asarray(columns[c])[idx] for c in names}
        first = np.ones(idx.size, dtype=bool)
        first[1:] = veh[1:] != veh[:-1]
        prev = {c: np.roll(a, 1) for c, a in cur.items()}
        has_prev = ~first
        for i in np.flatnonzero(first):  # one per host in the chunk
            last = self._carry.get(veh[i])
            if last is not None:
                for c in names:
                    prev[c][i] = last.get(c, prev[c][i])
                has_prev[i] = True
        ends = np.r_[np.flatnonzero(first)[1:] - 1, idx.size - 1]
        for i in ends:
            self._carry[veh[i]] = {c: cur[c][i] for c in names}
        self._transitions(cur, prev, has_prev)
        self._flags(cur, prev, has_prev)

    def _emit(self, t, vehicle, typ, other, details) -> None:
        self.rows.append((self.variant, float(t), str(vehicle), typ, str(other),
                          json.dumps(details, separators=(",", ":"))))

    def _transitions(self, cur, prev, has_prev) -> None:
        st, st0 = cur["state"], prev["state"]
        for i in np.flatnonzero(has_prev & (st != st0) & (st != "") & (st0 != "")):
            self._emit(cur["t"][i], cur["vehicle"][i], "state_change", "", {"from": st0[i], "to": st[i]})

        lim, lim0 = cur["v_limit"].astype(float), prev["v_limit"].astype(float)
        with np.errstate(invalid="ignore"):
            changed = (lim != lim0) & ~(np.isnan(lim) & np.isnan(lim0))
        for i in np.flatnonzero(has_prev & changed):
            self._emit(cur["t"][i], cur["vehicle"][i], "limit_change", "", {"from": _num(lim0[i]), "to": _num(lim[i])})

        ld, ld0 = cur["leader"], prev["leader"]
        gap, gap0 = cur["gap"].astype(float), prev["gap"].astype(float)
        v = cur["v"].astype(float)
        d_max = cur["d_max"].astype(float)
        d_max = np.where(np.isnan(d_max), fallback_d_max(v), d_max)
        switched = has_prev & (ld != ld0)
        own_change = (cur["edge"] == prev["edge"]) & (cur["lane"] != prev["lane"])
        with np.errstate(invalid="ignore"):
            new = switched & (ld != "") & (gap <= d_max) & ~own_change & ((ld0 == "") | ~(gap > gap0))
            out = switched & (ld0 != "") & ((ld == "") | (gap > gap0)) & ~own_change
        vl = cur["v_leader"].astype(float)
        for i in np.flatnonzero(new):
            closing = v[i] - vl[i]
            ttc = gap[i] / closing if closing > 0 else None
            self._emit(cur["t"][i], cur["vehicle"][i], "cut_in", ld[i], {
                "gap": _num(gap[i]), "v": _num(v[i]), "v_other": _num(vl[i]), "closing": _num(closing),
                "ttc": None if ttc is None else _num(ttc), "d_des": _num(cur["d_des"][i]),
                "d_min": _num(cur["d_min"][i]), "d_max": _num(d_max[i]), "state": st0[i] or None})
        for i in np.flatnonzero(out):
            self._emit(cur["t"][i], cur["vehicle"][i], "cut_out", ld0[i], {
                "gap_before": _num(gap0[i]), "new_leader": ld[i] or None, "gap_after": _num(gap[i])})

    def _flags(self, cur, prev, has_prev) -> None:
        for f in self.flags:
            if f.column not in cur:
                continue
            on = cur[f.column].astype(bool)
            was = np.where(has_prev, prev[f.column].astype(bool), False)
            for i in np.flatnonzero(on & ~was):
                self._emit(cur["t"][i], cur["vehicle"][i], f.rise, "", {"active": True})
            if f.fall == "":
                continue
            for i in np.flatnonzero(~on & was):
                self._emit(cur["t"][i], cur["vehicle"][i], f.fall or f.rise, "", {"active": False})

    # ------------------------------------------------------------------ what SUMO reports
    def add_sumo(self, collisions: Sequence[Mapping] = (), teleports: Sequence[Mapping] = (),
                 hosts: Sequence[str] = (), arrivals: Sequence[Mapping] = ()) -> None:
        """Collisions (the bridge's dicts: t, collider, victim, type, lane, pos), teleports
        (t, vehicle) and host arrivals (t, vehicle, travel_time, distance) of the run; `hosts` are
        the host IDs."""
        hs = set(hosts)
        for c in collisions:
            self._emit(c["t"], c["collider"], "collision", c["victim"],
                       {"kind": c.get("type", ""), "lane": c.get("lane", ""), "pos": c.get("pos"),
                        "host": c["collider"] in hs or c["victim"] in hs})
        for tp in teleports:
            self._emit(tp["t"], tp["vehicle"], "teleport", "", {"host": tp["vehicle"] in hs})
        for a in arrivals:
            self._emit(a["t"], a["vehicle"], "arrived", "", {"travel_time": a.get("travel_time"),
                                                             "distance": a.get("distance")})

    # ------------------------------------------------------------------ results
    def table(self):
        """The events as an arrow table, sorted by t (stable: detection order within a t)."""
        import pyarrow as pa

        from .writer import _to_arrow  # numpy -> arrow from buffers: pa.array would import pandas

        rows = sorted(self.rows, key=lambda r: r[1])
        cols = list(zip(*rows)) if rows else [()] * len(EVENT_NAMES)
        arrays = [_to_arrow(name, kind, np.array(col, dtype=float if kind == layout.FLOAT else object))
                  for (name, kind, _, _), col in zip(EVENT_COLUMNS, cols)]
        return pa.Table.from_arrays(arrays, schema=schema())

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.rows:
            out[r[3]] = out.get(r[3], 0) + 1
        return out

    def summary(self) -> dict:
        """The summary's ``events`` entry: counts by type, the cut-ins' minimum gap and TTC, and
        collisions and teleports of hosts apart from those of the background traffic."""
        counts = {t: 0 for t in event_types()}
        counts.update(self.counts())
        cut = [json.loads(r[5]) for r in self.rows if r[3] == "cut_in"]
        gaps = [d["gap"] for d in cut if d.get("gap") is not None]
        ttcs = [d["ttc"] for d in cut if d.get("ttc") is not None]
        sumo = [(r[3], json.loads(r[5]).get("host", False)) for r in self.rows if r[3] in ("collision", "teleport")]
        return {"counts": counts,
                "cut_in_min_gap": min(gaps) if gaps else None,  # m
                "cut_in_min_ttc": min(ttcs) if ttcs else None,  # s, closing cut-ins only
                "host_collisions": sum(1 for t, h in sumo if t == "collision" and h),
                "host_teleports": sum(1 for t, h in sumo if t == "teleport" and h),
                "background_teleports": sum(1 for t, h in sumo if t == "teleport" and not h)}

    def write(self, out_dir: Path, *, complete: bool, durable: bool = True) -> Path:
        return write_events(self.table(), out_dir, complete=complete, durable=durable)


def _arrow(kind: str):
    import pyarrow as pa

    return pa.float64() if kind == layout.FLOAT else pa.string()


def schema():
    import pyarrow as pa

    return pa.schema([pa.field(n, _arrow(k), nullable=False, metadata={"unit": u}) for n, k, u, _ in EVENT_COLUMNS])


def write_events(table, out_dir: Path, *, complete: bool, durable: bool = True) -> Path:
    """Write `table` to ``out_dir/events.parquet`` atomically, with ``cosim.complete`` metadata;
    `durable` False: without fsync (a variant's part, which the merge makes the durable file of)."""
    import pyarrow.parquet as pq

    from .writer import fsync_dir

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final, tmp = out_dir / FILE_NAME, out_dir / f".{FILE_NAME}.tmp"
    table = table.replace_schema_metadata({COMPLETE_KEY: "true" if complete else "false"})
    try:
        pq.write_table(table, str(tmp), compression="zstd")
        if durable:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, final)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    if durable:
        fsync_dir(out_dir)
    return final


def merge_events(parts: Sequence[Path], out_dir: Path, *, complete: bool) -> Path:
    """Join the per-variant ``events.parquet`` parts (in this order; missing ones skipped) into
    ``out_dir/events.parquet``, atomically.  Events are few: the parts are read whole."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = []
    for p in parts:  # ParquetFile.read, not pq.read_table, which imports pandas
        if Path(p).is_file():
            with pq.ParquetFile(p) as pf:
                t = pf.read()
                # (a cast imports pyarrow.compute, about 40 ms: only when the part's types differ)
                tables.append(t if t.schema == schema() else t.cast(schema()))
    table = pa.concat_tables(tables) if tables else schema().empty_table()
    return write_events(table, out_dir, complete=complete)


def read_events(path: Path):
    """``events.parquet`` of a results folder (or the file) as a DataFrame; ``attrs["complete"]``."""
    import pyarrow.parquet as pq

    p = Path(path)
    if p.is_dir():
        p = p / FILE_NAME
    pf = pq.ParquetFile(p)
    flag = (pf.metadata.metadata or {}).get(COMPLETE_KEY.encode())
    df = pf.read().to_pandas()
    df.attrs["complete"] = None if flag is None else flag == b"true"
    return df


def markdown_table() -> str:
    """The column table of docs/results.md's events section."""
    lines = ["| column | type | unit | meaning |", "|---|---|---|---|"]
    lines += [f"| `{n}` | {k} | {u} | {d} |" for n, k, u, d in EVENT_COLUMNS]
    return "\n".join(lines)


__all__ = ["EVENT_COLUMNS", "FLAGS", "EventDetector", "Flag", "merge_events", "read_events", "write_events"]
