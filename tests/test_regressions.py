"""Fixed regression tests: every counter-example a random search found, replayed exactly.

Each case is written out literally (no randomness), with where it was found.  A case
that shows a defect not fixed yet is marked ``xfail(strict=True)``: it must fail now,
and the day the fix lands it passes, the strict marker turns that into a failure, and
the marker is removed so the case guards the fix from then on.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim.control.lower import DrivelineLLC
from cosim.harness import run_string
from cosim.profiles import Phase, Piecewise
from cosim.vehicle.driveline import DrivelinePlant
from cosim.vehicle.params import paper_car, without_engine_lag

A_MIN, A_MAX = -4.9, 2.45  # m/s^2, paper Sec. 3.1 (ControllerParams defaults)
# m/s^2: tolerance on the *achieved* mean acceleration (v(t+dt) - v(t))/dt of the driveline
# plant against a limit or a_des: 0.8 % of a_max.  The LLC inverts a nonlinear model once
# per 0.1 s step, so an exact match is not expected; 0.02 covers the measured in-gear error
# (< 1e-5 m/s^2) and the gear-shift steps with margin, but not a 0.12 m/s^2 overshoot.
A_TOL = 0.02

LOCKUP_FIX = ("lower controller does not hold a_max through converter lock-up; "
              "fixed on the kernels branch")


# ----------------------------------------------------------------------------- issue 9
# Found by tests/test_controller.py::test_limits_hold_for_random_lead_profiles (random
# Hypothesis draw on a fresh clone, issue 9 "A limit broken, found by a random test"):
# the lead stands still for 2 s while the hosts launch behind it (the 5 m/s phase at
# 4.5 m/s^2 starts at t = 0, then the lead ramps down to 0 from t = 2 s); v_set = 6 m/s.
LOCKUP_LEAD = Piecewise(0.0, (Phase(0.0, 0.0, 1.0), Phase(0.0, 5.0, 4.5), Phase(2.0, 0.0, 1.0)))


def test_issue9_lockup_launch_holds_a_max():
    df = run_string(lead=LOCKUP_LEAD, duration=50.0, plant="driveline", v_set=6.0, n_hosts=2)
    h = df[df.role == "host"]
    worst = h.loc[h.a.idxmax()]
    print(f"\nmax achieved a = {worst.a:.4f} m/s^2 at t = {worst.t:.1f} s ({worst.vehicle}), "
          f"a_des = {worst.a_des:.4f}")
    # measured before the fix: 2.5721 m/s^2 at t = 1.3 s (host0, a_des = 2.4377), the step in
    # which the torque converter locks up
    assert h.a.max() <= A_MAX + A_TOL
    assert h.a.min() >= A_MIN - A_TOL


def test_issue9_llc_tracks_a_des_across_lockup():
    """The root cause, isolated: one 0.1 s step of the LLC + plant that starts with the
    converter slipping and ends with it locked (1st gear, lock-up at idle 800 rpm, i.e.
    v = 1.696 m/s for the paper car).  State taken from the harness at t = 1.3 s.
    Instant engine torque: the premise is the LLC's static one-step inversion."""
    car = without_engine_lag(paper_car())
    v0, a_des, dt = 1.631812, 2.437694, 0.1  # m/s, m/s^2, s
    plant = DrivelinePlant(car, [v0], dt=0.01)
    plant.gear[:] = 0
    v_lock = car.engine.idle_speed * car.gearbox.R[0] * car.wheel_radius
    assert v0 < v_lock < v0 + a_des * dt  # premise: this step crosses lock-up
    llc = DrivelineLLC(car, 1)
    th, br = llc.command(np.array([a_des]), np.ones(1, bool), plant, np.zeros(1), dt)
    plant.advance(th, br, np.zeros(1), dt)
    a = (plant.v[0] - v0) / dt
    print(f"\nthrottle {th[0]:.4f}: achieved {a:.4f} m/s^2 against a_des {a_des:.4f}")
    # measured before the fix: throttle 0.6242, achieved 2.5721 m/s^2 (+0.134); the throttle
    # that gives a_des over the step is 0.5968 (bisection on the plant).  The fix holds the
    # smaller of the slipping and the locked inversions' throttles: never above a_des, and at
    # most 17 % below it in this one step (docs/model.md, Sec. 7)
    assert a <= a_des + A_TOL
    assert a >= 0.83 * a_des


# ----------------------------------------------------------------------------- Flat law
# Fixed on the laws branch: in Flat the floor is -flat_emergency_decel whenever the gap law or
# the Brake law's kinematic term asks for more than flat_decel (before: only once gap < d_min).
def test_flat_tyre_behind_a_braking_leader_does_not_collide():
    """Found while writing tests/test_control_terms.py (tests branch): a host with a flat tyre
    (t = 10 s) trails a leader at 60 km/h at d_des; at t = 12 s the leader brakes to a stop
    at 2.5 m/s^2, an ordinary braking well inside the 4.9 m/s^2 that d_min assumes.  Matching
    it needs 2.5 m/s^2; the Flat law allowed 1.5 m/s^2 until gap < d_min (d_min shrinks
    with the speed), and then 3 m/s^2 was not enough to recover.  Measured before the fix:
    collision, gap -2.7 m on the lag plant.  After it, on both plants, the host stops behind
    the leader and never brakes harder than flat_emergency_decel."""
    from cosim.control.params import ControllerParams
    from cosim.events import HostEvent

    p = ControllerParams()
    lead = Piecewise(16.7, (Phase(12.0, 0.0, 2.5),))
    for plant in ("lag", "driveline"):
        df = run_string(lead=lead, duration=40.0, v0=16.7, v_set=16.7, plant=plant,
                        events=(HostEvent(10.0, "flat", True),))
        h = df[df.role == "host"]
        print(f"\n{plant}: min gap {h.gap.min():.3f} m, min a_des {h.a_des.min():.3f} m/s^2")
        assert (h.state[h.t >= 10.0] == "Flat").all()
        assert (h.gap > 0).all(), (plant, h.gap.min())
        assert h.a_des.min() >= -p.flat_emergency_decel - 1e-12
        assert h.v.iloc[-1] < 0.05  # stopped


# ----------------------------------------------------------------------------- d_min and actuator lag
# Fixed on the laws branch: d_min counts the plant's actuator lag with the reaction time
# (ControllerParams.actuator_lag, set from the lag plant's tau where cosim.hosts builds the
# group), so the fuzz's initial gap (>= d_min at engagement) leaves room on the lag plant.
def test_brake_from_d_min_on_the_lag_plant_does_not_collide():
    """Found by `python -m cosim.fuzz --examples 3000 --seed 5`: a host at 30 m/s behind a car
    standing still, lag plant (tau = 0.5 s), set speed 5 m/s, starting d_min plus the 18 m it
    coasts through OFF and Standby (0.6 s) behind it.  With d_min = 2 + 0.3 v + v^2/(2 4.9)
    = 102.8 m (gap0 121 m) it braked at a_min = -4.9 m/s^2 but the 0.5 s lag of the plant cost
    about v * tau that d_min did not hold: collision at t = 6.4 s, gap -0.201 m.  With the lag
    in d_min (2 + 0.8 v + v^2/(2 4.9) = 117.8 m, gap0 135.8 m) it stops short of the car."""
    from cosim import fuzz
    from cosim.control.edacc import EDACC
    from cosim.control.params import ControllerParams

    p, v0, coast = ControllerParams(), 30.0, 30.0 * 0.6
    lag_dmin = fuzz.d_min(v0, 0.0, p, lag=0.5)
    # the controller's own d_min on the lag plant is this one (cosim.hosts passes tau to d_min)
    _, dm, _ = EDACC(p.for_plant(0.5), 1).distances(np.array([v0]), np.array([0.0]))
    assert dm[0] == pytest.approx(lag_dmin, abs=1e-9) and lag_dmin == pytest.approx(117.837, abs=1e-3)
    assert fuzz.d_min(v0, 0.0, p) + coast == pytest.approx(120.8, abs=0.1)  # the old case's 121 m
    df = run_string(lead=Piecewise(0.0, ()), duration=15.0, v0=v0, v_set=5.0, plant="lag",
                    gap0=lag_dmin + coast)
    h = df[df.role == "host"]
    print(f"\nmin gap {h.gap.min():.3f} m; logged d_min at t = 0.6 s: {h.d_min.iloc[6]:.3f} m")
    assert (h.gap.dropna() > 0).all(), h.gap.min()
    assert h.d_min.dropna().iloc[0] == pytest.approx(2.0 + 0.8 * h.v.iloc[0] + h.v.iloc[0] ** 2 / 9.8, abs=1e-6)


def test_the_original_d_min_lag_case_does_not_collide_either():
    """The fuzz's case literally (gap0 121 m, just above the new d_min of 117.8 m at t = 0): with
    the lag in d_min the host is in Brake from t = 0.2 s (gap below d_min while the lag holds its
    speed up) to 5.9 s, then in Trail.  Measured min gap 5.22 m (before the fix: -0.201 m at
    t = 6.4 s)."""
    df = run_string(lead=Piecewise(0.0, ()), duration=15.0, v0=30.0, v_set=5.0, plant="lag", gap0=121.0)
    h = df[df.role == "host"]
    assert (h.gap.dropna() > 0).all(), h.gap.min()


# ----------------------------------------------------------------------------- d_min with a flat tyre
# Fixed on the safety branch (issue 9): where even the leader's present motion needs more than
# flat_emergency_decel, counting the host's delay (reaction time + actuator lag), the Flat law
# brakes as hard as that needs, up to a_min (cosim.control.edacc.flat_emergency; docs/controller.md, Flat).
def test_flat_host_behind_a_stopped_car_beyond_d_min_does_not_collide():
    """Found by `python -m cosim.fuzz --examples 10000 --seed 1` after 344 examples: the tyre goes
    flat at t = 0, the host at 19 m/s is 66 m behind a car standing still, lag plant, set speed
    5 m/s.  d_min = 54 m, but stopping at 3 m/s^2 through the 0.5 s lag (and the 0.3 s reaction
    time) takes 19 * 0.8 + 19^2 / 6 = 75.4 m: no law capped at 3 m/s^2 avoids this car.
    Measured before the fix: collision at t = 5.2 s (gap -0.515 m, -4.96 m at the end), a_des
    -3.0 m/s^2 from t = 0.3 s.  After it: the need 361 / (2 (64.1 - 1 - 15.2)) = 3.77 m/s^2 at
    t = 0.1 s, rising to 4.37 while the lag builds up; stopped 7.55 m short of the car."""
    from cosim.control.params import ControllerParams
    from cosim.events import HostEvent

    p = ControllerParams()
    df = run_string(lead=Piecewise(0.0, ()), duration=25.0, v0=19.0, v_set=5.0, plant="lag", gap0=66.0,
                    events=(HostEvent(0.0, "flat", True, host=0),))
    h = df[df.role == "host"]
    print(f"\nmin gap {h.gap.min():.3f} m, min a_des {h.a_des.min():.3f} m/s^2")
    assert (h.gap.dropna() > 0).all(), h.gap.min()
    assert set(h.state) == {"Standby", "Flat"}  # never Brake: the Flat law did it
    assert h.a_des.min() < -p.flat_emergency_decel  # premise: 3 m/s^2 was not enough
    assert h.a_des.min() >= p.a_min - 1e-12
    assert h.v.iloc[-1] < 0.05  # stopped


# ----------------------------------------------------------------------------- a string on the lag plant
# Fixed on the safety branch (issue 9): the Brake law's kinematic term counts the host's delay
# (reaction time + actuator lag) as d_min does, so that below d_min - floor/2 it brakes fully
# (cosim.control.edacc.stopping_decel; docs/controller.md, Brake).
def test_lag_string_behind_a_stopping_lead_does_not_collide():
    """Found by `python -m cosim.fuzz --examples 10000 --seed 1` after 7542 examples: 3 hosts on
    the lag plant accelerate (set speed 30 m/s) towards a lead that stops again.  Each host is
    still accelerating when its leader, braking at 4.9 m/s^2, brings its gap below d_min: the
    default jerk limit (2.5 m/s^3) lowers Trail's a_des from +2.45 by 0.25 m/s^2 per step, so host2
    entered Brake at t = 11.1 s with a_des +0.99 and the lag plant at +1.85 m/s^2, 3.3 m inside
    d_min.  d_min's lag margin (v tau) holds for braking that starts from a <= 0; the Brake law's
    kinematic term, which ignored the delay, then asked only 3.26 m/s^2 (the full 4.9 only 0.6 s
    later).  Measured before the fix: host2 0.16 m into host1 (t = 17.3-17.6 s); host1 stopped
    1.90 m behind host0, inside the 2 m floor.  After it, each host brakes at 4.9 m/s^2 from its
    first step in Brake: min gaps 5.05 (host0), 3.80 (host1), 4.53 m (host2)."""
    lead = Piecewise(4.0, (Phase(0.0, 0.0, 1.0), Phase(0.0, 13.0, 3.0), Phase(3.0, 0.0, 1.0), Phase(3.5, 0.0, 2.0)))
    df = run_string(lead=lead, duration=25.0, n_hosts=3, plant="lag", v0=4.0, v_set=30.0, gap0=65.0)
    h = df[df.role == "host"]
    print("\nmin gaps: " + ", ".join(f"{v} {d.gap.min():.3f} m" for v, d in h.groupby("vehicle")))
    assert (h.gap.dropna() > 0).all(), h.gap.min()
    # the standstill floor is kept, not only contact avoided (before: host1 1.90 m, host2 -0.16 m)
    assert h.gap.min() >= 2.0, h.gap.min()


# ----------------------------------------------------------------------------- a flat tyre at a_min
# Fixed on the flat branch (known defect `flat-llc-a_min` until then): the driveline LLC inverts
# the model with the tyre the tyre-pressure sensor reports, and the brake's lag where the brake
# is released (cosim/control/lower.py; docs/controller.md, Flat).
def test_flat_emergency_on_the_driveline_holds_a_min():
    """Found by `python -m cosim.fuzz --examples 10000 --seed 2` after 9722 examples (safety branch,
    after the Flat emergency): the tyre goes flat at t = 0, the host at 11 m/s is 6 m behind a lead
    at 11 m/s that brakes to a stop at 4 m/s^2, driveline, set speed 5 m/s.  Before the Flat
    emergency the host collided (a_des capped at -3, achieved -3.15 m/s^2, gap -0.053 m); with it
    the host stops 0.74 m behind the lead, but a_des = a_min = -4.9 m/s^2 gave an achieved
    -5.07 m/s^2 (t = 2.5-2.7 s): the LLC's inversion used the nominal tyre (the flat one rolls with
    1.75 C_r and a 2 % smaller radius, i.e. 2 % more brake force per N*m).  With the flat tyre in the
    inversion it was -4.921 m/s^2 (t = 2.7 s, still beyond a_min - A_TOL): the converter unlocks near
    3 m/s, the engine's inertia leaves the car, the brake command falls by 57 N*m, and the brake
    torque, lagging 0.1 s behind, stayed above it.  With the release of the lag inverted too:
    -4.859 m/s^2 at the worst (the unlock step, the LLC's mid-step model), -4.534 against a_des
    -4.535 in the step after."""
    lead = Piecewise(11.0, (Phase(0.0, 0.0, 1.0), Phase(0.0, 0.0, 4.0), Phase(3.0, 0.0, 1.0), Phase(3.0, 0.0, 1.0)))
    from cosim.events import HostEvent

    df = run_string(lead=lead, duration=25.0, n_hosts=1, plant="driveline", v0=11.0, v_set=5.0, gap0=6.0,
                    events=(HostEvent(0.0, "flat", True, host=0),))
    h = df[df.role == "host"].reset_index(drop=True)
    assert (h.gap.dropna() > 0).all(), h.gap.min()  # holds since the Flat emergency
    engaged = h.state.isin(["Flat"]) & (h.index < len(h) - 1)
    print(f"\nmin achieved a {h.a[engaged].min():.4f} m/s^2")
    assert h.a[engaged].min() >= A_MIN - A_TOL
    # and never brakes harder than asked by more than the tolerance, in any Flat step
    assert (h.a[engaged] >= h.a_des[engaged] - A_TOL).all(), (h.a - h.a_des)[engaged].min()


@pytest.mark.parametrize("flat", [True, False])
@pytest.mark.parametrize("v0", [11.0, 20.0, 30.0])
def test_llc_holds_a_min_down_to_standstill(v0, flat):
    """The LLC alone (no upper controller, so that no law change can hide it): a_des = a_min held
    from v0 down to 0.5 m/s, one 0.1 s step after the other, paper car with its engine lag.  After
    the brake has built up (5 steps), every step's achieved (v(t+dt) - v(t))/dt is within 0.005 m/s^2
    of a_min (measured: at most 4e-4 beyond it).  Measured before the flat branch: -5.162 (flat tyre,
    from 11 m/s, at 2.85 m/s), -5.095 (flat, from 20 and 30 m/s), and -4.931 m/s^2 with the nominal
    tyre from 11 m/s (at 3.15 m/s: the converter unlocks, the command falls, the lagging brake
    torque stays above it)."""
    car = paper_car()
    plant = DrivelinePlant(car, [v0], dt=0.01)
    plant.flat[:] = flat
    llc = DrivelineLLC(car, 1)
    worst, k = 0.0, 0
    while plant.v[0] > 0.5:
        v = plant.v[0]
        th, br = llc.command(np.array([A_MIN]), np.ones(1, bool), plant, np.zeros(1), 0.1)
        assert th[0] == 0.0
        plant.advance(th, br, np.zeros(1), 0.1)
        k += 1
        if k > 5:
            worst = min(worst, (plant.v[0] - v) / 0.1)
    print(f"\nworst achieved {worst:.4f} m/s^2")
    assert k > 10 and worst <= A_MIN + 0.01  # premise: it did brake at a_min
    assert worst >= A_MIN - 0.005


# ----------------------------------------------------------------------------- a flat tyre behind a hard-braking leader
# Fixed on the flat branch (known defect `flat-hard-leader` until then): the Flat emergency reads
# the leader's measured motion, its speed and its deceleration (the Brake law's following_decel),
# not its present speed alone (docs/controller.md, Flat).
@pytest.mark.parametrize("plant, min_gap", [("driveline", 1.94), ("lag", 6.19)])
def test_flat_tyre_behind_a_leader_braking_at_4_does_not_collide(plant, min_gap):
    """Found by `python -m cosim.fuzz --examples 10000 --seed 2` after 9957 examples (flat-llc-a_min
    labelled): the leader (18 m/s, 60 m ahead) brakes to a stop at 4 m/s^2 from t = 3 s; the host,
    overtaking it in Trail at 21.6 m/s, enters Brake at t = 4.9 s (a_des = a_min) and its tyre goes
    flat at t = 5 s; driveline.  The Flat emergency asked for more than 3 m/s^2 only where the
    leader's *present* speed needed it (matching_decel): the law fell from Brake's -4.9 to -3.0 for
    1.1 s while the leader went on braking, then rose to a_min too late.  Measured before: gap
    -0.084 m at t = 9.6 s when found, -0.79 m on the code the flat branch started from, -2.84 m with
    the LLC's flat-tyre fix alone (which no longer brakes harder than asked); -0.055 m on the lag
    plant.  Now the
    emergency uses the Brake law's kinematic term with the leader's measured deceleration (at
    b_l = 0 it is matching_decel exactly): a_des -4.78 m/s^2 from the flat on, and the host stops
    1.94 m (driveline) / 6.19 m (lag) behind the leader, keeping the law's half floor (1 m)."""
    from cosim.events import HostEvent

    lead = Piecewise(18.0, (Phase(3.0, 0.0, 1.0), Phase(3.0, 0.0, 1.0), Phase(3.0, 0.0, 1.0), Phase(3.0, 0.0, 4.0)))
    df = run_string(lead=lead, duration=25.0, n_hosts=1, plant=plant, v0=18.0, v_set=24.0, gap0=60.0,
                    events=(HostEvent(5.0, "flat", True, host=0),))
    h = df[df.role == "host"]
    print(f"\nmin gap {h.gap.min():.3f} m, min a_des in Flat {h.a_des[h.state == 'Flat'].min():.3f}")
    assert (h.state[h.t >= 5.05] == "Flat").all()  # premise: the flat tyre's law acts to the end
    assert h.gap.min() >= 1.0, h.gap.min()
    assert h.gap.min() == pytest.approx(min_gap, abs=0.05)
