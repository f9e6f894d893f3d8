"""traffic.penetration (issue 10): hosts drawn from the demand's own cars by seed, taken over in
place, and the speed spread of the whole traffic (cosim.results.comparison.SpeedSpread)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim.results.comparison import SpeedSpread, TrafficMetrics
from cosim.runner import run_scenario
from cosim.scenario.model import load

ROOT = Path(__file__).resolve().parents[1]


def _chunk(t, vehicle, role, v, edge):
    n = len(t)
    return {"t": np.asarray(t, float), "vehicle": np.asarray(vehicle, object), "role": np.asarray(role, object),
            "v": np.asarray(v, float), "edge": np.asarray(edge, object),
            "string_pos": np.array([0 if r == "host" else -1 for r in role]), "state": np.full(n, "", object),
            "v_limit": np.full(n, 30.0), "a": np.full(n, np.nan), "jerk": np.full(n, np.nan), "x": np.zeros(n)}


def test_speed_spread_is_numpys_population_std_over_chunks():
    rng = np.random.default_rng(1)
    v = 25.0 + 3.0 * rng.standard_normal(10_001)
    s = SpeedSpread()
    for part in np.array_split(v, 7):
        s.add(part)
    assert s.std() == pytest.approx(float(np.std(v)), rel=1e-12)
    assert SpeedSpread().std() is None


def test_traffic_metrics_spread_covers_hosts_and_traffic_from_t0_and_the_route_apart():
    """A synthetic log: rows before t = 0 and of a lead are left out; the route spread keeps its edges."""
    m = TrafficMetrics(1.0, all_traffic=True, route_edges=("e1", "e2"))
    m.add(_chunk([-1.0, 0.0, 0.0, 0.0, 0.0], ["a", "host0", "b", "c", "lead"],
                 ["traffic", "host", "traffic", "traffic", "lead"], [99.0, 10.0, 20.0, 30.0, 99.0],
                 ["e1", "e1", "e2", "x", "e1"]))
    m.add(_chunk([1.0, 1.0], ["host0", "b"], ["host", "traffic"], [12.0, 18.0], ["e2", "x"]))
    row = m.finish({})
    assert row["speed_std"] == pytest.approx(np.std([10.0, 20.0, 30.0, 12.0, 18.0]), abs=1e-4)
    assert row["speed_std_route"] == pytest.approx(np.std([10.0, 20.0, 12.0]), abs=1e-4)
    assert TrafficMetrics(1.0).finish({})["speed_std"] is None  # not every vehicle logged: no spread


def _short(tmp_path: Path, rate: float, name: str) -> Path:
    text = (ROOT / "scenarios" / "a10_penetration.toml").read_text()
    text = text.replace("duration = 120.0", "duration = 20.0").replace("penetration = 0.3", f"penetration = {rate}")
    text = text.replace('name = "a10_penetration"', f'name = "{name}"')
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    return f


def test_the_draw_is_deterministic_by_seed_and_nested():
    sc3 = load(ROOT / "scenarios" / "a10_penetration.toml")
    p3 = sc3.penetration
    assert p3.route == "a10_east" and p3.eligible > 20
    assert len(p3.drawn) == round(0.3 * p3.eligible)
    assert load(ROOT / "scenarios" / "a10_penetration.toml").penetration.drawn == p3.drawn
    assert sc3.hosts.count == len(p3.drawn)


@pytest.mark.sumo
def test_penetration_runs_take_over_the_drawn_cars_and_write_the_spread(tmp_path):
    out = {}
    for rate, name in ((0.0, "pen0"), (0.3, "pen30")):
        f = _short(tmp_path, rate, name)
        r = run_scenario(load(f), tmp_path / name, plot=False, quiet=True, jobs=1)
        assert r.complete and not r.failed, r.summary["variants"]["hosts"].get("error")
        out[rate] = json.loads((tmp_path / name / "summary.json").read_text())
    s0, s3 = (out[r]["variants"]["hosts"] for r in (0.0, 0.3))
    assert s0["penetration"]["drawn"] == 0 and s0["penetration"]["hosts"] == 0
    p = s3["penetration"]
    drawn = load(_short(tmp_path, 0.3, "again")).penetration.drawn
    assert p["drawn"] == len(drawn) > 0
    # every host is a drawn car, taken over under its own ID; the rest stayed human
    assert 0 < p["hosts"] == len(p["taken_over"]) and set(p["taken_over"]) <= set(drawn)
    for s in (s0, s3):
        row = out[0.0 if s is s0 else 0.3]["comparison"]["hosts"]
        assert row["speed_std"] is not None and row["speed_std"] > 0
        assert row["speed_std_route"] is not None and 0 < row["speed_std_route"]
    import pandas as pd

    log = pd.read_parquet(tmp_path / "pen30" / "log.parquet")
    hosts = log[log.role == "host"]
    assert set(hosts.vehicle) == set(p["taken_over"])
    assert not set(p["taken_over"]) & set(log[log.role == "traffic"].vehicle)  # logged once, as hosts
    first = hosts[hosts.t == 0].sort_values("string_pos")
    assert list(first.vehicle) == p["taken_over"]  # front first
    log0 = pd.read_parquet(tmp_path / "pen0" / "log.parquet")
    assert (log0.role == "host").sum() == 0 and set(p["taken_over"]) <= set(log0.vehicle)  # 0 %: they stay human


def _variant_of(tmp_path: Path, old: str, new: str) -> Path:
    text = (ROOT / "scenarios" / "a10_penetration.toml").read_text()
    assert old in text, old
    f = tmp_path / "v.toml"
    f.write_text(text.replace(old, new))
    return f


def test_another_seed_draws_other_cars_and_a_lower_rate_a_subset(tmp_path):
    base = load(ROOT / "scenarios" / "a10_penetration.toml").penetration
    other = load(_variant_of(tmp_path, "seed = 42", "seed = 7")).penetration
    assert other.eligible == base.eligible and len(other.drawn) == len(base.drawn)
    assert other.drawn != base.drawn
    low = load(_variant_of(tmp_path, "penetration = 0.3", "penetration = 0.1")).penetration
    assert 0 < len(low.drawn) < len(base.drawn) and set(low.drawn) < set(base.drawn)


def test_cacc_is_taken_with_penetration_and_draws_the_same_cars(tmp_path):
    """A cacc host's V2V partner is its radar leader when that is a host (tests/test_cacc_penetration.py)."""
    f = _variant_of(tmp_path, 'controller = "edacc"', 'controller = "cacc"')
    sc = load(f)
    assert sc.penetration.drawn == load(ROOT / "scenarios" / "a10_penetration.toml").penetration.drawn
    assert sc.variants[0].blocks[0].controller == "cacc"


def test_the_shipped_sweep_has_four_rates_two_controllers_three_seeds_and_a_cohort_of_over_100_cars():
    """The study's cohort (scenarios/a10_penetration.toml): the passenger cars departing on a10_east in
    the 150 s before the take-over at 700 s; the sweep crosses 0/10/30/100 % with edacc and cacc hosts
    and seeds 42, 43, 44."""
    from cosim.sweep.spec import load_sweep

    sw = load_sweep(ROOT / "scenarios" / "sweeps" / "a10_penetration.toml")
    assert [p.values for p in sw.params] == [(0.0, 0.1, 0.3, 1.0), ("edacc", "cacc")]
    assert sw.params[1].key == "variants.hosts.controller"
    assert sw.replications is not None and (sw.replications.count, sw.replications.seed) == (3, 42)
    assert sw.replications.key == "scenario.seed"
    p = load(ROOT / "scenarios" / "a10_penetration.toml").penetration
    assert p.eligible > 100 and p.window == 150.0 and p.margin == 1800.0
