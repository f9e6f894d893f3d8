"""The per-variant summary, computed while the log streams: :class:`SummaryAccumulator`.

    acc = SummaryAccumulator(dt_log=0.1, step=0.1)            # warm_up="auto"
    for batch in batches:                                      # the column dicts LogWriter.append takes
        acc.add(batch)
    summary = acc.finish(collisions, teleports, overrides, complete=True, warnings=[...])

:func:`variant_summary` feeds a DataFrame of one variant through the same accumulator in
chunks, so a summary from a finished log and one from the stream are one code path.

Memory is O(number of hosts): per host, one running extreme per metric (value, time, state,
leader), counters, and at most one logged step of rows held back until the next batch shows
that step complete (see :meth:`SummaryAccumulator.add`).

What the metrics mean (the generated block ``summary`` of docs/results.md lists every key):

* The extremes and ``rms_accel`` skip the warm-up (:mod:`cosim.results.warmup`), and each extreme
  comes with the time, the controller state and (gap, TTC) the leader of the row it was found in.
* A host's **gap metrics stop at its collision**: the first row in which its true gap to the
  leader in radar range is ``<= 0`` (bumper contact).  Its ``min_gap`` and ``min_ttc`` are then
  ``0.0`` at that time, ``collided`` is true and ``collision`` says when, with whom and at what
  closing speed, whether or not that was in the warm-up (a collision is never a start-up
  artefact).  SUMO's own collision reports (passed to :meth:`~SummaryAccumulator.finish`) also
  set ``collided``.  The other metrics go on to the end: SUMO lets collided cars drive on
  (``collision.action warn``).
* Durations (``time_in_state``) are integer row counts times ``dt_log``, rounded to the
  decimals of ``dt_log``, over the whole log (they add up to the logged time).
* SUMO-driven hosts (empty ``state``, e.g. ``sumo-acc``) get every metric but
  ``time_in_state``, which is ``null``; ``why_null`` gives the reason, as it does for every
  metric that is ``null``.

All returned values are JSON-safe: plain ``float`` / ``int`` / ``str`` / ``bool`` / ``None``.
This module imports neither pandas nor pyarrow.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from itertools import repeat

import numpy as np

from .extremes import NO_STATE, RunningExtreme, Segments
from .warmup import DISENGAGED, WarmUp, WarmUpTracker

# Controller states in display order: the labels of cosim.control.modes (tests check they agree).
STATES: tuple[str, ...] = ("OFF", "Standby", "Cruise", "Trail", "Brake", "Speed_Limit", "Flat")

COLUMNS_USED: tuple[str, ...] = ("t", "vehicle", "role", "string_pos", "controller", "state", "v", "a", "jerk",
                                 "gap", "leader", "v_leader")

MAX_WARNINGS = 100  # warnings listed in full; the count covers all
SUMO_FIRST = 5  # SUMO warnings quoted in `sumo_warnings.first`; all are in sumo/VARIANT/sumo.log


@dataclass(frozen=True)
class Extreme:
    """One extreme of a host's log, declared once: the code, the JSON and docs/results.md use it."""

    key: str
    sign: int  # +1: the smallest value, -1: the largest
    unit: str
    decimals: int  # the value is rounded to this many decimals in the summary
    doc: str
    why_null: str  # the reason given when the host has rows after the warm-up but no value
    gap_metric: bool = False  # stops at the host's collision; its `at` names the leader


EXTREMES: tuple[Extreme, ...] = (
    Extreme("min_gap", 1, "m", 3, "smallest true bumper-to-bumper gap to the leader in radar range; 0.0 at a collision",
            "no leader in radar range after the warm-up", gap_metric=True),
    Extreme("min_ttc", 1, "s", 3, "smallest time to collision gap / (v - v_leader) over the rows closing in on the "
            "leader; 0.0 at a collision; null if the host never closes in",
            "never closed in on a leader after the warm-up", gap_metric=True),
    Extreme("max_accel", -1, "m/s^2", 4, "peak acceleration: largest `a`", "no finite a after the warm-up"),
    Extreme("min_accel", 1, "m/s^2", 4, "peak deceleration: smallest (most negative) `a`",
            "no finite a after the warm-up"),
    Extreme("max_abs_jerk", -1, "m/s^3", 3, "largest |jerk|", "no finite jerk after the warm-up"),
    Extreme("max_speed", -1, "m/s", 4, "largest `v`", "no finite v after the warm-up"),
    Extreme("min_speed", 1, "m/s", 4, "smallest `v`", "no finite v after the warm-up"),
)
RMS_DECIMALS = 4  # rms_accel, m/s^2


@dataclass(frozen=True)
class Key:
    """A key of the summary, for docs/results.md."""

    key: str
    unit: str
    doc: str


VARIANT_KEYS: tuple[Key, ...] = (
    Key("complete", "", "bool: the variant ran to its end"),
    Key("t_end", "s", "time of the last logged row (null: no rows)"),
    Key("warm_up", "", "{setting, s, ended_by, rule}: the warm-up the extremes skip (`s` in seconds; see below)"),
    Key("collisions", "", "{count, list: [{t, collider, victim, type, lane, pos}]} as SUMO reported them "
        "(collision.action warn)"),
    Key("teleports", "", "count (time-to-teleport is -1, so normally 0)"),
    Key("overrides", "", "steps in which SUMO changed a host's commanded speed (only with hosts.backstop)"),
    Key("warnings", "", f"{{count, list, omitted}}: validation and SUMO warnings, and the run's own (key `run`, "
        f"with vehicle and t: a Fault the scenario did not schedule, a host that never engages, a collision "
        f"after which the rows are not physical; cosim.results.host_warnings), each {{message, ...}}; "
        f"the first {MAX_WARNINGS} are listed, `omitted` counts the rest"),
    Key("sumo_warnings", "", "{count, first: [message]}: SUMO's own warnings (collisions, teleports, insertion, ...), "
        "the first few quoted; all of them are in sumo/VARIANT/sumo.log and in `warnings`"),
    Key("hosts", "", "{ID: host metrics}, ordered by string_pos"),
)

HOST_KEYS: tuple[Key, ...] = (
    Key("string_pos", "-", "0 for the first host behind the lead, ..."),
    Key("controller", "", "edacc | acc | cc | sumo-acc ..."),
    Key("driven_by", "", "cosim (the host has controller states) | sumo (SUMO drives it; empty `state`)"),
    Key("rows", "-", "logged rows of the host"),
    *(Key(e.key, e.unit, e.doc + " (after the warm-up)") for e in EXTREMES),
    Key("rms_accel", "m/s^2", "root mean square of `a` (after the warm-up)"),
    Key("at", "", "{EXTREME: {t [s], state, leader (gap metrics)} | null}: the row each extreme was found in"),
    Key("collided", "", "bool: the log shows bumper contact (true gap <= 0) or SUMO reported a collision of the host"),
    Key("collision", "", "null | {t [s], with, contact, closing_speed [m/s], state, sumo_t [s]}: `t` is the contact "
        "(else SUMO's first report), `sumo_t` SUMO's first report involving the host"),
    Key("time_in_state", "s", "{state: duration} over the whole log, in the order OFF, Standby, Cruise, Trail, Brake, "
        "Speed_Limit, Flat; null for SUMO-driven hosts"),
    Key("why_null", "", "{key: reason} for every metric above that is null"),
)


# --------------------------------------------------------------------------- #
# helpers
# --------------------------------------------------------------------------- #


def decimals_of(dt: float) -> int:
    """The decimals needed to write ``dt`` (0.1 -> 1, 0.05 -> 2, 1 -> 0; at most 9)."""
    for d in range(10):
        if abs(round(dt, d) - dt) <= 1e-9 * max(1.0, abs(dt)):
            return d
    return 9


def _labels(x) -> np.ndarray:
    """An object array of str; None / NaN / pandas NA -> ""."""
    a = np.asarray(x)
    if a.ndim != 1:
        raise ValueError(f"expected a 1-D column, got shape {a.shape}")
    if a.dtype.kind in "US":
        return a.astype(object)
    a = a.astype(object, copy=False)
    try:
        bad = np.equal(a, None) | np.not_equal(a, a)  # None, NaN
    except TypeError:  # pandas NA has no truth value
        bad = ~np.fromiter((isinstance(s, str) for s in a), dtype=bool, count=len(a))
    if bad.any():
        a = a.copy()
        a[bad] = ""
    return a


def _floats(x) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):  # pandas NA in an object column
        a = np.array([np.nan if s is None or s != s else s for s in np.asarray(x, dtype=object)], dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"expected a 1-D column, got shape {a.shape}")
    return a


_UNKNOWN = -2  # _lookup's code of a name not (yet) in the table


def _lookup(names: np.ndarray, table: Mapping[str, int]) -> np.ndarray:
    """``table[name]`` for each name (a hash lookup per row, not a sort), ``_UNKNOWN`` where absent."""
    return np.fromiter(map(table.get, names, repeat(_UNKNOWN)), dtype=np.intp, count=len(names))


def _num(x: float | None, decimals: int) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    r = round(float(x), decimals)
    return 0.0 if r == 0 else r  # no -0.0


def _report_time(c: Mapping) -> float:
    """The time of one of SUMO's collision reports (key ``t``, or ``time``); inf if it has none."""
    x = c.get("t", c.get("time"))
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else math.inf


def _warnings(ws: Iterable) -> dict:
    from .writer import json_safe  # lazily: writer imports pandas and pyarrow

    items = [json_safe(w) if isinstance(w, Mapping) else {"message": str(w)} for w in (ws or ())]
    return {"count": len(items), "list": items[:MAX_WARNINGS], "omitted": max(0, len(items) - MAX_WARNINGS)}


# --------------------------------------------------------------------------- #
# the candidate metrics of one stretch of the log
# --------------------------------------------------------------------------- #


class _Stretch:
    """Extremes and sums per host over a stretch of rows; :meth:`reset` starts the stretch anew."""

    def __init__(self):
        self.ext = {e.key: RunningExtreme(e.sign) for e in EXTREMES}
        self.sum_a2 = np.empty(0)
        self.n_a = np.empty(0, dtype=np.int64)
        self.rows = np.empty(0, dtype=np.int64)

    def grow(self, n: int) -> None:
        for x in self.ext.values():
            x.grow(n)
        m = len(self.rows)
        if n > m:
            self.sum_a2 = np.r_[self.sum_a2, np.zeros(n - m)]
            self.n_a = np.r_[self.n_a, np.zeros(n - m, dtype=np.int64)]
            self.rows = np.r_[self.rows, np.zeros(n - m, dtype=np.int64)]

    def reset(self) -> None:
        for x in self.ext.values():
            x.reset()
        self.sum_a2[:] = 0.0
        self.n_a[:] = 0
        self.rows[:] = 0

    def update(self, seg: Segments, r: Mapping[str, np.ndarray]) -> None:
        if seg.n == 0:
            return
        t, state, leader = r["t"], r["state"], r["leader"]
        yes = np.ones(seg.n, dtype=bool)
        a = r["a"]
        self.ext["min_gap"].update(seg, r["gap"], r["gap_ok"], t, state, leader)
        self.ext["min_ttc"].update(seg, r["ttc"], r["approaching"], t, state, leader)
        self.ext["max_accel"].update(seg, a, yes, t, state, leader)
        self.ext["min_accel"].update(seg, a, yes, t, state, leader)
        self.ext["max_abs_jerk"].update(seg, np.abs(r["jerk"]), yes, t, state, leader)
        self.ext["max_speed"].update(seg, r["v"], yes, t, state, leader)
        self.ext["min_speed"].update(seg, r["v"], yes, t, state, leader)
        fin = np.isfinite(a)
        self.sum_a2[seg.hosts] += seg.sums(np.where(fin, a * a, 0.0))
        self.n_a[seg.hosts] += seg.sums(fin.astype(np.int64))
        self.rows[seg.hosts] += seg.lengths


# --------------------------------------------------------------------------- #
# the accumulator
# --------------------------------------------------------------------------- #


class SummaryAccumulator:
    """The summary of ONE variant, computed from its log rows as they stream.

    ``dt_log`` (s): time between two logged rows of a vehicle (``scenario.step * log_every``);
    durations are counted in it.  ``step`` (s): the controller step; reported times are
    rounded to its decimals (default: ``dt_log``'s).  ``warm_up``: ``"auto"``, a number of
    seconds, or a :class:`~cosim.results.warmup.WarmUp` (see that module).

    Feed it with :meth:`add` and call :meth:`finish` once at the end."""

    def __init__(self, dt_log: float, step: float | None = None, *, warm_up: str | float | WarmUp = "auto"):
        dt_log = float(dt_log)
        if not (math.isfinite(dt_log) and dt_log > 0):
            raise ValueError(f"dt_log must be positive, got {dt_log}")
        step = dt_log if step is None else float(step)
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"step must be positive, got {step}")
        self.dt_log = dt_log
        self.step = step
        self.warm_up = WarmUp.parse(warm_up)
        self._dt_dec = decimals_of(dt_log)
        self._t_dec = max(decimals_of(step), self._dt_dec)
        self._tracker = WarmUpTracker(self.warm_up, dt_log)
        # hosts, in order of appearance
        self._index: dict[str, int] = {}
        self._ids: list[str] = []
        self._pos = np.empty(0, dtype=np.int64)
        self._controller = np.empty(0, dtype=object)
        self._has_state = np.empty(0, dtype=bool)
        self._rows = np.empty(0, dtype=np.int64)
        self._counts = np.zeros((0, len(STATES)), dtype=np.int64)
        self._contact_t = np.empty(0)  # +inf: none
        self._contact_with = np.empty(0, dtype=object)
        self._contact_state = np.empty(0, dtype=np.intp)
        self._contact_closing = np.empty(0)
        # controller states: code = index; "" -> NO_STATE
        self._states: list[str] = list(STATES)
        self._state_code: dict[str, int] = {s: i for i, s in enumerate(STATES)}
        self._state_code[""] = NO_STATE
        self._main = _Stretch()
        self._fallback = _Stretch()
        self._carry: dict[str, np.ndarray] | None = None  # rows of the last tick seen, not yet processed
        self._done_t: float | None = None  # t of the last processed tick
        self._variant: str | None = None
        self._finished = False

    # -- input -------------------------------------------------------------- #

    def add(self, columns: Mapping[str, np.ndarray | Sequence]) -> None:
        """Take in a batch of log rows: equal-length columns named as in :mod:`cosim.layout`
        (at least :data:`COLUMNS_USED`; others are ignored), one variant.

        Rows of non-hosts are ignored.  A batch may hold its rows in any order, but a batch's
        host rows must not be earlier than the steps already taken in: rows come in
        non-decreasing ``t`` across batches (the bridge and :func:`variant_summary` do this).
        The rows of the latest ``t`` are held back until a later batch (or :meth:`finish`) shows
        that no more rows of that step follow."""
        if self._finished:
            raise RuntimeError("SummaryAccumulator.add after finish")
        missing = [c for c in COLUMNS_USED if c not in columns]
        if missing:
            raise ValueError(f"missing column(s) {', '.join(map(repr, missing))}")
        role = np.asarray(columns["role"], dtype=object)
        n = len(role)
        for c in COLUMNS_USED:
            if len(columns[c]) != n:
                raise ValueError(f"column {c!r} has {len(columns[c])} rows but column 'role' has {n}")
        sel = np.flatnonzero(role == "host")
        if sel.size == 0:
            return

        def take(c):
            return np.asarray(columns[c])[sel]

        rows = {
            "t": _floats(take("t")),
            "vehicle": _labels(take("vehicle")),
            "string_pos": _floats(take("string_pos")),
            "controller": _labels(take("controller")),
            "state": _labels(take("state")),
            "v": _floats(take("v")),
            "a": _floats(take("a")),
            "jerk": _floats(take("jerk")),
            "gap": _floats(take("gap")),
            "leader": _labels(take("leader")),
            "v_leader": _floats(take("v_leader")),
        }
        if "variant" in columns:
            var = _labels(take("variant"))
            first = self._variant if self._variant is not None else var[0]
            other = var[var != first]
            if other.size:
                raise ValueError(f"one variant per SummaryAccumulator: got {first!r} and {other[0]!r}")
            self._variant = first
        if not np.isfinite(rows["t"]).all():
            raise ValueError("column 't' holds non-finite times")
        if self._carry is not None:
            rows = {k: np.concatenate([self._carry[k], rows[k]]) for k in rows}
            self._carry = None
        self._process(rows, final=False)

    def _process(self, rows: dict[str, np.ndarray], final: bool) -> None:
        t = rows["t"]
        if len(t) == 0:
            return
        if np.any(t[1:] < t[:-1]):
            order = np.argsort(t, kind="stable")
            rows = {k: v[order] for k, v in rows.items()}
            t = rows["t"]
        if self._done_t is not None and t[0] <= self._done_t:
            raise ValueError(f"host rows out of time order: t = {t[0]:g} s after the step at t = {self._done_t:g} s "
                             "was complete (rows must come in non-decreasing t)")
        if not final:
            k = int(np.searchsorted(t, t[-1], side="left"))
            self._carry = {c: v[k:] for c, v in rows.items()}
            if k == 0:
                return
            rows = {c: v[:k] for c, v in rows.items()}
            t = rows["t"]
        self._done_t = float(t[-1])
        self._take_in(rows)

    # -- one block of complete steps ---------------------------------------- #

    def _hosts_of(self, vehicle: np.ndarray) -> np.ndarray:
        idx = _lookup(vehicle, self._index)
        new = np.flatnonzero(idx < 0)
        if new.size:
            m = len(self._ids)
            for name in vehicle[new]:
                if name not in self._index:
                    self._index[name] = len(self._ids)
                    self._ids.append(name)
            n = len(self._ids)
            self._pos = np.r_[self._pos, np.full(n - m, -1, dtype=np.int64)]
            self._controller = np.r_[self._controller, np.full(n - m, "", dtype=object)]
            self._has_state = np.r_[self._has_state, np.zeros(n - m, dtype=bool)]
            self._rows = np.r_[self._rows, np.zeros(n - m, dtype=np.int64)]
            self._counts = np.vstack([self._counts, np.zeros((n - m, self._counts.shape[1]), dtype=np.int64)])
            self._contact_t = np.r_[self._contact_t, np.full(n - m, np.inf)]
            self._contact_with = np.r_[self._contact_with, np.full(n - m, "", dtype=object)]
            self._contact_state = np.r_[self._contact_state, np.full(n - m, NO_STATE, dtype=np.intp)]
            self._contact_closing = np.r_[self._contact_closing, np.full(n - m, np.nan)]
            self._main.grow(n)
            self._fallback.grow(n)
            idx[new] = _lookup(vehicle[new], self._index)
        return idx

    def _codes_of(self, state: np.ndarray) -> np.ndarray:
        """State codes (index into self._states; NO_STATE for "")."""
        code = _lookup(state, self._state_code)
        new = np.flatnonzero(code == _UNKNOWN)
        if new.size:
            for s in state[new]:
                if s not in self._state_code:
                    self._state_code[s] = len(self._states)
                    self._states.append(s)
                    self._counts = np.hstack([self._counts, np.zeros((self._counts.shape[0], 1), dtype=np.int64)])
            code[new] = _lookup(state[new], self._state_code)
        return code

    def _take_in(self, r: dict[str, np.ndarray]) -> None:
        h = self._hosts_of(r["vehicle"])
        code = self._codes_of(r["state"])
        n_hosts = len(self._ids)

        # whole-log bookkeeping: rows, first string_pos and controller, states
        self._rows += np.bincount(h, minlength=n_hosts)
        pos = r["string_pos"]
        need = (self._pos[h] < 0) & np.isfinite(pos) & (pos >= 0)
        if need.any():
            hh, first = np.unique(h[need], return_index=True)
            self._pos[hh] = pos[need][first].astype(np.int64)
        ctl = r["controller"]
        need = (self._controller[h] == "") & (ctl != "")
        if need.any():
            hh, first = np.unique(h[need], return_index=True)
            self._controller[hh] = ctl[need][first]
        st = code >= 0
        if st.any():
            self._has_state[h[st]] = True  # (repeated hosts set it once; np.unique would import numpy.ma)
            n_states = self._counts.shape[1]
            self._counts += np.bincount(h[st] * n_states + code[st], minlength=n_hosts * n_states).reshape(
                n_hosts, n_states)

        # collisions seen in the log: the first row with a leader and a true gap <= 0
        gap, v, vl, t = r["gap"], r["v"], r["v_leader"], r["t"]
        has_leader = (r["leader"] != "") & np.isfinite(gap)
        hit = has_leader & (gap <= 0) & (self._contact_t[h] == np.inf)
        if hit.any():
            hh, first = np.unique(h[hit], return_index=True)
            rows_hit = np.flatnonzero(hit)[first]
            self._contact_t[hh] = t[rows_hit]
            self._contact_with[hh] = r["leader"][rows_hit]
            self._contact_state[hh] = code[rows_hit]
            self._contact_closing[hh] = v[rows_hit] - vl[rows_hit]
        gap_ok = has_leader & (t < self._contact_t[h])
        closing = v - vl
        approaching = gap_ok & np.isfinite(closing) & (closing > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ttc = np.where(approaching, gap / np.where(approaching, closing, 1.0), np.inf)

        # the steps of this block and the warm-up's plan for them
        starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1]])
        tick = np.cumsum(np.r_[False, t[1:] != t[:-1]])
        engaged_code = np.array([s not in DISENGAGED for s in self._states] + [True])  # [-1] -> NO_STATE
        engaged = engaged_code[code]
        a = r["a"]
        with np.errstate(invalid="ignore"):
            quiet = engaged & (np.abs(a) < self.warm_up.accel_tol)
        plan = self._tracker.plan(t[starts], np.logical_and.reduceat(quiet, starts),
                                  np.logical_and.reduceat(engaged, starts))

        # per-host segments (stable sort: each host's rows stay in time order)
        order = np.argsort(h, kind="stable")
        cols = {"t": t, "state": code, "leader": r["leader"], "a": a, "jerk": r["jerk"], "v": v, "gap": gap,
                "gap_ok": gap_ok, "ttc": ttc, "approaching": approaching}

        def feed(stretch: _Stretch, reset: bool, from_tick: int) -> None:
            if reset:
                stretch.reset()
            sub = order[tick[order] >= from_tick] if from_tick > 0 else order
            if sub.size:
                stretch.update(Segments.of(h[sub]), {k: x[sub] for k, x in cols.items()})

        feed(self._main, plan.main_reset, plan.main_from)
        if plan.fallback:
            feed(self._fallback, plan.fb_reset, plan.fb_from)

    # -- output ------------------------------------------------------------- #

    def finish(self, collisions: Sequence[Mapping] = (), teleports: int = 0, overrides: int = 0,
               complete: bool = True, warnings: Iterable = (), sumo_warnings: Sequence[str] = ()) -> dict:
        """The JSON-safe summary of the variant (keys: :data:`VARIANT_KEYS`, per host :data:`HOST_KEYS`).

        ``collisions``: SUMO's reports, dicts with ``t`` (or ``time``), ``collider``, ``victim``,
        ...; ``warnings``: strings or dicts with a ``message`` (a string ``s`` becomes
        ``{"message": s}``); ``sumo_warnings``: SUMO's warning messages (cosim.sumo.sumolog), counted
        in ``sumo_warnings`` and appended to ``warnings`` as ``{"key": "sumo", "message": ...}``."""
        from .writer import json_safe  # lazily: writer imports pandas and pyarrow

        if not self._finished:
            if self._carry is not None:
                carry, self._carry = self._carry, None
                self._process(carry, final=True)
            self._tracker.finish()
            self._finished = True
        tr = self._tracker
        stretch = self._fallback if tr.uses_fallback else self._main
        coll = json_safe(list(collisions or ()))
        hosts = {self._ids[i]: self._host(i, stretch, coll) for i in range(len(self._ids))}
        order = sorted(hosts, key=lambda vid: (hosts[vid]["string_pos"] < 0, hosts[vid]["string_pos"]))
        return {
            "complete": bool(complete),
            "t_end": _num(self._done_t, self._t_dec),
            "warm_up": {"setting": self.warm_up.setting,
                        "s": _num(tr.t_end, self._t_dec),
                        "ended_by": tr.ended_by,
                        "rule": tr.explain(self._t_dec)},
            "collisions": {"count": len(coll), "list": coll},
            "teleports": int(teleports),
            "overrides": int(overrides),
            "warnings": _warnings(list(warnings or ()) + [{"key": "sumo", "message": m} for m in sumo_warnings]),
            "sumo_warnings": {"count": len(sumo_warnings), "first": list(sumo_warnings[:SUMO_FIRST])},
            "hosts": {vid: hosts[vid] for vid in order},
        }

    def _host(self, i: int, s: _Stretch, collisions: list) -> dict:
        vid = self._ids[i]
        sumo = not bool(self._has_state[i])
        td = self._t_dec
        why: dict[str, str] = {}
        out: dict = {
            "string_pos": int(self._pos[i]),
            "controller": str(self._controller[i]),
            "driven_by": "sumo" if sumo else "cosim",
            "rows": int(self._rows[i]),
        }
        at: dict = {}
        none_after = "no rows after the warm-up" if s.rows[i] == 0 else ""
        for e in EXTREMES:
            x = s.ext[e.key]
            val = x.value(i)
            out[e.key] = _num(val, e.decimals)
            if out[e.key] is None:
                at[e.key] = None
                why[e.key] = none_after or e.why_null
                continue
            at[e.key] = {"t": _num(float(x.t[i]), td), "state": self._state_name(int(x.state[i]))}
            if e.gap_metric:
                at[e.key]["leader"] = str(x.leader[i])
        out["rms_accel"] = _num(math.sqrt(s.sum_a2[i] / s.n_a[i]), RMS_DECIMALS) if s.n_a[i] else None
        if out["rms_accel"] is None:
            why["rms_accel"] = none_after or "no finite a after the warm-up"

        # the collision: bumper contact in the log, and/or SUMO's reports
        mine = sorted((c for c in collisions if isinstance(c, Mapping) and vid in (c.get("collider"), c.get("victim"))),
                      key=_report_time)
        sumo_t = _num(_report_time(mine[0]), td) if mine else None
        collision = None
        if np.isfinite(self._contact_t[i]):
            tc = _num(float(self._contact_t[i]), td)
            cs = self._state_name(int(self._contact_state[i]))
            leader = str(self._contact_with[i])
            for key in ("min_gap", "min_ttc"):
                out[key] = 0.0
                at[key] = {"t": tc, "state": cs, "leader": leader}
                why.pop(key, None)
            collision = {"t": tc, "with": leader, "contact": True,
                         "closing_speed": _num(float(self._contact_closing[i]), 4), "state": cs, "sumo_t": sumo_t}
        elif mine:
            c = mine[0]
            other = c.get("victim") if c.get("collider") == vid else c.get("collider")
            collision = {"t": sumo_t, "with": other, "contact": False, "closing_speed": None, "state": None,
                         "sumo_t": sumo_t}
        out["at"] = at
        out["collided"] = collision is not None
        out["collision"] = collision

        if sumo:
            out["time_in_state"] = None
            why["time_in_state"] = (f"SUMO drives this host ({out['controller'] or 'no cosim controller'}): "
                                    "it has no cosim controller states")
        else:
            counts = self._counts[i]
            known = [s_ for s_ in STATES if counts[self._state_code[s_]]]
            extra = sorted(s_ for s_ in self._states[len(STATES):] if counts[self._state_code[s_]])
            out["time_in_state"] = {s_: round(int(counts[self._state_code[s_]]) * self.dt_log, self._dt_dec)
                                    for s_ in known + extra}
        out["why_null"] = why
        return out

    def _state_name(self, code: int) -> str | None:
        return None if code == NO_STATE else self._states[code]

    # -- introspection (tests) ---------------------------------------------- #

    def footprint(self) -> int:
        """Bytes of numpy state held (grows with hosts, not with rows)."""
        arrays = [self._pos, self._controller, self._has_state, self._rows, self._counts, self._contact_t,
                  self._contact_with, self._contact_state, self._contact_closing]
        for s in (self._main, self._fallback):
            arrays += [s.sum_a2, s.n_a, s.rows]
            for x in s.ext.values():
                arrays += [x.key, x.t, x.state, x.leader]
        if self._carry is not None:
            arrays += list(self._carry.values())
        return int(sum(a.nbytes for a in arrays))


# --------------------------------------------------------------------------- #
# DataFrame adapters
# --------------------------------------------------------------------------- #


def _check_one_variant(df) -> None:
    if "variant" in df.columns:
        variants = df["variant"].dropna().unique()
        if len(variants) > 1:
            raise ValueError(f"expected one variant, got {sorted(map(str, variants))}")


def feed_frame(acc: SummaryAccumulator, df, chunk_rows: int = 20_000) -> SummaryAccumulator:
    """Feed a DataFrame of one variant to ``acc`` in chunks of ``chunk_rows`` rows, in time order."""
    _check_one_variant(df)
    if len(df) == 0:
        return acc
    cols = {c: df[c].to_numpy() for c in COLUMNS_USED if c in df.columns}
    if "variant" in df.columns:
        cols["variant"] = df["variant"].to_numpy()
    t = np.asarray(cols["t"], dtype=np.float64) if "t" in cols else None
    if t is not None and np.any(t[1:] < t[:-1]):
        order = np.argsort(t, kind="stable")
        cols = {k: v[order] for k, v in cols.items()}
    n = len(df)
    for i in range(0, n, max(1, int(chunk_rows))):
        acc.add({k: v[i:i + chunk_rows] for k, v in cols.items()})
    return acc


def variant_summary(df_variant, dt: float, collisions: Sequence[Mapping] = (), teleports: int = 0,
                    overrides: int = 0, *, step: float | None = None, warm_up: str | float | WarmUp = "auto",
                    complete: bool = True, warnings: Iterable = (), chunk_rows: int = 20_000) -> dict:
    """The summary of one variant from its whole log (a DataFrame with the columns of
    :mod:`cosim.layout`): :class:`SummaryAccumulator` fed in chunks, then finished.

    ``dt`` is ``dt_log`` (s).  Raises ``ValueError`` if ``df_variant`` holds more than one variant."""
    acc = SummaryAccumulator(dt, step, warm_up=warm_up)
    feed_frame(acc, df_variant, chunk_rows)
    return acc.finish(collisions, teleports, overrides, complete=complete, warnings=warnings)


def host_metrics(df, dt: float, *, step: float | None = None, warm_up: str | float | WarmUp = "auto") -> dict[str, dict]:
    """Per-host metrics of ONE variant of a log: ``variant_summary(...)["hosts"]``."""
    return variant_summary(df, dt, step=step, warm_up=warm_up)["hosts"]


# --------------------------------------------------------------------------- #
# docs/results.md, block "summary"
# --------------------------------------------------------------------------- #


def summary_markdown() -> str:
    """The summary section's key tables and warm-up rule, generated from the declarations above."""
    from . import warmup

    def row(k: Key) -> str:
        return f"| `{k.key}` | {k.unit} | {k.doc.replace('|', chr(92) + '|')} |"

    lines = ["Per variant, `variants.NAME`:", "", "| key | unit | meaning |", "|---|---|---|"]
    lines += [row(k) for k in VARIANT_KEYS]
    lines += ["", "Per host, `variants.NAME.hosts.ID`:", "", "| key | unit | meaning |", "|---|---|---|"]
    lines += [row(k) for k in HOST_KEYS]
    lines += ["", "Rounding: " + ", ".join(f"`{e.key}` {e.decimals}" for e in EXTREMES)
              + f", `rms_accel` {RMS_DECIMALS} decimals; times to the decimals of the controller step; "
              "durations to those of the log step.", "",
              "Warm-up (`warm_up.ended_by`: `settled` | `cap` | `log_end_engaged` | `log_end_never_engaged` | `no_rows` | "
              "`fixed`). The setting is `\"auto\"` (default) or a number of seconds (`0`: nothing skipped). "
              f"`\"auto\"` skips {warmup.WarmUp('auto').describe()}:", ""]
    doc = warmup.__doc__
    rule = doc[doc.index("1. A logged step"):doc.index("While the rule")].strip()
    lines += [ln.replace("``", "`") for ln in rule.splitlines()]
    return "\n".join(lines)
