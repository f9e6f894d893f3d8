"""Bad input through the real CLI: every case is refused before anything starts.

Each case is run as `python -m cosim run FILE --out DIR` and `python -m cosim validate FILE`, real
subprocesses (in parallel threads, to keep the suite short), and must give: exit code 2, exactly
one line on stderr, `error: FILE: KEY: ...` naming the file and the key, no traceback, nothing
written (DIR does not exist afterwards), and the same line from validate as from run.

The classes of bad input (issue 9): the file itself (encoding, syntax), non-finite numbers, an
absurd number of steps, wrong types, values out of range (scenario keys and controller
parameters), huge values (only a short excerpt is quoted), timed items after the end of the run,
unsafe names, unknown keys, and checks that need the road network (network, zones, edges,
depart positions, string length, host count, lanes, route length, insertion speeds, SUMO options
by a dry start).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

BASE = """\
[scenario]
name = "bad"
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


@dataclass(frozen=True)
class Case:
    id: str
    # None: the file does not exist; "DIR": a folder; "FIFO": a named pipe; "SPARSE": a 9 MiB file of zeros
    data: str | bytes | None
    key: str | None  # the key the line must name (None: a problem of the file itself)
    words: str = ""  # must appear in the problem
    path: str | None = None  # a fixed path instead of a file written for the case (/dev/zero)
    # files beside the scenario, by name: text, or "DIR" / "FIFO" / "SPARSE:<bytes>" as for `data`
    files: tuple[tuple[str, str], ...] = ()


def sub(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


def after(header: str, text: str) -> str:
    """BASE with `text` as the first line(s) of the table `header`."""
    return sub(header + "\n", f"{header}\n{text}\n")


def add(text: str) -> str:
    return BASE + "\n" + text + "\n"


TRACE = """[lead.input]
kind = "trace"
file = "{file}"
time_column = "t"
value_column = "v"
"""

HUGE = "x" * 2_000_000  # 2 MB: the message is as short for 50 MB, which takes 10 s to parse

CASES: list[Case] = [
    # --- the file itself -----------------------------------------------------------------------------
    Case("latin1", BASE.replace('name = "bad"', 'name = "bad"\ndescription = "Café"').encode("latin-1"),
         None, "not UTF-8"),
    Case("utf16-bom", BASE.encode("utf-16"), None, "UTF-16"),
    Case("utf16le-no-bom", BASE.encode("utf-16-le"), None, "NUL bytes"),
    Case("utf16be-no-bom", BASE.encode("utf-16-be"), None, "NUL bytes"),
    Case("utf32-bom", BASE.encode("utf-32"), None, "UTF-32"),
    Case("binary", b"\x89PNG\r\n\x1a\n" + bytes(range(128, 256)), None, "not UTF-8"),
    Case("toml-syntax", "[scenario\nname=", None, "not valid TOML"),
    Case("missing-file", None, None, "cannot read"),
    Case("a-folder", "DIR", None, "cannot read: is a folder"),
    # --- non-finite numbers -------------------------------------------------------------------------
    Case("duration-inf", sub("duration = 10.0", "duration = inf"), "scenario.duration", "finite"),
    Case("duration-nan", sub("duration = 10.0", "duration = nan"), "scenario.duration", "finite"),
    Case("step-inf", after("[scenario]", "step = inf"), "scenario.step", "finite"),
    Case("step-nan", after("[scenario]", "step = nan"), "scenario.step", "finite"),
    Case("plant-step-inf", after("[scenario]", "plant_step = inf"), "scenario.plant_step", "finite"),
    Case("host-speed-inf", sub("speed_kmh = 36", "speed = inf"), "hosts.speed", "finite"),
    Case("host-speed-kmh-inf", sub("speed_kmh = 36", "speed_kmh = inf"), "hosts.speed_kmh", "finite"),
    Case("set-speed-inf", sub("set_speed_kmh = 60", "set_speed = inf"), "hosts.set_speed", "finite"),
    Case("set-speed-kmh-nan", sub("set_speed_kmh = 60", "set_speed_kmh = nan"), "hosts.set_speed_kmh", "finite"),
    Case("host-gap-inf", after("[hosts]", "gap = inf"), "hosts.gap", "finite"),
    Case("depart-pos-inf", after("[hosts]", "depart_pos = inf"), "hosts.depart_pos", "finite"),
    Case("depart-inf", after("[hosts]", "depart = inf"), "hosts.depart", "finite"),
    Case("radar-range-inf", after("[hosts]", "radar_range = inf"), "hosts.radar_range", "finite"),
    Case("tau-nan", after("[hosts]", "tau = nan"), "hosts.tau", "finite"),
    Case("lead-speed-inf", sub("speed_kmh = 40", "speed = inf"), "lead.speed", "finite"),
    Case("lead-gap-inf", after("[lead]", "gap = inf"), "lead.gap", "finite"),
    Case("lead-length-inf", after("[lead]", "length = inf"), "lead.length", "finite"),
    Case("phase-speed-inf", add("[[lead.profile]]\nat = 1.0\nspeed = inf"), "lead.profile[0].speed", "finite"),
    Case("phase-accel-inf", add("[[lead.profile]]\nat = 1.0\nspeed = 5.0\naccel = inf"), "lead.profile[0].accel",
         "finite"),
    Case("phase-at-nan", add("[[lead.profile]]\nat = nan\nspeed = 5.0"), "lead.profile[0].at", "finite"),
    Case("cut-in-speed-inf", add("[[cut_in]]\nat = 5.0\nspeed = inf"), "cut_in[0].speed", "finite"),
    Case("cut-in-gap-minus-inf", add("[[cut_in]]\nat = 5.0\nspeed = 10.0\ngap = -inf"), "cut_in[0].gap", "finite"),
    Case("zone-speed-inf", add("[[speed_zone]]\nstart = 100.0\nend = 200.0\nspeed_kmh = inf"),
         "speed_zone[0].speed_kmh", "finite"),
    Case("sign-speed-inf", add("[[speed_sign]]\nat = 1.0\nspeed = inf"), "speed_sign[0].speed", "finite"),
    Case("event-at-inf", add("[[event]]\nat = inf\nkind = 'flat'"), "event[0].at", "finite"),
    Case("param-headway-inf", sub('controller = "edacc"', 'controller = "edacc"\nparams = {time_headway = inf}'),
         "variants.edacc.params.time_headway", "finite"),
    Case("param-a-min-minus-inf", sub('controller = "edacc"', 'controller = "edacc"\nparams = {a_min = -inf}'),
         "variants.edacc.params.a_min", "finite"),
    Case("lanechange-duration-inf", add("[sumo]\nlanechange_duration = inf"), "sumo.lanechange_duration", "finite"),
    Case("block-set-speed-inf", sub("[lead]", "[[hosts.block]]\ncount = 2\nset_speed = inf\n\n[lead]"),
         "hosts.block[0].set_speed", "finite"),
    # --- absurd step counts ---------------------------------------------------------------------------
    Case("duration-huge", sub("duration = 10.0", "duration = 1e300"), "scenario.duration", "steps"),
    Case("step-tiny", after("[scenario]", "step = 1e-9\nplant_step = 1e-9"), "scenario.duration", "steps"),
    Case("plant-step-tiny", after("[scenario]", "plant_step = 1e-9"), "scenario.plant_step", "plant steps"),
    Case("depart-huge", after("[hosts]", "depart = 1e12"), "hosts.depart", "steps"),
    Case("duration-fraction-of-step", sub("duration = 10.0", "duration = 10.05"), "scenario.duration",
         "whole number of steps"),
    # --- wrong types --------------------------------------------------------------------------------
    Case("headway-string", sub('controller = "edacc"', 'controller = "edacc"\nparams = {time_headway = "fast"}'),
         "variants.edacc.params.time_headway", "must be a number, got str"),
    Case("duration-string", sub("duration = 10.0", 'duration = "ten"'), "scenario.duration",
         "must be a number, got str"),
    Case("count-float", sub("count = 2", "count = 1.5"), "hosts.count", "must be an integer"),
    Case("count-bool", sub("count = 2", "count = true"), "hosts.count", "must be an integer"),
    Case("backstop-string", after("[hosts]", 'backstop = "yes"'), "hosts.backstop", "true or false"),
    Case("name-number", sub('name = "bad"', "name = 3"), "scenario.name", "must be a string"),
    Case("extra-args-string", add('[sumo]\nextra_args = "--foo"'), "sumo.extra_args", "list of strings"),
    Case("extra-args-number-item", add('[sumo]\nextra_args = ["--begin", 3]'), "sumo.extra_args[1]",
         "must be a string"),
    Case("variant-not-table", "variants = 3\n" + sub('[variants.edacc]\ncontroller = "edacc"', ""), "variants",
         "must be a table"),
    Case("params-not-table", sub('controller = "edacc"', 'controller = "edacc"\nparams = 3'),
         "variants.edacc.params", "must be a table"),
    Case("trail-law-number", sub('controller = "edacc"', 'controller = "edacc"\nparams = {trail_law = 1}'),
         "variants.edacc.params.trail_law", "must be a string"),
    Case("reference-filter-number", sub('controller = "edacc"',
                                        'controller = "edacc"\nparams = {reference_filter = 1}'),
         "variants.edacc.params.reference_filter", "true or false"),
    Case("block-not-array", add("[hosts.block]\ncount = 2"), "hosts.block", "array of tables"),
    Case("profile-not-tables", after("[lead]", "profile = [1, 2]"), "lead.profile[0]", "must be a table"),
    Case("event-kind-number", add("[[event]]\nat = 1.0\nkind = 3"), "event[0].kind", "must be a string"),
    # --- ranges ---------------------------------------------------------------------------------------
    Case("headway-zero", sub('controller = "edacc"', 'controller = "edacc"\nparams = {time_headway = 0.0}'),
         "variants.edacc.params.time_headway", "must be > 0"),
    Case("a-min-positive", sub('controller = "edacc"', 'controller = "edacc"\nparams = {a_min = 1.0}'),
         "variants.edacc.params.a_min", "must be < 0"),
    Case("a-max-negative", sub('controller = "edacc"', 'controller = "edacc"\nparams = {a_max = -1.0}'),
         "variants.edacc.params.a_max", "must be > 0"),
    Case("param-radar-zero", sub('controller = "edacc"', 'controller = "edacc"\nparams = {radar_range = 0.0}'),
         "variants.edacc.params.radar_range", "must be > 0"),
    Case("max-decel-negative", sub('controller = "edacc"', 'controller = "edacc"\nparams = {max_decel = -4.9}'),
         "variants.edacc.params.max_decel", "must be > 0"),
    Case("flat-emergency-below-flat", sub('controller = "edacc"',
                                          'controller = "edacc"\nparams = {flat_emergency_decel = 1.0}'),
         "variants.edacc.params.flat_emergency_decel", "flat_emergency_decel"),
    Case("floor-above-standstill", sub('controller = "edacc"',
                                       'controller = "edacc"\nparams = {min_gap_floor = 6.0}'),
         "variants.edacc.params.min_gap_floor", "below standstill_gap"),
    Case("jerk-limit-zero", sub('controller = "edacc"', 'controller = "edacc"\nparams = {jerk_limit = 0.0}'),
         "variants.edacc.params.jerk_limit", "must be > 0"),
    Case("lam-zero", sub('controller = "edacc"', 'controller = "edacc"\nparams = {lam = 0.0}'),
         "variants.edacc.params.lam", "must be > 0"),
    Case("trail-law-unknown", sub('controller = "edacc"', 'controller = "edacc"\nparams = {trail_law = "lqr"}'),
         "variants.edacc.params.trail_law", "must be one of"),
    Case("block-param-range", sub("[lead]", '[[hosts.block]]\ncount = 2\nparams = {dwell = -1.0}\n\n[lead]'),
        "hosts.block[0].params.dwell", "must be >= 0"),
    Case("count-zero", sub("count = 2", "count = 0"), "hosts.count", "between 1 and"),
    Case("duration-negative", sub("duration = 10.0", "duration = -1.0"), "scenario.duration", "must be > 0"),
    Case("lane-change-mode-negative", add("[[cut_in]]\nat = 5.0\nspeed = 10.0\nlane_change_mode = -1"),
         "cut_in[0].lane_change_mode", "between 0 and 4095"),
    Case("seed-too-big", after("[scenario]", "seed = 1099511627776"), "scenario.seed", "between 0 and"),
    Case("controller-unknown", sub('controller = "edacc"', 'controller = "EDAC"'), "variants.edacc.controller",
         "did you mean 'edacc'"),
    Case("plant-step-not-dividing", after("[scenario]", "plant_step = 0.03"), "scenario.plant_step", "divide"),
    Case("set-speed-absurd", sub("set_speed_kmh = 60", "set_speed_kmh = 1e308"), "hosts.set_speed_kmh",
         "faster than any road vehicle"),
    Case("set-speed-600-kmh", sub("set_speed_kmh = 60", "set_speed_kmh = 600"), "hosts.set_speed",
         "(600 km/h) is above 250 km/h"),
    Case("set-speed-100-m-s", sub("set_speed_kmh = 60", "set_speed = 100"), "hosts.set_speed",
         "100 m/s (360 km/h) is above 250 km/h"),
    Case("block-set-speed-300-kmh", sub("[lead]", "[[hosts.block]]\ncount = 2\nset_speed_kmh = 300\n\n[lead]"),
         "hosts.block[0].set_speed", "(300 km/h) is above 250 km/h"),
    Case("fault-host-of-one", sub("count = 2", "count = 1") + "\n[[sensors.fault]]\nkind = 'stuck'\nat = 1.0\nhost = 1\n",
         "sensors.fault[0].host", "there is only 1 host"),
    Case("param-absurd", sub('controller = "edacc"', 'controller = "edacc"\nparams = {time_headway = 1e300}'),
         "variants.edacc.params.time_headway", "absurdly large"),
    # --- huge values: a short excerpt only ------------------------------------------------------------
    Case("value-2MB", sub('controller = "edacc"', f'controller = "{HUGE}"'), "variants.edacc.controller",
         "must be one of"),
    Case("key-1MB", after("[hosts]", f'{"k" * 1_000_000} = 1'), "hosts.kkkk", "unknown key"),
    Case("type-with-long-list", sub("duration = 10.0", f"duration = [{', '.join(['1'] * 10_000)}]"),
         "scenario.duration", "must be a number, got list"),
    # --- timed items after the end of the run -------------------------------------------------------
    Case("event-after-end", add("[[event]]\nat = 60.0\nkind = 'flat'"), "event[0].at", "end of the run at t = 10"),
    Case("cut-in-after-end", add("[[cut_in]]\nat = 12.0\nspeed = 10.0"), "cut_in[0].at", "end of the run"),
    Case("cut-out-after-end", add("[[cut_in]]\nat = 5.0\nspeed = 10.0\nleave_at = 30.0"), "cut_in[0].leave_at",
         "end of the run"),
    Case("sign-after-end", add("[[speed_sign]]\nat = 10.0\nspeed_kmh = 50"), "speed_sign[0].at", "end of the run"),
    Case("phase-after-end", add("[[lead.profile]]\nat = 11.0\nspeed = 5.0"), "lead.profile[0].at",
         "end of the run"),
    # --- sensor models and faults ([sensors.radar], [[sensors.fault]], [driver]) -----------------------
    Case("radar-model-unknown", add("[sensors.radar]\nmodel = 'lidar'"), "sensors.radar.model", "must be one of"),
    Case("radar-latency-negative", add("[sensors.radar]\nlatency = -0.1"), "sensors.radar.latency", ">= 0"),
    Case("radar-latency-inf", add("[sensors.radar]\nlatency = inf"), "sensors.radar.latency", "finite"),
    Case("radar-alpha-above-1", add("[sensors.radar]\nalpha = 1.5"), "sensors.radar.alpha", "(0, 1]"),
    Case("radar-beta-zero", add("[sensors.radar]\nbeta = 0.0"), "sensors.radar.beta", "> 0"),
    Case("radar-unknown-key", add("[sensors.radar]\ncycle = 0.08"), "sensors.radar.cycle", "unknown key"),
    Case("fault-kind-unknown", add("[[sensors.fault]]\nkind = 'blind'\nat = 1.0"), "sensors.fault[0].kind",
         "must be one of"),
    Case("fault-at-missing", add("[[sensors.fault]]\nkind = 'stuck'"), "sensors.fault[0].at", "required"),
    Case("fault-after-end", add("[[sensors.fault]]\nkind = 'stuck'\nat = 20.0"), "sensors.fault[0].at",
         "end of the run"),
    Case("fault-host-missing", add("[[sensors.fault]]\nkind = 'stuck'\nat = 1.0\nhost = 2"),
         "sensors.fault[0].host", "only 2 hosts"),
    Case("fault-duration-zero", add("[[sensors.fault]]\nkind = 'stuck'\nat = 1.0\nduration = 0.0"),
         "sensors.fault[0].duration", "> 0"),
    Case("fault-param-of-other-kind", add("[[sensors.fault]]\nkind = 'stuck'\nat = 1.0\ndistance = 5.0"),
         "sensors.fault[0].distance", "not a parameter of kind 'stuck'"),
    Case("fault-ghost-no-distance", add("[[sensors.fault]]\nkind = 'ghost'\nat = 1.0"),
         "sensors.fault[0].distance", "required for kind 'ghost'"),
    Case("fault-probability-above-1", add("[[sensors.fault]]\nkind = 'dropout'\nat = 1.0\nprobability = 1.5"),
         "sensors.fault[0].probability", "[0, 1]"),
    Case("fault-noise-without-sigma", add("[[sensors.fault]]\nkind = 'noise'\nat = 1.0"),
         "sensors.fault[0].sigma_gap", "sigma_gap or sigma_rate"),
    Case("fault-sigma-negative", add("[[sensors.fault]]\nkind = 'noise'\nat = 1.0\nsigma_gap = -1.0"),
         "sensors.fault[0].sigma_gap", ">= 0"),
    Case("fault-limit-zero", add("[[sensors.fault]]\nkind = 'gps_limit'\nat = 1.0\nlimit_kmh = 0"),
         "sensors.fault[0].limit_kmh", "> 0"),
    Case("fault-latency-string", add("[[sensors.fault]]\nkind = 'latency'\nat = 1.0\nlatency = 'long'"),
         "sensors.fault[0].latency", "must be a number"),
    Case("fault-not-array", add("[sensors]\nfault = 3"), "sensors.fault", "array of tables"),
    Case("driver-reaction-negative", add("[driver]\nreaction_time = -1.0"), "driver.reaction_time", ">= 0"),
    Case("driver-takeover-string", add("[driver]\ntakeover = 'yes'"), "driver.takeover", "true or false"),
    Case("check-param-zero", sub('controller = "edacc"', 'controller = "edacc"\nparams = {check_range_jump = 0.0}'),
         "variants.edacc.params.check_range_jump", "> 0"),
    # --- unsafe names -------------------------------------------------------------------------------
    Case("name-dotdot", sub('name = "bad"', 'name = "../evil"'), "scenario.name", "not a path"),
    Case("name-absolute", sub('name = "bad"', 'name = "/tmp/evil"'), "scenario.name", "not a path"),
    Case("name-empty", sub('name = "bad"', 'name = ""'), "scenario.name", "empty"),
    Case("name-dots", sub('name = "bad"', 'name = ".."'), "scenario.name", ". or .."),
    Case("name-control", sub('name = "bad"', 'name = "a\\nb"'), "scenario.name", "control characters"),
    Case("name-long", sub('name = "bad"', f'name = "{"n" * 101}"'), "scenario.name", "at most 100"),
    Case("variant-name-path", sub("[variants.edacc]", '[variants."a/b"]'), "variants.a/b", "not a path"),
    # --- unknown keys and their hints ---------------------------------------------------------------
    Case("unknown-key", after("[hosts]", "speeed = 3"), "hosts.speeed", "did you mean 'speed'"),
    Case("unknown-kph", sub("speed_kmh = 36", "speed_kph = 36"), "hosts.speed_kph", "did you mean 'speed_kmh'"),
    Case("unknown-param", sub('controller = "edacc"', 'controller = "edacc"\nparams = {headway = 1.0}'),
         "variants.edacc.params.headway", "or 'time_headway'?"),
    Case("use-switch-in-params", sub('controller = "edacc"', 'controller = "edacc"\nparams = {use_flat = false}'),
         "variants.edacc.params.use_flat", "set by the controller"),
    Case("unknown-table", add("[traffik]\nroute_files = []"), "traffik", "did you mean 'traffic'"),
    # --- checks that need the network (validate and run alike, before anything starts) ----------------
    Case("network-unknown", after("[scenario]", 'network = "autobahn"'), "scenario.network", "unknown network"),
    Case("zone-outside-route", add("[[speed_zone]]\nstart = 20000.0\nend = 21000.0\nspeed_kmh = 50"),
         "speed_zone", "outside the main route"),
    Case("zones-on-osm", after("[scenario]", 'network = "A10KW"') + "\n[[speed_zone]]\nstart = 10.0\nend = 200.0"
         "\nspeed_kmh = 50\n", "speed_zone", "only for own networks"),
    Case("sign-edge-unknown", add("[[speed_sign]]\nat = 1.0\nspeed_kmh = 50\nedges = ['nope']"),
         "speed_sign[0].edges", "'nope' is not an edge"),
    Case("depart-pos-beyond-road", after("[hosts]", "depart_pos = 20000.0"), "hosts.depart_pos",
         "beyond the end of the main route"),
    Case("lead-beyond-road", after("[hosts]", "depart_pos = 11960.0"), "hosts.depart_pos", "lead's front"),
    Case("string-too-long", sub("count = 2", "count = 2000"), "hosts.count", "[motorway] length sets a longer one"),
    Case("string-too-long-for-its-motorway", sub("count = 2", "count = 2000") + "\n[motorway]\nlength = 30000.0\n",
         "hosts.count", "of motorway (30000 m"),
    Case("motorway-length-negative", add("[motorway]\nlength = -5.0"), "motorway.length", "must be > 0"),
    Case("motorway-length-huge", add("[motorway]\nlength = 2e6"), "motorway.length", "<= 1e+06 m"),
    Case("motorway-lanes-9", add("[motorway]\nlanes = 9"), "motorway.lanes", "between 1 and 8"),
    Case("motorway-lanes-string", add("[motorway]\nlanes = 'two'"), "motorway.lanes", "integer"),
    Case("motorway-unknown-key", add("[motorway]\nwidth = 3.5"), "motorway.width", "unknown key"),
    Case("motorway-on-onramp", after("[scenario]", 'network = "onramp"') + "\n[motorway]\nlength = 20000.0\n",
         "motorway", "only for scenario.network = \"motorway\""),
    Case("motorway-one-lane-no-cut-in-lane", add("[motorway]\nlanes = 1\n[[cut_in]]\nat = 5.0\nspeed = 10.0"),
         "cut_in[0].from_lane", "at most 1 lanes"),
    Case("count-10-million", sub("count = 2", "count = 10000000"), "hosts.count", "between 1 and 10000"),
    Case("blocks-too-many", sub("count = 2\n", "").replace(
        "[lead]", "[[hosts.block]]\ncount = 9000\n[[hosts.block]]\ncount = 9000\n\n[lead]"),
        "hosts.block", "at most 10000"),
    Case("lane-missing", after("[hosts]", "lane = 5"), "hosts.lane", "does not exist"),
    Case("lane-missing-onramp", after("[scenario]", 'network = "onramp"').replace("[hosts]\n", "[hosts]\nlane = 2\n"),
         "hosts.lane", "does not exist on edge 'mw_in'"),
    Case("cut-in-lane-missing", add("[[cut_in]]\nat = 5.0\nspeed = 10.0\nfrom_lane = 7"), "cut_in[0].from_lane",
         "does not exist"),
    Case("cut-in-default-lane-missing", after("[hosts]", "lane = 2") + "\n[[cut_in]]\nat = 5.0\nspeed = 10.0\n",
         "cut_in[0].from_lane", "the default"),
    Case("cut-in-gap-beyond-route", add("[[cut_in]]\nat = 5.0\nspeed = 10.0\ngap = 50000.0"), "cut_in[0].gap",
         "does not fit"),
    Case("lead-leaves-route", sub("duration = 10.0", "duration = 600.0").replace("speed_kmh = 40", "speed_kmh = 100"),
         "scenario.duration", "reaches the end of the main route"),
    Case("host-speed-meant-kmh", sub("speed_kmh = 36", "speed = 100"), "hosts.speed", "did you mean speed_kmh = 100"),
    Case("lead-speed-above-vtype", sub("speed_kmh = 40", "speed_kmh = 300"), "lead.speed", "faster than"),
    Case("sumo-acc-faster-than-set-speed", sub("speed_kmh = 36", "speed_kmh = 80") + '\n[variants.s]\n'
         'controller = "sumo-acc"\n', "hosts.speed", "sumo-acc"),
    Case("route-file-missing", add('[traffic]\nroute_files = ["nope.rou.xml"]'), "traffic.route_files[0]",
         "no such file"),
    Case("extra-args-unknown-option", add('[sumo]\nextra_args = ["--bogus", "3"]'), "sumo.extra_args[0]",
         "not an option of sumo"),
    Case("extra-args-bad-number", add('[sumo]\nextra_args = ["--begin", "abc"]'), "sumo.extra_args",
         "sumo refuses them"),
    Case("extra-args-bad-bool", add('[sumo]\nextra_args = ["--ignore-route-errors", "maybe"]'), "sumo.extra_args",
         "not a valid bool"),
    Case("extra-args-missing-input", add('[sumo]\nextra_args = ["--weight-files", "nope.xml"]'),
         "sumo.extra_args", "nope.xml"),
    Case("extra-args-reserved", add('[sumo]\nextra_args = ["--step-length", "0.5"]'), "sumo.extra_args[0]",
         "use scenario.step"),
    Case("extra-args-reserved-synonym", add('[sumo]\nextra_args = ["-n", "x.net.xml"]'), "sumo.extra_args[0]",
         "use scenario.network"),
    Case("extra-args-duplicate", add('[sumo]\nextra_args = ["--begin", "1", "--begin", "2"]'), "sumo.extra_args",
         "already set"),
    Case("extra-args-positional", add('[sumo]\nextra_args = ["stray"]'), "sumo.extra_args", "stray"),
    # --- traffic.penetration (hosts drawn from the demand) ---------------------------------------------
    Case("penetration-above-one", add('[traffic]\npenetration = 1.5'), "traffic.penetration", "between 0 and 1"),
    Case("penetration-negative", add('[traffic]\npenetration = -0.1'), "traffic.penetration", "between 0 and 1"),
    Case("penetration-no-demand", add('[traffic]\npenetration = 0.3'), "traffic.penetration", "OSM network"),
    Case("penetration-window-zero", add('[traffic]\npenetration = 0.3\npenetration_window = 0.0'),
         "traffic.penetration_window", "> 0"),
] + [  # --- valA: the careless-user review of issue 9 -----------------------------------------------------
    # files that are not regular, or too large, refused before a byte is read (/dev/zero read to 24 GB)
    Case("dev-zero", "/dev/zero", None, "cannot read: is a character device", path="/dev/zero"),
    Case("fifo", "FIFO", None, "cannot read: is a FIFO"),
    Case("oversized", "SPARSE", None, "larger than any scenario file (8.0 MiB at most)"),
    Case("int-5000-digits", sub("duration = 10.0", "duration = 1" + "0" * 5000), None, "not valid TOML"),
    Case("trace-a-folder", sub("[lead]\nspeed_kmh = 40", TRACE.format(file="tr-dir")), "lead.input.file",
         "is a folder, not a file", files=(("tr-dir", "DIR"),)),
    Case("trace-fifo", sub("[lead]\nspeed_kmh = 40", TRACE.format(file="tr.fifo.csv")), "lead.input.file",
         "is a FIFO", files=(("tr.fifo.csv", "FIFO"),)),
    Case("trace-oversized", sub("[lead]\nspeed_kmh = 40", TRACE.format(file="big.csv")), "lead.input.file",
         "larger than any lead trace", files=(("big.csv", f"SPARSE:{300 * 2**20}"),)),
    Case("route-file-a-folder", add('[traffic]\nroute_files = ["routes"]'), "traffic.route_files[0]",
         "is a folder", files=(("routes", "DIR"),)),
    # integers beyond the largest float: one line, not an OverflowError
    Case("duration-int-400-zeros", sub("duration = 10.0", "duration = 1" + "0" * 400), "scenario.duration",
         "must be a finite number"),
    Case("speed-kmh-int-401-digits", sub("speed_kmh = 36", f"speed_kmh = {10**400}"), "hosts.speed_kmh",
         "must be a finite number"),
    Case("param-jerk-huge-int", sub('controller = "edacc"', f'controller = "edacc"\nparams = {{jerk_limit = {10**400}}}'),
         "variants.edacc.params.jerk_limit", "must be a finite number"),
    Case("log-every-huge-int", after("[scenario]", f"log_every = {10**400}"), "scenario.log_every",
         "too large an integer"),
    Case("sumo-table-huge-int", add(f'[variants.s]\ncontroller = "sumo-acc"\nblock.0.sumo = '
                                    f'{{gapClosingControlGainSpeed = {10**400}}}'),
         "variants.s.block.0.sumo.gapClosingControlGainSpeed", "must be a finite number"),
    Case("block-index-5000-digits", sub('controller = "edacc"', 'controller = "edacc"\nblock.' + "1" * 5000 + " = {}"),
         "variants.edacc.block.111", "no such block"),
    # ranges with a physical limit (cosim.scenario.limits)
    Case("trace-speed-200", sub("[lead]\nspeed_kmh = 40", TRACE.format(file="fast.csv")), "lead.input.value_column",
         "row 1 of the trace: 200 m/s", files=(("fast.csv", "t,v\n0,10\n1,200\n2,12\n"),)),
    Case("trace-nan-is-plain", sub("[lead]\nspeed_kmh = 40", TRACE.format(file="nan.csv")), "lead.input.value_column",
         "row 1 is not a finite number (nan)", files=(("nan.csv", "t,v\n0,10\n1,nan\n2,12\n"),)),
    Case("phase-speed-200", add("[[lead.profile]]\nat = 1.0\nspeed = 200.0"), "lead.profile[0].speed",
         "faster than cosim's SUMO vehicles drive (70 m/s"),
    Case("phase-speed-kmh-300", add("[[lead.profile]]\nat = 1.0\nspeed_kmh = 300"), "lead.profile[0].speed_kmh",
         "faster than cosim's SUMO vehicles"),
    Case("sinusoid-peak-above-70", sub("[lead]\nspeed_kmh = 40", "[lead.input]\nkind = 'sinusoid'\nmean = 60.0\n"
                                       "amplitude = 20.0\nfrequency = 0.1"), "lead.input.amplitude",
         "mean + amplitude = 80 m/s"),
    Case("step-speed1-200", sub("[lead]\nspeed_kmh = 40", "[lead.input]\nkind = 'step'\nspeed0 = 10.0\n"
                                "speed1 = 200.0\nat = 1.0"), "lead.input.speed1", "faster than"),
    Case("pulse-decel-1000", sub("[lead]\nspeed_kmh = 40", "[lead.input]\nkind = 'pulse'\nspeed = 10.0\n"
                                 "decel = 1000.0\nduration = 1.0"), "lead.input.decel", "tyre limit"),
    Case("warm-up-beyond-run", after("[scenario]", "warm_up = 20.0"), "scenario.warm_up",
         "not below scenario.duration = 10 s"),
    Case("warm-up-1e300", after("[scenario]", "warm_up = 1e300"), "scenario.warm_up", "not below scenario.duration"),
    Case("a-max-1e-300", sub('controller = "edacc"', 'controller = "edacc"\nparams = {a_max = 1e-300}'),
         "variants.edacc.params.a_max", "must be between 0.1 m/s^2"),
    Case("max-decel-100", sub('controller = "edacc"', 'controller = "edacc"\nparams = {max_decel = 100.0}'),
         "variants.edacc.params.max_decel", "tyre limit"),
    Case("hosts-tau-1e6", after("[hosts]", "tau = 1e6"), "hosts.tau", "<= 30 s"),
    Case("block-tau-1e6", sub("[lead]", "[[hosts.block]]\ncount = 2\ntau = 1e6\n\n[lead]"), "hosts.block[0].tau",
         "<= 30 s"),
    Case("radar-range-1e12", after("[hosts]", "radar_range = 1e12"), "hosts.radar_range", "<= 500 m"),
    Case("param-radar-range-1e4", sub('controller = "edacc"', 'controller = "edacc"\nparams = {radar_range = 1e4}'),
         "variants.edacc.params.radar_range", "<= 500 m"),
    Case("ghost-distance-1e9", add("[[sensors.fault]]\nkind = 'ghost'\nat = 1.0\ndistance = 1e9"),
         "sensors.fault[0].distance", "<= 500 m"),
    Case("driver-reaction-1e300", add("[driver]\nreaction_time = 1e300"), "driver.reaction_time", "<= 30 s"),
    Case("param-reaction-1e3", sub('controller = "edacc"', 'controller = "edacc"\nparams = {reaction_time = 1e3}'),
         "variants.edacc.params.reaction_time", "<= 30 s"),
    Case("sign-edges-empty", add("[[speed_sign]]\nat = 1.0\nspeed_kmh = 50\nedges = []"), "speed_sign[0].edges",
         "is empty"),
    Case("cut-in-gap-zero", add("[[cut_in]]\nat = 5.0\nspeed = 10.0\ngap = 0.0"), "cut_in[0].gap", "must be > 0"),
    # a variant's controller that would silently override every block's own
    Case("variant-controller-over-blocks", sub("count = 2\n", "").replace(
        "[lead]", "[[hosts.block]]\ncount = 1\ncontroller = 'acc'\n[[hosts.block]]\ncount = 1\n"
                  "controller = 'sumo-acc'\n\n[lead]"), "variants.edacc.controller", "applies to no block"),
    # extremes found by sweeping every number key through 1e308, 1e-308, -1e308, 10**300 (in-process)
    Case("ring-circumference-1e308", add("[ring]\ncircumference = 1e308"), "ring.circumference", "<= 100000 m"),
    Case("chirp-duration-1e308", sub("[lead]\nspeed_kmh = 40", "[lead.input]\nkind = 'chirp'\nmean = 10.0\n"
                                     "amplitude = 2.0\nf0 = 0.1\nf1 = 1.0\nduration = 1e308"), "lead.input.duration",
         "longer than any run"),
    Case("beacon-period-1e308", add("[v2v]\nbeacon_period = 1e308"), "v2v.beacon_period", "steps"),
    Case("step-accel-1e308", sub("[lead]\nspeed_kmh = 40", "[lead.input]\nkind = 'step'\nspeed0 = 10.0\n"
                                 "speed1 = 2.0\nat = 1.0\naccel = 1e308"), "lead.input.accel", "<= 1e+06 m/s^2"),
    # plain values in messages, not Python reprs
    Case("zone-too-short", add("[[speed_zone]]\nstart = 500.0\nend = 500.5\nspeed_kmh = 50"), "speed_zone[0].end",
         "after start = 500 m"),
]


def _make(f: Path, data: str) -> None:
    """A special file: "DIR" a folder, "FIFO" a named pipe, "SPARSE[:n]" n (9 MiB) bytes of zeros, else text."""
    if data == "DIR":
        f.mkdir()
    elif data == "FIFO":
        os.mkfifo(f)
    elif data.startswith("SPARSE"):
        with open(f, "wb") as fh:  # sparse: no disk space, but stat gives its size
            fh.truncate(int(data.partition(":")[2] or 9 * 2**20))
    else:
        f.write_text(data, encoding="utf-8")


def _write(folder: Path, case: Case) -> Path:
    if case.path is not None:
        return Path(case.path)
    f = folder / f"{case.id}.toml"
    sub_folder = folder / case.id  # the case's own files, beside a scenario of its own
    if case.files:
        sub_folder.mkdir()
        f = sub_folder / "scenario.toml"
        for name, data in case.files:
            _make(sub_folder / name, data)
    if case.data in ("DIR", "FIFO", "SPARSE"):
        _make(f, case.data)
    elif isinstance(case.data, bytes):
        f.write_bytes(case.data)
    elif isinstance(case.data, str):
        f.write_text(case.data, encoding="utf-8")
    return f


def _cosim(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, tuple[Path, Path, subprocess.CompletedProcess, subprocess.CompletedProcess]]:
    """Every case through `cosim run` and `cosim validate`, in parallel real subprocesses."""
    folder = tmp_path_factory.mktemp("bad")
    files = {c.id: _write(folder, c) for c in CASES}
    outs = {c.id: folder / f"out-{c.id}" for c in CASES}
    with cf.ThreadPoolExecutor(max_workers=max(2, 2 * (os.cpu_count() or 1))) as pool:
        runs = {c.id: pool.submit(_cosim, "run", files[c.id], "--out", outs[c.id], cwd=folder) for c in CASES}
        vals = {c.id: pool.submit(_cosim, "validate", files[c.id], cwd=folder) for c in CASES}
        return {c.id: (files[c.id], outs[c.id], runs[c.id].result(), vals[c.id].result()) for c in CASES}


def test_enough_distinct_cases():
    assert len({c.id for c in CASES}) == len(CASES) >= 60
    data = [c.data for c in CASES]
    assert len({d if isinstance(d, (str, bytes)) else repr(d) for d in data}) == len(data)  # all different inputs


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_written(outcomes, case):
    f, out, run, val = outcomes[case.id]
    for p in (run, val):
        assert "Traceback" not in p.stderr, p.stderr[-2000:]
        assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
        lines = p.stderr.splitlines()
        assert len(lines) == 1, p.stderr[-2000:]
        line = lines[0]
        assert len(line) < len(str(f)) + 1300, len(line)  # a short excerpt, never the whole value
        prefix = f"error: {f}: "
        assert line.startswith(prefix), line
        problem = line[len(prefix):]
        if case.key is not None:
            assert problem.startswith(case.key), (case.key, line)
        assert case.words in problem, (case.words, line)
        assert "np.float64" not in line and "Zone(" not in line, line  # plain values, not Python reprs
        assert p.stdout == ""
    assert not out.exists(), sorted(os.listdir(out))
    assert run.stderr == val.stderr  # validate agrees with run


def test_a_huge_value_is_quoted_as_an_excerpt(outcomes):
    _, _, run, _ = outcomes["value-2MB"]
    assert "xxx..." in run.stderr and len(run.stderr) < 600


BLOCKS = BASE.replace("count = 2\n", "").replace("[lead]", """[[hosts.block]]
count = 1
controller = 'acc'
[[hosts.block]]
count = 1
controller = 'sumo-acc'
[[hosts.block]]
count = 1

[lead]""").replace("duration = 10.0", "duration = 2.0")


def test_a_blocks_own_controller_is_what_runs(tmp_path):
    """docs/scenarios.md: a block's controller defaults to the variant's, so a block that names its own
    keeps it (issue 9: under [variants.edacc] controller = "edacc" every host ran edacc).  The log's
    controller column of each string position is the scenario's, and the resolved scenario written
    next to the results gives the same blocks."""
    import pandas as pd

    from cosim.scenario.model import load

    f = tmp_path / "blocks.toml"
    f.write_text(BLOCKS, encoding="utf-8")
    p = _cosim("run", f, "--out", tmp_path / "out", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    log = pd.read_parquet(tmp_path / "out" / "log.parquet", columns=["role", "string_pos", "controller"])
    hosts = log[log.role == "host"]
    assert {pos: set(g.controller) for pos, g in hosts.groupby("string_pos")} == {
        0: {"acc"}, 1: {"sumo-acc"}, 2: {"edacc"}}  # the third block names none: the variant's
    resolved = load(tmp_path / "out" / "scenario.toml").variant("edacc")
    assert [b.controller for b in resolved.blocks] == ["acc", "sumo-acc", "edacc"]
    # a variant's block.N.controller still changes a block's own
    over = load_text(tmp_path, BLOCKS.replace('controller = "edacc"', 'controller = "edacc"\nblock.0.controller = "cc"'))
    assert [b.controller for b in over.variant("edacc").blocks] == ["cc", "sumo-acc", "edacc"]


def test_a_variant_controller_no_block_takes_is_refused_not_ignored(tmp_path):
    from cosim.scenario.schema import ScenarioError

    text = BLOCKS.replace("[[hosts.block]]\ncount = 1\n\n[lead]", "[lead]")  # both blocks name their own
    with pytest.raises(ScenarioError) as e:
        load_text(tmp_path, text)
    assert e.value.key == "variants.edacc.controller" and "applies to no block" in e.value.problem
    # the variant's controller equal to every block's own overrides nothing: accepted
    same = text.replace("controller = 'sumo-acc'", "controller = 'acc'").replace('controller = "edacc"',
                                                                                 'controller = "acc"')
    assert [b.controller for b in load_text(tmp_path, same).variant("edacc").blocks] == ["acc", "acc"]


def load_text(folder: Path, text: str):
    from cosim.scenario.model import load

    f = folder / "s.toml"
    f.write_text(text, encoding="utf-8")
    return load(f)
