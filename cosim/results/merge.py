"""Merge the per-variant part logs of a run into one log, streaming.

    paths = merge_parts([Path("parts/acc/log.parquet"), Path("parts/edacc/log.parquet")],
                        out_dir, formats=("parquet", "csv"), complete=True)

Each part is a ``log.parquet`` written by one worker (:class:`cosim.results.writer.LogWriter`).
The parts are read back one batch at a time (``ParquetFile.iter_batches``) and appended, in
the order given, to a :class:`LogWriter` on ``out_dir``, so memory stays at about one row group
whatever the length of the run; no part is read whole and pandas is not imported.  The
result is written atomically like every log (a temporary file, then a rename).  On an error
(a full disk, ...) the temporary files are deleted and nothing is moved into place.

A run of one variant written as parquet only needs no merge: its part is renamed into place.
A sweep reuses this function for its runs.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from .writer import COMPLETE_KEY, LogWriter, _fsync_file, final_name, fsync_dir

BATCH_ROWS = 65_536  # rows read from a part at a time


def merge_parts(parts: Sequence[Path], out_dir: Path, formats: Sequence[str] = ("parquet",), *,
                complete: bool, rows_per_group: int = 200_000, writer_factory=LogWriter) -> list[Path]:
    """Stream the part files `parts` (in this order) into ``out_dir/log.parquet`` and/or
    ``log.csv``; returns the final paths.

    A part that does not exist is skipped (a variant that wrote no log).  `complete` is
    recorded in the parquet metadata.  The parts are left in place, except in the one-part
    parquet-only case, where the part itself is renamed into place (its own metadata must
    then already say `complete`; the runner's workers write it so, as a scratch file: lz4, no
    dictionaries or statistics, cosim.results.writer.SCRATCH_OPTIONS; the same values).  `writer_factory` is for
    tests (a writer that fails like a full disk).
    """
    import pyarrow.parquet as pq

    out_dir = Path(out_dir)
    formats = tuple(formats)
    existing = [Path(p) for p in parts if Path(p).is_file()]
    if formats == ("parquet",) and len(existing) == 1:
        meta = pq.ParquetFile(existing[0]).metadata.metadata or {}
        if meta.get(COMPLETE_KEY.encode()) == (b"true" if complete else b"false"):
            final = out_dir / final_name("parquet")
            _fsync_file(existing[0])  # a worker's part is a scratch file, moved into place without fsync
            os.replace(existing[0], final)
            fsync_dir(out_dir)
            return [final]
    w = writer_factory(out_dir, formats=formats, rows_per_group=rows_per_group)
    try:
        for part in existing:
            with pq.ParquetFile(part) as pf:
                for batch in pf.iter_batches(batch_size=BATCH_ROWS):
                    w.append_arrow(batch)
        return w.close(complete=complete)
    except BaseException:
        w.discard()
        raise
