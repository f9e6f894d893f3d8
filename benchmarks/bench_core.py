"""The fast-core benchmarks (issue 6), printed as one table.  Not a test; run by hand on a quiet machine.

    python benchmarks/bench_core.py                       # everything (about 15-30 min)
    python benchmarks/bench_core.py --only fig5 n1 --repeats 5
    python benchmarks/bench_core.py --quick               # small sizes, one repeat: a smoke run

Sections (each row: what, value, unit, target):
* fig5     `cosim run scenarios/paper_fig5.toml --no-plot --quiet` against the plain-libsumo floor
           (benchmarks/libsumo_floor.py fig5: the same three cars, 5200 steps, twice, with
           getSpeed/getLeader/setSpeed), both as whole processes, interleaved; ratio <= 3.
* n1       one host on the driveline (Fig. 5's edacc variant, in process): the controller and
           plant (HostGroup.step), and the logging (row assembly, chunks handed to the parquet
           writer, its close), per step; <= 100 us.
* strings  one-lane 100 km motorway, N hosts behind a lead: whole runs for each N; the marginal
           cost per host-step is the slope of wall time against N (least squares) / steps, for
           - floor:    plain libsumo, getSpeed + getLeader + setSpeed per vehicle;
           - native:   SUMO's own ACC, no Python per vehicle;
           - sumo-acc: SUMO's ACC hosts through cosim's bridge, full logging (<= 1.2 x floor);
           - edacc:    EDACC on the driveline through cosim's bridge, full logging (<= 1.6 x floor);
           each run in a fresh process, timed inside it (SUMO start to writer close).
* calls    per-vehicle read time of the four getters of a step: libsumo's wrapper against the
           `_libsumo` functions the bridge binds (cosim.sumo.session.Calls).
* harness  the SUMO-free harness, N = 1000 on the driveline: us per host-step (<= 1), and the
           part outside HostGroup.step.
* memory   peak RSS of one process running N = 1000 edacc hosts for 600 s with full logging
           (< 1.5 GiB), and for 1200 s (< +10 %).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
PY = sys.executable
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}

STRING_TOML = """
[scenario]
name = "bench-string"
network = "motorway"
duration = {duration}
log_every = 1

[hosts]
count = {n}
speed = 20.0
set_speed = 25.0
gap = 35.0

[lead]
speed = 20.0
gap = 35.0
length = 4.3

[variants.v]
controller = "{controller}"
"""
LONG = dict(length=100_000.0, lanes=1)  # the one-lane motorway a string of 1000 fits on
# --clock: what the in-process timers (n1, harness) read; cpu: every thread of the process; thread: the calling one
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time, "thread": time.thread_time}


# ----------------------------------------------------------------------------- single runs (child processes)


def _as_a_worker() -> None:
    """Import what a worker has imported before it starts (its parent did, before the fork)."""
    import importlib

    from cosim.runner import WORKER_MODULES

    for m in WORKER_MODULES:
        importlib.import_module(m)


def one_cosim(controller: str, n: int, steps: int) -> dict:
    """One bridge run of a string on the long motorway, in this process: wall s, peak RSS."""
    import resource

    from cosim.results.writer import LogWriter
    from cosim.scenario.model import load
    from cosim.sumo.bridge import CoSimulation, SumoSession, sumo_args
    from cosim.road.networks import network

    _as_a_worker()
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "s.toml"
        f.write_text(STRING_TOML.format(n=n, duration=steps * 0.1, controller=controller))
        sc = load(f)
        net = network("motorway", **LONG)
        t0, c0 = time.perf_counter(), time.process_time()
        cs = CoSimulation(sc, sc.variant("v"), Path(d) / "w", net=net)
        writer = LogWriter(Path(d) / "log", formats=("parquet",), scratch=True)  # as a worker writes its part
        with SumoSession(sumo_args(sc, net, cs.additional_file())) as s:
            res = cs.run(s, writer)
        writer.close(complete=res.complete)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        assert res.complete and not res.collisions, res
    return {"wall": wall, "cpu": cpu, "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}


def one_floor(kind: str, n: int, steps: int) -> dict:
    import libsumo_floor

    from cosim.road.networks import network

    net = network("motorway", **LONG)
    import libsumo  # noqa: F401  (imported before the clocks start, as in one_cosim's run)

    c0 = time.process_time()
    wall = libsumo_floor.run(str(net.net_file), libsumo_floor.string_cars(n), steps, native=kind == "native")
    return {"wall": wall, "cpu": time.process_time() - c0}


def child(kind: str, n: int, steps: int) -> dict:
    """Run one measurement in a fresh process (libsumo holds one simulation per process)."""
    out = subprocess.run([PY, str(Path(__file__)), "--child", kind, str(n), str(steps)], env=ENV,
                         capture_output=True, text=True, cwd=str(HERE))
    if out.returncode != 0:
        raise RuntimeError(f"{kind} N={n}: {out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- sections


def bench_fig5(repeats: int) -> list[tuple]:
    from cosim.scenario.model import load
    from cosim.road.networks import network

    sc = load(ROOT / "scenarios" / "paper_fig5.toml")
    net = network(sc.network, sc.zones)  # built and cached before anything is timed
    # cosim's modules byte-compiled once, as an installed package has them: with PYTHONDONTWRITEBYTECODE
    # set (as on the project's machines) every process would compile them from source again (about
    # 0.08 CPU-s in the parent alone), which the floor (libsumo, installed) never pays
    subprocess.run([PY, "-m", "compileall", "-q", str(ROOT / "cosim")], env=ENV, check=True, capture_output=True)
    cosim_t, floor_t = [], []
    with tempfile.TemporaryDirectory() as d:
        for _ in range(repeats):  # interleaved
            t = time.perf_counter()
            subprocess.run([PY, "-m", "cosim", "run", str(ROOT / "scenarios" / "paper_fig5.toml"), "--no-plot", "--overwrite",
                            "--quiet", "--out", str(Path(d) / "fig5")], env=ENV, check=True, cwd=str(ROOT))
            cosim_t.append(time.perf_counter() - t)
            t = time.perf_counter()
            subprocess.run([PY, str(HERE / "libsumo_floor.py"), "fig5", str(net.net_file)], env=ENV, check=True,
                           capture_output=True)
            floor_t.append(time.perf_counter() - t)
    c, f = statistics.median(cosim_t), statistics.median(floor_t)
    return [("fig5: cosim run (both variants)", c, "s", ""), ("fig5: libsumo floor (same cars and steps, twice)", f, "s", ""),
            ("fig5: cosim / floor", c / f, "x", "<= 3")]


def bench_n1(clock: str = "wall") -> list[tuple]:
    """Fig. 5's edacc variant in this process, with timers around the controller+plant and the logging.

    `clock` "cpu": the timers read time.process_time (this process's CPU time, every thread: the
    parquet writer's thread too), for a loaded machine; "thread": time.thread_time (the stepping
    thread only)."""
    from cosim import hosts, logrows
    from cosim.results.writer import LogWriter
    from cosim.prewarm import warm_kernels
    from cosim.scenario.model import load
    from cosim.sumo.bridge import CoSimulation, SumoSession, sumo_args

    now = CLOCKS[clock]
    spent = {"control": 0.0, "log": 0.0}

    def timed(fn, key):
        def wrapper(*a, **kw):
            t = now()
            try:
                return fn(*a, **kw)
            finally:
                spent[key] += now() - t
        return wrapper

    _as_a_worker()
    sc = load(ROOT / "scenarios" / "paper_fig5.toml")
    # the kernels loaded first (before the timers go in), as `cosim run` does in its parent before
    # the workers start (cosim.prewarm.warm_kernels); reported apart: a one-off per process
    t = now()
    warm_kernels(sc, ["edacc"])
    warm = now() - t
    patches = [(hosts.HostGroup, "step", "control"), (logrows.LogRows, "record", "log"),
               (logrows.LogRows, "complete", "log"), (logrows.LogRows, "flush", "log"),
               (logrows.Motion, "advance", "log"), (logrows.Motion, "track", "log")]
    saved = [(cls, name, getattr(cls, name)) for cls, name, _ in patches]
    for cls, name, key in patches:
        setattr(cls, name, timed(getattr(cls, name), key))
    try:
        with tempfile.TemporaryDirectory() as d:
            cs = CoSimulation(sc, sc.variant("edacc"), Path(d) / "w")
            writer = LogWriter(Path(d) / "log", formats=("parquet",), scratch=True)  # as a worker writes its part
            with SumoSession(sumo_args(sc, cs.net, cs.additional_file())) as s:
                t0 = now()
                res = cs.run(s, writer)
                wall = now() - t0
            t = now()
            writer.close(complete=res.complete)
            spent["log"] += now() - t
    finally:
        for cls, name, fn in saved:
            setattr(cls, name, fn)
    k = cs.n_steps
    ctrl, log = spent["control"] / k * 1e6, spent["log"] / k * 1e6
    return [("n1: controller + plant (HostGroup.step)", ctrl, "us/step", ""),
            ("n1: logging (rows, chunks, parquet writer)", log, "us/step", ""),
            ("n1: controller + plant + logging", ctrl + log, "us/step", "<= 100"),
            (f"n1: whole bridge step (SUMO included, {clock} time)", wall / k * 1e6, "us/step", ""),
            ("n1: loading the kernels once (cosim.prewarm.warm_kernels, before the run)", warm, "s", "")]


def bench_strings(sizes: list[int], steps: int, repeats: int, clock: str = "wall") -> list[tuple]:
    """`clock` "cpu": the slopes of the process's CPU time (every thread), for a loaded machine."""
    import numpy as np

    kinds = ("floor", "native", "sumo-acc", "edacc")
    walls = {(k, n): [] for k in kinds for n in sizes}
    for _ in range(repeats):
        for n in sizes:
            for k in kinds:  # interleaved
                walls[k, n].append(child(k, n, steps)["cpu" if clock == "thread" else clock])
    slope = {}
    for k in kinds:
        t = np.array([statistics.median(walls[k, n]) for n in sizes])
        slope[k] = np.polyfit(np.array(sizes, float), t, 1)[0] / steps * 1e6  # us per host-step
    rows = [(f"strings: {k} marginal (N = {sizes[0]}..{sizes[-1]}, {steps} steps, {clock} time)", slope[k],
             "us/host-step", "")
            for k in kinds]
    rows += [("strings: edacc / floor", slope["edacc"] / slope["floor"], "x", "<= 1.6"),
             ("strings: sumo-acc via cosim / floor", slope["sumo-acc"] / slope["floor"], "x", "<= 1.2"),
             ("strings: edacc / native ACC", slope["edacc"] / slope["native"], "x", ""),
             ("strings: sumo-acc via cosim / native ACC", slope["sumo-acc"] / slope["native"], "x", "")]
    for n in sizes:
        rows.append((f"strings: N={n} {clock} (floor / native / sumo-acc / edacc)",
                     " / ".join(f"{statistics.median(walls[k, n]):.2f}" for k in kinds), "s", ""))
    return rows


def bench_calls(n: int = 300, repeats: int = 200) -> list[tuple]:
    """Read time per vehicle of getSpeed, getLeader, getLaneID, getDistance: wrapper vs _libsumo."""
    out = child("calls", n, repeats)
    return [("calls: 4 reads via libsumo.vehicle (wrapper)", out["wrapper"], "us/vehicle", ""),
            ("calls: 4 reads via _libsumo (cosim)", out["direct"], "us/vehicle", ""),
            ("calls: saved by _libsumo", 1 - out["direct"] / out["wrapper"], "fraction", "")]


def one_calls(n: int, repeats: int) -> dict:
    import libsumo
    import libsumo_floor

    from cosim.road.networks import network

    net = network("motorway", **LONG)
    with tempfile.TemporaryDirectory() as d:
        add = os.path.join(d, "a.xml")
        Path(add).write_text(libsumo_floor.VTYPES)
        libsumo_floor._start(libsumo, str(net.net_file), add)
        libsumo.route.add("r", ["mw0", "mw1", "mw2", "mw3"])
        ids = []
        for vid, pos, lane, v in libsumo_floor.string_cars(n):
            libsumo.vehicle.add(vid, "r", typeID="car", depart="now", departPos=f"{pos:.3f}", departSpeed=str(v))
            ids.append(vid)
        libsumo.simulationStep()
        V, L = libsumo.vehicle, libsumo._libsumo
        wrapped = (V.getSpeed, V.getLaneID, V.getDistance)
        direct = (L.vehicle_getSpeed, L.vehicle_getLaneID, L.vehicle_getDistance)

        def read(fns, leader):
            t = time.perf_counter()
            for _ in range(repeats):
                for f in fns:
                    list(map(f, ids))
                [leader(v, 150.0) for v in ids]
            return (time.perf_counter() - t) / repeats / len(ids) * 1e6

        w = min(read(wrapped, V.getLeader) for _ in range(3))
        dd = min(read(direct, L.vehicle_getLeader) for _ in range(3))
        libsumo.close()
    return {"wrapper": w, "direct": dd}


def bench_harness(n: int, duration: float, clock: str = "wall") -> list[tuple]:
    """`clock` "cpu": time.process_time instead of time.perf_counter."""
    from cosim import hosts
    from cosim.harness import StringRun, simulate
    from cosim.profiles import Piecewise

    now = CLOCKS[clock]
    spent = [0.0]
    step = hosts.HostGroup.step

    def timed(self, m, dt):
        t = now()
        try:
            return step(self, m, dt)
        finally:
            spent[0] += now() - t

    run = StringRun(lead=Piecewise(20.0), duration=duration, n_hosts=n, plant="driveline", v_set=25.0)
    simulate(StringRun(lead=Piecewise(20.0), duration=1.0, n_hosts=n))  # warm-up (a numba kernel compiles)
    hosts.HostGroup.step = timed
    try:
        t = now()
        simulate(run)
        wall = now() - t
    finally:
        hosts.HostGroup.step = step
    hs = n * round(duration / run.dt)
    return [(f"harness: N={n} driveline ({clock} time)", wall / hs * 1e6, "us/host-step", "<= 1"),
            (f"harness: N={n} outside HostGroup.step", (wall - spent[0]) / hs * 1e6, "us/host-step", "")]


def bench_memory(n: int, durations: tuple[float, float]) -> list[tuple]:
    rss = [child("memory", n, round(d / 0.1))["rss"] for d in durations]
    gib = [r / 2 ** 30 for r in rss]
    return [(f"memory: peak RSS N={n}, {durations[0]:g} s, full logging", gib[0], "GiB", "< 1.5"),
            (f"memory: peak RSS N={n}, {durations[1]:g} s", gib[1], "GiB", ""),
            ("memory: growth when the duration doubles", gib[1] / gib[0] - 1, "fraction", "< 0.10")]


# ----------------------------------------------------------------------------- table


def table(rows: list[tuple]) -> str:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    cells = [("what", "value", "unit", "target")] + [(r[0], fmt(r[1]), r[2], r[3]) for r in rows]
    w = [max(len(c[i]) for c in cells) for i in range(4)]
    lines = [f"| {c[0]:<{w[0]}} | {c[1]:>{w[1]}} | {c[2]:<{w[2]}} | {c[3]:<{w[3]}} |" for c in cells]
    lines.insert(1, f"|{'-' * (w[0] + 2)}|{'-' * (w[1] + 1)}:|{'-' * (w[2] + 2)}|{'-' * (w[3] + 2)}|")
    return "\n".join(lines)


SECTIONS = ("fig5", "n1", "strings", "calls", "harness", "memory")


def _loop() -> None:
    s = 0
    for i in range(1_000_000):
        s += i


def python_speed() -> float:
    """ms for a million-iteration pure-Python loop, the fastest of 3: the machine's Python speed, printed
    with the table so that tables taken on different machines can be compared (the eleventh session's
    machine took 116-170 ms, and its cosim figures were 4-5 times those of the tenth session's)."""
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        _loop()
        best = min(best, time.perf_counter() - t)
    return best * 1e3


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or "unknown CPU"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repeats (fig5, strings); medians")
    ap.add_argument("--sizes", type=int, nargs="+", default=[30, 100, 300, 1000])
    ap.add_argument("--steps", type=int, default=600, help="steps of each string run")
    ap.add_argument("--quick", action="store_true", help="small sizes and one repeat (a smoke run)")
    ap.add_argument("--clock", choices=("wall", "cpu", "thread"), default="wall",
                    help="strings: fit wall time (a quiet machine) or the runs' CPU time (a loaded one); "
                         "n1, harness: what their timers read (thread: the stepping thread's CPU time)")
    ap.add_argument("--child", nargs=3, metavar=("KIND", "N", "STEPS"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        kind, n, steps = a.child[0], int(a.child[1]), int(a.child[2])
        if kind in ("floor", "native"):
            out = one_floor(kind, n, steps)
        elif kind == "calls":
            out = one_calls(n, steps)
        elif kind == "memory":
            out = one_cosim("edacc", n, steps)
        else:
            out = one_cosim(kind, n, steps)
        print(json.dumps(out))
        return 0
    if a.quick:
        a.repeats, a.sizes, a.steps = 1, [30, 100], 100
    rows: list[tuple] = []
    started = time.time()
    speed_before = python_speed()
    for s in a.only:
        print(f"running {s} ...", file=sys.stderr, flush=True)
        if s == "fig5":
            rows += bench_fig5(a.repeats)
        elif s == "n1":
            rows += bench_n1(a.clock)
        elif s == "strings":
            rows += bench_strings(a.sizes, a.steps, a.repeats, a.clock)
        elif s == "calls":
            rows += bench_calls()
        elif s == "harness":
            rows += bench_harness(100 if a.quick else 1000, 10.0 if a.quick else 60.0, a.clock)
        elif s == "memory":
            rows += bench_memory(100 if a.quick else 1000, (20.0, 40.0) if a.quick else (600.0, 1200.0))
    import platform

    print(f"cosim fast-core benchmarks: {platform.node()}, {os.cpu_count()} cores ({_cpu_model()}), Python "
          f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f} at the end, {time.time() - started:.0f} s; "
          f"a 1e6-iteration Python loop took {speed_before:.0f} ms before and {python_speed():.0f} ms after")
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
