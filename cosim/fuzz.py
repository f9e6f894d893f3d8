"""Safety fuzzing of the EDACC with Hypothesis (issue 9, "Safety fuzzing").

Random scenarios are drawn, run, and every log is checked against the safety invariants.
Two worlds:

* the SUMO-free harness (`cosim.harness`), fast: random lead profiles (piecewise ramps),
  speed-limit zones, flat tyres, 1-3 hosts, both plants.  The harness has one scripted
  lead and no lane changes, so it cannot express a cut-in;
* the real SUMO (`cosim.runner.run_variant_to_parquet` on a scenario file written from the
  case), for a sample: the same draws plus cut-ins (a car changing into the lane at a gap
  of at least d_min ahead of a host), which need the bridge.

Invariants (`check_log`, on any tidy log with the columns of cosim.layout):

* no collision: every host's gap to its leader is > 0;
* a_des within [a_min, a_max] (float rounding 1e-9);
* the achieved acceleration (v(t+dt) - v(t)) / dt of an engaged host within
  [a_min - A_TOL, a_max + A_TOL] (A_TOL = 0.02 m/s^2: the driveline LLC inverts a nonlinear
  model once per step; the lag plant stays inside exactly);
* speed never negative;
* never both pedals: throttle > 0 and brake torque > 0 in the same row (driveline);
* every change of a host's state between consecutive rows is a row of fsm.TABLE.

Known defects (`KNOWN_DEFECTS`) are violations with a fixed regression test in
tests/test_regressions.py that is marked xfail until the fix lands; the checker reports
them separately, never silently.  Delete an entry when its fix lands.

A counter-example (after Hypothesis has shrunk it) is written as a scenario TOML file
that `cosim run` accepts.  The command line runs the wide random search:

    python -m cosim.fuzz --examples 10000 --out DIR [--sumo N] [--seed S] [--quiet]

exit 0 when every example holds the invariants, 1 when a counter-example was found (its
file is in DIR), 2 on bad arguments.  Progress goes to stderr; --quiet silences it.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .control.fsm import TABLE
from .control.modes import LABELS, Mode
from .control.params import ControllerParams
from .events import HostEvent
from .profiles import Phase, Piecewise
from .road.networks import SpeedZone
from .vehicle.params import paper_car

KMH = 1 / 3.6
MOTORWAY_LIMIT = 120 * KMH  # m/s, the legal limit of cosim's motorway network (harness base limit)
MOTORWAY_LENGTH = 12000.0  # m, sumo_networks/motorway
DEPART_POS = 100.0  # m, front of the last host along the motorway in the SUMO runs (scenario default)
A_TOL = 0.02  # m/s^2, achieved acceleration beyond a limit (driveline; see module doc)
ROUND = 1e-9  # float rounding of a clip
ENGAGED = frozenset(LABELS[m] for m in (Mode.CRUISE, Mode.TRAIL, Mode.BRAKE, Mode.SPEED_LIMIT, Mode.FLAT))
# (from label, to label) of every transition the table can take
TABLE_PAIRS = frozenset((LABELS[s], LABELS[t.dst]) for t in TABLE for s in t.src)


# ----------------------------------------------------------------------------- cases
@dataclass(frozen=True)
class CutIn:
    """A car that changes into the hosts' lane at `at`, `gap` ahead of host `host` (SUMO only)."""

    at: float  # s
    gap: float  # m, >= d_min of that host at its highest possible speed
    speed: float  # m/s, constant
    host: int = 0


@dataclass(frozen=True)
class Case:
    """One fuzz scenario, in SI units, expressible in the harness (cut_ins: SUMO only)."""

    lead: Piecewise
    duration: float  # s
    n_hosts: int
    plant: str  # "driveline" | "lag"
    v0: float  # m/s, initial speed of the hosts
    v_set: float  # m/s
    gap0: float  # m, initial gap between all vehicles (lead included)
    zones: tuple[SpeedZone, ...] = ()  # positions along the lane from the last host's start
    events: tuple[HostEvent, ...] = ()
    cut_ins: tuple[CutIn, ...] = ()

    def harness_kw(self) -> dict:
        return dict(lead=self.lead, duration=self.duration, n_hosts=self.n_hosts, plant=self.plant, v0=self.v0,
                    v_set=self.v_set, gap0=self.gap0, zones=self.zones, events=self.events,
                    base_limit=MOTORWAY_LIMIT)


LAG_TAU = 0.5  # s, the lag plant's time constant in the fuzz cases (the harness default, paper Eq. 12)


def d_min(v: float, v_leader: float, p: ControllerParams, lag: float = 0.0) -> float:
    """m: the EDACC's minimum gap (Eq. 11's d_min, see cosim.control.edacc), here for bounds only.

    `lag` (s): the plant's actuator lag, which the hosts' d_min counts (cosim.hosts builds the
    group's params with it: LAG_TAU on the lag plant, 0 on the driveline)."""
    closing2 = max(v * v - v_leader * v_leader, 0.0)
    return p.min_gap_floor + (p.reaction_time + lag) * v + closing2 / (2.0 * p.max_decel)


def strategies(sumo: bool = False, max_hosts: int = 3, duration: float = 25.0):
    """A Hypothesis strategy of `Case`s.  sumo=True adds cut-ins and keeps zones on a few
    fixed layouts (each distinct zone set is a netconvert build)."""
    from hypothesis import strategies as st

    p = ControllerParams()
    speed = st.floats(0.0, 30.0, allow_nan=False)
    # ramps up to the deceleration d_min assumes for the leader (paper Sec. 3.1: 4.9 m/s^2):
    # a leader that brakes harder can make any following distance too short
    ramp = st.floats(0.5, p.max_decel, allow_nan=False)

    @st.composite
    def case(draw) -> Case:
        v_lead0 = draw(speed)
        n_ph = draw(st.integers(0, 4))
        ats = sorted(draw(st.lists(st.floats(0.0, duration - 1.0), min_size=n_ph, max_size=n_ph)))
        lead = Piecewise(v_lead0, tuple(Phase(at, draw(speed), draw(ramp)) for at in ats))
        n = draw(st.integers(1, max_hosts))
        v0 = draw(st.one_of(st.just(v_lead0), speed))
        v_set = draw(st.floats(5.0, 33.0))
        # the initial gap leaves room to brake: >= d_min when the controller engages, >= 5 m so SUMO
        # can insert.  Every host starts in OFF and passes Standby, coasting for one dwell plus
        # one step (0.6 s) before an Active mode commands it: the gap closes by the speed
        # difference meanwhile (a start-up artefact of the scenario, not the controller's doing).
        standby = p.dwell + 0.1  # s
        plant = draw(st.sampled_from(("driveline", "lag")))
        lag = LAG_TAU if plant == "lag" else 0.0
        lo = max(d_min(v0, v_lead0, p, lag) + max(v0 - v_lead0, 0.0) * standby, 5.0)
        gap0 = draw(st.floats(lo, lo + 60.0))
        if sumo:
            # beyond where SUMO inserts the lead (it refuses a departure speed above a lower
            # limit ahead: "slow lane ahead"), i.e. > (n + 1) (gap0 + length) <= 4 * 95 m
            layouts = ((), (SpeedZone(450.0, 900.0, 50 * KMH),), (SpeedZone(450.0, 700.0, 30 * KMH),
                                                                  SpeedZone(700.0, 1200.0, 80 * KMH)))
            zones = draw(st.sampled_from(layouts))
            lead_front = (n - 1) * (paper_car().length + gap0) + gap0 + 5.0  # m, where SUMO inserts the lead
            if zones and lead_front + 50.0 > zones[0].start:
                zones = ()
        else:
            zones = ()
            for _ in range(draw(st.integers(0, 2))):
                start = draw(st.floats(0.0, 700.0))
                z = SpeedZone(start, start + draw(st.floats(20.0, 500.0)), draw(st.floats(5.0, 30.0)))
                if all(z.end <= o.start or z.start >= o.end for o in zones):
                    zones += (z,)
            zones = tuple(sorted(zones, key=lambda z: z.start))
        events = tuple(HostEvent(draw(st.floats(0.0, duration - 1.0)), "flat", True, host=k)
                       for k in range(n) if draw(st.booleans()) and draw(st.booleans()))
        cut_ins = ()
        if sumo and draw(st.booleans()):
            at = draw(st.floats(4.0, duration - 5.0))  # SUMO inserts it lead_time = 3 s before
            # not faster than a zone's limit (SUMO refuses to insert it so)
            vc = draw(st.floats(3.0, min([30.0] + [z.speed for z in zones])))
            host = draw(st.integers(0, n - 1))
            v_hi = max(v0, v_set, v_lead0) + 1.0  # m/s: no host is faster than this (bound for d_min)
            lo = max(d_min(v_hi, vc, p, lag), 8.0)
            # it must land behind the vehicle ahead of the host: its gap plus its own length (5 m)
            # below the initial gap, with 10 m to spare (a cut-in onto that vehicle is a scenario
            # artefact, rejected by the SUMO test)
            if lo + 15.0 < gap0:
                cut_ins = (CutIn(at, draw(st.floats(lo, min(lo + 30.0, gap0 - 15.0))), vc, host),)
        return Case(lead, duration, n, plant, v0, v_set, gap0,
                    zones, events, cut_ins)

    return case()


# ----------------------------------------------------------------------------- invariants
@dataclass(frozen=True)
class Violation:
    kind: str  # collision | a_des_limit | accel_limit | negative_speed | both_pedals | transition
    vehicle: str
    t: float  # s
    detail: str
    known: str = ""  # name of the KNOWN_DEFECTS entry that explains it ("" = new)

    def __str__(self) -> str:
        tag = f" [known: {self.known}]" if self.known else ""
        return f"{self.kind} {self.vehicle} t={self.t:.2f} s: {self.detail}{tag}"


@dataclass(frozen=True)
class KnownDefect:
    name: str
    test: str  # the xfail regression test in tests/test_regressions.py
    applies: Callable  # (violation, host rows, row index) -> bool


# Known defects: none open.  Fixed so far, each guarded by its regression test in
# tests/test_regressions.py: "dmin-ignores-lag" (d_min now counts the plant's actuator lag,
# test_brake_from_d_min_on_the_lag_plant_does_not_collide), "flat-brakes-too-gently" (the
# Flat law's emergency floor now applies whenever the gap or Brake law asks for more than
# flat_decel, test_flat_tyre_behind_a_braking_leader_does_not_collide), "flat-dmin" (where
# 3 m/s^2 cannot avoid the collision, the Flat law brakes as hard as needed,
# test_flat_host_behind_a_stopped_car_beyond_d_min_does_not_collide), the lag string (the
# Brake law's kinematic term counts the host's delay, test_lag_string_behind_a_stopping_lead_does_not_collide),
# "flat-llc-a_min" (the driveline LLC inverts the flat tyre the sensor reports and the brake's lag
# on release, test_flat_emergency_on_the_driveline_holds_a_min, test_llc_holds_a_min_down_to_standstill)
# and "flat-hard-leader" (the Flat emergency reads the leader's measured deceleration,
# test_flat_tyre_behind_a_leader_braking_at_4_does_not_collide).  An entry is
# KnownDefect(name, its strict-xfail test's name, applies(violation, host rows, row index) -> bool).
KNOWN_DEFECTS: tuple[KnownDefect, ...] = ()


def check_log(df, params: ControllerParams | None = None, known: tuple[KnownDefect, ...] = KNOWN_DEFECTS,
              dt: float | None = None) -> list[Violation]:
    """Every invariant violation in a tidy log (one variant), first per host in time order."""
    p = params or ControllerParams()
    out: list[Violation] = []
    hosts = df[df.role == "host"]
    for vid, rows in hosts.groupby("vehicle", sort=True):
        rows = rows.sort_values("t").reset_index(drop=True)
        t = rows.t.to_numpy()
        found: list[tuple[int, str, str]] = []
        gap = rows.gap.to_numpy(dtype=float)
        for i in np.flatnonzero(gap <= 0.0)[:1]:
            found.append((i, "collision", f"gap {gap[i]:.3f} m to {rows.leader.iloc[i] or '?'}"))
        a_des = rows.a_des.to_numpy(dtype=float)
        bad = (a_des < p.a_min - ROUND) | (a_des > p.a_max + ROUND)
        for i in np.flatnonzero(bad)[:1]:
            found.append((i, "a_des_limit", f"a_des {a_des[i]:.4f} outside [{p.a_min}, {p.a_max}]"))
        a = rows.a.to_numpy(dtype=float)
        engaged = rows.state.isin(ENGAGED).to_numpy()
        # the last row's a looks one step past the end of the run (NaN or a stale value): skip it
        ok_row = engaged & np.isfinite(a) & (np.arange(a.size) < a.size - 1)
        bad = ok_row & ((a < p.a_min - A_TOL) | (a > p.a_max + A_TOL))
        for i in np.flatnonzero(bad):
            found.append((i, "accel_limit", f"achieved {a[i]:.4f} m/s^2 (a_des {a_des[i]:.4f}), "
                                            f"limits [{p.a_min}, {p.a_max}] +- {A_TOL}"))
        v = rows.v.to_numpy(dtype=float)
        for i in np.flatnonzero(v < 0.0)[:1]:
            found.append((i, "negative_speed", f"v {v[i]:.4f} m/s"))
        th = rows.throttle.to_numpy(dtype=float)
        br = rows.brake_torque.to_numpy(dtype=float)
        for i in np.flatnonzero((th > 0.0) & (br > 0.0))[:1]:
            found.append((i, "both_pedals", f"throttle {th[i]:.3f} with brake torque {br[i]:.1f} N*m"))
        s = rows.state.to_numpy()
        for i in np.flatnonzero(s[1:] != s[:-1]) + 1:
            if (s[i - 1], s[i]) not in TABLE_PAIRS:
                found.append((i, "transition", f"{s[i - 1]} -> {s[i]} is no row of fsm.TABLE"))
        seen_kinds: set[str] = set()
        for i, kind, detail in sorted(found):
            v_ = Violation(kind, str(vid), float(t[i]), detail)
            name = next((k.name for k in known if k.applies(v_, rows, i)), "")
            v_ = Violation(kind, str(vid), float(t[i]), detail, name)
            if kind in seen_kinds and not name:
                continue  # one new violation per kind and host is enough to report
            if not name:
                seen_kinds.add(kind)
            out.append(v_)
    return out


def new_violations(violations: list[Violation]) -> list[Violation]:
    return [v for v in violations if not v.known]


# ----------------------------------------------------------------------------- runs
def run_harness(case: Case):
    """The harness log of a case (pandas DataFrame)."""
    from .harness import run_string

    return run_string(**case.harness_kw())


def scenario_toml(case: Case, name: str = "fuzz_counterexample", description: str = "") -> str:
    """The case as a scenario file for `cosim run` (SUMO, motorway network).  Harness positions
    are measured from the last host's start; on the motorway that point is DEPART_POS."""
    import tomli_w

    doc: dict = {
        "scenario": {"name": name, "description": description or "found by cosim.fuzz", "network": "motorway",
                     "duration": case.duration, "step": 0.1, "plant_step": 0.01},
        "hosts": {"count": case.n_hosts, "vehicle": "paper-car", "plant": case.plant, "speed": case.v0,
                  "set_speed": case.v_set, "gap": case.gap0, "depart_pos": DEPART_POS},
        "lead": {"speed": case.lead.v0, "gap": case.gap0, "length": 5.0,
                 "profile": [{"at": ph.at, "speed": ph.speed, "accel": ph.accel} for ph in case.lead.phases]},
    }
    if case.cut_ins:
        doc["cut_in"] = [{"at": c.at, "gap": c.gap, "speed": c.speed, "host": c.host} for c in case.cut_ins]
    if case.zones:
        doc["speed_zone"] = [{"start": z.start + DEPART_POS, "end": z.end + DEPART_POS, "speed": z.speed}
                             for z in case.zones]
    if case.events:
        doc["event"] = [{"at": e.t, "kind": e.kind, "value": e.value, "host": e.host} for e in case.events]
    doc["variants"] = {"edacc": {"controller": "edacc"}}
    if not doc["lead"]["profile"]:
        del doc["lead"]["profile"]
    header = ("# A counter-example found by cosim.fuzz (shrunk by Hypothesis).  Run it with\n"
              f"#   cosim run THIS_FILE\n# Python form: {case!r}\n")
    return header + tomli_w.dumps(doc)


def run_sumo(case: Case, workdir: Path):
    """The SUMO log of a case: the scenario file is written to workdir and run by the bridge."""
    import pandas as pd

    from .runner import run_variant_to_parquet
    from .scenario.model import load

    workdir.mkdir(parents=True, exist_ok=True)
    f = workdir / "case.toml"
    f.write_text(scenario_toml(case, "fuzz_case"), encoding="utf-8")
    res = run_variant_to_parquet(load(f), "edacc", str(workdir / "part"))
    if res.get("error"):
        raise RuntimeError(f"SUMO could not run the case: {res['error']}")
    df = pd.read_parquet(workdir / "part" / "log.parquet")
    return df, res


# ----------------------------------------------------------------------------- search
@dataclass
class SearchResult:
    examples: int = 0
    known: dict[str, int] = field(default_factory=dict)  # known defect -> examples showing it
    counterexample: Case | None = None
    violations: list[Violation] = field(default_factory=list)
    file: Path | None = None


class CounterExample(AssertionError):
    pass


def search(examples: int, out: Path | None, *, sumo: bool = False, seed: int | None = None,
           quiet: bool = False, known: tuple[KnownDefect, ...] = KNOWN_DEFECTS,
           duration: float = 25.0) -> SearchResult:
    """Draw `examples` cases (fresh randomness unless seed), check each; shrink and save the
    first counter-example to out/ as a scenario file."""
    import tempfile

    from hypothesis import HealthCheck, Phase as HPhase, given, seed as hseed, settings

    res = SearchResult()
    last: dict = {}
    t0 = time.monotonic()
    tty = sys.stderr.isatty()
    tmp = Path(tempfile.mkdtemp(prefix="cosim-fuzz-")) if sumo else None

    def progress(final: bool = False) -> None:
        if quiet:
            return
        if final or (tty and res.examples % 10 == 0) or (not tty and res.examples % max(examples // 20, 1) == 0):
            rate = res.examples / max(time.monotonic() - t0, 1e-9)
            known_s = ", ".join(f"{k} {n}" for k, n in res.known.items()) or "none"
            msg = f"fuzz: {res.examples}/{examples} examples ({rate:.1f}/s), known defects seen: {known_s}"
            print(f"\r{msg}" if tty else msg, end="" if tty and not final else "\n", file=sys.stderr, flush=True)

    @settings(max_examples=examples, deadline=None, derandomize=False, database=None, print_blob=False,
              suppress_health_check=list(HealthCheck), report_multiple_bugs=False,
              phases=(HPhase.generate, HPhase.shrink))
    @given(strategies(sumo=sumo, duration=duration))
    def one(case: Case) -> None:
        if sumo:
            df, _ = run_sumo(case, tmp / f"c{res.examples}")
        else:
            df = run_harness(case)
        vs = check_log(df, known=known)
        new = new_violations(vs)
        if new:
            last["case"], last["violations"] = case, vs
            raise CounterExample("; ".join(map(str, new)))
        res.examples += 1
        for name in {v.known for v in vs}:
            res.known[name] = res.known.get(name, 0) + 1
        progress()

    if seed is not None:
        one = hseed(seed)(one)
    try:
        one()
    except CounterExample:
        res.counterexample, res.violations = last["case"], last["violations"]
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            kinds = "-".join(sorted({v.kind for v in new_violations(res.violations)}))
            name = f"fuzz_{kinds}_{abs(hash(repr(res.counterexample))) % 10**8:08d}"
            f = out / f"{name}.toml"
            from .results.writer import write_text_atomic

            write_text_atomic(f, scenario_toml(res.counterexample, name,
                                               "; ".join(map(str, new_violations(res.violations)))))
            res.file = f
    finally:
        progress(final=True)
        if tmp is not None:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cosim.fuzz", description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", type=int, default=10000, help="number of harness examples (default 10000)")
    ap.add_argument("--sumo", type=int, default=0, help="also run this many examples with the real SUMO")
    ap.add_argument("--out", type=Path, required=True, help="folder for counter-example scenario files")
    ap.add_argument("--seed", type=int, default=None, help="fixed seed (default: fresh randomness)")
    ap.add_argument("--duration", type=float, default=25.0, help="simulated seconds per example (default 25)")
    ap.add_argument("--no-known", action="store_true", help="report known defects as counter-examples too")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    if a.examples < 0 or a.sumo < 0 or not (math.isfinite(a.duration) and a.duration >= 5.0):
        print("error: --examples and --sumo must be >= 0, --duration finite and >= 5 s", file=sys.stderr)
        return 2
    if a.out.exists() and not a.out.is_dir():
        print(f"error: --out {a.out}: exists and is not a folder", file=sys.stderr)
        return 2
    try:
        import hypothesis  # noqa: F401  (an optional dependency: the fuzz extra)
    except ImportError:
        print("error: python -m cosim.fuzz: needs Hypothesis (pip install 'cosim[fuzz]')", file=sys.stderr)
        return 2
    known = () if a.no_known else KNOWN_DEFECTS
    found = []
    for world, n in (("harness", a.examples), ("sumo", a.sumo)):
        if n == 0:
            continue
        r = search(n, a.out, sumo=world == "sumo", seed=a.seed, quiet=a.quiet, known=known, duration=a.duration)
        known_s = ", ".join(f"{k}: {c}" for k, c in sorted(r.known.items())) or "none"
        print(f"{world}: {r.examples} examples passed; known defects seen (examples): {known_s}")
        if r.counterexample is not None:
            print(f"{world}: counter-example written to {r.file}")
            for v in new_violations(r.violations):
                print(f"  {v}")
            found.append(r)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
