"""The files a scenario names, checked before cosim reads a byte of them.

`os.stat` only (it opens nothing): a path that is not a regular file (a folder, a character
device such as /dev/zero, a FIFO that would block the read forever, a socket) or a file above
the size limit of its kind is one clear problem, before the file is opened.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

# bytes: a scenario is hand-written TOML (the shipped ones are 1-10 kB; the largest machine-made
# one, a resolved scenario of a 10 000-host string with every block resolved, is well below 1 MB).
# 8 MiB parses in about 2 s; a larger file is not a scenario (a log, an image, /dev/zero), and reading
# it whole would only cost memory (issue 9: /dev/zero was read until the kernel killed cosim at 24 GB).
MAX_SCENARIO_BYTES = 8 * 1024 * 1024
# bytes: a lead trace (CSV or parquet) of a whole day at 100 Hz (8.6 million rows of a time and a
# speed, about 25 bytes a row as CSV) is about 216 MB; pandas holds a few times the file in memory.
MAX_TRACE_BYTES = 256 * 1024 * 1024

_KINDS = ((stat.S_ISDIR, "is a folder, not a file"),
          (stat.S_ISCHR, "is a character device, not a regular file"),
          (stat.S_ISBLK, "is a block device, not a regular file"),
          (stat.S_ISFIFO, "is a FIFO (named pipe), not a regular file"),
          (stat.S_ISSOCK, "is a socket, not a regular file"))


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n} bytes"


def file_problem(path: Path, max_bytes: int | None, what: str = "file") -> str | None:
    """Why `path` cannot be read as a `what` (no such file, not a regular file, too large), or None.
    The problem does not name the path (the caller's message does)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "no such file"
    except (OSError, ValueError) as e:  # permission, a name too long, a NUL in the path, a loop ...
        return str(getattr(e, "strerror", None) or e)
    for test, problem in _KINDS:
        if test(st.st_mode):
            return problem
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    if max_bytes is not None and st.st_size > max_bytes:
        return f"is {_size(st.st_size)}, larger than any {what} ({_size(max_bytes)} at most): is it the right file?"
    return None
