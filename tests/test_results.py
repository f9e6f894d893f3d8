"""Tests of cosim.results: LogWriter / read_log (the summary: tests/test_summary.py; the figures: tests/test_plots.py)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim import layout
from cosim.results import writer
from cosim.results.writer import (
    LogWriter,
    read_log,
    write_json_atomic,
    write_text_atomic,
)

DT = 0.1
EXPECTED_DTYPES = {layout.STR: "str", layout.INT: "int32", layout.FLOAT: "float64", layout.BOOL: "bool"}


# --------------------------------------------------------------------------- #
# synthetic logs
# --------------------------------------------------------------------------- #


def empty_columns(n: int) -> dict[str, np.ndarray]:
    """n rows, every column at its missing value."""
    out: dict[str, np.ndarray] = {}
    for c in layout.COLUMNS:
        if c.kind == layout.STR:
            out[c.name] = np.full(n, "", dtype=object)
        elif c.kind == layout.INT:
            out[c.name] = np.full(n, -1, dtype=np.int32)
        elif c.kind == layout.FLOAT:
            out[c.name] = np.full(n, np.nan)
        else:
            out[c.name] = np.zeros(n, dtype=bool)
    return out


def vehicle_block(variant: str, vid: str, role: str, t: np.ndarray, v: np.ndarray, *, pos: int = -1,
                  gap=None, leader: str = "", v_leader=None, state=None) -> dict[str, np.ndarray]:
    n = len(t)
    c = empty_columns(n)
    c["variant"][:] = variant
    c["t"] = t.astype(float)
    c["vehicle"][:] = vid
    c["role"][:] = role
    c["string_pos"][:] = pos
    c["edge"][:] = "E0"
    c["lane"][:] = 0
    c["v"] = v.astype(float)
    a = np.append(np.diff(v) / DT, np.nan)  # mean accel over [t, t+dt]
    c["a"] = a
    c["jerk"] = np.concatenate(([np.nan], np.diff(a) / DT))
    c["x"] = np.concatenate(([0.0], np.cumsum(v[:-1] * DT)))
    c["v_limit"][:] = 100 / 3.6
    if gap is not None:
        c["gap"] = np.asarray(gap, float)
        c["leader"][:] = leader
        c["v_leader"] = np.asarray(v_leader, float)
    if role == "host":
        c["controller"][:] = "edacc"
        c["state"][:] = state if state is not None else "Cruise"
        c["a_des"] = a
        c["throttle"][:] = 0.2
        c["brake_torque"][:] = 0.0
        c["engine_speed"][:] = 200.0
        c["gear"][:] = 4
        c["v_set"][:] = 90 / 3.6
        c["d_des"] = 2.0 + 1.5 * c["v"]
        c["d_min"] = 1.0 + 0.5 * c["v"]
        c["d_max"] = 3.0 + 2.5 * c["v"]
        c["override"] = np.arange(n) % 17 == 0
    return c


def concat(blocks: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([b[k] for b in blocks]) for k in layout.COLUMN_NAMES}


def synthetic_log(variants=("base", "cut_in"), n: int = 300) -> dict[str, np.ndarray]:
    """A lead braking from 25 to 15 m/s and back, two hosts following it."""
    blocks = []
    t = np.arange(n) * DT
    for k, variant in enumerate(variants):
        v_lead = 25.0 - 10.0 * np.clip((t - 8) / 6, 0, 1) + 10.0 * np.clip((t - 20) / 6, 0, 1)
        x_lead = 60.0 + np.concatenate(([0.0], np.cumsum(v_lead[:-1] * DT)))
        blocks.append(vehicle_block(variant, "lead", "lead", t, v_lead))
        x_prev, v_prev, prev = x_lead, v_lead, "lead"
        for pos in range(2):
            v = np.convolve(np.pad(v_prev, (15, 0), mode="edge"), np.ones(16) / 16, mode="valid")
            x = x_prev[0] - 30.0 + np.concatenate(([0.0], np.cumsum(v[:-1] * DT)))
            gap = x_prev - x - 4.5
            state = np.where(v_prev < v - 0.3, "Brake", np.where(t < 2, "Cruise", "Trail")).astype(object)
            if k == 1 and pos == 0:
                state[(t > 12) & (t < 14)] = "Speed_Limit"
            blocks.append(vehicle_block(variant, f"host_{pos}", "host", t, v, pos=pos, gap=gap, leader=prev,
                                        v_leader=v_prev, state=state))
            x_prev, v_prev, prev = x, v, f"host_{pos}"
        if k == 1:
            m = (t > 10) & (t < 15)
            cut = vehicle_block(variant, "cutter", "cut_in", t[m], v_lead[m] - 2)
            blocks.append(cut)
            host0 = blocks[-3]
            host0["leader"][m] = "cutter"
            host0["v_leader"][m] = v_lead[m] - 2
            host0["gap"][m] = 12.0
    return concat(blocks)


def batches(cols: dict[str, np.ndarray], size: int):
    n = len(cols["t"])
    for i in range(0, n, size):
        yield {k: v[i:i + size] for k, v in cols.items()}


def assert_frame_matches(df: pd.DataFrame, cols: dict[str, np.ndarray]) -> None:
    assert list(df.columns) == list(layout.COLUMN_NAMES)
    for c in layout.COLUMNS:
        assert str(df[c.name].dtype) == EXPECTED_DTYPES[c.kind], c.name
        got = df[c.name].to_numpy()
        want = cols[c.name]
        if c.kind == layout.FLOAT:
            np.testing.assert_array_equal(got, want.astype(float), err_msg=c.name)  # NaN == NaN here
        else:
            assert list(got) == list(want), c.name


# --------------------------------------------------------------------------- #
# LogWriter / read_log
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("formats", [("parquet",), ("csv",), ("parquet", "csv")])
def test_round_trip(tmp_path, formats):
    cols = synthetic_log()
    # awkward strings and floats survive the CSV too
    cols["vehicle"][3] = 'veh,"quoted",1'
    cols["edge"][4] = "nan"
    cols["edge"][5] = "NA"
    cols["x"][6] = -0.0
    cols["x"][7] = 1 / 3
    cols["x"][8] = np.inf
    cols["x"][9] = 1e-300
    with LogWriter(tmp_path, formats=formats, rows_per_group=250) as w:
        for b in batches(cols, 97):
            w.append(b)
    assert w.paths == [tmp_path / writer.final_name(f) for f in formats]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(writer.final_name(f) for f in formats)
    for p in w.paths:
        df = read_log(p)
        assert_frame_matches(df, cols)
    df = read_log(tmp_path)  # parquet preferred when both exist
    assert_frame_matches(df, cols)
    assert df.attrs["complete"] is (True if "parquet" in formats else None)


def test_parquet_row_groups(tmp_path):
    import pyarrow.parquet as pq

    cols = synthetic_log(n=100)  # 2 variants * 3 vehicles + cutter = 649 rows
    n = len(cols["t"])
    with LogWriter(tmp_path, rows_per_group=200) as w:
        for b in batches(cols, 50):
            w.append(b)
    md = pq.ParquetFile(tmp_path / "log.parquet").metadata
    assert md.num_rows == n
    sizes = [md.row_group(i).num_rows for i in range(md.num_row_groups)]
    assert sizes[:-1] == [200] * (len(sizes) - 1) and sum(sizes) == n
    assert md.metadata[b"cosim.complete"] == b"true"


def test_empty_log_has_schema(tmp_path):
    with LogWriter(tmp_path, formats=("parquet", "csv")) as w:
        pass
    for p in w.paths:
        df = read_log(p)
        assert len(df) == 0
        assert list(df.columns) == list(layout.COLUMN_NAMES)
        assert {c: str(df[c].dtype) for c in df} == {c.name: EXPECTED_DTYPES[c.kind] for c in layout.COLUMNS}


def test_missing_values_filled(tmp_path):
    cols = synthetic_log(variants=("v",), n=10)
    n = len(cols["t"])
    # None for the host-only fields, as a caller might pass for non-hosts
    cols["controller"] = [None] * n
    cols["gear"] = [None] * (n - 1) + [3]
    cols["a_des"] = [None] * n
    cols["override"] = [None] * n
    cols["string_pos"] = np.full(n, np.nan)
    with LogWriter(tmp_path, formats=("parquet", "csv")) as w:
        w.append(cols)
    for p in w.paths:
        df = read_log(p)
        assert (df["controller"] == "").all()
        assert list(df["gear"]) == [-1] * (n - 1) + [3]
        assert df["a_des"].isna().all()
        assert not df["override"].any()
        assert (df["string_pos"] == -1).all()


def test_append_validation(tmp_path):
    good = synthetic_log(variants=("v",), n=5)
    with LogWriter(tmp_path) as w:
        with pytest.raises(ValueError, match="'bogus'"):
            w.append({**good, "bogus": good["t"]})
        bad = dict(good)
        del bad["gap"]
        with pytest.raises(ValueError, match="'gap'"):
            w.append(bad)
        with pytest.raises(ValueError, match="'v'"):
            w.append({**good, "v": good["v"][:-1]})
        with pytest.raises(ValueError, match="'lane'"):
            w.append({**good, "lane": good["v"] + 0.5})
        with pytest.raises(ValueError, match="'vehicle'"):
            w.append({**good, "vehicle": np.arange(len(good["t"]))})
        with pytest.raises(ValueError, match="'gear'"):
            w.append({**good, "gear": np.full(len(good["t"]), 2**40)})
        assert w.rows == 0  # nothing of a rejected batch is kept
        w.append(good)
    assert len(read_log(tmp_path)) == len(good["t"])
    with pytest.raises(RuntimeError):
        w.append(good)
    assert w.close(complete=True) == w.paths  # idempotent


def test_invalid_arguments(tmp_path):
    with pytest.raises(ValueError, match="xlsx"):
        LogWriter(tmp_path, formats=("xlsx",))
    with pytest.raises(ValueError):
        LogWriter(tmp_path, formats=())
    with pytest.raises(ValueError):
        LogWriter(tmp_path, rows_per_group=0)
    with pytest.raises(FileNotFoundError):
        read_log(tmp_path / "nothing")
    with pytest.raises(FileNotFoundError):
        read_log(tmp_path)


def test_flat_memory(tmp_path):
    """2 million rows in batches: the buffer never exceeds rows_per_group + one batch."""
    rows_per_group, batch = 100_000, 20_000
    total = 2_000_000
    b = synthetic_log(variants=("v",), n=batch // 3 + 1)
    b = {k: v[:batch] for k, v in b.items()}
    assert len(b["t"]) == batch

    w = LogWriter(tmp_path, rows_per_group=rows_per_group)
    at_flush: list[int] = []
    flush = w.flush

    def spy():
        at_flush.append(w.buffered_rows)
        flush()

    w.flush = spy  # instance attribute shadows the method
    peak = 0
    with w:
        for _ in range(total // batch):
            w.append(b)
            peak = max(peak, w.buffered_rows)
            assert w.rows_written + w.buffered_rows == w.rows
    assert max(at_flush) <= rows_per_group + batch
    assert peak < rows_per_group
    assert w.rows_written == total
    assert w.row_groups == total // rows_per_group
    import pyarrow.parquet as pq

    assert pq.ParquetFile(tmp_path / "log.parquet").metadata.num_rows == total
    # its speed (2M rows in < 5 s) is measured by benchmarks/bench_writer.py, not asserted here


@settings(max_examples=25, deadline=None, database=None)
@given(sizes=st.lists(st.integers(0, 40), min_size=0, max_size=12), rows_per_group=st.integers(1, 60))
def test_batching_property(sizes, rows_per_group):
    n = sum(sizes)
    cols = synthetic_log(variants=("v",), n=max(n, 1))
    cols = {k: v[:n] for k, v in cols.items()}
    cols["t"] = np.arange(n, dtype=float)  # row identity
    with tempfile.TemporaryDirectory() as d:
        with LogWriter(Path(d), formats=("parquet", "csv"), rows_per_group=rows_per_group) as w:
            i = 0
            for s in sizes:
                w.append({k: v[i:i + s] for k, v in cols.items()})
                i += s
                assert w.buffered_rows < rows_per_group
        for p in w.paths:
            df = read_log(p)
            np.testing.assert_array_equal(df["t"].to_numpy(), cols["t"])


def test_interrupted_write_leaves_readable_log(tmp_path):
    cols = synthetic_log(variants=("v",), n=200)
    appended = 0
    with pytest.raises(KeyboardInterrupt):
        with LogWriter(tmp_path, formats=("parquet", "csv"), rows_per_group=100) as w:
            for i, b in enumerate(batches(cols, 64)):
                if i == 5:
                    raise KeyboardInterrupt
                w.append(b)
                appended += len(b["t"])
    assert w.closed
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())
    df = read_log(tmp_path)
    assert len(df) == appended == 5 * 64  # buffered rows are flushed too
    assert df.attrs["complete"] is False
    assert_frame_matches(df, {k: v[:appended] for k, v in cols.items()})
    assert len(read_log(tmp_path / "log.csv")) == appended


def test_previous_log_visible_until_close(tmp_path):
    cols = synthetic_log(variants=("v",), n=20)
    with LogWriter(tmp_path) as w:
        w.append(cols)
    n_old = len(read_log(tmp_path))
    with LogWriter(tmp_path, rows_per_group=10) as w:
        w.append(cols)
        w.append(cols)
        assert (tmp_path / ".log.parquet.tmp").exists()
        assert len(read_log(tmp_path)) == n_old  # readers see the old, complete file
    assert len(read_log(tmp_path)) == 2 * n_old


def test_json_and_text_atomic(tmp_path):
    p = tmp_path / "sub" / "summary.json"
    obj = {"a": np.float64(1.5), "b": np.int64(3), "c": [np.inf, -np.inf, np.nan, 2.0], "d": np.arange(3),
           "e": (True, None, "x"), "f": {1: np.bool_(True)}, "g": Path("x/y")}
    write_json_atomic(p, obj)
    assert json.loads(p.read_text()) == {"a": 1.5, "b": 3, "c": [None, None, None, 2.0], "d": [0, 1, 2],
                                         "e": [True, None, "x"], "f": {"1": True}, "g": "x/y"}
    write_json_atomic(p, {"new": 1})
    assert json.loads(p.read_text()) == {"new": 1}
    assert os.listdir(p.parent) == ["summary.json"]  # no tmp files left behind

    class Unserialisable:
        pass

    with pytest.raises(TypeError):
        write_json_atomic(p, {"x": Unserialisable()})
    assert json.loads(p.read_text()) == {"new": 1}  # old content intact
    assert os.listdir(p.parent) == ["summary.json"]

    q = tmp_path / "notes.md"
    write_text_atomic(q, "héllo\n")
    assert q.read_text(encoding="utf-8") == "héllo\n"


# ------------------------------------------------------------- conversion without pa.array (no pandas)

_FAST_CASES = [
    ("str", np.array(["a", "", "ü", None, float("nan"), "a", np.str_("b"), "host12"], dtype=object)),
    ("str", np.array([], dtype=object)),
    ("float", np.array([1.0, np.nan, -0.0, np.inf, 1e-300])),
    ("int", np.array([1, -1, 5, 2**31 - 1, -(2**31)], dtype=np.int64)),
    ("int", np.array([3], dtype=np.int32)),
    ("bool", np.array([True, False, True, True, False, False, True, True, True, False])),
    ("bool", np.zeros(0, dtype=bool)),
]


@pytest.mark.parametrize("kind, values", _FAST_CASES)
def test_buffer_conversion_equals_pa_array(kind, values, monkeypatch):
    fast = writer._from_numpy(kind, values)
    assert fast is not None
    monkeypatch.setattr(writer, "_from_numpy", lambda k, a: None)
    general = writer._to_arrow("x", kind, values)
    assert fast.type == general.type and fast.null_count == 0 and len(fast) == len(general)
    if kind == "float":  # NaN != NaN for Array.equals: compare the bits
        assert fast.to_numpy().tobytes() == general.to_numpy().tobytes()
    else:
        assert fast.equals(general)


def test_buffer_conversion_leaves_other_inputs_to_the_general_path():
    assert writer._from_numpy("str", np.array(["a", 3], dtype=object)) is None  # the general path raises
    assert writer._from_numpy("int", np.array([2**40])) is None  # out of the int32 range: it raises
    assert writer._from_numpy("str", np.full(writer.SMALL_BATCH, "a", dtype=object)) is None  # long: pa.array


def test_writing_a_short_log_does_not_import_pandas(tmp_path):
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from cosim import layout\n"
        "from cosim.results.writer import LogWriter\n"
        "kinds = {'float': np.float64, 'int': np.int64, 'bool': np.bool_, 'str': object}\n"
        "cols = {c.name: np.zeros(5, dtype=kinds[c.kind]) if c.kind != 'str' else np.full(5, 'x', dtype=object)\n"
        "        for c in layout.COLUMNS}\n"
        f"w = LogWriter(__import__('pathlib').Path({str(tmp_path)!r}), formats=('parquet',))\n"
        "w.append(cols); w.close(complete=True)\n"
        "print('pandas' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert out.stdout.strip() == "False"
    assert len(read_log(tmp_path)) == 5


# ------------------------------------------- no pyarrow.compute (about 40 ms to import) on a run's path

@settings(max_examples=60, deadline=None)
@given(words=st.lists(st.text(max_size=6), min_size=1, max_size=8, unique=True),
       picks=st.lists(st.integers(0, 7), max_size=40))
def test_taken_strings_equal_the_dictionary_cast(words, picks):
    """writer._take builds dictionary[codes] with arrow's take kernel (without importing
    pyarrow.compute); the dictionary cast it replaces is the reference."""
    import pyarrow as pa

    dictionary = writer._string_array(words)
    if dictionary is None:  # a lone surrogate: the general path takes it
        return
    codes = np.array([p % len(words) for p in picks], dtype=np.int32)
    got = writer._take(codes, dictionary)
    want = pa.DictionaryArray.from_arrays(pa.array(codes, pa.int32()), dictionary).cast(pa.string())
    assert got.type == pa.string() and got.equals(want)
    assert got.to_pylist() == [words[c] for c in codes]


def test_arrow_readers_without_casts_equal_the_cast_ones():
    """arrow_numpy.numeric (int32), flags (bool, a sliced column: combine_chunks copies it, so the
    readers' offset arithmetic is a guard for a pyarrow that would not) and labels (a chunked
    dictionary column whose chunks have different dictionaries and unused words) against pyarrow's own."""
    import pyarrow as pa

    from cosim.results import arrow_numpy

    ints = pa.chunked_array([pa.array([3, -1, 7], pa.int32()), pa.array([2**31 - 1, 0], pa.int32())])
    bools = pa.array([True, False, True, True, False, False, True, True, True, False, True], pa.bool_()).slice(3)
    d1 = pa.DictionaryArray.from_arrays(pa.array([2, 0, 2], pa.int32()), pa.array(["x", "unused", "b"]))
    d2 = pa.DictionaryArray.from_arrays(pa.array([0, 1, 0, 2], pa.int32()), pa.array(["c", "b", "x"]))
    assert arrow_numpy.numeric(pa.table({"i": ints}), "i").tolist() == [3, -1, 7, 2**31 - 1, 0]
    assert arrow_numpy.numeric(pa.table({"i": ints}), "i").dtype == np.int64
    assert arrow_numpy.flags(pa.table({"f": pa.chunked_array([bools])}), "f").tolist() == bools.to_pylist()
    codes, words = arrow_numpy.labels(pa.table({"s": pa.chunked_array([d1, d2])}), "s")
    assert words == ["b", "x", "c"]  # first appearance, "unused" left out
    assert [words[c] for c in codes] == ["b", "x", "b", "c", "b", "c", "x"]
    plain = pa.table({"s": pa.array(["b", "x", "b", "c", "b", "c", "x"])})  # the encoded path agrees
    assert arrow_numpy.labels(plain, "s")[1] == words and arrow_numpy.labels(plain, "s")[0].tolist() == codes.tolist()


RUN_WATCHING_COMPUTE = """
import os, sys
marker = sys.argv[1]
class Watch:  # inherited by the forked workers: any process that imports pyarrow.compute says so
    def find_spec(self, name, path=None, target=None):
        if name == "pyarrow.compute":
            open(marker, "a").write(str(os.getpid()) + "\\n")
        return None
sys.meta_path.insert(0, Watch())
from cosim.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.sumo
def test_a_run_does_not_import_pyarrow_compute(tmp_path):
    """A two-variant run of a three-host string (part logs, host warnings, string metrics, events,
    the merge) never imports pyarrow.compute, in the parent or in a worker."""
    import subprocess
    import sys

    toml = tmp_path / "s.toml"
    toml.write_text('[scenario]\nname = "nocompute"\nnetwork = "motorway"\nduration = 3.0\n'
                    '[hosts]\ncount = 3\nspeed_kmh = 60\nset_speed_kmh = 60\n[lead]\nspeed_kmh = 60\ngap = 30.0\n'
                    '[variants.acc]\ncontroller = "acc"\n[variants.edacc]\ncontroller = "edacc"\n')
    marker = tmp_path / "imported"
    out = subprocess.run([sys.executable, "-c", RUN_WATCHING_COMPUTE, str(marker), "run", str(toml), "--no-plot",
                          "--quiet", "--out", str(tmp_path / "out")], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "out" / "log.parquet").is_file() and (tmp_path / "out" / "events.parquet").is_file()
    assert not marker.exists(), f"pyarrow.compute imported by {marker.read_text().split()}"


def test_taken_strings_without_the_private_compute_module(monkeypatch):
    """writer._take falls back to pyarrow.compute's public call_function when pyarrow moves its
    private module: the same arrays."""
    import sys

    dictionary = writer._string_array(["lead", "host", "", "cut_in0"])
    codes = np.array([1, 1, 0, 2, 3, 1], dtype=np.int32)
    want = writer._take(codes, dictionary)
    monkeypatch.setitem(sys.modules, "pyarrow._compute", None)  # an import of it now fails
    with pytest.raises(ImportError):
        import pyarrow._compute  # noqa: F401
    got = writer._take(codes, dictionary)
    assert got.equals(want) and got.to_pylist() == ["host", "host", "lead", "", "cut_in0", "host"]
