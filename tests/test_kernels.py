"""The numba kernels give the same numbers as the numpy reference code.

cosim runs its hot paths (EDACC state machine and laws, the driveline LLC, the plant
substeps, the gearbox, the lag plant) either as vectorised numpy or as numba kernels
(cosim/vehicle/jit.py).  The kernels mirror the numpy code operation by operation, so
the two must agree to round-off: 1e-12, relative to max(1, |value|), on every float,
and exactly on modes, gears and flags.

* closed loop: a string of hosts behind a scripted lead on a road with grades, a
  speed-limit zone with GPS look-ahead, SET/Fault/flat-tyre events, a stop and a
  launch from rest; the numpy world and the compiled world are stepped side by side,
  and every Decision and Actuation field is compared at every step.  The run must visit
  every mode, shift gears, lock and unlock the converter, stop, brake, and see a flat
  tyre (asserted: a run that skipped a case would prove nothing about it);
* hypothesis, derandomised (the same examples on every machine): each kernel against
  its numpy function on random states and inputs, well outside the closed-loop ones;
* the switch: COSIM_NO_NUMBA=1 in a fresh interpreter gives the numpy path, never
  imports numba, and the same results.

Skipped where numba is not importable (then only the numpy path exists).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.control.edacc import EDACC, Measurements
from cosim.control.fsm import PREDICATES, TABLE, Predicates, StateMachine, table_arrays
from cosim.control.lower import DrivelineLLC
from cosim.control.modes import Mode
from cosim.control.params import ControllerParams
from cosim.control.plants import DrivelineVehicle, LagVehicle, make_plant
from cosim.vehicle import driveline
from cosim.vehicle.driveline import DrivelinePlant
from cosim.vehicle.engine import EngineMap
from cosim.vehicle.jit import NUMBA_AVAILABLE
from cosim.vehicle.params import launch_speed, paper_car, phem_eu4_gasoline, without_engine_lag

pytestmark = pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba not importable (or COSIM_NO_NUMBA set)")

if NUMBA_AVAILABLE:
    from cosim.control import edacc_kernel, llc_kernel
    from cosim.vehicle import kernels

PAPER = paper_car()
PHEM = phem_eu4_gasoline()
PAPER_NO_LAG = without_engine_lag(PAPER)  # the instant-torque engine (the kernels' other branch)
KMH = 1 / 3.6
TOL = 1e-12  # relative to max(1, |x|): round-off only (the kernels repeat numpy's operations in order)
PROPS = settings(max_examples=60, deadline=None, derandomize=True, database=None)


def assert_same(name, a, b, tol=TOL):
    """Floats within tol * max(1, |b|) with NaN where NaN; everything else exactly equal."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (name, a.shape, b.shape)
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        a, b = a.astype(float), b.astype(float)
        assert np.array_equal(np.isnan(a), np.isnan(b)), f"{name}: NaN where the other is not"
        ok = ~np.isnan(b)
        inf = np.isinf(b) & ok
        assert np.array_equal(a[inf], b[inf]), f"{name}: infinities differ"
        fin = ok & ~inf
        err = np.abs(a[fin] - b[fin]) / np.maximum(1.0, np.abs(b[fin]))
        assert err.size == 0 or err.max() <= tol, f"{name}: {err.max():.3g} > {tol}"
        return float(err.max()) if err.size else 0.0
    assert np.array_equal(a, b), f"{name}: {a} != {b}"
    return 0.0


# ============================================================================ closed loop
@dataclass
class World:
    """A one-lane road with a scripted lead and n hosts (front-bumper positions x, m)."""

    controller: EDACC
    plant: object
    x: np.ndarray  # m, lead first
    v: np.ndarray  # m/s, lead first
    cut_in: float = np.nan  # m, rear-bumper position of a car that cut in ahead of host 1 (NaN: none)
    cut_in_v: float = np.nan  # m/s, its (constant) speed


ZONE = (1500.0, 2600.0, 50 * KMH)  # m, m, m/s: a speed-limit zone
BASE_LIMIT = 100 * KMH  # m/s, the limit outside the zone


def road(x):
    """(v_limit, next_limit, next_limit_dist, grade) at positions x."""
    start, end, lim = ZONE
    inside = (x >= start) & (x < end)
    v_lim = np.where(inside, lim, BASE_LIMIT)
    nxt = np.where(x < start, lim, np.where(inside, BASE_LIMIT, np.inf))
    dist = np.where(x < start, start - x, np.where(inside, end - x, np.inf))
    grade = 0.05 * np.sin(x / 300.0)  # rad: +-5 % hills
    return v_lim, nxt, dist, grade


def lead_speed(t):
    """m/s: cruise, slow down, a hard stop (Brake), standstill, a launch, then fast."""
    knots_t = [0.0, 20.0, 30.0, 45.0, 49.0, 60.0, 62.0, 80.0, 95.0, 400.0]
    knots_v = [18.0, 18.0, 9.0, 9.0, 0.0, 0.0, 0.0, 14.0, 30.0, 30.0]
    return float(np.interp(t, knots_t, knots_v))


def flags(t, n):
    """(set, fault, flat) per host at time t: SET off and on again, a Fault, a flat tyre."""
    s = np.ones(n, bool)
    f = np.zeros(n, bool)
    fl = np.zeros(n, bool)
    if 100.0 <= t < 103.0:
        s[0] = False  # OFF, then Standby and back to an Active mode
    if n > 1 and 110.0 <= t < 112.0:
        f[1] = True  # Fault -> Standby
    if t >= 150.0:
        fl[n - 1] = True  # flat tyre on the last host: Flat to standstill
    return s, f, fl


def make_world(n, plant_kind, params, vehicle, compiled):
    rng = np.random.default_rng(n)
    v0 = rng.uniform(10.0, 20.0, n)
    v0[0] = 0.0 if n == 1 else v0[0]  # a single host starts from rest: launch and lock-up at once
    gaps = rng.uniform(15.0, 60.0, n)
    x = np.zeros(n + 1)
    x[0] = 400.0
    for i in range(1, n + 1):
        x[i] = x[i - 1] - vehicle.length - gaps[i - 1]
    v = np.concatenate([[lead_speed(0.0)], v0])
    ctrl = EDACC(params, n, compiled=compiled)
    plant = make_plant(plant_kind, vehicle, v0, dt_plant=0.01, compiled=compiled)
    return World(ctrl, plant, x, v)


CUT_IN = (130.0, 140.0, 6.0, 3.0)  # s, s, m, m/s: a car cuts in 6 m ahead of host 1, 3 m/s slower, and leaves


def sense(w: World, t, dt, vehicle, radar):
    n = w.controller.n
    gap = w.x[:-1] - vehicle.length - w.x[1:]
    if n > 1:  # the cut-in car (an obstacle for host 1 only, seen by its radar)
        start, end, gap0, dv = CUT_IN
        if start <= t < end:
            if np.isnan(w.cut_in):
                w.cut_in, w.cut_in_v = w.x[2] + gap0, max(w.v[2] - dv, 0.0)
            else:
                w.cut_in += w.cut_in_v * dt
            gap[1] = min(gap[1], w.cut_in - w.x[2])
    seen = gap <= radar
    v_lim, nxt, dist, grade = road(w.x[1:])
    s, f, fl = flags(t, n)
    v_leader = w.v[:-1].copy()
    if n > 1 and CUT_IN[0] <= t < CUT_IN[1] and gap[1] == w.cut_in - w.x[2]:
        v_leader[1] = w.cut_in_v
    return Measurements(v=w.v[1:].copy(), gap=np.where(seen, gap, np.inf), v_leader=np.where(seen, v_leader, np.nan),
                        v_set=np.full(n, 90 * KMH), v_limit=v_lim, next_limit=nxt, next_limit_dist=dist,
                        grade=grade, flat=fl, set=s, fault=f)


def step_world(w: World, m, t, dt):
    d = w.controller.step(m, dt)
    act = w.plant.actuate(d.a_des, d.engaged, m.grade, m.flat, dt)
    v_next = np.concatenate([[lead_speed(t + dt)], act.v_next])
    w.x = w.x + 0.5 * (w.v + v_next) * dt
    w.v = v_next
    return d, act


def run_side_by_side(n, plant_kind, params=None, vehicle=PAPER, duration=200.0, dt=0.1):
    params = params or ControllerParams()
    a = make_world(n, plant_kind, params, vehicle, compiled=False)
    b = make_world(n, plant_kind, params, vehicle, compiled=True)
    assert not a.controller.compiled and b.controller.compiled and not a.plant.compiled and b.plant.compiled
    seen = {"modes": set(), "gears": set(), "lock_up": False, "unlock": False, "stopped": False, "brake": False,
            "grade": 0.0, "err": 0.0, "lookahead": False, "shifts": 0}
    gear_prev = None
    for k in range(int(round(duration / dt))):
        t = k * dt
        ma = sense(a, t, dt, vehicle, params.radar_range)
        mb = sense(b, t, dt, vehicle, params.radar_range)
        err = assert_same(f"t={t:.1f} measurements v", mb.v, ma.v)
        da, aa = step_world(a, ma, t, dt)
        db, ab = step_world(b, mb, t, dt)
        for field in ("mode", "a_des", "engaged", "v_ref", "d_des", "d_min", "d_max"):
            err = max(err, assert_same(f"t={t:.1f} decision.{field}", getattr(db, field), getattr(da, field)))
        for field in ("throttle", "brake_torque", "engine_speed", "gear", "v_next"):
            err = max(err, assert_same(f"t={t:.1f} actuation.{field}", getattr(ab, field), getattr(aa, field)))
        seen["err"] = max(seen["err"], err)
        seen["modes"] |= set(int(x) for x in da.mode)
        seen["gears"] |= set(int(g) for g in aa.gear)
        if gear_prev is not None:
            seen["shifts"] += int((aa.gear != gear_prev).sum())
        gear_prev = aa.gear
        if plant_kind == "driveline":
            idle = vehicle.engine.idle_speed
            locked = a.plant.model.engine_speed > idle  # after the step (the log's column is before it)
            slipping = ~locked & (a.plant.model.v > 0.0)
            if k > 0:
                seen["lock_up"] |= bool((was_slipping & locked).any())
                seen["unlock"] |= bool((was_locked & slipping).any())
            was_locked, was_slipping = locked, slipping
            seen["brake"] |= bool((aa.brake_torque > 0.0).any())
        seen["stopped"] |= bool((aa.v_next == 0.0).any())
        seen["grade"] = max(seen["grade"], float(np.abs(ma.grade).max()))
        seen["lookahead"] |= bool(((da.mode == Mode.SPEED_LIMIT) & (ma.v_limit > ZONE[2])).any())
        seen["min_gap"] = min(seen.get("min_gap", np.inf), float(ma.gap.min()))
    # the compiled plant's internal state equals the numpy plant's at the end as well
    for name in ("v", "brake", "gear", "time_in_gear", "engine_speed", "engine_torque") if plant_kind == "driveline" \
            else ("v", "a"):
        assert_same(f"final plant.{name}", getattr(b.plant.model, name), getattr(a.plant.model, name))
    for name in ("integral", "v_ref_f", "a_prev", "flat_hold", "gap_integral"):
        assert_same(f"final controller.{name}", getattr(b.controller, name), getattr(a.controller, name))
    return seen


@pytest.mark.parametrize("plant_kind", ["driveline", "lag"])
def test_closed_loop_string_every_mode(plant_kind):
    seen = run_side_by_side(4, plant_kind)
    print(f"\n{plant_kind}, 4 hosts, 200 s: largest difference {seen['err']:.2g} (relative to max(1, |x|))")
    assert seen["modes"] == set(int(m) for m in Mode), sorted(Mode(m).name for m in seen["modes"])
    assert seen["stopped"] and seen["grade"] > 0.04 and seen["lookahead"]
    assert seen["min_gap"] > 0.0  # a plausible run: no collision, also with the cut-in
    if plant_kind == "driveline":
        assert seen["shifts"] >= 8 and len(seen["gears"]) >= 3  # gear shifts, up and down
        assert seen["lock_up"] and seen["unlock"] and seen["brake"]  # the converter locks and unlocks; braking


@pytest.mark.parametrize("plant_kind", ["driveline", "lag"])
def test_closed_loop_single_host_from_rest(plant_kind):
    seen = run_side_by_side(1, plant_kind, duration=80.0)
    assert {Mode.STANDBY, Mode.TRAIL} <= seen["modes"] and seen["stopped"]
    if plant_kind == "driveline":
        assert seen["lock_up"] and seen["unlock"] and seen["shifts"] >= 2


@pytest.mark.parametrize("name, params, vehicle", [
    ("acc", ControllerParams.for_controller("acc"), PAPER),
    ("cc", ControllerParams.for_controller("cc"), PAPER),
    ("pid-jerk", ControllerParams(trail_law="pid", pid_ki=0.01, jerk_limit=1.5), PHEM),
    ("paper-gains", ControllerParams.paper(), PHEM),
    ("no-engine-lag", ControllerParams(), PAPER_NO_LAG),
], ids=lambda x: x if isinstance(x, str) else "")
def test_closed_loop_variants(name, params, vehicle):
    """The controller options that switch code paths: no leader, no limits, PID trail law, jerk limit, no prefilter."""
    seen = run_side_by_side(3, "driveline", params=params, vehicle=vehicle, duration=110.0)
    assert len(seen["modes"]) >= 3


# ============================================================================ layout
def test_kernel_layout_matches_the_python_definitions():
    edacc_kernel.check_layout()  # mode values and predicate order written literally in the kernel
    assert kernels.BRAKE_RELEASED == driveline.BRAKE_RELEASED
    t = table_arrays()
    rows = sorted(TABLE, key=lambda r: r.priority)
    assert t.dst.tolist() == [int(r.dst) for r in rows]  # the table's rows, in the order StateMachine tries them
    for k, r in enumerate(rows):
        assert set(np.flatnonzero(t.src[k])) == {int(m) for m in r.src}
        lits = [(PREDICATES[t.lit_pred[k, j]], bool(t.lit_want[k, j])) for j in range(t.n_lits[k])]
        assert lits == list(r.literals)
    rec = kernels.vehicle_record(PAPER, 0.01)[0]
    assert rec["brake_decay"] == np.exp(-0.01 / PAPER.brake_time_constant)
    assert rec["c_ad"] == PAPER.c_ad and rec["brake_max_flat"] == PAPER.max_brake_torque * 0.6


# ============================================================================ engine map
def nonuniform_map():
    """The paper car's map resampled on a non-uniform speed grid (the kernels' search branch)."""
    e = PAPER.engine
    w = np.unique(np.concatenate([np.linspace(0, 200, 30), np.geomspace(200, e.speed[-1], 40)]))
    tq = np.array([np.interp(w, e.speed, row) for row in e.torque])
    return EngineMap(e.throttle, w, tq, e.idle_speed, e.max_speed, "test: non-uniform grid")


MAPS = {"paper": PAPER.engine, "phem": PHEM.engine, "nonuniform": nonuniform_map()}


@PROPS
@given(which=st.sampled_from(sorted(MAPS)), th=st.lists(st.floats(-0.2, 1.2), min_size=1, max_size=20),
       w=st.lists(st.floats(-50.0, 900.0), min_size=20, max_size=20))
def test_engine_map_kernels(which, th, w):
    e = MAPS[which]
    th = np.array(th)
    w = np.array(w[:th.size])
    eth, ew, etq = e.throttle, e.speed, e.torque
    tq = np.array([kernels.torque_at(eth, ew, etq, e._dspeed, a, b) for a, b in zip(th, w)])
    assert_same("torque_at", tq, e.torque_at(th, w))
    demand = tq + np.linspace(-30.0, 30.0, th.size)  # below motoring, inside, above full load
    inv = np.array([kernels.throttle_for(eth, ew, etq, e._dspeed, a, b) for a, b in zip(demand, w)])
    assert_same("throttle_for", inv, e.throttle_for(demand, w))


# ============================================================================ plant
@st.composite
def plant_states(draw, vehicle):
    n = draw(st.integers(1, 12))
    fl = st.floats
    arr = lambda lo, hi: np.array(draw(st.lists(fl(lo, hi), min_size=n, max_size=n)))  # noqa: E731
    vl = launch_speed(vehicle)
    v = arr(0.0, 50.0)
    v[: n // 3] = np.array(draw(st.lists(st.sampled_from([0.0, 0.5 * vl, 0.98 * vl, vl, 1.02 * vl]),
                                         min_size=n // 3, max_size=n // 3)))
    return dict(
        v=v, gear=np.array(draw(st.lists(st.integers(0, vehicle.gearbox.n_gears - 1), min_size=n, max_size=n))),
        flat=np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n))),
        brake=np.where(arr(0, 1) < 0.5, arr(0.0, 5000.0), 0.0),
        time_in_gear=arr(0.0, 2.0),
        throttle=np.where(arr(0, 1) < 0.6, arr(-0.1, 1.1), 0.0),
        cmd=np.where(arr(0, 1) < 0.4, arr(-100.0, 8000.0), 0.0),
        grade=np.where(arr(0, 1) < 0.5, arr(-0.12, 0.12), 0.0),
        a_des=arr(-6.0, 3.0), engaged=np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n))),
        braking=np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n))),
        torque=arr(-20.0, 220.0),  # N*m, the engine-lag state (motoring to above full load)
        n_sub=draw(st.sampled_from([1, 5, 10])),
    )


def numpy_plant(vehicle, s, dt_plant):
    p = DrivelinePlant(vehicle, s["v"], dt=dt_plant)
    p.gear, p.flat, p.brake, p.time_in_gear = s["gear"].copy(), s["flat"].copy(), s["brake"].copy(), s["time_in_gear"].copy()
    if vehicle.engine_lag is not None:
        p.engine_torque = s["torque"].copy()
    p._refresh(np.zeros(p.n), np.zeros(p.n))
    return p


@PROPS
@given(data=st.data(), vehicle=st.sampled_from([PAPER, PHEM, PAPER_NO_LAG]))
def test_plant_kernel(data, vehicle):
    s = data.draw(plant_states(vehicle))
    ref = numpy_plant(vehicle, s, 0.01)
    cmp = numpy_plant(vehicle, s, 0.01)
    duration = 0.01 * s["n_sub"]
    ref.advance(s["throttle"], s["cmd"], s["grade"], duration)
    eth, ew, etq, R = kernels.engine_arrays(vehicle)
    kernels.driveline_advance(kernels.vehicle_record(vehicle, 0.01), eth, ew, etq, R, cmp.v, cmp.brake, cmp.gear,
                              cmp.time_in_gear, cmp.engine_speed, cmp.engine_torque, cmp.flat, s["throttle"],
                              s["cmd"], s["grade"], s["n_sub"], duration)
    for name in ("v", "brake", "gear", "time_in_gear", "engine_speed", "engine_torque"):
        assert_same(name, getattr(cmp, name), getattr(ref, name))


@PROPS
@given(data=st.data(), vehicle=st.sampled_from([PAPER, PHEM, PAPER_NO_LAG]), dt=st.sampled_from([0.0, 0.05, 0.1]))
def test_llc_kernel(data, vehicle, dt):
    s = data.draw(plant_states(vehicle))
    plant = numpy_plant(vehicle, s, 0.01)
    llc = DrivelineLLC(vehicle, plant.n)
    llc.braking = s["braking"].copy()
    a_des = np.where(s["engaged"], s["a_des"], np.nan)
    th, br = llc.command(a_des, s["engaged"], plant, s["grade"], dt)
    braking = s["braking"].copy()
    th2, br2 = np.empty(plant.n), np.empty(plant.n)
    eth, ew, etq, R = kernels.engine_arrays(vehicle)
    llc_kernel.llc_command(kernels.vehicle_record(vehicle, 0.01), eth, ew, etq, R, llc.band, a_des, s["engaged"],
                           plant.v, plant.brake, plant.engine_torque, plant.gear, s["grade"], plant.flat, braking, dt, th2,
                           br2)
    assert_same("throttle", th2, th)
    assert_same("brake", br2, br)
    assert_same("braking", braking, llc.braking)


@PROPS
@given(data=st.data(), vehicle=st.sampled_from([PAPER, PHEM, PAPER_NO_LAG]), kind=st.sampled_from(["driveline", "lag"]))
def test_actuate_kernels(data, vehicle, kind):
    """The fused kernels (LLC + plant in one call) against the numpy plants, over three steps."""
    s = data.draw(plant_states(vehicle))
    cls = DrivelineVehicle if kind == "driveline" else LagVehicle
    ref, cmp = (cls(vehicle, s["v"], dt_plant=0.01, compiled=c) for c in (False, True))
    for p in (ref, cmp):
        if kind == "driveline":
            p.model.gear[:] = s["gear"]
            p.model.brake[:] = s["brake"]
            p.model.time_in_gear[:] = s["time_in_gear"]
            if vehicle.engine_lag is not None:
                p.model.engine_torque[:] = s["torque"]
            p.llc.braking[:] = s["braking"]
        else:
            p.model.a[:] = s["a_des"] / 2
    a_des = np.where(s["engaged"], s["a_des"], np.nan)
    for k in range(3):
        x = ref.actuate(a_des, s["engaged"], s["grade"], s["flat"], 0.1)
        y = cmp.actuate(a_des, s["engaged"], s["grade"], s["flat"], 0.1)
        for name in ("throttle", "brake_torque", "engine_speed", "gear", "v_next"):
            assert_same(f"step {k}: {name}", getattr(y, name), getattr(x, name))
        assert_same(f"step {k}: v", cmp.v, ref.v)
        if kind == "driveline":
            assert_same(f"step {k}: engine torque", cmp.model.engine_torque, ref.model.engine_torque)
        assert y.v_next is not cmp.v and not np.shares_memory(y.v_next, cmp.v)  # the log's copy, not the state


# ============================================================================ state machine, EDACC
@PROPS
@given(modes=st.lists(st.sampled_from(list(Mode)), min_size=1, max_size=40), data=st.data())
def test_fsm_kernel(modes, data):
    n = len(modes)
    pv = np.array(data.draw(st.lists(st.lists(st.booleans(), min_size=n, max_size=n),
                                     min_size=len(PREDICATES), max_size=len(PREDICATES))))
    tim = np.array(data.draw(st.lists(st.sampled_from([0.0, 0.3, 0.5, 2.0]), min_size=n, max_size=n)))
    sm = StateMachine(n, 0.5)
    sm.mode = np.array([int(m) for m in modes], np.int8)
    sm.time_in_mode = tim.copy()
    moved = sm.step(Predicates(**{name: pv[i] for i, name in enumerate(PREDICATES)}), 0.1)
    mode = np.array([int(m) for m in modes], np.int8)
    tim2, moved2 = tim.copy(), np.zeros(n, bool)
    t = table_arrays()
    edacc_kernel.fsm_step(mode, tim2, pv, 0.5, 0.1, t.src, t.dst, t.urgent, t.n_lits, t.lit_pred, t.lit_want, moved2)
    assert_same("mode", mode, sm.mode)
    assert_same("moved", moved2, moved)
    assert_same("time_in_mode", tim2, sm.time_in_mode)


STATE_ARRAYS = ("integral", "v_ref_f", "a_prev", "flat_hold", "gap_integral", "prev_gap", "ref_gap")
PARAM_VARIANTS = [
    ControllerParams(),
    ControllerParams.for_controller("acc"),
    ControllerParams.for_controller("cc"),
    ControllerParams.paper(),
    ControllerParams(trail_law="pid", pid_ki=0.02, jerk_limit=2.0),
    ControllerParams(limit_lookahead=False, jerk_limit=0.5),
    ControllerParams(cutin_gap_jump=0.5, cutin_closing_tol=2.0, cutin_recovery_rate=3.0),
]


@PROPS
@given(data=st.data(), params=st.sampled_from(PARAM_VARIANTS), dt=st.sampled_from([0.05, 0.1]))
def test_edacc_kernel(data, params, dt):
    n = data.draw(st.integers(1, 16))
    fl = st.floats

    def arr(lo, hi, specials=()):
        elems = fl(lo, hi) if not specials else st.one_of(fl(lo, hi), st.sampled_from(specials))
        return np.array(data.draw(st.lists(elems, min_size=n, max_size=n)), dtype=float)

    def bools(p=None):
        return np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))

    v = arr(0.0, 40.0, (0.0, 0.01))
    v_limit = arr(5.0, 40.0, (np.inf,))
    m = Measurements(v=v, gap=arr(0.0, 200.0, (np.inf, 0.5)), v_leader=arr(0.0, 40.0),
                     v_set=arr(5.0, 40.0), v_limit=v_limit, next_limit=arr(3.0, 40.0, (np.inf,)),
                     next_limit_dist=arr(-5.0, 800.0, (np.inf,)), grade=arr(-0.1, 0.1),
                     flat=bools(), set=bools() | bools(), fault=bools() & bools(), full_load=bools())
    m.v_leader = np.where(np.isfinite(m.gap), m.v_leader, np.nan)
    ref, cmp = EDACC(params, n, compiled=False), EDACC(params, n, compiled=True)
    state = dict(
        mode=np.array(data.draw(st.lists(st.sampled_from([int(x) for x in Mode]), min_size=n, max_size=n)), np.int8),
        time_in_mode=arr(0.0, 5.0, (0.5,)), integral=arr(-5.0, 5.0), v_ref_f=arr(0.0, 40.0, (np.nan,)),
        a_prev=arr(-5.0, 2.5, (np.nan,)), flat_hold=arr(-2.0, 0.0), gap_integral=arr(-50.0, 50.0),
        prev_gap=arr(0.0, 200.0, (np.nan, np.inf)), ref_gap=arr(0.0, 60.0, (np.nan,)))
    for c in (ref, cmp):
        c.fsm.mode, c.fsm.time_in_mode = state["mode"].copy(), state["time_in_mode"].copy()
        for name in STATE_ARRAYS:
            setattr(c, name, state[name].copy())
    for k in range(3):  # three steps: the kernel's updated state feeds the next one
        with np.errstate(invalid="ignore"):
            x = ref.step(m, dt)
        y = cmp.step(m, dt)
        for field in ("mode", "a_des", "engaged", "v_ref", "d_des", "d_min", "d_max"):
            assert_same(f"step {k}: {field}", getattr(y, field), getattr(x, field))
        assert_same(f"step {k}: time_in_mode", cmp.fsm.time_in_mode, ref.fsm.time_in_mode)
        for name in STATE_ARRAYS:
            assert_same(f"step {k}: {name}", getattr(cmp, name), getattr(ref, name))
        m.v = np.maximum(m.v + 0.1 * np.nan_to_num(x.a_des), 0.0)


# ============================================================================ the switch
SWITCH_PROBE = """
import json, sys
import numpy as np
from cosim.control.edacc import EDACC, Measurements
from cosim.control.params import ControllerParams
from cosim.control.plants import make_plant
from cosim.vehicle import jit
from cosim.vehicle.params import paper_car
n = 3
c, p = EDACC(ControllerParams(), n), make_plant("driveline", paper_car(), [0.0, 10.0, 20.0])
vs = []
for k in range(150):
    m = Measurements.free_road(n, p.v, 15.0, gap=np.array([8.0, 30.0, 200.0]), v_leader=np.full(n, 5.0))
    d = c.step(m, 0.1)
    vs.append(p.actuate(d.a_des, d.engaged, m.grade, m.flat, 0.1).v_next.tolist())
try:
    EDACC(ControllerParams(), n, compiled=True)
    forced = "ok"
except RuntimeError as e:
    forced = str(e)
print(json.dumps(dict(compiled=[c.compiled, p.compiled], numba="numba" in sys.modules, v=vs, forced=forced)))
"""


def _probe(env_extra):
    env = dict(os.environ, **env_extra)
    out = subprocess.run([sys.executable, "-c", SWITCH_PROBE], env=env, capture_output=True, text=True, timeout=300,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_cosim_no_numba_switch():
    off = _probe({"COSIM_NO_NUMBA": "1"})
    on = _probe({"COSIM_NO_NUMBA": "0"})
    assert off["compiled"] == [False, False] and not off["numba"]  # numpy path, numba never imported
    assert "COSIM_NO_NUMBA" in off["forced"]  # compiled=True refuses, naming the reason
    assert on["compiled"] == [True, True] and on["numba"] and on["forced"] == "ok"
    assert_same("v", np.array(on["v"]), np.array(off["v"]))
    assert np.array(on["v"])[-1].min() > 0.0  # the probe did move the cars (from rest, too)


@pytest.mark.parametrize("vl", [0.0, 1e-300, 2.2250738585e-313, 1e-3])
def test_brake_law_behind_a_creeping_leader_numpy_equals_kernel(vl):
    """In Brake at gap 0 behind a leader at v_l > 0 that does not brake (b_l = 0), the leader's
    stopping distance is inf: the numpy law computed v_l^2 / (2 b_l) = 0/0 = NaN where v_l^2
    underflows (v_l < 1e-154 m/s) and fell back to another law (-3.47 m/s^2), the kernel braked
    at -4.0 (v^2 / (2 * 0.5 m)).  Found by test_edacc_kernel's draws once the suite's modules moved
    Hypothesis's constants."""
    p = ControllerParams()
    out = []
    for compiled in (False, True):
        c = EDACC(p, 1, compiled=compiled)
        c.fsm.mode, c.fsm.time_in_mode = np.array([int(Mode.BRAKE)], np.int8), np.array([0.5])
        c.a_prev, c.ref_gap, c.prev_gap = np.array([-3.466666666666667]), np.array([0.1]), np.array([0.0])
        m = Measurements(v=np.array([2.0]), gap=np.array([0.0]), v_leader=np.array([vl]), v_set=np.array([5.0]),
                         v_limit=np.array([5.0]), next_limit=np.array([3.0]), next_limit_dist=np.array([0.0]),
                         grade=np.array([0.0]), flat=np.array([False]), set=np.array([True]), fault=np.array([False]))
        with np.errstate(invalid="ignore", divide="ignore"):
            out.append(c.step(m, 0.05).a_des[0])
    assert out[0] == pytest.approx(out[1], rel=1e-12)
    if vl < 1e-100:
        assert out[0] == pytest.approx(-4.0, rel=1e-12)  # v^2 / (2 * 0.5 m): the room floor, a stopped leader
