"""The results folder of a run: what may be written where, a lock, and the swap at the end.

    out = prepare(Path("results/paper_fig5"), overwrite=False)   # OutputError: bad --out
    ... write the run into out.work ...
    final = out.commit(success=True)                             # or out.abort()

Rules (issue 9):

* ``--out`` must be a folder or not exist, with no file on its path, and writable.  It must
  be empty, or a cosim results folder (one that holds :data:`MARKER`, or, from cosim before
  the marker, a ``summary.json`` with a ``cosim_version``) and ``--overwrite`` must be given.
  Every problem is an :class:`OutputError` before anything is written.
* A results folder is only replaced when every file in it is one cosim wrote (listed in its
  marker): a file of the user's would be deleted with it, so the run is refused instead.
* One run at a time per folder: the folder itself is locked (``fcntl.flock`` on its
  directory file descriptor, released by the kernel even after SIGKILL), a second run is
  refused.
* The run is built in a hidden sibling folder, ``.<name>.cosim-run-XXXXXXXX.tmp``.  At the end:
  into an empty (or new) folder its files are moved one by one, the marker last; over an old
  run the whole folder is swapped (two renames), so no stale per-variant file survives, and
  the old folder's files are deleted afterwards (a file that appeared there during the run
  is kept, in ``.<name>.cosim-old-XXXXXXXX.tmp/old/``, and :attr:`Output.kept_old` names it).
* Only a successful run replaces an old one.  A run that was interrupted or had a failed
  variant leaves the old results as they were and puts its own, marked incomplete, in
  ``<name>.incomplete/`` beside them (replacing an earlier one by the same rules).
* :meth:`Output.abort` (an I/O error, a crash) deletes the sibling and the folders this run
  created; a stale sibling of a run that died is deleted by the next run into the folder.

The marker, ``.cosim``, is JSON: ``{"cosim": version, "files": [every file, relative]}``.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__
from .results.writer import fsync_dir

try:
    import fcntl
except ImportError:  # Windows: no flock; runs into the same folder are then not excluded
    fcntl = None

MARKER = ".cosim"
_WORK_INFIX = ".cosim-run-"
_OLD_INFIX = ".cosim-old-"
_WORK_SUFFIX = ".tmp"
INCOMPLETE_SUFFIX = ".incomplete"


class OutputError(Exception):
    """A results folder cosim may not or cannot write; str() is one line naming the path."""

    def __init__(self, path: Path | str, problem: str):
        self.path, self.problem = str(path), problem
        super().__init__(f"{self.path}: --out: {problem}")


def out_problem(out: str | None) -> tuple[str, str] | None:
    """(what to name, problem) when `--out` cannot be used, or None: an empty path (it used to mean
    the default folder, silently), or a path that does not encode as UTF-8 (pyarrow's ParquetWriter
    and the atomic writers refuse it only after the whole run; the working directory counts, as a
    relative --out lies below it)."""
    if out is None:
        return None
    if out == "" or not out.strip():
        return (repr(out), "empty path (omit --out for the default results/<scenario name>/)")
    try:
        out.encode("utf-8")
    except UnicodeEncodeError:
        return (out.encode("utf-8", "backslashreplace").decode("utf-8"),
                "the path is not UTF-8 (rename the folder; cosim writes UTF-8 paths only)")
    try:
        os.path.abspath(out).encode("utf-8")
    except UnicodeEncodeError:
        return (out, "the working directory's path is not UTF-8 (run from another folder, or give an --out "
                     "with a UTF-8 absolute path; cosim writes UTF-8 paths only)")
    return None


# ---------------------------------------------------------------------------------- marker


def write_marker(folder: Path, files: list[str]) -> None:
    """Write the marker of a results folder, atomically: `files` (relative paths) are what
    cosim wrote there."""
    from .results.writer import write_json_atomic

    write_json_atomic(Path(folder) / MARKER, {"cosim": __version__, "files": sorted(set(files) | {MARKER})})


def results_manifest(folder: Path) -> set[str] | None:
    """The files cosim wrote in `folder` (relative paths), or None if it is not a cosim
    results folder."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / MARKER).read_text(encoding="utf-8"))
        if isinstance(meta, dict) and "cosim" in meta and isinstance(meta.get("files"), list):
            return {str(f) for f in meta["files"]} | {MARKER}
    except (OSError, ValueError):
        pass
    try:  # a results folder of cosim before the marker
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not (isinstance(summary, dict) and "cosim_version" in summary):
        return None
    files = {str(f) for f in summary.get("files", []) if isinstance(f, str)} | {"summary.json"}
    files |= {f"sumo/{v}/cosim.add.xml" for v in summary.get("variants", {})}
    return files


def is_results_folder(folder: Path) -> bool:
    return Path(folder).is_dir() and results_manifest(folder) is not None


def add_to_marker(folder: Path, files: list[str]) -> None:
    """Record more files cosim wrote into a results folder (the plots of `cosim plot`)."""
    have = results_manifest(folder) or set()
    write_marker(folder, sorted(have | set(files)))


def _all_files(folder: Path) -> list[str]:
    out = []
    for root, _dirs, files in os.walk(folder):
        for f in files:
            out.append((Path(root) / f).relative_to(folder).as_posix())
    return sorted(out)


# The temporary files of cosim's atomic writes (``.log.parquet.tmp`` of the log writer,
# ``.summary.json.XXXXXXXX.tmp`` of write_bytes_atomic), left behind only by a killed process.
_TMP_NAME = re.compile(r"^\.(?P<name>.+?)(\.[A-Za-z0-9_]{8})?\.tmp$")
_COSIM_NAMES = ("log.parquet", "log.csv", "events.parquet", "summary.json", "scenario.toml", MARKER)


def _ours(rel: str, manifest: set[str]) -> bool:
    if rel in manifest:
        return True
    folder, _, name = rel.rpartition("/")
    m = _TMP_NAME.match(name)
    if m is None:
        return False
    target = f"{folder}/{m['name']}" if folder else m["name"]
    return target in manifest or m["name"] in _COSIM_NAMES or m["name"].endswith(".png")


def _foreign_files(folder: Path, manifest: set[str]) -> list[str]:
    """Files in `folder` that cosim did not write.  The temporary file of an atomic write of
    one of cosim's files, which a killed run leaves, counts as cosim's."""
    return [f for f in _all_files(folder) if not _ours(f, manifest)]


# ---------------------------------------------------------------------------------- prepare


@dataclass
class Output:
    """A results folder prepared for one run (see the module doc)."""

    path: Path  # as the user gave it (for messages)
    real: Path  # absolute, symlinks resolved
    work: Path | None  # the hidden sibling the run writes into (None until it exists)
    replace: bool  # the folder holds an old run, to be replaced on success
    created: list[Path] = field(default_factory=list)  # folders this run created, outermost first
    kept_old: Path | None = None  # after commit: an old folder that could not be emptied
    _lock_fd: int | None = None

    @property
    def incomplete(self) -> Path:
        return self.real.with_name(self.real.name + INCOMPLETE_SUFFIX)

    def commit(self, success: bool) -> Path:
        """Move the run into place; returns the folder it is in (the results folder, or the
        ``.incomplete`` sibling when an unsuccessful run meets an old one)."""
        if self.work is None:
            raise RuntimeError("commit() after abort()")
        try:
            if not self.replace:
                target = self.real
                _move_into_empty(self.work, target)
            elif success:
                target = self.real
                self.kept_old = _swap(self.work, target)
            else:
                target = self.incomplete
                if target.exists():
                    _check_replaceable(target, self.path)
                    self.kept_old = _swap(self.work, target)
                else:
                    os.rename(self.work, target)
            fsync_dir(target.parent)
        except BaseException:
            self.abort()
            raise
        self._unlock()
        return target

    def abort(self) -> None:
        """Delete everything this run wrote: the sibling, and the folders it created (when
        they are still empty)."""
        if self.work is not None:
            shutil.rmtree(self.work, ignore_errors=True)
            self.work = None
        for d in reversed(self.created):
            try:
                d.rmdir()
            except OSError:
                pass
        self._unlock()

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = None


def prepare(out: Path | str, *, overwrite: bool) -> Output:
    """Check `out`, lock it and create the sibling the run writes into.  Raises
    :class:`OutputError` (before anything is written) when cosim may not write there."""
    path = Path(out)
    real = Path(os.path.abspath(path))
    try:
        real = real.resolve()
    except OSError:  # a symlink loop
        raise OutputError(path, "cannot resolve the path") from None
    if real.exists() and not real.is_dir():
        raise OutputError(path, "is a file, not a folder")
    if real == Path(real.anchor):
        raise OutputError(path, "cannot be the root folder")
    ancestor = real.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(path, f"{ancestor} is a file, not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(path, f"{ancestor} is not writable")
    if real.is_dir():
        _check_contents(real, path, overwrite)

    created: list[Path] = []
    output: Output | None = None
    try:
        for d in reversed([real, *real.parents]):
            if not d.exists():
                d.mkdir()
                created.append(d)
        fd = os.open(real, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)) if fcntl is not None else None
        try:
            if fd is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputError(path, "another cosim run is writing into this folder") from None
            raise
        output = Output(path, real, None, replace=False, created=created, _lock_fd=fd)
        output.replace = _check_contents(real, path, overwrite)  # again, now that it is locked
        if output.replace and output.incomplete.exists():
            _check_replaceable(output.incomplete, output.incomplete)
        _remove_stale_work(real)
        output.work = Path(tempfile.mkdtemp(prefix=f".{real.name}{_WORK_INFIX}", suffix=_WORK_SUFFIX,
                                            dir=real.parent))
        os.chmod(output.work, 0o777 & ~_umask())  # mkdtemp makes it 0700
        return output
    except OutputError:
        _undo(output, created)
        raise
    except OSError as e:
        _undo(output, created)
        raise OutputError(path, f"cannot write here: {e.strerror or e}") from None
    except BaseException:
        _undo(output, created)
        raise


def _undo(output: Output | None, created: list[Path]) -> None:
    if output is not None:
        output.abort()
        return
    for d in reversed(created):
        try:
            d.rmdir()
        except OSError:
            pass


def _check_contents(real: Path, path: Path, overwrite: bool) -> bool:
    """True if `real` holds an old run that may be replaced, False if it is empty; raises
    OutputError otherwise."""
    try:
        entries = os.listdir(real)
    except OSError as e:
        raise OutputError(path, f"cannot read the folder: {e.strerror or e}") from None
    if not entries:
        return False
    manifest = results_manifest(real)
    if manifest is None:
        raise OutputError(path, "is not empty and not a cosim results folder; choose another --out")
    if not overwrite:
        raise OutputError(path, "holds the results of an earlier run; add --overwrite to replace them")
    foreign = _foreign_files(real, manifest)
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        raise OutputError(path, f"holds files cosim did not write ({foreign[0]!s:.80}{more}), which replacing "
                                "the old results would delete; move them away or choose another --out")
    return True


def _check_replaceable(folder: Path, path: Path) -> None:
    manifest = results_manifest(folder)
    if manifest is None:
        raise OutputError(path, f"{folder.name} exists and is not a cosim results folder; move it away")
    foreign = _foreign_files(folder, manifest)
    if foreign:
        raise OutputError(path, f"{folder.name} holds files cosim did not write ({foreign[0]!s:.80}); move them away")


def _remove_stale_work(real: Path) -> None:
    """Delete the siblings of runs into this folder that died (we hold its lock, so no live
    run owns one): exactly the names mkdtemp gives them, ``.<name>.cosim-run-XXXXXXXX.tmp``."""
    pattern = re.compile(rf"^\.{re.escape(real.name)}{re.escape(_WORK_INFIX)}[A-Za-z0-9_]{{8}}"
                         rf"{re.escape(_WORK_SUFFIX)}$")
    for p in real.parent.iterdir():
        if pattern.match(p.name) and p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# ---------------------------------------------------------------------------------- commit


def _move_into_empty(work: Path, target: Path) -> None:
    """Move the run's files into the (locked, empty) folder, the marker last, never over a
    file that appeared there meanwhile: that raises FileExistsError and the run is dropped."""
    names = sorted(os.listdir(work), key=lambda n: n == MARKER)
    moved: list[Path] = []
    try:
        for name in names:
            src, dst = work / name, target / name
            if src.is_dir():
                if dst.exists() or dst.is_symlink():
                    raise FileExistsError(errno.EEXIST, f"{dst} appeared during the run")
                os.rename(src, dst)
            else:
                os.link(src, dst)  # fails if dst exists: no-clobber, atomic
                os.unlink(src)
            moved.append(dst)
    except BaseException:
        for dst in moved:  # only what this call moved there: cosim's own files
            if dst.is_dir() and not dst.is_symlink():
                shutil.rmtree(dst, ignore_errors=True)
            else:
                dst.unlink()
        raise
    os.rmdir(work)


def _swap(work: Path, target: Path) -> Path | None:
    """Replace the folder `target` (an old run, checked) by `work`: two renames, then delete
    the old files cosim wrote.  Anything else found in the old folder by then is kept, and
    the old folder with it."""
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}{_OLD_INFIX}", suffix=_WORK_SUFFIX, dir=target.parent))
    os.rename(target, old / "old")
    try:
        os.rename(work, target)
    except BaseException:
        os.rename(old / "old", target)  # put the old run back
        old.rmdir()
        raise
    manifest = results_manifest(old / "old") or set()
    for rel in _all_files(old / "old"):
        name = rel.rsplit("/", 1)[-1]
        if rel in manifest or (name.startswith(".") and name.endswith(".tmp")):
            (old / "old" / rel).unlink()
    for root, dirs, _files in os.walk(old, topdown=False):
        for d in dirs:
            try:
                (Path(root) / d).rmdir()
            except OSError:
                pass
    try:
        old.rmdir()
    except OSError:
        return old / "old"
    return None


