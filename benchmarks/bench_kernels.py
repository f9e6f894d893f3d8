"""Per-component cost of one 0.1 s controller step, numba kernels against the numpy reference.

    python benchmarks/bench_kernels.py [--repeats 200] [--sizes 1 10 100 1000] [--no-startup]

For N = 1, 10, 100, 1000 hosts (trailing a lead at 20 m/s with spread speeds and gaps,
so that the laws and the gearbox are exercised) it times, in microseconds per step:

* `EDACC.step`: state machine + laws (numpy: EDACC(compiled=False));
* driveline `LLC`: DrivelineLLC.command / the llc_command kernel;
* driveline `plant`: DrivelinePlant.advance (10 substeps of 0.01 s, gearbox, engine
  state) / the driveline_advance kernel;
* `LLC + plant, 2 calls` / `fused` (numba only): the two kernels above called one after
  the other, against the one fused kernel driveline_actuate that does both per host;
* driveline `actuate`: DrivelineVehicle.actuate, i.e. LLC + plant as the host group calls
  them (numpy: the two numpy calls above; numba: the fused kernel and its argument checks);
* lag `actuate`: LagVehicle.actuate (LagLLC + 10 exact substeps of Eq. 12);
* `controller + plant`: EDACC.step + DrivelineVehicle.actuate, one host group's step
  without sensing and logging, as two calls;
* `group step`: HostGroup.step of the same controller and plant (numba: the one fused call of
  cosim/control/fused.py; numpy: the same two calls);
* `sensors`: SensorSuite.read with the nominal radar (latency, noise, tracker), no faults
  (numba: cosim/sensors/kernel.py).

Each figure is the median of `--repeats` timed calls after a warm-up (`time.perf_counter`),
also given per host.  Then, unless --no-startup, the one-off costs of the compiled path,
each in a fresh interpreter: `import numba`; the first step with an empty numba cache
(NUMBA_CACHE_DIR pointed at a new temporary folder: every kernel compiles); the first
step with that cache filled (kernels loaded from disk, the cost of every later run).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

from cosim.control.edacc import EDACC, Measurements  # noqa: E402
from cosim.control.params import ControllerParams  # noqa: E402
from cosim.control.plants import DrivelineVehicle, LagVehicle  # noqa: E402
from cosim.hosts import HostGroup  # noqa: E402
from cosim.sensing import Labels, Snapshot  # noqa: E402
from cosim.sensors import RadarParams, SensorSuite  # noqa: E402
from cosim.vehicle.jit import NUMBA_AVAILABLE  # noqa: E402
from cosim.vehicle.params import paper_car  # noqa: E402

DT, DT_PLANT = 0.1, 0.01  # s: 10 plant substeps per controller step
SIZES = (1, 10, 100, 1000)


def median_us(fn, repeats: int, reset=None, warmup: int = 20) -> float:
    """Median wall time of fn() in us; reset() (untimed) before each call keeps the operating point."""
    t = np.empty(repeats)
    for k in range(warmup + repeats):
        if reset is not None:
            reset()
        t0 = time.perf_counter()
        fn()
        if k >= warmup:
            t[k - warmup] = time.perf_counter() - t0
    return float(np.median(t)) * 1e6


def setup(n: int, compiled: bool):
    rng = np.random.default_rng(0)
    v0 = rng.uniform(15.0, 25.0, n)
    vehicle = paper_car()
    ctrl = EDACC(ControllerParams(), n, compiled=compiled)
    drv = DrivelineVehicle(vehicle, v0, dt_plant=DT_PLANT, compiled=compiled)
    lag = LagVehicle(vehicle, v0, dt_plant=DT_PLANT, compiled=compiled)
    gap = 5.0 + 1.5 * v0 + rng.uniform(-5.0, 15.0, n)
    m = Measurements.free_road(n, v0, 60 / 3.6, gap=gap, v_leader=np.full(n, 20.0))
    for _ in range(30):  # engage (Standby dwell) and settle into Trail/Cruise
        m.v = drv.v.copy()
        d = ctrl.step(m, DT)
        drv.actuate(d.a_des, d.engaged, m.grade, m.flat, DT)
    return ctrl, drv, lag, m, d


def time_components(n: int, compiled: bool, repeats: int) -> dict[str, float]:
    ctrl, drv, lag, m, d = setup(n, compiled)
    a, e, g, f = d.a_des, d.engaged, m.grade, m.flat
    plant, llc = drv.model, drv.llc
    out = {"EDACC.step": median_us(lambda: ctrl.step(m, DT), repeats)}
    if compiled:
        from cosim.control import llc_kernel
        from cosim.vehicle import kernels

        rec, (eth, ew, etq, R) = drv._rec, drv._arrays
        th, br = np.empty(n), np.empty(n)
        out["LLC"] = median_us(lambda: llc_kernel.llc_command(rec, eth, ew, etq, R, llc.band, a, e, plant.v, plant.brake,
                                                              plant.engine_torque, plant.gear, g, plant.flat,
                                                              llc.braking, DT, th, br), repeats)
        th0, br0 = th.copy(), br.copy()

        def advance():
            kernels.driveline_advance(rec, eth, ew, etq, R, plant.v, plant.brake, plant.gear, plant.time_in_gear,
                                      plant.engine_speed, plant.engine_torque, plant.flat, th0, br0, g, 10, DT)
        out["plant"] = median_us(advance, repeats, reset=lambda: drv.set_speed(m.v))

        def two_calls():  # the unfused alternative: LLC kernel, then plant kernel
            th1, br1 = np.empty(n), np.empty(n)
            llc_kernel.llc_command(rec, eth, ew, etq, R, llc.band, a, e, plant.v, plant.brake, plant.engine_torque,
                                   plant.gear, g, plant.flat, llc.braking, DT, th1, br1)
            kernels.driveline_advance(rec, eth, ew, etq, R, plant.v, plant.brake, plant.gear, plant.time_in_gear,
                                      plant.engine_speed, plant.engine_torque, plant.flat, th1, br1, g, 10, DT)
        out["LLC + plant, 2 calls"] = median_us(two_calls, repeats, reset=lambda: drv.set_speed(m.v))

        def fused():  # the fused kernel alone, without DrivelineVehicle.actuate's argument checks
            o, gn = np.empty((5, n)), np.empty(n, np.int64)
            llc_kernel.driveline_actuate(rec, eth, ew, etq, R, llc.band, a, e, g, f, DT, 10, plant.v, plant.brake,
                                         plant.gear, plant.time_in_gear, plant.engine_speed, plant.engine_torque,
                                         plant.flat, llc.braking, o[4], o[1], o[2], o[3], gn)
        out["LLC + plant, fused"] = median_us(fused, repeats, reset=lambda: drv.set_speed(m.v))
    else:
        th0, br0 = llc.command(a, e, plant, g, DT)
        out["LLC"] = median_us(lambda: llc.command(a, e, plant, g, DT), repeats)
        out["plant"] = median_us(lambda: plant.advance(th0, br0, g, DT), repeats, reset=lambda: drv.set_speed(m.v))
        out["LLC + plant, 2 calls"] = out["LLC + plant, fused"] = np.nan  # numpy has no fused form
    out["driveline actuate"] = median_us(lambda: drv.actuate(a, e, g, f, DT), repeats, reset=lambda: drv.set_speed(m.v))
    out["lag actuate"] = median_us(lambda: lag.actuate(a, e, g, f, DT), repeats, reset=lambda: lag.set_speed(m.v))

    def both():
        dd = ctrl.step(m, DT)
        drv.actuate(dd.a_des, dd.engaged, g, f, DT)
    out["controller + plant"] = median_us(both, repeats, reset=lambda: drv.set_speed(m.v))
    group = HostGroup(ctrl, drv)
    out["group step"] = median_us(lambda: group.step(m, DT), repeats, reset=lambda: drv.set_speed(m.v))
    suite = SensorSuite(n, DT, RadarParams(), compiled=compiled)
    z = np.zeros(n, bool)
    snap = Snapshot(t=0.0, v=m.v, gap=m.gap, leader=Labels(np.zeros(n, np.int32), ["lead", ""]), v_leader=m.v_leader,
                    v_limit=m.v_limit, next_limit=m.next_limit, next_limit_dist=m.next_limit_dist, grade=m.grade,
                    flat=z, set=~z, fault=z, x=np.zeros(n), edge=Labels(np.zeros(n, np.int32), ["e"]),
                    lane=np.zeros(n, np.int64))
    out["sensors"] = median_us(lambda: suite.read(snap), repeats)
    return out


STARTUP_PROBE = r"""
import time, json
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
import numpy as np
from cosim.control.edacc import EDACC, Measurements
from cosim.control.params import ControllerParams
from cosim.control.plants import DrivelineVehicle, LagVehicle
from cosim.vehicle.params import paper_car
t2 = time.perf_counter()
c = EDACC(ControllerParams(), 2)
p = DrivelineVehicle(paper_car(), [10.0, 20.0])
q = LagVehicle(paper_car(), [10.0, 20.0])
m = Measurements.free_road(2, p.v, 15.0)
t3 = time.perf_counter()
d = c.step(m, 0.1)
t4 = time.perf_counter()
p.actuate(d.a_des, d.engaged, m.grade, m.flat, 0.1)
t5 = time.perf_counter()
q.actuate(d.a_des, d.engaged, m.grade, m.flat, 0.1)
t6 = time.perf_counter()
d = c.step(m, 0.1); p.actuate(d.a_des, d.engaged, m.grade, m.flat, 0.1); q.actuate(d.a_des, d.engaged, m.grade, m.flat, 0.1)
t7 = time.perf_counter()
print(json.dumps({"import numba": t1 - t0, "import cosim": t2 - t1, "first EDACC.step": t4 - t3,
                  "first driveline actuate": t5 - t4, "first lag actuate": t6 - t5, "second step (all three)": t7 - t6}))
"""


def startup(repeats: int) -> dict[str, dict[str, float]]:
    """Seconds, each in a fresh interpreter: once with an empty numba cache, then the fastest of `repeats` loads."""
    def probe(env):
        out = subprocess.run([sys.executable, "-c", STARTUP_PROBE], env=env, capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    with tempfile.TemporaryDirectory(prefix="cosim-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env.pop("COSIM_NO_NUMBA", None)
        cold = probe(env)
        warm = [probe(env) for _ in range(repeats)]
    best = min(warm, key=lambda t: sum(t.values()))
    return {"empty cache (compiles)": cold, f"filled cache (loads), fastest of {repeats}": best}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--no-startup", action="store_true", help="skip the compile and cache-load timings")
    ap.add_argument("--startup-repeats", type=int, default=3, help="fresh interpreters loading the filled cache")
    args = ap.parse_args(argv)
    paths = [False, True] if NUMBA_AVAILABLE else [False]
    res = {(n, c): time_components(n, c, args.repeats) for n in args.sizes for c in paths}
    names = list(next(iter(res.values())))
    print(f"us per 0.1 s step (median of {args.repeats}); in brackets: us per host-step")
    head = f"{'component':<20}" + "".join(f"{'N=' + str(n) + (' numba' if c else ' numpy'):>22}"
                                            for n in args.sizes for c in paths)
    print(head)
    for name in names:
        row = f"{name:<20}"
        for n in args.sizes:
            for c in paths:
                t = res[(n, c)][name]
                row += f"{t:>12.1f} [{t / n:>7.3f}]"
        print(row)
    if NUMBA_AVAILABLE:
        print("\nspeed-up numpy / numba, controller + plant: " + ", ".join(
            f"N={n}: {res[(n, False)]['controller + plant'] / res[(n, True)]['controller + plant']:.0f}x"
            for n in args.sizes))
        if not args.no_startup:
            print("\none-off costs of the compiled path, s (fresh interpreter each):")
            for label, t in startup(args.startup_repeats).items():
                print(f"  {label}: " + ", ".join(f"{k} {v:.3f}" for k, v in t.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
