"""Tests written against the survivors of mutation testing (docs/testing.md, "Mutation testing").

Each test asserts behaviour of cosim/control or cosim/vehicle against a reference that does
not come from the code under test (a source file the code cites, an analytic result, a
definition from the paper or a textbook, the law written out again per host), with its
tolerance stated.  They name no mutants (mutmut renumbers them with every edit): they state
behaviour, so that they stay valid when the code is rewritten.  docs/testing.md lists the
survivors and why each is harmless.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.control.params import ControllerParams
from cosim.units import rpm
from cosim.vehicle import params as vp
from cosim.vehicle.engine import PHEM_DRAG_N_NORM, PHEM_DRAG_P_NORM


# ============================================================================ presets against their sources
def _veh_file() -> Path:
    """SUMO's own copy of the PHEMlight vehicle file the preset cites (eclipse-sumo is a dependency)."""
    import sumo

    return Path(sumo.SUMO_HOME) / "data" / "emissions" / "PHEMlight" / "PC_G_EU4.PHEMLight.veh"


def _read_veh(path: Path) -> tuple[dict[str, float], list[tuple[float, float]]]:
    """The .veh file's scalar entries ("c LABEL" line, value on the next line; first occurrence
    wins) and its drag table (rows "n_norm,pe_drag_norm" after the "c n_norm" header)."""
    lines = path.read_text().splitlines()
    scalars: dict[str, float] = {}
    for label, value in itertools.pairwise(lines):
        if label.startswith("c ") and not value.startswith("c"):
            try:
                scalars.setdefault(label[2:].strip(), float(value.strip().rstrip(",")))
            except ValueError:
                pass
    start = next(i for i, ln in enumerate(lines) if ln.startswith("c n_norm"))
    table = [tuple(float(x) for x in ln.split(",")[:2]) for ln in lines[start + 1:] if ln and not ln.startswith("c")]
    return scalars, table


@pytest.fixture(scope="module")
def veh():
    path = _veh_file()
    if not path.exists():
        pytest.skip(f"{path} not found")
    return _read_veh(path)


def test_phem_preset_is_the_phemlight_file(veh):
    """phem_eu4_gasoline() carries the numbers of PC_G_EU4.PHEMLight.veh (read here from SUMO's
    copy of the file), exactly where the preset says it takes them from there."""
    s, _ = veh
    p = vp.phem_eu4_gasoline()
    r = s["Wheel effective diameter [m]"] / 2.0
    # mass: vehicle + loading + a 75 kg driver (the EU convention the preset states)
    assert p.mass == s["Vehicle mass [kg]"] + s["Vehicle loading [kg]"] + 75.0
    assert p.drag_coefficient == s["Cd value [-]"]
    assert p.frontal_area == s["Cross sectional area [m^2]"]
    assert p.rolling_coefficient == s["Fr0"]
    assert p.wheel_radius == r
    assert p.engine_inertia == s["Engine rotational inertia [kg*m^2]"]
    assert p.transmission_inertia == s["Gearbox rotational inertia [kg*m^2]"]
    # "Wheels equivalent rotational inertia [kg] (= I_wheel/rdyn^2)": I_w = value * r^2
    assert p.wheel_inertia == pytest.approx(s["Wheels equivalent rotational inertia [kg] (= I_wheel/rdyn^2)"] * r * r,
                                            rel=1e-12)
    assert p.gearbox.final_drive == s["Axle ratio [-]"]
    gears = tuple(s[f"Gear {k}"] for k in range(1, 6))
    assert p.gearbox.ratios == gears and s["Gear 6"] == 0.0  # five gears, the sixth slot empty
    assert p.engine.idle_speed == pytest.approx(rpm(s["Engine idling speed [rpm]"]), rel=1e-12)
    # full-throttle upshift at the file's "fast driver" ratio rpm / rated rpm (0.768717, rounded to 0.769)
    rated = rpm(s["Engine rated speed [rpm]"])
    assert p.gearbox.upshift[1] / rated == pytest.approx(s["shift up at ratio rpm/rated rpm in actual gear greater than"],
                                                         abs=5e-4)
    # the map's peak power is the file's rated power, at its rated speed (1 % of the grid's resolution)
    w = np.linspace(0.5 * rated, 1.05 * rated, 2001)
    power = p.engine.full_load(w) * w
    assert power.max() == pytest.approx(s["Engine rated power [kW]"] * 1e3, rel=2e-3)
    assert w[np.argmax(power)] == pytest.approx(rated, rel=0.02)


def test_drag_curve_is_the_phemlight_table(veh):
    """The motoring curve's nodes are the .veh file's normalised drag-power table, row by row."""
    _, table = veh
    assert list(zip(PHEM_DRAG_N_NORM, PHEM_DRAG_P_NORM)) == table


@pytest.mark.parametrize("make", [vp.phem_eu4_gasoline, vp.paper_car], ids=["phem", "paper"])
def test_motoring_torque_is_the_drag_power_over_speed(make, veh):
    """At zero throttle the map gives the PHEMlight drag power / engine speed (Sec. "motoring"
    of cosim/vehicle/engine.py): P_drag = p_norm(n_norm) * P_rated, n_norm = (w - idle)/(rated - idle),
    recomputed here from the file's table; tolerance: bilinear interpolation on the 81-point speed
    grid between table nodes (0.5 N*m)."""
    _, table = veh
    p = make()
    eng = p.engine
    rated_power = (eng.full_load(eng.speed) * eng.speed).max()
    n_tab, p_tab = np.array(table).T
    # rated speed: where the map's full-load power peaks
    w_grid = np.linspace(eng.idle_speed, 0.9 * eng.max_speed, 4001)
    rated = w_grid[np.argmax(eng.full_load(w_grid) * w_grid)]
    w = np.linspace(1.2 * eng.idle_speed, 0.9 * eng.max_speed, 37)
    n_norm = (w - eng.idle_speed) / (rated - eng.idle_speed)
    want = np.interp(n_norm, n_tab, p_tab) * rated_power / w
    np.testing.assert_allclose(eng.motoring(w), want, atol=0.5)
    assert np.all(eng.motoring(w) < 0.0)


# ============================================================================ parameter ranges
# (field, a value just outside its range, the nearest value inside it): the ranges of
# ControllerParams' docstring comments (a time headway, a deceleration, a gain > 0; a gap,
# a gain, a dwell >= 0; a_min < 0 < a_max; flat_decel in (0, flat_emergency_decel]).
CONTROLLER_BOUNDS = [
    ("time_headway", 0.0, 1e-6),
    ("standstill_gap", -1e-6, 0.0),
    ("max_decel", 0.0, 1e-6),
    ("kp", -1e-6, 0.0),
    ("ki", -1e-6, 0.0),
    ("lam", 0.0, 1e-6),
    ("a_min", 0.0, -1e-6),
    ("a_max", 0.0, 1e-6),
    ("dwell", -1e-6, 0.0),
    ("flat_decel", 0.0, 1e-6),
    ("flat_decel", 3.0 + 1e-6, 3.0),  # flat_emergency_decel is 3.0
    ("min_gap_floor", -1e-6, 0.0),
    ("min_gap_floor", 5.0, 5.0 - 1e-6),  # below standstill_gap (5 m)
    ("radar_range", 0.0, 1e-6),
    ("actuator_lag", -1e-6, 0.0),
    ("jerk_limit", 0.0, 1e-6),
    ("leader_accel_filter", -1e-6, 0.0),
    ("leader_accel_bound", 0.0, 1e-6),
    ("cutin_recovery_rate", 0.0, 1e-6),
    ("cutin_gap_jump", 0.0, 1e-6),
    ("cutin_closing_tol", -1e-6, 0.0),
]


@pytest.mark.parametrize("name, bad, good", CONTROLLER_BOUNDS)
def test_controller_parameter_ranges_and_messages(name, bad, good):
    """A value just outside a parameter's range is refused with a message naming the parameter;
    the nearest value inside it is accepted (the boundary is where the docstring puts it)."""
    with pytest.raises(ValueError, match=name) as err:
        ControllerParams(**{name: bad})
    want = "jerk_limit must be positive" if name == "jerk_limit" else f"controller parameter {name} = {bad!r} is out of range"
    assert str(err.value) == want
    assert getattr(ControllerParams(**{name: good}), name) == good


def test_controller_parameter_type_message_and_the_small_standstill_gap():
    with pytest.raises(ValueError) as err:
        ControllerParams(time_headway="fast")
    assert str(err.value).startswith("controller parameter time_headway = 'fast': expected ")
    # min_gap_floor must stay below a standstill gap under 1 m too (the 1e-9 is only for a 0 m gap)
    with pytest.raises(ValueError, match="min_gap_floor"):
        ControllerParams(standstill_gap=0.5, min_gap_floor=0.7)
    assert ControllerParams(standstill_gap=0.5, min_gap_floor=0.4).min_gap_floor == 0.4


def test_gearbox_checks_and_their_messages():
    from cosim.vehicle.params import Gearbox

    pos = "gearbox: ratios and final drive must be positive"
    for kw in ({"ratios": ()}, {"ratios": (3.0, 0.0)}, {"ratios": (3.0, -1.0)}, {"ratios": (3.0,), "final_drive": 0.0}):
        with pytest.raises(ValueError) as err:
            Gearbox(**{"final_drive": 3.5, **kw})
        assert str(err.value) == pos
    fall = "gearbox: ratios must fall from first gear to top gear"
    for ratios in ((3.0, 3.0), (3.0, 3.5), (3.0, 2.0, 2.5)):
        with pytest.raises(ValueError) as err:
            Gearbox(ratios=ratios, final_drive=3.5)
        assert str(err.value) == fall
    assert Gearbox(ratios=(3.0,), final_drive=0.5).final_drive == 0.5  # any positive axle ratio
    assert Gearbox(ratios=(1e-3,), final_drive=3.5).n_gears == 1


def test_min_gap_floor_may_be_anything_non_negative_without_a_standstill_gap():
    assert ControllerParams(standstill_gap=0.0, min_gap_floor=3.0).min_gap_floor == 3.0
    assert ControllerParams(standstill_gap=0.0, min_gap_floor=0.0).min_gap_floor == 0.0


def test_controller_choices_are_named_in_their_messages():
    with pytest.raises(ValueError, match="trail_law.*'rajamani' or 'pid'.*'fast'"):
        ControllerParams(trail_law="fast")
    assert ControllerParams(trail_law="pid").trail_law == "pid"
    assert ControllerParams(jerk_limit=None).jerk_limit is None
    with pytest.raises(ValueError, match="unknown controller 'xcc'.*edacc, acc, cc"):
        ControllerParams.for_controller("xcc")


def test_controller_variants():
    """for_controller (its docstring): edacc has every function; acc loses Speed_Limit, Flat and the
    cut-in handling (the paper's ACC, its CTH law at full gain on every cut-in); cc also the leader."""
    want = {"edacc": (True, True, True, True), "acc": (True, False, False, False), "cc": (False, False, False, False)}
    for name, (leader, limit, flat, cut_in) in want.items():
        p = ControllerParams.for_controller(name, time_headway=2.0)
        assert (p.use_leader, p.use_speed_limit, p.use_flat, p.cut_in_handling) == (leader, limit, flat, cut_in), name
        assert p.time_headway == 2.0  # keywords pass through
    paper = ControllerParams.paper(time_headway=1.2)
    assert (paper.kp, paper.ki, paper.reference_filter, paper.time_headway) == (0.473, 6.782, False, 1.2)  # Eq. 13


def test_default_pi_gains_place_a_triple_pole():
    """The default gains put all three poles of tau s^3 + s^2 + k_p s + k_I at -1/(3 tau), tau = 0.5 s
    (cosim/control/params.py's derivation), checked here with numpy's polynomial roots."""
    p = ControllerParams()
    roots = np.roots([0.5, 1.0, p.kp, p.ki])
    np.testing.assert_allclose(roots, -2.0 / 3.0, atol=1e-4)


def test_actuator_lag_for_the_plant():
    """for_plant fills actuator_lag from the plant only where it was not given; lag reads None as 0."""
    assert ControllerParams().lag == 0.0
    assert ControllerParams().for_plant(0.5).actuator_lag == 0.5
    assert ControllerParams(actuator_lag=0.2).for_plant(0.5).actuator_lag == 0.2
    assert ControllerParams(actuator_lag=0.2).lag == 0.2
    assert ControllerParams().with_(dwell=1.0).dwell == 1.0


# ---------------------------------------------------------------------------- vehicle ranges
@pytest.mark.parametrize("name, bad, good", [
    ("mass", 0.0, 1e-3), ("drag_coefficient", 0.0, 1e-6), ("frontal_area", 0.0, 1e-6),
    ("wheel_radius", 0.0, 1e-6), ("length", 0.0, 1e-6),
    ("rolling_coefficient", -1e-9, 0.0), ("engine_inertia", -1e-9, 0.0),
    ("transmission_inertia", -1e-9, 0.0), ("wheel_inertia", -1e-9, 0.0),
    ("driveline_efficiency", 0.0, 1.0), ("driveline_efficiency", 1.0 + 1e-9, 1e-6),
])
def test_vehicle_parameter_ranges_and_messages(name, bad, good):
    """Positive sizes, non-negative resistances and inertias, an efficiency in (0, 1]: a value just
    outside is refused naming the vehicle and the field, the nearest one inside is accepted."""
    from dataclasses import replace

    base = vp.paper_car()
    with pytest.raises(ValueError, match=f"vehicle paper-car: {name} must"):
        replace(base, **{name: bad})
    assert getattr(replace(base, **{name: good}), name) == good


@pytest.mark.parametrize("mass, ok", [(800.0, True), (2000.0, True), (799.9, False), (2000.1, False)])
def test_frontal_area_eq3_holds_on_its_closed_range(mass, ok):
    """Paper Eq. 3, A_F = 1.6 + 0.00056 (m - 765) m^2, for 800 <= m <= 2000 kg only."""
    if ok:
        assert vp.frontal_area_wong(mass) == pytest.approx(1.6 + 0.00056 * (mass - 765.0), rel=1e-12)
    else:
        with pytest.raises(ValueError, match="800 kg <= m <= 2000 kg"):
            vp.frontal_area_wong(mass)


def test_paper_car_is_inside_the_papers_ranges():
    """Sec. 3.1 / Eq. 2-4: m in 800-2000 kg, C_d in 0.3-0.4, A_F from Eq. 3 (2.0116 m^2 at 1500 kg),
    C_r of a passenger tyre on asphalt (Wong Table 1.1: 0.013-0.015), a lossless driveline (Eq. 16)."""
    p = vp.paper_car()
    assert 800.0 <= p.mass <= 2000.0 and 0.3 <= p.drag_coefficient <= 0.4
    assert p.frontal_area == pytest.approx(1.6 + 0.00056 * (p.mass - 765.0), rel=1e-12)
    assert p.frontal_area == pytest.approx(2.0116, abs=1e-4)
    assert 0.013 <= p.rolling_coefficient <= 0.015 and p.driveline_efficiency == 1.0
    # its gearbox: PHEMlight's ratios, shift speeds at the same fractions of its own rated speed
    phem = vp.phem_eu4_gasoline()
    assert p.gearbox.ratios == phem.gearbox.ratios and p.gearbox.final_drive == phem.gearbox.final_drive
    w = np.linspace(p.engine.idle_speed, p.engine.max_speed, 4001)
    rated = w[np.argmax(p.engine.full_load(w) * w)]
    rated_phem = rpm(5565.0)
    for mine, theirs in ((p.gearbox.upshift, phem.gearbox.upshift), (p.gearbox.downshift, phem.gearbox.downshift)):
        np.testing.assert_allclose(np.array(mine) / rated, np.array(theirs) / rated_phem, rtol=2e-3)


def test_max_brake_torque_and_drag_constant():
    """mu m g r_eff (the tyres' limit) and C_ad = rho A_F C_d / 2 (Eq. 2), from their definitions."""
    p = vp.paper_car()
    assert p.max_brake_torque == pytest.approx(0.9 * 1500.0 * 9.80665 * 0.30, rel=1e-12)
    assert p.c_ad == pytest.approx(0.5 * 1.225 * p.frontal_area * 0.35, rel=1e-12)


def test_presets_by_name_and_single_gear():
    assert vp.preset("paper-car").name == "paper-car"
    assert vp.preset("phem-eu4-gasoline").name == "phem-eu4-gasoline"
    with pytest.raises(ValueError, match="unknown vehicle preset 'x'.*paper-car, phem-eu4-gasoline"):
        vp.preset("x")
    p = vp.paper_car()
    for k in (1, p.gearbox.n_gears):
        one = vp.single_gear(p, k)
        assert one.gearbox.ratios == (p.gearbox.ratios[k - 1],) and one.name == f"paper-car-gear{k}"
        assert one.gearbox.source == f"gear {k} of paper-car"  # every parameter names its source
    for k in (0, p.gearbox.n_gears + 1):
        with pytest.raises(ValueError, match=f"gear must be 1..{p.gearbox.n_gears}"):
            vp.single_gear(p, k)


def test_launch_speed_is_idle_through_first_gear():
    """The converter slips below idle_speed * R_1 * r_eff, R_1 = 1 / (ratio_1 * final drive)."""
    p = vp.phem_eu4_gasoline()
    assert vp.launch_speed(p) == pytest.approx(rpm(798.0) / (3.6298 * 4.0826) * 0.6064 / 2, rel=1e-12)


# ============================================================================ CACC: one host, by hand
def _cacc_reference(p, st, v, gap, vl, v_set, v_limit, set_, fault, rx_value, rx_age, dt, a_meas):
    """One step of cosim/control/cacc.py's law for ONE host, written out in scalar Python from the
    module docstring (Ploeg 2011's filter u_k = B u_{k-1} + (1 - B) r_k, B = exp(-dt/h); the
    cosim additions: cruise term, safety brake, clipping, degradation).  st: dict of the state
    (u, v_prev, h, degraded, engaged_time), updated in place.  Returns (mode, a_des, d_des, d_min,
    degraded, a_ff, h)."""
    from cosim.control.modes import Mode

    engaged = set_ and not fault
    has = math.isfinite(gap) and gap <= p.radar_range
    st["engaged_time"] = st["engaged_time"] + dt if engaged else 0.0
    degraded = engaged and st["engaged_time"] > p.timeout + 1e-9 and not rx_age <= p.timeout + 1e-9
    h_target = (p.degraded_time_headway or p.time_headway) if degraded else p.time_headway
    h = min(max(h_target, st["h"] - p.headway_rate * dt), st["h"] + p.headway_rate * dt)
    vl_d = vl if has else v
    closing2 = max(v * v - vl_d * vl_d, 0.0)
    d_des = p.standstill_gap + h * v
    d_min = p.min_gap_floor + p.reaction_time * v + closing2 / (2.0 * p.max_decel)
    if a_meas is None:
        a_meas = 0.0 if math.isnan(st["v_prev"]) else (v - st["v_prev"]) / dt
    v_ref = min(v_set, v_limit)
    a_ff = (0.0 if math.isnan(rx_value) else rx_value) if has and not degraded else 0.0
    r_speed = max(p.speed_gain * (v_ref - v), -p.comfort_decel)
    if has:
        r = min(p.kp * (gap - d_des) + p.kd * (vl - v - h * a_meas) + a_ff, r_speed)
    else:
        r = r_speed
    beta = math.exp(-dt / h)
    u = beta * st["u"] + (1.0 - beta) * r
    too_close = has and gap < d_min
    if too_close:
        room = max(gap - 0.5 * p.min_gap_floor, 0.5)
        u = min(u, -max(v * v - vl * vl, 0.0) / (2.0 * room), 0.0)
    u = min(max(u, p.a_min), p.a_max)
    if engaged:
        mode = Mode.BRAKE if too_close else (Mode.TRAIL if has else Mode.CRUISE)
    else:
        mode = Mode.STANDBY if set_ else Mode.OFF
    st.update(u=u if engaged else 0.0, v_prev=v, h=h if engaged else p.time_headway, degraded=degraded)
    return int(mode), (u if engaged else math.nan), d_des, d_min, degraded, a_ff, h


@pytest.mark.parametrize("params", [
    {}, {"degraded_time_headway": 1.2, "headway_rate": 0.5, "timeout": 0.25},
    {"time_headway": 0.8, "kp": 0.3, "kd": 0.9, "speed_gain": 0.5, "comfort_decel": 2.0, "radar_range": 80.0, "min_gap_floor": 3.0,
         "reaction_time": 0.5, "max_decel": 6.0, "a_min": -3.0, "a_max": 1.5, "standstill_gap": 4.0},
], ids=["default", "degrading", "other-values"])
@pytest.mark.parametrize("given_a", [False, True], ids=["a-differenced", "a-measured"])
def test_cacc_step_equals_the_law_written_out_per_host(params, given_a):
    """CACC.step on 12 hosts with random sensor values, SET/Fault, beacons of random age and a
    stretch without beacons, over 60 steps, against the scalar reference above; 1e-12 relative
    (the same operations in another order)."""
    from cosim.control.cacc import CACC, CACCParams
    from cosim.control.edacc import Measurements
    from cosim.v2v import Received

    p = CACCParams(**params)
    n, dt = 12, 0.1
    rng = np.random.default_rng(20261214)
    c = CACC(p, n)
    states = [{"u": 0.0, "v_prev": math.nan, "h": p.time_headway, "degraded": False, "engaged_time": 0.0} for _ in range(n)]
    v = rng.uniform(0.0, 30.0, n)
    prev_deg = np.zeros(n, bool)
    seen = set()
    for k in range(60):
        gap = np.where(rng.random(n) < 0.15, np.inf, rng.uniform(0.5, 170.0, n))
        gap = np.where(rng.random(n) < 0.1, p.radar_range, gap)  # exactly at the range: still seen
        vl = np.where(np.isfinite(gap), rng.uniform(0.0, 35.0, n), np.nan)
        # exactly at d_min (CACC.distances' operations; it does not depend on h): not yet too close
        at_d_min = p.min_gap_floor + p.reaction_time * v + np.maximum(v * v - vl * vl, 0.0) / (2.0 * p.max_decel)
        gap = np.where(np.isfinite(gap) & (rng.random(n) < 0.1), at_d_min, gap)
        set_ = rng.random(n) < 0.9
        fault = rng.random(n) < 0.05
        age = rng.choice([0.05, 0.1, 0.2, 0.3, 0.31, 0.5, np.inf], n)
        if 20 <= k < 30:
            age = np.full(n, np.inf)  # V2V silent: every engaged host degrades
        value = np.where(np.isfinite(age), rng.uniform(-4.0, 2.0, n), np.nan)
        a_meas = rng.uniform(-3.0, 2.0, n) if given_a else None
        m = Measurements.free_road(n, v, rng.uniform(5.0, 35.0, n), gap=gap, v_leader=vl,
                                   v_limit=np.where(rng.random(n) < 0.3, 12.0, np.inf), set=set_, fault=fault)
        d = c.step(m, dt, Received(value, age, np.isfinite(age)), a_meas=a_meas)
        for i in range(n):
            want = _cacc_reference(p, states[i], v[i], gap[i], vl[i], m.v_set[i], m.v_limit[i], bool(set_[i]),
                                   bool(fault[i]), value[i], age[i], dt, None if a_meas is None else a_meas[i])
            got = (int(d.mode[i]), d.a_des[i], d.d_des[i], d.d_min[i], bool(d.degraded[i]), d.a_ff[i],
                   d.time_headway[i])
            assert got[0] == want[0] and got[4] == want[4], (k, i, got, want)
            assert d.mode.dtype == np.int8  # Decision.mode: int8 Mode values
            np.testing.assert_allclose(got[1:4] + got[5:], want[1:4] + want[5:], rtol=1e-12, atol=1e-12,
                                       err_msg=f"step {k}, host {i}")
            seen.add(got[0])
        assert np.array_equal(d.went_degraded, d.degraded & ~prev_deg)
        assert np.array_equal(d.recovered, ~d.degraded & prev_deg & m.set & ~m.fault)
        assert np.array_equal(d.engaged, m.set & ~m.fault) and np.all(d.d_max == p.radar_range)
        np.testing.assert_array_equal(d.v_ref, np.minimum(m.v_set, m.v_limit))
        prev_deg = d.degraded
        v = np.maximum(v + dt * np.nan_to_num(d.a_des), 0.0)
    assert len(seen) == 5  # OFF, Standby, Cruise, Trail, Brake all occurred


@pytest.mark.parametrize("kw", [
    {"time_headway": 0.0}, {"standstill_gap": -1e-9}, {"kp": 0.0}, {"kd": 0.0}, {"timeout": 0.0},
    {"degraded_time_headway": 0.0}, {"headway_rate": 0.0}, {"speed_gain": 0.0}, {"comfort_decel": 0.0},
    {"radar_range": 0.0}, {"min_gap_floor": -1e-9}, {"reaction_time": -1e-9}, {"max_decel": 0.0},
    {"a_min": 0.0}, {"a_max": 0.0}, {"kp": math.inf}, {"time_headway": math.nan},
])
def test_cacc_parameter_ranges(kw):
    """Each CACCParams field refuses the first value outside its range (and non-finite or non-numeric
    values), naming the field; the nearest value inside is accepted."""
    from cosim.control.cacc import CACCParams

    (name, bad), = kw.items()
    with pytest.raises(ValueError, match=f"CACCParams: {name} = "):
        CACCParams(**kw)
    if isinstance(bad, float) and math.isfinite(bad):
        good = {"a_min": -1e-9}.get(name, bad + 1e-9)
        assert getattr(CACCParams(**{name: good}), name) == good
    assert CACCParams(degraded_time_headway=None).with_(kp=0.5).kp == 0.5


# ============================================================================ small interfaces the suite did not reach
@pytest.mark.parametrize("law", ["rajamani", "pid"])
@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "kernel"])
def test_engage_starts_at_equilibrium_without_a_coasting_pulse(compiled, law):
    """EDACC.engage: the first step already leaves Standby for the table's mode and its law acts,
    from a fresh PI: a host at v = v_set (Cruise) or at gap = d_des behind a leader at its own
    speed (Trail) gets a_des = 0 (no coasting pulse, no kick from an old integrator or prefilter,
    no stale spacing integral of the PID law, no jerk limit from an old command).  (The speed
    PI's integrator is also re-initialised by the Standby -> Cruise transition itself, so that
    engage's reset of it is not observable: docs/testing.md lists it.)"""
    from cosim.control.edacc import EDACC, Measurements
    from cosim.control.modes import Mode

    p = ControllerParams(trail_law=law, pid_ki=0.02)  # the PID law with its integral term acting
    v = 20.0
    d_des = p.standstill_gap + p.time_headway * v
    # the second host's set speed is above its leader's speed: it follows (Trail)
    m = Measurements.free_road(2, v, np.array([v, v + 5.0]), gap=np.array([np.inf, d_des]),
                               v_leader=np.array([np.nan, v]))
    c = EDACC(p, 2, compiled=compiled)
    # stale state, as after an earlier engagement: engage() must clear it
    c.integral[:] = 3.0
    c.v_ref_f[:] = 5.0
    c.a_prev[:] = -2.0
    c.gap_integral[:] = 7.0
    c.engage()
    assert np.all(c.fsm.mode == Mode.STANDBY) and np.all(c.fsm.time_in_mode >= p.dwell)
    d = c.step(m, 0.1)
    assert list(d.mode) == [Mode.CRUISE, Mode.TRAIL]
    np.testing.assert_allclose(d.a_des, 0.0, atol=1e-12)
    assert d.engaged.all()


def test_plants_take_an_overridden_speed_and_report_their_lag():
    """set_speed (the world overrode the speed) becomes the state, never negative; d_min's actuator
    lag is the lag plant's tau (Eq. 12) and none for the driveline (its brake lag is in reaction_time)."""
    from cosim.control.plants import LagVehicle, make_plant
    from cosim.kinds import plant_lag

    car = vp.paper_car()
    for kind in ("driveline", "lag"):
        pl = make_plant(kind, car, [10.0, 20.0], tau=0.7)
        pl.set_speed(np.array([-1.0, 12.5]))
        np.testing.assert_array_equal(pl.v, [0.0, 12.5])
        np.testing.assert_array_equal(pl.model.v, [0.0, 12.5])
        pl.model.set_speed([-3.0, 4.0])
        np.testing.assert_array_equal(pl.v, [0.0, 4.0])
    assert plant_lag("driveline", 0.7) == 0.0 and make_plant("driveline", car, [1.0]).actuator_lag == 0.0
    assert plant_lag("lag", 0.7) == 0.7 and LagVehicle(car, [1.0], tau=0.7).actuator_lag == 0.7
    assert make_plant("lag", car, [1.0], tau=0.7).actuator_lag == 0.7  # make_plant passes tau on
    with pytest.raises(ValueError, match="plant must be one of .*'driveline'.*'lag'.*not 'rail'"):
        make_plant("rail", car, [1.0])


def test_driveline_output_is_the_force_balance():
    """output(t, x, u, p) (python-control's nlsys convention): the acceleration rhs integrates, the
    engine speed v / (R r) (idle below the launch speed) and the map's torque there; checked
    against Eq. 16 written out here for one gear."""
    from cosim.vehicle.driveline import DrivelineParams, output, rhs

    car = vp.without_engine_lag(vp.paper_car())  # torque algebraic in the map: x = [v, brake torque]
    gear = np.array([1, 1, 0])  # 0-based: 2nd, 2nd, 1st
    flat = np.array([False, True, False])
    v = np.array([15.0, 15.0, 0.5])  # the last one below the launch speed: converter slips
    x = np.stack([v, np.array([0.0, 100.0, 0.0])])
    u = np.stack([np.array([0.4, 0.4, 0.2]), np.zeros(3), np.array([0.0, 0.03, 0.0])])
    prm = DrivelineParams(car, gear, flat)
    out = output(0.0, x, u, prm)
    np.testing.assert_array_equal(out["a"], rhs(0.0, x, u, prm)[0])
    r = np.where(flat, 0.30 * 0.98, 0.30)
    R = 1.0 / (np.array(car.gearbox.ratios)[gear] * car.gearbox.final_drive)
    w = np.maximum(v / (R * r), car.engine.idle_speed)
    assert v[2] / (R[2] * r[2]) < car.engine.idle_speed  # the slipping case is one
    np.testing.assert_allclose(out["engine_speed"], w, rtol=1e-12)
    np.testing.assert_allclose(out["engine_torque"], car.engine.torque_at(u[0], w), rtol=1e-12)
    # Eq. 16 for the two coupled hosts (eta = 1 for the paper car)
    k = slice(0, 2)
    cr = np.where(flat, 0.015 * 1.75, 0.015)[k]
    m, g, th = car.mass, 9.80665, u[2][k]
    m_eff = m + (car.engine_inertia + car.transmission_inertia) / (R[k] * r[k]) ** 2 + car.wheel_inertia / r[k] ** 2
    f = (out["engine_torque"][k] / (R[k] * r[k]) - car.c_ad * v[k] ** 2 - cr * m * g * np.cos(th) - m * g * np.sin(th)
         - x[1][k] / r[k])
    np.testing.assert_allclose(out["a"][k], f / m_eff, rtol=1e-12)


def test_coast_acceleration_and_brake_command_limits():
    """coast_acceleration is Eq. 16 at throttle 0, brakes off (the flat tyre's extra rolling
    resistance included); rhs limits the brake command to [0, what the tyres transmit], which a
    flat tyre lowers to 60 % (FlatTyre.brake_factor)."""
    from cosim.vehicle.driveline import DrivelineParams, coast_acceleration, rhs

    car = vp.without_engine_lag(vp.paper_car())  # torque algebraic in the map: x = [v, brake torque]
    v = np.array([25.0, 25.0, 8.0])
    gear = np.array([4, 4, 1])
    flat = np.array([False, True, False])
    grade = np.array([0.0, 0.0, -0.02])
    a = coast_acceleration(v, grade, gear, flat, car)
    # by hand: motoring torque through the gear, minus road load, over m_eff (eta = 1)
    r = np.where(flat, 0.30 * 0.98, 0.30)
    R = 1.0 / (np.array(car.gearbox.ratios)[gear] * car.gearbox.final_drive)
    w = v / (R * r)
    assert np.all(w > car.engine.idle_speed)
    cr = np.where(flat, 0.015 * 1.75, 0.015)
    m, g = car.mass, 9.80665
    road = car.c_ad * v * v + cr * m * g * np.cos(grade) + m * g * np.sin(grade)
    m_eff = m + (car.engine_inertia + car.transmission_inertia) / (R * r) ** 2 + car.wheel_inertia / r ** 2
    want = (car.engine.motoring(w) / (R * r) - road) / m_eff
    np.testing.assert_allclose(a, want, rtol=1e-12)
    assert a.shape == v.shape and a[1] < a[0] < 0.0  # the flat tyre slows the car more

    tb = np.array([500.0, 500.0, 500.0])
    x = np.stack([v, tb])
    big = 1e6
    u = np.stack([np.zeros(3), np.array([-100.0, big, big]), grade])
    prm = DrivelineParams(car, gear, flat)
    dtb = rhs(0.0, x, u, prm)[1]
    tau_b = car.brake_time_constant
    limit = 0.9 * m * g * 0.30  # mu m g r_eff
    np.testing.assert_allclose(dtb, [(0.0 - 500.0) / tau_b, (0.6 * limit - 500.0) / tau_b, (limit - 500.0) / tau_b],
                               rtol=1e-12)


def test_free_road_measurements():
    """Measurements.free_road: arrays of length n of their documented types (float m/s, m, rad;
    bool flags), no leader (gap inf, v_leader NaN), no limit (inf), level road, SET on, no fault or
    flat tyre; a keyword overrides one field, broadcast; integer speeds become floats."""
    from cosim.control.edacc import Measurements

    m = Measurements.free_road(3, 20, 25, gap=50.0)
    floats = ("v", "gap", "v_leader", "v_set", "v_limit", "next_limit", "next_limit_dist", "grade")
    for name in floats:
        a = getattr(m, name)
        assert isinstance(a, np.ndarray) and a.shape == (3,) and a.dtype == np.float64, name
    for name in ("flat", "set", "fault"):
        a = getattr(m, name)
        assert isinstance(a, np.ndarray) and a.shape == (3,) and a.dtype == np.bool_, name
    assert np.all(m.v == 20.0) and np.all(m.v_set == 25.0) and np.all(m.gap == 50.0)
    assert np.all(np.isnan(m.v_leader)) and np.all(np.isinf(m.v_limit)) and np.all(np.isinf(m.next_limit))
    assert np.all(np.isinf(m.next_limit_dist)) and np.all(m.grade == 0.0)
    assert m.set.all() and not m.flat.any() and not m.fault.any()
    m.v[0] = 1.0  # each field is its own array (no shared broadcast memory)
    assert m.v[1] == 20.0


def test_njit_compiles_with_numpys_error_model_and_the_cache():
    """cosim.vehicle.jit.njit: a numba dispatcher (where numba is importable), cached on disk unless
    cache=False, usable bare or with arguments, and with numpy's error model: 1/0 is inf, not
    ZeroDivisionError (the numpy reference code's semantics)."""
    from cosim.vehicle import jit

    if not jit.NUMBA_AVAILABLE:
        pytest.skip("numba not importable")
    from numba.core.dispatcher import Dispatcher

    def inv(x):
        return 1.0 / x

    for f in (jit.njit(inv), jit.njit(cache=True)(inv), jit.njit(inv, cache=False), jit.njit(cache=False)(inv)):
        assert isinstance(f, Dispatcher)
        assert f(0.0) == math.inf and f(4.0) == 0.25
    for cached in (jit.njit(inv), jit.njit(cache=True)(inv)):
        assert type(cached._cache).__name__ != "NullCache"  # on-disk cache
    for uncached in (jit.njit(inv, cache=False), jit.njit(cache=False)(inv)):
        assert type(uncached._cache).__name__ == "NullCache"


def test_njit_without_a_writable_cache_compiles_uncached(monkeypatch):
    """Where numba cannot cache (a read-only install, no home: numba raises RuntimeError when the
    cached dispatcher is made), njit compiles without the cache, still with numpy's error model."""
    from cosim.vehicle import jit

    if not jit.NUMBA_AVAILABLE:
        pytest.skip("numba not importable")
    import numba

    real = numba.njit

    def no_cache_dir(*args, **kw):
        if kw.get("cache"):
            raise RuntimeError("cannot cache function: no locator available")
        return real(*args, **kw)

    monkeypatch.setattr(numba, "njit", no_cache_dir)

    def inv(x):
        return 1.0 / x

    f = jit.njit(inv)
    assert type(f._cache).__name__ == "NullCache"
    assert f(0.0) == math.inf and f(2.0) == 0.5


def test_source_salt_is_the_hash_of_the_module_sources():
    """source_salt: the sha256 of the named modules' source files, in order, read independently
    here; an unknown module is an ImportError naming it."""
    import hashlib
    import importlib.util

    from cosim.vehicle import jit

    names = ("cosim.vehicle.kernels", "cosim.control.llc_kernel")
    h = hashlib.sha256()
    for name in names:
        h.update(Path(importlib.util.find_spec(name).origin).read_bytes())
    assert jit.source_salt(*names) == h.hexdigest()
    assert jit.source_salt(*names[::-1]) != h.hexdigest()
    with pytest.raises(ImportError, match="no source for cosim.no_such_module"):
        jit.source_salt("cosim.no_such_module")


def test_phem_efficiency_is_inside_gillespies_range():
    """The PHEMlight preset's driveline efficiency is not in the .veh file; the preset cites
    Gillespie ch. 2 (manual/automatic gearbox plus axle, 0.8-0.95): a lossless 1.0 is outside it."""
    assert 0.8 <= vp.phem_eu4_gasoline().driveline_efficiency <= 0.95


def test_engine_map_shape_message():
    from cosim.vehicle.engine import EngineMap

    with pytest.raises(ValueError, match=r"torque must have shape \(throttle, speed\) = \(2, 3\), got \(3, 2\)"):
        EngineMap(np.array([0.0, 1.0]), np.array([0.0, 1.0, 2.0]), np.zeros((3, 2)), 1.0, 2.0, "test")


@pytest.mark.parametrize("kind", ["lag", "driveline"])
def test_plants_default_substep_follows_the_lag_solution(kind):
    """The plants' default substep (dt_plant = 0.01 s, of the classes and of make_plant) integrates the motion within the controller
    step.  Lag plant: from rest at a_des = 1 m/s^2, v(t) = a (t - tau (1 - exp(-t/tau))) (Eq. 12,
    exact), 1e-9; driveline: the LLC never exceeds a_des, so the speed after 2 s is at most
    2 m/s (+5 %: the mid-step inversion), and at least half of it (converter lock-up at the
    launch, an actuator lag; without substeps the car would not move at all)."""
    from cosim.control.plants import PLANT_TYPES, make_plant

    for pl in (PLANT_TYPES[kind](vp.paper_car(), [0.0, 0.0]), make_plant(kind, vp.paper_car(), [0.0, 0.0])):
        _accelerate_and_check(pl, kind)


def _accelerate_and_check(pl, kind):
    for _ in range(20):
        act = pl.actuate(np.ones(2), np.ones(2, bool), np.zeros(2), np.zeros(2, bool), 0.1)
    t, tau = 2.0, 0.5
    if kind == "lag":
        np.testing.assert_allclose(act.v_next, t - tau * (1.0 - math.exp(-t / tau)), rtol=1e-9)
    else:
        assert np.all((act.v_next > 1.0) & (act.v_next <= 2.1)), act.v_next


# ============================================================================ a scenario block's CACC
def test_cacc_from_controller_takes_the_blocks_spacing_sensing_and_limits():
    """CACCParams.from_controller (its docstring): h, d0, the safety brake's d_min terms, the
    radar range, the comfort deceleration and the limits are the block's ControllerParams (the
    EDACC host's); the cruise term's k_v is the EDACC's cruise gain k_p; Ploeg's gains and the
    timeout are CACCParams' own defaults (0.2, 0.7, 0.3 s) unless given.  Every value here is
    different from both classes' defaults, so a field taken from the wrong place shows."""
    from cosim.control.cacc import CACCParams

    p = ControllerParams(time_headway=1.1, standstill_gap=4.0, kp=0.9, comfort_decel=1.2, radar_range=120.0,
                         min_gap_floor=2.5, reaction_time=0.4, max_decel=4.5, a_min=-4.0, a_max=2.0)
    c = CACCParams.from_controller(p)
    assert (c.time_headway, c.standstill_gap, c.speed_gain, c.comfort_decel, c.radar_range) == (1.1, 4.0, 0.9, 1.2,
                                                                                                120.0)
    assert (c.min_gap_floor, c.reaction_time, c.max_decel, c.a_min, c.a_max) == (2.5, 0.4, 4.5, -4.0, 2.0)
    assert (c.kp, c.kd, c.timeout, c.degraded_time_headway, c.headway_rate) == (0.2, 0.7, 0.3, None, 0.2)
    # the block's cacc table and v2v timeout override, and may override a shared field too
    c = CACCParams.from_controller(p, kp=0.3, kd=0.6, timeout=0.5, degraded_time_headway=1.4, time_headway=0.6)
    assert (c.kp, c.kd, c.timeout, c.degraded_time_headway, c.time_headway) == (0.3, 0.6, 0.5, 1.4, 0.6)
    assert c.standstill_gap == 4.0 and c.speed_gain == 0.9


# ============================================================================ the lag plant's numpy path
def _lag_speed(t, v0, a0, u, tau):
    """Eq. 12 with u held from t = 0, integrated exactly: v(t) = v0 + u t + (a0 - u) tau (1 - e^(-t/tau))."""
    return v0 + u * t + (a0 - u) * tau * (1.0 - math.exp(-t / tau))


def test_lag_plant_brakes_to_a_stop_and_stays_at_rest():
    """LagPlant (the numpy model, Eq. 12): braking at u = -4 m/s^2 from 2 m/s, the speed follows the
    exact lag solution until it reaches zero (at t ~ 0.93 s, from 4 - 4 t - 2 e^(-2 t) = 0), then the car
    stands: v = 0 exactly (never negative, no creep), and at rest the acceleration is 0, not the
    braking command (a car held by its brakes does not accelerate)."""
    from cosim.vehicle.driveline import LagPlant

    pl = LagPlant(vp.paper_car(), [2.0, 2.0], dt=0.01, tau=0.5)
    pl.advance(np.array([-4.0, -4.0]), 0.0, 0.5)
    np.testing.assert_allclose(pl.v, _lag_speed(0.5, 2.0, 0.0, -4.0, 0.5), rtol=1e-12)
    assert np.all(pl.a < 0)
    pl.advance(np.array([-4.0, -4.0]), 0.0, 1.5)  # past the stop at 0.93 s
    np.testing.assert_array_equal(pl.v, [0.0, 0.0])
    np.testing.assert_array_equal(pl.a, [0.0, 0.0])
    pl.advance(np.array([-4.0, -1.0]), 0.0, 1.0)  # still braking: still at rest
    np.testing.assert_array_equal(pl.v, [0.0, 0.0])
    np.testing.assert_array_equal(pl.a, [0.0, 0.0])
    # and it drives off again from rest: the lag solution from v = 0, a = 0
    pl.advance(np.array([1.0, 1.0]), 0.0, 1.0)
    np.testing.assert_allclose(pl.v, _lag_speed(1.0, 0.0, 0.0, 1.0, 0.5), rtol=1e-12)
    # a substep that ends exactly at v = 0 (a = u = -4 m/s^2 held: v_next = 0.04 - 4 * 0.01 = 0.0 to the
    # last bit) also leaves the car at rest with a = 0, not still braking
    pl = LagPlant(vp.paper_car(), [0.04], dt=0.01, tau=0.5)
    pl.a[:] = -4.0
    pl.advance(np.array([-4.0]), 0.0, 0.01)
    assert pl.v[0] == 0.0 and pl.a[0] == 0.0


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "kernel"])
def test_lag_vehicle_follows_a_des_engaged_and_coasts_on_the_road_load(compiled):
    """LagVehicle.actuate (both paths): an engaged host follows a_des through Eq. 12 exactly; a host
    not engaged coasts with u = -F_road / m, F_road = c_ad v^2 + C_r m g cos(theta) + m g sin(theta)
    (Eq. 2 and 4 and the grade, written out here from the parameters, C_r x rolling_factor with a
    flat tyre).  The lag plant has no gearbox, engine or brake: the actuation reports gear 0, NaN
    engine speed and throttle, and zero brake torque."""
    from cosim.control.plants import LagVehicle

    car = vp.paper_car()
    pl = LagVehicle(car, [20.0, 20.0, 20.0], tau=0.5, compiled=compiled)
    grade = np.array([0.0, 0.03, 0.0])
    flat = np.array([False, False, True])
    v, m, g = 20.0, car.mass, car.gravity
    c_ad = 0.5 * car.air_density * car.frontal_area * car.drag_coefficient
    cr = np.array([car.rolling_coefficient, car.rolling_coefficient, car.rolling_coefficient * car.flat.rolling_factor])
    u_coast = -(c_ad * v * v + cr * m * g * np.cos(grade) + m * g * np.sin(grade)) / m
    engaged = np.array([True, False, False])
    act = pl.actuate(np.full(3, 1.5), engaged, grade, flat, 0.01)  # one substep: u held over it
    expected = [_lag_speed(0.01, v, 0.0, 1.5, 0.5)] + [_lag_speed(0.01, v, 0.0, u, 0.5) for u in u_coast[1:]]
    np.testing.assert_allclose(act.v_next, expected, rtol=1e-12)
    np.testing.assert_allclose(pl.v, expected, rtol=1e-12)
    np.testing.assert_allclose(pl.model.coast_input(grade), -(c_ad * pl.v ** 2 + cr * m * g * np.cos(grade)
                                                            + m * g * np.sin(grade)) / m, rtol=1e-12)
    np.testing.assert_array_equal(pl.model.flat, flat)
    np.testing.assert_array_equal(act.gear, [0, 0, 0])
    assert np.all(np.isnan(act.engine_speed)) and np.all(np.isnan(act.throttle))
    np.testing.assert_array_equal(act.brake_torque, [0.0, 0.0, 0.0])


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "kernel"])
def test_driveline_actuation_reports_the_start_of_the_step(compiled):
    """DrivelineVehicle.actuate (both paths): the actuator columns are those at the start of the step
    (docs: the log's convention, cosim.control.plants): the brake torque, the engine speed and the
    1-based gear the plant had before it advanced, and the flat-tyre flag is taken into the plant."""
    from cosim.control.plants import DrivelineVehicle

    pl = DrivelineVehicle(vp.paper_car(), [15.0, 15.0], compiled=compiled)
    flat = np.array([False, True])
    for a_des in (-3.0, -3.0, 1.0):  # braking builds brake torque through its lag, then releases it
        before = pl.model.brake.copy(), pl.model.engine_speed.copy(), pl.model.gear.copy()
        act = pl.actuate(np.full(2, a_des), np.ones(2, bool), np.zeros(2), flat, 0.1)
        np.testing.assert_array_equal(act.brake_torque, before[0])
        np.testing.assert_array_equal(act.engine_speed, before[1])
        np.testing.assert_array_equal(act.gear, before[2] + 1)
        np.testing.assert_array_equal(pl.model.flat, flat)
        assert np.all(act.gear >= 1)
    assert np.all(act.brake_torque > 0)  # the last step started with the brakes still applied


def test_without_engine_lag_is_the_same_car_named_for_it():
    """without_engine_lag: the paper's driveline (instantaneous engine torque) of the same car, every
    other parameter unchanged; its name says so (the name labels the preset in logs and test ids)."""
    import dataclasses

    for make in (vp.paper_car, vp.phem_eu4_gasoline):
        p = make()
        q = vp.without_engine_lag(p)
        assert q.engine_lag is None and p.engine_lag is not None
        assert q.name == p.name + "-no-engine-lag"
        assert dataclasses.replace(q, name=p.name, engine_lag=p.engine_lag) == p


def test_table_check_messages_are_exactly_one_line():
    """_check_table's refusal of duplicate priorities is the one line the docs quote, nothing around it."""
    from cosim.control import fsm
    from cosim.control.modes import Mode

    with pytest.raises(ValueError, match=r"^state machine: priorities must be unique$"):
        fsm._check_table(fsm.TABLE + (fsm.Transition(fsm._m(Mode.CRUISE), Mode.TRAIL, "set", 0),))


def test_cacc_safety_brake_close_in_keeps_its_room_floor():
    """The CACC's safety brake within a few metres (gap - floor/2 between 0.5 m and 1.5 m, the host a
    little faster than its leader): the kinematic term -(v^2 - v_l^2) / (2 max(gap - floor/2, 0.5)),
    against the scalar reference law above, one step from rest of the filter."""
    from cosim.control.cacc import CACC, CACCParams
    from cosim.control.edacc import Measurements
    from cosim.v2v import Received

    p = CACCParams()
    gap = np.array([1.2, 1.6, 2.0, 2.4, 0.9])
    v = np.array([3.0, 3.0, 2.5, 3.5, 2.0])
    vl = v - np.array([0.5, 0.3, 0.4, 0.8, 0.2])
    n, dt = gap.size, 0.1
    c = CACC(p, n)
    m = Measurements.free_road(n, v, np.full(n, 30.0), gap=gap, v_leader=vl)
    d = c.step(m, dt, Received(np.zeros(n), np.full(n, 0.05), np.ones(n, bool)), a_meas=np.zeros(n))
    for i in range(n):
        st = {"u": 0.0, "v_prev": math.nan, "h": p.time_headway, "degraded": False, "engaged_time": 0.0}
        want = _cacc_reference(p, st, v[i], gap[i], vl[i], 30.0, math.inf, True, False, 0.0, 0.05, dt, 0.0)
        assert int(d.mode[i]) == want[0]
        assert d.a_des[i] == pytest.approx(want[1], rel=1e-12, abs=1e-12)
    room = np.maximum(gap - 0.5 * p.min_gap_floor, 0.5)
    np.testing.assert_allclose(d.a_des, np.maximum(-(v * v - vl * vl) / (2.0 * room), p.a_min), rtol=1e-12)


def test_rhs_state_follows_the_engine_model():
    """rhs/output (nlsys convention, docs/model.md): without an engine lag the state is [v, T_br] and dx
    has those two rows; with the lag the state needs the engine torque as a third row, and a
    two-row state is refused with the one line that says so."""
    from cosim.vehicle.driveline import DrivelineParams, output, rhs

    gear, flat = np.array([2]), np.array([False])
    u = (np.array([0.3]), np.array([0.0]), np.array([0.0]))
    no_lag = DrivelineParams(vp.without_engine_lag(vp.paper_car()), gear, flat)
    dx = rhs(0.0, np.array([[15.0], [0.0]]), u, no_lag)
    assert dx.shape == (2, 1)
    dx3 = rhs(0.0, np.array([[15.0], [0.0], [0.0]]), u, no_lag)  # a third row is accepted, and stays 0
    assert dx3.shape == (3, 1) and dx3[2, 0] == 0.0 and np.array_equal(dx3[:2], dx)
    lagged = DrivelineParams(vp.paper_car(), gear, flat)
    msg = r"^a vehicle with an engine lag has the state x = \[v, brake_torque, engine_torque\]$"
    for f in (rhs, output):
        with pytest.raises(ValueError, match=msg):
            f(0.0, np.array([[15.0], [0.0]]), u, lagged)


@pytest.mark.parametrize("make", [vp.paper_car, vp.phem_eu4_gasoline])
def test_llc_holds_a_stopped_car_with_the_brake(make):
    """DrivelineLLC at standstill: a car at rest does not roll back on its road load (rolling resistance
    is static friction there), so the coast-down boundary is 0 m/s^2, and any a_des below it by more
    than the hysteresis band (0.05 m/s^2) is the brake side, with the throttle at 0 (a car that
    waits at a stop is held by its brakes, it does not creep against them)."""
    from cosim.control.lower import DrivelineLLC
    from cosim.vehicle.driveline import DrivelinePlant

    car = make()
    plant = DrivelinePlant(car, [0.0, 0.0, 0.0])
    llc = DrivelineLLC(car, 3)
    throttle, brake = llc.command(np.array([-0.1, -0.5, -2.0]), np.ones(3, bool), plant, np.zeros(3), 0.1)
    assert np.all(brake[1:] > 0.0), brake  # (at -0.1 the nominal road load, C_r g ~ 0.1 m/s^2, may suffice)
    np.testing.assert_array_equal(throttle, [0.0, 0.0, 0.0])


def test_stopping_decel_is_d_min_solved_for_the_deceleration():
    """edacc.stopping_decel (the Flat law's kinematic term), against its docstring's formula worked by
    hand: b = (v^2 - v_l^2) / (2 (gap - floor/2 - T v)), T = reaction_time + actuator lag, the room
    at least 0.5 m; 0 where the host is not faster; NaN without a leader.  Floor 2 m, T = 0.3 + 0.5 s."""
    from cosim.control.edacc import stopping_decel

    p = ControllerParams(actuator_lag=0.5)
    assert (p.min_gap_floor, p.reaction_time, p.lag) == (2.0, 0.3, 0.5)
    v = np.array([20.0, 20.0, 20.0, 10.0, 20.0, 5.0])
    vl = np.array([10.0, 10.0, 10.0, 12.0, np.nan, 0.0])
    gap = np.array([40.0, 18.0, 10.0, 30.0, np.inf, 12.0])
    want = [-300.0 / (2 * 23.0),  # room 40 - 1 - 0.8 * 20 = 23 m
            -300.0 / (2 * 1.0),  # room 18 - 1 - 16 = 1 m
            -300.0 / (2 * 0.5),  # 10 - 1 - 16 < 0.5: the floor of the room
            0.0,  # slower than the leader: no kinematic braking
            np.nan,  # no leader
            -25.0 / (2 * 7.0)]  # room 12 - 1 - 0.8 * 5 = 7 m, a stopped leader
    got = stopping_decel(v, vl, gap, p)
    np.testing.assert_allclose(got, want, rtol=1e-12)


@pytest.mark.parametrize("make", [vp.paper_car, vp.phem_eu4_gasoline])
def test_llc_lock_up_step_keeps_at_least_the_coupled_share_of_a_des(make):
    """The LLC's lock-up step (tests/test_driveline.py bounds it from above: never more than a_des) from
    below: the throttle held is the slipping side's inversion (engine at idle, the decoupled mass
    m_slip = m_eff without I_e / (R r)^2), which gives a_des while the converter slips; once it locks
    up the same engine torque drives the heavier coupled car (m_coupled), at a_des m_slip / m_coupled.
    So the step's mean acceleration is at least a_des m_slip / m_coupled (0.82 for the paper car, 0.56
    for the PHEMlight car in 1st gear), less 0.005 for the road load's change within the step."""
    from cosim.control.lower import DrivelineLLC
    from cosim.vehicle.driveline import DrivelinePlant, effective_mass

    car = vp.without_engine_lag(make())
    R, r = car.gearbox.R[0], car.wheel_radius
    share = float(effective_mass(R, r, False, car) / effective_mass(R, r, True, car))
    v_lock = float(vp.launch_speed(car))
    v0 = np.linspace(0.0, v_lock + 0.6, 400)
    n, lowest = v0.size, np.inf
    for grade in (-0.05, 0.0, 0.05):
        for a in np.linspace(0.5, 2.45, 14):
            plant = DrivelinePlant(car, v0, dt=0.01)
            plant.gear[:] = 0
            g = np.full(n, grade)
            th, br = DrivelineLLC(car, n).command(np.full(n, a), np.ones(n, bool), plant, g, 0.1)
            plant.advance(th, br, g, 0.1)
            locked = (v0 < v_lock) & (plant.v > v_lock)
            if locked.any():
                lowest = min(lowest, float(((plant.v - v0)[locked] / 0.1 / a).min()))
    assert share - 0.005 <= lowest <= 1.0, (share, lowest)


def test_leader_accel_is_the_filtered_difference_quotient():
    """edacc.leader_accel against its docstring: (v_l(k) - v_l(k-1)) / dt through a first-order low-pass
    of time constant T_a (weight w = 1 - e^(-dt/T_a) on the new value; T_a = 0: w = 1); 0 without both
    readings or where |quotient| exceeds leader_accel_bound (a bound reached exactly still counts)."""
    from cosim.control.edacc import leader_accel

    p = ControllerParams(leader_accel_filter=0.2, leader_accel_bound=4.0)
    dt = 0.5
    w = 1.0 - math.exp(-dt / 0.2)
    a_prev = np.array([0.5, 0.5, 0.5, 0.5, -1.0, 0.3])
    vl_prev = np.array([10.0, np.nan, 10.0, 10.0, 10.0, 8.0])
    vl = np.array([9.0, 9.0, np.nan, 13.0, 12.0, 6.0])
    # quotients: -2, NaN, NaN, 6 (beyond 4: a new target), 4 (the bound exactly), -4 (the bound exactly)
    want = [0.5 + w * (-2.0 - 0.5), 0.0, 0.0, 0.0, -1.0 + w * (4.0 + 1.0), 0.3 + w * (-4.0 - 0.3)]
    np.testing.assert_allclose(leader_accel(a_prev, vl_prev, vl, dt, p), want, rtol=1e-12)
    # T_a = 0: no filter, the quotient itself
    p0 = ControllerParams(leader_accel_filter=0.0, leader_accel_bound=4.0)
    np.testing.assert_allclose(leader_accel(a_prev, vl_prev, vl, dt, p0), [-2.0, 0.0, 0.0, 0.0, 4.0, -4.0],
                               rtol=1e-12)


def test_following_decel_is_the_brake_laws_kinematics_by_hand():
    """edacc.following_decel (the Brake law's kinematic term, docs/controller.md, Brake) against its
    docstring's two conditions worked by hand: floor 2 m (f2 = 1 m), T = reaction_time + lag = 0.3 + 0.2 s.
    b_stop = v^2 / (2 (gap - f2 - T v + v_l^2 / (2 b_l))), b_match = b_l + dv1^2 / (2 (gap - f2 - (v - v_l) T
    - b_l T^2 / 2)), dv1 = v - v_l + b_l T; b_match counts where the speeds match while the leader still
    moves; rooms at least 0.5 m."""
    from cosim.control.edacc import following_decel

    p = ControllerParams(actuator_lag=0.2)
    assert (p.min_gap_floor, p.reaction_time + p.lag) == (2.0, 0.5)
    cases = [  # (v, vl, gap, b_l, b by hand)
        # leader holding its speed: its stopping distance is infinite, b_stop = 0; the match:
        # dv1 = 10, room 50 - 1 - 10 * 0.5 = 44 m
        (20.0, 10.0, 50.0, 0.0, 100.0 / (2 * 44.0)),
        # leader braking at 4: it stops (10 - 4 t_m < 0) before the speeds would match: b_stop,
        # room 30 - 1 - 0.5 * 20 + 100 / 8 = 31.5 m
        (20.0, 10.0, 30.0, 4.0, 400.0 / (2 * 31.5)),
        # leader braking at 0.5, still moving at the match: dv1 = 10 + 0.25, room 40 - 1 - 5 - 0.0625,
        # b_match = 0.5 + 10.25^2 / (2 * 33.9375) = 2.048 > b_stop = 900 / (2 * 424) = 1.061
        (30.0, 20.0, 40.0, 0.5, 0.5 + 10.25 ** 2 / (2 * 33.9375)),
        # a stopped leader (no stopping distance): b_stop, room 30 - 1 - 0.5 * 10 = 24 m
        (10.0, 0.0, 30.0, 0.0, 100.0 / (2 * 24.0)),
        # too close: the match's room is its floor of 0.5 m
        (20.0, 10.0, 5.0, 0.0, 100.0 / (2 * 0.5)),
        # a slow leader (1 m/s) braking at 0.5 stops first: its 1 m of stopping distance counts,
        # room 20 - 1 - 5 + 1 = 15 m
        (10.0, 1.0, 20.0, 0.5, 100.0 / (2 * 15.0)),
        # a stopped leader 7 m ahead: room 7 - 1 - 5 = 1 m (between the floor 0.5 m and 1.5 m)
        (10.0, 0.0, 7.0, 0.0, 100.0 / (2 * 1.0)),
        # a faster leader holding its speed: no braking
        (10.0, 15.0, 30.0, 0.0, 0.0),
        # a faster leader braking at 2: dv1 = max(-2 + 1, 0) = 0, no match to come: b_stop,
        # room 30 - 1 - 5 + 144 / 4 = 60 m
        (10.0, 12.0, 30.0, 2.0, 100.0 / (2 * 60.0)),
        # a small closing speed, dv1 = 0.5 + 0.25 = 0.75 m/s, the match (t_m = 23.7 s, leader at 7.7 m/s)
        # needs more than b_stop (0.527): room 10 - 1 - 0.25 - 0.0625 = 8.6875 m
        (20.0, 19.5, 10.0, 0.5, 0.5 + 0.75 ** 2 / (2 * 8.6875)),
        # b_l = 1: dv1 = 10.5, room 20 - 1 - 5 - 0.125 = 13.875 m, b_match = 4.97 at t_m = 3.1 s (leader
        # still at 16.9 m/s) > b_stop = 900 / (2 * 204) = 2.2
        (30.0, 20.0, 20.0, 1.0, 1.0 + 10.5 ** 2 / (2 * 13.875)),
        # b_l = 0.8: b_match = 1.532 would come at t_m = 14.7 s, after the leader stopped (12.5 s): b_stop,
        # room 80 - 1 - 10 + 62.5 = 131.5 m
        (20.0, 10.0, 80.0, 0.8, 400.0 / (2 * 131.5)),
    ]
    v, vl, gap, b_l, b = (np.array(c) for c in zip(*cases))
    np.testing.assert_allclose(following_decel(v, vl, gap, b_l, p), -b, rtol=1e-12)


@pytest.mark.parametrize("make", [vp.paper_car, vp.phem_eu4_gasoline])
def test_llc_lock_up_step_downhill_at_a_small_a_des(make):
    """Lock-up steps downhill (grade -5 % and -8 %) at a small a_des (0.05-0.4 m/s^2), where the slipping
    side's demand m_slip a_des + F_road is negative (gravity pulls harder than a_des asks): the LLC still
    gives finite commands, a throttle in [0, 1], a brake torque >= 0, and never both pedals."""
    from cosim.control.lower import DrivelineLLC
    from cosim.vehicle.driveline import DrivelinePlant

    car = vp.without_engine_lag(make())
    v_lock = float(vp.launch_speed(car))
    v0 = np.linspace(0.0, v_lock + 0.6, 400)
    n, locked = v0.size, 0
    for grade in (-0.08, -0.05):
        for a in (0.05, 0.1, 0.2, 0.3, 0.4):
            plant = DrivelinePlant(car, v0, dt=0.01)
            plant.gear[:] = 0
            g = np.full(n, grade)
            th, br = DrivelineLLC(car, n).command(np.full(n, a), np.ones(n, bool), plant, g, 0.1)
            assert np.all(np.isfinite(th) & np.isfinite(br))
            assert np.all((th >= 0.0) & (th <= 1.0) & (br >= 0.0)) and not np.any((th > 0.0) & (br > 0.0))
            plant.advance(th, br, g, 0.1)
            locked += int(((v0 < v_lock) & (plant.v > v_lock)).sum())
    assert locked >= 10, locked  # steps that do lock up


def test_distances_by_hand():
    """EDACC.distances (paper Sec. 3.1, docs/controller.md Sec. 1) worked by hand, lag 0.5 s:
    d_des = d0 + h v; d_min = floor + (t_r + lag) v + (v^2 - v_l^2)+ / (2 b_max) (the closing-speed
    term only where the host is faster; a missing leader counts as one at the host's speed);
    d_max = max(d_des + margin, d0 + h_max v, d_des + (v^2 - v_l^2)+ / (2 b_comfort))."""
    from cosim.control.edacc import EDACC

    p = ControllerParams(actuator_lag=0.5)
    d0, h, floor, T, b, margin, h_max, bc = 5.0, 1.5, 2.0, 0.8, 4.9, 10.0, 3.0, 1.5
    assert (p.standstill_gap, p.time_headway, p.min_gap_floor, p.reaction_time + p.lag, p.max_decel,
            p.max_gap_margin, p.max_headway, p.comfort_decel) == (d0, h, floor, T, b, margin, h_max, bc)
    v = np.array([20.0, 20.0, 20.0, 2.0, 0.0])
    vl = np.array([10.0, 25.0, np.nan, 1.0, 0.0])
    c2 = np.array([300.0, 0.0, 0.0, 3.0, 0.0])  # (v^2 - v_l^2)+
    d_des, d_min, d_max = EDACC(p, 5).distances(v, vl)
    np.testing.assert_allclose(d_des, d0 + h * v, rtol=1e-12)
    np.testing.assert_allclose(d_min, floor + T * v + c2 / (2 * b), rtol=1e-12)
    want_max = np.maximum.reduce([d0 + h * v + margin, d0 + h_max * v, d0 + h * v + c2 / (2 * bc)])
    np.testing.assert_allclose(d_max, want_max, rtol=1e-12)
    # which term is the largest, case by case: closing (20 vs 10: 35 + 100 = 135 > 65 > 45), the 3-s
    # headway (65 > 45), the margin at low speed (8 + 10 = 18 > 11 and > 8 + 1)
    np.testing.assert_allclose(d_max[[0, 1, 3, 4]], [135.0, 65.0, 18.0, 15.0], rtol=1e-12)


def test_flat_emergency_behind_a_leader_holding_its_speed_by_hand():
    """Behind a leader that holds its speed (measured deceleration b_l = 0) the Brake law's term
    following_decel is the speed-matching deceleration b = (v - v_l)+^2 / (2 (gap - floor/2 - T (v - v_l)+)),
    the room at least 0.5 m, T = 0.3 + 0.2 s (a stopped leader: the stopping distance v^2 / (2 (gap -
    floor/2 - T v))); flat_emergency: that deceleration where it is beyond flat_emergency_decel
    (3 m/s^2), else the Flat law's own command (no leader, or no closing: no need)."""
    from cosim.control.edacc import flat_emergency, following_decel

    p = ControllerParams(actuator_lag=0.2)
    v = np.array([20.0, 20.0, 10.0, 20.0, 20.0])
    vl = np.array([10.0, 10.0, 12.0, np.nan, 0.0])
    gap = np.array([30.0, 10.0, 20.0, np.inf, 45.0])
    # rooms: 30 - 1 - 5 = 24; 10 - 1 - 5 = 4; no closing; no leader; 45 - 1 - 10 = 34
    want = [-100.0 / 48.0, -100.0 / 8.0, 0.0, 0.0, -400.0 / 68.0]
    with np.errstate(invalid="ignore"):
        a_m = following_decel(v, vl, gap, 0.0, p)
    np.testing.assert_allclose(a_m, want, rtol=1e-12)
    a_flat = np.full(5, -1.5)
    # beyond 3 m/s^2: hosts 1 (12.5) and 4 (5.9); host 0 needs 2.08 (< 3): the Flat law's own -1.5
    np.testing.assert_allclose(flat_emergency(a_flat, a_m, p), [-1.5, -12.5, -1.5, -1.5, -400.0 / 68.0], rtol=1e-12)
    # NaN (no reading) counts as no need
    assert flat_emergency(np.array([-1.5]), np.array([np.nan]), p)[0] == -1.5
    # a room between the floor 0.5 m and 1.5 m: gap 7 m, 7 - 1 - 5 = 1 m
    assert following_decel(np.array([20.0]), np.array([10.0]), np.array([7.0]), 0.0, p)[0] == pytest.approx(-50.0, rel=1e-12)
    # exactly at the threshold the Flat law's own command still holds
    assert flat_emergency(np.array([-1.5]), np.array([-3.0]), p)[0] == -1.5


@pytest.mark.parametrize("make", [vp.paper_car, vp.phem_eu4_gasoline])
def test_llc_brake_counts_the_engine_torque_decaying_over_the_step(make):
    """Eq. 18 (corrected) with the engine lag (docs: lower.py): braking just after the throttle, the engine
    torque T still above the motoring torque T_m decays towards it at the rate q = w (k1 + k2 w)
    (EngineLag.rate), and the brake command counts its mean over the step, T_m + (T - T_m) (1 - e^-x) / x,
    x = q dt.  Reference: that mean with the exact exponential (the LLC uses a Pade form, within 0.1 %
    for x <= 1), the rest of Eq. 18 from the model's own force functions at the mid-step speed."""
    from cosim.control.lower import DrivelineLLC
    from cosim.vehicle.driveline import DrivelinePlant, effective_mass, kinematics, resistance, tractive_force

    car = make()
    v0 = np.array([10.0, 15.0, 20.0])
    plant = DrivelinePlant(car, v0)
    plant.gear[:] = [1, 2, 3]
    plant.engine_torque[:] = 120.0  # N*m: the throttle was open until now
    a_des, dt = -2.0, 0.1
    llc = DrivelineLLC(car, 3)
    th, br = llc.command(np.full(3, a_des), np.ones(3, bool), plant, np.zeros(3), dt)
    v = v0 + 0.5 * dt * a_des
    flat = np.zeros(3, bool)
    R, r, _, w_e, coupled = kinematics(v, plant.gear, car, flat)
    t_m = car.engine.motoring(w_e)
    x = w_e * (car.engine_lag.k1 + car.engine_lag.k2 * w_e) * dt
    assert np.all(x <= 1.0)
    t_mean = t_m + (120.0 - t_m) * (1.0 - np.exp(-x)) / x
    f_act = tractive_force(t_mean, R, r, coupled, car)
    want = r * (f_act - resistance(v, 0.0, car, flat) - effective_mass(R, r, coupled, car) * a_des)
    assert np.all(th == 0.0) and np.all(want > 0.0)
    # 0.1 % of the engine's share of the brake torque: the Pade form's error
    np.testing.assert_allclose(br, want, atol=1e-3 * float(np.max(np.abs(r * tractive_force(120.0 - t_m, R, r, coupled,
                                                                                          car)))))


def test_llc_pedal_hysteresis_and_interlock_at_rest():
    """DrivelineLLC's pedal logic (lower.py's docstring) at standstill, where the coast boundary is 0: a
    car asked to drive off (a_des = 0.5) gets throttle and no brake; once braking, a_des inside the
    hysteresis band (0 +- 0.05 m/s^2) keeps the brake side, above it releases it; and the interlock
    keeps the throttle at 0 while any brake torque is left (here 0.5 N*m), so never both pedals."""
    from cosim.control.lower import DrivelineLLC
    from cosim.vehicle.driveline import DrivelinePlant

    car = vp.paper_car()
    on, zero = np.ones(1, bool), np.zeros(1)
    plant = DrivelinePlant(car, [0.0])
    llc = DrivelineLLC(car, 1)
    llc.command(np.array([0.0]), on, plant, zero, 0.1)  # on the boundary, inside the band: the side it was on
    assert not llc.braking[0]
    th, br = llc.command(np.array([0.5]), on, plant, zero, 0.1)
    assert th[0] > 0.0 and br[0] == 0.0 and not llc.braking[0]
    llc.command(np.array([-1.0]), on, plant, zero, 0.1)
    assert llc.braking[0]
    llc.command(np.array([0.0]), on, plant, zero, 0.1)  # inside the band: still the brake side
    assert llc.braking[0]
    th, br = llc.command(np.array([0.1]), on, plant, zero, 0.1)  # above the band: released
    assert not llc.braking[0] and br[0] == 0.0
    plant.brake[:] = 0.5  # N*m still applied (the brake lag)
    th, br = llc.command(np.array([1.0]), on, plant, zero, 0.1)
    assert th[0] == 0.0 and br[0] == 0.0
    plant.brake[:] = 0.0
    th, _ = llc.command(np.array([1.0]), on, plant, zero, 0.1)
    assert th[0] > 0.0


def test_lookahead_is_the_braking_profile_to_a_lower_limit():
    """EDACC.lookahead (its docstring): before a lower limit v_n at distance d, the profile
    sqrt(v_n^2 + 2 b d), b = limit_decel (1 m/s^2), i.e. braking at b from it reaches v_n at the sign
    (d < 0, past the sign: d = 0); inf for a higher or no limit ahead, and for controllers without
    Speed_Limit or with the look-ahead off."""
    from cosim.control.edacc import EDACC, Measurements

    v_lim = np.array([25.0, 25.0, 25.0, 25.0, np.inf])
    nxt = np.array([15.0, 15.0, 30.0, np.inf, 20.0])
    dist = np.array([100.0, -5.0, 50.0, np.inf, 72.0])
    m = Measurements.free_road(5, np.full(5, 20.0), np.full(5, 30.0), v_limit=v_lim, next_limit=nxt,
                               next_limit_dist=dist)
    want = [math.sqrt(225.0 + 200.0), 15.0, math.inf, math.inf, math.sqrt(400.0 + 144.0)]
    np.testing.assert_allclose(EDACC(ControllerParams(), 5).lookahead(m), want, rtol=1e-12)
    for p in (ControllerParams(limit_lookahead=False), ControllerParams.for_controller("acc")):
        np.testing.assert_array_equal(EDACC(p, 5).lookahead(m), np.full(5, np.inf))


# ---------------------------------------------------------------- the EDACC's numpy reference on its boundaries


def _boundary_grid(params: ControllerParams, dt: float):
    """Measurements and controller state for a grid of hosts placed on every boundary of the EDACC's
    step: gaps at, just below and just above d_min, d_min + gap_hysteresis, d_des, d_max,
    d_max + gap_hysteresis and the radar range; leader speeds at v_ref -/+ speed_hysteresis; every
    mode, a dwell time below and above the minimum; limits below, at and above the set speed; the
    cut-in detector's jump and the reference's recovery exactly at their thresholds.  (Random
    states, tests/test_kernels.py, almost never land on a boundary.)"""
    import itertools

    from cosim.control.edacc import EDACC, Measurements
    from cosim.control.modes import Mode

    hv, hd = params.speed_hysteresis, params.gap_hysteresis
    flags = ((True, False, False), (False, False, False), (True, True, False), (True, False, True))  # set, fault, flat
    rows = np.array(list(itertools.product(
        (0.0, 0.005, params.standstill_speed, 8.0, 22.0), (np.inf, 15.0, 25.0, 40.0),
        (-hv - 1.0, -hv, 0.0, hv, hv + 1.0, -30.0, np.nan),
        [int(x) for x in Mode], (0.05, 2.0), range(len(flags)))))
    v, v_limit, rel_vl, mode, tim, fl = rows.T
    f = np.array(flags)[fl.astype(int)]
    n = v.size
    rng = np.random.default_rng(7)  # a fixed draw of the remaining factors, independent of the product's order

    def pick(*options):
        return np.stack([np.broadcast_to(np.asarray(o, float), (n,)) for o in options])[rng.integers(len(options), size=n),
                                                                                        np.arange(n)]

    v_set = np.full(n, 25.0)
    next_limit = pick(10.0, 0.5, np.inf, np.inf)  # 0.5: a plan below the feed-forward's 0.1 m/s floor at its sign
    v_ref = np.minimum(v_set, v_limit) if params.use_speed_limit else v_set
    # NaN: the leader exactly at the cut-in detector's closing tolerance below the host (v - cutin_closing_tol)
    vl = np.maximum(np.where(np.isnan(rel_vl), v - params.cutin_closing_tol, v_ref + rel_vl), 0.0)
    probe = EDACC(params, n, compiled=False)
    d_des, d_min, d_max = probe.distances(v, vl)
    gap = np.maximum(pick(d_min - 0.5, d_min, d_min + 0.5 * hd, d_min + hd, d_min + hd + 0.5, d_des - 0.5, d_des,
                          d_max - 0.5, d_max, d_max + 0.5 * hd, d_max + hd, d_max + hd + 0.5, params.radar_range,
                          params.radar_range + 0.5, np.inf), 0.0)
    vl = np.where(np.isfinite(gap), vl, np.nan)
    jump = params.cutin_gap_jump
    prev_gap = pick(np.nan, np.inf, gap - (vl - v) * dt + jump, gap - (vl - v) * dt + jump + 0.5, gap)
    ref_gap = pick(np.nan, d_des - 1.0, d_des - params.cutin_recovery_rate * dt, gap)
    m = Measurements(v=v, gap=gap, v_leader=vl, v_set=v_set, v_limit=v_limit, next_limit=next_limit,
                     next_limit_dist=pick(50.0, 0.0), grade=pick(0.03, 0.0), flat=f[:, 2], set=f[:, 0], fault=f[:, 1],
                     full_load=pick(1.0, 0.0, 0.0).astype(bool))
    state = dict(mode=mode.astype(np.int8), time_in_mode=tim, integral=pick(0.4, -0.3), v_ref_f=pick(np.nan, v + 0.5),
                 a_prev=pick(np.nan, -1.0, 0.0, 1.0), flat_hold=pick(-1.0, 0.0), gap_integral=pick(5.0, -2.0),
                 prev_gap=prev_gap, ref_gap=ref_gap,
                 # the leader's speed a step ago and its filtered acceleration (the Brake law's b_lead)
                 vl_prev=vl + pick(0.0, 0.3, -0.3, np.nan), a_lead=pick(0.0, -2.0, 1.0))
    return m, state


@pytest.mark.skipif(not __import__("cosim.vehicle.jit", fromlist=["NUMBA_AVAILABLE"]).NUMBA_AVAILABLE,
                    reason="numba not importable: no kernel to compare with")
@pytest.mark.parametrize("variant", range(8))
def test_edacc_numpy_reference_equals_the_kernel_on_every_boundary(variant):
    # the numpy reference (EDACC._step_numpy and its laws) against the compiled kernel, which mirrors
    # it operation by operation (docs/controller.md, tests/test_kernels.py); here on the boundaries of
    # every predicate and law, where a `<` against a `<=` or a lost hysteresis term shows
    import copy
    import warnings

    from test_kernels import PARAM_VARIANTS, STATE_ARRAYS, assert_same

    from cosim.control.edacc import EDACC

    variants = PARAM_VARIANTS + [ControllerParams(kp=0.3, ki=0.6)]  # T_f = k_p / k_I = 0.5 s, below 1 s
    params, dt = variants[variant], 0.1
    m, state = _boundary_grid(params, dt)
    n = m.v.size
    ref, cmp = EDACC(params, n, compiled=False), EDACC(params, n, compiled=True)
    for c in (ref, cmp):
        c.fsm.mode, c.fsm.time_in_mode = state["mode"].copy(), state["time_in_mode"].copy()
        for name in STATE_ARRAYS + ("vl_prev", "a_lead"):
            setattr(c, name, state[name].copy())
    m2 = copy.copy(m)
    modes = set()
    for k in range(3):  # the kernel's updated state feeds the next step
        with warnings.catch_warnings():  # the reference's NaN arithmetic is deliberate, and silenced where it is
            warnings.simplefilter("error", RuntimeWarning)
            x = ref.step(m, dt)
        y = cmp.step(m2, dt)
        for field in ("mode", "a_des", "engaged", "v_ref", "d_des", "d_min", "d_max"):
            assert_same(f"step {k}: {field}", getattr(x, field), getattr(y, field))
        assert_same(f"step {k}: time_in_mode", ref.fsm.time_in_mode, cmp.fsm.time_in_mode)
        for name in STATE_ARRAYS + ("vl_prev", "a_lead"):
            assert_same(f"step {k}: {name}", getattr(ref, name), getattr(cmp, name))
            assert getattr(ref, name).dtype == getattr(cmp, name).dtype == np.float64, name
        modes |= set(x.mode.tolist())
        m.v = m2.v = np.maximum(m.v + dt * np.nan_to_num(x.a_des), 0.0)
    assert len(modes) >= 6  # the grid reaches most modes (so that the comparison means something)


@pytest.mark.parametrize("kind", ["driveline", "lag"])
def test_the_numpy_plants_keep_the_flat_flags_boolean(kind):
    # the plants' state arrays keep their dtypes (flat: bool), which the kernels' signatures and the
    # numpy reference's masks rely on (cosim/control/plants.py, DrivelineVehicle's docstring): flags
    # given as 0/1 integers act exactly as the booleans
    from cosim.control.plants import make_plant

    runs = []
    for flat in (np.array([0, 1, 1]), np.array([False, True, True])):
        p = make_plant(kind, vp.paper_car(), np.array([10.0, 10.0, 20.0]), dt_plant=0.01, tau=0.5, compiled=False)
        act = [p.actuate(np.array([0.5, -1.0, 0.2]), np.ones(3, bool), np.zeros(3), flat, 0.1) for _ in range(3)]
        assert p.model.flat.dtype == np.bool_ and p.model.flat.tolist() == [False, True, True]
        runs.append(np.concatenate([np.concatenate([a.v_next, a.brake_torque, a.gear]) for a in act]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_excerpt_quotes_a_long_value_in_exactly_excerpt_characters():
    from cosim.control.params import EXCERPT, _excerpt

    assert _excerpt("fast") == "'fast'"  # short: its repr, whole
    exact = "x" * (EXCERPT - 2)  # repr adds two quotes: exactly EXCERPT characters, still whole
    assert _excerpt(exact) == repr(exact) and len(_excerpt(exact)) == EXCERPT
    long = "y" * 10_000
    got = _excerpt(long)
    assert len(got) == EXCERPT and got == repr(long)[:EXCERPT - 3] + "..."
    assert _excerpt(None) == "None" and _excerpt(1.5) == "1.5"


def _curved_map_car(uniform: bool, lag: bool, start: float = 0.5):
    """The paper car with an engine map that is not linear in throttle (torque ~ throttle^1.7 between
    the motoring and the full-load curve, 6 unevenly spaced throttle points) on a uniform or an uneven
    speed grid from half the idle speed: the shipped maps are linear in throttle, where an
    interpolation in the wrong throttle interval gives the same torque, uniform in speed, where the
    uneven grid's path never runs, and start at 0 rad/s."""
    import dataclasses

    from cosim.vehicle.engine import EngineMap

    car = vp.paper_car()
    e = car.engine
    w0 = start * e.idle_speed  # a grid that does not start at 0 rad/s (the shipped ones do), or starts above idle
    w = np.linspace(w0, e.speed[-1], 41) if uniform else w0 + (e.speed[-1] - w0) * np.linspace(0, 1, 41) ** 1.3
    th = np.array([0.0, 0.1, 0.25, 0.5, 0.8, 1.0])
    lo, hi = e.torque_at(np.zeros(w.size), w), e.torque_at(np.ones(w.size), w)
    tq = lo[None, :] + (hi - lo)[None, :] * th[:, None] ** 1.7
    m = EngineMap(th, w, tq, e.idle_speed, e.max_speed, "test: curved in throttle")
    assert (m._dspeed > 0.0) == uniform
    out = dataclasses.replace(car, engine=m)
    return out if lag else vp.without_engine_lag(out)


@pytest.mark.skipif(not __import__("cosim.vehicle.jit", fromlist=["NUMBA_AVAILABLE"]).NUMBA_AVAILABLE,
                    reason="numba not importable: no kernel to compare with")
@pytest.mark.parametrize("uniform,start", [(True, 0.5), (False, 0.5), (False, 1.5)],
                         ids=["uniform-speeds", "uneven-speeds", "uneven-from-above-idle"])
@pytest.mark.parametrize("lag", [True, False], ids=["engine-lag", "instant-torque"])
def test_numpy_plant_equals_the_kernel_on_a_map_curved_in_throttle(uniform, start, lag):
    # DrivelinePlant.advance (the numpy reference) against kernels.driveline_advance on every throttle
    # interval of a map that is not linear in throttle, both speed-grid paths
    from test_kernels import assert_same

    from cosim.vehicle import kernels
    from cosim.vehicle.driveline import DrivelinePlant

    car = _curved_map_car(uniform, lag, start)
    th = np.concatenate([np.linspace(-0.05, 1.05, 23), [0.1, 0.25, 0.5, 0.8]])  # every interval and every point
    rng = np.random.default_rng(3)
    v = rng.uniform(0.5, 45.0, th.size)
    gear = rng.integers(0, car.gearbox.n_gears, th.size)
    te0 = rng.uniform(-20.0, 150.0, th.size)
    # and hosts that must shift down (slow in top gear, the dwell over) with an engine torque of 0.5 N*m
    # (the downshift scales a positive torque by the ratio step)
    th, v = np.concatenate([th, [0.0, 0.2]]), np.concatenate([v, [3.0, 4.0]])
    gear, te0 = np.concatenate([gear, [car.gearbox.n_gears - 1] * 2]), np.concatenate([te0, [0.5, 0.5]])
    # and flat hosts 0.7 % below the upshift speed on the nominal radius, above it on the flat one (2 % smaller)
    gb, r = car.gearbox, car.wheel_radius
    up = [0.993 * float(gb.upshift_at(0.3)) * r / float(gb.ratios[g] * gb.final_drive) for g in (0, 1, 2)]
    th, v = np.concatenate([th, [0.3] * 3]), np.concatenate([v, up])
    gear, te0 = np.concatenate([gear, [0, 1, 2]]), np.concatenate([te0, [60.0] * 3])
    n = th.size
    flat = (np.arange(n) % 2 == 1) | (np.arange(n) >= n - 3)  # a flat tyre's smaller radius: other shifts
    plants = []
    for _ in range(2):
        p = DrivelinePlant(car, v.copy(), dt=0.01)
        p.gear, p.time_in_gear, p.flat = gear.copy(), np.full(n, 2.0), flat.copy()
        if lag:
            p.engine_torque = te0.copy()
        p._refresh(np.zeros(n), np.zeros(n))
        plants.append(p)
    ref, cmp = plants
    cmd, grade = np.zeros(n), np.zeros(n)
    ref.advance(th, cmd, grade, 0.1)
    eth, ew, etq, R = kernels.engine_arrays(car)
    kernels.driveline_advance(kernels.vehicle_record(car, 0.01), eth, ew, etq, R, cmp.v, cmp.brake, cmp.gear,
                              cmp.time_in_gear, cmp.engine_speed, cmp.engine_torque, cmp.flat, th, cmd, grade, 10, 0.1)
    for name in ("v", "brake", "gear", "time_in_gear", "engine_speed", "engine_torque"):
        assert_same(name, getattr(cmp, name), getattr(ref, name))
    assert np.ptp(ref.v - v) > 0.1  # m/s in 0.1 s: the throttles act (so that the comparison means something)


@pytest.mark.skipif(not __import__("cosim.vehicle.jit", fromlist=["NUMBA_AVAILABLE"]).NUMBA_AVAILABLE,
                    reason="numba not importable: no kernel to compare with")
@pytest.mark.parametrize("gears", [None, 2, 1], ids=["paper-gearbox", "two-gears", "one-gear"])
def test_shift_schedule_numpy_equals_the_kernel_at_its_thresholds(gears):
    # driveline.select_gear (numpy) against kernels.next_gear (per host) with the wheel speed exactly at,
    # just below and just above the up- and downshift speeds, the dwell exactly at, below and above
    # min_dwell, flat tyres (a smaller rolling radius) and every gear
    import dataclasses
    import itertools

    from cosim.vehicle import kernels
    from cosim.vehicle.driveline import select_gear

    car = vp.paper_car()
    if gears is not None:
        gb = car.gearbox
        car = dataclasses.replace(car, gearbox=dataclasses.replace(gb, ratios=gb.ratios[:gears]))
    gb = car.gearbox
    rec = kernels.vehicle_record(car, 0.01)
    P = rec[0]  # the kernels' parameter record (a numba Record in compiled code)
    R = kernels.engine_arrays(car)[3]
    rows = []
    for gear, th, flat, dwell, which, dv in itertools.product(
            range(gb.n_gears), (0.0, 0.35, 1.0), (False, True), (gb.min_dwell - 0.1, gb.min_dwell, gb.min_dwell + 0.1),
            ("up", "down"), (-1e-3, 0.0, 1e-3)):
        w = float(gb.upshift_at(th) if which == "up" else gb.downshift_at(th))
        r = float(rec["r_flat"][0] if flat else rec["r"][0])
        rows.append((w * (R[gear] * r) + dv, th, gear, dwell, flat))
    v, th, gear, dwell, flat = (np.array(c) for c in zip(*rows))
    gear, flat = gear.astype(np.int64), flat.astype(bool)
    got = select_gear(v, th, gear, dwell, car, flat)
    want = np.array([kernels.next_gear(P, R, v[k], th[k], gear[k], dwell[k], flat[k]) for k in range(v.size)])
    np.testing.assert_array_equal(got, want)
    if gb.n_gears > 1:
        assert (got > gear).any() and (got < gear).any() and (got == gear).any()  # shifts up, down, and holds


@pytest.mark.skipif(not __import__("cosim.vehicle.jit", fromlist=["NUMBA_AVAILABLE"]).NUMBA_AVAILABLE,
                    reason="numba not importable: no kernel to compare with")
def test_inverse_map_equals_the_kernel_on_flat_and_fine_throttle_steps():
    # EngineMap.throttle_for (numpy) against kernels.throttle_for (per point) on a map whose torque does not
    # rise between two throttle nodes (span 0: the inverse takes the lower node) and rises by only 0.5 N*m
    # between two others; demands on every node, inside every interval, below the motoring and above the
    # full-load curve; no floating-point warning (the zero spans are guarded)
    import warnings

    from cosim.vehicle import kernels
    from cosim.vehicle.engine import EngineMap

    e = vp.paper_car().engine
    w = e.speed
    drag, full = e.torque_at(np.zeros(w.size), w), e.torque_at(np.ones(w.size), w)
    tiny = np.minimum(0.5, 0.5 * (full - drag))  # N*m (less where the curves meet, so that no row falls)
    rows = [drag, drag + tiny, drag + tiny, drag + tiny + 0.4 * (full - drag - tiny), full]
    m = EngineMap(np.array([0.0, 0.2, 0.4, 0.6, 1.0]), w, np.array(rows), e.idle_speed, e.max_speed, "test: flat step")
    speeds = np.linspace(w[0], w[-1], 37)
    col = m.column(speeds)
    demands = np.concatenate([col, 0.5 * (col[:, 1:] + col[:, :-1]), col[:, :1] - 1.0, col[:, -1:] + 1.0], axis=1)
    tq, sp = demands.ravel(), np.repeat(speeds, demands.shape[1])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        got = m.throttle_for(tq, sp)
    want = np.array([kernels.throttle_for(m.throttle, m.speed, m.torque, m._dspeed, t, s) for t, s in zip(tq, sp)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.all(np.isfinite(got)) and set(np.round(got, 12).tolist()) >= {0.0, 0.2, 1.0}


def test_engine_map_checks_and_their_messages():
    from cosim.vehicle.engine import EngineMap

    w, th = np.array([50.0, 100.0, 200.0]), np.array([0.0, 0.5, 1.0])
    tq = np.array([[-10.0, -12.0, -15.0], [50.0, 60.0, 40.0], [100.0, 120.0, 90.0]])

    def refused(msg, **kw):
        args = {"throttle": th, "speed": w, "torque": tq, "idle_speed": 80.0, "max_speed": 200.0, "source": "t", **kw}
        with pytest.raises(ValueError) as err:
            EngineMap(**args)
        assert str(err.value) == msg

    refused("engine map: torque must have shape (throttle, speed) = (3, 3), got (3, 2)", torque=tq[:, :2])
    refused("engine map: torque must have shape (throttle, speed) = (3, 3), got (3,)", throttle=th, torque=tq[0])
    refused("engine map: torque must have shape (throttle, speed) = (3, 3), got (3, 3)", throttle=np.array([[0.0, 0.5, 1.0]]))
    refused("engine map: torque must have shape (throttle, speed) = (3, 3), got (3, 3)", speed=np.array([[50.0, 100.0, 200.0]]))
    rise = "engine map: throttle points must rise strictly from 0 to 1"
    refused(rise, throttle=np.array([0.1, 0.5, 1.0]))
    refused(rise, throttle=np.array([0.0, 0.5, 0.9]))
    refused(rise, throttle=np.array([0.0, 1.0, 1.0]))
    refused("engine map: speed points must rise strictly", speed=np.array([50.0, 50.0, 200.0]))
    refused("engine map: torque must not fall as throttle rises (the inverse map needs it)",
            torque=tq[[0, 2, 1]])
    m = EngineMap([0.0, 0.5, 1.0], [50, 100, 200], tq.tolist(), 80.0, 200.0, "lists")  # lists and integers
    assert m.throttle.dtype == m.speed.dtype == m.torque.dtype == np.float64 and m._dspeed == 0.0
    assert EngineMap(th, np.array([50.0, 100.0, 150.0]), tq, 80.0, 150.0, "u")._dspeed == 50.0
