"""Cost of one co-simulation step through the libsumo bridge, per host, for strings of N hosts.

    python benchmarks/bench_bridge.py [--steps 200] [--sizes 1 10 100]

Runs a string of N EDACC hosts behind a lead on the motorway network for a number of
steps, in this process, and prints wall time per step and per host-step.  Not a test.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from cosim.results.writer import LogWriter
from cosim.scenario.model import load
from cosim.sumo.bridge import CoSimulation, SumoSession, sumo_args

SCENARIO = """
[scenario]
name = "bench"
network = "motorway"
duration = {duration}

[hosts]
count = {n}
speed_kmh = 30
set_speed_kmh = 40
gap = 12.0

[lead]
speed_kmh = 30

[variants.edacc]
controller = "edacc"
"""


def bench(n: int, steps: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "b.toml"
        f.write_text(SCENARIO.format(n=n, duration=steps * 0.1))
        sc = load(f)
        cs = CoSimulation(sc, sc.variant("edacc"), Path(d) / "w")
        writer = LogWriter(Path(d) / "log", formats=("parquet",))
        with SumoSession(sumo_args(sc, cs.net, cs.additional_file())) as s:
            t0 = time.perf_counter()
            cs.run(s, writer)
            wall = time.perf_counter() - t0
        writer.close(complete=True)
    per_step = wall / steps
    return per_step, per_step / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100])
    a = ap.parse_args()
    print(f"{'hosts':>6} {'ms/step':>9} {'us/host-step':>13}")
    for n in a.sizes:
        per_step, per_host = bench(n, a.steps)
        print(f"{n:>6} {per_step * 1e3:9.2f} {per_host * 1e6:13.1f}")


if __name__ == "__main__":
    main()
