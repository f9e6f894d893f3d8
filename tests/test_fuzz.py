"""Safety fuzzing in CI (cosim.fuzz): >= 300 harness examples and >= 20 real-SUMO examples,
derandomised (tests/conftest.py, profile "ci"), plus tests of the invariant checker itself
on logs built to break each invariant (so that the fuzzing could fail at all).

The wide random search is `python -m cosim.fuzz --examples 10000 --out DIR`.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, reject, settings

from cosim import fuzz
from cosim.control.params import ControllerParams
from cosim.events import HostEvent
from cosim.harness import run_string
from cosim.layout import COLUMN_NAMES
from cosim.profiles import Phase, Piecewise
from cosim.scenario.model import load

HARNESS_EXAMPLES = 300
SUMO_EXAMPLES = 20
CI_DURATION = 15.0  # s per harness example: 300 of them in about a minute of CPU
SUMO_DURATION = 20.0  # s per SUMO example (long enough to reach the zones of the SUMO layouts)


def _fail_message(case, vs) -> str:
    return "\n".join(map(str, vs)) + "\n\ncounter-example scenario:\n" + fuzz.scenario_toml(case)


@settings(max_examples=HARNESS_EXAMPLES)
@given(case=fuzz.strategies(duration=CI_DURATION))
def test_fuzz_harness_invariants(case):
    vs = fuzz.check_log(fuzz.run_harness(case))
    new = fuzz.new_violations(vs)
    assert not new, _fail_message(case, new)


@pytest.mark.sumo
@settings(max_examples=SUMO_EXAMPLES)
@given(case=fuzz.strategies(sumo=True, duration=SUMO_DURATION))
def test_fuzz_sumo_invariants(case, tmp_path_factory):
    df, res = fuzz.run_sumo(case, tmp_path_factory.mktemp("fuzz"))
    assert res["complete"], res
    # A collision caused by a scripted car (a cut-in landing on the car ahead, or running into a
    # host from behind) is an artefact of the drawn scenario, not a controller failure: such a
    # draw is not an example.  Only a host running into its leader counts.
    hosts = {f"host{i}" for i in range(case.n_hosts)}
    if any(c["collider"] not in hosts for c in res["collisions"]):
        reject()
    vs = fuzz.check_log(df)
    if res["collisions"] and not any(v.kind == "collision" for v in vs):
        # SUMO's own collision detection saw one that the logged gaps did not
        vs.append(fuzz.Violation("collision", res["collisions"][0]["collider"], res["collisions"][0]["t"],
                                 str(res["collisions"][0])))
    new = fuzz.new_violations(vs)
    assert not new, _fail_message(case, new)


# ----------------------------------------------------------------------------- the checker
def _log(**over):
    """A two-row host log that holds every invariant; columns overridden by keyword."""
    base = {c: [np.nan, np.nan] for c in COLUMN_NAMES}
    base.update(variant=["v", "v"], t=[0.0, 0.1], vehicle=["host0", "host0"], role=["host", "host"],
                string_pos=[0, 0], controller=["edacc", "edacc"], state=["Cruise", "Cruise"], edge=["e", "e"],
                lane=[0, 0], x=[0.0, 1.0], v=[10.0, 10.1], a=[1.0, 1.0], a_des=[1.0, 1.0], jerk=[0.0, 0.0],
                throttle=[0.3, 0.3], brake_torque=[0.0, 0.0], engine_speed=[200.0, 200.0], gear=[3, 3],
                gap=[20.0, 19.9], leader=["lead", "lead"], v_leader=[9.0, 9.0], override=[False, False])
    base.update(over)
    return pd.DataFrame(base)


@pytest.mark.parametrize("over, kind", [
    ({}, None),
    ({"gap": [20.0, 0.0]}, "collision"),
    ({"gap": [20.0, -0.5]}, "collision"),
    ({"a_des": [2.46, 1.0]}, "a_des_limit"),
    ({"a_des": [-4.91, 1.0]}, "a_des_limit"),
    ({"a": [2.45 + 0.021, 1.0]}, "accel_limit"),  # beyond the 0.02 m/s^2 tolerance
    ({"a": [-4.9 - 0.021, 1.0]}, "accel_limit"),
    ({"v": [-1e-6, 10.0]}, "negative_speed"),
    ({"brake_torque": [0.0, 1.0]}, "both_pedals"),
    ({"state": ["Cruise", "Flat"]}, None),  # Active -> Flat is a row
    ({"state": ["Flat", "Cruise"]}, "transition"),  # Flat is left only to Standby or OFF
    ({"state": ["OFF", "Cruise"]}, "transition"),  # OFF -> Standby first
    ({"state": ["Brake", "Speed_Limit"]}, None),
    ({"state": ["Standby", "Speed_Limit"]}, None),
])
def test_checker_finds_each_violation(over, kind):
    vs = fuzz.check_log(_log(**over), known=())
    assert [v.kind for v in vs] == ([kind] if kind else [])


def test_checker_tolerances_are_the_stated_ones():
    assert fuzz.check_log(_log(a=[2.45 + 0.0199, 1.0]), known=()) == []  # inside A_TOL
    assert fuzz.check_log(_log(a_des=[2.45 + 1e-10, 1.0]), known=()) == []  # float rounding
    # not engaged (Standby): no acceleration command, so no achieved-acceleration limit
    assert fuzz.check_log(_log(a=[3.0, 1.0], state=["Standby", "Standby"], a_des=[np.nan, np.nan]), known=()) == []


def test_table_pairs_are_the_table():
    # every pair is some row's (source, destination), and the table has rows from every mode
    assert ("Cruise", "Trail") in fuzz.TABLE_PAIRS and ("Trail", "Cruise") in fuzz.TABLE_PAIRS
    assert ("Cruise", "Standby") in fuzz.TABLE_PAIRS and ("Flat", "OFF") in fuzz.TABLE_PAIRS
    assert ("Trail", "Trail") not in fuzz.TABLE_PAIRS
    assert ("Standby", "Cruise") in fuzz.TABLE_PAIRS and ("Flat", "Trail") not in fuzz.TABLE_PAIRS


def test_the_issue9_lockup_case_now_holds_every_invariant():
    # the issue-9 lock-up case (a known defect until the LLC fix): no violation is left
    lockup_lead = Piecewise(0.0, (Phase(0.0, 0.0, 1.0), Phase(0.0, 5.0, 4.5), Phase(2.0, 0.0, 1.0)))
    df = run_string(lead=lockup_lead, duration=5.0, plant="driveline", v_set=6.0, n_hosts=2)
    assert fuzz.check_log(df, known=()) == []


def test_the_flat_collision_case_now_holds_every_invariant():
    # the former known defect "flat-brakes-too-gently" (fixed on the laws branch): no violation left
    lead = Piecewise(16.7, (Phase(12.0, 0.0, 2.5),))
    df = run_string(lead=lead, duration=30.0, v0=16.7, v_set=16.7, plant="lag",
                    events=(HostEvent(10.0, "flat", True),))
    assert fuzz.check_log(df, known=()) == []
    # every known defect left names its strict-xfail regression test
    import test_regressions

    for d in fuzz.KNOWN_DEFECTS:
        marks = [m for m in getattr(getattr(test_regressions, d.test), "pytestmark", []) if m.name == "xfail"]
        assert marks and marks[0].kwargs.get("strict") is True, d.test


def test_known_defects_are_reported_apart_from_new_violations():
    # the mechanism stays: a KnownDefect that explains a violation marks it, new_violations drops it
    lead = Piecewise(15.0, (Phase(3.0, 0.0, 3.0),))
    df = run_string(lead=lead, duration=20.0, v_set=15.0, plant="lag", controller=ControllerParams.for_controller("cc"))
    cc = fuzz.KnownDefect("cc-ignores-the-radar", "(none)", lambda v, rows, i: v.kind == "collision")
    vs = fuzz.check_log(df, known=(cc,))
    assert [(v.kind, v.known) for v in vs] == [("collision", "cc-ignores-the-radar")]
    assert fuzz.new_violations(vs) == []


def test_a_collision_without_flat_tyre_is_new():
    # conventional cruise control (no radar) drives into a stopping lead: a new collision
    lead = Piecewise(15.0, (Phase(3.0, 0.0, 3.0),))
    df = run_string(lead=lead, duration=20.0, v_set=15.0, plant="lag", controller=ControllerParams.for_controller("cc"))
    assert [v.kind for v in fuzz.new_violations(fuzz.check_log(df))] == ["collision"]


# ----------------------------------------------------------------------------- scenario files
def test_counterexample_file_is_a_valid_scenario(tmp_path):
    from cosim.road.networks import SpeedZone

    case = fuzz.Case(lead=Piecewise(10.0, (Phase(2.0, 4.0, 2.0), Phase(8.0, 12.0, 1.0))), duration=12.0, n_hosts=2,
                     plant="lag", v0=11.0, v_set=20.0, gap0=25.0, zones=(SpeedZone(50.0, 300.0, 8.0),),
                     events=(HostEvent(3.0, "flat", True, host=1),), cut_ins=(fuzz.CutIn(6.0, 30.0, 9.0, 0),))
    f = tmp_path / "c.toml"
    f.write_text(fuzz.scenario_toml(case), encoding="utf-8")
    sc = load(f)  # the file passes cosim's own validation
    hosts = sc.raw["hosts"]  # the validated document (SI keys), the same on every model version
    assert sc.duration == 12.0 and hosts["count"] == 2 and hosts["plant"] == "lag"
    assert hosts["speed"] == 11.0 and hosts["set_speed"] == 20.0 and hosts["gap"] == 25.0
    assert sc.lead.profile == case.lead and sc.lead.gap == 25.0
    assert [(z.start, z.end, z.speed) for z in sc.zones] == [(150.0, 400.0, 8.0)]  # shifted by DEPART_POS
    assert sc.events == case.events
    assert [(c.at, c.gap, c.speed, c.host) for c in sc.cut_ins] == [(6.0, 30.0, 9.0, 0)]


@pytest.mark.slow
def test_cli_saves_a_shrunk_counterexample(tmp_path):
    # The search must find, shrink, and save a counter-example as a valid scenario.  No known
    # defect is left to find, so the run breaks an invariant on purpose: the transition check
    # without the table's rows into Flat, so that every draw with a flat tyre is a counter-example.
    # (The earlier version re-introduced the fixed d_min/lag defect and relied on seed 5 drawing a
    # collision within 1000 examples; which examples a seed draws moves with every numeric literal
    # in cosim, which Hypothesis harvests, so that test failed whenever such a literal changed.)
    # About 1 in 4 draws has a flat tyre, so the search stops within a few examples for any seed,
    # and the shrunk case is unique: the simplest Case with one flat event, which shows that
    # Hypothesis has shrunk it (one host, no lead phases, the event at t = 0, every number at its
    # lower bound).
    out = tmp_path / "found"
    code = ("import sys; from cosim import fuzz; "
            "fuzz.TABLE_PAIRS = frozenset(p for p in fuzz.TABLE_PAIRS if p[1] != 'Flat'); "
            "sys.exit(fuzz.main(sys.argv[1:]))")
    p = subprocess.run([sys.executable, "-c", code, "--examples", "1000", "--out", str(out), "--seed", "5",
                        "--duration", "15", "--no-known", "--quiet"], capture_output=True, text=True, timeout=900)
    assert p.returncode == 1, p.stdout + p.stderr
    assert p.stderr == ""  # --quiet
    files = list(out.glob("*.toml"))
    assert len(files) == 1, p.stdout
    assert files[0].name.startswith("fuzz_transition_")
    assert "counter-example written to" in p.stdout and "-> Flat is no row of fsm.TABLE" in p.stdout
    sc = load(files[0])
    assert sc.variants[0].controller == "edacc"
    # shrunk: the minimal case of this invariant
    assert sc.raw["hosts"]["count"] == 1 and sc.lead.profile.phases == ()
    assert [(e.t, e.kind, e.value, e.host) for e in sc.events] == [(0.0, "flat", True, 0)]
    assert sc.raw["hosts"]["speed"] == 0.0 and sc.raw["hosts"]["set_speed"] == 5.0 and sc.raw["hosts"]["gap"] == 5.0


def test_cli_bad_arguments_exit_2(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for args in (["--examples", "-1", "--out", str(tmp_path)], ["--out", str(f), "--examples", "1"],
                 ["--examples", "1", "--out", str(tmp_path), "--duration", "inf"]):
        p = subprocess.run([sys.executable, "-m", "cosim.fuzz", *args], capture_output=True, text=True)
        assert p.returncode == 2 and p.stderr.startswith("error: ") and "Traceback" not in p.stderr


def test_cli_without_hypothesis_names_the_extra_exit_2(tmp_path):
    """A regular install has no Hypothesis: one line naming the extra, exit 2, no traceback."""
    block = ("import sys\n"
             "class Block:\n"
             "    def find_spec(self, name, path=None, target=None):\n"
             "        if name.split('.')[0] == 'hypothesis':\n"
             "            raise ModuleNotFoundError(\"No module named 'hypothesis'\")\n"
             "sys.meta_path.insert(0, Block())\n"
             "from cosim.fuzz import main\n"
             f"sys.exit(main(['--examples', '1', '--out', {str(tmp_path / 'o')!r}]))\n")
    p = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == ["error: python -m cosim.fuzz: needs Hypothesis (pip install 'cosim[fuzz]')"]
    assert not (tmp_path / "o").exists()
