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
    assert sc.hosts.speed == pytest.approx(10.0, abs=1e-12)  # 36 km/h in m/s
    assert sc.hosts.set_speed == pytest.approx(60 / 3.6, abs=1e-12)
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
    (('controller = "edacc"', 'controller = "edacc"\nparams = {time_headway = -1.0}'),
     "variants.edacc.params.time_headway", "must be > 0"),
    (("[lead]", "[[event]]\nat = 1.0\nkind = 'puncture'\n[lead]"), "event[0].kind", "must be one of"),
    (("[lead]", "[[cut_in]]\nat = 5.0\nspeed = 10.0\nhost = 3\n[lead]"), "cut_in[0].host", "there is only 1 host"),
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


MIXED = """
[scenario]
name = "mixed"
duration = 10.0

[hosts]
speed_kmh = 72
set_speed_kmh = 90

[[hosts.block]]
count = 2
controller = "edacc"
plant = "driveline"
params = {time_headway = 1.2}

[[hosts.block]]
count = 1
controller = "acc"
plant = "lag"
tau = 0.4
set_speed_kmh = 80

[[hosts.block]]
count = 3
controller = "sumo-acc"

[lead]
speed_kmh = 72

[variants.base]

[variants.short]
params = {time_headway = 0.8}

[variants.cacc_tail]
block.2 = {controller = "edacc", plant = "lag"}
by_controller.acc = {params = {time_headway = 2.0}}
"""


def test_mixed_string_blocks_resolve_in_order(tmp_path):
    sc = load(write(tmp_path, MIXED))
    assert sc.hosts.count == 6
    base = sc.variant("base")
    assert base.controller == "mixed"
    assert [(b.start, b.count, b.controller, b.plant) for b in base.blocks] == [
        (0, 2, "edacc", "driveline"), (2, 1, "acc", "lag"), (3, 3, "sumo-acc", "driveline")]
    b0, b1, _ = base.blocks
    assert b0.params.time_headway == 1.2 and b1.params.time_headway == 1.5  # the block's own, else the default
    assert b1.tau == 0.4 and b1.set_speed == pytest.approx(80 / 3.6, abs=1e-12)
    assert b0.set_speed == pytest.approx(90 / 3.6, abs=1e-12)  # inherited from [hosts]
    assert not b1.params.use_speed_limit and b0.params.use_speed_limit  # acc vs edacc


def test_variant_overrides_every_block_a_controller_or_one_block(tmp_path):
    sc = load(write(tmp_path, MIXED))
    short = sc.variant("short")
    assert [b.params.time_headway for b in short.blocks] == [0.8, 0.8, 0.8]  # variant params beat block params
    tail = sc.variant("cacc_tail")
    assert (tail.blocks[2].controller, tail.blocks[2].plant) == ("edacc", "lag")  # block.2 override
    assert tail.blocks[1].params.time_headway == 2.0  # by_controller.acc
    assert tail.blocks[0].params.time_headway == 1.2  # untouched


def test_mixed_string_resolved_scenario_round_trips(tmp_path):
    sc = load(write(tmp_path, MIXED))
    f2 = tmp_path / "resolved.toml"
    f2.write_text(resolved_toml(sc))
    sc2 = load(f2)
    assert sc2.hosts == sc.hosts
    for v, v2 in zip(sc.variants, sc2.variants):
        assert [(b.start, b.count, b.controller, b.vehicle, b.plant, b.tau, b.set_speed, b.params) for b in v.blocks] \
            == [(b.start, b.count, b.controller, b.vehicle, b.plant, b.tau, b.set_speed, b.params) for b in v2.blocks]


@pytest.mark.parametrize("snippet, key", [
    ('[variants.x]\nblock.7 = {plant = "lag"}', "variants.x.block.7"),
    ('[variants.x]\nby_controller.foo = {}', "variants.x.by_controller.foo"),
    ('[variants.x]\nblock.0 = {colour = "red"}', "variants.x.block.0.colour"),
    ('[variants.x]\nblock.1 = {params = {time_headway = "fast"}}', "variants.x.block.1.params"),
])
def test_bad_block_overrides_name_the_key(tmp_path, snippet, key):
    text = MIXED.split("[variants.base]")[0] + snippet + "\n"
    with pytest.raises(ScenarioError) as e:
        load(write(tmp_path, text))
    assert e.value.key.startswith(key)


def test_block_without_controller_needs_the_variants(tmp_path):
    text = GOOD.replace("[variants.edacc]\ncontroller = \"edacc\"", "[[hosts.block]]\ncount = 2\n\n[variants.v]\n")
    with pytest.raises(ScenarioError) as e:
        load(write(tmp_path, text))
    assert e.value.key == "variants.v.controller"


def test_count_that_contradicts_the_blocks_is_refused(tmp_path):
    text = MIXED.replace("set_speed_kmh = 90\n", "set_speed_kmh = 90\ncount = 4\n", 1)
    with pytest.raises(ScenarioError) as e:
        load(write(tmp_path, text))
    assert e.value.key == "hosts.count" and "6" in e.value.problem


def test_unknown_param_lists_only_settable_keys(tmp_path):
    text = GOOD.replace('controller = "edacc"', 'controller = "edacc"\nparams = {headway = 1.0}')
    with pytest.raises(ScenarioError) as e:
        load(write(tmp_path, text))
    assert "time_headway" in e.value.problem and "use_" not in e.value.problem
