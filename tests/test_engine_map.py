"""Engine map T_e(throttle, omega_e) and its inverse (cosim/vehicle/engine.py).

The LLC (paper Eq. 17) needs the inverse map to be exact: any error here is an
acceleration error of the host.  Tolerances are stated at each assertion.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.units import rpm
from cosim.vehicle.engine import EngineMap
from cosim.vehicle.params import paper_car, phem_eu4_gasoline

PRESETS = {"paper-car": paper_car(), "phem-eu4-gasoline": phem_eu4_gasoline()}
# (rated power W, rated speed rad/s) as published for each preset (params.py comments):
# paper car: 100 kW at 6000 rpm (assumed 2.0 l engine); PHEMlight PC_G_EU4: 72 kW at 5565 rpm (.veh file).
RATED = {"paper-car": (100e3, rpm(6000.0)), "phem-eu4-gasoline": (72e3, rpm(5565.0))}

unit = st.floats(0.0, 1.0, allow_nan=False)
preset_name = st.sampled_from(sorted(PRESETS))
HYP = settings(max_examples=300, deadline=None)


def _speed(eng: EngineMap, s: float) -> float:
    """Map s in [0, 1] onto [idle, 0.95 max_speed], where full load lies strictly above motoring."""
    return eng.idle_speed + s * (0.95 * eng.max_speed - eng.idle_speed)


@HYP
@given(name=preset_name, th=unit, s=unit)
def test_inverse_round_trip(name, th, s):
    eng = PRESETS[name].engine
    w = _speed(eng, s)
    col = eng.column(np.array([w]))[0]
    # premise of the claim: torque strictly increases with throttle at this speed (else the
    # inverse is not unique); asserted, not assumed, so a map that loses it fails here
    assert np.all(np.diff(col) > 0.0)
    tq = eng.torque_at(th, w)
    back = eng.throttle_for(tq, w)
    # 1e-9: both directions are the same bilinear interpolation, so only round-off
    # (~1e-14 here: eps * |T| / node spacing) separates them
    assert abs(float(back) - th) <= 1e-9


@HYP
@given(name=preset_name, s=unit, excess=st.floats(1e-6, 500.0))
def test_inverse_saturates(name, s, excess):
    eng = PRESETS[name].engine
    w = _speed(eng, s)
    # exact 0 / 1: these are the saturation branches, no arithmetic is involved
    assert float(eng.throttle_for(eng.motoring(w) - excess, w)) == 0.0  # below motoring: closed throttle
    assert float(eng.throttle_for(eng.full_load(w) + excess, w)) == 1.0  # above full load: wide open


@HYP
@given(name=preset_name, a=unit, b=unit, s=st.floats(0.0, 1.0))
def test_monotone_in_throttle(name, a, b, s):
    eng = PRESETS[name].engine
    # over the whole table speed range, including the fuel-cut fade where full load meets motoring
    w = s * eng.speed[-1]
    lo, hi = min(a, b), max(a, b)
    # 1e-12 N*m: bilinear interpolation of a table non-decreasing in throttle is non-decreasing
    # up to round-off; a real inversion would be a whole N*m or more
    assert float(eng.torque_at(lo, w)) <= float(eng.torque_at(hi, w)) + 1e-12
    # and the inverse is monotone in torque (1e-12: round-off only)
    t_lo, t_hi = float(eng.torque_at(lo, w)), float(eng.torque_at(hi, w))
    assert float(eng.throttle_for(t_lo, w)) <= float(eng.throttle_for(t_hi, w)) + 1e-12


def test_rejects_torque_falling_with_throttle():
    th = np.array([0.0, 0.5, 1.0])
    w = np.array([100.0, 300.0, 500.0])
    good = np.array([[-10.0, -15.0, -20.0], [50.0, 60.0, 40.0], [100.0, 120.0, 90.0]])
    EngineMap(th, w, good, idle_speed=100.0, max_speed=500.0, source="test")  # control: a valid table is accepted
    bad = good.copy()
    bad[1, 1], bad[2, 1] = bad[2, 1], bad[1, 1]  # at 300 rad/s half throttle now gives more than full throttle
    with pytest.raises(ValueError, match="must not fall"):
        EngineMap(th, w, bad, idle_speed=100.0, max_speed=500.0, source="test")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_full_load_gives_rated_power(name):
    eng = PRESETS[name].engine
    p_rated, w_rated = RATED[name]
    power = float(eng.full_load(w_rated)) * w_rated
    # 1 %: the Genta polynomial gives exactly P_max at w_rated; linear interpolation between
    # table nodes 9 rad/s apart costs < 0.01 %; 1 % would catch a wrong unit (rpm vs rad/s) or formula
    assert power == pytest.approx(p_rated, rel=0.01)
    # rated speed is also the speed of maximum power (Genta curve peaks at x = 1), within 1 %
    w = np.linspace(eng.idle_speed, eng.max_speed, 2001)
    p = eng.full_load(w) * w
    assert p.max() == pytest.approx(p_rated, rel=0.01)
    assert w[p.argmax()] == pytest.approx(w_rated, rel=0.01)
