"""SUMO additional files that cosim writes for a run: vehicle types and variable speed signs.

Pure string generation (no libsumo).  Every run writes its own `cosim.add.xml` next to
its partial results, so what SUMO was given can be read afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

HOST_TYPE = "cosim_host"
SUMO_ACC_TYPE = "cosim_sumo_acc"
LEAD_TYPE = "cosim_lead"
CUTIN_TYPE = "cosim_cutin"
HOST_MIN_GAP = 2.5  # m, SUMO's default minGap; getLeader's gap excludes it and the bridge adds it back


@dataclass(frozen=True)
class VSS:
    """A variable speed sign: lanes and (absolute SUMO time, speed m/s or -1) steps."""

    id: str
    lanes: tuple[str, ...]
    steps: tuple[tuple[float, float], ...]


def _attrs(**kw) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in kw.items())


def additional_xml(*, host_length: float, lead_length: float, cutin_length: float, time_headway: float,
                   set_speed: float, backstop: bool, signs: tuple[VSS, ...] = ()) -> str:
    # Hosts and scripted actors are commanded with speedMode 0 (hosts 65 as a backstop).  Their
    # Krauss tau = 0.1 s keeps SUMO's safe-speed backstop from clipping ACC commands at normal gaps
    # (shared/notes/libsumo.md) and lets SUMO insert them at ACC gaps (its insertion check uses
    # the vType's car-following model).
    common = dict(sigma=0, speedFactor=1, speedDev=0, accel=2.45, decel=4.9, emergencyDecel=9.0)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<!-- written by cosim for one run -->", "<additional>"]
    lines.append(f"    <vType {_attrs(id=HOST_TYPE, length=host_length, minGap=HOST_MIN_GAP, maxSpeed=70, tau=0.1, color='1,0,0', **common)}/>")
    # SUMO's own ACC (carFollowModel ACC): desired time gap = tau; it tracks maxSpeed (= set speed)
    # and the lane limit.  Gains are SUMO's defaults.
    lines.append(f"    <vType {_attrs(id=SUMO_ACC_TYPE, carFollowModel='ACC', length=host_length, minGap=HOST_MIN_GAP, maxSpeed=set_speed, tau=time_headway, color='1,0.5,0', **common)}/>")
    lines.append(f"    <vType {_attrs(id=LEAD_TYPE, length=lead_length, minGap=HOST_MIN_GAP, maxSpeed=70, tau=0.1, color='0,0,1', **common)}/>")
    lines.append(f"    <vType {_attrs(id=CUTIN_TYPE, length=cutin_length, minGap=HOST_MIN_GAP, maxSpeed=70, tau=0.1, color='1,1,0', **common)}/>")
    for s in signs:
        lines.append(f"    <variableSpeedSign {_attrs(id=s.id, lanes=' '.join(s.lanes))}>")
        for t, v in s.steps:
            lines.append(f"        <step {_attrs(time=f'{t:.6f}', speed=f'{v:.6f}')}/>")
        lines.append("    </variableSpeedSign>")
    lines.append("</additional>")
    return "\n".join(lines) + "\n"
