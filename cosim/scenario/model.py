"""Scenario files: TOML, validated at load time, resolved to SI dataclasses.

    scenario = load("scenarios/paper_fig5.toml")

Every key, its unit and its default are declared once in SCHEMA below; `docs/scenarios.md`
lists them.  Unknown keys are errors.  Paths are resolved relative to the scenario
file.  `resolved_toml(scenario)` gives the fully resolved scenario (SI keys, every
default filled in) that is written next to the results.

`load` checks everything that needs no road network: types, finite values, ranges, names,
timed items within the run, step counts; implausible values become `Scenario.warnings`.
The checks against the network (and a dry start of SUMO for `sumo.extra_args`) are in
cosim.scenario.check, whose `validate_all` is what `cosim validate` and `cosim run` call.
"""

from __future__ import annotations

import codecs
import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..control.params import CACC_SETTABLE, CACCParams, ControllerParams
from ..events import KINDS as EVENT_KINDS
from ..events import HostEvent
from ..kinds import CONTROLLERS, HOST_STARTS, PLANTS, V2V_CONTROLLERS, controller_kind, plant_lag
from ..sensors.faults import FAULT_KINDS, FAULT_PARAMS, FaultSpec
from ..sensors.radar import RADAR_MODELS, RadarParams
from ..takeover import REACTION_TIME, TakeoverParams
from ..timing import check_steps
from ..road import MAX_LANES, MAX_ROAD_LENGTH, MIN_ZONE_LENGTH, RING_DEFAULT_CIRCUMFERENCE, NetworkError, SpeedZone, sumo_home
from ..profiles import (TIME_UNITS, BrakePulse, Chirp, LeadProfile, Phase, Piecewise, Sinusoid, Step, Trace,
                        initial_speed, load_trace, onset)
from ..sumo.additional import tunables_of
from ..humans import HUMAN_LENGTH, HUMAN_MODELS
from ..v2v import ChannelParams
from ..vehicle.params import PRESETS, preset
from . import params as cp
from .files import MAX_SCENARIO_BYTES, MAX_TRACE_BYTES, file_problem
from .limits import (MAX_ACCEL, MAX_DECEL, MAX_RADAR_RANGE, MAX_RING_CIRCUMFERENCE, MAX_TIME_CONSTANT, MAX_VEHICLE_SPEED,
                     MAX_RAMP, RADAR, RAMP, TIME, TYRE_LIMIT, within)
from .names import name_problem
from .schema import (
    PLAUSIBLE_SPEED,
    Key,
    ScenarioError,
    ScenarioWarning,
    Validator,
    did_you_mean,
    excerpt,
    int_range,
    key_excerpt,
    non_negative,
    plain,
    positive,
)

# CONTROLLERS (the `controller` choices) are cosim.kinds.KINDS's names
HOST_PLACEMENTS = ("insert", "take_over")  # hosts.placement (docs/traffic.md, "Placement by take-over")
LEADER_CONTROLLERS = ("edacc", "acc", "cacc")  # cosim's own controllers that follow a leader (cc ignores it)

PENETRATION_WINDOW = 60.0  # s: cars departing this long before hosts.depart can be drawn (docs/traffic.md)
PENETRATION_MARGIN = 1000.0  # m: drawn cars this close to the route's end stay human (A10: the bottleneck edge)
MAX_HOSTS = 10_000


def _only_hosts(n: int) -> str:
    """The problem of a host index >= the host count, in good English."""
    return "there is only 1 host" if n == 1 else f"there are only {n} hosts"


def unit_interval(x) -> str | None:
    return None if 0.0 <= x <= 1.0 else "must be between 0 and 1"
  # hosts in a string: far more than any route holds (12 km / 5 m = 2400 cars)
MAX_STEPS = 100_000_000  # SUMO steps in a run, the insertion delay (hosts.depart) included
MAX_SUBSTEPS = 1000  # plant steps per controller step
MAX_PLANT_STEP = 0.02  # s: above this the driveline's Heun integration loses accuracy.  Measured
# against plant_step = 0.001 s over a 30 s throttle/coast/brake run (paper-car, phem-eu4-gasoline):
# max speed error 0.3-0.6 mm/s at 0.01 s, 1.0-1.5 at 0.02 s, 6-8 at 0.05 s, 25-27 at 0.1 s.
MIN_LOG_RATE = 1.0  # Hz: a log coarser than this misses braking manoeuvres
MAX_LOG_ROWS = 10_000_000  # log rows per variant; about 250 bytes each in memory when merged
SUMO_INT = 2**31 - 1  # SUMO's options are 32-bit signed integers


def _phase_keys() -> dict[str, Key]:
    return {
        "at": Key("float", required=True, check=non_negative, unit="s", doc="when the ramp starts"),
        "speed": Key("speed", required=True, check=non_negative, unit="m/s", doc="target speed"),
        "accel": Key("float", 1.0, check=within(0, MAX_RAMP, "m/s^2", RAMP), unit="m/s^2",
                     doc=f"ramp rate towards the target, (0, {MAX_RAMP:g}] (a large value, e.g. 100, is a step)"),
    }


INPUT_KINDS = ("ramps", "sinusoid", "chirp", "pulse", "step", "trace")
TRACE_UNIT_DOC = "[time unit, value unit]: s or ms; m/s or km/h (speed), m/s^2 (accel)"


def _input_keys() -> dict[str, Key]:
    """[lead.input]: one table for every kind; which keys a kind takes is INPUT_FIELDS."""
    return {
        "kind": Key("str", required=True, choices=INPUT_KINDS,
                    doc="ramps (lead.speed and [[lead.profile]]), sinusoid, chirp, pulse, step or trace"),
        "mean": Key("speed", None, check=positive, unit="m/s", doc="sinusoid, chirp: mean speed"),
        "amplitude": Key("speed", None, check=non_negative, unit="m/s", doc="sinusoid, chirp: amplitude (<= mean)"),
        "frequency": Key("float", None, check=positive, unit="Hz", doc="sinusoid: frequency (below 1/(2 step))"),
        "f0": Key("float", None, check=positive, unit="Hz", doc="chirp: frequency at start"),
        "f1": Key("float", None, check=positive, unit="Hz", doc="chirp: frequency at start + duration"),
        "sweep": Key("str", None, choices=("linear", "log"), doc="chirp: linear or log (default linear)"),
        "start": Key("float", None, check=non_negative, unit="s", doc="sinusoid, chirp: when it starts (default 0)"),
        "duration": Key("float", None, check=positive, unit="s",
                        doc="chirp: length of the sweep (default 600); pulse: length of the braking"),
        "speed": Key("speed", None, check=non_negative, unit="m/s", doc="pulse: speed before the pulse"),
        "decel": Key("float", None, check=within(0, MAX_DECEL, "m/s^2", TYRE_LIMIT), unit="m/s^2",
                     doc=f"pulse: deceleration (a magnitude), (0, {MAX_DECEL:.1f}]: the tyre limit, 1.2 g "
                         "(Wong 2008)"),
        "at": Key("float", None, check=non_negative, unit="s", doc="pulse, step: when it starts (pulse default 0)"),
        "recover_accel": Key("float", None, check=within(0, MAX_ACCEL, "m/s^2", TYRE_LIMIT, lo_open=False),
                             unit="m/s^2", doc=f"pulse: ramp back to speed at this rate, [0, {MAX_ACCEL:.1f}] "
                                               "(default 0: stay low)"),
        "speed0": Key("speed", None, check=non_negative, unit="m/s", doc="step: speed before"),
        "speed1": Key("speed", None, check=non_negative, unit="m/s", doc="step: speed after"),
        "accel": Key("float", None, check=within(0, MAX_RAMP, "m/s^2", RAMP), unit="m/s^2",
                     doc=f"step: ramp rate, (0, {MAX_RAMP:g}] (default: an exact step)"),
        "file": Key("str", None, doc="trace: CSV (.csv, .csv.gz) or parquet file, relative to the scenario file"),
        "time_column": Key("str", None, doc="trace: column of times"),
        "value_column": Key("str", None, doc="trace: column of speeds or accelerations"),
        "quantity": Key("str", None, choices=("speed", "accel"), doc="trace: what value_column holds (default speed)"),
        "units": Key("list[str]", None, doc=f"trace: {TRACE_UNIT_DOC} (default [s, m/s])"),
        "v0": Key("speed", None, check=non_negative, unit="m/s", doc="trace of accel: speed at t = 0 (required)"),
        "t0": Key("float", None, unit="s", doc="trace: trace time at simulation time 0 (default: its first time)"),
    }


# kind -> (required keys, optional keys) of [lead.input]
INPUT_FIELDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "ramps": ((), ()),
    "sinusoid": (("mean", "amplitude", "frequency"), ("start",)),
    "chirp": (("mean", "amplitude", "f0", "f1"), ("start", "duration", "sweep")),
    "pulse": (("speed", "decel", "duration"), ("at", "recover_accel")),
    "step": (("speed0", "speed1", "at"), ("accel",)),
    "trace": (("file", "time_column", "value_column"), ("quantity", "units", "v0", "t0")),
}


def _block_keys() -> dict[str, Key]:
    return {
        "count": Key("int", 1, check=int_range(1, MAX_HOSTS), doc="hosts in this block"),
        "controller": Key("str", None, choices=CONTROLLERS, doc="default: the variant's controller"),
        "vehicle": Key("str", None, choices=tuple(PRESETS), doc="default: hosts.vehicle"),
        "plant": Key("str", None, choices=PLANTS, doc="default: hosts.plant"),
        "tau": Key("float", None, check=within(0, MAX_TIME_CONSTANT, "s", TIME), unit="s",
                   doc=f"lag plant time constant, (0, {MAX_TIME_CONSTANT:g}] (default: hosts.tau)"),
        "set_speed": Key("speed", None, check=positive, unit="m/s", doc="default: hosts.set_speed"),
        "params": Key("dict", {}, doc="ControllerParams overrides for this block"),
        "sumo": Key("dict", {}, doc="a SUMO-driven block (sumo-acc, sumo-cacc, krauss, idm): its model's own vType "
                    "attributes by SUMO's names, e.g. {gapClosingControlGainSpeed = 0.07} (docs/sumo_models.md)"),
        "cacc": Key("dict", {}, doc="a cacc block: Ploeg's gains and degradation, {kp, kd, degraded_time_headway, "
                    "headway_rate} (docs/strings.md, CACC)"),
    }


def _probability(x) -> str | None:
    return None if 0.0 <= x <= 1.0 else "must be a probability in [0, 1]"


def _v2v_keys() -> dict[str, Key]:
    return {
        "delay": Key("float", 0.1, check=non_negative, unit="s",
                     doc="latency of a beacon; usable from the next controller step on at the earliest"),
        "loss": Key("float", 0.0, check=_probability, doc="probability that a beacon is lost (draws from scenario.seed)"),
        "beacon_period": Key("float", 0.1, check=positive, unit="s", doc="a whole number of steps (10 Hz: ETSI CAM)"),
        "timeout": Key("float", 0.3, check=positive, unit="s",
                       doc="a cacc host degrades to ACC when its last beacon is older (and recovers when fresh)"),
        "lead": Key("bool", False, doc="the scripted lead beacons its acceleration to a cacc host behind it "
                    "(false: that host has no V2V predecessor and runs degraded)"),
    }


V2V_DEFAULTS = {k: key.default for k, key in _v2v_keys().items()}


def _ring_keys() -> dict[str, Key]:
    """[ring]: the ring road and its human cars (scenario.network = "ring"; docs/ring.md)."""
    models = ", ".join(HUMAN_MODELS)
    return {
        "circumference": Key("float", RING_DEFAULT_CIRCUMFERENCE,
                             check=within(0, MAX_RING_CIRCUMFERENCE, "m", "a ring study's road is 230 m to a few km"),
                             unit="m", doc=f"length of the ring, (0, {MAX_RING_CIRCUMFERENCE:g}] (230 m: Sugiyama et "
                                           "al. 2008)"),
        "lanes": Key("int", 1, check=int_range(1, MAX_LANES), doc="lanes of the ring"),
        "vehicles": Key("int", 22, check=int_range(1, MAX_HOSTS),
                        doc="cars on each lane, the hosts included (they replace human cars on hosts.lane)"),
        "model": Key("str", "IDM", choices=tuple(HUMAN_MODELS), doc=f"SUMO's car-following model of the human "
                     f"cars: {models}"),
        "params": Key("dict", {}, doc="the model's vType attributes (SI), over its defaults (docs/ring.md), e.g. "
                      "{accel = 1.0, tau = 1.0}"),
        "length": Key("float", HUMAN_LENGTH, check=positive, unit="m", doc="length of a human car"),
        "jitter": Key("float", 1.0, check=non_negative, unit="m",
                      doc="each car starts up to jitter/2 off its evenly spaced slot (scenario.seed): the seed "
                          "of the instability"),
        "engage_at": Key("float", 0.0, check=non_negative, unit="s",
                         doc="the hosts drive as human cars until then, then engage"),
        "window": Key("float", 300.0, check=positive, unit="s",
                      doc="the summary's before/after windows: before engage_at and at the end of the run"),
    }


def _radar_keys() -> dict[str, Key]:
    d = RadarParams()
    return {
        "model": Key("str", d.model, choices=RADAR_MODELS,
                     doc="nominal: latency and the alpha-beta tracking filter of a production ACC radar "
                         "(docs/sensors.md); ideal: the true gap and leader speed at once"),
        "latency": Key("float", d.latency, check=non_negative, unit="s",
                       doc="object-data latency, rounded to whole steps (one 60-100 ms radar cycle)"),
        "alpha": Key("float", d.alpha, check=positive, unit="-", doc="range gain of the alpha-beta filter, (0, 1]"),
        "beta": Key("float", d.beta, check=positive, unit="-",
                    doc="range-rate gain of the tracker towards the Doppler measurement, (0, 1]"),
        "sigma_gap": Key("float", d.sigma_gap, check=non_negative, unit="m", doc="range noise of the nominal radar"),
        "sigma_rate": Key("float", d.sigma_rate, check=non_negative, unit="m/s",
                          doc="range-rate noise of the nominal radar"),
    }


def _fault_keys() -> dict[str, Key]:
    return {
        "kind": Key("str", required=True, choices=FAULT_KINDS,
                    doc="noise, dropout, latency, stuck, ghost or gps_limit (docs/sensors.md)"),
        "at": Key("float", required=True, check=non_negative, unit="s", doc="when the fault begins"),
        "duration": Key("float", None, check=positive, unit="s", doc="how long it lasts (default: to the end)"),
        "host": Key("int", None, check=non_negative, doc="string position (default: every host)"),
        "sigma_gap": Key("float", None, check=non_negative, unit="m", doc="noise: standard deviation of the range"),
        "sigma_rate": Key("float", None, check=non_negative, unit="m/s",
                          doc="noise: standard deviation of the range rate"),
        "probability": Key("float", None, check=non_negative, unit="-",
                           doc="dropout: probability per step of no target, [0, 1] (default 1)"),
        "latency": Key("float", None, check=non_negative, unit="s", doc="latency: added to the radar's latency"),
        "distance": Key("float", None, check=within(0, MAX_RADAR_RANGE, "m", RADAR), unit="m",
                        doc=f"ghost: range of the false target, (0, {MAX_RADAR_RANGE:g}] (a radar's range)"),
        "speed": Key("speed", None, check=non_negative, unit="m/s",
                     doc="ghost: the false target's reported speed (default 0)"),
        "limit": Key("speed", None, check=positive, unit="m/s", doc="gps_limit: the wrong limit the map gives"),
    }


SENSOR_KEYS: dict[str, Key] = {
    "radar": Key("table", None, sub=_radar_keys(), doc="the hosts' radar (on by default: nominal)"),
    "fault": Key("tables", [], sub=_fault_keys(), doc="sensor faults: [[sensors.fault]] kind, at, duration, host "
                 "and the kind's parameters"),
}
DRIVER_KEYS: dict[str, Key] = {
    "takeover": Key("bool", True, doc="after a Fault drops a host to Standby the driver takes over (SUMO's "
                    "car-following model drives it) until SET again"),
    "reaction_time": Key("float", REACTION_TIME, check=within(0, MAX_TIME_CONSTANT, "s", TIME, lo_open=False),
                         unit="s", doc=f"from the drop to Standby to the takeover, [0, {MAX_TIME_CONSTANT:g}] (Green "
                                       "2000: 1.25 s, unexpected signal; take-overs: 2-26 s, Eriksson & Stanton 2017)"),
}


SCHEMA: dict[str, Key] = {
    "scenario": Key("table", required=True, doc="what runs", sub={
        "name": Key("str", required=True, doc="results go to results/<name>/"),
        "description": Key("str", "", doc="free text"),
        "network": Key("str", "motorway", doc="a name from `cosim networks`"),
        "duration": Key("float", required=True, check=positive, unit="s", doc="simulated time after insertion"),
        "step": Key("float", 0.1, check=positive, unit="s", doc="SUMO step = controller step"),
        "plant_step": Key("float", 0.01, check=positive, unit="s", doc="driveline integration step; must divide step"),
        "step_method": Key("str", "ballistic", choices=("ballistic", "euler"), doc="SUMO's position update"),
        "seed": Key("int", 42, check=int_range(0, SUMO_INT), doc="SUMO's random seed, the same for every variant"),
        "log_traffic": Key("str", "leaders", choices=("leaders", "all", "none"),
                           doc="which traffic vehicles get log rows: those a host follows, all, or none"),
        "log_every": Key("int", 1, check=positive, doc="log every n-th step"),
        "warm_up": Key("float", None, check=non_negative, unit="s",
                       doc="the summary's extremes skip this start of the run, below scenario.duration (default: "
                           "the auto rule of docs/results.md, capped at the first scripted change)"),
    }),
    "hosts": Key("table", required=True, doc="the string of host vehicles", sub={
        "count": Key("int", 1, check=int_range(1, MAX_HOSTS), doc="number of hosts in the string"),
        "vehicle": Key("str", "paper-car", choices=tuple(PRESETS), doc="vehicle preset"),
        "plant": Key("str", "driveline", choices=PLANTS, doc="driveline model, or the paper's lag (Eq. 12)"),
        "tau": Key("float", 0.5, check=within(0, MAX_TIME_CONSTANT, "s", TIME), unit="s",
                   doc=f"time constant of the lag plant, (0, {MAX_TIME_CONSTANT:g}] (a car's is 0.1-0.6 s, "
                       "Rajamani 2012)"),
        "speed": Key("speed", required=True, check=non_negative, unit="m/s", doc="initial speed"),
        "set_speed": Key("speed", required=True, check=positive, unit="m/s", doc="driver's set speed"),
        "gap": Key("float", None, check=non_negative, unit="m",
                   doc="initial bumper-to-bumper gap between hosts (default: d_des at the initial speed)"),
        "lane": Key("int", 0, check=non_negative, doc="lane index (0 = rightmost)"),
        "depart_pos": Key("float", 100.0, check=non_negative, unit="m",
                          doc="front of the last host, along the main route"),
        "depart": Key("float", 0.0, check=non_negative, unit="s",
                      doc="SUMO time at which the string is inserted (traffic runs before)"),
        "radar_range": Key("float", 150.0, check=within(0, MAX_RADAR_RANGE, "m", RADAR), unit="m",
                           doc=f"radar range, (0, {MAX_RADAR_RANGE:g}] (long-range 77 GHz ACC radars: about 250 m)"),
        "backstop": Key("bool", False, doc="let SUMO's safe speed clip commands (speedMode 65); reported as overrides"),
        "start": Key("str", "standby", choices=HOST_STARTS,
                     doc="standby: every cosim-driven host starts in Standby and engages after the dwell (the "
                         "paper's start); engaged: in the mode its leader's gap and speed call for (Cruise, "
                         "Trail, ...) from the first step, PI state at rest (string studies)"),
        "block": Key("tables", [], sub=_block_keys(), doc="a mixed string: [[hosts.block]] tables, front first; "
                     "their counts replace hosts.count"),
        "placement": Key("str", "insert", choices=HOST_PLACEMENTS,
                         doc="insert: new vehicles, the last one's front at depart_pos; take_over (an OSM network "
                             "with its demand): at hosts.depart the demand car in hosts.lane nearest at or behind "
                             "depart_pos and its followers become the hosts where they are (docs/traffic.md)"),
    }),
    "lead": Key("table", None, doc="the scripted lead vehicle ahead of the first host (omit for none)", sub={
        "speed": Key("speed", None, check=non_negative, unit="m/s",
                     doc="speed at t = 0 (required for ramps; an input of another kind sets its own)"),
        "gap": Key("float", None, check=non_negative, unit="m",
                   doc="initial gap to the first host (default: the first host's d_des at the lead's speed, "
                       "standstill_gap + time_headway * lead.speed, with the first variant's params)"),
        "length": Key("float", 5.0, check=positive, unit="m", doc="vehicle length"),
        "profile": Key("tables", [], sub=_phase_keys(), doc="ramps: [[lead.profile]] at, speed(_kmh), accel"),
        "input": Key("table", None, sub=_input_keys(), doc="another lead input instead of lead.speed and the "
                     "ramps: [lead.input] kind = ... and the keys of that kind (docs/strings.md)"),
    }),
    "cut_in": Key("tables", [], doc="vehicles that change into the hosts' lane", sub={
        "at": Key("float", required=True, check=non_negative, unit="s", doc="when it changes into the lane"),
        "gap": Key("float", 25.0, check=positive, unit="m",
                   doc="gap ahead of the target host at that time, > 0 (0 is a collision)"),
        "speed": Key("speed", required=True, check=non_negative, unit="m/s", doc="its constant speed"),
        "host": Key("int", 0, check=non_negative, doc="string position of the host it cuts in front of"),
        "from_lane": Key("int", None, check=non_negative, doc="lane it comes from (default: hosts' lane + 1)"),
        "leave_at": Key("float", None, check=non_negative, unit="s", doc="cut-out: when it changes back"),
        "lane_change_mode": Key("int", 256, check=int_range(0, 4095),
                                doc="SUMO laneChangeMode for the manoeuvre (0 forces it; 12 bits)"),
        "lead_time": Key("float", 3.0, check=positive, unit="s", doc="inserted this long before `at`"),
        "length": Key("float", 5.0, check=positive, unit="m"),
    }),
    "speed_zone": Key("tables", [], doc="speed-limit zones by position along the main route (own networks)", sub={
        "start": Key("float", required=True, check=non_negative, unit="m"),
        "end": Key("float", required=True, check=positive, unit="m"),
        "speed": Key("speed", required=True, check=positive, unit="m/s", doc="legal limit inside"),
    }),
    "speed_sign": Key("tables", [], doc="timed limit changes, written as a SUMO variableSpeedSign", sub={
        "at": Key("float", required=True, check=non_negative, unit="s"),
        "speed": Key("speed", required=True, unit="m/s", doc="new limit; -1 restores the network's"),
        "edges": Key("list[str]", [], doc="edges it covers, at least one (omit it for the whole main route)"),
    }),
    "event": Key("tables", [], doc="timed host events", sub={
        "at": Key("float", required=True, check=non_negative, unit="s"),
        "kind": Key("str", required=True, choices=EVENT_KINDS, doc="flat, fault or set"),
        "value": Key("bool", True, doc="the flag's new value"),
        "host": Key("int", None, check=non_negative, doc="string position (default: every host)"),
    }),
    "sensors": Key("table", None, sub=SENSOR_KEYS, doc="sensor models and injected faults (docs/sensors.md)"),
    "driver": Key("table", None, sub=DRIVER_KEYS, doc="the human driver behind the controller"),
    "traffic": Key("table", {"route_files": [], "wheel_route_files": [], "penetration": None,
                             "penetration_window": PENETRATION_WINDOW, "penetration_margin": PENETRATION_MARGIN}, doc="background SUMO traffic", sub={
        "route_files": Key("list[str]", [], doc="route files, relative to the scenario file"),
        "wheel_route_files": Key("list[str]", [],
                                 doc="route files inside the eclipse-sumo wheel, relative to tools/game/"),
        "penetration": Key("float", None, check=unit_interval,
                           doc="hosts as a share (0..1) of the demand's own cars: drawn by scenario.seed among the "
                               "passenger cars of traffic.wheel_route_files on the main route that depart in the "
                               "penetration_window before hosts.depart, and taken over there (docs/traffic.md); "
                               "hosts.count is then the number drawn"),
        "penetration_window": Key("float", PENETRATION_WINDOW, check=positive, unit="s",
                                  doc="the cars departing in [hosts.depart - this, hosts.depart) can be drawn"),
        "penetration_margin": Key("float", PENETRATION_MARGIN, check=non_negative, unit="m",
                                  doc="a drawn car closer than this to the end of the main route at hosts.depart "
                                      "stays human (a host must stay on the route for the whole run)"),
    }),
    "ring": Key("table", None, sub=_ring_keys(), doc="the ring road and its human cars (scenario.network = "
                "\"ring\"; docs/ring.md)"),
    "motorway": Key("table", None, doc="the size of cosim's own straight motorway (scenario.network = "
                    "\"motorway\"; docs/strings.md): a long string fits in one lane", sub={
        "length": Key("float", None, check=within(0, MAX_ROAD_LENGTH, "m", "1000 km, far more than a string of "
                                                  "10,000 hosts needs"),
                      unit="m", doc="length of its main route (default 12,000 m; its four edges keep equal shares)"),
        "lanes": Key("int", None, check=int_range(1, MAX_LANES), doc="lanes of every edge (default 3)"),
    }),
    "sumo": Key("table", {"extra_args": [], "lanechange_duration": 0.0, "neighbor_radar": True, "closed_lanes": []},
                doc="SUMO options", sub={
        "extra_args": Key("list[str]", [], doc="more sumo command-line options"),
        "lanechange_duration": Key("float", 0.0, check=non_negative, unit="s",
                                   doc="lane changes take this long (0: instant, SUMO's default)"),
        "neighbor_radar": Key("bool", True, doc="the radar also sees a car entering the lane (getNeighbors)"),
        "closed_lanes": Key("list[str]", [], doc="lane IDs closed to all traffic from the start (a bottleneck: "
                                                "lane.setAllowed(lane, [\"authority\"]))"),
    }),
    "v2v": Key("table", dict(V2V_DEFAULTS), doc="the simulated V2V channel of cacc hosts (cosim/v2v.py)",
               sub=_v2v_keys()),
    "variants": Key("dict", required=True, doc="[variants.NAME] controller = ..., params = {...}"),
}

VARIANT_KEYS: dict[str, Key] = {
    "controller": Key("str", None, choices=CONTROLLERS,
                      doc=f"{', '.join(CONTROLLERS)}: the controller of every block that names none (required "
                          "unless every hosts.block names one; a block's own controller is changed by block.N or "
                          "by_controller, not by this key)"),
    "vehicle": Key("str", None, choices=tuple(PRESETS), doc="override the hosts' vehicle preset"),
    "plant": Key("str", None, choices=PLANTS, doc="override the hosts' plant"),
    "params": Key("dict", {}, doc="ControllerParams overrides, e.g. {time_headway = 1.2}"),
    "paper_gains": Key("bool", False, doc="use the paper's printed PI gains (unstable, see docs)"),
    "description": Key("str", ""),
    "block": Key("dict", {}, doc="per-block overrides by block index: block.1 = {controller = ..., params = {...}}"),
    "by_controller": Key("dict", {}, doc="overrides for every block of a controller: by_controller.acc = {params = {...}}"),
    "v2v": Key("dict", {}, doc="this variant's changes to [v2v], e.g. {loss = 0.5}"),
    "human_hosts": Key("bool", False, doc="ring: the hosts never engage and drive as human cars all run (the "
                       "all-human reference)"),
}


@dataclass(frozen=True)
class Hosts:
    """[hosts]: the string's placement and the defaults its blocks inherit (SI)."""

    count: int  # hosts in the string (the sum of the blocks' counts)
    vehicle: str  # vehicle preset
    plant: str  # "driveline" | "lag"
    tau: float  # s, lag plant time constant
    speed: float  # m/s, initial speed
    set_speed: float  # m/s, driver's set speed
    gap: float | None  # m, initial gap between hosts (None: d_des at the initial speed)
    lane: int  # lane index, 0 = rightmost
    depart_pos: float  # m, front of the last host along the main route
    depart: float  # s, SUMO time at which the string is inserted
    radar_range: float  # m
    backstop: bool  # let SUMO's safe speed clip commands (speedMode 65)
    start: str = "standby"  # "standby" | "engaged" (cosim.kinds.HOST_STARTS)
    placement: str = "insert"  # "insert" | "take_over" (HOST_PLACEMENTS)


@dataclass(frozen=True)
class Block:
    """Consecutive string positions [start, start + count) sharing controller, vehicle and plant."""

    start: int  # string position of its first host (0 = behind the lead)
    count: int
    controller: str  # a name of CONTROLLERS
    vehicle: str  # vehicle preset
    plant: str  # "driveline" | "lag"
    tau: float  # s, lag plant time constant
    set_speed: float  # m/s
    params: ControllerParams
    overrides: dict[str, Any]  # the params given in the scenario (before defaults)
    # where each value was given, for messages: "set_speed" -> "hosts.set_speed",
    # "params.time_headway" -> "variants.x.params.time_headway", ...
    keys: dict[str, str] = field(default_factory=dict, compare=False, repr=False)
    sumo: tuple[tuple[str, float], ...] = ()  # a SUMO-driven block's vType attributes (its `sumo` table)
    cacc: CACCParams | None = None  # a cacc block's CACC (None for other controllers)
    v2v: ChannelParams = ChannelParams()  # the variant's V2V channel (used by cacc blocks)

    def key(self, name: str, default: str) -> str:
        """The scenario key `name` ("set_speed", "params.radar_range", ...) was given at, or `default`."""
        return self.keys.get(name, default)

    @property
    def positions(self) -> range:
        return range(self.start, self.start + self.count)


@dataclass(frozen=True)
class SumoOptions:
    extra_args: tuple[str, ...]  # more sumo command-line options
    lanechange_duration: float  # s, 0: instant lane changes
    neighbor_radar: bool  # the radar also sees a car entering the lane (getNeighbors)
    closed_lanes: tuple[str, ...] = ()  # lane IDs closed to all traffic from the start


@dataclass(frozen=True)
class Variant:
    name: str
    controller: str  # the blocks' controller when they share one, else "mixed"
    vehicle: str  # the first block's (all blocks: Variant.blocks)
    plant: str  # the first block's
    params: ControllerParams  # the first block's
    paper_gains: bool
    overrides: dict[str, Any]
    description: str = ""
    blocks: tuple[Block, ...] = ()
    v2v: tuple[tuple[str, Any], ...] = tuple(V2V_DEFAULTS.items())  # the resolved [v2v] of this variant
    lead_v2v: bool = False  # v2v.lead: the lead beacons its acceleration
    human_hosts: bool = False  # ring: the hosts never engage (cosim.road.ring_traffic)


@dataclass(frozen=True)
class Ring:
    """[ring]: the ring road and its human cars (SI; cosim.road.ring_traffic)."""

    circumference: float  # m
    lanes: int
    vehicles: int  # cars per lane, hosts included
    model: str  # SUMO car-following model of the human cars (cosim.humans.HUMAN_MODELS)
    params: dict[str, float]  # the model's vType attributes, every default filled in
    length: float  # m, human car length
    jitter: float  # m, spread of the start offsets
    engage_at: float  # s, the hosts drive as human cars until then
    window: float  # s, length of the summary's before/after windows

    def windows(self, duration: float) -> dict[str, tuple[float, float]]:
        """The summary's windows (s): before = the `window` seconds before engage_at (from 0 at
        the earliest), after = the last `window` seconds of the run (from engage_at at the earliest)."""
        return {"before": (max(self.engage_at - self.window, 0.0), self.engage_at),
                "after": (max(duration - self.window, self.engage_at), duration)}


@dataclass(frozen=True)
class Motorway:
    """[motorway]: the size of cosim's own motorway (cosim.road.networks.network; None: its default)."""

    length: float | None  # m, the main route's length
    lanes: int | None  # lanes of every edge

    def size(self) -> dict[str, float | int]:
        """The keyword arguments of cosim.road.networks.network that this table sets."""
        return {k: v for k, v in (("length", self.length), ("lanes", self.lanes)) if v is not None}


@dataclass(frozen=True)
class CutIn:
    at: float
    gap: float
    speed: float
    host: int
    from_lane: int
    leave_at: float | None
    lane_change_mode: int
    lead_time: float
    length: float


@dataclass(frozen=True)
class Sign:
    at: float
    speed: float
    edges: tuple[str, ...]


@dataclass(frozen=True)
class Lead:
    profile: LeadProfile  # its speed, sampled on the step grid by the harness and the bridge
    gap: float | None  # m (None until from_dict fills in the default)
    length: float  # m
    kind: str = "ramps"  # the [lead.input] kind (INPUT_KINDS)
    # lead.gap was not given: each variant's first host starts at its own d_des (not compared: a
    # resolved scenario that writes the one default gap back behaves the same)
    gap_default: bool = field(default=False, compare=False)

    def gap_of(self, variant: "Variant") -> float:
        """m, the lead's initial gap ahead of `variant`'s first host: lead.gap, or by default that
        host's d_des at the lead's speed (standstill_gap + time_headway * v0, its block's params)."""
        if not self.gap_default:
            return float(self.gap)
        p = variant.blocks[0].params
        return p.standstill_gap + p.time_headway * self.v0

    @property
    def v0(self) -> float:
        """m/s, the lead's speed at t = 0."""
        return initial_speed(self.profile)


@dataclass(frozen=True)
class Sensors:
    """[sensors]: the radar model of every host and the injected faults."""

    radar: RadarParams = RadarParams()
    faults: tuple[FaultSpec, ...] = ()


@dataclass(frozen=True)
class Scenario:
    path: Path
    name: str
    description: str
    network: str
    duration: float
    step: float
    plant_step: float
    step_method: str
    seed: int
    log_traffic: str
    log_every: int
    warm_up: float | None  # s, the summary's warm-up (None: the auto rule)
    hosts: Hosts
    lead: Lead | None
    cut_ins: tuple[CutIn, ...]
    zones: tuple[SpeedZone, ...]
    signs: tuple[Sign, ...]
    events: tuple[HostEvent, ...]
    route_files: tuple[Path, ...]
    sumo: SumoOptions
    variants: tuple[Variant, ...]
    raw: dict[str, Any]  # the validated document, SI keys, defaults filled in
    warnings: tuple[ScenarioWarning, ...] = ()  # implausible values (stderr; summary.json "warnings")
    ring: Ring | None = None  # scenario.network = "ring": the ring and its human cars
    motorway: Motorway | None = None  # [motorway]: the own motorway's size (scenario.network = "motorway")
    sensors: Sensors = Sensors()
    driver: TakeoverParams = TakeoverParams()
    penetration: Penetration | None = None  # traffic.penetration: hosts drawn from the demand

    def variant(self, name: str) -> Variant:
        for v in self.variants:
            if v.name == name:
                return v
        raise KeyError(name)


def load(path: str | Path) -> Scenario:
    """The scenario in `path`, checked as far as it can be without its road network."""
    path = Path(path)
    doc = _parse(path, _read_text(path))
    return from_dict(doc, path)


def _read_text(path: Path) -> str:
    """The file as text: UTF-8 (a UTF-8 byte-order mark is allowed); anything else is one clear error."""
    problem = file_problem(path, MAX_SCENARIO_BYTES, "scenario file")
    if problem:  # checked before the file is opened: /dev/zero, a FIFO, a folder, a 1 GB file
        raise ScenarioError(path, "", f"cannot read: {problem}")
    try:
        with open(path, "rb") as fh:  # at most one byte past the limit, should the file grow meanwhile
            data = fh.read(MAX_SCENARIO_BYTES + 1)
        if len(data) > MAX_SCENARIO_BYTES:
            raise ScenarioError(path, "", f"cannot read: it is larger than any scenario file "
                                          f"({MAX_SCENARIO_BYTES // 2**20} MiB at most)")
    except OSError as e:
        raise ScenarioError(path, "", f"cannot read: {e.strerror or e}") from None
    for bom, name in ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
                      (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16")):
        if data.startswith(bom):
            raise ScenarioError(path, "", f"is {name} (it starts with a {name} byte-order mark); "
                                          "scenario files must be UTF-8")
    data = data.removeprefix(codecs.BOM_UTF8)
    if b"\x00" in data:
        line = data[: data.index(b"\x00")].count(b"\n") + 1
        raise ScenarioError(path, "", f"is not UTF-8 text: it holds NUL bytes (line {line}), as UTF-16 or "
                                      "UTF-32 without a byte-order mark does; scenario files must be UTF-8")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise ScenarioError(path, "", f"is not UTF-8: byte 0x{data[e.start]:02x} on line {line} is not valid "
                                      "UTF-8 (Latin-1 or Windows-1252?); save the file as UTF-8") from None


def _parse(path: Path, text: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(path, "", f"not valid TOML: {e}") from None
    except RecursionError:
        raise ScenarioError(path, "", "not valid TOML: nested too deeply") from None
    except ValueError as e:  # an integer literal of more than 4300 digits (sys.get_int_max_str_digits)
        raise ScenarioError(path, "", f"not valid TOML: {str(e).split(';')[0]}") from None


def _kmh_hint(section: Any, name: str, v: float) -> str:
    """'; did you mean NAME_kmh = V?' when `name` was given in m/s in the document table `section`."""
    if isinstance(section, dict) and name in section:
        return f"; did you mean {name}_kmh = {v:g}?"
    return ""


def _section(doc: Any, *path: Any) -> Any:
    for p in path:
        if isinstance(doc, dict):
            doc = doc.get(p)
        elif isinstance(doc, list) and isinstance(p, int) and p < len(doc):
            doc = doc[p]
        else:
            return None
    return doc


@dataclass(frozen=True)
class Penetration:
    """traffic.penetration: hosts drawn from the demand's own cars (cosim.road.osm.pick_hosts)."""

    rate: float  # -, share of the eligible cars that become hosts
    window: float  # s, eligible cars depart in [depart - window, depart)
    margin: float  # m, a drawn car this close to the main route's end at take-over stays human
    route: str  # the OSM route name of the main route (e.g. a10_east)
    eligible: int  # how many cars were eligible
    drawn: tuple[str, ...]  # SUMO IDs of the drawn cars, in departure order


def _penetration(val: Validator, d: dict, hosts: dict, route_files: list[Path]) -> Penetration | None:
    """traffic.penetration, checked; the cars drawn (by scenario.seed) from the wheel's demand."""
    tr = d["traffic"]
    rate = tr["penetration"]
    if rate is None:
        return None
    from ..road import osm
    from ..road.networks import network

    net_name = d["scenario"]["network"]
    if net_name not in osm.available() or not tr["wheel_route_files"]:
        val.fail("traffic.penetration", f"needs an OSM network ({', '.join(osm.available())}) and its demand in "
                                        "traffic.wheel_route_files")
    if hosts["block"] and len(hosts["block"]) > 1:
        val.fail("traffic.penetration", "takes one host block (the drawn cars are its hosts)")
    if d["lead"] is not None or d.get("cut_in"):
        val.fail("traffic.penetration", "the drawn cars follow the traffic: no lead or cut_in")
    net = osm.osm_network(net_name)
    main = network(net_name).main_route
    route = next((r.name for r in net.routes if tuple(r.edges) == tuple(main)), None)
    if route is None:
        val.fail("traffic.penetration", f"network {net_name}'s main route is not a named OSM route")
    files = [f.split("/", 1)[1] for f in tr["wheel_route_files"] if f.split("/", 1)[0] == net.name]
    cars = {t for f in files for t, vclass, _ in net.demand_file(f).vtypes if vclass == "passenger"}
    pool = [v for v in osm.demand_vehicles(net, files) if v.vtype in cars]
    t1 = hosts["depart"]
    t0 = t1 - tr["penetration_window"]
    eligible = sum(1 for v in pool if v.route == route and t0 <= v.depart_s < t1)
    if not eligible:
        val.fail("traffic.penetration", f"no car of the demand departs on {route} in [{t0:g}, {t1:g}) s "
                                        "(hosts.depart, traffic.penetration_window)")
    drawn = osm.pick_hosts(pool, rate, d["scenario"]["seed"], route=route, begin_s=t0, end_s=t1)
    return Penetration(float(rate), float(tr["penetration_window"]), float(tr["penetration_margin"]), route,
                       eligible, drawn)


def _take_over(val: Validator, d: dict, hosts: dict, penetration: Penetration | None) -> None:
    """hosts.placement = "take_over": a platoon of the demand's own cars, so it needs an OSM network
    with its demand, and nothing that places hosts or actors otherwise."""
    if hosts["placement"] != "take_over":
        return
    from ..road import osm

    if d["scenario"]["network"] not in osm.available() or not d["traffic"]["wheel_route_files"]:
        val.fail("hosts.placement", f"take_over needs an OSM network ({', '.join(osm.available())}) and its demand "
                                    "in traffic.wheel_route_files")
    if penetration is not None:
        val.fail("hosts.placement", "take_over places a platoon; traffic.penetration draws the hosts itself")
    if d["lead"] is not None or d.get("cut_in"):
        val.fail("hosts.placement", "take_over: the platoon follows the traffic: no lead or cut_in")


def from_dict(doc: dict[str, Any], path: Path) -> Scenario:
    val = Validator(path)
    d = val.table(doc, SCHEMA, "")
    sc, hosts = d["scenario"], d["hosts"]
    problem = name_problem(sc["name"])
    if problem:
        val.fail("scenario.name", f"{problem} (results go to results/<name>/)")
    if hosts["block"]:
        total = sum(b["count"] for b in hosts["block"])
        if "count" in doc.get("hosts", {}) and hosts["count"] != total:
            val.fail("hosts.count", f"is {hosts['count']} but the blocks hold {total} hosts; give one or the other")
        if total > MAX_HOSTS:
            val.fail("hosts.block", f"the blocks hold {total} hosts; at most {MAX_HOSTS}")
        hosts["count"] = total
    _check_time(val, sc, hosts)
    duration = sc["duration"]

    def before_end(key: str, t: float) -> None:
        if t >= duration:
            val.fail(key, f"is {t:g} s, not before the end of the run at t = {duration:g} s (scenario.duration)")

    if sc["warm_up"] is not None and sc["warm_up"] >= duration:
        val.fail("scenario.warm_up", f"is {sc['warm_up']:g} s, not below scenario.duration = {duration:g} s: the "
                                     "summary's extremes would skip the whole run")

    lead = None
    if d["lead"] is not None:
        lead = _lead(val, d["lead"], _section(doc, "lead"), sc, path, before_end)
        _check_lead_speeds(val, lead, d["lead"], _section(doc, "lead"), sc)
        lv = lead.v0
        if lv > PLAUSIBLE_SPEED:
            val.fail("lead.speed", f"{lv:g} m/s ({lv * 3.6:g} km/h) is faster than cosim's SUMO vehicles "
                                   f"can be inserted ({PLAUSIBLE_SPEED:g} m/s){_kmh_hint(_section(doc, 'lead'), 'speed', lv)}")

    v0 = hosts["speed"]
    if v0 > PLAUSIBLE_SPEED:
        val.fail("hosts.speed", f"{v0:g} m/s ({v0 * 3.6:g} km/h) is faster than cosim's SUMO vehicles can be "
                                f"inserted ({PLAUSIBLE_SPEED:g} m/s){_kmh_hint(_section(doc, 'hosts'), 'speed', v0)}")

    cut_ins = []
    for i, c in enumerate(d["cut_in"]):
        w = f"cut_in[{i}]"
        if c["host"] >= hosts["count"]:
            val.fail(f"{w}.host", _only_hosts(hosts['count']))
        if c["speed"] > PLAUSIBLE_SPEED:
            val.fail(f"{w}.speed", f"{c['speed']:g} m/s ({c['speed'] * 3.6:g} km/h) is faster than cosim's SUMO "
                                   f"vehicles can be inserted ({PLAUSIBLE_SPEED:g} m/s)"
                                   f"{_kmh_hint(_section(doc, 'cut_in', i), 'speed', c['speed'])}")
        before_end(f"{w}.at", c["at"])
        if c["leave_at"] is not None:
            if c["leave_at"] <= c["at"]:
                val.fail(f"{w}.leave_at", "must be after at")
            before_end(f"{w}.leave_at", c["leave_at"])
        if c["at"] - c["lead_time"] < 0:
            val.fail(f"{w}.at", f"must be at least lead_time = {c['lead_time']} s")
        from_lane = c["from_lane"] if c["from_lane"] is not None else hosts["lane"] + 1
        if from_lane == hosts["lane"]:
            val.fail(f"{w}.from_lane", "must differ from the hosts' lane")
        cut_ins.append(CutIn(c["at"], c["gap"], c["speed"], c["host"], from_lane, c["leave_at"],
                             c["lane_change_mode"], c["lead_time"], c["length"]))

    zones = []
    for i, z in enumerate(d["speed_zone"]):
        if z["end"] - z["start"] < MIN_ZONE_LENGTH:
            val.fail(f"speed_zone[{i}].end", f"is {z['end']:g} m, must be at least {MIN_ZONE_LENGTH:g} m after "
                                             f"start = {z['start']:g} m")
        try:
            zones.append(SpeedZone(z["start"], z["end"], z["speed"]))
        except NetworkError as e:  # a backstop: the checks above and the keys' own say it with plain values
            val.fail(f"speed_zone[{i}]", str(e))
    zs = sorted(zones, key=lambda z: z.start)
    for a, b in zip(zs, zs[1:]):
        if b.start < a.end:
            val.fail("speed_zone", f"zones {a.start:g}-{a.end:g} m and {b.start:g}-{b.end:g} m overlap")

    signs = []
    for i, s in enumerate(d["speed_sign"]):
        if not s["edges"] and "edges" in (_section(doc, "speed_sign", i) or {}):
            val.fail(f"speed_sign[{i}].edges", "is empty: name at least one edge, or omit edges for the whole "
                                               "main route")
        if s["speed"] <= 0 and s["speed"] != -1 and s["speed"] * 3.6 != -1:
            val.fail(f"speed_sign[{i}].speed", "must be > 0, or -1 to restore the network's limit")
        before_end(f"speed_sign[{i}].at", s["at"])
        signs.append(Sign(s["at"], -1.0 if s["speed"] < 0 else s["speed"], tuple(s["edges"])))

    events = []
    for i, e in enumerate(d["event"]):
        if e["host"] is not None and e["host"] >= hosts["count"]:
            val.fail(f"event[{i}].host", _only_hosts(hosts['count']))
        before_end(f"event[{i}].at", e["at"])
        events.append(HostEvent(e["at"], e["kind"], e["value"], e["host"]))

    sensors, driver = _sensors(val, d, hosts, before_end)

    base = path.parent
    route_files = []
    for i, f in enumerate(d["traffic"]["route_files"]):
        try:
            p = (base / f).resolve()
        except (OSError, ValueError) as e:
            val.fail(f"traffic.route_files[{i}]", f"not a usable path: {e}")
        problem = file_problem(p, None)  # SUMO reads it (no size limit: a day of demand is large)
        if problem:
            val.fail(f"traffic.route_files[{i}]", f"{problem}: {p}")
        route_files.append(p)
    if d["traffic"]["wheel_route_files"]:
        game = sumo_home() / "tools" / "game"
        for i, f in enumerate(d["traffic"]["wheel_route_files"]):
            p = game / f
            try:
                found = p.is_file()
            except (OSError, ValueError):
                found = False
            if not found:
                val.fail(f"traffic.wheel_route_files[{i}]", f"not in the eclipse-sumo wheel: {p}")
            route_files.append(p)

    penetration = _penetration(val, d, hosts, route_files)
    _take_over(val, d, hosts, penetration)
    if penetration is not None:  # the string is the drawn cars (at least one slot: 0 % runs no host)
        hosts["count"] = max(len(penetration.drawn), 1)
        if hosts["block"]:
            hosts["block"][0]["count"] = hosts["count"]
    variants = _variants(val, d["variants"], hosts, d["v2v"], sc["step"])
    # traffic.penetration takes every controller: a cacc host's V2V partner is its radar leader when that
    # is a host (cosim.hosts.radar_partners), otherwise it runs on its ACC fallback
    if sensors.radar.noisy:  # bit-identical readings are implausible for a radar with a noise floor
        variants = tuple(_with_stuck_time(v) for v in variants)
    for v in variants:
        for b in v.blocks:
            if controller_kind(b.controller).sumo_model and v0 > b.set_speed:
                val.fail("hosts.speed", f"{v0:g} m/s is above the set speed {b.set_speed:g} m/s of variant "
                                        f"{v.name}'s {b.controller} hosts: SUMO's vehicle type has maxSpeed = the set "
                                        "speed and cannot be inserted faster")
    if lead is not None and lead.gap is None:  # the first host's d_des at the lead's speed
        p = variants[0].blocks[0].params
        lead = dataclasses.replace(lead, gap=p.standstill_gap + p.time_headway * lead.v0, gap_default=True)
    _plausibility(val, sc, hosts, lead, variants, doc)
    ring = _ring(val, d, doc, variants, before_end)
    motorway = _motorway(val, d)

    raw = dict(d)
    if motorway is None:
        raw.pop("motorway", None)
    if ring is None:
        raw.pop("ring", None)
    else:
        raw["ring"] = {**dataclasses.asdict(ring), "params": dict(ring.params)}
    raw["sensors"] = {"radar": dataclasses.asdict(sensors.radar),
                      "fault": [{k: x for k, x in dataclasses.asdict(f).items() if k in _fault_given(f)}
                                for f in sensors.faults]}
    raw["driver"] = {"takeover": driver.enabled, "reaction_time": driver.reaction_time}
    block_named = bool(hosts["block"]) and hosts["block"][0]["controller"] is not None
    raw["variants"] = {v.name: _variant_raw(v, block_named) for v in variants}
    if lead is not None:
        raw["lead"] = {**d["lead"], "gap": lead.gap}
        if len({lead.gap_of(v) for v in variants}) > 1:  # a default per variant: written back as a default
            raw["lead"].pop("gap")
        if lead.kind != "ramps":  # the input's resolved keys (SI, absolute trace path) instead of speed/profile
            raw["lead"].pop("speed", None)
            raw["lead"].pop("profile", None)
            raw["lead"]["input"] = {"kind": lead.kind, **_input_raw(d["lead"]["input"], path)}
        else:
            raw["lead"].pop("input", None)
    host_fields = {f.name for f in dataclasses.fields(Hosts)}
    typed_hosts = Hosts(**{k: v for k, v in hosts.items() if k in host_fields})
    so = d["sumo"]
    sumo = SumoOptions(tuple(so["extra_args"]), so["lanechange_duration"], so["neighbor_radar"],
                       tuple(so["closed_lanes"]))
    return Scenario(
        path=path.resolve(), name=sc["name"], description=sc["description"], network=sc["network"],
        duration=sc["duration"], step=sc["step"], plant_step=sc["plant_step"], step_method=sc["step_method"],
        seed=sc["seed"], log_traffic=sc["log_traffic"], log_every=sc["log_every"], warm_up=sc["warm_up"], hosts=typed_hosts, lead=lead,
        cut_ins=tuple(cut_ins), zones=tuple(zones), signs=tuple(signs), events=tuple(events),
        route_files=tuple(route_files), sumo=sumo, variants=variants, raw=raw, warnings=tuple(val.warnings),
        ring=ring, motorway=motorway, sensors=sensors, driver=driver, penetration=penetration,
    )


def _motorway(val: Validator, d: dict) -> Motorway | None:
    """[motorway], checked; None when absent or empty (the motorway's default size)."""
    m = d["motorway"]
    if m is None:
        return None
    if d["scenario"]["network"] != "motorway":
        val.fail("motorway", "is only for scenario.network = \"motorway\" (this scenario's network is "
                             f"{d['scenario']['network']!r})")
    size = Motorway(m["length"], m["lanes"])
    return size if size.size() else None


def _ring(val: Validator, d: dict, doc: dict, variants: tuple[Variant, ...], before_end) -> Ring | None:
    """[ring], checked; None unless scenario.network is "ring" (then [ring] may be omitted: its defaults)."""
    sc, hosts = d["scenario"], d["hosts"]
    if sc["network"] != "ring":
        if d["ring"] is not None:
            val.fail("ring", f"is only for scenario.network = \"ring\" (this scenario's network is {sc['network']!r})")
        for v in variants:
            if v.human_hosts:
                val.fail(f"variants.{key_excerpt(v.name)}.human_hosts", "is only for scenario.network = \"ring\"")
        return None
    r = d["ring"] if d["ring"] is not None else val.table({}, _ring_keys(), "ring")
    attrs = {a.name: a for a in HUMAN_MODELS[r["model"]]}
    params = {}
    for k, x in r["params"].items():
        a = attrs.get(k)
        if a is None:
            val.fail(f"ring.params.{key_excerpt(str(k))}", f"is not an attribute cosim sets for model {r['model']!r}; "
                                                           f"allowed: {', '.join(attrs)}")
        x = val.value(x, Key("float"), f"ring.params.{k}")
        if not ((x > a.lo) if a.lo_open else (x >= a.lo)) or x > a.hi:
            bound = f"{'>' if a.lo_open else '>='} {a.lo:g}" + ("" if a.hi == float("inf") else f" and <= {a.hi:g}")
            val.fail(f"ring.params.{k}", f"must be {bound} {a.unit}, got {x!r}")
        params[k] = x
    params = {a.name: params.get(a.name, a.default) for a in attrs.values()}
    for key, given in (("lead", d["lead"] is not None), ("cut_in", bool(d["cut_in"])),
                       ("speed_zone", bool(d["speed_zone"]))):
        if given:
            val.fail(key, "a ring scenario has none: its hosts follow the ring's human cars")
    if hosts["lane"] >= r["lanes"]:
        val.fail("hosts.lane", f"lane {hosts['lane']} does not exist: the ring has {r['lanes']} lane(s)")
    if hosts["count"] > r["vehicles"]:
        val.fail("hosts.count", f"{hosts['count']} hosts do not fit among the ring's {r['vehicles']} cars per lane "
                                "(ring.vehicles counts the hosts)")
    longest = max([r["length"]] + [preset(b.vehicle).length for v in variants for b in v.blocks])
    spacing = r["circumference"] / r["vehicles"]
    if spacing < longest + r["jitter"] + 0.5:
        val.fail("ring.vehicles", f"{r['vehicles']} cars on {r['circumference']:g} m are {spacing:.2f} m apart, "
                                  f"too close for cars of {longest:g} m with a jitter of {r['jitter']:g} m")
    if r["engage_at"] > 0:
        before_end("ring.engage_at", r["engage_at"])
    ring = Ring(r["circumference"], r["lanes"], r["vehicles"], r["model"], params, r["length"], r["jitter"],
                r["engage_at"], r["window"])
    w = ring.windows(sc["duration"])
    if w["before"][1] - w["before"][0] < r["window"] - 1e-9 and r["engage_at"] > 0:
        val.warn("ring.engage_at", f"the summary's before window is {w['before'][1] - w['before'][0]:g} s, shorter "
                                   f"than ring.window = {r['window']:g} s")
    return ring




NOISY_STUCK_TIME = 1.0  # s: ControllerParams.check_stuck_time where the radar has a noise floor (ten
# cycles of bit-identical readings, which a radar with 0.1 m noise gives with probability ~0)


def _with_stuck_time(v: Variant) -> Variant:
    """The variant with check_stuck_time = NOISY_STUCK_TIME in every block that does not set it."""
    blocks = tuple(b if "check_stuck_time" in b.overrides
                   else dataclasses.replace(b, params=dataclasses.replace(b.params, check_stuck_time=NOISY_STUCK_TIME))
                   for b in v.blocks)
    return dataclasses.replace(v, blocks=blocks, params=blocks[0].params)


def _fault_given(f: FaultSpec) -> set[str]:
    """The keys of a resolved [[sensors.fault]] table: the common ones and its kind's parameters."""
    required, optional = FAULT_PARAMS[f.kind]
    keys = {"kind", "at", *required, *optional}
    if f.duration is not None:
        keys.add("duration")
    if f.host is not None:
        keys.add("host")
    return keys


def _sensors(val: Validator, d: dict, hosts: dict, before_end) -> tuple[Sensors, TakeoverParams]:
    """[sensors] and [driver], validated: the radar, the faults (each with its kind's keys only), the takeover."""
    sd = d["sensors"] if d["sensors"] is not None else val.table({}, SENSOR_KEYS, "sensors")
    rd = sd["radar"] if sd["radar"] is not None else val.table({}, _radar_keys(), "sensors.radar")
    if not rd["alpha"] <= 1:
        val.fail("sensors.radar.alpha", f"must be in (0, 1], got {rd['alpha']!r}")
    if not rd["beta"] <= 1:
        val.fail("sensors.radar.beta", f"must be in (0, 1], got {rd['beta']!r}")
    radar = RadarParams(rd["model"], rd["latency"], rd["alpha"], rd["beta"], rd["sigma_gap"], rd["sigma_rate"])
    faults = []
    for i, f in enumerate(sd["fault"]):
        w = f"sensors.fault[{i}]"
        kind = f["kind"]
        required, optional = FAULT_PARAMS[kind]
        allowed = {"kind", "at", "duration", "host", *required, *optional}
        for k in (k for k, x in f.items() if x is not None):
            if k not in allowed:
                val.fail(f"{w}.{k}", f"is not a parameter of kind {kind!r}; it takes: {', '.join(sorted(allowed))}")
        for k in required:
            if f[k] is None:
                val.fail(f"{w}.{k}", f"is required for kind {kind!r}")
        if f["host"] is not None and f["host"] >= hosts["count"]:
            val.fail(f"{w}.host", _only_hosts(hosts['count']))
        before_end(f"{w}.at", f["at"])
        if f["probability"] is not None and f["probability"] > 1:
            val.fail(f"{w}.probability", f"must be in [0, 1], got {f['probability']!r}")
        if kind == "noise" and not (f["sigma_gap"] or f["sigma_rate"]):
            val.fail(f"{w}.sigma_gap", "kind 'noise' needs sigma_gap or sigma_rate > 0")
        params = {k: f[k] for k in (*required, *optional) if f[k] is not None}
        faults.append(FaultSpec(kind, f["at"], f["duration"], f["host"], **params))
    dr = d["driver"] if d["driver"] is not None else val.table({}, DRIVER_KEYS, "driver")
    return Sensors(radar, tuple(faults)), TakeoverParams(dr["takeover"], dr["reaction_time"])


def _lead(val: Validator, ld: dict, given: Any, sc: dict, path: Path, before_end) -> Lead:
    """[lead]: the ramps of lead.speed and [[lead.profile]], or the input of [lead.input]."""
    inp = ld["input"]
    kind = "ramps" if inp is None else inp["kind"]
    if kind == "ramps":
        if inp is not None:
            extra = sorted(k for k in (given.get("input") or {}) if k != "kind")
            if extra:
                val.fail(f"lead.input.{extra[0]}", "kind 'ramps' takes no other keys: give lead.speed and "
                                                   "[[lead.profile]] tables")
        if ld["speed"] is None:
            val.fail("lead.speed", "is required (or speed_kmh) unless [lead.input] gives another input")
        phases = tuple(Phase(p["at"], p["speed"], p["accel"]) for p in ld["profile"])
        for i, p in enumerate(phases):
            before_end(f"lead.profile[{i}].at", p.at)
        ats = [p.at for p in phases]
        if ats != sorted(ats):
            val.fail("lead.profile", "phases must be in time order")
        return Lead(Piecewise(ld["speed"], phases), ld["gap"], ld["length"], kind)
    for k in ("speed", "profile"):
        if k in given or f"{k}_kmh" in given:
            val.fail(f"lead.{k}" if k in given else f"lead.{k}_kmh",
                     f"is for ramps; lead.input (kind {kind!r}) sets the lead's speed itself")
    required, optional = INPUT_FIELDS[kind]
    allowed = {"kind", *required, *optional}
    for k in given["input"]:
        base = k[:-4] if k.endswith("_kmh") else k
        if base not in allowed:
            val.fail(f"lead.input.{key_excerpt(k)}",
                     f"is not a key of kind {kind!r}; it takes: {', '.join(sorted(allowed))}")
    for k in required:
        if inp[k] is None:
            val.fail(f"lead.input.{k}", f"is required for kind {kind!r}")
    for k in ("start", "at"):
        if k in allowed and inp[k] is not None:
            before_end(f"lead.input.{k}", inp[k])
    if kind == "sinusoid" and inp["frequency"] >= 0.5 / sc["step"]:
        val.fail("lead.input.frequency", f"{inp['frequency']:g} Hz is not below the Nyquist frequency "
                                         f"{0.5 / sc['step']:g} Hz of the step {sc['step']:g} s")
    longest = MAX_STEPS * sc["step"]  # s, the longest run validation allows at this step
    if kind in ("chirp", "pulse") and inp["duration"] is not None and inp["duration"] > longest:
        val.fail("lead.input.duration", f"is {inp['duration']:g} s, longer than any run at a step of "
                                        f"{sc['step']:g} s ({MAX_STEPS:.0e} steps, {longest:g} s)")
    if kind == "chirp":
        for k in ("f0", "f1"):
            if inp[k] >= 0.5 / sc["step"]:
                val.fail(f"lead.input.{k}", f"{inp[k]:g} Hz is not below the Nyquist frequency "
                                            f"{0.5 / sc['step']:g} Hz of the step {sc['step']:g} s")
    args = {k: inp[k] for k in (*required, *optional) if inp[k] is not None}
    try:
        if kind == "trace":
            profile = _trace(val, args, path)
        else:
            cls = {"sinusoid": Sinusoid, "chirp": Chirp, "pulse": BrakePulse, "step": Step}[kind]
            profile = cls(**args)
    except ScenarioError:
        raise
    except ValueError as e:  # the dataclass's "Class: field = value PROBLEM"
        m = re.match(r"^\w+: (\w+) = (.*)$", str(e))
        val.fail(f"lead.input.{m.group(1)}" if m else "lead.input", m.group(2) if m else str(e))
    return Lead(profile, ld["gap"], ld["length"], kind)


def _speed_key(given: Any, name: str) -> str:
    """`name`, or `name_kmh` when the document table `given` holds that form."""
    return f"{name}_kmh" if isinstance(given, dict) and f"{name}_kmh" in given and name not in given else name


# points at which a lead input other than the ramps is sampled for its fastest speed: the step grid
# of the run, thinned to at most this many points (a 10^8-step run is not sampled whole)
_SPEED_SAMPLES = 1_000_000


def _check_lead_speeds(val: Validator, lead: Lead, ld: dict, given: Any, sc: dict) -> None:
    """Every speed the lead is given or reaches is at most MAX_VEHICLE_SPEED (cosim's SUMO vehicle
    types' maxSpeed): lead.speed, each profile phase, the input's speeds, a trace's values."""
    def over(key: str, v: float, what: str = "") -> None:
        hint = f"; did you mean {key.rsplit('.', 1)[-1]}_kmh = {v:g}?" if key.endswith("speed") and not what else ""
        val.fail(key, f"{what}{v:g} m/s ({v * 3.6:g} km/h) is faster than cosim's SUMO vehicles drive "
                      f"({MAX_VEHICLE_SPEED:g} m/s, {MAX_VEHICLE_SPEED * 3.6:g} km/h){hint}")

    given = given if isinstance(given, dict) else {}
    if lead.kind == "ramps":
        phases = given.get("profile") if isinstance(given.get("profile"), list) else []
        for i, ph in enumerate(lead.profile.phases):
            if ph.speed > MAX_VEHICLE_SPEED:
                over(f"lead.profile[{i}].{_speed_key(phases[i] if i < len(phases) else None, 'speed')}", ph.speed)
        return
    inp, gin = ld["input"], given.get("input") or {}
    if lead.kind in ("sinusoid", "chirp") and inp["mean"] + inp["amplitude"] > MAX_VEHICLE_SPEED:
        over(f"lead.input.{_speed_key(gin, 'amplitude')}", inp["mean"] + inp["amplitude"], "mean + amplitude = ")
    for k in ("speed", "speed0", "speed1", "v0"):
        if inp.get(k) is not None and inp[k] > MAX_VEHICLE_SPEED:
            over(f"lead.input.{_speed_key(gin, k)}", inp[k])
    prof = lead.profile
    if isinstance(prof, Trace) and prof.kind == "speed":
        y = np.asarray(prof.values)
        if y.max() > MAX_VEHICLE_SPEED:
            row = int(np.argmax(y > MAX_VEHICLE_SPEED))
            over("lead.input.value_column", float(y[row]), f"row {row} of the trace: ")
    n = int(round(sc["duration"] / sc["step"]))  # steps of the run
    factor = max(1, math.ceil(n / _SPEED_SAMPLES))
    dt = sc["step"] * factor
    with np.errstate(all="ignore"):  # a ramp of 1e308 m/s^2 is an exact step (its overflow is harmless)
        v = np.asarray(prof.sample(dt, -(-n // factor)), dtype=float)
    if v.size and v.max() > MAX_VEHICLE_SPEED:
        k = int(np.argmax(v > MAX_VEHICLE_SPEED))
        key = "lead.input.value_column" if isinstance(prof, Trace) else "lead.input"
        over(key, float(v[k]), f"at t = {k * dt:g} s the lead's speed ")


def _trace_file(f: str, path: Path) -> Path:
    try:
        return (path.parent / f).resolve()
    except (OSError, ValueError):  # a NUL byte in the name, a symlink loop: file_problem says which
        return path.parent / f


def _trace(val: Validator, args: dict, path: Path) -> Trace:
    """The trace of [lead.input] kind = "trace", loaded and converted to SI (cosim.profiles.load_trace)."""
    quantity = args.get("quantity", "speed")
    units = tuple(args.get("units", ("s", "m/s" if quantity == "speed" else "m/s^2")))
    if len(units) != 2:
        val.fail("lead.input.units", f"must be [time unit, value unit], got {len(units)} items")
    if units[0] not in TIME_UNITS:
        val.fail("lead.input.units", f"time unit {units[0]!r} must be one of {', '.join(TIME_UNITS)}")
    f = _trace_file(args["file"], path)
    problem = file_problem(f, MAX_TRACE_BYTES, "lead trace")
    if problem:
        val.fail("lead.input.file", f"{problem}: {f}")
    try:
        return load_trace(f, args["time_column"], args["value_column"], quantity, units, v0=args.get("v0"),
                          t0=args.get("t0"))
    except ValueError as e:  # "PATH: COLUMN: PROBLEM" (or "PATH: Trace: field = ...")
        msg = str(e).removeprefix(f"{f}: ")
        col, _, problem = msg.partition(": ")
        key = {args["time_column"]: "time_column", args["value_column"]: "value_column", "units": "units",
               "kind": "quantity", "file": "file"}.get(col)
        m = re.match(r"^Trace: (\w+) = ", msg)
        if key is None and m:
            key = {"v0": "v0", "t0": "t0", "kind": "quantity"}.get(m.group(1), "file")
        val.fail(f"lead.input.{key or 'file'}", f"{f}: {problem if key and not m else msg}")


def _input_raw(inp: dict, path: Path) -> dict:
    """[lead.input] resolved: SI keys, the trace's absolute path, the defaults of its kind filled in."""
    required, optional = INPUT_FIELDS[inp["kind"]]
    out = {k: inp[k] for k in (*required, *optional) if inp[k] is not None}
    if inp["kind"] == "trace":
        out["file"] = str(_trace_file(inp["file"], path))
        out.setdefault("quantity", "speed")
        out.setdefault("units", ["s", "m/s" if out["quantity"] == "speed" else "m/s^2"])
    return out


def _check_time(val: Validator, sc: dict, hosts: dict) -> None:
    """Step counts that a run can reach: a whole number of steps, at most MAX_STEPS, sane substeps."""
    step, duration = sc["step"], sc["duration"]
    n_steps = duration / step
    if n_steps > MAX_STEPS:
        val.fail("scenario.duration", f"{duration:g} s at a step of {step:g} s is {n_steps:.3g} steps; "
                                      f"at most {MAX_STEPS:.0e}")
    if hosts["depart"] / step > MAX_STEPS - n_steps:
        val.fail("hosts.depart", f"{hosts['depart']:g} s of SUMO time before the hosts enter is "
                                 f"{hosts['depart'] / step:.3g} steps of {step:g} s; a run has at most "
                                 f"{MAX_STEPS:.0e} steps")
    if step / sc["plant_step"] > MAX_SUBSTEPS + 0.5:
        val.fail("scenario.plant_step", f"{sc['plant_step']:g} s is {step / sc['plant_step']:.3g} plant steps per "
                                        f"step of {step:g} s; at most {MAX_SUBSTEPS}")
    try:
        check_steps(step, sc["plant_step"])
    except ValueError as e:
        val.fail("scenario.plant_step", str(e))
    if abs(n_steps - round(n_steps)) > 1e-6:
        val.fail("scenario.duration", f"must be a whole number of steps of {step} s")


def _plausibility(val: Validator, sc: dict, hosts: dict, lead: Lead | None, variants: tuple[Variant, ...],
                  doc: dict) -> None:
    """Warnings for legal but implausible values that need no network."""
    step = sc["step"]
    if sc["plant_step"] > MAX_PLANT_STEP + 1e-12 and any(b.plant == "driveline" for v in variants for b in v.blocks):
        val.warn("scenario.plant_step", f"{sc['plant_step']:g} s is coarse for the driveline (above "
                                        f"{MAX_PLANT_STEP:g} s its speed error grows as the step squared, "
                                        "about 25 mm/s at 0.1 s); the default is 0.01 s")
    dt_log = sc["log_every"] * step
    if dt_log > 1.0 / MIN_LOG_RATE + 1e-9:
        val.warn("scenario.log_every", f"logs one row every {dt_log:g} s, less than {MIN_LOG_RATE:g} Hz: "
                                       "accelerations, jerks and minimum gaps will be missed")
    n_rows = (sc["duration"] / step / sc["log_every"]) * (hosts["count"] + (lead is not None) + len(doc.get("cut_in", [])))
    if n_rows > MAX_LOG_ROWS:
        val.warn("scenario.log_every", f"the log will hold about {n_rows:.2g} rows per variant (about "
                                       f"{n_rows * 250 / 1e9:.1f} GB in memory when merged); raise log_every")
    v0 = hosts["speed"]
    gap_given = isinstance(_section(doc, "hosts"), dict) and "gap" in doc["hosts"]
    lead_gap_given = isinstance(_section(doc, "lead"), dict) and "gap" in doc["lead"]
    for v in variants:
        for i, b in enumerate(v.blocks):
            p = b.params
            if b.controller not in LEADER_CONTROLLERS:
                continue
            d_des_set = p.standstill_gap + p.time_headway * b.set_speed
            if p.radar_range < d_des_set:
                val.warn(b.key("params.radar_range", "hosts.radar_range"),
                         f"{p.radar_range:g} m is shorter than the desired gap at the set speed of variant {v.name} "
                         f"({d_des_set:.1f} m): its hosts cannot see the car they should follow")
            # d_min as the hosts will have it: with the plant's actuator lag (cosim.hosts)
            t_r = p.reaction_time + p.for_plant(plant_lag(b.plant, b.tau)).lag
            d_min_0 = p.min_gap_floor + t_r * v0
            if gap_given and hosts["count"] > 1 and hosts["gap"] < d_min_0:
                val.warn("hosts.gap", f"{hosts['gap']:g} m is below d_min = {d_min_0:.1f} m at the initial speed "
                                      f"of variant {v.name}'s hosts: they start in Brake")
            if i == 0 and lead is not None and lead_gap_given:
                vl = lead.v0
                d_min = p.min_gap_floor + t_r * v0 + max(v0 * v0 - vl * vl, 0.0) / (2 * p.max_decel)
                if lead.gap < d_min:
                    val.warn("lead.gap", f"{lead.gap:g} m is below d_min = {d_min:.1f} m of variant {v.name}'s "
                                         "first host at the initial speeds: it starts in Brake")


def _v2v(val: Validator, base: dict, over: Any, where: str, step: float) -> dict[str, Any]:
    """A variant's resolved [v2v]: `base` with the variant's `v2v` table `over`, checked."""
    given = val.table(over, _v2v_keys(), where)
    out = {**base, **{k: given[k] for k in over}}
    src = {k: (f"{where}.{k}" if k in over else f"v2v.{k}") for k in out}
    n = out["beacon_period"] / step
    if n > MAX_STEPS:
        val.fail(src["beacon_period"], f"{out['beacon_period']:g} s is more steps of {step:g} s than any run has "
                                       f"({MAX_STEPS:.0e})")
    if abs(n - round(n)) > 1e-6 or round(n) < 1:
        val.fail(src["beacon_period"], f"{out['beacon_period']:g} s must be a whole number of steps of {step:g} s")
    return out


def _model_tables(val: Validator, controller: str, sumo: dict, cacc: dict, keys: dict, where: str) -> None:
    """A block's `sumo` and `cacc` tables fit its controller: SUMO's attribute names of its model, and
    CACC_SETTABLE numbers (`keys` gives where each entry was set)."""
    allowed = tunables_of(controller_kind(controller).sumo_model)
    tables = (("sumo", sumo, bool(allowed), "SUMO-driven blocks (sumo-acc, sumo-cacc, krauss, idm)", list(allowed),
               f"not an attribute of {controller}'s SUMO model"),
              ("cacc", cacc, controller in V2V_CONTROLLERS, "cacc blocks", list(CACC_SETTABLE),
               "unknown CACC parameter"))
    for name, table, applies, blocks, names, unknown in tables:
        for k, x in table.items():
            at = keys.get(f"{name}.{k}", f"{where}.{name}.{k}")
            if not applies:
                val.fail(at, f"a {name} table is for {blocks}, not {controller}")
            if k not in names:
                val.fail(at, f"{unknown}{did_you_mean(k, names)}; allowed: {', '.join(names)}")
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not _finite(x):
                val.fail(at, f"must be a finite number, got {plain(x) if isinstance(x, (int, float)) else excerpt(x)}")


def _variants(val: Validator, data: dict, hosts: dict, v2v: dict | None = None, step: float = 0.1) -> tuple[Variant, ...]:
    if not data:
        val.fail("variants", "declare at least one [variants.NAME] table")
    v2v = dict(V2V_DEFAULTS) if v2v is None else v2v
    # the string's blocks as declared (one block of hosts.count hosts when none is)
    declared = hosts["block"] or [{"count": hosts["count"], "controller": None, "vehicle": None, "plant": None,
                                   "tau": None, "set_speed": None, "params": {}, "sumo": {}, "cacc": {}}]
    for i, b in enumerate(declared):
        if hosts["block"]:
            cp.check_types(val, b["params"], f"hosts.block[{i}].params")
    out = []
    for name, vd in data.items():
        where = f"variants.{key_excerpt(name)}"
        problem = name_problem(name)
        if problem:
            val.fail(where, f"the variant's name {problem} (its files go to a folder of that name)")
        v = val.table(vd, VARIANT_KEYS, where)
        cp.check_types(val, v["params"], f"{where}.params")
        link = _v2v(val, v2v, v["v2v"], f"{where}.v2v", step)
        channel = ChannelParams(beacon_period=link["beacon_period"], delay=link["delay"], loss=link["loss"])
        per_block = {}
        for idx, ov in v["block"].items():
            if not (isinstance(idx, str) and re.fullmatch(r"[0-9]{1,6}", idx) and int(idx) < len(declared)):
                val.fail(f"{where}.block.{key_excerpt(idx)}",
                         f"no such block; the string has blocks 0..{len(declared) - 1}")
            per_block[int(idx)] = _block_override(val, ov, f"{where}.block.{idx}")
        per_ctrl = {}
        for ctrl, ov in v["by_controller"].items():
            if ctrl not in CONTROLLERS:
                val.fail(f"{where}.by_controller.{key_excerpt(ctrl)}",
                         f"unknown controller; allowed: {', '.join(CONTROLLERS)}")
            per_ctrl[ctrl] = _block_override(val, ov, f"{where}.by_controller.{ctrl}")
        own = [b["controller"] for b in declared]
        if hosts["block"] and v["controller"] is not None and None not in own and set(own) != {v["controller"]}:
            named = ", ".join(f"hosts.block[{i}].controller = {c!r}" for i, c in enumerate(own[:3]))
            named += ", ..." if len(own) > 3 else ""
            val.fail(f"{where}.controller", f"{v['controller']!r} applies to no block: every block names its own "
                                            f"controller ({named}), which the variant's controller "
                                            "does not override; change one with "
                                            f"{where}.block.N.controller or by_controller, or drop this key")
        blocks, start = [], 0
        for i, b in enumerate(declared):
            bw = f"hosts.block[{i}]" if hosts["block"] else "hosts"
            # declared block < the variant's own keys < by_controller < block.<i>; except the controller: a
            # block's own controller wins over the variant's (which is the default of the blocks naming none)
            controller = b["controller"] or v["controller"]
            keys = {"set_speed": f"{bw}.set_speed" if b["set_speed"] is not None else "hosts.set_speed",
                    "tau": f"{bw}.tau" if b["tau"] is not None else "hosts.tau"}
            merged = {"vehicle": v["vehicle"] or b["vehicle"] or hosts["vehicle"],
                      "plant": v["plant"] or b["plant"] or hosts["plant"],
                      "tau": b["tau"] if b["tau"] is not None else hosts["tau"],
                      "set_speed": b["set_speed"] if b["set_speed"] is not None else hosts["set_speed"]}
            params: dict[str, Any] = {}
            for src, sw in ((b["params"], f"{bw}.params"), (v["params"], f"{where}.params")):
                params.update(src)
                keys.update({f"params.{k}": f"{sw}.{k}" for k in src})
            tables = {"sumo": dict(b["sumo"]), "cacc": dict(b["cacc"])}
            for t in tables:
                keys.update({f"{t}.{k}": f"{bw}.{t}.{k}" for k in b[t]})
            for ov, ow in ((per_ctrl.get(controller), f"{where}.by_controller.{controller}"),
                           (per_block.get(i), f"{where}.block.{i}")):
                if ov:
                    controller = ov["controller"] or controller
                    for k in merged:
                        if ov[k] is not None:
                            merged[k] = ov[k]
                            keys[k] = f"{ow}.{k}"
                    params.update(ov["params"])
                    keys.update({f"params.{k}": f"{ow}.params.{k}" for k in ov["params"]})
                    for t in tables:
                        tables[t].update(ov[t])
                        keys.update({f"{t}.{k}": f"{ow}.{t}.{k}" for k in ov[t]})
            if controller is None:  # neither the block, the variant nor its block.<i> names one
                val.fail(f"{where}.controller", f"is required: {bw} names no controller")
            given = dict(params)  # the params the scenario gives (before defaults)
            params.setdefault("radar_range", hosts["radar_range"])
            keys.setdefault("params.radar_range", "hosts.radar_range")
            origin = {k.removeprefix("params."): w for k, w in keys.items() if k.startswith("params.")}
            values = cp.resolved_values(controller, params, v["paper_gains"])
            cp.check_ranges(val, values, origin, f"{where}.params")
            cp.check_plausible(val, values, origin, f"{where}.params")
            try:
                ctrl_params = cp.build(controller, params, v["paper_gains"])
            except (TypeError, ValueError) as e:  # a backstop: check_ranges should have said it
                val.fail(f"{where}.params", str(e))
            _model_tables(val, controller, tables["sumo"], tables["cacc"], keys, bw)
            cacc = None
            if controller in V2V_CONTROLLERS:
                try:
                    cacc = CACCParams.from_controller(ctrl_params, **tables["cacc"], timeout=link["timeout"])
                except ValueError as e:
                    name = str(e).split(": ", 1)[-1].split(" ", 1)[0]
                    at = keys.get(f"cacc.{name}") or keys.get(f"params.{name}") or f"{bw}.cacc"
                    val.fail(at, str(e))
            blocks.append(Block(
                start=start, count=b["count"], controller=controller, vehicle=merged["vehicle"],
                plant=merged["plant"], tau=merged["tau"], set_speed=merged["set_speed"], params=ctrl_params,
                overrides=given, keys=keys, sumo=tuple(sorted(tables["sumo"].items())), cacc=cacc, v2v=channel))
            start += b["count"]
        first = blocks[0]
        ctrls = {b.controller for b in blocks}
        out.append(Variant(name, ctrls.pop() if len(ctrls) == 1 else "mixed", first.vehicle, first.plant,
                           first.params, v["paper_gains"], dict(v["params"]), v["description"], tuple(blocks),
                           human_hosts=v["human_hosts"], v2v=tuple(link.items()), lead_v2v=bool(link["lead"])))
    return tuple(out)


_BLOCK_OVERRIDE_KEYS = {"controller", "vehicle", "plant", "tau", "set_speed", "params", "sumo", "cacc"}


def _finite(x: int | float) -> bool:
    """x is a finite number (an integer beyond the largest float is not)."""
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


def _block_override(val: Validator, data: Any, where: str) -> dict[str, Any]:
    """A variant's override of one block (or of every block of a controller), validated."""
    keys = {k: v for k, v in _block_keys().items() if k in _BLOCK_OVERRIDE_KEYS}
    ov = val.table(data, keys, where)
    cp.check_types(val, ov["params"], f"{where}.params")
    return ov


def _variant_raw(v: Variant, block_named: bool = False) -> dict[str, Any]:
    """The variant resolved; `block_named`: hosts.block[0] names its own controller (a one-block
    variant's controller is then written as block.0.controller, which overrides it)."""
    d: dict[str, Any] = {"paper_gains": v.paper_gains, "description": v.description}
    if v.human_hosts:
        d["human_hosts"] = True

    def params(p: ControllerParams) -> dict:
        # every controller parameter, resolved; the use_* switches follow from `controller`
        return {k: val for k, val in dataclasses.asdict(p).items() if val is not None and not k.startswith("use_")}

    def tables(b: Block) -> dict:
        out = {}
        if b.sumo:
            out["sumo"] = dict(b.sumo)
        if b.cacc is not None:
            out["cacc"] = {k: getattr(b.cacc, k) for k in CACC_SETTABLE if getattr(b.cacc, k) is not None}
        return out

    d["v2v"] = dict(v.v2v)
    if len(v.blocks) == 1:
        b = v.blocks[0]
        d.update({"controller": b.controller, "vehicle": b.vehicle, "plant": b.plant, "params": params(b.params)})
        if block_named:  # the block's own controller wins over the variant's: override it per block
            d["block"] = {"0": {"controller": d.pop("controller"), **tables(b)}}
        elif tables(b):
            d["block"] = {"0": tables(b)}
    else:  # a mixed string: every block resolved
        d["block"] = {str(i): {"controller": b.controller, "vehicle": b.vehicle, "plant": b.plant, "tau": b.tau,
                               "set_speed": b.set_speed, "params": params(b.params), **tables(b)}
                      for i, b in enumerate(v.blocks)}
    return d


def lead_onset(sc: Scenario) -> float | None:
    """s, the first step at which the lead's speed changes (None: no lead, or it never changes):
    where the summary's warm-up ends at the latest and the string metrics' window starts."""
    if sc.lead is None:
        return None
    if isinstance(sc.lead.profile, Piecewise):  # the first ramp's start, as the warm-up has always been capped
        return min((p.at for p in sc.lead.profile.phases), default=None)
    return onset(sc.lead.profile, sc.step, int(round(sc.duration / sc.step)))


def resolved_toml(sc: Scenario) -> str:
    """The fully resolved scenario: SI keys, every default filled in, absolute paths."""
    import tomli_w

    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, list):
            return [clean(v) for v in x]
        if isinstance(x, tuple):
            return [clean(v) for v in x]
        if isinstance(x, float) and (x != x or x in (float("inf"), float("-inf"))):
            return str(x)
        return x

    raw = clean(dict(sc.raw))
    raw["traffic"] = {"route_files": [str(p) for p in sc.route_files]}
    if sc.penetration is not None:  # the draw needs the wheel's files by name: written back as given
        given = sc.raw["traffic"]
        n_local = len(given["route_files"])
        raw["traffic"] = {"route_files": [str(p) for p in sc.route_files[:n_local]],
                          "wheel_route_files": list(given["wheel_route_files"]),
                          "penetration": given["penetration"], "penetration_window": given["penetration_window"],
                          "penetration_margin": given["penetration_margin"]}
    header = (f"# Fully resolved scenario, written by cosim from {sc.path}.\n"
              "# Units are SI (m, s, m/s, m/s^2); every default is filled in.  `cosim run` accepts this file.\n")
    return header + tomli_w.dumps(raw)


def schema_markdown() -> str:
    """The key reference of docs/scenarios.md, generated from SCHEMA and VARIANT_KEYS."""
    from .schema import key_table

    return key_table([(SCHEMA, ""), (VARIANT_KEYS, "variants.NAME.")],
                     kinds={"speed": "number (or `_kmh`)", "tables": "array of tables", "table": "table",
                            "dict": "table"})
