"""Process life of a real `cosim run` child (issue 9): signals to the parent alone, SIGKILL of the
parent and of a worker.  Each test checks the processes (by the child's process group, read from
/proc) and the files: a readable log, the summary's "complete": false, no temporary files, the
other variant's results kept.  Linux only (/proc, PR_SET_PDEATHSIG)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from cosim.layout import COLUMN_NAMES

pytestmark = [pytest.mark.sumo, pytest.mark.slow,
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")]

ROOT = Path(__file__).resolve().parents[1]

LONG = """
[scenario]
name = "long"
network = "motorway"
duration = {duration}
log_every = 1
seed = 7

[hosts]
count = 2
speed_kmh = 10
set_speed_kmh = 60

[lead]
speed_kmh = 10  # slow enough to stay on the 12 km road for the whole run
gap = 30.0

[variants.edacc]
controller = "edacc"

[variants.sumo-acc]
controller = "sumo-acc"
"""


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def start(tmp_path: Path, *args: str, duration: float = 3000.0, out: Path | None = None) -> tuple:
    f = tmp_path / "long.toml"
    f.write_text(LONG.format(duration=duration))
    out = out or tmp_path / "o"
    # a session of its own: the run's processes are exactly its process group, and a signal
    # from this test reaches the parent alone, as `kill PID` or a scheduler sends it
    p = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(f), "--out", str(out), "--no-plot", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         cwd=tmp_path, env=_env())
    return p, out


def _stat(pid: str) -> tuple[str, int, int] | None:
    """(state, ppid, process group) of a process, None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1]), int(fields[2])


def group(pgid: int) -> list[int]:
    """Live (not zombie) processes of a process group."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            st = _stat(d)
            if st is not None and st[2] == pgid and st[0] != "Z":
                out.append(int(d))
    return out


def workers(parent: int) -> dict[str, int]:
    """The worker processes of a cosim parent, by their name (cosim-<variant>)."""
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            st = _stat(d)
            if st is not None and st[1] == parent and st[0] != "Z":
                try:
                    out[Path(f"/proc/{d}/comm").read_text().strip()] = int(d)
                except OSError:
                    pass
    return out


def wait_running(p, names=("edacc", "sumo-acc")) -> dict[str, int]:
    """Wait until the variants `names` are stepping, and return the run's workers by name.

    Progress lines (not a terminal) show each variant's percentage, "-" before it started."""
    seen = ""
    while True:
        line = p.stderr.readline()
        seen += line
        assert line, f"the run ended early: {seen}"
        shown = dict(re.findall(r"(\S+) +(-|\d+%)", line.split(":", 1)[-1]))
        if all(shown.get(n, "-") != "-" for n in names):
            break
    time.sleep(0.5)  # let them step for a while
    return workers(p.pid)


def wait_gone(pgid: int, timeout: float) -> list[int]:
    deadline = time.time() + timeout
    while time.time() < deadline:
        left = group(pgid)
        if not left:
            return []
        time.sleep(0.05)
    return group(pgid)


def no_temporaries(tmp_path: Path) -> None:
    """Nothing hidden or temporary anywhere under the test's folder."""
    for root, dirs, files in os.walk(tmp_path):
        for n in dirs + files:
            assert not (n.endswith(".tmp") or n.startswith(".parts") or ".cosim-" in n), Path(root) / n


def check_stopped(tmp_path: Path, out: Path, signame: str) -> dict:
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and s["stopped_by"] == signame and s["failed"] == []
    df = pd.read_parquet(out / "log.parquet")
    assert list(df.columns) == list(COLUMN_NAMES)
    assert set(df.variant) == {"edacc", "sumo-acc"}  # both variants' partial logs are kept
    assert 0 < df.t.max() < 3000.0
    for v in ("edacc", "sumo-acc"):
        assert s["variants"][v]["complete"] is False and 0 < s["variants"][v]["steps"] < 30000
        assert set(s["variants"][v]["hosts"]) == {"host0", "host1"}
    assert pq_complete_flag(out / "log.parquet") == b"false"
    no_temporaries(tmp_path)
    return s


def pq_complete_flag(path: Path) -> bytes:
    import pyarrow.parquet as pq

    return (pq.ParquetFile(path).metadata.metadata or {})[b"cosim.complete"]


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_to_the_parent_alone_stops_every_worker(tmp_path, sig, code):
    p, out = start(tmp_path)
    wait_running(p)
    t0 = time.time()
    os.kill(p.pid, sig)  # the parent only, not its group
    _, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    assert time.time() - t0 < 30  # the workers stopped at their next step, not at t = 3000 s
    assert "incomplete" in err and "Traceback" not in err
    assert wait_gone(p.pid, 5.0) == []
    check_stopped(tmp_path, out, signal.Signals(sig).name)


def test_sigkill_of_the_parent_takes_the_workers_with_it(tmp_path):
    p, out = start(tmp_path)
    w = wait_running(p)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    assert wait_gone(p.pid, 5.0) == [], f"left running: {w}"
    # the orphaned workers deleted their partial parts: no temporary file is left, and the
    # results folder the run created is empty (a later run may use it)
    no_temporaries(tmp_path)
    assert not out.exists() or list(out.iterdir()) == []
    assert [x.name for x in tmp_path.iterdir() if x.name not in ("long.toml", "o")] == []


def test_sigkill_of_a_worker_fails_that_variant_only(tmp_path):
    # edacc costs several times what sumo-acc does per step: it is still running when killed
    p, out = start(tmp_path, duration=600.0)
    w = wait_running(p, names=("edacc",))
    os.kill(w["cosim-edacc"], signal.SIGKILL)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 1, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("error: variant edacc failed") and "SIGKILL" in line and "long.toml" not in line
    assert "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and s["failed"] == ["edacc"]
    assert "killed by SIGKILL" in s["variants"]["edacc"]["error"]
    assert s["variants"]["sumo-acc"]["complete"] is True and "error" not in s["variants"]["sumo-acc"]
    df = pd.read_parquet(out / "log.parquet")
    assert set(df.variant) == {"sumo-acc"}  # the killed worker's part was lost, the other kept
    assert df.t.max() == pytest.approx(600.0 - 0.1)
    no_temporaries(tmp_path)
    assert wait_gone(p.pid, 5.0) == []


def test_a_second_run_into_the_same_folder_is_refused(tmp_path):
    p, out = start(tmp_path)
    wait_running(p)
    f = tmp_path / "long.toml"
    q = subprocess.run([sys.executable, "-m", "cosim", "run", str(f), "--out", str(out), "--overwrite"],
                       capture_output=True, text=True, cwd=tmp_path, env=_env(), timeout=120)
    assert q.returncode == 2
    assert q.stderr.count("\n") == 1 and "another cosim run" in q.stderr and "Traceback" not in q.stderr
    os.kill(p.pid, signal.SIGINT)
    p.communicate(timeout=60)
    assert p.returncode == 130
    check_stopped(tmp_path, out, "SIGINT")  # the first run was not disturbed


def test_interrupted_overwrite_keeps_the_old_results(tmp_path):
    out = tmp_path / "o"
    p, _ = start(tmp_path, duration=2.0, out=out)
    p.communicate(timeout=120)
    assert p.returncode == 0
    before = {f.name: f.read_bytes() for f in out.iterdir() if f.is_file()}
    p, _ = start(tmp_path, "--overwrite", out=out)
    wait_running(p)
    os.kill(p.pid, signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143 and "kept" in err, err
    assert {f.name: f.read_bytes() for f in out.iterdir() if f.is_file()} == before
    inc = tmp_path / "o.incomplete"
    check_stopped(tmp_path, inc, "SIGTERM")


def test_a_variant_s_worker_never_imports_pandas(tmp_path):
    # issue 6: a worker streams its summary, events, host warnings and string metrics without pandas
    # (pyarrow's to_numpy imports it: 0.2 s of every worker's start-up; cosim.results.arrow_numpy),
    # and, after the parent's warm-up, without numpy.ma (numpy 2's np.unique imports it: 0.01 s;
    # cosim.results.string_summary._unique)
    f = tmp_path / "long.toml"
    f.write_text(LONG.format(duration=3.0))
    code = f"""
import sys
from cosim import prewarm
from cosim.scenario.model import load
from cosim.runner import run_variant_to_parquet
sc = load({str(f)!r})
prewarm.warm_kernels(sc, ["edacc", "sumo-acc"])
outs = [run_variant_to_parquet(sc, v, {str(tmp_path)!r} + "/" + v) for v in ("edacc", "sumo-acc")]
print([o["complete"] for o in outs], [o["summary"]["warnings"]["count"] for o in outs], "pandas" in sys.modules,
      "numpy.ma" in sys.modules)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=_env(),
                       timeout=300)
    assert r.stdout.strip().splitlines()[-1] == "[True, True] [0, 0] False False", r.stdout + r.stderr


def test_the_parent_stays_light_and_leaves_no_helper_process(tmp_path):
    # issue 6: without plots the parent imports neither pandas nor matplotlib (nor numpy.ma, which numba's
    # first call would import: cosim.prewarm._no_masked_arrays_yet), never libsumo, and on
    # cosim's own motorway none of the OSM networks' machinery (cosim.road.osm: 12 ms of imports), nor
    # sumolib for the checks (they read the network with the standard library: 0.03 s; sumolib comes in
    # with traci when the library preload imports it for the workers, printed first);
    # issue 9: no manager, resource tracker or worker outlives the run
    f = tmp_path / "long.toml"
    f.write_text(LONG.format(duration=2.0))
    code = f"""
import os, sys
from cosim.cli import main
from cosim.sumo import session
preload = session.preload_library
def watched():
    print(sorted(m for m in ("sumolib", "traci") if m in sys.modules))
    return preload()
session.preload_library = watched
rc = main(["run", {str(f)!r}, "--out", {str(tmp_path / "o")!r}, "--no-plot", "--quiet"])
def ppid(d):
    try:
        return open(f"/proc/{{d}}/stat").read().rsplit(")", 1)[1].split()[1]
    except OSError:
        return None
kids = [d for d in os.listdir("/proc") if d.isdigit() and ppid(d) == str(os.getpid())]
print(rc, sorted(m for m in ("pandas", "matplotlib", "libsumo", "cosim.road.osm", "numpy.ma") if m in sys.modules), kids)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=_env(),
                       timeout=300)
    assert r.stdout.split("\n")[:2] == ["[]", "0 [] []"], r.stdout + r.stderr
    no_temporaries(tmp_path)


GC_STATES = r"""
import gc, json, sys
from cosim.procs import StopSignals, Task, run_tasks

def state(progress=None):
    return [gc.isenabled(), gc.get_freeze_count() > 0]

if sys.argv[1] == "off":
    gc.disable()
if sys.argv[2] == "frozen":  # the caller froze objects itself (as the cosim command does)
    gc.freeze()
warm = []
with StopSignals() as stop:
    done = run_tasks([Task("a", state)], 1, stop=stop, method="fork", warm=lambda: warm.append(gc.isenabled()))
print(json.dumps({"warm": warm, "worker": done.results["a"].value, "after": [gc.isenabled(), gc.get_freeze_count() > 0]}))
"""


@pytest.mark.parametrize("frozen", ["frozen", "none"])
@pytest.mark.parametrize("collector", ["on", "off"])
def test_the_start_up_runs_without_the_collector_and_leaves_it_as_it_was(collector, frozen):
    # cosim.procs.run_tasks: the workers' modules and the kernels load with the collector off (the
    # Python docs' recipe for fork: disable early, freeze before the fork); the worker starts with
    # the parent's objects frozen and the collector as the caller had it, and so does the parent after,
    # its objects given back to the collector unless it had frozen some itself
    r = subprocess.run([sys.executable, "-c", GC_STATES, collector, frozen], capture_output=True, text=True,
                       env=_env(), timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    on = collector == "on"
    assert json.loads(r.stdout) == {"warm": [False], "worker": [on, True], "after": [on, frozen == "frozen"]}, r.stdout


PROGRESS = r"""
import json
from cosim.procs import StopSignals, Task, run_tasks

def count(progress=None):
    if progress is not None:
        for k in range(5):
            progress(k, 5)
    return progress is None

seen = []
with StopSignals() as stop:
    quiet = run_tasks([Task("a", count)], 1, stop=stop, method="fork")
    loud = run_tasks([Task("b", count)], 1, stop=stop, method="fork", on_progress=lambda *m: seen.append(list(m)))
print(json.dumps({"quiet": quiet.results["a"].value, "loud": loud.results["b"].value, "seen": seen}))
"""


def test_without_a_progress_callback_the_worker_reports_nothing():
    # cosim.procs.run_tasks: without on_progress (a --quiet run) the task gets progress=None and sends
    # no message (none wakes the parent); with it, every report reaches the callback
    r = subprocess.run([sys.executable, "-c", PROGRESS], capture_output=True, text=True, env=_env(), timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout) == {"quiet": True, "loud": False, "seen": [["b", k, 5] for k in range(5)]}, r.stdout


@pytest.mark.parametrize("quiet", [True, False])
def test_a_quiet_run_asks_its_workers_for_no_progress(quiet, tmp_path, monkeypatch):
    # cosim.runner._run_variants: --quiet prints no progress line, so run_tasks gets no callback (and
    # its workers send no message); otherwise the progress line's update
    from types import SimpleNamespace

    from cosim import runner
    from cosim.procs import Done
    from cosim.scenario.model import load

    seen = {}

    def fake_run_tasks(tasks, jobs, **kw):
        seen.update(kw)
        return Done()

    monkeypatch.setattr(runner, "run_tasks", fake_run_tasks)
    sc = load(ROOT / "scenarios" / "paper_fig5.toml")
    runner._run_variants(sc, ["acc"], SimpleNamespace(work=tmp_path), gui=False, jobs=1, quiet=quiet, stop=None)
    assert (seen["on_progress"] is None) == quiet


GC_BEFORE_FORK = r"""
import gc, os, sys
events = []
gc.callbacks.append(lambda phase, info: events.append(info["generation"]) if phase == "start" else None)
at_fork = []
os.register_at_fork(before=lambda: at_fork.append(list(events)) if not at_fork else None)
from cosim import cli
rc = cli.main(["run", sys.argv[1], "--out", sys.argv[2], "--no-plot", "--quiet"])
print(rc, len(at_fork[0]), at_fork[0].count(2), gc.get_freeze_count() > 0)
"""

FAILED_START = r"""
import gc, json, os, sys
from cosim.procs import StopSignals, Task, run_tasks

def boom():
    raise ValueError("the warm-up failed")

def idle(progress=None):
    return {}

errors = []
for how in ("warm", "method"):
    if how == "method":
        os.environ["COSIM_START_METHOD"] = "no-such-method"
    try:
        with StopSignals() as stop:
            run_tasks([Task("a", idle)], 1, stop=stop, method="fork" if how == "warm" else None, warm=boom)
    except ValueError as e:
        errors.append(str(e).split(":")[0])
print(json.dumps([errors, gc.get_freeze_count(), gc.isenabled()]))
"""


def test_a_start_up_that_fails_leaves_nothing_frozen():
    # cosim.procs.run_tasks: a warm-up that raises, or a bad COSIM_START_METHOD, gives the objects that
    # start_up froze back to the collector (a library caller goes on with its process)
    r = subprocess.run([sys.executable, "-c", FAILED_START], capture_output=True, text=True, env=_env(), timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout) == [["the warm-up failed", "COSIM_START_METHOD='no-such-method'"], 0, True], r.stdout


def test_a_run_s_parent_starts_its_workers_without_collecting_its_start_up(tmp_path):
    # cosim.stepgc.start_up over cosim.cli.cmd_run's imports and checks and over cosim.procs.run_tasks's
    # preload and warm-up: before the first worker is forked, no full collection and only a few young
    # ones (the few steps between the two blocks), where there were about 150, a full one among them;
    # the start-up stays frozen to the end of the run (the command froze its own: run_tasks releases
    # nothing), and is the collector's again once main returns (for a caller that goes on)
    f = tmp_path / "long.toml"
    f.write_text(LONG.format(duration=2.0))
    r = subprocess.run([sys.executable, "-c", GC_BEFORE_FORK, str(f), str(tmp_path / "o")], capture_output=True,
                       text=True, env=_env(), timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    rc, young, full, frozen = r.stdout.split()
    assert (rc, full, frozen) == ("0", "0", "False") and int(young) < 30, r.stdout


START_UP = r"""
import gc, json, sys
from cosim.stepgc import start_up

if sys.argv[1] == "off":
    gc.disable()
with start_up():
    inside = gc.isenabled()
    made = [[i] for i in range(1000)]  # tracked objects made inside
print(json.dumps([inside, gc.isenabled(), gc.get_freeze_count() >= 1000]))
"""


@pytest.mark.parametrize("collector", ["on", "off"])
def test_start_up_pauses_the_collector_and_freezes_what_it_made(collector):
    r = subprocess.run([sys.executable, "-c", START_UP, collector], capture_output=True, text=True, env=_env(),
                       timeout=60)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout) == [False, collector == "on", True], r.stdout
