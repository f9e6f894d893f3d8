"""The compiled sensor suite (cosim/sensors/kernel.py) reads what the numpy reference reads.

`SensorSuite(compiled=True)` runs the radar chain (ghosts, latency, dropouts, noise, tracker,
stuck output) as one numba kernel with the target IDs as integer codes; `compiled=False` is the
numpy code of cosim/sensors/suite.py.  Both draw the same numbers from the same Generator, so
every reported gap, leader speed, limit and new-object flag must agree to 1e-12 (relative to
max(1, |x|)), NaN and inf where the other has them, and exactly for the flags:

* hypothesis (derandomised): random radars (nominal with random gains, latencies and noise, the
  ideal one), random sets of every fault kind on random hosts and windows, leader IDs that change
  (cut-ins, lost targets), as object arrays and as the bridge's Labels;
* a run with every fault kind active at once must change the readings (asserted: a comparison of
  two copies of the truth would prove nothing).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.sensing import Labels, Snapshot
from cosim.sensors import FaultSpec, RadarParams, SensorSuite
from cosim.vehicle.jit import NUMBA_AVAILABLE

pytestmark = pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba not importable (or COSIM_NO_NUMBA set)")

DT = 0.1
TOL = 1e-12
PROPS = settings(max_examples=60, deadline=None, derandomize=True, database=None)
WORDS = ["host0", "host1", "host2", "lead", "", "cut_in0", "traffic7"]  # the bridge's leader vocabulary order


def assert_same(name, a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, name
    if b.dtype.kind == "f":
        assert np.array_equal(np.isnan(a), np.isnan(b)), f"{name}: NaN differs"
        ok = ~np.isnan(b)
        assert np.array_equal(np.isinf(a) & ok, np.isinf(b) & ok) and np.array_equal(a[np.isinf(b)], b[np.isinf(b)]), name
        fin = ok & ~np.isinf(b)
        err = np.abs(a[fin] - b[fin]) / np.maximum(1.0, np.abs(b[fin]))
        assert err.size == 0 or err.max() <= TOL, f"{name}: {err.max():.3g}"
    else:
        assert np.array_equal(a, b), f"{name}: {a} != {b}"


def snapshot(t, gap, vl, v, codes, labels: bool):
    n = v.size
    leader = Labels(codes.astype(np.int32), WORDS) if labels else np.array([WORDS[c] for c in codes], dtype=object)
    z = np.zeros(n, bool)
    f = lambda x: np.full(n, x, float)  # noqa: E731
    return Snapshot(t=t, v=v, gap=gap, leader=leader, v_leader=vl, v_limit=f(50 / 3.6), next_limit=f(np.inf),
                    next_limit_dist=f(np.inf), grade=f(0.0), flat=z, set=~z, fault=z, x=f(0.0),
                    edge=np.full(n, "e", dtype=object), lane=np.zeros(n, np.int64))


def fault_specs(n):
    window = st.tuples(st.floats(0.0, 3.0), st.one_of(st.none(), st.floats(0.1, 2.0)))
    host = st.one_of(st.none(), st.integers(0, n - 1))

    def spec(kind):
        return st.builds(lambda w, h, a, b: FaultSpec(kind, at=w[0], duration=w[1], host=h,
                                                      **{"noise": dict(sigma_gap=a, sigma_rate=b),
                                                         "dropout": dict(probability=min(a / 3, 1.0)),
                                                         "latency": dict(latency=a / 3),
                                                         "stuck": {}, "ghost": dict(distance=a * 20 + 1, speed=b * 5),
                                                         "gps_limit": dict(limit=a * 10 + 1)}[kind]),
                         window, host, st.floats(0.0, 3.0), st.floats(0.0, 3.0))

    kinds = ("noise", "dropout", "latency", "stuck", "ghost", "gps_limit")
    return st.lists(st.one_of([spec(k) for k in kinds]), max_size=6)


radars = st.one_of(st.just(RadarParams.ideal()), st.just(RadarParams()),
                   st.builds(lambda lat, a, b, sg, sr: RadarParams(latency=lat, alpha=a, beta=b, sigma_gap=sg,
                                                                   sigma_rate=sr),
                             st.sampled_from([0.0, 0.1, 0.3]), st.floats(0.05, 1.0), st.floats(0.05, 1.0),
                             st.floats(0.0, 1.0), st.floats(0.0, 1.0)))


def both_read(n, radar, faults, steps, seed, labels):
    a = SensorSuite.from_seed(n, DT, seed, radar, faults, compiled=True)
    b = SensorSuite.from_seed(n, DT, seed, radar, faults, compiled=False)
    rng = np.random.default_rng(seed)
    changed = False
    for k in range(steps):
        v = rng.uniform(0.0, 30.0, n)
        gap = np.where(rng.random(n) < 0.15, np.inf, rng.uniform(0.0, 120.0, n))
        vl = np.where(np.isfinite(gap), rng.uniform(0.0, 30.0, n), np.nan)
        codes = np.where(np.isfinite(gap), rng.choice([3, 5, 6, 0], n, p=[0.7, 0.15, 0.1, 0.05]), 4)
        truth = snapshot(k * DT, gap, vl, v, codes, labels)
        sa, sb = a.read(truth), b.read(snapshot(k * DT, gap, vl, v, codes, labels))
        for name in ("gap", "v_leader", "v_limit", "new_target"):
            assert_same(f"step {k} {name}", getattr(sa, name), getattr(sb, name))
        assert_same("truth untouched", truth.gap, gap)
        changed |= not np.array_equal(sb.gap, gap)
    return changed


@PROPS
@given(n=st.integers(1, 4), radar=radars, data=st.data(), seed=st.integers(0, 10_000), labels=st.booleans())
def test_compiled_suite_equals_numpy(n, radar, data, seed, labels):
    both_read(n, radar, data.draw(fault_specs(n)), 40, seed, labels)


def test_every_fault_at_once_changes_the_readings_and_both_paths_agree():
    faults = (FaultSpec("ghost", at=0.5, duration=1.0, distance=10.0), FaultSpec("latency", at=1.0, latency=0.3, host=1),
              FaultSpec("dropout", at=1.5, duration=1.0, probability=0.5), FaultSpec("noise", at=0.2, sigma_gap=1.0,
                                                                                   sigma_rate=0.5, host=0),
              FaultSpec("stuck", at=2.5, duration=0.5, host=2), FaultSpec("gps_limit", at=0.0, limit=30.0))
    for labels in (False, True):
        assert both_read(3, RadarParams(), faults, 50, 3, labels)


@pytest.mark.parametrize("faults", [(), (FaultSpec("ghost", at=0.3, duration=0.5, distance=10.0),)])
def test_noise_floor_drawn_in_blocks_reads_as_the_numpy_path(faults):
    # n = 700: the compiled path draws its noise floor (the only draw without dropout or noise
    # faults) two steps at a time, so 9 steps cross several blocks and end inside one
    assert both_read(700, RadarParams(), faults, 9, 11, True)
