"""Speed-limit look-ahead on and off on the A10 (issue 10): a study, not a benchmark.

The A10's motorway edges all carry 100 km/h (docs/networks.md), so the shipped scenarios have no
lower-limit zone.  This script derives one from scenarios/a10_traffic.toml: a speed sign lowers
the last edge of a10_east (264308376, 1771 m to the route's end at 2767 m) to LIMIT_KMH from the
start of the run; the set speed stays 100 km/h.  It runs `edacc` (look-ahead on, the default)
and `edacc-no-lookahead` (ControllerParams.limit_lookahead = false, the paper's Speed_Limit: the
host reacts to the sign as it passes it) with the same traffic and seed, and prints per host:
the speed at the sign, the largest v - limit once 1 s into the zone, the time above the limit
+ 2 km/h there, and the travel time.

    python benchmarks/lookahead_study.py [--limit-kmh 80] [--out DIR] [--jobs 2]

The numbers of docs/traffic.md ("Speed limits") come from this script.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ZONE_EDGE = "264308376"  # the last edge of a10_east (docs/networks.md)


def derived_scenario(limit_kmh: float) -> str:
    """a10_traffic with the lower-limit zone and the look-ahead-off variant (TOML text)."""
    text = (ROOT / "scenarios" / "a10_traffic.toml").read_text(encoding="utf-8")
    head, _, _ = text.partition("[variants.edacc]")
    return head + f"""
[[speed_sign]]
at = 0.0
speed_kmh = {limit_kmh:g}
edges = ["{ZONE_EDGE}"]

[variants.edacc]
controller = "edacc"
description = "look-ahead on (ControllerParams.limit_lookahead = true, the default)"

[variants.edacc-no-lookahead]
controller = "edacc"
params = {{ limit_lookahead = false }}
description = "look-ahead off: the paper's Speed_Limit, which reacts to the sign as the host passes it"
"""


def per_host(log, name: str, limit: float, grace: float = 1.0) -> dict:
    """Per host of variant `name`: speed at the zone's first row, max v - limit once `grace` s into
    the zone, time above limit + 2 km/h there (s), from the log (pandas)."""
    out = {}
    hosts = log[(log.variant == name) & (log.string_pos >= 0)]
    dt = float(hosts.t.diff()[hosts.t.diff() > 0].min())
    for h, g in hosts.groupby("vehicle"):
        zone = g[(g.v_limit - limit).abs() < 1e-3]
        if zone.empty:
            out[h] = None
            continue
        t_in = float(zone.t.iloc[0])
        deep = zone[zone.t >= t_in + grace - 1e-9]
        out[h] = {"t_in": round(t_in, 2), "v_at_sign_kmh": round(float(zone.v.iloc[0]) * 3.6, 1),
                  "max_excess_kmh": round(float((deep.v - deep.v_limit).max()) * 3.6, 2),
                  "above_2kmh_s": round(float(((deep.v - deep.v_limit) > 2 / 3.6).sum()) * dt, 1)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limit-kmh", type=float, default=80.0)
    ap.add_argument("--out", type=Path, default=None, help="results folder (default: a temporary one)")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from cosim.results.writer import read_log
    from cosim.runner import run_scenario
    from cosim.scenario.model import load

    work = Path(tempfile.mkdtemp(prefix="cosim-lookahead-"))
    f = work / "a10_lookahead.toml"
    f.write_text(derived_scenario(a.limit_kmh), encoding="utf-8")
    out = run_scenario(load(f), a.out or work / "out", plot=False, quiet=True, jobs=a.jobs)
    log = read_log(out.out_dir)
    limit = a.limit_kmh / 3.6
    report = {}
    for name in ("edacc", "edacc-no-lookahead"):
        row = out.summary["comparison"][name]
        report[name] = {"hosts": per_host(log, name, limit),
                        **{k: row[k] for k in ("zone_excess_max", "zone_speeding_time", "speeding_time",
                                               "travel_time", "completed", "collisions", "brake_time")}}
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
