"""Tests written against the cosim/control survivors of mutation testing that the fourth session left
unsorted (docs/testing.md, "Mutation testing": "cosim/control survivors, sorted (fifth session)").

As in tests/test_mutation_kills.py, each test states behaviour against a reference that does not
come from the code under test (the law written out from its docstring or the paper, hand-computed
values, the plant's own recursion, the numba kernel for the numpy path and the unfused pair for the
fused step, an exact error message), and names no mutant.  All are SUMO-free and fast.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.control.edacc import EDACC, Measurements
from cosim.control.modes import Mode
from cosim.control.params import ControllerParams
from cosim.vehicle.jit import NUMBA_AVAILABLE

PATHS = [False, pytest.param(True, marks=pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba not importable"))]
PATH_IDS = ["numpy", "kernel"]


def _cruising(p: ControllerParams, v, v_set, integral, *, compiled: bool) -> EDACC:
    """An EDACC whose hosts have been in Cruise for a while (the PI acting, prefilter initialised)."""
    n = len(v)
    c = EDACC(p, n, compiled=compiled)
    c.fsm.mode[:] = int(Mode.CRUISE)
    c.fsm.time_in_mode[:] = 10.0
    c.integral[:] = integral
    c.v_ref_f[:] = v_set
    return c


# ============================================================================ the speed PI's anti-windup
@pytest.mark.parametrize("compiled", PATHS, ids=PATH_IDS)
def test_anti_windup_integrates_only_errors_that_leave_saturation(compiled):
    """Conditional integration (docs/controller.md, Cruise): the integrator of e = v_ref - v runs,
    I <- I + e dt, except where the PI is saturated and e would drive it further in: at the upper
    limit (a_cruise >= a_max, or the powertrain at full throttle: Measurements.full_load) for e > 0,
    at the lower limit (a_cruise <= a_min) for e < 0.  `full_load` None means "not at full load"
    (the field's comment), the same as all False.  The paper's gains (k_p = 0.473, k_I = 6.782, no
    prefilter: r = v_ref) make the values below easy to write out: a_cruise = k_p e + k_I I."""
    p = ControllerParams.paper()
    dt = 0.1
    v = np.full(7, 20.0)
    e = np.array([0.5, 0.5, -0.5, 0.5, -0.5, 0.5, -0.5])  # m/s
    integral = np.array([0.0, 0.0, 0.0, -1.0, -1.0, 1.0, 1.0])  # m
    full_load = np.array([False, True, True, False, False, False, False])
    a_cruise = p.kp * e + p.ki * integral  # m/s^2, written out
    # host: 0 free; 1 at full load, e > 0; 2 at full load, e < 0; 3 below a_min, e > 0; 4 below a_min,
    # e < 0; 5 above a_max, e > 0; 6 above a_max, e < 0
    assert list(a_cruise[3:5] <= p.a_min) == [True, True] and list(a_cruise[5:] >= p.a_max) == [True, True]
    assert np.all(np.abs(a_cruise[:3]) < p.a_max)
    frozen = np.array([False, True, False, False, True, True, False])
    frozen_no_flag = np.array([False, False, False, False, True, True, False])  # host 1 not at full load
    want = np.where(frozen, integral, integral + e * dt)
    want_no_flag = np.where(frozen_no_flag, integral, integral + e * dt)
    for flag, expected in ((full_load, want), (None, want_no_flag), (np.zeros(7, bool), want_no_flag)):
        c = _cruising(p, v, v + e, integral, compiled=compiled)
        m = Measurements.free_road(7, v, v + e, full_load=flag) if flag is not None else \
            Measurements.free_road(7, v, v + e)
        d = c.step(m, dt)
        assert list(d.mode) == [Mode.CRUISE] * 7
        np.testing.assert_allclose(c.integral, expected, rtol=0, atol=1e-12, err_msg=f"full_load={flag}")


# ============================================================================ the reference prefilter
def _first_step_a_des(p: ControllerParams, compiled, fused: bool = False) -> float:
    """a_des of the first step after engage of a host at 20 m/s set to 21 m/s (free road, dt 0.1 s)."""
    from cosim.control.fused import fuse
    from cosim.control.plants import make_plant
    from cosim.vehicle.params import paper_car

    c = EDACC(p, 1, compiled=compiled)
    c.engage()
    m = Measurements.free_road(1, 20.0, 21.0)
    if not fused:
        d = c.step(m, 0.1)
        assert d.mode.dtype == np.int8 and d.engaged.dtype == np.bool_  # Decision's dtypes, on both paths
        return float(d.a_des[0])
    f = fuse(c, make_plant("lag", paper_car(), np.array([20.0]), compiled=True))
    assert f is not None
    d, _ = f.step(m, 0.1)
    # the fused Decision has the unfused one's dtypes: hosts index with the engaged and fault masks
    assert d.mode.dtype == np.int8 and d.engaged.dtype == np.bool_ and d.fault.dtype == np.bool_
    return float(d.a_des[0])


@pytest.mark.parametrize("path", ["numpy", "kernel", "fused"])
def test_prefilter_acts_only_with_reference_filter_and_an_integral_gain(path):
    """The reference prefilter 1/(T_f s + 1), T_f = k_p / k_I (ControllerParams.reference_filter),
    re-initialised from v at engagement: the first step's reference is
    r = v_ref + (v - v_ref) exp(-dt / T_f), so a_des = k_p (v_ref - v)(1 - exp(-dt / T_f)).
    Without the filter (the paper's gains) or without an integral gain (no T_f) the PI sees v_ref
    itself: a_des = k_p (v_ref - v).  T_f = 0.5 s checks a time constant under 1 s."""
    if path != "numpy" and not NUMBA_AVAILABLE:
        pytest.skip("numba not importable")
    compiled, fused = path != "numpy", path == "fused"
    dv, dt = 1.0, 0.1
    cases = [
        (ControllerParams(), 1.0 - math.exp(-dt / (ControllerParams().kp / ControllerParams().ki))),
        (ControllerParams(kp=0.3, ki=0.6), 1.0 - math.exp(-dt / 0.5)),
        (ControllerParams.paper(), 1.0),  # reference_filter False
        (ControllerParams(ki=0.0), 1.0),  # no integral gain: no T_f
    ]
    for p, share in cases:
        a = _first_step_a_des(p, compiled, fused)
        assert a == pytest.approx(p.kp * dv * share, rel=1e-12, abs=1e-15), (p.kp, p.ki, p.reference_filter)


@pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba not importable")
def test_fused_step_refuses_a_controller_and_plant_of_different_sizes():
    from cosim.control.fused import FusedEDACC
    from cosim.control.plants import make_plant
    from cosim.vehicle.params import paper_car

    with pytest.raises(ValueError) as err:
        FusedEDACC(EDACC(ControllerParams(), 2, compiled=True), make_plant("lag", paper_car(), np.full(3, 20.0)))
    assert str(err.value) == "controller has 2 hosts, plant 3"


# ============================================================================ Flat, look-ahead
@pytest.mark.parametrize("compiled", PATHS, ids=PATH_IDS)
def test_flat_law_holds_for_flat_hold_then_ramps_also_under_a_second(compiled):
    """The Flat law (paper Sec. 4, docs/controller.md): hold the command the host had when Flat began
    (min(a_prev, 0)) for `flat_hold` seconds, then reduce it at `flat_jerk` to -flat_decel; on a free
    road nothing else acts (no leader: no emergency).  a(t) = max(a0 - j max(t - t_hold, 0), -b_flat),
    t the time in Flat (0 in the step that enters it).  Here t_hold = 0.5 s, a0 = -0.6 m/s^2."""
    p = ControllerParams(flat_hold=0.5)
    dt = 0.1
    c = EDACC(p, 1, compiled=compiled)
    c.fsm.mode[:] = int(Mode.CRUISE)
    c.fsm.time_in_mode[:] = 10.0
    c.a_prev[:] = -0.6
    c.v_ref_f[:] = 20.0
    m = Measurements.free_road(1, 20.0, 20.0, flat=True)
    for k in range(20):
        d = c.step(m, dt)
        assert d.mode[0] == Mode.FLAT
        want = max(-0.6 - p.flat_jerk * max(k * dt - p.flat_hold, 0.0), -p.flat_decel)
        assert d.a_des[0] == pytest.approx(want, abs=1e-12), k


def test_lookahead_profile_uses_the_planned_deceleration():
    """EDACC.lookahead: sqrt(v_n^2 + 2 b d) with b = limit_decel, for other values than the default
    1 m/s^2 (at 1 the factor 2 b and 2 / b agree)."""
    for b in (0.5, 2.0):
        m = Measurements.free_road(1, 20.0, 30.0, v_limit=25.0, next_limit=15.0, next_limit_dist=100.0)
        got = EDACC(ControllerParams(limit_decel=b), 1).lookahead(m)
        assert got[0] == pytest.approx(math.sqrt(15.0 ** 2 + 2.0 * b * 100.0), rel=1e-12)


# ============================================================================ plausibility checks
def _radar(v, gap, vl, **kw):
    return Measurements.free_road(1, v, 30.0, gap=gap, v_leader=vl, new_target=False, **kw)


@pytest.mark.parametrize("compiled", PATHS, ids=PATH_IDS)
def test_checks_off_raise_no_fault(compiled):
    """`plausibility = False`: the checks do not run, so a radar range that jumps 10 m between two
    steps for the same object (check_range_jump = 3 m) raises no Fault; with them on it does."""
    for on in (True, False):
        c = EDACC(ControllerParams(plausibility=on), 1, compiled=compiled)
        c.engage()
        c.step(_radar(20.0, 50.0, 20.0), 0.1)
        d = c.step(_radar(20.0, 60.0, 20.0), 0.1)
        assert bool(d.fault[0]) is on


@pytest.mark.parametrize("compiled", PATHS, ids=PATH_IDS)
def test_stuck_radar_faults_after_check_stuck_time(compiled):
    """The stuck-radar check by time (plausibility.py's docstring): bit-identical radar readings of a
    target for `check_stuck_time` seconds while the host drives faster than CHECK_MOVING (1 m/s).  A
    target moving with the host (v = v_l = 20 m/s, gap 40 m) never moves relative to it, so only the
    time check can see it: the first reading starts the track, and 2 s of identical readings later
    (20 steps of 0.1 s: step 21) the "stuck" check fails and Fault is raised.  Off (None): no fault."""
    from cosim.control.plausibility import CHECKS

    for t_stuck, first in ((2.0, 21), (None, None)):
        c = EDACC(ControllerParams(check_stuck_time=t_stuck), 1, compiled=compiled)
        c.engage()
        faults = [bool(c.step(_radar(20.0, 40.0, 20.0), 0.1).fault[0]) for _ in range(30)]
        got = faults.index(True) + 1 if any(faults) else None
        assert got == first, t_stuck
        if first is not None:
            assert all(faults[first - 1:])  # latched
            assert [CHECKS[i] for i in np.flatnonzero(c.checks.failed[:, 0])] == ["stuck"]


@pytest.mark.parametrize("compiled", PATHS, ids=PATH_IDS)
def test_limit_jump_check_below_one_metre_per_second(compiled):
    """check_limit_jump = 0.5 m/s: an unannounced change of the map's limit by 0.8 m/s faults, one of
    0.3 m/s does not, nor one of 0.8 m/s that the look-ahead announced (next_limit)."""
    base = 50 / 3.6
    for new, announced, fault in ((base + 0.8, False, True), (base + 0.3, False, False), (base + 0.8, True, False)):
        c = EDACC(ControllerParams(check_limit_jump=0.5), 1, compiled=compiled)
        c.engage()
        c.step(Measurements.free_road(1, 10.0, 30.0, v_limit=base, next_limit=new if announced else np.inf,
                                      next_limit_dist=50.0 if announced else np.inf), 0.1)
        d = c.step(Measurements.free_road(1, 10.0, 30.0, v_limit=new), 0.1)
        assert bool(d.fault[0]) is fault, (new - base, announced)


def test_legal_limit_takes_any_shape():
    """plausibility.legal_limit answers element by element for an array of any shape (a scalar, an
    empty group, a 2-D block): 50 km/h and 30 mph are legal values, 52 km/h is not, inf (no limit) is."""
    from cosim.control.plausibility import legal_limit

    kmh, mph = 1 / 3.6, 0.44704
    assert legal_limit(np.float64(50 * kmh)).shape == () and bool(legal_limit(np.float64(50 * kmh)))
    assert not bool(legal_limit(np.float64(52 * kmh)))
    empty = legal_limit(np.zeros(0))
    assert empty.shape == (0,) and empty.dtype == np.bool_
    grid = np.array([[50 * kmh, 52 * kmh], [np.inf, 30 * mph]])
    np.testing.assert_array_equal(legal_limit(grid), [[True, False], [True, True]])
    np.testing.assert_array_equal(legal_limit(grid, strict=False), [[True, True], [True, True]])


def test_kernel_refuses_literals_that_drift_from_the_modes_and_predicates(monkeypatch):
    """edacc_kernel.check_layout: the kernel's copies of the mode values and of the predicate order
    must equal modes.py's and fsm.py's; each kind of drift (a mode value, the order, the count) is
    refused with the one message."""
    from cosim.control import edacc_kernel as ek

    msg = "cosim/control/edacc_kernel.py: mode values or predicate order differ from modes.py/fsm.py"
    ek.check_layout()  # as shipped: consistent
    drifts = [("FLAT", ek.FLAT + 10), ("PREDICATE_ORDER", tuple(reversed(ek.PREDICATE_ORDER))),
              ("N_PREDICATES", ek.N_PREDICATES + 1)]
    for name, value in drifts:
        with monkeypatch.context() as mp:
            mp.setattr(ek, name, value)
            with pytest.raises(RuntimeError) as err:
                ek.check_layout()
            assert str(err.value) == msg, name


# ============================================================================ parameter type messages
@pytest.mark.parametrize("kw, want", [
    ({"use_leader": "yes"}, "controller parameter use_leader = 'yes': expected true or false"),
    ({"kp": "fast"}, "controller parameter kp = 'fast': expected a number"),  # after actuator_lag = None
    ({"kp": True}, "controller parameter kp = True: expected a number"),
    ({"kp": None}, "controller parameter kp = None: expected a number"),
    ({"kp": math.inf}, "controller parameter kp = inf: expected a finite number"),
    ({"jerk_limit": "fast"}, "controller parameter jerk_limit = 'fast': expected a number"),  # float | None
    ({"trail_law": 3}, "controller parameter trail_law = 3: expected a string"),
    ({"check_limit_jump": math.nan}, "controller parameter check_limit_jump = nan: expected a finite number"),
])
def test_parameter_type_messages_name_the_field_and_the_expected_type(kw, want):
    """check_field_types (its docstring): `bool` fields take a bool, `float` fields a finite real
    number that is not a bool, `str` fields a string, `X | None` fields also None, every field
    checked (also those after a None-valued one); the message is one line naming both."""
    with pytest.raises(ValueError) as err:
        ControllerParams(**kw)
    assert str(err.value) == want


def test_cacc_parameter_type_message():
    from cosim.control.cacc import CACCParams

    with pytest.raises(ValueError) as err:
        CACCParams(kd="0.7")
    assert str(err.value) == "CACCParams: kd = '0.7': expected a number"


# ============================================================================ plants
@pytest.mark.parametrize("kind", ["lag", "driveline"])
def test_make_plant_takes_the_callers_substep_and_path(kind):
    """make_plant builds the plant with the substep dt_plant and the numpy/kernel choice the caller
    gives (compiled=False is the numpy reference, which the fused step never takes over)."""
    from cosim.control.fused import fuse
    from cosim.control.plants import make_plant
    from cosim.vehicle.params import paper_car

    paths = [False, True] if NUMBA_AVAILABLE else [False]
    for compiled in paths:
        pl = make_plant(kind, paper_car(), np.array([20.0]), dt_plant=0.005, compiled=compiled)
        assert pl.compiled is compiled and pl.model.dt == 0.005
        ctrl = EDACC(ControllerParams(), 1, compiled=compiled)
        assert (fuse(ctrl, pl) is not None) is compiled


@pytest.mark.parametrize("dt", [0.01, 0.1], ids=["one-substep", "ten-substeps"])
def test_llc_brake_release_command_gives_the_needed_mean_torque(dt):
    """DrivelineLLC.command, Eq. 18 with the brake's lag inverted where the brake is released: with
    the present torque T0 above the torque t the step needs, the command c is such that the plant's
    brake torque over the step (per substep T <- c + (T - c) exp(-h / tau_b), its Heun stages the
    mean of both ends) averages t; also when the step is one substep (dt = dt_plant)."""
    from cosim.control.lower import DrivelineLLC
    from cosim.vehicle.driveline import DrivelinePlant
    from cosim.vehicle.params import paper_car

    veh = paper_car()

    def command(t0):
        plant = DrivelinePlant(veh, np.array([15.0]), dt=0.01)
        plant.brake[:] = t0
        llc = DrivelineLLC(veh, 1)
        llc.braking[:] = True
        return plant, llc.command(np.array([-1.0]), np.array([True]), plant, np.zeros(1), dt)[1][0]

    _, need = command(0.0)  # no torque to release: the command is the need itself
    t0 = 1.04 * need  # a little above: the command stays positive (not clipped at 0)
    plant, c = command(t0)
    assert 0.0 < c < need
    decay = math.exp(-plant.dt / veh.brake_time_constant)
    tb, total, n_sub = t0, 0.0, round(dt / plant.dt)
    for _ in range(n_sub):
        nxt = c + (tb - c) * decay
        total += 0.5 * (tb + nxt)
        tb = nxt
    assert total / n_sub == pytest.approx(need, rel=1e-9)


@pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba not importable: no kernel to compare with")
@pytest.mark.parametrize("case", ["force-under-1-N", "lock-up-downhill"])
def test_llc_numpy_equals_the_kernel_at_small_force_needs(case):
    """DrivelineLLC.command (the numpy reference) against the LLC kernel (cosim/control/llc_kernel.py,
    which mirrors it operation by operation) where the driveline efficiency's direction flips: a
    force need of 0.5 N (Eq. 17's T = F / eta for F >= 0, F eta below), and, in the step where the
    converter locks up downhill, a slipping side's need of -50 N (engine braking through the
    efficiency the other way).  Random states (tests/test_kernels.py) do not land there."""
    from test_kernels import assert_same

    from cosim.control import llc_kernel
    from cosim.control.lower import DrivelineLLC
    from cosim.vehicle import kernels
    from cosim.vehicle.driveline import (
        DrivelinePlant,
        effective_mass,
        kinematics,
        resistance,
    )
    from cosim.vehicle.params import phem_eu4_gasoline

    veh = phem_eu4_gasoline()  # a driveline efficiency below 1 (the paper car's is 1: no flip to see)
    assert veh.driveline_efficiency < 1.0
    flat = np.zeros(1, bool)
    gear = np.zeros(1, np.int64)
    if case == "force-under-1-N":
        v, dt, grade = np.array([15.0]), 0.0, np.zeros(1)  # dt = 0: the model is inverted at v itself
        R, r, _, _, coupled = kinematics(v, np.array([2]), veh, flat)
        gear = np.array([2])
        a_des = (0.5 - resistance(v, grade, veh, flat)) / effective_mass(R, r, coupled, veh)
    else:
        R1, r1, *_ = kinematics(np.array([5.0]), gear, veh, flat)
        v_launch = veh.engine.idle_speed * R1 * r1  # m/s, the converter couples above it
        v, dt, want = v_launch - 0.01, 0.1, 0.5
        v_mid = v + 0.5 * dt * want
        R, r, _, _, coupled = kinematics(v_mid, gear, veh, flat)
        assert coupled[0] and v[0] / (R[0] * r[0]) < veh.engine.idle_speed  # locking within the step
        m_slip = effective_mass(R, r, False, veh)
        f_flat = resistance(v_mid, np.zeros(1), veh, flat)
        grade = np.arcsin((-50.0 - m_slip * want - f_flat) / (veh.mass * veh.gravity))  # rad, downhill
        a_des = np.array([want])
    plant = DrivelinePlant(veh, v, dt=0.01)
    plant.gear[:] = gear
    llc = DrivelineLLC(veh, 1)
    engaged = np.ones(1, bool)
    th, br = llc.command(a_des, engaged, plant, grade, dt)
    assert th[0] > 0.0 and br[0] == 0.0  # the throttle acts (the case is not clipped away)
    th2, br2, braking = np.empty(1), np.empty(1), np.zeros(1, bool)
    eth, ew, etq, Rg = kernels.engine_arrays(veh)
    llc_kernel.llc_command(kernels.vehicle_record(veh, 0.01), eth, ew, etq, Rg, llc.band, a_des, engaged, plant.v,
                           plant.brake, plant.engine_torque, plant.gear, grade, plant.flat, braking, dt, th2, br2)
    assert_same("throttle", th2, th)
    assert_same("brake", br2, br)
