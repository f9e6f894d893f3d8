"""The shared log assembly (cosim.logrows): chunks, the acceleration filled in a step later, log_every."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cosim.control.base import Actuation
from cosim.control.edacc import Decision
from cosim.hosts import HostStep
from cosim.layout import COLUMN_NAMES
from cosim.logrows import Collect, LogRows, Motion
from cosim.sensing import Labels, Others, Snapshot

DT = 0.1


class _Interrupting:
    """The other vehicles of a step whose speed limit cannot be read: a KeyboardInterrupt arrives
    in the middle of LogRows.record (after the hosts' columns and some of the others')."""

    def __init__(self, others):
        self._o = others

    def __getattr__(self, name):
        if name == "v_limit":
            raise KeyboardInterrupt
        return getattr(self._o, name)


def synthetic_run(chunk_rows: int, steps: int = 40, n: int = 3, seed: int = 1, codes: bool = True,
                  interrupt_at: int | None = None, same_others: bool = False,
                  others_first: bool = False, writer=None, logs: list | None = None) -> dict[str, np.ndarray] | None:
    """Hosts with random speeds; a varying set of other vehicles ("lead" always, "t1"/"t2" now and then;
    `same_others`: t1 at every step, never t2, so that every step has the same rows).
    `interrupt_at`: the step whose record is interrupted (the run stops there, as the bridge's does).
    `writer`: where the chunks go (a Collect by default); its columns, if it has any.  `logs` gets the
    LogRows."""
    rng = np.random.default_rng(seed)
    v_h = rng.uniform(10, 20, (steps + 1, n))
    v_o = {vid: rng.uniform(5, 25, steps + 1) for vid in ("lead", "t1", "t2")}
    present = {"lead": np.ones(steps + 1, bool), "t1": rng.random(steps + 1) < 0.6, "t2": rng.random(steps + 1) < 0.3}
    if same_others:
        present["t1"], present["t2"] = np.ones(steps + 1, bool), np.zeros(steps + 1, bool)
    writer = Collect() if writer is None else writer
    log = LogRows(writer, variant="syn", host_ids=[f"host{i}" for i in range(n)], string_pos=np.arange(n),
                  controllers=np.array(["edacc"] * (n - 1) + ["sumo-acc"], dtype=object), v_set=np.full(n, 20.0),
                  chunk_rows=chunk_rows, codes=codes, others_first=others_first)
    if logs is not None:
        logs.append(log)
    motion = Motion(n, DT)
    for k in range(steps + 1):
        tracked = motion.tracked
        v_tracked = np.array([v_o[v][k] if present[v][k] else np.nan for v in tracked])
        log.complete(*motion.advance(v_h[k], v_tracked))
        if k == steps:
            break
        ids = [v for v in ("lead", "t1", "t2") if present[v][k]]
        m = len(ids)
        f = np.full(m, 1.0)
        others = Others(vehicle=np.array(ids, dtype=object), role=np.array(["lead"] + ["traffic"] * (m - 1), dtype=object),
                        v=np.array([v_o[v][k] for v in ids]), x=f * k, edge=np.full(m, "e", dtype=object),
                        lane=np.zeros(m, np.int64), gap=f, leader=np.full(m, "", dtype=object), v_leader=f * np.nan,
                        v_limit=f * 30)
        z = np.zeros(n)
        snap = Snapshot(t=k * DT, v=v_h[k], gap=z + 20, leader=np.full(n, "lead", dtype=object), v_leader=z + 15,
                        v_limit=z + 30, next_limit=z + np.inf, next_limit_dist=z + np.inf, grade=z,
                        flat=z.astype(bool), set=~z.astype(bool), fault=z.astype(bool), x=z + k,
                        edge=np.full(n, "e", dtype=object), lane=np.zeros(n, np.int64), others=others)
        if k == interrupt_at:
            snap.others = _Interrupting(others)
            with pytest.raises(KeyboardInterrupt):
                log.record(snap, [(slice(0, n - 1), None), (slice(n - 1, n), None)], z.astype(bool))
            break
        motion.track(others)
        d = Decision(mode=np.full(n - 1, 3, np.int8), a_des=z[:-1] + k, engaged=np.ones(n - 1, bool),
                     v_ref=z[:-1], d_des=z[:-1] + 1, d_min=z[:-1] + 2, d_max=z[:-1] + 3)
        act = Actuation(z[:-1] + 0.5, z[:-1], z[:-1] + 100, np.full(n - 1, 2, np.int64), v_h[k + 1, :-1])
        log.record(snap, [(slice(0, n - 1), HostStep(d, act)), (slice(n - 1, n), None)], z.astype(bool))
    log.close()
    return writer.columns() if hasattr(writer, "columns") else None


def _same(one: dict, other: dict) -> None:
    assert set(one) == set(other) == set(COLUMN_NAMES)
    for c in COLUMN_NAMES:
        a, b = one[c], other[c]
        assert a.dtype == b.dtype and len(a) == len(b), c
        assert (np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f" else (a == b).all()), c


@pytest.mark.parametrize("codes", [True, False])
@pytest.mark.parametrize("others_first", [True, False])
@pytest.mark.parametrize("chunk_rows", [10**6, 50, 1])
def test_steps_with_the_same_rows_are_filled_as_a_grid_with_the_same_result(monkeypatch, codes, others_first,
                                                                            chunk_rows):
    """Where every step of a chunk has the same rows (the harness, a bridge run whose other vehicles
    stay), the columns fixed per host are written through a (steps, rows) view; the log is the one
    the general path (an index per row) gives."""
    import cosim.logrows as lr

    kw = dict(chunk_rows=chunk_rows, codes=codes, same_others=True, others_first=others_first)
    grid = synthetic_run(**kw)
    used = []
    real = lr._grid
    monkeypatch.setattr(lr, "_grid", lambda *a: used.append(real(*a)) or None)  # the general path only
    general = synthetic_run(**kw)
    assert any(g is not None for g in used)  # (so the first run did take the grid)
    _same(grid, general)
    assert set(grid["vehicle"][grid["role"] == "host"]) == {"host0", "host1", "host2"}


def test_the_grid_is_refused_where_the_steps_differ():
    import cosim.logrows as lr

    r0, h0 = np.array([0, 5, 10]), np.array([2, 7, 12])
    assert lr._grid(r0, h0, 15, 3) == (5, 2)
    assert lr._grid(r0, h0, 16, 3) is None  # a last step with another row
    assert lr._grid(np.array([0, 5, 11]), np.array([2, 7, 13]), 16, 3) is None
    assert lr._grid(r0, np.array([2, 7, 11]), 15, 3) is None  # the hosts elsewhere in one step
    assert lr._grid(r0, h0, 15, 4) is None  # more hosts than rows after the offset
    assert lr._grid(r0[:0], h0[:0], 0, 3) is None


def test_chunks_do_not_change_the_log():
    one = synthetic_run(chunk_rows=10**6)
    many = synthetic_run(chunk_rows=1)  # the smallest capacity: a flush every few steps
    assert set(one) == set(COLUMN_NAMES)
    for c in COLUMN_NAMES:
        a, b = one[c], many[c]
        assert a.dtype == b.dtype and len(a) == len(b), c
        assert (np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f" else (a == b).all()), c


class _Poisoning(Collect):
    """A writer that keeps a copy of each chunk and lets go of the arrays at once (`buffered_rows`
    is 0, as a LogWriter that has written them), then fills the buffers behind them with junk: a
    chunk that LogRows fills in a reused buffer must rewrite or prefill every cell of it."""

    buffered_rows = 0

    def __init__(self):
        super().__init__()
        self.buffers: set[int] = set()  # the buffers seen (by id): fewer than the chunks when reused

    def append(self, cols):
        super().append({k: np.array(v, copy=True) for k, v in cols.items()})
        for v in cols.values():
            a = v.codes if isinstance(v, Labels) else v
            base = a.base if a.base is not None else a
            self.buffers.add(id(base))
            base[...] = {"f": -7.25, "i": 1, "b": True}.get(base.dtype.kind, "junk")


@pytest.mark.parametrize("chunk_rows", [50, 7, 1])
@pytest.mark.parametrize("same_others", [True, False])
def test_reused_chunk_buffers_give_the_same_log(chunk_rows, same_others):
    """LogRows fills a chunk in a buffer the writer has let go of (cosim.logrows._reclaim) instead of
    fresh memory; the log is the one fresh buffers give, whatever the reused buffer held."""
    fresh = synthetic_run(chunk_rows=chunk_rows, same_others=same_others)
    w = _Poisoning()
    reused = synthetic_run(chunk_rows=chunk_rows, same_others=same_others, writer=w)
    assert len(w.chunks) >= 4 and len(w.buffers) < len(w.chunks) * len(COLUMN_NAMES) / 2  # (reused, so this can fail)
    _same(fresh, reused)
    # the harness's Collect keeps its chunks: never reused (a poisoned chunk would show in `fresh`)
    objects = synthetic_run(chunk_rows=chunk_rows, same_others=same_others, codes=False, writer=_Poisoning())
    _same(fresh, objects)


def test_a_step_larger_than_the_chunks_gets_a_larger_buffer():
    """A step with more rows than a chunk holds grows the capacity; the smaller buffers the writer
    let go of are not reused for it (nor after it)."""
    def snap(k, m):
        ids = np.array([f"t{i}" for i in range(m)], dtype=object)
        f = np.ones(m)
        others = Others(vehicle=ids, role=np.full(m, "traffic", dtype=object), v=f * k, x=f, edge=np.full(m, "e", dtype=object),
                        lane=np.zeros(m, np.int64), gap=f, leader=np.full(m, "", dtype=object), v_leader=f, v_limit=f)
        z = np.zeros(1)
        return Snapshot(t=k * DT, v=z + k, gap=z, leader=np.array(["t0"], dtype=object), v_leader=z, v_limit=z,
                        next_limit=z, next_limit_dist=z, grade=z, flat=z.astype(bool), set=z.astype(bool),
                        fault=z.astype(bool), x=z, edge=np.array(["e"], dtype=object), lane=np.zeros(1, np.int64),
                        others=others)

    w = _Poisoning()
    log = LogRows(w, variant="v", host_ids=["h"], string_pos=np.arange(1), controllers=np.array(["sumo-acc"], dtype=object),
                  v_set=np.ones(1), chunk_rows=1)
    cap = log.capacity
    sizes = [2] * (3 * cap) + [cap + 5] + [2] * (3 * cap)  # other vehicles per step: a crowd once
    for k, m in enumerate(sizes):
        log.record(snap(k, m), [(slice(0, 1), None)], np.zeros(1, bool))
    log.close()
    cols = w.columns()
    assert len(cols["t"]) == sum(sizes) + len(sizes) and log.capacity >= cap + 6
    per_step = np.unique(np.round(cols["t"] / DT).astype(int), return_counts=True)[1]
    assert per_step.tolist() == [m + 1 for m in sizes]
    assert (cols["v"][cols["role"] == "traffic"] == np.repeat(np.arange(len(sizes)), sizes)).all()


def test_a_scratch_part_log_of_reused_chunks_reads_back_as_the_log(tmp_path):
    """A scratch LogWriter whose row groups are no larger than a chunk (a long run's chunks against
    SCRATCH_ROWS_PER_GROUP: the bridge test below) writes each chunk at once, so each chunk's
    buffers come back to LogRows for the next; the part log read back is the log."""
    from cosim.results.writer import LogWriter, read_log

    fresh = synthetic_run(chunk_rows=9)
    w, logs = LogWriter(tmp_path, scratch=True, rows_per_group=9), []
    assert synthetic_run(chunk_rows=9, writer=w, logs=logs) is None
    w.close(complete=True)
    assert w.row_groups >= 4 and logs[0].reused == w.row_groups - 1  # (all but the first chunk)
    df = read_log(tmp_path)
    assert len(df) == len(fresh["t"])
    for c in COLUMN_NAMES:
        a, b = fresh[c], df[c].to_numpy()
        assert (np.array_equal(a, b.astype(a.dtype), equal_nan=True) if a.dtype.kind == "f" else (a == b).all()), c


@pytest.mark.parametrize("chunk_rows", [10**6, 40, 1])
def test_a_step_interrupted_while_recorded_leaves_no_row(chunk_rows):
    # Ctrl-C in the middle of LogRows.record: the rows of that step are not handed to the writer
    # (their unwritten columns would hold whatever the buffer's memory held: once an int32-range error
    # in the writer, from a small chunk's recycled memory); the steps before are whole
    whole = synthetic_run(chunk_rows=10**6)
    cut = synthetic_run(chunk_rows=chunk_rows, interrupt_at=17)
    rows = int(np.count_nonzero(whole["t"] < 17 * DT - 1e-9))
    assert len(cut["t"]) == rows and cut["t"].max() == pytest.approx(16 * DT)
    for c in COLUMN_NAMES:  # (step 16's a and jerk were completed at step 17, before its record)
        a, b = whole[c][:rows], cut[c]
        assert (np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f" else (a == b).all()), c


def test_string_columns_as_codes_or_objects_give_the_same_log():
    """codes=True (int32 codes handed on as Labels, the SUMO bridge) and codes=False (object arrays, the
    harness) are two ways to the same columns."""
    coded, objects = synthetic_run(chunk_rows=7), synthetic_run(chunk_rows=7, codes=False)
    for c in COLUMN_NAMES:
        a, b = coded[c], objects[c]
        assert a.dtype == b.dtype and len(a) == len(b), c
        assert (np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f" else (a == b).all()), c
    assert set(objects["state"]) == {"", "Trail"} and set(objects["role"]) == {"host", "lead", "traffic"}


def test_acceleration_and_jerk_by_vehicle():
    df = pd.DataFrame(synthetic_run(chunk_rows=1))
    for vid, g in df.groupby("vehicle"):
        t = np.round(g.t.to_numpy() / DT).astype(int)
        v, a, j = g.v.to_numpy(), g.a.to_numpy(), g.jerk.to_numpy()
        consecutive = np.diff(t) == 1
        # a(t) = (v(t+dt) - v(t)) / dt wherever the next step's row exists
        np.testing.assert_allclose(a[:-1][consecutive], np.diff(v)[consecutive] / DT, rtol=1e-12)
        # jerk from the previous step's a; NaN where the vehicle was not there the step before
        jj = j[1:][consecutive]
        np.testing.assert_allclose(jj, (a[1:] - a[:-1])[consecutive] / DT, rtol=1e-12)
        first = np.concatenate([[True], ~consecutive])
        assert np.isnan(j[first]).all(), vid
    last = df[df.t == df.t.max()]  # the last logged step: a from the speeds after it
    assert last.a.notna().all() and len(last) >= 4


def test_host_only_columns_by_group():
    df = pd.DataFrame(synthetic_run(chunk_rows=1))
    h = df[df.role == "host"]
    driven, sumo = h[h.controller == "edacc"], h[h.controller == "sumo-acc"]
    assert (driven.state == "Trail").all() and (driven.gear == 2).all() and (driven.throttle == 0.5).all()
    assert (sumo.state == "").all() and (sumo.gear == -1).all() and sumo[["a_des", "throttle", "d_des"]].isna().all().all()
    o = df[df.role != "host"]
    assert (o.string_pos == -1).all() and (o.controller == "").all() and o.v_set.isna().all() and (o.gear == -1).all()
    assert not o.override.any() and (df.variant == "syn").all()


@pytest.mark.sumo
def test_log_every_gives_the_same_rows_as_full_logging(tmp_path):
    """Rows are only built on logged steps; their values (a and jerk too) equal those of full logging."""
    from cosim.runner import run_variant_to_parquet
    from cosim.scenario.model import load

    text = """
[scenario]
name = "every"
duration = 30.0
log_every = {every}
[hosts]
count = 2
speed = 15.0
set_speed = 20.0
[lead]
speed = 15.0
gap = 30.0
[[lead.profile]]
at = 5.0
speed = 9.0
accel = 2.0
[[cut_in]]
at = 10.0
speed = 12.0
gap = 20.0
leave_at = 20.0
[variants.v]
controller = "edacc"
"""
    logs = {}
    for every in (1, 4):
        d = tmp_path / f"e{every}"
        d.mkdir()
        (d / "s.toml").write_text(text.format(every=every))
        res = run_variant_to_parquet(load(d / "s.toml"), "v", str(d / "part"))
        assert res["complete"], res
        logs[every] = pd.read_parquet(d / "part" / "log.parquet")
    full, sub = logs[1], logs[4]
    k = np.round(full.t.to_numpy() / 0.1).astype(int)
    expect = full[k % 4 == 0].reset_index(drop=True)
    assert set(sub.role) == {"host", "lead", "cut_in"} and len(sub) == len(expect)
    pd.testing.assert_frame_equal(sub, expect)


@pytest.mark.sumo
def test_a_long_bridge_run_reuses_its_chunks_through_the_runners_tee(tmp_path, monkeypatch):
    """A worker's writer (the runner's tee over a scratch LogWriter, behind DropArrived) lets
    LogRows reuse its chunks; the part log is the one fresh buffers give."""
    import cosim.logrows as lr
    from cosim.runner import run_variant_to_parquet
    from cosim.scenario.model import load

    (tmp_path / "s.toml").write_text("""
[scenario]
name = "reuse"
duration = 400.0
log_every = 1
[hosts]
count = 40
speed = 15.0
set_speed = 15.0
gap = 30.0
[lead]
speed = 15.0
gap = 30.0
[variants.v]
controller = "sumo-acc"
""")
    made = []
    init = lr.LogRows.__init__

    def keep(self, *a, **kw):
        init(self, *a, **kw)
        made.append(self)

    monkeypatch.setattr(lr.LogRows, "__init__", keep)
    sc = load(tmp_path / "s.toml")
    res = run_variant_to_parquet(sc, "v", str(tmp_path / "reused"))
    assert res["complete"], res
    assert made[-1].reused >= 1  # 4,000 steps of 41 rows: three chunks, the third in the first one's buffers
    monkeypatch.setattr(lr.LogRows, "_reclaim", lambda self: None)  # fresh buffers only
    assert run_variant_to_parquet(sc, "v", str(tmp_path / "fresh"))["complete"]
    assert made[-1].reused == 0
    reused, fresh = (pd.read_parquet(tmp_path / d / "log.parquet") for d in ("reused", "fresh"))
    assert len(reused) == 4000 * 41  # (t = 0 .. 399.9 s)
    pd.testing.assert_frame_equal(reused, fresh)


def test_a_ctrl_c_while_the_last_chunk_is_written_loses_no_row(monkeypatch):
    """Ctrl-C while a full chunk waits for the one in flight (the bridge's background writer): the
    rows of both reach the writer when the log is closed."""
    import threading
    from concurrent.futures import Future

    gate = threading.Event()

    class Slow(Collect):
        def append(self, cols):
            gate.wait(10)
            super().append(cols)

    w = Slow()
    n = 2
    log = LogRows(w, variant="v", host_ids=["h0", "h1"], string_pos=np.arange(n),
                  controllers=np.array(["sumo-acc"] * n, dtype=object), v_set=np.ones(n), chunk_rows=1,
                  background=True)
    z = np.zeros(n)

    def snap(k):
        return Snapshot(t=k * DT, v=z + k, gap=z, leader=np.array(["", ""], dtype=object), v_leader=z, v_limit=z,
                        next_limit=z, next_limit_dist=z, grade=z, flat=z.astype(bool), set=z.astype(bool),
                        fault=z.astype(bool), x=z + k, edge=np.array(["e", "e"], dtype=object),
                        lane=np.zeros(n, np.int64), others=None)

    steps_per_chunk = log.capacity // n
    k = 0
    for _ in range(steps_per_chunk + 1):  # the first chunk goes to the writer, which holds it at the gate
        log.record(snap(k), [(slice(0, n), None)], z.astype(bool))
        k += 1
    assert log._inflight is not None
    real = Future.result
    hits = []

    def interrupted(self, timeout=None):  # Ctrl-C in the wait, while the writer still holds the gate
        if not hits:
            hits.append(1)
            raise KeyboardInterrupt
        return real(self, timeout)

    monkeypatch.setattr(Future, "result", interrupted)
    with pytest.raises(KeyboardInterrupt):
        for _ in range(steps_per_chunk + 1):  # the second chunk fills, and its flush waits
            log.record(snap(k), [(slice(0, n), None)], z.astype(bool))
            k += 1
    recorded = k  # steps 0 .. k - 1; step k, whose record was interrupted, logged nothing
    gate.set()
    log.close()
    t = w.columns()["t"]
    assert hits and len(t) == recorded * n
    assert np.array_equal(np.unique(np.round(t / DT).astype(int)), np.arange(recorded))
