"""SUMO additional files that cosim writes for a run: vehicle types and variable speed signs.

Pure string generation (no libsumo).  Every run writes its own `cosim.add.xml` next to
its partial results, so what SUMO was given can be read afterwards.

The vType of a SUMO-driven host block is written from :data:`SUMO_MODELS`: per SUMO
car-following model, the list of vType attributes and the cosim setting each one comes from.
The same data generates docs/sumo_models.md (cosim.docgen), so the document cannot drift
from what SUMO is given.  :data:`PLANNED_MODELS` holds the mappings of models that are not
selectable yet (issue 7); they are documented, never written.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Callable

from ..xmlattr import quoteattr

LEAD_TYPE = "cosim_lead"
CUTIN_TYPE = "cosim_cutin"
HOST_MIN_GAP = 2.5  # m, SUMO's default minGap; getLeader's gap excludes it and the bridge adds it back
# Acceleration limits of the vTypes of cosim-commanded cars (hosts, lead, cut-ins), m/s^2: the
# paper's a_max and a_min (Sec. 3.1); SUMO's emergency deceleration 9 m/s^2 (its passenger-car
# default).  At speedMode 0 SUMO enforces none of them (shared/notes/libsumo.md); they matter
# only for SUMO's insertion check and the backstop (speedMode 65).
_COMMON = dict(sigma=0, speedFactor=1, speedDev=0, accel=2.45, decel=4.9, emergencyDecel=9.0)
HOST_TAU = 0.1  # s, the cosim-driven hosts' vType tau (SUMO's backstop rarely clips at 0.1; libsumo.md)
# A host the driver has taken over after a fault (cosim.takeover) is driven by its vType's
# car-following model, Krauss (SUMO's default), with SUMO's default driver tau of 1 s and all
# of SUMO's safety checks on (speedMode 31, SUMO's default)
HUMAN_TAU = 1.0  # s, SUMO's default vType tau (the Krauss driver's reaction time)
HUMAN_SPEED_MODE = 31  # SUMO's default speedMode
_COSIM_MAX_SPEED = 70  # m/s: cosim commands these with speedMode 0, SUMO's maxSpeed must never clip them
_COLOURS = ("1,0,0", "1,0.5,0", "0.6,0,0.8", "0,0.6,0.3", "0.5,0.5,0.5")


@dataclass(frozen=True)
class VSS:
    """A variable speed sign: lanes and (absolute SUMO time, speed m/s or -1) steps."""

    id: str
    lanes: tuple[str, ...]
    steps: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class HostType:
    """The vType of one block of hosts, and the block's settings a SUMO model is given.

    `car_follow_model` "" is a host that cosim commands (setSpeed at speedMode 0): SUMO's
    Krauss with tau = 0.1 s keeps its safe-speed backstop from clipping ACC commands at
    normal gaps (shared/notes/libsumo.md) and lets SUMO insert the hosts at ACC gaps (its
    insertion check uses the vType's car-following model).  Otherwise SUMO drives the
    hosts with that model, its vType attributes taken from :data:`SUMO_MODELS`."""

    id: str
    length: float  # m, the block's vehicle (cosim.vehicle.params)
    car_follow_model: str = ""  # "" (cosim drives), or SUMO's model: "ACC", ...
    time_gap: float = 0.1  # s, the block's params.time_headway (SUMO's tau for a SUMO-driven block)
    set_speed: float = _COSIM_MAX_SPEED  # m/s, the block's set speed (SUMO's maxSpeed for a SUMO-driven block)
    a_max: float = 2.45  # m/s^2, the block's params.a_max (paper Sec. 3.1)
    a_min: float = -4.9  # m/s^2, the block's params.a_min (paper Sec. 3.1), negative
    standstill_gap: float = 5.0  # m, the block's params.standstill_gap (EDACC's d0)
    comfort_decel: float = 1.5  # m/s^2, the block's params.comfort_decel
    sumo_params: tuple[tuple[str, float], ...] = ()  # the block's `sumo` table: SUMO attributes, by SUMO's names


@dataclass(frozen=True)
class Attr:
    """One vType attribute of a SUMO-driven block: its value from the block's settings, and
    where that value comes from (for docs/sumo_models.md)."""

    name: str  # the vType attribute
    value: Callable[[HostType], object]
    source: str  # the cosim setting (scenario key / ControllerParams field), or "fixed"
    note: str = ""


@dataclass(frozen=True)
class ModelMapping:
    """How cosim's settings of a block become the vType of SUMO's car-following `model`."""

    model: str  # SUMO's carFollowModel
    controller: str  # the scenario's `controller` value that selects it (cosim.kinds.KINDS)
    attrs: tuple[Attr, ...]
    uses: frozenset[str]  # the ControllerParams fields the mapping reads; all others are ignored
    note: str = ""
    # the model's own attributes a block may set in its `sumo` table: name -> (SUMO's default, meaning)
    tunables: tuple[tuple[str, float, str], ...] = ()

    @property
    def tunable_names(self) -> tuple[str, ...]:
        return tuple(t[0] for t in self.tunables)


# attributes every SUMO-driven model gets the same way
_KINEMATICS = (
    Attr("length", lambda h: h.length, "hosts.vehicle (its length)"),
    Attr("maxSpeed", lambda h: h.set_speed, "set_speed / set_speed_kmh",
         "the speed the model tracks (it also keeps to the lane limit)"),
    Attr("accel", lambda h: h.a_max, "params.a_max", "the same acceleration limit as EDACC (paper Sec. 3.1)"),
    Attr("decel", lambda h: -h.a_min, "-params.a_min", "the same deceleration limit as EDACC (paper Sec. 3.1)"),
    Attr("emergencyDecel", lambda h: -h.a_min, "-params.a_min",
         "SUMO's default is 9 m/s^2; capped at EDACC's limit so that neither side may brake harder "
         "(a fair comparison: a collision EDACC could not avoid at a_min is not avoided by SUMO at 9 m/s^2)"),
    Attr("sigma", lambda h: 0, "fixed", "no driver imperfection"),
    Attr("speedFactor", lambda h: 1, "fixed", "no random speed factor (with speedDev 0)"),
    Attr("speedDev", lambda h: 0, "fixed", ""),
)
_MIN_GAP = Attr("minGap", lambda h: HOST_MIN_GAP, "fixed (2.5 m, SUMO's default)",
                "the model's standstill gap; EDACC's params.standstill_gap (5 m by default) is not passed")
_TAU = Attr("tau", lambda h: h.time_gap, "params.time_headway", "the model's desired time gap")
_KIN_USES = frozenset({"a_max", "a_min", "time_headway"})

# SUMO's ACC gains (MSCFModel_ACC.cpp, DEFAULT_*; Milanés & Shladover 2014, Xiao et al. 2017)
_ACC_TUNABLES = (
    ("speedControlGain", -0.4, "1/s, speed control mode (no leader within 120 m)"),
    ("gapClosingControlGainSpeed", 0.8, "1/s, gap-closing mode, on the speed difference"),
    ("gapClosingControlGainSpace", 0.04, "1/s^2, gap-closing mode, on the spacing error"),
    ("gapControlGainSpeed", 0.07, "1/s, gap control mode (|spacing error| < 0.2 m and |speed error| < 0.1 m/s)"),
    ("gapControlGainSpace", 0.23, "1/s^2, gap control mode, on the spacing error"),
    ("collisionAvoidanceGainSpeed", 0.23, "1/s, collision avoidance mode (spacing error < 0)"),
    ("collisionAvoidanceGainSpace", 0.8, "1/s^2, collision avoidance mode, on the spacing error"),
)
# SUMO's CACC gains (MSCFModel_CACC.cpp, DEFAULT_*; Milanés & Shladover 2014, Xiao et al. 2018);
# behind a vehicle that is not CACC it runs SUMO's ACC with the gains above and headwayTimeACC
_CACC_TUNABLES = (
    ("speedControlGainCACC", -0.4, "1/s, speed control mode"),
    ("gapClosingControlGainGap", 0.005, "1/s^2, gap-closing mode, on the gap error"),
    ("gapClosingControlGainGapDot", 0.05, "1/s, gap-closing mode, on its rate"),
    ("gapControlGainGap", 0.45, "1/s^2, gap control mode, on the gap error"),
    ("gapControlGainGapDot", 0.0125, "1/s, gap control mode, on its rate"),
    ("collisionAvoidanceGainGap", 0.45, "1/s^2, collision avoidance mode, on the gap error"),
    ("collisionAvoidanceGainGapDot", 0.05, "1/s, collision avoidance mode, on its rate"),
    ("headwayTimeACC", 1.0, "s, the time gap of its ACC fallback (behind a non-CACC leader)"),
) + _ACC_TUNABLES

SUMO_MODELS: dict[str, ModelMapping] = {
    "ACC": ModelMapping(
        "ACC", "sumo-acc", (_TAU, _MIN_GAP) + _KINEMATICS, _KIN_USES,
        "SUMO's ACC (Milanés & Shladover 2014), its gains SUMO's defaults unless the block's `sumo` table "
        "sets them (below); no actuator lag, no engine or driveline: the "
        "block's plant, tau and vehicle (except its length) are ignored. It sees its leader at any "
        "distance SUMO looks ahead, not within params.radar_range.",
        _ACC_TUNABLES),
    "CACC": ModelMapping(
        "CACC", "sumo-cacc", (_TAU, _MIN_GAP) + _KINEMATICS, _KIN_USES,
        "SUMO's CACC (Milanés & Shladover 2014; Xiao, Wang, Schakel & van Arem 2018): it reads its "
        "leader's speed and acceleration from SUMO itself (ideal V2V: no delay, no loss; cosim's `v2v` "
        "table does not apply). Behind a leader that is not CACC (the scripted lead, any other "
        "controller) it runs SUMO's ACC with `headwayTimeACC` (1.0 s by default) instead of tau.",
        _CACC_TUNABLES),
    "Krauss": ModelMapping(
        "Krauss", "krauss",
        (Attr("tau", lambda h: h.time_gap, "params.time_headway", "Krauss's reaction time / desired headway"),
         _MIN_GAP) + _KINEMATICS, _KIN_USES,
        "SUMO's default safe-speed model (Krauß 1998), a human-driver reference; sigma 0 (deterministic) "
        "unless the block's `sumo` table sets it.",
        (("sigma", 0.0, "-, driver imperfection 0..1 (SUMO's default 0.5; cosim's 0)"),)),
    "IDM": ModelMapping(
        "IDM", "idm",
        (Attr("tau", lambda h: h.time_gap, "params.time_headway", "IDM's desired time gap T"),
         Attr("minGap", lambda h: h.standstill_gap, "params.standstill_gap", "IDM's jam distance s0"),
         Attr("length", lambda h: h.length, "hosts.vehicle (its length)"),
         Attr("maxSpeed", lambda h: h.set_speed, "set_speed / set_speed_kmh", "IDM's desired speed v0"),
         Attr("accel", lambda h: h.a_max, "params.a_max", "IDM's maximum acceleration a"),
         Attr("decel", lambda h: h.comfort_decel, "params.comfort_decel",
              "IDM's comfortable deceleration b (not a limit: IDM brakes harder when it must)"),
         Attr("emergencyDecel", lambda h: -h.a_min, "-params.a_min", "the hard limit"),
         Attr("delta", lambda h: 4, "fixed", "IDM's acceleration exponent (Treiber's 4)"),
         Attr("sigma", lambda h: 0, "fixed", "no driver imperfection"),
         Attr("speedFactor", lambda h: 1, "fixed", ""),
         Attr("speedDev", lambda h: 0, "fixed", "")),
        frozenset({"a_max", "a_min", "time_headway", "standstill_gap", "comfort_decel"}),
        "Treiber's Intelligent Driver Model; SUMO's minGap is its s0, so the bridge's gap "
        "(getLeader + the host's minGap) stays right.",
        (("delta", 4.0, "-, acceleration exponent (Treiber et al. 2000)"),
         ("stepping", 0.25, "s, IDM's internal integration step (SUMO's default 0.25 s)"))),
}

# the scenario `controller` value of each SUMO model, for messages
SUMO_CONTROLLERS: dict[str, str] = {m.controller: k for k, m in SUMO_MODELS.items()}


def tunables_of(model: str) -> tuple[str, ...]:
    """The attribute names a block's `sumo` table may set for SUMO's model `model` ("" : none)."""
    m = SUMO_MODELS.get(model)
    return m.tunable_names if m is not None else ()


def vtype_attrs(h: HostType) -> dict[str, object]:
    """The vType attributes of a SUMO-driven block (without id and color), from SUMO_MODELS."""
    try:
        m = SUMO_MODELS[h.car_follow_model]
    except KeyError:
        raise ValueError(f"no vType mapping for SUMO model {h.car_follow_model!r}; "
                         f"known: {', '.join(SUMO_MODELS)}") from None
    bad = [k for k, _ in h.sumo_params if k not in m.tunable_names]
    if bad:
        raise ValueError(f"SUMO model {m.model} takes no attribute {bad[0]!r}; it takes {', '.join(m.tunable_names)}")
    return {"carFollowModel": m.model, **{a.name: a.value(h) for a in m.attrs}, **dict(h.sumo_params)}


def _attrs(**kw) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in kw.items())


def host_type(block_index: int, *, length: float, car_follow_model: str, time_headway: float,
              set_speed: float, a_max: float = 2.45, a_min: float = -4.9, standstill_gap: float = 5.0,
              comfort_decel: float = 1.5, sumo_params: tuple[tuple[str, float], ...] = ()) -> HostType:
    """The vType of block `block_index`: cosim-driven when `car_follow_model` is ""."""
    tid = f"cosim_host{block_index}"
    if not car_follow_model:
        return HostType(tid, length)
    return HostType(tid, length, car_follow_model, time_headway, set_speed, a_max, a_min, standstill_gap,
                    comfort_decel, tuple(sumo_params))


def additional_xml(*, hosts: tuple[HostType, ...], lead_length: float, cutin_length: float,
                   signs: tuple[VSS, ...] = ()) -> str:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<!-- written by cosim for one run -->", "<additional>"]
    for i, h in enumerate(hosts):
        colour = _COLOURS[i % len(_COLOURS)]
        if h.car_follow_model:
            attrs = _attrs(id=h.id, **vtype_attrs(h), color=colour)
        else:
            attrs = _attrs(id=h.id, length=h.length, minGap=HOST_MIN_GAP, maxSpeed=_COSIM_MAX_SPEED, tau=HOST_TAU,
                           color=colour, **_COMMON)
        lines.append(f"    <vType {attrs}/>")
    lines.append(f"    <vType {_attrs(id=LEAD_TYPE, length=lead_length, minGap=HOST_MIN_GAP, maxSpeed=_COSIM_MAX_SPEED, tau=0.1, color='0,0,1', **_COMMON)}/>")
    lines.append(f"    <vType {_attrs(id=CUTIN_TYPE, length=cutin_length, minGap=HOST_MIN_GAP, maxSpeed=_COSIM_MAX_SPEED, tau=0.1, color='1,1,0', **_COMMON)}/>")
    for s in signs:
        lines.append(f"    <variableSpeedSign {_attrs(id=s.id, lanes=' '.join(s.lanes))}>")
        for t, v in s.steps:
            lines.append(f"        <step {_attrs(time=f'{t:.6f}', speed=f'{v:.6f}')}/>")
        lines.append("    </variableSpeedSign>")
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- docs/sumo_models.md


def _table(m: ModelMapping, params_fields: tuple[str, ...]) -> str:
    lines = [f"`controller = \"{m.controller}\"` → `carFollowModel=\"{m.model}\"`. {m.note}", "",
             "| vType attribute | from cosim's | note |", "|---|---|---|"]
    for a in m.attrs:
        lines.append(f"| `{a.name}` | {a.source} | {a.note} |")
    ignored = [f for f in params_fields if f not in m.uses]
    lines += ["", "Ignored `params` (ControllerParams fields the model never sees): "
              + ", ".join(f"`{f}`" for f in ignored) + "."]
    if m.tunables:
        lines += ["", "Settable in the block's `sumo` table (SUMO's attribute names; a value given there "
                      "replaces the one above):", "", "| attribute | SUMO's default | meaning |", "|---|---|---|"]
        lines += [f"| `{name}` | {default:g} | {doc} |" for name, default, doc in m.tunables]
    return "\n".join(lines)


def mapping_md() -> str:
    """The generated block of docs/sumo_models.md: one table per model, the selectable ones first."""
    from ..control.params import ControllerParams  # a frozen dataclass, no simulator

    pf = tuple(f.name for f in fields(ControllerParams))
    out = []
    for m in SUMO_MODELS.values():
        out += [f"### {m.model}", "", _table(m, pf), ""]
    return "\n".join(out).rstrip()
