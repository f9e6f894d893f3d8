"""Defaults, plausibility warnings and hints (issue 11), and the parts of validation that the CLI tests
in test_bad_input.py do not reach: the dry start writes nothing, the reserved SUMO options cover
what the bridge sets, the route-length arithmetic matches the sampled profile."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.cli import _load
from cosim.profiles import Phase, Piecewise
from cosim.scenario import names, sumo_options
from cosim.scenario.check import time_to_drive, validate_all
from cosim.scenario.model import load, resolved_toml
from cosim.scenario.schema import PLAUSIBLE_SPEED, ScenarioError, ScenarioWarning, excerpt

ROOT = Path(__file__).resolve().parents[1]
GOOD = """\
[scenario]
name = "w"
duration = 10.0

[hosts]
count = 2
speed_kmh = 36
set_speed_kmh = 60

[lead]
speed_kmh = 40

[variants.edacc]
controller = "edacc"
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    f = tmp_path / name
    f.write_text(text, encoding="utf-8")
    return f


def warnings_of(tmp_path: Path, text: str, network: bool = True) -> dict[str, str]:
    f = write(tmp_path, text)
    sc = validate_all(f)[0] if network else load(f)
    assert all(isinstance(w, ScenarioWarning) and w.file == str(f) for w in sc.warnings)
    return {w.key: w.message for w in sc.warnings}


def test_a_good_scenario_and_the_shipped_ones_have_no_warnings(tmp_path):
    assert warnings_of(tmp_path, GOOD) == {}
    for name in ("paper_fig4", "paper_fig5", "a10_traffic"):
        sc, ws = validate_all(ROOT / "scenarios" / f"{name}.toml")
        assert ws == () and sc.warnings == (), [str(w) for w in ws]


# --- defaults -----------------------------------------------------------------------------------


def test_lead_gap_defaults_to_the_first_hosts_d_des_at_the_lead_speed(tmp_path):
    sc = load(write(tmp_path, GOOD))
    assert sc.lead.gap == pytest.approx(5.0 + 1.5 * 40 / 3.6, abs=1e-12)  # d0 + h v_lead, default params
    text = GOOD.replace('controller = "edacc"', 'controller = "edacc"\nparams = {time_headway = 1.2, '
                                                'standstill_gap = 3.0}')
    sc = load(write(tmp_path, text))
    assert sc.lead.gap == pytest.approx(3.0 + 1.2 * 40 / 3.6, abs=1e-12)
    # the resolved scenario holds the gap it ran with, and a given gap stays as given
    again = load(write(tmp_path, resolved_toml(sc), "r.toml"))
    assert again.lead.gap == sc.lead.gap
    given = load(write(tmp_path, GOOD.replace("[lead]", "[lead]\ngap = 8.0")))
    assert given.lead.gap == 8.0


def test_utf8_with_a_byte_order_mark_is_read(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    assert load(f).name == "w"


# --- one test per warning ---------------------------------------------------------------------


def test_speed_above_70_m_s_without_kmh_names_the_kmh_form(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed = 100"), network=False)
    assert "did you mean set_speed_kmh = 100?" in ws["hosts.set_speed"]
    ws = warnings_of(tmp_path, GOOD + "\n[[speed_zone]]\nstart = 100.0\nend = 200.0\nspeed = 80\n", network=False)
    assert "speed_kmh = 80" in ws["speed_zone[0].speed"]
    # a speed the lead drives at is an error above 70 m/s (cosim.scenario.limits), with the same hint
    with pytest.raises(ScenarioError, match=r"lead.profile\[0\].speed: .*did you mean speed_kmh = 80\?"):
        warnings_of(tmp_path, GOOD + "\n[[lead.profile]]\nat = 1.0\nspeed = 80\n", network=False)
    # in km/h, or in m/s at a plausible value: no such warning
    assert warnings_of(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed = 30"), network=False) == {}
    ws = warnings_of(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed_kmh = 260"), network=False)
    assert "hosts.set_speed_kmh" not in ws and "hosts.set_speed" not in ws


def test_time_headway_below_0_3_s(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace('controller = "edacc"', 'controller = "edacc"\n'
                                                                    'params = {time_headway = 0.05}'))
    assert "0.05 s is implausibly short" in ws["variants.edacc.params.time_headway"]
    assert warnings_of(tmp_path, GOOD.replace('controller = "edacc"', 'controller = "edacc"\n'
                                                                      'params = {time_headway = 0.3}')) == {}


def test_headway_warning_names_the_block_it_was_given_in(tmp_path):
    text = GOOD.replace("count = 2\n", "").replace(
        "[lead]", "[[hosts.block]]\ncount = 1\nparams = {time_headway = 0.1}\n[[hosts.block]]\ncount = 1\n\n[lead]")
    ws = warnings_of(tmp_path, text)
    assert list(ws) == ["hosts.block[0].params.time_headway"]


def test_set_speed_more_than_50_percent_above_the_road_limit(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed_kmh = 200"))  # motorway: 120 km/h
    assert "more than 50% above the road's highest limit" in ws["hosts.set_speed"] and "120 km/h" in ws["hosts.set_speed"]
    assert warnings_of(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed_kmh = 179")) == {}
    # 60 m/s = 216 km/h: physical, so a warning; above 250 km/h an error (tests/test_bad_input.py)
    assert "216 km/h" in warnings_of(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed = 60"))["hosts.set_speed"]


def test_lead_gap_below_d_min_starts_in_brake(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace("[lead]", "[lead]\ngap = 3.0"))
    assert "below d_min = 5.0 m" in ws["lead.gap"]  # 2 m + 0.3 s x 10 m/s, the lead not slower
    assert warnings_of(tmp_path, GOOD.replace("[lead]", "[lead]\ngap = 5.5")) == {}


def test_host_gap_below_d_min(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace("count = 2", "count = 2\ngap = 4.0"))
    assert "below d_min = 5.0 m" in ws["hosts.gap"]


def test_coarse_plant_step_warns_for_the_driveline_only(tmp_path):
    text = GOOD.replace("duration = 10.0", "duration = 10.0\nplant_step = 0.05")
    assert "coarse for the driveline" in warnings_of(tmp_path, text)["scenario.plant_step"]
    assert warnings_of(tmp_path, text.replace("count = 2", 'count = 2\nplant = "lag"')) == {}
    assert warnings_of(tmp_path, GOOD.replace("duration = 10.0", "duration = 10.0\nplant_step = 0.02")) == {}


def test_log_below_1_hz(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace("duration = 10.0", "duration = 10.0\nlog_every = 20"))
    assert "every 2 s" in ws["scenario.log_every"]
    assert warnings_of(tmp_path, GOOD.replace("duration = 10.0", "duration = 10.0\nlog_every = 10")) == {}


def test_huge_log(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace("duration = 10.0", "duration = 1000000.0"), network=False)
    assert "3e+07 rows" in ws["scenario.log_every"]


def test_radar_shorter_than_the_desired_gap(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace("count = 2", "count = 2\nradar_range = 20.0"))
    assert "cannot see" in ws["hosts.radar_range"]
    ws = warnings_of(tmp_path, GOOD.replace('controller = "edacc"', 'controller = "edacc"\n'
                                                                    'params = {radar_range = 20.0}'))
    assert "cannot see" in ws["variants.edacc.params.radar_range"]
    # cc ignores the radar: no warning
    assert warnings_of(tmp_path, GOOD.replace('controller = "edacc"', 'controller = "cc"\n'
                                                                      'params = {radar_range = 20.0}')) == {}


def test_braking_beyond_tyre_grip(tmp_path):
    ws = warnings_of(tmp_path, GOOD.replace('controller = "edacc"', 'controller = "edacc"\nparams = {a_min = -11.0}'))
    assert "beyond what tyres give" in ws["variants.edacc.params.a_min"]
    # beyond 1.2 g (sports tyres' limit, cosim.scenario.limits.MAX_DECEL) it is an error
    with pytest.raises(ScenarioError, match=r"params.a_min: must be >= -11.8 m/s\^2"):
        warnings_of(tmp_path, GOOD.replace('controller = "edacc"', 'controller = "edacc"\nparams = {a_min = -15.0}'))


def test_no_lead_and_a_route_the_hosts_would_leave(tmp_path):
    text = GOOD.replace("[lead]\nspeed_kmh = 40\n", "").replace("duration = 10.0", "duration = 1000.0")
    ws = warnings_of(tmp_path, text)
    assert "reach the end of the main route" in ws["scenario.duration"]  # 12 km at 60 km/h: 720 s


# --- hints -------------------------------------------------------------------------------------


@pytest.mark.parametrize("typo, hint", [
    ("speed_kph", "speed_kmh"), ("set_sped_kmh", "set_speed_kmh"), ("setspeed", "set_speed"), ("speeed", "speed"),
])
def test_unknown_key_hints_include_the_kmh_forms(tmp_path, typo, hint):
    with pytest.raises(ScenarioError) as e:
        load(write(tmp_path, GOOD.replace("count = 2", f"count = 2\n{typo} = 3")))
    assert e.value.key == f"hosts.{typo}"
    assert f"(did you mean {hint!r}?)" in e.value.problem
    allowed = e.value.problem.split("allowed: ")[1].split(", ")
    assert {"speed", "speed_kmh", "set_speed", "set_speed_kmh"} <= set(allowed)


@pytest.mark.parametrize("typo, hint", [
    ("time_headway_s", "time_headway"), ("radar", "radar_range"), ("amin", "a_min"), ("standstil_gap", "standstill_gap"),
])
def test_unknown_param_hints_and_the_allowed_list_has_no_use_switches(tmp_path, typo, hint):
    with pytest.raises(ScenarioError) as e:
        load(write(tmp_path, GOOD.replace('controller = "edacc"', f'controller = "edacc"\nparams = {{{typo} = 1.0}}')))
    assert e.value.key == f"variants.edacc.params.{typo}"
    assert repr(hint) in e.value.problem.split("allowed:")[0]
    allowed = e.value.problem.split("allowed: ")[1].split(", ")
    assert "time_headway" in allowed and not [k for k in allowed if k.startswith("use_")]


def test_choice_and_sumo_option_hints(tmp_path):
    with pytest.raises(ScenarioError) as e:
        load(write(tmp_path, GOOD.replace('controller = "edacc"', 'controller = "EDACC"')))
    assert "did you mean 'edacc'" in e.value.problem
    f = write(tmp_path, GOOD + '\n[sumo]\nextra_args = ["--time-to-teleprt", "5"]\n')
    with pytest.raises(ScenarioError) as e:
        validate_all(f)
    assert e.value.key == "sumo.extra_args[0]" and "did you mean 'time-to-teleport'" in e.value.problem


# --- the CLI prints warnings; quiet silences them ---------------------------------------------------


def test_validate_prints_each_warning_as_one_line(tmp_path):
    f = write(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed = 60"))  # 216 km/h: a warning (250: error)
    p = subprocess.run([sys.executable, "-m", "cosim", "validate", str(f)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    lines = p.stderr.splitlines()
    assert lines and all(re.match(rf"warning: {re.escape(str(f))}: [\w.\[\]]+: ", ln) for ln in lines), lines
    assert any(ln.startswith(f"warning: {f}: hosts.set_speed: ") for ln in lines)
    assert p.stdout.startswith("ok: ") and "warning(s)" in p.stdout


def test_load_is_silent_when_quiet(tmp_path, capsys):
    f = write(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed = 60"))  # 216 km/h: a warning (250: error)
    sc = _load(str(f), quiet=True)
    assert capsys.readouterr().err == "" and sc.warnings
    _load(str(f))
    assert "warning: " in capsys.readouterr().err


def test_warnings_are_data_for_the_summary(tmp_path):
    sc, ws = validate_all(write(tmp_path, GOOD.replace("set_speed_kmh = 60", "set_speed = 60")))  # 216 km/h: a warning (250: error)
    assert ws == sc.warnings and all(set(w.as_dict()) == {"key", "message"} for w in ws)


# --- pieces of the validation ---------------------------------------------------------------------


def test_safe_names():
    for ok in ("paper_fig5", "a b", "fig-5.v2", "é"):
        assert names.name_problem(ok) is None, ok
    for bad in ("", ".", "..", "../x", "/abs", "a/b", "a\\b", "C:x", ".hidden", "-x", "a\nb", "a\x00", "x" * 101,
                "trailing.", "trailing ", 3):
        assert names.name_problem(bad), bad
        with pytest.raises(ValueError):
            names.check_name(bad)
    assert names.check_name("x" * 100) == "x" * 100


def test_excerpt_is_short():
    assert "..." in excerpt("x" * 10_000_000) and len(excerpt("x" * 10_000_000)) <= 60
    assert excerpt([1] * 100_000) == "[1, 1, 1, 1, 1, 1, ...]"
    assert excerpt("fast") == "'fast'"


def test_error_is_one_line_even_for_control_characters(tmp_path):
    e = ScenarioError(tmp_path / "f.toml", "a\nb", "bad\r\nvalue" + "x" * 5000)
    assert "\n" not in str(e) and "\r" not in str(e) and len(str(e)) < 1300


def test_dry_start_writes_no_output_file(tmp_path):
    out = tmp_path / "fcd.xml"
    log = tmp_path / "sumo.log"
    f = write(tmp_path, GOOD + f'\n[sumo]\nextra_args = ["--fcd-output", "{out}", "--log={log}", '
                               '"--ignore-route-errors"]\n')
    validate_all(f)
    assert not out.exists() and not log.exists()


def test_reserved_options_cover_what_the_bridge_sets(tmp_path):
    from cosim.sumo.bridge import sumo_args
    from cosim.road.networks import network

    (tmp_path / "r.rou.xml").write_text("<routes/>")
    text = GOOD + '\n[traffic]\nroute_files = ["r.rou.xml"]\n[sumo]\nlanechange_duration = 1.0\n'
    sc = load(write(tmp_path, text.replace("duration = 10.0", 'duration = 10.0\nstep_method = "ballistic"')))
    args = sumo_args(sc, network(sc.network), tmp_path / "cosim.add.xml")
    _, synonyms = sumo_options.options()
    given = {synonyms[a.lstrip("-")] for a in args if a.startswith("-") and not a.lstrip("-")[:1].isdigit()}
    assert given and given <= set(sumo_options.RESERVED), given - set(sumo_options.RESERVED)


def test_first_error_joins_the_continuation_only():
    text = "Warning: x\nError: On processing option '--bogus':\n No option with the name 'bogus' exists.\n" \
           "Error: Could not parse commandline options.\nQuitting (on error).\n"
    assert sumo_options.first_error(text) == "On processing option '--bogus': No option with the name 'bogus' exists."


def test_plausible_speed_is_the_top_speed_of_cosims_sumo_vehicles():
    from cosim.sumo import additional

    host = additional.host_type(0, length=4.3, car_follow_model="", time_headway=1.5, set_speed=20.0)
    xml = additional.additional_xml(hosts=(host,), lead_length=5.0, cutin_length=5.0)
    for vtype in (host.id, additional.LEAD_TYPE, additional.CUTIN_TYPE):
        m = re.search(rf'<vType id="{vtype}"[^>]* maxSpeed="([0-9.]+)"', xml)
        assert m and float(m.group(1)) == PLAUSIBLE_SPEED, vtype


@settings(derandomize=True, max_examples=60, deadline=None)
@given(v0=st.floats(0, 40), phases=st.lists(st.tuples(st.floats(0, 90), st.floats(0, 40), st.floats(0.2, 5)),
                                             max_size=4), distance=st.floats(1, 3000))
def test_time_to_drive_matches_the_sampled_profile(v0, phases, distance):
    prof = Piecewise(v0, tuple(Phase(at, v, a) for at, v, a in sorted(phases)))
    duration, dt = 100.0, 0.01
    v = prof.sample(dt, int(round(duration / dt)))
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])  # exact for the sampled ramps
    reached = float(np.argmax(x >= distance)) * dt if x[-1] >= distance else None
    got = time_to_drive(prof, distance, duration)
    if reached is None or got is None:  # only at the margin: both must be within a step of the end
        assert (reached is None or reached > duration - 0.05) and (got is None or got > duration - 0.05), (reached, got)
    else:
        assert got == pytest.approx(reached, abs=0.05)
