"""The fused host-group step (cosim/control/fused.py) gives what the unfused controller + plant give.

`HostGroup.step` runs an EDACC on either plant as one compiled call (plausibility checks,
EDACC, LLC + plant; cosim/control/group_kernel.py) where the unfused path makes three kernel
calls behind their Python wrappers.  Both call the same kernels in the same order, so they must
agree to round-off (1e-12 relative to max(1, |x|), as tests/test_kernels.py; exactly for modes,
gears and flags):

* closed loop: the harness, fused against unfused, on a mixed string (edacc on the driveline,
  acc on the lag plant, cc on the driveline, plausibility off in one block) with the nominal
  radar and faults (noise, dropouts, a stuck radar, a GPS limit that is not legal) that latch the
  plausibility checks, SET presses that release them, a speed zone and a flat tyre; every log
  column compared.  The run must latch a check, release it, and visit Flat (asserted: a run
  that skipped them would prove nothing about them);
* one step, hypothesis (derandomised): random states and measurements, with and without radar
  object IDs, fused against unfused on copies of the same group;
* which groups fuse (and that the others still step), and the length check.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim import hosts
from cosim.control import fused as fused_mod
from cosim.control.edacc import Measurements
from cosim.control.modes import Mode
from cosim.control.params import ControllerParams
from cosim.events import HostEvent
from cosim.harness import StringRun, simulate
from cosim.hosts import HostBlock, HostGroup, build_group
from cosim.profiles import Phase, Piecewise
from cosim.road import SpeedZone
from cosim.sensors import FaultSpec, RadarParams
from cosim.vehicle.jit import NUMBA_AVAILABLE
from cosim.vehicle.params import paper_car

pytestmark = pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba not importable (or COSIM_NO_NUMBA set)")

from test_kernels import assert_same  # (floats within 1e-12 relative, NaN where NaN)

PROPS = settings(max_examples=40, deadline=None, derandomize=True, database=None)


def mixed_run() -> StringRun:
    blocks = (HostBlock(2, "edacc", plant="driveline", params=ControllerParams.for_controller("edacc"), set_speed=25.0),
              HostBlock(2, "acc", plant="lag", params=ControllerParams.for_controller("acc"), set_speed=25.0),
              HostBlock(1, "edacc", plant="lag", params=ControllerParams(plausibility=False), set_speed=25.0),
              HostBlock(1, "cc", plant="driveline", params=ControllerParams.for_controller("cc"), set_speed=22.0))
    lead = Piecewise(20.0, (Phase(20.0, 12.0, 1.5), Phase(60.0, 24.0, 1.0), Phase(110.0, 0.0, 2.0),
                            Phase(130.0, 15.0, 1.0)))
    faults = (FaultSpec("noise", at=30.0, duration=10.0, host=0, sigma_gap=2.0, sigma_rate=1.0),
              FaultSpec("dropout", at=45.0, duration=5.0, host=1, probability=0.6),
              FaultSpec("stuck", at=70.0, duration=15.0, host=2),
              FaultSpec("gps_limit", at=90.0, duration=5.0, host=0, limit=33.3))
    events = (HostEvent(50.0, "set", False, 0), HostEvent(52.0, "set", True, 0),
              HostEvent(95.0, "set", False), HostEvent(97.0, "set", True),
              HostEvent(140.0, "flat", True, 1))
    return StringRun(lead=lead, duration=170.0, blocks=blocks, start="engaged", radar=RadarParams(),
                     faults=faults, events=events, zones=(SpeedZone(1500.0, 2500.0, 50 / 3.6),), seed=7)


def test_closed_loop_fused_equals_unfused(monkeypatch):
    calls = {"fused": 0}
    step = fused_mod.FusedEDACC.step

    def counted(self, m, dt):
        calls["fused"] += 1
        return step(self, m, dt)

    monkeypatch.setattr(fused_mod.FusedEDACC, "step", counted)
    fused = simulate(mixed_run())
    assert calls["fused"] == 4 * 1700  # every cosim group of the run is fused
    monkeypatch.setattr(hosts, "fuse", lambda controller, plant: None)
    plain = simulate(mixed_run())
    assert calls["fused"] == 4 * 1700
    assert fused.keys() == plain.keys()
    for name in plain:
        assert_same(name, fused[name], plain[name])
    # the run saw what it claims to compare: checks latched and released, Flat, a stop
    host0 = plain["vehicle"] == "host0"
    fault0 = plain["fault"][host0].astype(bool)
    assert fault0.any() and not fault0[-1], "the plausibility latch never rose and fell again on host0"
    assert (plain["state"] == Mode.FLAT.name).any() or (plain["state"] == "Flat").any()
    assert (plain["v"][plain["role"] == "host"] < 0.5).any()


def _group(plant: str, params: ControllerParams, n: int, seed: int) -> HostGroup:
    rng = np.random.default_rng(seed)
    g = build_group(HostBlock(n, "edacc", plant=plant, params=params, set_speed=25.0), rng.uniform(0.0, 30.0, n))
    g.engage()
    return g


@st.composite
def measurements(draw, n: int):
    f = st.floats(0.0, 40.0)
    v = np.array(draw(st.lists(f, min_size=n, max_size=n)))
    gap = np.array(draw(st.lists(st.one_of(st.floats(0.0, 200.0), st.just(np.inf)), min_size=n, max_size=n)))
    vl = np.where(np.isfinite(gap), np.array(draw(st.lists(f, min_size=n, max_size=n))), np.nan)
    lim = np.array(draw(st.lists(st.sampled_from([np.inf, 50 / 3.6, 80 / 3.6, 17.0]), min_size=n, max_size=n)))
    flags = lambda: np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))  # noqa: E731
    ids = draw(st.booleans())
    return Measurements(v=v, gap=gap, v_leader=vl, v_set=np.full(n, 25.0), v_limit=lim,
                        next_limit=np.full(n, np.inf), next_limit_dist=np.full(n, np.inf),
                        grade=np.array(draw(st.lists(st.floats(-0.08, 0.08), min_size=n, max_size=n))),
                        flat=flags(), set=flags(), fault=flags(), new_target=flags() if ids else None)


@PROPS
@given(plant=st.sampled_from(["driveline", "lag"]), warm=st.integers(0, 30), seed=st.integers(0, 1000),
       steps=st.lists(measurements(3), min_size=1, max_size=4), dt=st.sampled_from([0.1, 0.05]),
       pid=st.booleans())
def test_one_step_fused_equals_unfused(plant, warm, seed, steps, dt, pid):
    # the PID trail law too: its gap integral is state that the Rajamani law never writes
    trail = dict(trail_law="pid", pid_ki=0.05) if pid else {}
    g = _group(plant, ControllerParams(check_limit_jump=2.0, check_stuck_time=1.0, **trail), 3, seed)
    a, b = copy.deepcopy(g), copy.deepcopy(g)
    b._fused = None
    assert a._fused is not None
    # a state off the initial one, on both paths: the same radar reading every step, so that the
    # stuck check's state grows (random readings never repeat, and reset it every step)
    m0 = Measurements.free_road(3, g.v, 25.0, gap=np.full(3, 30.0), v_leader=g.v.copy(), new_target=np.zeros(3, bool))
    for _ in range(warm):
        for x in (a, b):
            m0.v = x.v.copy()
            x.step(copy.deepcopy(m0), 0.1)
    _same_state(a, b)
    for m in steps:
        sa, sb = a.step(copy.deepcopy(m), dt), b.step(copy.deepcopy(m), dt)
        for name in ("mode", "a_des", "engaged", "v_ref", "d_des", "d_min", "d_max", "fault"):
            assert_same(name, getattr(sa.decision, name), getattr(sb.decision, name))
        for name in ("throttle", "brake_torque", "engine_speed", "gear", "v_next"):
            assert_same(name, getattr(sa.actuation, name), getattr(sb.actuation, name))
    _same_state(a, b)


def _same_state(a: HostGroup, b: HostGroup) -> None:
    ca, cb = a.controller, b.controller
    for name in ("integral", "v_ref_f", "a_prev", "flat_hold", "gap_integral", "prev_gap", "ref_gap", "vl_prev", "a_lead"):
        assert_same(name, getattr(ca, name), getattr(cb, name))
    assert_same("latched", ca.checks.latched, cb.checks.latched)
    assert_same("failed", ca.checks.failed, cb.checks.failed)
    # the checks' own state too: the fused kernel gets each array by position, and two state arrays
    # of one dtype passed in each other's place give the same outputs until the paths are mixed
    for name in ("_gap", "_vl", "_v", "_drift", "_still", "_still_t", "_losses", "_limit", "_next", "_set_prev"):
        assert_same("checks." + name, getattr(ca.checks, name), getattr(cb.checks, name))
    for name in ("v", "brake", "gear", "engine_speed", "engine_torque", "flat"):
        assert_same(name, getattr(a.plant.model, name), getattr(b.plant.model, name))

def test_which_groups_fuse():
    v0 = np.full(2, 10.0)
    assert build_group(HostBlock(2, "edacc"), v0)._fused is not None
    assert build_group(HostBlock(2, "acc", plant="lag", params=ControllerParams.for_controller("acc")), v0)._fused is not None
    assert build_group(HostBlock(2, "cacc"), v0)._fused is None  # another controller: its own step
    numpy_group = HostGroup.build(paper_car(), ControllerParams(), v0)
    numpy_group.controller.compiled = False  # a numpy path somewhere: not fused
    assert fused_mod.fuse(numpy_group.controller, numpy_group.plant) is None


def test_replaced_plant_is_not_stepped_by_a_stale_fusion():
    g = build_group(HostBlock(1, "edacc"), np.full(1, 10.0))
    other = build_group(HostBlock(1, "edacc"), np.full(1, 20.0))
    g.plant = other.plant
    m = Measurements.free_road(1, 20.0, 25.0)
    s = g.step(m, 0.1)
    assert s.v_next[0] == pytest.approx(g.plant.v[0]) and g.plant.v[0] > 15.0


def test_length_check():
    g = build_group(HostBlock(2, "edacc"), np.full(2, 10.0))
    m = Measurements.free_road(2, 10.0, 25.0)
    m.gap = np.full(3, np.inf)
    with pytest.raises(ValueError, match="one entry per host"):
        g.step(m, 0.1)


def test_full_load_anti_windup_is_the_same_fused_and_unfused():
    """Measurements.full_load (the powertrain at full throttle last step: the cruise PI stops
    integrating upwards) reaches the fused kernel as it reaches the unfused EDACC.  A host at 5 m/s
    on an 8 % climb with a set speed of 25 m/s is at full throttle within a few steps."""
    g = _group("driveline", ControllerParams(), 2, 0)
    g.controller.integral[:] = 0.0
    a, b = copy.deepcopy(g), copy.deepcopy(g)
    b._fused = None
    assert a._fused is not None
    seen = False
    for _ in range(40):
        for h in (a, b):
            m = Measurements.free_road(2, h.v, 25.0, grade=np.full(2, 0.08))
            h.step(m, 0.1)
        seen |= bool(a._full_load.any())
        assert_same("full_load", a._full_load, b._full_load)
        assert_same("integral", a.controller.integral, b.controller.integral)
    assert seen, "the climb never reached full throttle: the test saw no full-load step"
