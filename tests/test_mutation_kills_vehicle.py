"""Tests written against the cosim/vehicle survivors of mutation testing (fifth session).

As in tests/test_mutation_kills.py, each test states behaviour of cosim/vehicle against a
reference that does not come from the code under test: the preset table of docs/model.md
(Sec. 9, "copied from the comments") and its engine-map grid (Sec. 6), SUMO's own copy of the
PHEMlight file the phem preset cites, the paper (Eq. 12's tau = 0.5 s, its authors' names), the
textbook full-load polynomial written out, the force balance a = 0 for the torque that holds a
speed, and the docstrings' promises (exact messages, dtypes, no copy).  They name no mutants;
docs/testing.md lists the survivors and why each remaining one is harmless.  SUMO-free, fast.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_mutation_kills import (  # the PHEMlight file's reader (tests/ is on sys.path)
    _read_veh,
    _veh_file,
)

from cosim.units import rpm
from cosim.vehicle import driveline as dl
from cosim.vehicle import params as vp
from cosim.vehicle.engine import EngineMap, build_map

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAPER_AUTHORS = "Jreijiry & Khaldi"  # the paper's title page: "Jessica Jreijiry and Mohamad Khaldi"


# ============================================================================ references
def _sumo_home() -> Path:
    import sumo

    return Path(sumo.SUMO_HOME)


def _veh_table() -> tuple[dict[str, float], np.ndarray, np.ndarray]:
    """PC_G_EU4.PHEMLight.veh from SUMO's copy: scalar entries and the drag table (n_norm, p_norm),
    read by test_mutation_kills' reader of the file."""
    path = _veh_file()
    if not path.exists():
        pytest.skip(f"{path} not found")
    scalars, rows = _read_veh(path)
    n, p = np.array(rows).T
    return scalars, n, p


def _preset_table() -> dict[str, tuple[str, str]]:
    """docs/model.md Sec. 9: parameter -> (paper_car cell, phem_eu4_gasoline cell)."""
    text = (DOCS / "model.md").read_text()
    sec = text[text.index("## 9. Presets"):]
    out = {}
    for ln in sec.splitlines()[1:]:
        if ln.startswith("## "):
            break
        cells = [c.strip() for c in ln.strip().strip("|").split("|")]
        if len(cells) == 5 and not set(cells[0]) <= set("-"):
            out[cells[0]] = (cells[1], cells[3])
    return out


def _number(cell: str) -> tuple[float, float]:
    """The first number of a table cell and half a unit of its last printed digit."""
    s = re.search(r"\d+(?:\.\d+)?", cell).group()
    decimals = len(s.split(".")[1]) if "." in s else 0
    return float(s), 0.5 * 10.0 ** -decimals


def _genta(power, rated, w):
    """Full-load torque of the Genta & Morello polynomial, P/w_p (1 + x - x^2), x = w/w_p (eq. 20.3)."""
    x = w / rated
    return power / rated * (1.0 + x - x * x)


def _drag(w, power, rated, idle, n_tab, p_tab):
    """PHEMlight motoring torque: p_norm(n_norm) * P_rated / w, held at its idle value below idle."""
    n_norm = (w - idle) / (rated - idle)
    return np.interp(n_norm, n_tab, p_tab) * power / np.maximum(w, idle)


# (preset, rated power W, rated speed rad/s, idle rad/s, fuel cut-off rad/s) from the cited sources
def _engine_refs():
    s, _, _ = _veh_table()
    table = _preset_table()
    paper_power = _number(table["rated power"][0])[0] * 1e3
    paper_rated = rpm(_number(table["rated speed"][0])[0])
    paper_idle = rpm(_number(table["idle speed"][0])[0])
    paper_cut = rpm(_number(table["fuel cut-off `omega_max`"][0])[0])
    phem_cut = rpm(_number(table["fuel cut-off `omega_max`"][1])[0])
    return [
        (vp.paper_car(), paper_power, paper_rated, paper_idle, paper_cut),
        (vp.phem_eu4_gasoline(), s["Engine rated power [kW]"] * 1e3, rpm(s["Engine rated speed [rpm]"]),
         rpm(s["Engine idling speed [rpm]"]), phem_cut),
    ]


# ============================================================================ presets
def test_presets_are_the_documented_table():
    """Every number of docs/model.md's preset table (Sec. 9) that is a field of the presets is the
    preset's value, to half a unit of the table's last printed digit."""
    table = _preset_table()
    fields = {
        "mass `m`": lambda p: p.mass,
        "drag coefficient `C_d`": lambda p: p.drag_coefficient,
        "frontal area `A_F`": lambda p: p.frontal_area,
        "rolling coefficient `C_r`": lambda p: p.rolling_coefficient,
        "wheel radius `r_eff`": lambda p: p.wheel_radius,
        "engine inertia `I_e`": lambda p: p.engine_inertia,
        "transmission inertia `I_t`": lambda p: p.transmission_inertia,
        "wheel inertia `I_w` (4 wheels)": lambda p: p.wheel_inertia,
        "idle speed": lambda p: p.engine.idle_speed / rpm(1.0),
        "fuel cut-off `omega_max`": lambda p: p.engine.max_speed / rpm(1.0),
        "minimum dwell": lambda p: p.gearbox.min_dwell,
        "driveline efficiency `eta`": lambda p: p.driveline_efficiency,
        "length `l` (Eq. 11)": lambda p: p.length,
        "final drive `i_f`": lambda p: p.gearbox.final_drive,
    }
    for k, make in enumerate((vp.paper_car, vp.phem_eu4_gasoline)):
        p = make()
        for row, get in fields.items():
            want, tol = _number(table[row][k])
            assert get(p) == pytest.approx(want, abs=tol + 1e-9), (p.name, row)
    # the engine-map grid of Sec. 6: 21 throttle points x 81 speed points from 0 to 1.1 omega_max
    text = (DOCS / "model.md").read_text()
    m = re.search(r"grid of (\d+) throttle points ×\s+(\d+) speed points \(0 to ([\d.]+) `omega_max`\)", text)
    n_th, n_w, top = int(m.group(1)), int(m.group(2)), float(m.group(3))
    for p in (vp.paper_car(), vp.phem_eu4_gasoline()):
        eng = p.engine
        np.testing.assert_allclose(eng.throttle, np.linspace(0.0, 1.0, n_th), rtol=0, atol=1e-15)
        np.testing.assert_allclose(eng.speed, np.linspace(0.0, top * eng.max_speed, n_w), rtol=1e-15, atol=0)


def test_full_load_is_the_genta_polynomial_with_its_fuel_cut():
    """At the map's speed nodes the full-load torque is the Genta polynomial of the cited rated power
    and speed (the .veh file's for the phem preset, docs/model.md's for the paper car) below 0.95
    omega_max; between 0.95 and 1.0 omega_max it fades linearly into the PHEMlight motoring torque,
    and above omega_max it is the motoring torque (docs/model.md Sec. 6).  1e-9 relative: at a node
    the bilinear map is its table value to round-off."""
    _, n_tab, p_tab = _veh_table()
    for p, power, rated, idle, cut in _engine_refs():
        eng = p.engine
        w = eng.speed
        drag = _drag(w, power, rated, idle, n_tab, p_tab)
        np.testing.assert_allclose(eng.motoring(w), drag, rtol=1e-9, atol=1e-12)
        fade = np.clip((cut - w) / (0.05 * cut), 0.0, 1.0)
        want = drag + fade * np.maximum(_genta(power, rated, w) - drag, 0.0)
        np.testing.assert_allclose(eng.full_load(w), want, rtol=1e-9, atol=1e-9)
        inside = (w > 0.95 * cut) & (w < cut)
        assert inside.sum() >= 2 and np.all(fade[inside] > 0.0) and np.all(fade[inside] < 1.0)
        assert np.any(w > cut)  # the motoring part above the cut is reached by the grid


def test_full_load_never_falls_below_motoring():
    """build_map for an engine cut far above its rated speed (the polynomial turns below the drag
    curve beyond 1.618 w_p): full load is the motoring torque there, never motoring plus something."""
    _, n_tab, p_tab = _veh_table()
    power, rated, idle, cut = 50e3, 300.0, 80.0, 600.0
    eng = build_map(rated_power=power, rated_speed=rated, idle_speed=idle, max_speed=cut, source="test")
    w = eng.speed
    drag = _drag(w, power, rated, idle, n_tab, p_tab)
    below = (_genta(power, rated, w) < drag) & (w < 0.95 * cut)
    assert below.sum() >= 3
    np.testing.assert_allclose(eng.full_load(w[below]), drag[below], rtol=1e-9, atol=1e-12)
    assert eng.source == "test"  # the map keeps the source it was given


def test_preset_sources_name_their_references():
    """Every preset parameter set names its source (developer guide): the phem preset's path, with
    $SUMO_HOME substituted, is SUMO's copy of the file; the paper car's names the paper's authors as
    the paper spells them; the engine notes state the rated power and speed the maps have."""
    s, _, _ = _veh_table()
    phem, paper = vp.phem_eu4_gasoline(), vp.paper_car()
    for src in (phem.source, phem.gearbox.source, phem.engine.source):
        m = re.search(r"\b(\w+)\.PHEMLight\.veh \(TU Graz\), \$SUMO_HOME(/[\w/]+)\b$", src)
        assert m, src
        assert (Path(str(_sumo_home()) + m.group(2)) / f"{m.group(1)}.PHEMLight.veh").is_file(), src
    assert re.match(rf"{PAPER_AUTHORS}, Eq\. 2-4 and Sec\. 3\.1 ranges\b", paper.source), paper.source
    assert re.search(r"\bratios of PHEMlight PC_G_EU4\b", paper.gearbox.source), paper.gearbox.source
    m = re.search(r"\bshift speeds scaled to (\d+) rpm rated speed$", paper.gearbox.source)
    assert m and float(m.group(1)) == 6000.0, paper.gearbox.source
    for p, power, rated, _, _ in _engine_refs():
        m = re.search(r"\bfull load: Genta polynomial at (\d+) kW / (\d+) rpm; motoring: (.+)$", p.engine.source)
        assert m, p.engine.source
        assert float(m.group(1)) * 1e3 == power and rpm(float(m.group(2))) == pytest.approx(rated, rel=1e-12)
        assert re.search(r"\bPC_G_EU4\b", m.group(3)), m.group(3)
    assert re.search(r"motoring: PHEMlight PC_G_EU4 drag curve$", paper.engine.source), paper.engine.source
    assert s["Engine rated power [kW]"] == 72.0  # the phem note's 72 kW is the file's


# ============================================================================ parameter checks
def test_engine_lag_check_and_its_message():
    """EngineLag: the manifold must empty (k1 > 0, k2 >= 0) and R T / V_m > 0; each violation alone
    is refused with the one message; the Crossley & Cook defaults and a zero quadratic term pass."""
    msg = "engine lag: the manifold must empty into the cylinders (k1 > 0, k2 >= 0)"
    bad = [
        {"pump": (0.0, 0.0, 0.0001)},  # k1 = 0 with k2 > 0
        {"pump": (0.08979, -0.0337, -0.0001)},  # k2 < 0 with k1 > 0
        {"rt_over_vm": -0.41328, "pump": (-0.08979, 0.0337, -0.0001)},  # k1, k2 > 0 but R T / V_m < 0
        {"rt_over_vm": 0.0},
    ]
    for kw in bad:
        with pytest.raises(ValueError) as err:
            vp.EngineLag(**kw)
        assert str(err.value) == msg, kw
    assert vp.EngineLag().k1 > 0 and vp.EngineLag(pump=(0.08979, -0.0337, 0.0)).k2 == 0.0


def test_gearbox_hysteresis_check_and_its_message():
    """A gearbox of two or more gears needs hysteresis at throttle 0 and 1 (the schedule's ends):
    the message gives the throttle, the upshift speed, where it lands (up x the smallest ratio
    step) and the downshift speed; hysteresis that only the line's extrapolation past throttle 1
    would lose is accepted."""
    # two gears, step 0.5: at throttle 1 the upshift at 400 lands at 200, not above 250
    with pytest.raises(ValueError) as err:
        vp.Gearbox(ratios=(3.0, 1.5), final_drive=4.0, upshift=(300.0, 400.0), downshift=(100.0, 250.0))
    assert str(err.value) == ("gearbox: no shift hysteresis at throttle 1.0: upshift at 400 rad/s lands at "
                              "200 rad/s, not above the downshift speed 250 rad/s")
    # fine at 0 and 1 (300*0.5 = 150 > 100, 600*0.5 = 300 > 290); at "throttle 2" it would not be
    gb = vp.Gearbox(ratios=(3.0, 1.5), final_drive=4.0, upshift=(300.0, 600.0), downshift=(100.0, 290.0))
    assert gb.n_gears == 2


def test_engine_map_accepts_a_fine_speed_grid():
    """Speed points must rise strictly; any positive step will do (a measured map at 0.5 rad/s)."""
    w = np.arange(0.0, 10.0, 0.5)
    eng = EngineMap(np.array([0.0, 1.0]), w, np.vstack([-w, 10.0 + w]), 2.0, 9.0, "test")
    assert eng.torque_at(1.0, 3.25) == pytest.approx(13.25, rel=1e-12)
    with pytest.raises(ValueError, match="speed points must rise strictly"):
        EngineMap(np.array([0.0, 1.0]), np.array([0.0, 1.0, 1.0]), np.zeros((2, 3)), 2.0, 9.0, "test")


# ============================================================================ driveline
def _grade_for_road_load(p, v, force):
    """The grade (rad) on which the road load of p at v is `force` N (fixed point of Eq. 2-4 + grade)."""
    th = 0.0
    m, g = p.mass, p.gravity
    for _ in range(60):
        th = math.asin((force - p.c_ad * v * v - p.rolling_coefficient * m * g * math.cos(th)) / (m * g))
    return th


def test_steady_torque_holds_the_speed():
    """steady_torque (its docstring): the engine torque with which the force balance gives a = 0 at v
    in that gear on that grade (1e-9 m/s^2), uphill, on the level, downhill, with a road load under
    1 N, on a flat tyre; clipped to full load on a steep climb and to motoring on a steep descent (1.2 rad);
    the motoring torque below the launch speed and at rest."""
    for p in (vp.phem_eu4_gasoline(), vp.paper_car()):
        eng = p.engine
        for gear, v in ((0, 4.0), (2, 12.0), (4, 25.0)):
            g = np.array([gear])
            vv = np.array([v])
            for force in (300.0, 0.5, -50.0):
                grade = _grade_for_road_load(p, v, force)
                assert float(dl.resistance(vv, grade, p, False)[0]) == pytest.approx(force, abs=1e-6)
                for flat in (False, True):
                    fl = np.array([flat])
                    t = dl.steady_torque(vv, g, fl, p, grade)
                    a, w_e = dl.acceleration_at_torque(vv, 0.0, t, grade, g, fl, p)
                    assert eng.motoring(w_e)[0] < t[0] < eng.full_load(w_e)[0], (p.name, gear, force, flat)
                    assert abs(a[0]) < 1e-9, (p.name, gear, v, force, flat, a)
            _, _, _, w_e, _ = dl.kinematics(vv, g, p, np.array([False]))
            assert dl.steady_torque(vv, g, np.array([False]), p, 1.2)[0] == pytest.approx(eng.full_load(w_e)[0], rel=1e-12)
            assert dl.steady_torque(vv, g, np.array([False]), p, -1.2)[0] == pytest.approx(eng.motoring(w_e)[0], rel=1e-12)
        # below the launch speed in first gear (slipping converter) and at rest: motoring at idle
        launch = vp.launch_speed(p)
        v = np.array([0.0, 0.6 * launch])
        t = dl.steady_torque(v, np.zeros(2, np.int64), np.zeros(2, bool), p, 0.0)
        np.testing.assert_allclose(t, eng.motoring(np.full(2, eng.idle_speed)), rtol=1e-12)
    # a very short gear (launch speed 0.31 m/s): at 0.5 m/s the converter is locked and the torque holds v
    p = replace(vp.paper_car(), gearbox=vp.Gearbox(ratios=(20.0,), final_drive=4.0))
    assert vp.launch_speed(p) < 0.5
    v, g0, fl = np.array([0.5]), np.array([0]), np.array([False])
    t = dl.steady_torque(v, g0, fl, p)
    a, _ = dl.acceleration_at_torque(v, 0.0, t, 0.0, g0, fl, p)
    assert abs(a[0]) < 1e-9 and t[0] > p.engine.motoring(p.engine.idle_speed)


def test_a_car_at_rest_is_held_not_pushed_backwards():
    """At v = 0 brakes, rolling resistance and a climb are reaction forces (driveline docstring):
    dv/dt is 0, not negative, in acceleration_at_torque and rhs; a drive torque still accelerates."""
    p = vp.phem_eu4_gasoline()
    v = np.zeros(3)
    gear = np.zeros(3, np.int64)
    flat = np.zeros(3, bool)
    t_e = np.array([p.engine.motoring(p.engine.idle_speed)] * 2 + [100.0])
    a, _ = dl.acceleration_at_torque(v, np.array([800.0, 0.0, 0.0]), t_e, np.array([0.0, 0.1, 0.0]), gear, flat, p)
    assert a[0] == 0.0 and a[1] == 0.0 and a[2] > 0.5
    pl = dl.DrivelineParams(vp.without_engine_lag(p), gear, flat)
    dx = dl.rhs(0.0, np.zeros((2, 3)), np.array([[0.0, 0.0, 0.0], [800.0, 0.0, 0.0], [0.0, 0.1, 0.0]]), pl)
    assert np.all(dx[0] == 0.0)


def test_initial_gear_of_a_two_gear_box():
    """initial_gear (its docstring): the highest gear whose engine speed at v is at least the
    half-throttle downshift speed (and idle); written out by hand for a two-gear box."""
    gb = vp.Gearbox(ratios=(3.0, 1.5), final_drive=4.0, upshift=(300.0, 500.0), downshift=(120.0, 200.0))
    p = replace(vp.paper_car(), gearbox=gb)
    down = 160.0  # rad/s, downshift_at(0.5) = (120 + 200) / 2, above the 83.8 rad/s idle
    v_second = down * p.wheel_radius / (1.5 * 4.0)  # v at which 2nd gear turns the engine at 160 rad/s
    v = np.array([0.0, 0.99 * v_second, v_second * 1.01, 3.0 * v_second])
    want = np.array([0, 0, 1, 1])
    np.testing.assert_array_equal(dl.initial_gear(v, p), want)
    np.testing.assert_array_equal(dl.DrivelinePlant(p, v).gear, want)


def test_plants_default_substep_and_paper_lag():
    """Constructed without dt (and the lag plant without tau) the plants integrate at 0.01 s and the
    lag plant has the paper's tau = 0.5 s (Sec. 3.2, Eq. 12): from rest at u = 1 m/s^2 the speed after
    1 s is u (t - tau (1 - exp(-t/tau))) (exact, 1e-12); the driveline plant's trajectory is the
    one with dt = 0.01 given, bit for bit, and the car moves."""
    p = vp.paper_car()
    lag = dl.LagPlant(p, [0.0, 0.0])
    for _ in range(10):
        lag.advance(np.ones(2), 0.0, 0.1)
    want = 1.0 - 0.5 * (1.0 - math.exp(-1.0 / 0.5))
    np.testing.assert_allclose(lag.v, want, rtol=1e-12)
    a, b = dl.DrivelinePlant(p, [20.0]), dl.DrivelinePlant(p, [20.0], dt=0.01)
    for pl in (a, b):
        for _ in range(5):
            pl.advance(np.array([0.6]), np.zeros(1), np.zeros(1), 0.1)
    assert a.v[0] == b.v[0] and a.v[0] > 20.05


def test_plants_start_with_their_engine_state():
    """Before the first step: the lag plant has no engine (speed and torque NaN, float arrays, as the
    log writes them); the driveline plant without an engine lag reports the map's torque at throttle
    0 at its engine speed, with a lag the torque that holds v0 (steady_torque)."""
    lag = dl.LagPlant(vp.paper_car(), [10.0, 20.0])
    for x in (lag.engine_speed, lag.engine_torque):
        assert x.dtype == np.float64 and x.shape == (2,) and np.all(np.isnan(x))
    v0 = np.array([0.0, 10.0, 30.0])
    for p in (vp.paper_car(), vp.phem_eu4_gasoline()):
        for q in (vp.without_engine_lag(p), p):
            pl = dl.DrivelinePlant(q, v0)
            R, r = q.gearbox.R[pl.gear], q.wheel_radius
            w_e = np.maximum(v0 / (R * r), q.engine.idle_speed)
            np.testing.assert_allclose(pl.engine_speed, w_e, rtol=1e-12)
            want = q.engine.motoring(w_e) if q.engine_lag is None else dl.steady_torque(v0, pl.gear, np.zeros(3, bool), q)
            np.testing.assert_allclose(pl.engine_torque, want, rtol=1e-12)
            assert np.all(np.isfinite(pl.engine_torque))


# ============================================================================ jit
def test_kernel_arguments_are_contiguous_arrays_of_their_dtype():
    """as_floats / as_flags (their docstrings): C-contiguous float64 / bool arrays of length n,
    a scalar broadcast to n, nonzero read as True, and no copy of an array that already is one."""
    from cosim.vehicle.jit import as_flags, as_floats

    a = np.array([1.0, 2.0, 3.0])
    assert as_floats(a, 3) is a
    for x, want in (([1, 2, 3], [1.0, 2.0, 3.0]), (np.array([1, 2, 3], np.int32), [1.0, 2.0, 3.0]), (2, [2.0] * 3),
                    (np.float32(0.5), [0.5] * 3), (np.array([4.0]), [4.0] * 3), (a[::-1].copy()[::-1], a)):
        out = as_floats(x, 3)
        assert out.dtype == np.float64 and out.shape == (3,) and out.flags.c_contiguous, x
        np.testing.assert_array_equal(out, want)
    for x, want in ((np.array([0.0, 2.0, -1.0]), [False, True, True]), ([0, 1, 0], [False, True, False]),
                    (1, [True] * 3), (np.array([False]), [False] * 3)):
        out = as_flags(x, 3)
        assert out.dtype == np.bool_ and out.shape == (3,) and out.flags.c_contiguous, x
        np.testing.assert_array_equal(out, want)
    strided = np.arange(6.0)[::2]
    out = as_floats(strided, 3)
    assert out.flags.c_contiguous and list(out) == [0.0, 2.0, 4.0]


def test_njit_passes_the_inline_option():
    """njit(inline="always") reaches numba in every form: bare, as a decorator with arguments, and
    in the uncached fallback where numba cannot cache."""
    from cosim.vehicle import jit

    if not jit.NUMBA_AVAILABLE:
        pytest.skip("numba not importable")
    import numba

    def add1(x):
        return x + 1.0

    for f in (jit.njit(add1, inline="always"), jit.njit(inline="always")(add1), jit.njit(add1, cache=False, inline="always")):
        assert f.targetoptions["inline"] == "always" and f.targetoptions["error_model"] == "numpy"
        assert f(1.0) == 2.0
    assert jit.njit(add1).targetoptions["inline"] == "never"
    real = numba.njit

    def no_cache_dir(*args, **kw):
        if kw.get("cache"):
            raise RuntimeError("cannot cache function: no locator available")
        return real(*args, **kw)

    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(numba, "njit", no_cache_dir)
        f = jit.njit(add1, inline="always")
    finally:
        mp.undo()
    assert f.targetoptions["inline"] == "always" and type(f._cache).__name__ == "NullCache"


@pytest.mark.parametrize("disabled, why", [(True, "COSIM_NO_NUMBA is set"), (False, "numba is not installed")])
def test_compiled_without_numba_is_refused_with_the_reason(monkeypatch, disabled, why):
    """use_compiled(True) where no kernels can be had: RuntimeError naming why (the environment
    variable or the missing package); None and False still resolve (to numpy)."""
    from cosim.vehicle import jit

    monkeypatch.setattr(jit, "NUMBA_AVAILABLE", False)
    monkeypatch.setattr(jit, "NUMBA_DISABLED", disabled)
    monkeypatch.setattr(jit, "COMPILED_DEFAULT", False)
    with pytest.raises(RuntimeError) as err:
        jit.use_compiled(True)
    assert str(err.value) == f"compiled kernels requested, but {why}"
    assert jit.use_compiled(None) is False and jit.use_compiled(False) is False
