"""The ring road's human drivers: SUMO's car-following models for them and their vType attributes (data).

A ring scenario's human cars (docs/ring.md) drive with `ring.model`, one of HUMAN_MODELS, each
attribute at its default here unless `ring.params` sets it (the scenario checks the bounds).
cosim.road.ring_traffic writes their vTypes and places them; the scenario reads the names,
defaults and bounds from here (a module of data alone).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class HumanAttr:
    """One vType attribute of a human model: default, unit, bounds and its source."""

    name: str  # SUMO's vType attribute
    default: float
    unit: str
    doc: str
    lo: float = 0.0  # smallest allowed value
    lo_open: bool = True  # the value must be > lo (else >= lo)
    hi: float = float("inf")


# Treiber & Kesting, "Traffic Flow Dynamics" (Springer 2013), Sec. 11.3: the IDM's typical
# parameters (Table 11.2; the city column for v0).  The same a, b, T, s0 and delta drive the
# 22 human cars of FLOW's Sugiyama ring example (Wu et al. 2017, flow/examples/sugiyama.py,
# v0 = 30 m/s).  On a 230 m ring with 22 cars of 4.3 m they are string unstable: a
# stop-and-go wave grows from metre-sized offsets in about 200 s and then travels backwards
# round the ring for good (measured with SUMO 1.28, docs/ring.md).  SUMO's default IDM
# (a = 2.6, b = 4.5 m/s^2) and Krauss do not form a wave on this ring.
_IDM = (
    HumanAttr("accel", 1.0, "m/s^2", "IDM's maximum acceleration a (Treiber & Kesting 2013, Table 11.2)"),
    HumanAttr("decel", 1.5, "m/s^2", "IDM's comfortable deceleration b (Treiber & Kesting 2013, Table 11.2)"),
    HumanAttr("tau", 1.0, "s", "IDM's desired time gap T (Treiber & Kesting 2013, Table 11.2)"),
    HumanAttr("minGap", 2.0, "m", "IDM's jam distance s0 (Treiber & Kesting 2013, Table 11.2)"),
    HumanAttr("delta", 4.0, "-", "IDM's acceleration exponent (Treiber & Kesting 2013)"),
    HumanAttr("maxSpeed", 15.0, "m/s", "IDM's desired speed v0: 54 km/h, the city value of Table 11.2 (the ring's "
                                       "waves stay below 9 m/s, so v0 hardly matters: 30 m/s gives the same std)"),
    HumanAttr("emergencyDecel", 9.0, "m/s^2", "SUMO's hard braking limit (its passenger-car default)"),
)
# SUMO's Krauss with its passenger-car defaults (sumo.dlr.de/docs/Definition_of_Vehicles...);
# sigma is its driver imperfection.  On the 230 m ring it forms no wave (docs/ring.md).
_KRAUSS = (
    HumanAttr("accel", 2.6, "m/s^2", "SUMO's default"),
    HumanAttr("decel", 4.5, "m/s^2", "SUMO's default"),
    HumanAttr("tau", 1.0, "s", "SUMO's default reaction time / desired headway"),
    HumanAttr("minGap", 2.5, "m", "SUMO's default"),
    HumanAttr("sigma", 0.5, "-", "SUMO's default driver imperfection (0..1)", lo=0.0, lo_open=False, hi=1.0),
    HumanAttr("maxSpeed", 15.0, "m/s", "54 km/h"),
    HumanAttr("emergencyDecel", 9.0, "m/s^2", "SUMO's default"),
)
HUMAN_MODELS: dict[str, tuple[HumanAttr, ...]] = {"IDM": _IDM, "Krauss": _KRAUSS}
HUMAN_LENGTH = 4.3  # m, the paper-car's length (cosim.vehicle.params), so that a host replaces a like car


__all__ = ["HUMAN_LENGTH", "HUMAN_MODELS", "HumanAttr"]
