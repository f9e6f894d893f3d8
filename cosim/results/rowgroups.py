"""The rows of each vehicle of a log chunk, in one pass (pure numpy).

The result modules that go through a log per vehicle (the host warnings, the comparison metrics)
compared every row's ID with each vehicle's in turn: rows x vehicles Python string comparisons,
9 s for the host warnings of a 1000-host, 60 s string (benchmarks/README.md, ninth session).
`by_value` codes the IDs once (a dict lookup per row, or the codes a cosim.sensing.Labels already
has: read by duck typing, as the writer does, since that type lives above the results) and sorts
the codes: O(rows log rows) in numpy.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def by_value(values: Any, rows: np.ndarray | None = None) -> list[tuple[Any, np.ndarray]]:
    """(value, its row indices) for each distinct value of `values` (a 1-D array or sequence, or
    Labels: `codes` into `words`) in the order of its first row; each index array ascends.  With `rows` (indices into
    `values`), only those rows are grouped, and the indices are positions in `rows`."""
    codes, words = getattr(values, "codes", None), getattr(values, "words", None)
    if codes is not None and words is not None:  # Labels: int codes into words
        codes = np.asarray(codes)
        if rows is not None:
            codes = codes[rows]
    else:
        arr = np.asarray(values, dtype=object)
        if rows is not None:
            arr = arr[rows]
        index: dict[Any, int] = {}
        codes = np.fromiter((index.setdefault(v, len(index)) for v in arr.tolist()), dtype=np.intp, count=len(arr))
        words = list(index)
    if codes.size == 0:
        return []
    order = np.argsort(codes, kind="stable")
    ranked = codes[order]
    cuts = np.flatnonzero(ranked[1:] != ranked[:-1]) + 1
    starts = np.concatenate(([0], cuts))
    groups = np.split(order, cuts)
    first = np.argsort(order[starts], kind="stable")  # the groups by their first row
    return [(words[int(ranked[starts[g]])], groups[g]) for g in first]


__all__ = ["by_value"]
