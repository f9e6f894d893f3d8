"""Streaming, atomic writing of the tidy log, and reading it back.

The log has exactly the columns of :data:`cosim.layout.COLUMNS`, in that order,
with these types (parquet / arrow -> pandas):

==========  ==============  ===============================
kind        arrow type      pandas dtype (``read_log``)
==========  ==============  ===============================
``str``     ``string``      ``str`` (pandas' string dtype)
``int``     ``int32``       ``int32``
``float``   ``float64``     ``float64``
``bool``    ``bool``        ``bool``
==========  ==============  ===============================

Missing values.  The log has no nulls: a value that does not exist (a
host-only column on a non-host row, the gap when no leader is in range, ...)
is stored as the *missing value* of its kind:

* float -> ``NaN``
* str   -> ``""``
* int   -> ``-1``
* bool  -> ``False``

:meth:`LogWriter.append` accepts ``None`` (and ``NaN`` in int/bool/str
columns) and replaces it by that missing value, so callers may pass ``None``
for the host-only fields of non-host vehicles.

Atomicity.  :class:`LogWriter` streams into ``out_dir/.log.parquet.tmp`` (and
``out_dir/.log.csv.tmp``) and, at :meth:`LogWriter.close`, fsyncs them and
``os.replace``-s them onto ``out_dir/log.parquet`` / ``out_dir/log.csv``.  A
reader therefore sees either the previous complete file or the new complete
file, never a half-written one.  Used as a context manager, the writer also
finalises on an exception (including ``KeyboardInterrupt``) with
``complete=False``, so an interrupted run leaves a readable log of every row
appended so far.  Whether the run completed is recorded in the parquet
key-value metadata under ``cosim.complete`` (``"true"`` / ``"false"``) and is
returned by :func:`read_log` in ``df.attrs["complete"]`` (``None`` for CSV).

Memory.  Rows are buffered as arrow record batches; as soon as the buffer
holds ``rows_per_group`` rows or more it is written out as one parquet row
group (and one CSV chunk) and dropped, so the buffer never holds more than
``rows_per_group - 1`` rows plus one batch.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from cosim import layout

if TYPE_CHECKING:  # pandas only where a DataFrame is built (read_log): writing never imports it
    import pandas as pd

FORMATS = ("parquet", "csv")
FINAL_NAMES = (("parquet", "log.parquet"), ("csv", "log.csv"))
COMPLETE_KEY = "cosim.complete"

_ARROW_TYPES = (
    (layout.STR, pa.string()),
    (layout.INT, pa.int32()),
    (layout.FLOAT, pa.float64()),
    (layout.BOOL, pa.bool_()),
)
_MISSING = ((layout.STR, ""), (layout.INT, -1), (layout.FLOAT, math.nan), (layout.BOOL, False))
_INT32 = np.iinfo(np.int32)


def arrow_type(kind: str) -> pa.DataType:
    """The arrow type of a column kind of :mod:`cosim.layout`."""
    for k, t in _ARROW_TYPES:
        if k == kind:
            return t
    raise ValueError(f"unknown column kind {kind!r}")


def missing_value(kind: str) -> Any:
    """The value stored for "no value" in a column of this kind (see module doc)."""
    for k, v in _MISSING:
        if k == kind:
            return v
    raise ValueError(f"unknown column kind {kind!r}")


def arrow_schema() -> pa.Schema:
    """The arrow schema of the log, built from :data:`cosim.layout.COLUMNS`.

    Each field carries its unit and kind as field metadata."""
    return pa.schema(
        [
            pa.field(c.name, arrow_type(c.kind), nullable=False,
                     metadata={"unit": c.unit, "kind": c.kind, "host_only": str(c.host_only).lower()})
            for c in layout.COLUMNS
        ]
    )


def final_name(fmt: str) -> str:
    for f, name in FINAL_NAMES:
        if f == fmt:
            return name
    raise ValueError(f"unknown log format {fmt!r}; expected one of {FORMATS}")


def tmp_name(fmt: str) -> str:
    return f".{final_name(fmt)}.tmp"


# --------------------------------------------------------------------------- #
# Column coercion
# --------------------------------------------------------------------------- #


def _is_missing_obj(x: Any) -> bool:
    if x is None:
        return True
    pd = sys.modules.get("pandas")  # pd.NA can only come from a pandas already imported
    if pd is not None and x is pd.NA:
        return True
    return isinstance(x, (float, np.floating)) and math.isnan(x)


# Batches with fewer rows than this convert their string columns through a dictionary of their
# distinct values (below); longer ones with pa.array, which is about 3 times faster per row.
SMALL_BATCH = 32_768


def _from_numpy(kind: str, a: np.ndarray) -> pa.Array | None:
    """The arrow array of a numpy column of the usual dtype, built from its buffers; None for any
    other input (the general conversion in _to_arrow handles it).

    Why: pa.array() of any numpy array or list imports pandas when pandas is installed (pyarrow
    checks for a pandas Categorical), about 0.23 CPU-s in every worker process that writes a log,
    while the simulation needs no pandas.  Built from buffers, the numeric and boolean columns need
    no pa.array; the string columns of a small batch (fewer than SMALL_BATCH rows: a short run, the
    last chunk of a long one) go through a dictionary of their distinct values, so a short run
    never imports pandas and a long one pays it once against its many rows.  The arrays are equal
    to pa.array's (tests/test_results.py)."""
    n = a.size
    if kind == layout.FLOAT and a.dtype == np.float64:
        return pa.Array.from_buffers(pa.float64(), n, [None, pa.py_buffer(np.ascontiguousarray(a))])
    if kind == layout.BOOL and a.dtype == np.bool_:
        bits = np.packbits(a, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(bits)])
    if kind == layout.INT and a.dtype.kind in "iu" and a.dtype.itemsize <= 8:
        if n and (a.min() < _INT32.min or a.max() > _INT32.max):
            return None  # the general path raises the error
        return pa.Array.from_buffers(pa.int32(), n, [None, pa.py_buffer(a.astype(np.int32))])
    if kind == layout.STR and a.dtype.kind == "O" and n < SMALL_BATCH:
        values = a.tolist()
        distinct = list(dict.fromkeys(values))
        words = []
        for x in distinct:
            if isinstance(x, str):
                words.append(x)
            elif _is_missing_obj(x):
                words.append("")
            else:
                return None  # not a string: the general path says so
        dictionary = _string_array(words)
        if dictionary is None:
            return None  # a lone surrogate: the general path says so
        index = {x: i for i, x in enumerate(distinct)}
        codes = np.fromiter(map(index.__getitem__, values), dtype=np.int32, count=n)
        return _take(codes, dictionary)
    return None


def _take(codes: np.ndarray, dictionary: pa.Array) -> pa.Array:
    """The string array ``dictionary[codes]`` (codes int32, all in range): arrow's C++ ``take``
    kernel, the same array as ``DictionaryArray.from_arrays(codes, dictionary).cast(pa.string())``
    (tests/test_results.py).

    It is called through ``pyarrow._compute.call_function``, the function that
    ``pyarrow.compute.call_function`` re-exports, because importing ``pyarrow.compute`` itself
    makes a Python wrapper for each of its hundreds of kernels: 40-47 ms, in the parent or in every
    worker (benchmarks/README.md, "Eighth session"), against 4 ms for ``pyarrow._compute``.  In a
    worker of a long run, that import held the GIL for ~45 ms while the step loop waited (ninth
    session).  The public module is the fallback should pyarrow move the private one."""
    indices = pa.Array.from_buffers(pa.int32(), codes.size, [None, pa.py_buffer(np.ascontiguousarray(codes, np.int32))])
    return _call_function()("take", [dictionary, indices])


def _call_function():
    try:
        from pyarrow._compute import call_function
    except ImportError:  # pragma: no cover - a pyarrow without the private module
        from pyarrow.compute import call_function
    return call_function


def _string_array(words: Sequence[str]) -> pa.Array | None:
    """An arrow string array of `words` built from buffers (no pa.array: see _from_numpy); None
    when a word is not a string or cannot be encoded (the general path says why)."""
    try:
        encoded = [w.encode("utf-8") for w in words]
    except (AttributeError, UnicodeEncodeError):
        return None
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(e) for e in encoded], out=offsets[1:])
    return pa.Array.from_buffers(pa.string(), len(encoded), [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))])


def _from_labels(name: str, kind: str, codes: np.ndarray, words: Sequence[str]) -> pa.Array:
    """A string column held as int codes into `words` (cosim.sensing.Labels, what cosim.logrows
    hands over): an arrow string array taken from the words (_take), so no Python object is
    made per row."""
    if kind != layout.STR:
        raise ValueError(f"column {name!r}: labels given for a {kind} column")
    codes = np.ascontiguousarray(codes, dtype=np.int32)
    n = codes.size
    if n and (codes.min() < 0 or codes.max() >= len(words)):
        raise ValueError(f"column {name!r}: label codes outside its {len(words)} words")
    dictionary = _string_array(words)
    if dictionary is None:
        return _to_arrow(name, kind, np.array(list(words), dtype=object)[codes])
    return _take(codes, dictionary)


def _to_arrow(name: str, kind: str, values: Any) -> pa.Array:
    """Convert one column of a batch to a null-free arrow array of its type."""
    typ = arrow_type(kind)
    codes, words = getattr(values, "codes", None), getattr(values, "words", None)
    if isinstance(codes, np.ndarray) and words is not None:  # cosim.sensing.Labels (duck-typed: no import up)
        return _from_labels(name, kind, codes, words)
    if isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks()
    if isinstance(values, pa.Array):
        try:
            arr = values.cast(typ)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError) as e:
            raise ValueError(f"column {name!r}: cannot convert {values.type} to {typ}: {e}") from None
        if arr.null_count:
            arr = arr.fill_null(pa.scalar(missing_value(kind), typ))
        return arr

    a = np.asarray(values)
    if a.ndim != 1:
        raise ValueError(f"column {name!r}: expected a 1-D sequence, got shape {a.shape}")
    fast = _from_numpy(kind, a)
    if fast is not None:
        return fast

    try:
        if kind == layout.FLOAT:
            if a.dtype != np.float64:
                a = a.astype(np.float64)  # None -> nan
            return pa.array(a, type=typ)

        if kind == layout.STR:
            if a.dtype.kind == "U":
                return pa.array(a, type=typ)
            if a.dtype.kind == "O":
                arr = pa.array(a, type=typ, from_pandas=True)  # None / nan -> null
                return arr.fill_null("") if arr.null_count else arr
            raise ValueError(f"column {name!r}: expected strings, got dtype {a.dtype}")

        if kind == layout.INT:
            if a.dtype.kind == "O":
                # None / nan -> -1; an empty object array becomes float64, handled below
                a = np.array([-1 if _is_missing_obj(x) else x for x in a])
            if a.dtype.kind == "f":
                nan = np.isnan(a)
                if nan.any():
                    a = np.where(nan, -1.0, a)
                if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
                    raise ValueError(f"column {name!r}: non-integer values in an int column")
            elif a.dtype.kind not in "iub":
                raise ValueError(f"column {name!r}: expected integers, got dtype {a.dtype}")
            if a.size and (a.min() < _INT32.min or a.max() > _INT32.max):
                raise ValueError(f"column {name!r}: values outside the int32 range")
            return pa.array(a.astype(np.int32, copy=False), type=typ)

        if kind == layout.BOOL:
            if a.dtype == np.bool_:
                return pa.array(a, type=typ)
            if a.dtype.kind == "O":
                a = np.array([False if _is_missing_obj(x) else x for x in a], dtype=object)
                if not all(isinstance(x, (bool, np.bool_)) or (isinstance(x, (int, np.integer)) and x in (0, 1))
                           for x in a):
                    raise ValueError(f"column {name!r}: expected booleans")
                return pa.array(a.astype(np.bool_), type=typ)
            if a.dtype.kind == "f":
                a = np.where(np.isnan(a), 0.0, a)
            if a.dtype.kind in "iuf":
                if not np.all((a == 0) | (a == 1)):
                    raise ValueError(f"column {name!r}: expected booleans (0/1)")
                return pa.array(a.astype(np.bool_), type=typ)
            raise ValueError(f"column {name!r}: expected booleans, got dtype {a.dtype}")
    except (TypeError, pa.ArrowInvalid, pa.ArrowTypeError) as e:
        raise ValueError(f"column {name!r}: cannot convert to {typ}: {e}") from None

    raise ValueError(f"column {name!r}: unknown kind {kind!r}")  # pragma: no cover


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDWR)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    """Make a rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- #
# LogWriter
# --------------------------------------------------------------------------- #


# The parquet options of a scratch file (`LogWriter(..., scratch=True)`): a variant's part log, which
# only the merge and the variant's string metrics read back, once each.  Measured (benchmarks/README.md,
# third session; 90,300 rows of a 300-host string, CPU time): 0.24 us/row to write instead of 0.45
# with the final log's zstd, dictionaries and column statistics, 13 % larger, and read back in 0.19
# instead of 0.37 us/row.  Same columns, types and values.
SCRATCH_OPTIONS = (("compression", "lz4"), ("use_dictionary", False), ("write_statistics", False))
# A scratch file's row groups: a batch of at least this many rows is written at once, as one row
# group, and smaller ones are gathered up to it.  A long run's chunk of the log rows
# (cosim.logrows.CHUNK_ROWS, 65,536; whole steps, so a few rows fewer) is then written as it comes,
# the writer keeps none of its arrays (`buffered_rows` is 0) and cosim.logrows fills the same
# buffers again instead of fresh memory.  A short run's chunks, which the bridge sizes to the
# hosts' log (with `log_traffic`, many of them), still make few row groups.
SCRATCH_ROWS_PER_GROUP = 32_768


class LogWriter:
    """Stream the tidy log to ``out_dir/log.parquet`` and/or ``out_dir/log.csv``.

    >>> with LogWriter(out_dir, formats=("parquet", "csv")) as w:   # doctest: +SKIP
    ...     for step in run():
    ...         w.append({name: array for name, array in ...})
    >>> w.paths                                                     # doctest: +SKIP

    Leaving the ``with`` block normally closes with ``complete=True``; leaving
    it by an exception (``KeyboardInterrupt`` included) closes with
    ``complete=False`` -- the rows appended so far are still written and moved
    into place -- and re-raises.

    ``scratch=True`` writes a file that only cosim reads back (:data:`SCRATCH_OPTIONS`:
    faster to write and read, a little larger; moved into place without fsync, as the
    file made from it is the durable one); the values are the same.  Its row groups are
    :data:`SCRATCH_ROWS_PER_GROUP` rows or more, unless ``rows_per_group`` says otherwise
    (200,000 for the final log).
    """

    def __init__(self, out_dir: Path, formats: Sequence[str] = ("parquet",), rows_per_group: int | None = None, *,
                 scratch: bool = False):
        if isinstance(formats, str):
            formats = (formats,)
        formats = tuple(formats)
        if not formats:
            raise ValueError("formats must name at least one of " + ", ".join(FORMATS))
        for f in formats:
            if f not in FORMATS:
                raise ValueError(f"unknown log format {f!r}; expected one of {FORMATS}")
        if len(set(formats)) != len(formats):
            raise ValueError(f"duplicate log format in {formats}")
        if rows_per_group is None:  # the final log's row groups; a scratch file's, one chunk each
            rows_per_group = SCRATCH_ROWS_PER_GROUP if scratch else 200_000
        if int(rows_per_group) != rows_per_group or rows_per_group < 1:
            raise ValueError(f"rows_per_group must be a positive integer, got {rows_per_group!r}")

        self.out_dir = Path(out_dir)
        self.formats: tuple[str, ...] = formats
        self.rows_per_group = int(rows_per_group)
        self.schema = arrow_schema()
        self.scratch = bool(scratch)  # also: closed without fsync (the merge makes the durable file)

        self._batches: list[pa.RecordBatch] = []
        self._buffered = 0
        self._rows_written = 0
        self._row_groups = 0
        self._closed = False
        self._complete: bool | None = None
        self._paths: list[Path] = []
        self._pq: pq.ParquetWriter | None = None
        self._csv: pacsv.CSVWriter | None = None
        self._csv_file = None

        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._tmp = {f: self.out_dir / tmp_name(f) for f in self.formats}
        try:
            if "parquet" in self.formats:
                if scratch:  # a file only cosim reads back, once (a variant's part log): see SCRATCH_OPTIONS
                    options = dict(SCRATCH_OPTIONS)
                else:
                    # dictionary-encode the label columns only: float columns have
                    # too many distinct values, and trying costs time and space.
                    options = dict(compression="zstd",
                                   use_dictionary=[c.name for c in layout.COLUMNS if c.kind in (layout.STR, layout.INT)])
                self._pq = pq.ParquetWriter(str(self._tmp["parquet"]), self.schema, **options)
            if "csv" in self.formats:
                self._csv_file = open(self._tmp["csv"], "wb")
                self._csv = pacsv.CSVWriter(
                    self._csv_file, self.schema, write_options=pacsv.WriteOptions(quoting_style="needed")
                )
        except BaseException:
            self._abort()
            raise

    # -- introspection ------------------------------------------------------ #

    @property
    def buffered_rows(self) -> int:
        """Rows appended but not yet written out."""
        return self._buffered

    @property
    def rows_written(self) -> int:
        """Rows already written to the temporary files."""
        return self._rows_written

    @property
    def rows(self) -> int:
        """All rows appended so far."""
        return self._rows_written + self._buffered

    @property
    def row_groups(self) -> int:
        return self._row_groups

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def paths(self) -> list[Path]:
        """The final files (after :meth:`close`)."""
        return list(self._paths)

    # -- writing ------------------------------------------------------------ #

    def append(self, columns: Mapping[str, np.ndarray | Sequence]) -> None:
        """Append a batch of rows: one equal-length 1-D sequence per column.

        Every name of :data:`cosim.layout.COLUMN_NAMES` must be present and no
        other; a violation raises ``ValueError`` naming the column.  Values are
        converted to the column type (see the module doc for ``None``)."""
        if self._closed:
            raise RuntimeError("LogWriter is closed")
        try:
            keys = list(columns.keys())
        except AttributeError:
            raise TypeError(f"append() expects a mapping of column name -> values, got {type(columns).__name__}") from None
        unknown = [k for k in keys if k not in layout.BY_NAME]
        if unknown:
            raise ValueError(f"unknown column(s) {', '.join(map(repr, unknown))} (not in cosim.layout.COLUMNS)")
        present = set(keys)
        missing = [n for n in layout.COLUMN_NAMES if n not in present]
        if missing:
            raise ValueError(f"missing column(s) {', '.join(map(repr, missing))}")

        arrays = []
        n: int | None = None
        first = ""
        for c in layout.COLUMNS:
            arr = _to_arrow(c.name, c.kind, columns[c.name])
            if n is None:
                n, first = len(arr), c.name
            elif len(arr) != n:
                raise ValueError(f"column {c.name!r} has {len(arr)} rows but column {first!r} has {n}")
            arrays.append(arr)
        if not n:
            return
        self._batches.append(pa.RecordBatch.from_arrays(arrays, schema=self.schema))
        self._buffered += n
        if self._buffered >= self.rows_per_group:
            self.flush()

    def append_arrow(self, data: pa.RecordBatch | pa.Table) -> None:
        """Append arrow data that already has the log's columns (a batch read back from a
        log file, as the merge of variant parts does).  Data of exactly the log schema is
        buffered as it is; anything else goes through :meth:`append`'s conversion."""
        if self._closed:
            raise RuntimeError("LogWriter is closed")
        if not data.schema.equals(self.schema, check_metadata=False):
            self.append({name: data.column(name) for name in data.schema.names})
            return
        batches = data.to_batches() if isinstance(data, pa.Table) else [data]
        for b in batches:
            if b.num_rows:
                self._batches.append(b)
                self._buffered += b.num_rows
        if self._buffered >= self.rows_per_group:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one parquet row group / CSV chunk."""
        if not self._buffered:
            return
        table = pa.Table.from_batches(self._batches, schema=self.schema)
        # drop the buffer first: an interrupt after the write must not make a
        # later close() write the same rows again
        self._batches = []
        self._buffered = 0
        if self._pq is not None:
            self._pq.write_table(table, row_group_size=table.num_rows)
        if self._csv is not None:
            self._csv.write_table(table)
        self._rows_written += table.num_rows
        self._row_groups += 1

    def close(self, complete: bool) -> list[Path]:
        """Flush, close and atomically move the files into place.

        ``complete`` says whether the run finished (recorded in the parquet
        metadata).  Returns the final paths, parquet first.  Calling it again
        returns the same paths."""
        if self._closed:
            return self.paths
        self._complete = bool(complete)
        try:
            self.flush()
            if self._pq is not None:
                self._pq.add_key_value_metadata({COMPLETE_KEY: "true" if complete else "false"})
                self._pq.close()
                self._pq = None
            if self._csv is not None:
                self._csv.close()
                self._csv = None
                self._csv_file.flush()
                os.fsync(self._csv_file.fileno())
                self._csv_file.close()
                self._csv_file = None
            paths = []
            for f in self.formats:
                tmp, final = self._tmp[f], self.out_dir / final_name(f)
                if f == "parquet" and not self.scratch:
                    _fsync_file(tmp)
                os.replace(tmp, final)
                paths.append(final)
            if not self.scratch:
                fsync_dir(self.out_dir)
        except BaseException:
            self._abort()
            raise
        self._closed = True
        self._paths = paths
        return self.paths

    def discard(self) -> None:
        """Give up: release the files and delete the temporary ones (nothing is moved into
        place).  For an I/O error such as a full disk, after which no file may stay behind."""
        if not self._closed:
            self._abort()
        for tmp in self._tmp.values():
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass

    def _abort(self) -> None:
        """Release file handles after a failure; leaves the tmp files in place."""
        self._closed = True
        self._batches = []
        self._buffered = 0
        for closer in (self._pq, self._csv, self._csv_file):
            if closer is not None:
                try:
                    closer.close()
                except Exception:
                    pass
        self._pq = self._csv = self._csv_file = None

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._closed:
            return False
        if exc_type is None:
            self.close(complete=True)
            return False
        try:
            self.close(complete=False)
        except Exception as e:  # do not mask the original exception
            if exc is not None and hasattr(exc, "add_note"):
                exc.add_note(f"LogWriter.close(complete=False) failed too: {e!r}")
        return False

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return (f"LogWriter({str(self.out_dir)!r}, formats={self.formats}, rows_per_group={self.rows_per_group}, "
                f"{state}, rows={self.rows})")


# --------------------------------------------------------------------------- #
# Reading
# --------------------------------------------------------------------------- #


def read_log(dir: Path) -> "pd.DataFrame":  # noqa: A002 (name fixed by the API)
    """Read the log of a run directory: ``log.parquet`` if present, else ``log.csv``.

    ``dir`` may also be the path of a ``.parquet`` / ``.csv`` file.  The
    columns and dtypes are those of :mod:`cosim.layout` (see the module doc)
    whichever file is read.  ``df.attrs["complete"]`` is ``True`` / ``False``
    from the parquet metadata, ``None`` when unknown (CSV, foreign files)."""
    p = Path(dir)
    if p.is_dir():
        pq_path, csv_path = p / final_name("parquet"), p / final_name("csv")
        if pq_path.exists():
            p = pq_path
        elif csv_path.exists():
            p = csv_path
        else:
            raise FileNotFoundError(f"no {pq_path.name} or {csv_path.name} in {p}")
    elif not p.exists():
        raise FileNotFoundError(p)

    schema = arrow_schema()
    complete: bool | None = None
    if p.suffix == ".csv":
        table = pacsv.read_csv(
            p,
            convert_options=pacsv.ConvertOptions(
                column_types={f.name: f.type for f in schema},
                null_values=[""],  # only empty fields are null; "nan"/"inf" parse as floats
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
            ),
        )
    else:
        pf = pq.ParquetFile(p)
        meta = pf.metadata.metadata or {}  # file key-value metadata (add_key_value_metadata)
        table = pf.read()
        flag = meta.get(COMPLETE_KEY.encode())
        if flag is not None:
            complete = flag == b"true"

    names = set(table.column_names)
    missing = [n for n in layout.COLUMN_NAMES if n not in names]
    if missing:
        raise ValueError(f"{p}: missing column(s) {', '.join(map(repr, missing))}")
    cols = []
    for c in layout.COLUMNS:
        typ = arrow_type(c.kind)
        col = table.column(c.name)
        if col.type != typ:
            col = col.cast(typ)
        if col.null_count:
            col = col.fill_null(pa.scalar(missing_value(c.kind), typ))
        cols.append(col)
    df = pa.table(cols, names=list(layout.COLUMN_NAMES)).to_pandas()
    df.attrs["complete"] = complete
    return df


# --------------------------------------------------------------------------- #
# Atomic small files
# --------------------------------------------------------------------------- #


def json_safe(obj: Any) -> Any:
    """A copy of ``obj`` made of plain JSON types.

    numpy scalars/arrays become Python numbers/lists, tuples and sets become
    lists, paths become strings, and non-finite floats (inf, nan) become
    ``None``."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, Mapping):
        return {(k if isinstance(k, str) else str(json_safe(k))): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def write_bytes_atomic(path: Path, data: bytes, tmp_suffix: str = ".tmp") -> None:
    """Write ``data`` to ``path`` atomically: a uniquely named tmp file
    ``.<name>.<random><tmp_suffix>`` in the same directory, fsync, ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=tmp_suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    fsync_dir(path.parent)


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` via a tmp file in the same dir, fsync, ``os.replace``."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically (see :func:`write_text_atomic`).

    ``obj`` passes through :func:`json_safe` first, so numpy values are fine and
    inf/nan are written as ``null``; the output is always strict JSON."""
    text = json.dumps(json_safe(obj), indent=2, allow_nan=False, ensure_ascii=False) + "\n"
    write_text_atomic(path, text)
