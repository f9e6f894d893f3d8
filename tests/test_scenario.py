"""Scenario files: validation at load time, one clear error line, exit code 2, nothing written."""

import subprocess
import sys
from pathlib import Path

import pytest

from cosim.scenario.model import load, resolved_toml
from cosim.scenario.schema import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
GOOD = """
[scenario]
name = "t"
duration = 10.0

[hosts]
speed_kmh = 36
set_speed_kmh = 60

[lead]
speed_kmh = 40

[variants.edacc]
controller = "edacc"
"""


def write(tmp_path: Path, text: str) -> Path:
    f = tmp_path / "s.toml"
    f.write_text(text)
    return f


def test_good_scenario_loads_in_si(tmp_path):
    sc = load(write(tmp_path, GOOD))
    assert sc.hosts["speed"] == pytest.approx(10.0, abs=1e-12)  # 36 km/h in m/s
    assert sc.hosts["set_speed"] == pytest.approx(60 / 3.6, abs=1e-12)
    assert sc.lead.profile.v0 == pytest.approx(40 / 3.6)
    assert sc.step == 0.1 and sc.plant_step == 0.01  # defaults filled in
    assert [v.name for v in sc.variants] == ["edacc"]


@pytest.mark.parametrize("edit, key, words", [
    (("[hosts]", "[hosts]\nspeeed = 3"), "hosts.speeed", "unknown key"),
    (("duration = 10.0", "duration = 'ten'"), "scenario.duration", "must be a number"),
    (("duration = 10.0", "duration = -1.0"), "scenario.duration", "must be > 0"),
    (("duration = 10.0", "duration = 10.05"), "scenario.duration", "whole number of steps"),
    (("duration = 10.0", "duration = 10.0\nplant_step = 0.03"), "scenario.plant_step", "divide"),
    (("speed_kmh = 36", "speed_kmh = 36\nspeed = 10.0"), "hosts.speed", "not both"),
    (('controller = "edacc"', 'controller = "pid"'), "variants.edacc.controller", "must be one of"),
    (('controller = "edacc"', 'controller = "edacc"\nparams = {headway = 1.0}'), "variants.edacc.params.headway",
     "unknown controller parameter"),
    (('controller = "edacc"', 'controller = "edacc"\nparams = {time_headway = -1.0}'), "variants.edacc.params",
     "out of range"),
    (("[lead]", "[[event]]\nat = 1.0\nkind = 'puncture'\n[lead]"), "event[0].kind", "must be one of"),
    (("[lead]", "[[cut_in]]\nat = 5.0\nspeed = 10.0\nhost = 3\n[lead]"), "cut_in[0].host", "only 1 hosts"),
    (("set_speed_kmh = 60", ""), "hosts.set_speed", "is required"),
])
def test_errors_name_file_key_and_problem(tmp_path, edit, key, words):
    f = write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ScenarioError) as e:
        load(f)
    assert e.value.key == key
    assert words in e.value.problem
    assert str(f) in str(e.value)


def test_bad_toml_syntax(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load(write(tmp_path, "[scenario\nname="))


def test_resolved_scenario_round_trips(tmp_path):
    sc = load(write(tmp_path, GOOD))
    f2 = tmp_path / "resolved.toml"
    f2.write_text(resolved_toml(sc))
    sc2 = load(f2)
    assert sc2.hosts == sc.hosts and sc2.lead == sc.lead
    assert [(v.name, v.controller, v.params) for v in sc2.variants] == [(v.name, v.controller, v.params) for v in sc.variants]


@pytest.mark.parametrize("name", ["paper_fig4", "paper_fig5", "a10_traffic"])
def test_shipped_scenarios_validate(name):
    sc = load(ROOT / "scenarios" / f"{name}.toml")
    assert sc.name == name


def test_cli_bad_input_one_line_exit_2_nothing_written(tmp_path):
    f = write(tmp_path, GOOD.replace("[hosts]", "[hosts]\nspeeed = 3"))
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(f), "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert lines[0].startswith("error: ") and str(f) in lines[0] and "hosts.speeed" in lines[0]
    assert not out.exists()


def test_cli_zone_outside_network_is_an_input_error(tmp_path):
    f = write(tmp_path, GOOD + "\n[[speed_zone]]\nstart = 20000.0\nend = 21000.0\nspeed_kmh = 50\n")
    p = subprocess.run([sys.executable, "-m", "cosim", "validate", str(f)], capture_output=True, text=True)
    assert p.returncode == 2 and "speed_zone" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_cli_unknown_variant(tmp_path):
    f = write(tmp_path, GOOD)
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(f), "--variant", "nope", "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert p.returncode == 2 and "--variant nope" in p.stderr and not (tmp_path / "o").exists()


def test_cli_speed_sign_on_unknown_edge(tmp_path):
    f = write(tmp_path, GOOD + "\n[[speed_sign]]\nat = 1.0\nspeed_kmh = 50\nedges = ['nope']\n")
    p = subprocess.run([sys.executable, "-m", "cosim", "validate", str(f)], capture_output=True, text=True)
    assert p.returncode == 2 and "speed_sign[0].edges" in p.stderr and "'nope'" in p.stderr
