"""Columns of an arrow table as numpy arrays, without pandas.

pyarrow's own conversions (``Array.to_numpy``, ``ChunkedArray.to_numpy``,
``DataType.to_pandas_dtype``) import pandas, about 0.2 s of a worker's start-up that nothing
else in a worker needs (the summary, the events and the string metrics are computed without it;
benchmarks/README.md, fourth session).  These read the arrow buffers directly.
"""

from __future__ import annotations

import math

import numpy as np


def numeric(table, name: str) -> np.ndarray:
    """A numeric column as float64 (int64 for integers), nulls as NaN (-1 for integers)."""
    import pyarrow as pa

    arr = table.column(name).combine_chunks()
    if arr.null_count:  # the log has none (cosim.results.writer); a foreign file may
        arr = arr.fill_null(math.nan if pa.types.is_floating(arr.type) else -1)
    want = pa.int64() if pa.types.is_integer(arr.type) else pa.float64()
    if arr.type != want:
        arr = arr.cast(want)
    return np.frombuffer(arr.buffers()[1], dtype=np.int64 if want == pa.int64() else np.float64, count=len(arr),
                         offset=arr.offset * 8)


def flags(table, name: str) -> np.ndarray:
    """A bool column as numpy bool, nulls as False."""
    import pyarrow as pa

    arr = table.column(name).combine_chunks()
    if arr.null_count:
        arr = arr.fill_null(False)
    arr = arr.cast(pa.int8())
    return np.frombuffer(arr.buffers()[1], dtype=np.int8, count=len(arr), offset=arr.offset).astype(bool)


def labels(table, name: str) -> tuple[np.ndarray, list[str]]:
    """(codes, words) of a string column: int codes into the list of its distinct values."""
    enc = table.column(name).combine_chunks().dictionary_encode()
    codes = np.frombuffer(enc.indices.buffers()[1], dtype=np.int32, count=len(enc), offset=enc.indices.offset * 4)
    return codes, [str(w) for w in enc.dictionary.to_pylist()]


def strings(table, name: str) -> np.ndarray:
    """A string column as a numpy object array of str (nulls as None)."""
    col = table.column(name)
    if col.null_count:
        return np.array(col.to_pylist(), dtype=object)
    codes, words = labels(table, name)
    return np.array(words, dtype=object)[codes] if words else np.empty(len(codes), dtype=object)


__all__ = ["flags", "labels", "numeric", "strings"]
