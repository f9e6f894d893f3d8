"""Physical limits of scenario inputs: the largest (or smallest) value any key of that kind may take.

A value beyond them is an error, not a warning: no road car has it, and a run with it reports
numbers nobody can cite (issue 9: a lead braking at 1000 m/s^2, a radar seeing 10^12 m, a lag of
10^6 s all ran to the end with exit code 0).  Each limit is generous (several times what a
production car reaches), so that a study of an extreme but real car stays possible.
"""

from __future__ import annotations

from typing import Any, Callable

from ..units import G
from .schema import PLAUSIBLE_SPEED

# m/s: every speed a vehicle cosim inserts into SUMO drives at (the lead's speeds, whatever its
# input: lead.speed, profile phases, sinusoid/chirp peaks, pulse/step speeds, trace values; a
# cut-in's speed; a ghost target's) is at most the maxSpeed of cosim's SUMO vehicle types (70 m/s,
# 252 km/h; schema.PLAUSIBLE_SPEED, cosim/sumo/additional.py), faster than any car on a public road.
MAX_VEHICLE_SPEED = PLAUSIBLE_SPEED

# m/s^2: the tyre limit.  A road car brakes (or accelerates) at most at mu * g with the tyre-road
# friction coefficient mu: about 0.8-1.0 on dry asphalt for road tyres, up to about 1.2 for sports
# tyres (Wong, Theory of Ground Vehicles, 4th ed., 2008, Table 1.4; Gillespie, Fundamentals of
# Vehicle Dynamics, 1992, ch. 3).  1.2 g = 11.8 m/s^2; a deceleration of a lead, a controller's
# braking or acceleration limit beyond it is no car's.
MAX_DECEL = 1.2 * G
MAX_ACCEL = 1.2 * G
# m/s^2: an acceleration limit a_max below this cannot even hold the speed up a 1 % grade (g * 0.01 =
# 0.098 m/s^2) nor reach a set speed within minutes; ISO 15622 lets an ACC accelerate up to 2 m/s^2.
MIN_A_MAX = 0.1

# s: a time constant or delay of a car or its driver.  A car's actuator lag is 0.1-0.6 s (Rajamani,
# Vehicle Dynamics and Control, 2012, sec. 5.3; the paper's Eq. 12: 0.5 s); drivers react in about
# 1.25 s (Green 2000) and take over from an automated car within 2-26 s (Eriksson & Stanton, Human
# Factors 59(4), 2017: 1.97-25.75 s).  30 s covers every measured one.
MAX_TIME_CONSTANT = 30.0

# m: an automotive radar's range.  Long-range 77 GHz ACC radars see about 250 m (Bosch LRR4: 250 m;
# Continental ARS540: 300 m; Winner et al., Handbook of Driver Assistance Systems, 2016, ch. 17);
# 500 m is twice the best of them.  A ghost target's range is bounded by it too.
MAX_RADAR_RANGE = 500.0


# m: a ring road's circumference.  Ring studies of stop-and-go waves use 230 m (Sugiyama et al., New
# J. Phys. 10, 2008) to a few km (Stern et al. 2018: 260 m); cosim builds it with 0.5 shape points per
# metre (cosim.road.ring), 50 000 at 100 km, where a ring of 1e308 m took 12 GB before it was stopped.
MAX_RING_CIRCUMFERENCE = 100_000.0


# m/s^2: a scripted ramp of the lead (a profile phase's or a step's accel).  Above the tyre limit it
# is no car's motion but a deliberate step (the docs' "e.g. 100 is a step"); 1e6 m/s^2 reaches any
# speed within 0.1 ms, far inside a step, and keeps accel * t finite (1e308 overflowed to inf).
MAX_RAMP = 1e6


def within(lo: float, hi: float, unit: str, why: str, *, lo_open: bool = True) -> Callable[[Any], str | None]:
    """A Key check: lo < x <= hi (lo <= x <= hi when not lo_open), with the limit's reason."""
    def check(x) -> str | None:
        ok = (x > lo if lo_open else x >= lo) and x <= hi
        return None if ok else f"must be {'>' if lo_open else '>='} {lo:g} and <= {hi:g} {unit} ({why})"
    return check


TYRE_LIMIT = "the tyre limit, 1.2 g"
RADAR = "a long-range automotive radar sees about 250 m"
TIME = "no car's or driver's lag is that long"
RAMP = "1e6 m/s^2 is already a step within 0.1 ms"
