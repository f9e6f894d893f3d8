"""Closed-loop tests of the EDACC upper-level laws (cosim.control.edacc), through the harness.

Every scenario runs the SUMO-free harness (cosim.harness.run_string) with the default
paper_car; "driveline" is the full engine/gearbox/brake plant with the model-inverting
LLC, "lag" the paper's design model a = a_des / (tau s + 1), tau = 0.5 s.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from cosim.control.params import ControllerParams
from cosim.events import HostEvent
from cosim.harness import Zone, run_string
from cosim.profiles import Phase, Piecewise
from cosim.vehicle.params import paper_car, without_engine_lag

KMH = 1 / 3.6
DT = 0.1  # s, the harness's default controller step
PLANTS = ("driveline", "lag")
A_MIN, A_MAX = -4.9, 2.45  # m/s^2, paper Sec. 3.1
FAR = dict(lead=Piecewise(200 * KMH), gap0=1000.0)  # a lead far beyond radar range, never seen


def host(df, i: int = 0):
    return df[df.vehicle == f"host{i}"].reset_index(drop=True)


def settling_time(t, v, target, band):
    """First time after which |v - target| <= band for good (inf if never)."""
    out = np.abs(v - target) > band
    if out[-1]:
        return np.inf
    idx = np.flatnonzero(out)
    return float(t[idx[-1] + 1]) if idx.size else float(t[0])


# ----------------------------------------------------------------------------- cruise
@pytest.mark.parametrize("plant", PLANTS)
def test_cruise_36_to_60_settles_without_overshoot(plant):
    df = run_string(duration=60.0, v0=36 * KMH, plant=plant, v_set=60 * KMH, **FAR)
    h = host(df)
    v = h.v.to_numpy() / KMH
    t = h.t.to_numpy()
    assert h.leader.eq("").all()  # no leader ever seen: this is pure Cruise
    assert set(h.state) == {"Standby", "Cruise"}
    ts = settling_time(t, v, 60.0, 0.5)
    print(f"\ncruise 36->60 km/h on {plant}: settling time (+-0.5 km/h) {ts:.1f} s, "
          f"max {v.max():.3f} km/h, final {v[-1]:.3f} km/h")
    # The design (triple pole at -2/3 1/s, prefilter cancelling the PI zero) reaches the
    # +-0.5 km/h band (2.1 % of the 24 km/h step) 11.2 s after engagement in theory;
    # engagement comes after the 0.5 s Standby dwell.  We measure 11.7 s on both plants.
    # 20 s bound: the driveline's gear shifts and the limits may slow it, not double it.
    assert ts < 20.0
    # settles within +-0.5 km/h and stays: checked over the whole tail after ts by settling_time;
    # also require the last 20 s inside +-0.1 km/h (the integrator removes the offset)
    assert np.abs(v[t > 40.0] - 60.0).max() < 0.1
    # overshoot <= 1 km/h (we measure 0.09 km/h on the driveline, 0 on the lag plant)
    assert v.max() - 60.0 <= 1.0


@pytest.mark.parametrize("compiled", [False, True])
def test_no_overshoot_after_full_throttle_acceleration(compiled, monkeypatch):
    """60 -> 100 km/h with no leader on the PHEM car's driveline (issue 10, a10_jam): the engine is
    at full throttle for about 10 s and delivers 1.05-1.15 m/s^2 where the PI asks for up to
    2.4 m/s^2.  The anti-windup also stops integrating while the powertrain is at full load
    (Measurements.full_load, set by the host group from the last throttle): the host settles at
    the set speed instead of winding up to 103.3 km/h (5 s above 102 km/h) as before."""
    import cosim.vehicle.jit as jit
    from cosim.vehicle.params import preset

    if compiled and not jit.NUMBA_AVAILABLE:
        pytest.skip("numba not available")
    monkeypatch.setattr(jit, "COMPILED_DEFAULT", compiled)
    df = run_string(duration=40.0, v0=60 * KMH, plant="driveline", v_set=100 * KMH,
                    vehicle=preset("phem-eu4-gasoline"), **FAR)
    h = host(df)
    assert h.leader.eq("").all() and (h.throttle >= 1.0 - 1e-9).sum() >= 50  # wide open for 5 s or more
    assert h.v.max() <= (100 + 0.5) * KMH, h.v.max() / KMH  # measured 100.09 km/h
    assert abs(h.v.iloc[-1] - 100 * KMH) < 0.1 * KMH


def test_paper_gains_fail_routh_hurwitz():
    tau = 0.5  # s, paper Eq. 12
    p = ControllerParams.paper()
    assert (p.kp, p.ki) == (0.473, 6.782)
    # tau s^3 + s^2 + k_p s + k_I: Routh-Hurwitz for a cubic a3 s^3 + a2 s^2 + a1 s + a0 with
    # all a_i > 0 needs a2 a1 > a3 a0, i.e. k_p > tau k_I.  The paper's gains violate it.
    assert p.kp < tau * p.ki  # 0.473 < 3.391
    roots = np.roots([tau, 1.0, p.kp, p.ki])
    unstable = roots[roots.real > 0]
    assert unstable.size == 2  # a complex pair in the right half plane
    # ~0.552 +- 2.016 j (tolerance 1e-3: the printed values are rounded to 3 decimals)
    assert np.allclose(sorted(unstable, key=lambda z: z.imag), [0.5517 - 2.0165j, 0.5517 + 2.0165j], atol=1e-3)

    d = ControllerParams()
    # the default gains place the triple pole at -1/(3 tau) = -2/3 1/s: the characteristic
    # polynomial is tau (s + 2/3)^3 coefficient by coefficient (exact design, 1e-12) ...
    assert np.allclose([tau, 1.0, d.kp, d.ki], tau * np.poly([-2 / 3] * 3), rtol=0, atol=1e-12)
    assert d.kp == pytest.approx(2 / 3, abs=1e-12) and d.ki == pytest.approx(4 / 27, abs=1e-12)
    # ... and numerically every root has real part -2/3 within 1e-6 (a triple root is
    # ill-conditioned for np.roots: its individual roots scatter by eps^(1/3) ~ 6e-6 in
    # the imaginary direction, but their real parts and their mean stay within 1e-6)
    r = np.roots([tau, 1.0, d.kp, d.ki])
    assert (r.real < 0).all()
    assert np.abs(r.real + 2 / 3).max() < 1e-5
    assert abs(r.mean() + 2 / 3) < 1e-6


@pytest.mark.parametrize("plant", PLANTS)
def test_paper_gains_limit_cycle_in_simulation(plant):
    df = run_string(duration=160.0, v0=36 * KMH, plant=plant, v_set=60 * KMH,
                    controller=ControllerParams.paper(), **FAR)
    h = host(df)
    v = h.v.to_numpy() / KMH
    late = v[h.t.to_numpy() >= 100.0]
    print(f"\npaper gains on {plant}: max {v.max():.1f} km/h, last 60 s {late.min():.1f}..{late.max():.1f} km/h")
    # The linear loop is unstable (roots 0.55 +- 2.02j); the acceleration limits
    # [-4.9, 2.45] m/s^2 bound it to a limit cycle.  Measured: lag 67.0 km/h max,
    # 48.4..66.5 km/h in the last 60 s (period 4.6 s); driveline 64.5 max, 53.4..63.9.
    # Thresholds leave ~50 % margin on the swing and 3 km/h on the max.
    assert v.max() > 61.0 if plant == "driveline" else v.max() > 64.0
    assert late.max() - late.min() > 5.0  # never settles: swings by > 5 km/h after 100 s
    assert settling_time(h.t.to_numpy(), v, 60.0, 0.5) == np.inf


# ----------------------------------------------------------------------------- trail
@pytest.mark.parametrize("plant", PLANTS)
def test_trail_constant_lead_gap_converges_to_d_des(plant):
    df = run_string(lead=Piecewise(40 * KMH), duration=70.0, v0=60 * KMH, gap0=80.0, plant=plant, v_set=60 * KMH)
    h = host(df)
    late = h[h.t >= 50.0]
    # constant time gap: d_des = d0 + h v = 5 + 1.5 * 11.11 = 21.67 m; the Rajamani law
    # makes the spacing error decay exponentially, so after 50 s it is ~1e-9 m; 0.5 m is
    # the brief's band
    assert np.abs(late.gap - late.d_des).max() < 0.5
    assert late.d_des.iloc[-1] == pytest.approx(5.0 + 1.5 * 40 * KMH, abs=0.05)
    assert (late.state == "Trail").all()
    assert np.abs(late.v - 40 * KMH).max() < 0.05  # it matches the lead's speed (m/s)
    assert (h.gap > 0).all()


@pytest.mark.parametrize("plant", PLANTS)
def test_trail_closes_up_to_a_faster_leader(plant):
    # host at 36 km/h, 20 m behind a leader at 50 km/h (< v_set 60): Trail's gap law asks
    # ~2.6 m/s^2.  Regression: the cap "never faster than v_ref" was the PI restarted at
    # every step, k_p (v_ref - v)(1 - exp(-dt/T_f)) = 0.1 m/s^2, so the host crawled.
    df = run_string(lead=Piecewise(50 * KMH), duration=40.0, v0=10.0, gap0=20.0, plant=plant, v_set=60 * KMH)
    h = host(df)
    assert (h.state.iloc[10:] == "Trail").all()
    early = h[h.t < 3.0]
    assert early.a_des.max() > 2.0  # a real acceleration (measured 2.45, the limit), not 0.1
    assert h.v[h.t >= 5.0].iloc[0] > 12.5  # m/s, from 10 (measured ~14; the crawl gave 10.3)
    late = h[h.t >= 30.0]
    assert np.abs(late.v - 50 * KMH).max() < 0.1  # m/s: matched the leader
    assert np.abs(late.gap - late.d_des).max() < 0.5
    assert h.v.max() < 60 * KMH  # never above v_set (measured max 51.5 km/h)


# ----------------------------------------------------------------------------- stop-and-go
@pytest.mark.parametrize("plant", PLANTS)
def test_stop_and_go(plant):
    lead = Piecewise(40 * KMH, (Phase(20.0, 0.0, 3.0), Phase(50.0, 40 * KMH, 1.5)))
    df = run_string(lead=lead, duration=80.0, plant=plant, v_set=60 * KMH)
    h = host(df)
    assert (h.gap > 0).all()  # no collision, ever
    # standstill while the lead stands (t = 24 s .. 50 s): stopped at d0 = 5 m +- 0.5 m
    stand = h[(h.t > 40.0) & (h.t < 50.0)]
    assert (stand.v < 0.05).all()
    assert np.abs(stand.gap - 5.0).max() < 0.5
    # and moves off again with the lead: faster than 5 m/s at the end (lead at 11.1 m/s)
    assert h.v.iloc[-1] > 5.0
    assert (h.v >= 0).all()


# ----------------------------------------------------------------------------- speed limit
@pytest.mark.parametrize("plant", PLANTS)
def test_speed_limit_lookahead_reaches_the_limit_at_the_sign(plant):
    # a 40 km/h zone from x = 800 m, cruising at 90 km/h: the GPS look-ahead plans a
    # 1 m/s^2 deceleration (limit_decel) that ends at the sign
    df = run_string(duration=60.0, v0=90 * KMH, plant=plant, v_set=90 * KMH,
                    zones=(Zone(800.0, 2000.0, 40 * KMH),), **FAR)
    h = host(df)
    v = h.v.to_numpy() / KMH
    inside = (h.v_limit.to_numpy() / KMH) < 41.0
    k = int(np.argmax(inside))
    assert k > 20
    # at the sign at most 1 km/h over the limit (measured 39.65-39.92 km/h; the prefiltered
    # reference alone, lagging 4.5 s, arrived at 61 km/h)
    assert v[k] <= 41.0, v[k]
    assert (h.state.iloc[k - 20:k] == "Speed_Limit").all()  # in Speed_Limit 2 s before the zone
    # a comfortable manoeuvre: not below 37 km/h in the zone (measured >= 38.7), the
    # deceleration never beyond -1.5 m/s^2 (measured -1.23: 1 m/s^2 planned + correction)
    assert v[inside].min() >= 37.0
    assert h.a.min() >= -1.5
    assert abs(v[-1] - 40.0) < 0.5


# ----------------------------------------------------------------------------- limits
A_TOL = 1e-4  # m/s^2, tolerance on the *achieved* acceleration of the driveline plant (see below)
LOCKUP_LEAD = Piecewise(0.0, (Phase(0.0, 0.0, 1.0), Phase(0.0, 5.0, 4.5), Phase(2.0, 0.0, 1.0)))  # issue 9


@st.composite
def lead_profiles(draw):
    v0 = draw(st.floats(0.0, 30.0))
    n = draw(st.integers(1, 4))
    ats = sorted(draw(st.lists(st.floats(0.0, 45.0), min_size=n, max_size=n)))
    phases = tuple(Phase(at, draw(st.floats(0.0, 30.0)), draw(st.floats(0.5, 6.0))) for at in ats)
    return Piecewise(v0, phases)


@settings(max_examples=15, deadline=None, database=None)
@given(lead=lead_profiles(), plant=st.sampled_from(PLANTS), v_set=st.floats(5.0, 35.0))
@example(lead=LOCKUP_LEAD, plant="driveline", v_set=6.0)  # the counter-example of issue 9, always run
def test_limits_hold_for_random_lead_profiles(lead, plant, v_set):
    df = run_string(lead=lead, duration=50.0, plant=plant, v_set=v_set, n_hosts=2)
    h = df[df.role == "host"]
    engaged = h.state.isin(["Cruise", "Trail", "Brake", "Speed_Limit", "Flat"])
    assert h.a_des[engaged].notna().all()
    a_des = h.a_des.dropna()
    # the controller clips a_des to the paper's band; 1e-9 allows float rounding only
    assert a_des.min() >= A_MIN - 1e-9 and a_des.max() <= A_MAX + 1e-9
    # achieved acceleration (v(t+dt) - v(t)) / dt.  Lag plant: a convex mix of a_des
    # values, so inside the band exactly.  Driveline: the LLC inverts the nominal model
    # at the mid-step speed and holds the throttle for 0.1 s; the map is not linear in
    # speed, so the mean acceleration can still differ from a_des by a little: measured
    # at most 1.3e-5 m/s^2 above 2.45 over 400 random profiles x 2 hosts, the steps in
    # which the torque converter locks up included (the LLC bounds the throttle by the
    # slipping side's inversion there, docs/model.md Sec. 7; before, that step reached
    # 0.12 m/s^2 above a_max).  A_TOL = 1e-4 m/s^2 is 8 times that, 0.004 % of a_max.
    tol = A_TOL if plant == "driveline" else 1e-9
    assert h.a.min() >= A_MIN - tol and h.a.max() <= A_MAX + tol, (h.a.min(), h.a.max())
    assert (h.v >= 0).all()
    if plant == "driveline":
        assert not ((h.throttle > 0) & (h.brake_torque > 0)).any()  # never both pedals


def test_lockup_step_holds_a_max():
    """Regression (issue 9): host0 launching behind this lead locks its converter up at t = 1.3 s.

    The mid-step inversion used the coupled model while the car still slipped for part of
    the step, and the lighter decoupled car reached 2.572 m/s^2 against a_des = 2.438.
    Instant engine torque: the step-level premise is the LLC's one-step inversion (with the
    manifold lag the torque only rises towards the command; the limits then hold by
    test_limits_hold_for_random_lead_profiles and test_issue9_lockup_launch_holds_a_max)."""
    df = run_string(lead=LOCKUP_LEAD, duration=20.0, plant="driveline", v_set=6.0, n_hosts=2,
                    vehicle=without_engine_lag(paper_car()))
    h = host(df, 0)
    idle = 800 * 2 * np.pi / 60  # rad/s, paper_car's idle speed
    k = int(np.flatnonzero(h.engine_speed.to_numpy() > idle + 1e-9)[0]) - 1  # the lock-up step
    assert h.t[k] == pytest.approx(1.3) and h.engine_speed[k] == pytest.approx(idle, abs=1e-9)
    assert h.v[k] < 1.70 < h.v[k + 1]  # launch speed idle R_1 r = 1.70 m/s crossed within the step
    # within the tolerance of the property test above, in that step and in every other
    assert h.a[k] <= h.a_des[k] + A_TOL
    assert h.a.max() <= A_MAX + A_TOL
    # and not by throttling back hard: the step still makes 70 % of a_des (measured 2.09 of
    # 2.44: the coupled car is heavier by I_e / (R r)^2, so the throttle that gives a_des
    # while slipping gives less once coupled)
    assert h.a[k] >= 0.7 * h.a_des[k]


# ----------------------------------------------------------------------------- flat tyre
def _flat_run(plant):
    return host(run_string(duration=50.0, v0=60 * KMH, plant=plant, v_set=60 * KMH,
                           events=(HostEvent(10.0, "flat", True),), **FAR))


@pytest.mark.parametrize("plant", PLANTS)
def test_flat_tyre_gentle_stop(plant):
    h = _flat_run(plant)
    t = h.t.to_numpy()
    after = t >= 10.0
    # no hard braking: achieved acceleration never below -2.0 m/s^2, and since the LLC inverts
    # the flat tyre, not below flat_decel = 1.5 m/s^2 beyond the driveline tolerance either
    # (measured -1.500 on both plants; -1.63 on the driveline while the LLC used the nominal tyre)
    assert h.a.min() >= -2.0, h.a.min()
    assert h.a.min() >= -1.5 - 0.02, h.a.min()
    assert h.v.iloc[-1] == 0.0  # standstill
    stop = np.flatnonzero((h.v < 0.05).to_numpy() & after)[0]
    # mode Flat from the event on, until standstill and afterwards (the tyre stays flat)
    assert (h.state[after] == "Flat").all()
    assert (h.state[:stop][~after[:stop]] != "Flat").all()
    # 16.7 m/s at ~1.5 m/s^2 after the 2 s hold and the 5 s jerk ramp: measured 14.7 s
    # (driveline) and 16.2 s (lag) after the flat; 20 s bound
    assert t[stop] < 30.0


def test_flat_tyre_throttle_ramps_down():
    from cosim.vehicle.driveline import kinematics, steady_torque

    h = _flat_run("driveline")
    t = h.t.to_numpy()
    th = h.throttle.to_numpy()
    k = np.flatnonzero(t >= 10.0)[0]  # first step with the flat
    pre = th[k - 1]
    assert pre > 0.1  # cruising at 60 km/h needs throttle (~0.21)
    # Criterion: after the flat no step (0.1 s) lowers the throttle by more than 40 % of
    # its pre-flat value (a cut would drop 100 % at once; we measure <= 10 % per step)
    drops = th[k - 1:-1] - th[k:]
    assert drops.max() <= 0.4 * pre, drops.max() / pre
    # "maintained momentarily": for the hold time (flat_hold = 2 s) the command a_des = 0 is held,
    # and the LLC, which inverts the flat tyre (the tyre-pressure sensor's), gives the throttle
    # that holds the speed with it: within 5 % of the plant's own steady-state throttle of the flat
    # car (driveline.steady_torque through the inverse engine map; measured 0.2762 against 0.2762,
    # 0.2128 before the flat), and the speed stays within 0.05 m/s of its pre-flat value
    car = paper_car()
    v, gear, flat = h.v.to_numpy()[k:k + 1], h.gear.to_numpy()[k:k + 1] - 1, np.ones(1, bool)
    w_e = kinematics(v, gear, car, flat)[3]
    th_flat = car.engine.throttle_for(steady_torque(v, gear, flat, car), w_e)[0]
    assert th_flat > 1.2 * pre  # premise: the flat tyre needs more throttle (extra rolling drag)
    hold = (t >= 10.0) & (t < 12.0)
    assert np.abs(th[hold] - th_flat).max() <= 0.05 * th_flat
    assert np.abs(h.v.to_numpy()[hold] - h.v.to_numpy()[k - 1]).max() <= 0.05
    # "then slowly and gradually decreased": it takes more than 0.5 s (5 steps) from the
    # end of the hold to reach zero throttle
    zero = np.flatnonzero((th == 0) & (t >= 10.0))[0]
    assert t[zero] - 12.0 > 0.5


# ----------------------------------------------------------------------------- jerk limit
def test_jerk_limit_option():
    limit = 1.0  # m/s^3 (unlimited, this scenario reaches 2.6)
    lead = Piecewise(40 * KMH, (Phase(15.0, 0.0, 3.0), Phase(35.0, 40 * KMH, 2.0)))
    kw = dict(lead=lead, duration=60.0, v0=36 * KMH, gap0=30.0, plant="driveline", v_set=60 * KMH)

    def jerks(df):
        h = host(df)
        a = h.a_des.to_numpy()
        j = np.abs(np.diff(a)) / DT
        ok = ~np.isnan(j) & (h.state.to_numpy()[1:] != "Brake")  # not limited in Brake
        return j[ok], ok.mean(), h

    j0, _, _ = jerks(run_string(**kw))
    assert j0.max() > 2 * limit  # without the option this scenario exceeds the limit
    j, checked, h = jerks(run_string(controller=ControllerParams(jerk_limit=limit), **kw))
    assert checked > 0.9  # the check covers (almost) the whole run, not just a few non-Brake steps
    assert j.max() <= limit + 1e-9  # 1e-9: float rounding of the clip
    assert (h.gap > 0).all()  # the limited host still stops behind the lead
    assert (h[(h.t > 30) & (h.t < 35)].v < 0.05).all()
