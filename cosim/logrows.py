"""The one place the log rows are assembled, for the SUMO bridge and the SUMO-free harness alike.

`LogRows.record` writes the rows of one logged step -- the hosts (from the `Snapshot` and
each group's `HostStep`) and the other vehicles (`Snapshot.others`) -- into preallocated
column buffers, one slice assignment per column (and per group for the host-only
columns), and hands full chunks to the writer (`writer.append(dict of columns)`, every name
of cosim.layout.COLUMN_NAMES: numpy arrays, and the string columns as cosim.sensing.Labels).

String columns are int32 codes into one vocabulary per column (missing "" is code 0), not
object arrays: a host's vehicle ID, controller and role codes are fixed, the state code is
the mode value + 1 (the mode value is written, and 1 added once per chunk), and leader and
edge arrive from the sensors as Labels whose words are translated once (then one numpy take
per step).  Object arrays are accepted too: a dict
lookup per value, by their tuple for the few other vehicles of a step, and once for a
read-only array passed again (the harness's constant columns).
The writer takes each string column's words by its codes (arrow's take kernel), which
costs no Python object per row (benchmarks/README.md).  The acceleration of a row needs the speed of
the next step: `Motion` computes a(t) = (v(t+dt) - v(t)) / dt and the jerk
(a(t) - a(t-dt)) / dt at the next step, and `LogRows.complete` fills them in.

Missing values follow cosim.results.writer: NaN, "" and -1.  Pure numpy.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import wait as futures_wait
from typing import Sequence

import numpy as np

from .control.modes import LABEL_ARRAY
from .layout import BOOL, COLUMNS, FLOAT, INT, STR
from .sensing import Labels, Others, Snapshot, Vocabulary

_DTYPES = {FLOAT: np.float64, INT: np.int64, BOOL: np.bool_, STR: object}  # of the columns as handed on
_BUFFER = {**_DTYPES, STR: np.int32}  # string columns fill int32 codes (cosim.sensing.Labels)
_MISSING = {FLOAT: np.nan, INT: -1, BOOL: False, STR: ""}
_STR_COLUMNS = tuple(c.name for c in COLUMNS if c.kind == STR)
_OTHER_STR = ("vehicle", "role", "edge", "leader")  # the string columns of the other vehicles' rows
_SMALL = 16  # string columns this short are looked up by their tuple of values (LogRows._codes)
CHUNK_ROWS = 65_536  # rows per chunk handed to the writer (a long run's; the bridge sizes a short run's to its log)
_STATE_WORDS = ("", *LABEL_ARRAY)  # state code = mode value + 1; 0 = "" (SUMO-driven hosts, non-hosts)
_STATE_OBJECT = np.array(LABEL_ARRAY, dtype=object)  # mode value -> state label (codes=False)
# what the numeric columns start as in a fresh chunk (see LogRows._new_buffers)
_PREFILL = {c.name: _MISSING[c.kind] for c in COLUMNS if c.host_only and c.kind != STR}
_PREFILL.update(string_pos=-1, a=np.nan, jerk=np.nan)
# host-only columns that a group step fills (from its Decision and Actuation); missing for SUMO-driven hosts
_DECISION = ("a_des", "d_des", "d_min", "d_max")
_ACTUATION = ("throttle", "brake_torque", "engine_speed", "gear")
# host-only columns only some decisions carry (a CACCDecision's v2v_degraded); missing (False/NaN) otherwise
_OPTIONAL = ("v2v_degraded", "fault")


_NO_OTHERS = Others.empty()


def _grid(r0: np.ndarray, h0: np.ndarray, used: int, n: int) -> tuple[int, int] | None:
    """(rows per step, the hosts' offset in a step) when the chunk's steps, starting at rows r0 with
    their hosts at rows h0, all have the same rows from row 0 to `used`; else None."""
    k = r0.size
    stride = used // k if k else 0
    if not k or stride * k != used or r0[0] != 0:
        return None
    off = int(h0[0] - r0[0])
    if off + n > stride or not (np.all(np.diff(r0) == stride) and np.all(h0 - r0 == off)):
        return None
    return stride, off


class Motion:
    """Acceleration and jerk of the vehicles of consecutive steps: hosts by string position, others by ID.

    Every step, first `advance(v_hosts, v_tracked)` with the hosts' present speeds and the
    present speeds of the others tracked at the previous step (`tracked`, NaN where gone):
    it returns (a, jerk) of the previous step's hosts and tracked others.  Then
    `track(others)` with this step's other vehicles (None when this step needs none).  A
    vehicle not tracked at the step before has a NaN jerk."""

    def __init__(self, n: int, dt: float):
        self.dt = dt
        self._v_hosts: np.ndarray | None = None
        self._a_hosts = np.full(n, np.nan)
        self.tracked: np.ndarray = np.empty(0, dtype=object)  # IDs of the others of the previous step
        self._v_others = np.empty(0)
        # the others' accelerations of the last advance and their IDs (the array `tracked` was then):
        # when the same array comes back (cosim.sumo.sensing reuses it for the same vehicles) they align
        self._a_of: np.ndarray = self.tracked
        self._a_prev = np.empty(0)

    def advance(self, v_hosts: np.ndarray, v_tracked: np.ndarray):
        dt = self.dt
        a_h = j_h = None
        if self._v_hosts is not None:
            a_h = (v_hosts - self._v_hosts) / dt
            j_h = (a_h - self._a_hosts) / dt
            self._a_hosts = a_h
        self._v_hosts = v_hosts
        a_o = (v_tracked - self._v_others) / dt
        if self.tracked.size:
            if self.tracked is self._a_of:  # the same vehicles, in the same order
                prev = self._a_prev
            else:
                known = dict(zip(self._a_of.tolist(), self._a_prev.tolist()))
                prev = np.array([known.get(v, np.nan) for v in self.tracked.tolist()], dtype=float)
            j_o = (a_o - prev) / dt
        else:
            j_o = a_o
        self._a_of, self._a_prev = self.tracked, a_o
        return a_h, j_h, a_o, j_o

    def track(self, others: Others | None) -> None:
        if others is None:
            self.tracked, self._v_others = np.empty(0, dtype=object), np.empty(0)
        else:
            self.tracked, self._v_others = others.vehicle, others.v


class LogRows:
    """Preallocated column buffers of the log, filled a step at a time and handed to `writer` in chunks.

    `controllers` is the `controller` column of every host (string order); `others_first` puts the
    other vehicles' rows before the hosts' in each step (the harness: lead first)."""

    def __init__(self, writer, *, variant: str, host_ids: Sequence[str], string_pos: np.ndarray,
                 controllers: np.ndarray, v_set: np.ndarray, chunk_rows: int = CHUNK_ROWS, others_first: bool = False,
                 background: bool = False, codes: bool = True):
        self.writer = writer
        self.variant = variant
        self.n = len(host_ids)
        self.host_ids = np.asarray(host_ids, dtype=object)
        self.string_pos = np.asarray(string_pos, dtype=np.int64)
        self.controllers = np.asarray(controllers, dtype=object)
        self.v_set = np.asarray(v_set, dtype=float)
        self.others_first = others_first
        self.capacity = max(int(chunk_rows), 4 * (self.n + 4))
        self.used = 0
        self.pending: tuple[slice, slice] | None = None  # the (host rows, other rows) of the last step
        # With `background`, a chunk is handed to the writer from one worker thread while the next one
        # fills: the writer's parquet encoding and compression (C++, without the GIL) then overlap
        # the simulation.  At most one chunk is in flight; `close` waits for it.
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="cosim-log") if background else None
        self._inflight: Future | None = None
        self.buf: dict[str, np.ndarray] | None = None  # allocated by the first record of a chunk
        # one vocabulary per string column, "" (missing) first; the hosts' fixed codes
        self.vocab = {name: Vocabulary(("",)) for name in _STR_COLUMNS}
        self.vocab["state"] = Vocabulary(_STATE_WORDS)
        # codes=False: the string columns are object arrays (a writer that wants them so, such as the
        # harness's Collect, which would otherwise turn every code back into a string at the end)
        self.codes = codes
        if codes:
            self._host_codes = {"vehicle": self.vocab["vehicle"].codes(self.host_ids.tolist()),
                                "controller": self.vocab["controller"].codes(self.controllers.tolist())}
            self._host_role, self._variant_code = self.vocab["role"]["host"], self.vocab["variant"][variant]
        else:
            self._host_codes = {"vehicle": self.host_ids, "controller": self.controllers}
            self._host_role, self._variant_code = "host", variant
        self._tables: dict[str, tuple] = {}  # column -> (words list, its translation to codes)
        self._seen: dict[str, dict] = {name: {} for name in _STR_COLUMNS}  # column -> {id: (array, codes)}
        self._small: dict[str, dict] = {name: {} for name in _STR_COLUMNS}  # column -> {IDs: codes}
        self._others_codes: dict[tuple, list] = {}  # the other vehicles' string values -> their codes
        self._others_last: tuple | None = None  # the last step's read-only others arrays and their codes
        self._marks: list[tuple[int, int, float]] = []  # per step of this chunk: (first row, first host row, t)
        self._last_labels: dict[str, tuple] = {}  # column -> (the Labels of the last call, their codes)
        # Chunk buffers handed to the writer, and those it has let go of: a fresh chunk takes one of
        # the latter (`_new_buffers`) instead of fresh memory, whose page faults cost a long run more
        # than filling it (benchmarks/README.md, ninth session)
        self._lent: list[dict[str, np.ndarray]] = []
        self._free: list[dict[str, np.ndarray]] = []
        self.reused = 0  # chunks that took a buffer back from the writer

    def _new_buffers(self) -> None:
        # Fresh arrays, or a set the writer has let go of (`_reclaim`): the writer may keep the ones
        # it was given (zero-copy arrow) until it has written them.
        # The numeric host-only columns start missing (a memset), so that the rows of non-hosts and of
        # SUMO-driven hosts need no writes there; string_pos starts at -1 (non-hosts), a and jerk NaN
        # (`complete` fills them in), the string codes at 0 ("") and the variant at its code.  The
        # other columns are written in every row of a step, so a reused set needs nothing there.
        cap = self.capacity
        reuse = None
        while self._free and reuse is None:
            b = self._free.pop()
            if len(b["t"]) == cap:  # (the capacity only grows: a smaller set is dropped)
                reuse = b
        if reuse is not None:
            for c in COLUMNS:
                if c.name in _PREFILL:
                    reuse[c.name].fill(_PREFILL[c.name])
                elif c.kind == STR and self.codes:  # (object columns: every row writes its strings)
                    reuse[c.name].fill(0)
            self.buf = reuse
            self.reused += 1
        else:
            self.buf = {c.name: (np.full(cap, _PREFILL[c.name], dtype=_BUFFER[c.kind]) if c.name in _PREFILL
                                 else (np.zeros(cap, dtype=np.int32) if self.codes else np.empty(cap, dtype=object))
                                 if c.kind == STR
                                 else np.empty(cap, dtype=_BUFFER[c.kind])) for c in COLUMNS}
        self.buf["variant"][:] = self._variant_code
        if self.codes:  # a host's mode value goes in as it is, and `_fill_steps` adds 1 (-1 + 1: "")
            self.buf["state"][:] = -1
        self.used = 0

    def _reclaim(self) -> None:
        """The chunk buffers lent so far go back to the free list once the writer holds none of the
        rows it was given (a LogWriter's `buffered_rows` is 0: it has written them, and keeps no
        reference; the runner's tee says what its log writer says).  A writer that does not say so
        (the harness's Collect keeps every chunk) gets fresh arrays for every chunk."""
        if getattr(self.writer, "buffered_rows", None) == 0:
            self._free += self._lent
            self._lent = []

    def _codes(self, name: str, values) -> np.ndarray:
        """The codes of column `name` for `values` (Labels, or a sequence of strings); with
        codes=False the strings themselves (an object array)."""
        if not self.codes:
            return values if type(values) is np.ndarray else np.asarray(values, dtype=object)
        if type(values) is Labels:
            last = self._last_labels.get(name)
            if last is not None and last[0] is values:  # the same Labels as the step before (cosim.sumo.sensing)
                return last[1]
            known = self._tables.get(name)
            if known is None or known[0] is not values.words or len(known[1]) < len(values.words):
                table = self.vocab[name].codes(list(values.words))
                self._tables[name] = known = (values.words, table)  # holds the words: their id stays unique
            codes = known[1][values.codes]
            if not values.codes.flags.writeable:  # read-only codes cannot change: keep them for the next call
                self._last_labels[name] = (values, codes)  # holds the Labels: its id stays unique
            return codes
        frozen = isinstance(values, np.ndarray) and not values.flags.writeable
        if frozen:  # a read-only array passed before (the harness's constants) keeps its codes
            seen = self._seen[name].get(id(values))
            if seen is not None and seen[0] is values:
                return seen[1]
        if len(values) <= _SMALL:  # the few other vehicles of a step: their codes by their IDs
            key = tuple(values.tolist() if isinstance(values, np.ndarray) else values)
            small = self._small[name]
            codes = small.get(key)
            if codes is None:
                if len(small) > 4096:
                    small.clear()
                codes = small[key] = self.vocab[name].codes(key)
        else:
            codes = self.vocab[name].codes(values)
        if frozen:
            seen = self._seen[name]
            if len(seen) >= 4:  # the arrays of the last few calls (hosts' and others' alternate)
                seen.pop(next(iter(seen)))
            seen[id(values)] = (values, codes)  # holds the array: its id stays unique
        return codes

    def record(self, snap: Snapshot, groups: Sequence[tuple[slice, object]], override: np.ndarray,
               takeover: np.ndarray | None = None) -> None:
        """The rows of one step: every host, then (or first) `snap.others`.  a and jerk stay NaN until
        `complete`.  `groups` pairs each group's slice of string positions with its HostStep, or with
        None for hosts that SUMO drives; `takeover` (bool per host, None: all False) is the log's
        takeover column (cosim.takeover)."""
        others = snap.others if snap.others is not None else _NO_OTHERS
        n, m = self.n, others.m
        if self.buf is not None and self.used + n + m > self.capacity:
            self.flush()
        if self.buf is None:
            self.capacity = max(self.capacity, n + m)
            self._new_buffers()
        r0 = self.used
        if self.others_first:
            ro, rh = slice(r0, r0 + m), slice(r0 + m, r0 + m + n)
        else:
            rh, ro = slice(r0, r0 + n), slice(r0 + n, r0 + n + m)
        b = self.buf
        # --- hosts
        b["edge"][rh] = self._codes("edge", snap.edge)
        b["lane"][rh] = snap.lane
        b["x"][rh] = snap.x
        b["v"][rh] = snap.v
        b["gap"][rh] = snap.gap  # inf when none in range: NaN in the log (`_fill_steps`, once per chunk)
        b["leader"][rh] = self._codes("leader", snap.leader)
        b["v_leader"][rh] = snap.v_leader
        b["v_limit"][rh] = snap.v_limit
        b["override"][rh] = override
        if takeover is not None:
            b["takeover"][rh] = takeover
        h0 = rh.start
        for sl, hs in groups:
            g = slice(h0 + sl.start, h0 + sl.stop)
            if hs is None:  # SUMO drives these hosts: no controller state, no actuators (left missing)
                if not self.codes:  # object buffers start empty, not at ""
                    b["state"][g] = ""
                continue
            d, act = hs.decision, hs.actuation
            b["state"][g] = d.mode if self.codes else _STATE_OBJECT[d.mode]
            for name in _DECISION:
                b[name][g] = getattr(d, name)
            for name in _ACTUATION:
                b[name][g] = getattr(act, name)
            for name in _OPTIONAL:
                col = getattr(d, name, None)
                if col is not None:
                    b[name][g] = col
        # --- the other vehicles
        if m:  # their numeric host-only columns, string_pos, controller and state stay missing
            vehicle, role, edge, leader = labels = (others.vehicle, others.role, others.edge, others.leader)
            nd = np.ndarray
            frozen = (self.codes and type(vehicle) is nd and type(role) is nd and type(edge) is nd and type(leader) is nd
                      and not (vehicle.flags.writeable or role.flags.writeable or edge.flags.writeable
                               or leader.flags.writeable))
            same = self._others_last
            if frozen and same is not None and same[0] is vehicle and same[1] is role and same[2] is edge and same[3] is leader:
                # the same read-only arrays as the step before (cosim.sumo.sensing keeps them): the same codes
                codes = same[4]
            elif self.codes and m <= _SMALL and type(vehicle) is nd and type(role) is nd and type(edge) is nd and type(leader) is nd:
                # the few other vehicles of a step: the codes of their four string columns at once,
                # by their values (the same vehicles come back step after step)
                key = (tuple(vehicle.tolist()), tuple(role.tolist()), tuple(edge.tolist()), tuple(leader.tolist()))
                codes = self._others_codes.get(key)
                if codes is None:
                    if len(self._others_codes) > 4096:
                        self._others_codes.clear()
                    codes = self._others_codes[key] = [self._codes(name, x) for name, x in zip(_OTHER_STR, labels)]
            else:
                codes = [self._codes(name, x) for name, x in zip(_OTHER_STR, labels)]
            # holds the arrays, so that their identity stays theirs
            self._others_last = (vehicle, role, edge, leader, codes) if frozen else None
            b["vehicle"][ro], b["role"][ro], b["edge"][ro], b["leader"][ro] = codes
            if not self.codes:
                b["controller"][ro] = ""
                b["state"][ro] = ""
            for name in ("lane", "x", "v", "gap", "v_leader", "v_limit"):
                b[name][ro] = getattr(others, name)
        # the step's rows count only once all their columns are written: a KeyboardInterrupt (Ctrl-C,
        # a stop signal) in the middle of a step leaves them out of the chunk, instead of handing the
        # writer rows whose unwritten columns hold whatever the buffer's memory held
        self.used = r0 + n + m
        # t and the hosts' fixed columns (vehicle, role, string_pos, controller, v_set) are filled in
        # once per chunk, by `_fill_steps`, from these marks
        self._marks.append((r0, rh.start, snap.t))
        self.pending = (rh, ro)

    def complete(self, a_hosts, jerk_hosts, a_others, jerk_others) -> None:
        """Fill in a and jerk of the last recorded step (from Motion.advance at the next step)."""
        if self.pending is None:
            return
        rh, ro = self.pending
        b = self.buf
        b["a"][rh] = a_hosts
        b["jerk"][rh] = jerk_hosts
        if ro.stop > ro.start:
            b["a"][ro] = a_others
            b["jerk"][ro] = jerk_others
        self.pending = None

    def _fill_steps(self) -> None:
        """The columns left to the end of a chunk: t of every row, the hosts' fixed columns, and the
        gap of no leader in range (inf from the sensors) as NaN."""
        marks, self._marks = self._marks, []
        if not marks:
            return
        b, u, n = self.buf, self.used, self.n
        r0, h0, t = (np.array(x) for x in zip(*marks))
        k = len(marks)
        fixed = (("vehicle", self._host_codes["vehicle"]), ("role", self._host_role), ("string_pos", self.string_pos),
                 ("controller", self._host_codes["controller"]), ("v_set", self.v_set))
        grid = _grid(r0, h0, u, n)
        if grid is not None:  # every step the same rows (the harness; a bridge run with the same others):
            stride, off = grid  # a (steps, rows) view of each column, no index arrays, no copies per step
            b["t"][:u].reshape(k, stride)[:] = t.astype(float)[:, None]
            for name, values in fixed if n else ():
                b[name][:u].reshape(k, stride)[:, off:off + n] = values
        else:
            b["t"][:u] = np.repeat(t.astype(float), np.diff(np.append(r0, u)))
            if n:
                rows = (h0[:, None] + np.arange(n)).ravel()
                for name, values in fixed:
                    b[name][rows] = np.tile(values, k) if isinstance(values, np.ndarray) else values
        gap = b["gap"][:u]
        gap[np.isinf(gap)] = np.nan
        if self.codes:  # mode value -> state code (mode + 1: _STATE_WORDS); the -1 of the rows without one -> 0 ("")
            b["state"][:u] += 1

    def flush(self) -> None:
        """Hand the rows so far to the writer (rows still waiting for their acceleration keep NaN)."""
        if self.used:
            # the chunk in flight first, while these rows are still in place: a Ctrl-C in the wait
            # leaves them to `close` (handed on after it, the chunk would be lost)
            self.wait()
            self._fill_steps()
            u = self.used
            chunk = {name: arr[:u] for name, arr in self.buf.items()}
            for name in _STR_COLUMNS if self.codes else ():  # the words so far (a copy: the vocabulary grows on)
                chunk[name] = Labels(chunk[name], tuple(self.vocab[name].words))
            self.pending = None
            buf, self.buf, self.used = self.buf, None, 0
            if self._pool is None:
                self.writer.append(chunk)
                self._lent.append(buf)
                self._reclaim()
            else:
                self._inflight = self._pool.submit(self.writer.append, chunk)
                self._lent.append(buf)

    def wait(self) -> None:
        """Until the chunk in flight is written (its error, if any, is raised here).  Interrupted
        while it is still being written, the chunk stays in flight (`close` waits for it)."""
        f = self._inflight
        if f is not None:
            try:
                f.result()
            except BaseException:
                if f.done():  # the writer's own error: nothing is in flight any more
                    self._inflight = None
                raise
            self._inflight = None
            self._reclaim()

    def close(self) -> None:
        """Flush, and wait until the writer has every row."""
        try:
            self.flush()
            self.wait()
        finally:
            self._lent, self._free = [], []
            if self._pool is not None:
                if self._inflight is not None:  # interrupted while waiting: let the writer finish its chunk
                    futures_wait([self._inflight])
                self._pool.shutdown(wait=True)


class Collect:
    """A writer that keeps the chunks in memory; `columns()` joins them (the harness's log)."""

    def __init__(self):
        self.chunks: list[dict[str, np.ndarray]] = []

    def append(self, cols: dict[str, np.ndarray]) -> None:
        self.chunks.append({k: np.asarray(v) for k, v in cols.items()})  # Labels -> object arrays

    def columns(self) -> dict[str, np.ndarray]:
        if not self.chunks:
            return {c.name: np.empty(0, dtype=_DTYPES[c.kind]) for c in COLUMNS}
        if len(self.chunks) == 1:
            return dict(self.chunks[0])
        return {c.name: np.concatenate([ch[c.name] for ch in self.chunks]) for c in COLUMNS}


__all__ = ["Collect", "LogRows", "Motion"]
