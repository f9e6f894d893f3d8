"""The EDACC's plausibility checks (cosim.control.plausibility), the latch until SET, and the takeover.

* property (hypothesis, derandomised): a stuck radar is never missed beyond its stated detection
  time -- check_stuck_time after the freeze for the noisy nominal radar, and the step where the
  host has moved check_stuck_motion relative to the frozen reading for a noise-free one;
* property: on random, physically consistent kinematics (no fault) the checks never fire, with the
  nominal radar (latency, tracker, noise);
* each fault model the checks are meant to catch is caught (ghost, dropouts, a non-legal limit, an
  unannounced limit jump when that check is on), and a cut-in (a new object) is not a range jump;
* the latch: Fault holds after the sensor recovers and clears only when SET goes 0 -> 1;
* closed loop (harness): the EDACC drops to Standby at the detection and is Active again only after SET;
* the takeover: the driver takes over exactly one reaction time after the drop and lets go when
  the controller is engaged again.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from cosim.control.edacc import Measurements
from cosim.control.params import ControllerParams
from cosim.control.plausibility import CHECKS, Plausibility, legal_limit
from cosim.events import HostEvent
from cosim.harness import run_string
from cosim.profiles import Phase, Piecewise
from cosim.sensing import Snapshot, measurements
from cosim.sensors import FaultSpec, RadarParams, SensorSuite
from cosim.takeover import Takeover, TakeoverParams

DT = 0.1  # s
KMH = 1 / 3.6
PROPS = settings(max_examples=40, deadline=None, derandomize=True, database=None)
NOISY = ControllerParams(check_stuck_time=1.0)  # what scenarios with the nominal radar use
QUIET = ControllerParams()  # noise-free radar: the stuck-time check is off


def snapshot(t, gap, vl, v, *, v_limit=np.inf, next_limit=np.inf, leader="lead", set_=True):
    n = 1
    f = lambda x: np.full(n, float(x))  # noqa: E731
    z = np.zeros(n, bool)
    return Snapshot(t=t, v=f(v), gap=f(gap), leader=np.full(n, leader, dtype=object), v_leader=f(vl),
                    v_limit=f(v_limit), next_limit=f(next_limit), next_limit_dist=f(100.0), grade=f(0.0), flat=z,
                    set=np.full(n, set_), fault=z, x=f(0.0), edge=np.full(n, "e", dtype=object),
                    lane=np.zeros(n, np.int64))


def kinematics(a_lead, a_host, v0, gap0):
    """Leader and host speeds and the gap from piecewise-constant accelerations (ballistic, exact)."""
    vl = np.maximum(v0 + np.concatenate([[0.0], np.cumsum(a_lead) * DT]), 0.0)
    vh = np.maximum(v0 + np.concatenate([[0.0], np.cumsum(a_host) * DT]), 0.0)
    gap = gap0 + np.concatenate([[0.0], np.cumsum(0.5 * ((vl[1:] + vl[:-1]) - (vh[1:] + vh[:-1])) * DT)])
    return vl, vh, gap


def detect(params, suite, vl, vh, gap, **kw):
    """Step time of the first failed check (NaN: none) and which checks failed."""
    p = Plausibility(params, 1)
    for k in range(len(gap)):
        m = measurements(suite.read(snapshot(k * DT, gap[k], vl[k], vh[k], **kw)), slice(0, 1), np.array([30.0]))
        out = p.apply(m, DT)
        if out.fault[0]:
            return k * DT, {c for c, f in zip(CHECKS, p.failed[:, 0]) if f}
    return np.nan, set()


accels = st.lists(st.floats(-3.0, 2.0), min_size=1, max_size=6)


def profile(pieces, steps):
    """A piecewise-constant acceleration sequence of `steps` steps from a few pieces."""
    reps = int(np.ceil(steps / len(pieces)))
    return np.repeat(np.array(pieces), reps)[:steps]


# ---------------------------------------------------------------------------- stuck: never missed
@PROPS
@given(a_lead=accels, a_host=accels, v0=st.floats(8.0, 30.0), gap0=st.floats(20.0, 80.0),
       t_stuck=st.floats(1.0, 8.0), seed=st.integers(0, 2**31 - 1))
def test_stuck_noisy_radar_is_detected_within_check_stuck_time(a_lead, a_host, v0, gap0, t_stuck, seed):
    steps = 200
    vl, vh, gap = kinematics(profile(a_lead, steps), profile(a_host, steps), v0, gap0)
    t_stuck = round(t_stuck, 1)
    k_end = int(round((t_stuck + NOISY.check_stuck_time) / DT)) + 1
    assume((gap[:k_end + 1] > 1.0).all() and (vh[:k_end + 1] > 1.5).all())
    suite = SensorSuite.from_seed(1, DT, seed, RadarParams(), (FaultSpec("stuck", at=t_stuck),))
    t, failed = detect(NOISY, suite, vl[:k_end + 1], vh[:k_end + 1], gap[:k_end + 1])
    assert t <= t_stuck + NOISY.check_stuck_time + 1e-9, (t, failed)
    assert t >= t_stuck - 1e-9  # not before the fault


@PROPS
@given(a_host=accels, v0=st.floats(8.0, 30.0), gap0=st.floats(30.0, 80.0), t_stuck=st.floats(1.0, 5.0))
def test_stuck_quiet_radar_is_detected_once_the_host_moved_check_stuck_motion(a_host, v0, gap0, t_stuck):
    """Noise-free radar: detected no later than the step at which the integral of
    |v_leader(frozen) - v| since the freeze exceeds check_stuck_motion (plus one step)."""
    steps = 200
    vl, vh, gap = kinematics(np.zeros(steps), profile(a_host, steps), v0, gap0)
    t_stuck = round(t_stuck, 1)
    k0 = int(round(t_stuck / DT))
    moved = np.cumsum(np.abs(vl[k0] - vh[k0 + 1:]) * DT)
    over = np.flatnonzero(moved > QUIET.check_stuck_motion)
    assume(over.size > 0)
    k_due = k0 + 1 + over[0] + 1
    assume((gap[:k_due + 1] > 1.0).all())
    suite = SensorSuite(1, DT, RadarParams.ideal(), (FaultSpec("stuck", at=t_stuck),))
    t, failed = detect(QUIET, suite, vl[:k_due + 1], vh[:k_due + 1], gap[:k_due + 1])
    assert not np.isnan(t) and t <= k_due * DT + 1e-9, (t, k_due * DT)


@PROPS
@given(a_lead=accels, a_host=accels, v0=st.floats(0.0, 35.0), gap0=st.floats(5.0, 120.0),
       seed=st.integers(0, 2**31 - 1))
def test_no_fault_no_alarm_with_the_nominal_radar(a_lead, a_host, v0, gap0, seed):
    steps = 300
    vl, vh, gap = kinematics(profile(a_lead, steps), profile(a_host, steps), v0, gap0)
    assume((gap > 1.0).all() and (gap < 140).all())
    suite = SensorSuite.from_seed(1, DT, seed, RadarParams())
    t, failed = detect(NOISY, suite, vl, vh, gap, v_limit=80 * KMH)
    assert np.isnan(t), failed


def test_standstill_behind_a_stopped_car_is_no_stuck_radar():
    """A noise-free radar at standstill repeats its readings exactly; nothing moved, so no Fault."""
    n = 100
    t, _ = detect(QUIET, SensorSuite(1, DT, RadarParams.ideal()), np.zeros(n), np.zeros(n), np.full(n, 5.0))
    assert np.isnan(t)


# ---------------------------------------------------------------------------- the other faults
def steady(n=120, v=20.0, gap=40.0):
    return np.full(n, v), np.full(n, v), np.full(n, gap)


def test_ghost_is_caught_within_half_a_second():
    vl, vh, gap = steady()
    suite = SensorSuite.from_seed(1, DT, 1, RadarParams(), (FaultSpec("ghost", at=5.0, distance=15.0),))
    t, failed = detect(NOISY, suite, vl, vh, gap)
    assert 5.0 <= t <= 5.5 and failed & {"range_jump", "rate_drift"}


def test_a_cut_in_is_a_new_object_not_a_range_jump():
    vl, vh, gap = steady()
    gap[50:] = 15.0  # a car cuts in 15 m ahead, at the host's speed
    p = Plausibility(NOISY, 1)
    suite = SensorSuite.from_seed(1, DT, 2, RadarParams())
    for k in range(len(gap)):
        s = suite.read(snapshot(k * DT, gap[k], vl[k], vh[k], leader="lead" if k < 50 else "cut_in0"))
        assert not p.apply(measurements(s, slice(0, 1), np.array([30.0])), DT).fault[0], k


def test_flickering_radar_is_caught_a_single_loss_is_not():
    vl, vh, gap = steady(200)
    suite = SensorSuite.from_seed(1, DT, 3, RadarParams(), (FaultSpec("dropout", at=5.0, probability=0.5),))
    t, failed = detect(NOISY, suite, vl, vh, gap)
    assert 5.0 <= t <= 7.0 and "dropouts" in failed
    suite = SensorSuite.from_seed(1, DT, 3, RadarParams(), (FaultSpec("dropout", at=5.0, duration=3.0),))
    t, _ = detect(NOISY, suite, vl, vh, gap)  # one blackout is one loss (like a cut-out): not detectable
    assert np.isnan(t)


def test_limit_not_legal_is_caught_at_once_legal_ones_pass():
    assert legal_limit(np.array([np.inf, 50 * KMH, 13.89, 130 * KMH, 55 * 0.44704])).all()
    assert not legal_limit(np.array([73 * KMH, 250 * KMH, 0.0])).any()
    # the default, loose check: any limit of 5-150 km/h, and SUMO's 160 km/h of an OSM motorway without a limit
    assert legal_limit(np.array([np.inf, 18 * KMH, 73 * KMH, 150 * KMH, 160 * KMH]), strict=False).all()
    assert legal_limit(np.array([160 * KMH])).all() and not legal_limit(np.array([155 * KMH, 170 * KMH])).any()
    assert not legal_limit(np.array([161 * KMH]), strict=False).any()
    assert not legal_limit(np.array([250 * KMH, 0.0, 2 * KMH]), strict=False).any()
    strict = dataclasses.replace(NOISY, check_limit_legal=True)
    vl, vh, gap = steady()
    odd = (FaultSpec("gps_limit", at=3.0, limit=73 * KMH),)
    t, failed = detect(strict, SensorSuite.from_seed(1, DT, 4, RadarParams(), odd), vl, vh, gap, v_limit=100 * KMH)
    assert t == pytest.approx(3.0) and failed == {"limit_value"}
    t, _ = detect(NOISY, SensorSuite.from_seed(1, DT, 4, RadarParams(), odd), vl, vh, gap, v_limit=100 * KMH)
    assert np.isnan(t)
    vl, vh, gap = steady()
    suite = SensorSuite.from_seed(1, DT, 4, RadarParams(), (FaultSpec("gps_limit", at=3.0, limit=250 * KMH),))
    t, failed = detect(NOISY, suite, vl, vh, gap, v_limit=100 * KMH)
    assert t == pytest.approx(3.0) and failed == {"limit_value"}


def test_limit_jump_check_when_on_catches_unannounced_jumps_only():
    on = dataclasses.replace(QUIET, check_limit_jump=30 * KMH)  # a noise-free radar here
    vl, vh, gap = steady()
    wrong = (FaultSpec("gps_limit", at=3.0, limit=30 * KMH),)  # legal value, not announced
    t, failed = detect(on, SensorSuite(1, DT, RadarParams.ideal(), wrong), vl, vh, gap, v_limit=100 * KMH)
    assert t == pytest.approx(3.0) and failed == {"limit_jump"}
    # the same change announced by the map's look-ahead is a zone, not a fault
    t, _ = detect(on, SensorSuite(1, DT, RadarParams.ideal(), wrong), vl, vh, gap, v_limit=100 * KMH,
                  next_limit=30 * KMH)
    assert np.isnan(t)
    t, _ = detect(QUIET, SensorSuite(1, DT, RadarParams.ideal(), wrong), vl, vh, gap, v_limit=100 * KMH)
    assert np.isnan(t)  # off by default


# ---------------------------------------------------------------------------- latch, SET, closed loop
def test_fault_is_latched_until_set_goes_from_0_to_1():
    p = Plausibility(NOISY, 1)
    m = Measurements.free_road(1, 20.0, 30.0, v_limit=250 * KMH)
    assert p.apply(m, DT).fault[0]
    ok = Measurements.free_road(1, 20.0, 30.0, v_limit=80 * KMH)
    assert all(p.apply(ok, DT).fault[0] for _ in range(20))  # the sensor recovered: still Fault
    assert p.apply(Measurements.free_road(1, 20.0, 30.0, v_limit=80 * KMH, set=False), DT).fault[0]
    assert not p.apply(ok, DT).fault[0]  # SET pressed again: cleared


def test_closed_loop_standby_at_detection_active_again_only_after_set():
    lead = Piecewise(20.0, (Phase(40.0, 15.0, 1.0),))
    faults = (FaultSpec("stuck", at=20.0, duration=10.0),)
    common = dict(lead=lead, duration=80.0, v_set=25.0, radar=RadarParams(), faults=faults, start="engaged",
                  controller=NOISY)
    h = run_string(**common)
    h = h[h.role == "host"]
    t_fault = h[h.fault].t.min()
    assert 20.0 <= t_fault <= 20.0 + NOISY.check_stuck_time + 1e-9
    after = h[h.t >= t_fault]
    assert (after.state == "Standby").all() and after.fault.all()  # no SET: Standby to the end
    assert not h.takeover.any()  # the harness has no driver model
    events = (HostEvent(50.0, "set", False), HostEvent(50.2, "set", True))
    h = run_string(events=events, **common)
    h = h[h.role == "host"]
    between = h[(h.t >= t_fault) & (h.t < 50.0)]
    assert (between.state == "Standby").all()
    back = h[h.t >= 51.0]
    assert not back.fault.any() and back.state.isin(["Cruise", "Trail", "Brake", "Speed_Limit"]).all()


# ---------------------------------------------------------------------------- takeover
def test_takeover_after_the_reaction_time_release_when_engaged():
    to = Takeover(2, TakeoverParams(reaction_time=1.2))
    engaged, fault = np.array([True, True]), np.array([False, False])
    to.update(0.0, fault, engaged)
    taken_at, released_at = {}, {}
    for k in range(1, 100):
        t = k * DT
        fault = np.array([t >= 2.0, False])
        engaged = np.array([not (2.0 <= t < 6.0), True])
        taken, released = to.update(t, fault, engaged)
        for i in np.flatnonzero(taken):
            taken_at[i] = t
        for i in np.flatnonzero(released):
            released_at[i] = t
    assert taken_at == {0: pytest.approx(3.2)} and released_at == {0: pytest.approx(6.0)}
    assert not to.human.any()


def test_no_takeover_without_a_fault_or_when_disabled():
    to = Takeover(1)
    to.update(0.0, np.array([False]), np.array([True]))
    for k in range(1, 50):  # SET off: Standby without a fault
        to.update(k * DT, np.array([False]), np.array([False]))
    assert not to.human.any()
    off = Takeover(1, TakeoverParams(enabled=False))
    off.update(0.0, np.array([False]), np.array([True]))
    for k in range(1, 50):
        off.update(k * DT, np.array([True]), np.array([False]))
    assert not off.human.any()
