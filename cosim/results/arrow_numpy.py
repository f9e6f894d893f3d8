"""Columns of an arrow table as numpy arrays, without pandas.

pyarrow's own conversions (``Array.to_numpy``, ``ChunkedArray.to_numpy``,
``DataType.to_pandas_dtype``) import pandas, about 0.2 s of a worker's start-up that nothing
else in a worker needs (the summary, the events and the string metrics are computed without it;
benchmarks/README.md, fourth session).  These read the arrow buffers directly.
"""

from __future__ import annotations

import math

import numpy as np


def parquet_with_labels(path, string_columns) -> tuple:
    """(a pyarrow ParquetFile of `path`, the set of its column names), the columns of
    `string_columns` that it has read as dictionaries (the parquet reader builds them while
    decoding), so that `labels` needs no dictionary_encode, which imports pyarrow.compute (about
    40 ms).  The footer is read once (read_dictionary refuses a column the file does not have)."""
    import pyarrow.parquet as pq

    meta = pq.read_metadata(path)
    names = set(meta.schema.to_arrow_schema().names)
    return pq.ParquetFile(path, metadata=meta, read_dictionary=[c for c in string_columns if c in names]), names


def numeric(table, name: str) -> np.ndarray:
    """A numeric column as float64 (int64 for integers), nulls as NaN (-1 for integers)."""
    import pyarrow as pa

    arr = table.column(name).combine_chunks()
    if arr.null_count:  # the log has none (cosim.results.writer); a foreign file may
        arr = arr.fill_null(math.nan if pa.types.is_floating(arr.type) else -1)
    if arr.type == pa.int32():  # the log's integers (lane, gear, string_pos): widened in numpy
        return np.frombuffer(arr.buffers()[1], dtype=np.int32, count=len(arr), offset=arr.offset * 4).astype(np.int64)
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
    if arr.type == pa.bool_():  # bit-packed, least significant bit first: unpacked in numpy
        n, off = len(arr), arr.offset
        bits = np.frombuffer(arr.buffers()[1], dtype=np.uint8) if n else np.zeros(0, np.uint8)
        return np.unpackbits(bits, bitorder="little")[off:off + n].astype(bool)
    arr = arr.cast(pa.int8())
    return np.frombuffer(arr.buffers()[1], dtype=np.int8, count=len(arr), offset=arr.offset).astype(bool)


def labels(table, name: str) -> tuple[np.ndarray, list[str]]:
    """(codes, words) of a string column: int codes into the list of its distinct values, in the
    order of their first appearance.

    A column read as a dictionary (``pq.ParquetFile(..., read_dictionary=[name])``: the parquet
    reader builds it while decoding) gives its codes as they are, chunk by chunk (a column without
    nulls: cosim's logs have none; `strings` reads one with nulls apart); any other is
    dictionary-encoded first (which imports pyarrow.compute, about 40 ms)."""
    import pyarrow as pa

    col = table.column(name)
    chunks = col.chunks if pa.types.is_dictionary(col.type) else [col.combine_chunks().dictionary_encode()]
    at: dict[str, int] = {}  # word -> code, in the order of first appearance
    parts = []
    for arr in chunks:
        if not len(arr):
            continue
        codes = np.frombuffer(arr.indices.buffers()[1], dtype=np.int32, count=len(arr), offset=arr.indices.offset * 4)
        words = [str(w) for w in arr.dictionary.to_pylist()]
        first = np.full(len(words), len(codes), dtype=np.int64)  # each word's first row in this chunk
        np.minimum.at(first, codes, np.arange(len(codes)))  # (ufunc.at: every repeated index counts)
        for i in np.argsort(first, kind="stable"):  # new words by their first row; unused ones left out
            if first[i] < len(codes):
                at.setdefault(words[i], len(at))
        remap = np.array([at.get(w, -1) for w in words], dtype=np.int32)
        parts.append(remap[codes])
    codes = np.concatenate(parts) if parts else np.zeros(0, np.int32)
    return codes, list(at)


def strings(table, name: str) -> np.ndarray:
    """A string column as a numpy object array of str (nulls as None)."""
    col = table.column(name)
    if col.null_count:
        return np.array(col.to_pylist(), dtype=object)
    codes, words = labels(table, name)
    return np.array(words, dtype=object)[codes] if words else np.empty(len(codes), dtype=object)


__all__ = ["flags", "labels", "numeric", "parquet_with_labels", "strings"]
