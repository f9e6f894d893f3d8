"""The worker's pandas-free reading of a part log for the string metrics (cosim.results.string_summary)
gives exactly the StringArrays of the DataFrame adapter (cosim.analysis.string_stability.string_arrays)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from cosim.analysis.string_stability import StringArrays, string_arrays, string_metrics
from cosim.results import string_summary

DATA = Path(__file__).parent / "data"


def _same(a: StringArrays, b: StringArrays) -> None:
    assert a.vehicles == b.vehicles and a.has_lead == b.has_lead
    assert a.dt == b.dt or (np.isnan(a.dt) and np.isnan(b.dt))
    for name in ("t", "v", "a", "x", "gap", "d_des"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), name


def _parts(tmp_path) -> list[Path]:
    """One part log per variant of the stored Fig. 4/5 references, and a shuffled, thinned one."""
    out = []
    for ref in sorted(DATA.glob("reference_fig*.parquet")):
        table = pq.read_table(ref)
        if "string_pos" not in table.column_names:  # the stored references keep the compared columns only
            pos = pc.if_else(pc.equal(table.column("role"), "host"), 0, -1).cast(pa.int32())
            table = table.append_column("string_pos", pos)
        if "leader" not in table.column_names:
            table = table.append_column("leader", pc.if_else(pc.equal(table.column("role"), "host"), "lead", ""))
        for v in pc.unique(table.column("variant")).to_pylist():
            part = table.filter(pc.equal(table.column("variant"), v))
            p = tmp_path / f"{ref.stem}_{v}.parquet"
            pq.write_table(part, p)
            out.append(p)
            rng = np.random.default_rng(len(out))
            keep = np.sort(rng.permutation(part.num_rows)[: part.num_rows // 2])
            p2 = tmp_path / f"{ref.stem}_{v}_thin.parquet"
            pq.write_table(part.take(pa.array(rng.permutation(keep))), p2)
            out.append(p2)
    return out


def test_arrow_reading_equals_the_dataframe_adapter(tmp_path):
    parts = _parts(tmp_path)
    assert len(parts) >= 4
    for p in parts:
        got = string_summary._read(p)
        df = pq.read_table(p, columns=[c for c in string_summary.COLUMNS]).to_pandas()
        ref = string_arrays(df)
        assert got is not None
        s, t_end = got
        _same(s, ref)
        assert t_end == df["t"].max()
        assert string_metrics(s, t_from=5.0) == string_metrics(df, t_from=5.0)


def test_several_leads_pick_the_one_followed_most(tmp_path):
    """Two vehicles with role lead: the one the first member follows most often (as pandas' mode)."""
    n = 6
    t = np.repeat(np.arange(n) * 0.1, 3)
    vehicle = ["leadA", "leadB", "host0"] * n
    leader = ["", "", "leadB"] * 2 + ["", "", "leadA"] * 4
    cols = {"variant": ["v"] * 3 * n, "t": t, "vehicle": vehicle, "role": ["lead", "lead", "host"] * n,
            "string_pos": np.tile([-1, -1, 0], n).astype(np.int32), "leader": leader,
            "v": np.arange(3 * n, dtype=float), "a": np.zeros(3 * n), "gap": np.ones(3 * n),
            "d_des": np.full(3 * n, 2.0)}
    p = tmp_path / "two_leads.parquet"
    pq.write_table(pa.table(cols), p)
    s, _ = string_summary._read(p)
    ref = string_arrays(pq.read_table(p).to_pandas())
    _same(s, ref)
    assert s.vehicles == ("leadA", "host0")


def test_duplicate_rows_and_no_string_are_refused(tmp_path):
    cols = {"t": [0.0, 0.0], "vehicle": ["a", "b"], "role": ["lead", "traffic"],
            "string_pos": np.array([-1, -1], np.int32), "v": [1.0, 2.0]}
    p = tmp_path / "none.parquet"
    pq.write_table(pa.table(cols), p)
    with pytest.raises(ValueError):
        string_summary._read(p)
    cols = {"t": [0.0, 0.0, 0.0], "vehicle": ["a", "b", "b"], "role": ["lead", "host", "host"],
            "string_pos": np.array([-1, 0, 0], np.int32), "v": [1.0, 2.0, 3.0]}
    pq.write_table(pa.table(cols), p)
    with pytest.raises(ValueError):
        string_summary._read(p)


from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402


@given(st.one_of(arrays(np.int64, st.integers(0, 60), elements=st.integers(-5, 5)),
                 arrays(np.float64, st.integers(0, 60), elements=st.floats(-1e3, 1e3, allow_nan=False))))
def test_unique_is_np_unique_without_its_masked_array_check(x):
    # cosim.results.string_summary._unique: the values, order and dtype of np.unique(x) for arrays without NaN
    got, want = string_summary._unique(x), np.unique(x)
    assert got.dtype == want.dtype and np.array_equal(got, want)


@given(arrays(np.float64, st.integers(1, 60), elements=st.floats(-1e3, 1e3, allow_nan=False)))
def test_median_is_np_median_without_its_masked_array_check(x):
    # cosim.results.string_summary._median: float(np.median(x)), to the bit, for non-empty arrays without NaN
    assert string_summary._median(x) == float(np.median(x))
