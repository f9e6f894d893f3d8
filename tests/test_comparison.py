"""The comparison table (cosim.results.comparison) from hand-made log chunks, and its plot."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.results.comparison import (
    METRICS,
    TrafficMetrics,
    comparison_table,
    plot_comparison,
)


def chunk(t0: float, n_steps: int, dt: float = 0.1) -> dict:
    """Two hosts and one traffic car: host0 at 30 m/s under a 27.78 m/s limit (speeding) in Brake, host1 at
    20 m/s in Trail, accelerations +-1 m/s^2 alternating (RMS 1), jerk 0 but one NaN per host."""
    t = np.repeat(t0 + dt * np.arange(n_steps), 3)
    k = np.tile(np.arange(3), n_steps)
    step = np.repeat(np.arange(n_steps), 3)
    v = np.where(k == 0, 30.0, np.where(k == 1, 20.0, 50.0))
    return {
        "t": t, "string_pos": np.where(k < 2, k, -1), "vehicle": np.array(["host0", "host1", "car"], object)[k],
        "state": np.array(["Brake", "Trail", ""], object)[k], "v": v, "v_limit": np.full(t.size, 27.78),
        "a": np.where(step % 2 == 0, 1.0, -1.0), "jerk": np.where(step == 0, np.nan, 0.0),
        "x": v * (t - 0.0),
    }


def test_metrics_of_two_chunks():
    m = TrafficMetrics(0.1)
    m.add(chunk(0.0, 10))
    m.add(chunk(1.0, 10))
    row = m.finish({"counts": {"cut_in": 2}, "cut_in_min_gap": 12.5, "cut_in_min_ttc": None,
                    "host_collisions": 0, "host_teleports": 0, "background_teleports": 3})
    assert list(row) == [k for k, _, _ in METRICS]
    assert row["brake_time"] == pytest.approx(2.0)  # host0: 20 rows of 0.1 s
    assert row["speeding_time"] == pytest.approx(2.0)  # host0 only (30 > 27.78 + 0.56); the car is no host
    assert row["rms_accel"] == pytest.approx(1.0) and row["rms_jerk"] == 0.0
    assert row["mean_speed"] == pytest.approx(25.0)  # (30 + 20) / 2
    assert row["travel_time_per_km"] == pytest.approx((1000 / 30 + 1000 / 20) / 2, rel=1e-3)
    assert (row["cut_ins"], row["cut_in_min_gap"], row["background_teleports"]) == (2, 12.5, 3)


def test_speeding_needs_more_than_2_kmh():
    m = TrafficMetrics(0.1)
    c = chunk(0.0, 5)
    c["v"] = np.where(c["string_pos"] == 0, 27.78 + 1.9 / 3.6, c["v"])
    m.add(c)
    assert m.finish()["speeding_time"] == 0.0


def test_table_and_plot(tmp_path):
    m = TrafficMetrics(0.1)
    m.add(chunk(0.0, 4))
    table = comparison_table({"edacc": {"traffic": m.finish()}, "broken": {"error": "x"}})
    assert list(table) == ["edacc"]
    p = plot_comparison(table, tmp_path / "comparison.png", "t")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_comparison({}, tmp_path / "none.png") is None and not (tmp_path / "none.png").exists()
    import sys

    assert "matplotlib.pyplot" not in sys.modules  # the Agg canvas, as every cosim plot


def test_travel_time_and_completion_per_host():
    """host0 arrives at 1.85 s (the bridge's record), host1 does not: completed 1 of 2, the travel
    time is host0's, and per_host has both, with each host's speeding time."""
    m = TrafficMetrics(0.1)
    m.add(chunk(0.0, 10))
    row = m.finish(arrivals=[{"t": 1.85, "vehicle": "host0", "travel_time": 1.85, "distance": 27.0}],
                   hosts=["host0", "host1"])
    assert (row["completed"], row["hosts"]) == (1, 2)
    assert row["travel_time"] == row["travel_time_max"] == 1.85
    assert row["per_host"]["host0"] == {"completed": True, "travel_time": 1.85, "distance": pytest.approx(27.0),
                                        "speeding_time": pytest.approx(1.0)}
    assert row["per_host"]["host1"]["completed"] is False and row["per_host"]["host1"]["travel_time"] is None
    assert row["per_host"]["host1"]["speeding_time"] == 0.0  # 20 m/s under 27.78
    none = TrafficMetrics(0.1)
    none.add(chunk(0.0, 3))
    r = none.finish()
    assert (r["completed"], r["hosts"], r["travel_time"]) == (0, 2, None)


def test_speeding_counts_in_a_lower_limit_zone_from_1_s_in():
    """host0 meets a drop 27.78 -> 22.22 m/s at t = 1.0 s and slows from 30 m/s at 2 m/s^2: the zone
    rows start 1 s after the drop; the excess there is v - 22.22 (analytic), speeding while it exceeds
    2 km/h.  A rise of the limit ends the zone."""
    dt = 0.1
    t = np.round(np.arange(0.0, 6.0, dt), 10)
    lim = np.where(t < 1.0, 27.78, np.where(t < 5.0, 22.22, 33.33))
    v = np.maximum(30.0 - 2.0 * np.maximum(t - 1.0, 0.0), 22.22)
    cols = {"t": t, "string_pos": np.zeros(t.size, int), "vehicle": np.full(t.size, "host0", object),
            "state": np.full(t.size, "Speed_Limit", object), "v": v, "v_limit": lim, "a": np.zeros(t.size),
            "jerk": np.zeros(t.size), "x": np.cumsum(v) * dt}
    whole = TrafficMetrics(dt)
    whole.add(cols)
    split = TrafficMetrics(dt)  # the zone carries across chunks
    for sl in (slice(0, 13), slice(13, 33), slice(33, None)):
        split.add({k: a[sl] for k, a in cols.items()})
    for m in (whole, split):
        row = m.finish()
        inside = (t >= 2.0 - 1e-9) & (t < 5.0)
        assert row["zone_excess_max"] == pytest.approx(float(np.max(v[inside] - lim[inside])))  # 28 - 22.22 at 2 s
        assert row["zone_speeding_time"] == pytest.approx(np.count_nonzero(inside & (v - lim > 2 / 3.6)) * dt)
    flat = TrafficMetrics(dt)
    flat.add({**cols, "v_limit": np.full(t.size, 27.78)})
    assert flat.finish()["zone_excess_max"] is None and flat.finish()["zone_speeding_time"] == 0.0
