"""Worker processes: one per task, started fast, stopped by a signal to the parent alone, and
never outliving the parent.

    with StopSignals() as stop:
        done = run_tasks([Task("acc", fn, (sc, "acc")), ...], jobs=2, stop=stop, on_progress=cb)
    done.results["acc"].value, done.signal

`fn` runs in the worker as ``fn(*args, progress=report)`` and returns a picklable dict;
``report(k, n)`` sends progress to the parent, which calls ``on_progress(key, k, n)``.  Without
`on_progress` the worker gets ``progress=None``, and sends nothing: no message wakes the parent.

**Start method.**  Measured with benchmarks/bench_startup.py: `cosim run` of Fig. 5 cut to 1 s
(10 steps, both variants, no plots), 9 repeats interleaved, on the project's 2-core machine
while other jobs kept its load average at 8-10 (so the wall times are inflated; the CPU time
of the whole process tree is the steadier number):

    start method   wall median   CPU (parent + workers)
    fork               4.2 s         1.8 s     the workers inherit numpy, pyarrow, cosim
    forkserver         5.0 s         -         (the server's CPU is not counted)
    spawn              6.4 s         2.8 s     a fresh interpreter per worker, importing all again
    before (spawn, a SyncManager, a progress thread): 6.7 s, 2.9 s

Decision: **fork on Linux**, when the parent is clean.  The parent never imports libsumo (only
the bridge does, in the worker, when SUMO starts), holds no TraCI connection (it imports the traci
package for its workers, and opens nothing), and it runs no thread at that moment: the
runner has no manager, no queue feeder and no progress thread.  The modules the workers need
(numpy, pyarrow, the bridge and controllers without libsumo) are imported once in the parent
before the fork, so a worker only adds libsumo itself (pandas is never imported in a worker: the
summary and the string metrics are computed without it).  Even libsumo's shared library is loaded
before the fork, by a thread while the kernels warm up (dlopen only, no import:
cosim.sumo.session.preload_library), so that a worker's `import libsumo` costs about 0.05 s instead
of 0.14.  If libsumo is loaded or another thread
runs (cosim used as a library inside a threaded program), and on every other system, the
runner uses spawn.  ``COSIM_START_METHOD=spawn|forkserver|fork`` overrides the choice.

**Signals.**  Inside :class:`StopSignals`, SIGINT, SIGTERM and SIGHUP to the parent are caught.
The first one is forwarded as SIGINT to every live worker (a scheduler or ``kill`` signals the
parent alone, not its group), no new worker starts, and the workers stop at their next step
(the bridge turns the KeyboardInterrupt into an incomplete result).  A worker still alive
:data:`GRACE` s later is killed.  The caller reads ``stop.signum`` and exits with 128 + it.
In a worker, the first SIGINT/SIGTERM/SIGHUP raises KeyboardInterrupt and later ones are
ignored, so that a Ctrl-C sent to the whole group (parent and workers get one each, and the
parent forwards another) cannot interrupt the worker while it closes its log.

**Dying with the parent.**  Each worker asks the kernel for a SIGTERM when its parent dies
(``prctl(PR_SET_PDEATHSIG)``, Linux) and also runs a watchdog thread that polls
``os.getppid()`` (the fallback everywhere else); the SIGTERM stops it like a SIGINT.  A worker
whose parent is gone deletes its task's ``orphan_cleanup`` folders and exits.

**Nothing left behind.**  No resource tracker, manager or queue: each worker has one pipe to
the parent, and the parent waits on the pipes and the process sentinels in its main thread.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import shutil
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from multiprocessing import connection as mp_connection

from .stepgc import frozen_while_inside, start_up

GRACE = 10.0  # s a stopped worker gets before it is killed
WATCH_PERIOD = 0.5  # s between two checks of the watchdog thread
HARD_EXIT_AFTER = 10.0  # s after its parent died: a worker stuck in C code exits anyway
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))
_PR_SET_NAME = 15  # <linux/prctl.h>
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class Task:
    key: str  # the name the result is reported under (a variant)
    fn: Callable[..., dict]  # a module-level function (picklable for spawn)
    args: tuple = ()
    # folders the worker deletes if its parent died: the first with all it holds (its own
    # output), the others only when empty (shared folders; the last worker out removes them)
    orphan_cleanup: tuple[str, ...] = ()


@dataclass(frozen=True)
class Finished:
    key: str
    value: dict | None  # what fn returned; None when it raised or the worker died
    error: str = ""  # why there is no value: one line
    traceback: str = ""  # for an exception in fn (a bug), "" otherwise
    interrupted: bool = False  # stopped by a signal, not failed


@dataclass
class Done:
    results: dict[str, Finished] = field(default_factory=dict)
    signal: int | None = None


# ------------------------------------------------------------------------------ start method


def start_method(preload: Sequence[str] = ()) -> str:
    """The start method for the workers (see the module doc for the measurement behind it).

    For fork, the modules in `preload` are imported first, so that every worker inherits them."""
    env = os.environ.get("COSIM_START_METHOD", "").strip()
    if env:
        if env not in mp.get_all_start_methods():
            raise ValueError(f"COSIM_START_METHOD={env!r}: expected one of {', '.join(mp.get_all_start_methods())}")
        return env
    if not sys.platform.startswith("linux") or not _clean_for_fork():
        return "spawn"
    import importlib

    for name in preload:
        importlib.import_module(name)
    return "fork" if _clean_for_fork() else "spawn"


def _clean_for_fork() -> bool:
    return "libsumo" not in sys.modules and not _traci_connected() and threading.active_count() == 1


def _traci_connected() -> bool:
    """Whether this process holds a TraCI connection (a socket that forked workers would share).  traci
    imported without one is no obstacle: the runner's parent imports it for its workers
    (cosim.sumo.session.preload_library).  A traci without the registry of traci 1.28
    (traci.connection._connections) counts as connected."""
    traci = sys.modules.get("traci")
    if traci is None:
        return False
    connections = getattr(sys.modules.get("traci.connection"), "_connections", None)
    return not isinstance(connections, dict) or bool(connections)


# ----------------------------------------------------------------------------------- signals


class StopSignals:
    """Catch SIGINT, SIGTERM and SIGHUP while in the block: remember the first, and forward a
    SIGINT to every worker registered in :attr:`workers`.  Outside the main thread (where
    handlers cannot be set) it does nothing."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.at: float | None = None  # time.monotonic() of the first signal
        self.workers: dict[str, int] = {}  # key -> pid of the live workers
        self._pid = os.getpid()
        self._old: dict[int, object] = {}

    @property
    def active(self) -> bool:
        """The handlers are set (in the main thread, inside the block)."""
        return bool(self._old)

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old = {}

    def _handle(self, signum, frame) -> None:
        if os.getpid() != self._pid:  # a forked worker before it set its own handlers
            _worker_stop(signum, frame)
            return
        if self.signum is None:
            self.signum, self.at = signum, time.monotonic()
        for pid in list(self.workers.values()):
            try:
                os.kill(pid, signal.SIGINT)
            except ProcessLookupError:
                pass


def _worker_stop(signum, frame) -> None:
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    raise KeyboardInterrupt


# ----------------------------------------------------------------------------------- workers


def _die_with_parent(parent_pid: int, name: str) -> None:
    """PDEATHSIG and the watchdog (module doc); on Linux the process is also named `name` in
    ps and top (``/proc/PID/comm``, 15 bytes at most)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
            libc.prctl(_PR_SET_NAME, ctypes.c_char_p(name.encode("utf-8", "replace")[:15]), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog below still works
    threading.Thread(target=_watchdog, args=(parent_pid,), name="cosim-watchdog", daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def _watchdog(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(WATCH_PERIOD)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(HARD_EXIT_AFTER)
    os._exit(1)


def _orphan_cleanup(folders: Sequence[str]) -> None:
    for i, d in enumerate(folders):
        try:
            if i == 0:
                shutil.rmtree(d, ignore_errors=True)
            else:
                os.rmdir(d)
        except OSError:
            pass


def _set_blocked(blocked: bool) -> None:
    """Block or unblock the stop signals in this thread (where the system can)."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_BLOCK if blocked else signal.SIG_UNBLOCK, STOP_SIGNALS)


def _worker_main(conn, task: Task, parent_pid: int | None, close_fds: Sequence[int], report: bool = True) -> None:
    # The stop signals arrive blocked (run_tasks blocks them around the start, and the mask
    # survives fork and exec): one sent while this process started waits until the handlers
    # below are set, and then stops the task like any other.
    for s in STOP_SIGNALS:
        signal.signal(s, _worker_stop)
    if parent_pid is None:  # forkserver: the parent is the server, which ends with the run's process
        parent_pid = os.getppid()
    _die_with_parent(parent_pid, f"cosim-{task.key}")
    for fd in close_fds:  # fork: the parent's ends of the other workers' pipes
        try:
            os.close(fd)
        except OSError:
            pass

    def progress(k: int, n: int) -> None:
        try:
            conn.send(("progress", k, n))
        except OSError:
            pass  # the parent is gone; the watchdog stops us

    try:
        try:
            _set_blocked(False)
            msg = ("result", task.fn(*task.args, progress=progress if report else None))
        except KeyboardInterrupt:
            msg = ("error", "interrupted", "", True)
        except BaseException as e:  # noqa: BLE001 - reported to the parent, which records it
            msg = ("error", f"{type(e).__name__}: {e}".splitlines()[0], traceback.format_exc(), False)
        if os.getppid() != parent_pid:
            _orphan_cleanup(task.orphan_cleanup)
            return
        try:
            conn.send(msg)
        except OSError:
            _orphan_cleanup(task.orphan_cleanup)
    except KeyboardInterrupt:  # a stop signal while reporting: the parent records a dead worker
        pass
    finally:
        conn.close()


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"the worker process was killed by {name}"
    return f"the worker process ended with exit code {exitcode} without a result"


def run_tasks(tasks: Sequence[Task], jobs: int, *, stop: StopSignals, method: str | None = None,
              preload: Sequence[str] = (), on_progress: Callable[[str, int, int], None] | None = None,
              grace: float = GRACE, warm: Callable[[], None] | None = None) -> Done:
    """Run every task in a worker process of its own, at most `jobs` at once; return when all
    have ended.  A task that raised, or whose worker died, gets a :class:`Finished` with its
    error; the others are unaffected.  After a stop signal, the tasks not started yet are
    reported as interrupted.  `preload`: the modules the workers import, imported before they
    start (fork: by this process; forkserver: by the server).  `warm`: with fork, called once
    before the first worker starts, so that what it loads (compiled kernels) is inherited by
    every worker instead of loaded again in each."""
    # The start-up (the workers' modules, the kernels) with the collector off, and what it made frozen
    # at its end (cosim.stepgc.start_up): it lives as long as the process, and collecting it cost the
    # parent of a Fig. 5 run 0.03 s (80 collections, a full one among them; tenth session).  Frozen,
    # the parent's objects are also never walked (and written, copying every page on write) by a
    # forked worker's collections: one full collection in each Fig. 5 worker copied about 2,300 pages,
    # 9 MB (fifth session).  They are released at the end only if the caller had frozen nothing itself
    # (cosim.stepgc.frozen_while_inside; the cosim command freezes its own start-up: cosim.cli.cmd_run).
    # An error is no exception (a failed warm-up, a bad COSIM_START_METHOD).
    with frozen_while_inside():
        return _run_tasks(tasks, jobs, stop, method, preload, on_progress, grace, warm)


def _run_tasks(tasks: Sequence[Task], jobs: int, stop: StopSignals, method: str | None, preload: Sequence[str],
               on_progress: Callable[[str, int, int], None] | None, grace: float,
               warm: Callable[[], None] | None) -> Done:
    with start_up():
        method = method or start_method(preload)
        if method == "fork" and warm is not None and tasks:
            warm()
    ctx = mp.get_context(method)
    if method == "forkserver" and preload:
        ctx.set_forkserver_preload(list(preload))
    todo = list(tasks)
    live: dict[str, tuple] = {}  # key -> (process, reader)
    done = Done()

    def record(key: str, msg) -> None:
        if msg[0] == "progress":
            if on_progress is not None:
                on_progress(key, msg[1], msg[2])
        elif msg[0] == "result":
            done.results[key] = Finished(key, msg[1])
        elif msg[0] == "error":
            done.results[key] = Finished(key, None, msg[1], msg[2], interrupted=msg[3])

    def drain(key: str, reader) -> None:
        try:
            while reader.poll():
                record(key, reader.recv())
        except (EOFError, OSError):
            pass

    try:
        while todo or live:
            while todo and len(live) < jobs and stop.signum is None:
                task = todo.pop(0)
                reader, writer = ctx.Pipe(duplex=False)
                inherited = [r.fileno() for _, r in live.values()] + [reader.fileno()] if method == "fork" else []
                parent = None if method == "forkserver" else os.getpid()
                p = ctx.Process(target=_worker_main, args=(writer, task, parent, inherited, on_progress is not None),
                                name=f"cosim-{task.key}")
                blocking = stop.active
                if blocking:  # until the worker is registered for forwarding (see _worker_main)
                    _set_blocked(True)
                try:
                    p.start()
                    live[task.key] = (p, reader)
                    stop.workers[task.key] = p.pid
                finally:
                    if blocking:
                        _set_blocked(False)
                writer.close()
                if stop.signum is not None:  # the signal came while this one started
                    os.kill(p.pid, signal.SIGINT)
            if stop.signum is not None:
                for task in todo:
                    done.results[task.key] = Finished(task.key, None, "not started: interrupted", interrupted=True)
                todo = []
            handles = [h for p, r in live.values() for h in (p.sentinel, r)]
            if handles:
                mp_connection.wait(handles, timeout=0.25)
            for key, (p, reader) in list(live.items()):
                drain(key, reader)
                if p.is_alive():
                    continue
                p.join()
                drain(key, reader)
                reader.close()
                del live[key]
                stop.workers.pop(key, None)
                if key not in done.results:
                    done.results[key] = Finished(key, None, _death(p.exitcode), interrupted=stop.signum is not None)
            if stop.signum is not None and live and time.monotonic() - stop.at > grace:
                for p, _ in live.values():
                    p.kill()
    finally:
        for key, (p, reader) in live.items():  # only on an error in this loop
            p.kill()
            p.join()
            reader.close()
            stop.workers.pop(key, None)
    done.signal = stop.signum
    return done
