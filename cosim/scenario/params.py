"""ControllerParams as scenario input: which fields `params` takes, their types, ranges and plausibility.

The ranges are the ones physics or the control laws demand (a braking magnitude is
positive, a_min < 0 < a_max, ...); they are checked before ControllerParams is built, so that an
error names the exact key (`variants.x.params.a_min`) where the value was given.  The
plausibility checks only warn.  Held as data: RANGES and PLAUSIBLE below.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable

from ..control.params import ControllerParams
from ..kinds import EDACC_CONFIGS
from ..units import G
from .limits import MAX_ACCEL, MAX_DECEL, MAX_RADAR_RANGE, MAX_TIME_CONSTANT, MIN_A_MAX
from .schema import Validator, did_you_mean, excerpt, key_excerpt, plain

FIELDS = {f.name: f for f in dataclasses.fields(ControllerParams)}
# the fields `params` takes: the use_* switches follow from the controller
SETTABLE = tuple(f for f in FIELDS if not f.startswith("use_"))
TRAIL_LAWS = ("rajamani", "pid")

MAX_MAGNITUDE = 1e6  # no parameter is this large in SI units (s, m, m/s^2, gains); beyond it d_des, d_max overflow
MIN_PLAUSIBLE_HEADWAY = 0.3  # s: below this no driver or ACC follows (ISO 15622 ACCs offer >= 0.8 s)


def param_type(name: str) -> tuple[str, tuple[type, ...]]:
    """(what, accepted types) of a ControllerParams field, from its annotation."""
    ann = str(FIELDS[name].type)
    if "bool" in ann:
        return "true or false", (bool,)
    if "float" in ann or "int" in ann:
        return "a number", (int, float)
    return "a string", (str,)


def check_types(val: Validator, overrides: dict, where: str) -> None:
    """Every key of a `params` table is a settable field, of the field's type, and finite."""
    for k, x in overrides.items():
        if k.startswith("use_") and k in FIELDS:
            val.fail(f"{where}.{k}", "is set by the controller (edacc, acc, cc), not by params")
        if k not in FIELDS:
            val.fail(f"{where}.{key_excerpt(k)}", f"unknown controller parameter{did_you_mean(k, list(SETTABLE))}; "
                                                  f"allowed: {', '.join(sorted(SETTABLE))}")
        what, types = param_type(k)
        if not isinstance(x, types) or (bool not in types and isinstance(x, bool)):
            val.fail(f"{where}.{k}", f"must be {what}, got {type(x).__name__} {excerpt(x)}")
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            try:
                f = float(x)
            except OverflowError:  # an integer literal beyond 1.8e308
                val.fail(f"{where}.{k}", f"must be a finite number, got {plain(x)} (beyond the largest float, 1.8e308)")
            if not math.isfinite(f):
                val.fail(f"{where}.{k}", f"must be a finite number, got {plain(x)}")
            if abs(f) > MAX_MAGNITUDE:
                val.fail(f"{where}.{k}", f"{plain(x)} is absurdly large (no parameter exceeds {MAX_MAGNITUDE:g} in "
                                         "SI units)")


@dataclass(frozen=True)
class Rule:
    """A condition on the resolved parameters `p` (field -> value).  `field` is the key blamed;
    `also` the other fields the condition reads (blamed instead when only they were given)."""

    field: str
    ok: Callable[[dict[str, Any]], bool]
    problem: str  # str.format'ed with the values
    also: tuple[str, ...] = ()


def _gt0(name: str, unit: str) -> Rule:
    return Rule(name, lambda p: p[name] > 0, f"must be > 0 {unit}, got {{{name}!r}}")


def _ge0(name: str, unit: str) -> Rule:
    return Rule(name, lambda p: p[name] >= 0, f"must be >= 0 {unit}, got {{{name}!r}}")


def _at_most(name: str, hi: float, unit: str, why: str) -> Rule:
    return Rule(name, lambda p: p[name] is None or p[name] <= hi,
                f"must be <= {hi:.3g} {unit} ({why}), got {{{name}!r}}")


RANGES: tuple[Rule, ...] = (
    _gt0("time_headway", "s"),
    _ge0("standstill_gap", "m"),
    _gt0("max_decel", "m/s^2 (a braking magnitude)"),
    _ge0("reaction_time", "s"),
    Rule("actuator_lag", lambda p: p["actuator_lag"] is None or p["actuator_lag"] >= 0,
         "must be >= 0 s, got {actuator_lag!r}"),
    _ge0("min_gap_floor", "m"),
    Rule("min_gap_floor", lambda p: p["standstill_gap"] == 0 or p["min_gap_floor"] < p["standstill_gap"],
         "must be below standstill_gap = {standstill_gap:g} m (d_min below d_des at standstill), "
         "got {min_gap_floor!r}", also=("standstill_gap",)),
    _gt0("max_headway", "s"),
    _ge0("max_gap_margin", "m"),
    _gt0("comfort_decel", "m/s^2 (a braking magnitude)"),
    _gt0("radar_range", "m"),
    _ge0("kp", "1/s"),
    _ge0("ki", "1/s^2"),
    Rule("trail_law", lambda p: p["trail_law"] in TRAIL_LAWS,
         "must be one of 'rajamani', 'pid', got {trail_law!r}"),
    _gt0("lam", "1/s"),
    _ge0("pid_kp", "1/s^2"),
    _ge0("pid_kd", "1/s"),
    _ge0("pid_ki", "1/s^3"),
    Rule("a_min", lambda p: p["a_min"] < 0, "must be < 0 m/s^2 (the strongest braking), got {a_min!r}"),
    Rule("a_max", lambda p: p["a_max"] > 0, "must be > 0 m/s^2 (the strongest acceleration), got {a_max!r}"),
    Rule("jerk_limit", lambda p: p["jerk_limit"] is None or p["jerk_limit"] > 0,
         "must be > 0 m/s^3, got {jerk_limit!r}"),
    _gt0("limit_decel", "m/s^2 (a braking magnitude)"),
    _ge0("dwell", "s"),
    _ge0("gap_hysteresis", "m"),
    _ge0("speed_hysteresis", "m/s"),
    _ge0("standstill_speed", "m/s"),
    _ge0("flat_hold", "s"),
    _gt0("flat_jerk", "m/s^3"),
    _gt0("flat_decel", "m/s^2 (a braking magnitude)"),
    _gt0("flat_emergency_decel", "m/s^2 (a braking magnitude)"),
    _gt0("check_range_jump", "m"),
    _gt0("check_rate_drift", "m"),
    _gt0("check_stuck_motion", "m"),
    Rule("check_stuck_time", lambda p: p["check_stuck_time"] is None or p["check_stuck_time"] > 0,
         "must be > 0 s, got {check_stuck_time!r}"),
    Rule("check_losses", lambda p: p["check_losses"] >= 1, "must be >= 1 (target losses), got {check_losses!r}"),
    Rule("check_limit_jump", lambda p: p["check_limit_jump"] is None or p["check_limit_jump"] > 0,
         "must be > 0 m/s, got {check_limit_jump!r}"),
    Rule("flat_decel", lambda p: p["flat_decel"] <= p["flat_emergency_decel"],
         "must not exceed flat_emergency_decel = {flat_emergency_decel:g} m/s^2, got {flat_decel!r}",
         also=("flat_emergency_decel",)),
    # physical limits (cosim.scenario.limits: their sources), after the signs above
    Rule("a_max", lambda p: MIN_A_MAX <= p["a_max"] <= MAX_ACCEL,
         f"must be between {MIN_A_MAX:g} m/s^2 (below it a car cannot hold its speed up a 1 % grade) and "
         f"{MAX_ACCEL:.1f} m/s^2 (the tyre limit, 1.2 g), got {{a_max!r}}"),
    Rule("a_min", lambda p: p["a_min"] >= -MAX_DECEL,
         f"must be >= -{MAX_DECEL:.1f} m/s^2 (the tyre limit, 1.2 g), got {{a_min!r}}"),
    *(_at_most(name, MAX_DECEL, "m/s^2", "the tyre limit, 1.2 g")
      for name in ("max_decel", "comfort_decel", "limit_decel", "flat_decel", "flat_emergency_decel")),
    _at_most("radar_range", MAX_RADAR_RANGE, "m", "long-range 77 GHz automotive radars see about 250 m"),
    _at_most("reaction_time", MAX_TIME_CONSTANT, "s", "no car's or driver's delay is that long"),
    _at_most("actuator_lag", MAX_TIME_CONSTANT, "s", "a car's actuator lag is 0.1-0.6 s"),
)

PLAUSIBLE: tuple[Rule, ...] = (
    Rule("time_headway", lambda p: p["time_headway"] >= MIN_PLAUSIBLE_HEADWAY,
         f"{{time_headway:g}} s is implausibly short (below {MIN_PLAUSIBLE_HEADWAY:g} s; ISO 15622 ACCs "
         "offer 0.8 s or more): is it in seconds?"),
    Rule("a_min", lambda p: p["a_min"] >= -G,
         f"{{a_min:g}} m/s^2 is beyond what tyres give on dry asphalt (about -{G:.1f} m/s^2, 1 g)"),
)


def _blame(rule: Rule, origin: dict[str, str], where: str) -> str:
    for f in (rule.field, *rule.also):
        if f in origin:
            return origin[f]
    return f"{where}.{rule.field}"


class _Shown:
    """A value in a rule's message: `{x!r}` and `{x}` give it as a reader writes it (schema.plain:
    500, nan, 'lqr'), `{x:g}` formats the number itself."""

    def __init__(self, v: Any):
        self.v = v

    def __repr__(self) -> str:
        return plain(self.v)

    def __format__(self, spec: str) -> str:
        return format(self.v, spec) if spec else plain(self.v)


def _message(rule: Rule, p: dict[str, Any]) -> str:
    return rule.problem.format(**{k: _Shown(v) for k, v in p.items()})


def check_ranges(val: Validator, p: dict[str, Any], origin: dict[str, str], where: str) -> None:
    """Fail on the first range rule `p` breaks, naming the key the value came from (`origin`)."""
    for rule in RANGES:
        if not rule.ok(p):
            val.fail(_blame(rule, origin, where), _message(rule, p))


def check_plausible(val: Validator, p: dict[str, Any], origin: dict[str, str], where: str) -> None:
    for rule in PLAUSIBLE:
        if not rule.ok(p):
            val.warn(_blame(rule, origin, where), _message(rule, p))


def resolved_values(controller: str, overrides: dict[str, Any], paper_gains: bool) -> dict[str, Any]:
    """Every field's value as ControllerParams.for_controller(controller, **overrides) would have it."""
    p = {name: f.default for name, f in FIELDS.items()}
    if paper_gains and controller in EDACC_CONFIGS:
        paper = ControllerParams.paper()
        p.update(kp=paper.kp, ki=paper.ki, reference_filter=False)
    p.update(overrides)
    return p


def build(controller: str, overrides: dict[str, Any], paper_gains: bool) -> ControllerParams:
    """ControllerParams for `controller` with `overrides` (already checked)."""
    kw = dict(overrides)
    if controller not in EDACC_CONFIGS:  # cacc and SUMO's models read some fields, ignore the use_* switches
        return ControllerParams(**kw)
    if paper_gains:
        paper = ControllerParams.paper()
        kw = {"kp": paper.kp, "ki": paper.ki, "reference_filter": False, **kw}
    return ControllerParams.for_controller(controller, **kw)
