"""CACC hosts drawn from the traffic (traffic.penetration): a host's V2V partner is its radar leader
when that leader is a host (cosim.hosts.radar_partners, CACCGroup.set_partners), otherwise it runs
on its ACC fallback; a link whose partner changes drops the old partner's beacons (V2VChannel.forget).

References: the channel's own contract (a beacon sent at step k arrives at k + delay steps), and the
CACC's degradation rule (no beacon younger than the timeout after the timeout: degraded)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim.control.edacc import Measurements
from cosim.control.params import ControllerParams
from cosim.hosts import CACCGroup, HostBlock, build_groups, radar_partners
from cosim.v2v import ChannelParams

ROOT = Path(__file__).resolve().parents[1]
DT = 0.1  # s


def test_radar_partners_are_the_leaders_that_are_hosts():
    ids = ["a", "b", "c", "d"]
    assert radar_partners(["", "a", "x", "b"], ids).tolist() == [-1, 0, -1, 1]
    assert radar_partners(["d", "c", "b", "a"], ids).tolist() == [3, 2, 1, 0]  # any order, not the string's
    assert radar_partners([], []).size == 0


def _group(n=3, delay=0.1):
    block = HostBlock(n, "cacc", plant="lag", tau=0.5, params=ControllerParams(time_headway=0.6), set_speed=30.0,
                      v2v=ChannelParams(delay=delay, loss=0.0))
    (g,) = build_groups((block,), 20.0, dt_plant=0.1, start="engaged")
    assert isinstance(g, CACCGroup)
    return g


def _m(n=3):
    return Measurements.free_road(n, v=20.0, v_set=30.0, gap=np.r_[np.inf, np.full(n - 1, 30.0)],
                                  v_leader=np.r_[np.nan, np.full(n - 1, 21.0)])


def test_a_host_receives_its_partner_s_beacons_and_one_without_a_partner_degrades():
    g = _group()
    sent = []
    for k in range(10):
        g.set_partners(np.array([-1, 0, -1]))  # host1 follows host0; host2 follows a human car
        d = g.step(_m(), DT).decision
        sent.append(g.a_des.copy())
    # host1 holds host0's a_des of the step before (delay 0.1 s = one step); host2 never got a beacon
    assert g.channel.value[1] == pytest.approx(sent[-2][0], abs=1e-12)
    assert np.isnan(g.channel.value[2]) and np.isnan(g.channel.value[0])
    assert d.degraded.tolist() == [True, False, True]  # after the 0.3 s timeout


def test_a_new_partner_s_beacons_replace_the_old_ones_and_nothing_is_taken_for_another_car_s():
    g = _group()
    for _ in range(10):
        g.set_partners(np.array([-1, 0, 1]))
        g.step(_m(), DT)
    assert np.isfinite(g.channel.value[2])
    g.set_partners(np.array([-1, 0, 0]))  # host2's radar leader is now host0 (host1 changed lane)
    assert np.isnan(g.channel.value[2])  # host1's beacon in hand is dropped, and those in flight
    d = g.step(_m(), DT).decision
    assert np.isnan(g.channel.value[2]) and d.degraded[2]  # host0's first beacon is still in flight
    before = g.a_des[0]
    g.set_partners(np.array([-1, 0, 0]))
    d = g.step(_m(), DT).decision
    assert g.channel.value[2] == pytest.approx(before, abs=1e-12) and not d.degraded[2]  # host0's, one step later


def test_set_partners_refuses_indices_outside_the_group():
    g = _group()
    for bad in ([0, 1, 3], [-2, 0, 0], [0, 1]):
        with pytest.raises(ValueError, match="partners"):
            g.set_partners(np.array(bad))


@pytest.mark.sumo
def test_cacc_penetration_pairs_with_host_leaders_only(tmp_path):
    """The shipped penetration scenario with cacc, 20 s: hosts behind a host are connected, hosts
    behind a human car run degraded (ACC fallback), no collision."""
    import pandas as pd

    from cosim.runner import run_scenario
    from cosim.scenario.model import load

    text = (ROOT / "scenarios" / "a10_penetration.toml").read_text()
    for a, b in (("duration = 120.0", "duration = 20.0"), ('\ncontroller = "edacc"', '\ncontroller = "cacc"')):
        assert a in text
        text = text.replace(a, b)
    f = tmp_path / "pc.toml"
    f.write_text(text)
    r = run_scenario(load(f), tmp_path / "out", plot=False, quiet=True, jobs=1)
    assert r.complete and not r.failed
    s = json.loads((tmp_path / "out" / "summary.json").read_text())["variants"]["hosts"]
    assert s["collisions"]["count"] == 0 and s["penetration"]["hosts"] > 10
    log = pd.read_parquet(tmp_path / "out" / "log.parquet")
    h = log[(log.role == "host") & (log.t >= 1.0)]  # after the first timeout
    behind_host = h.leader.isin(set(h.vehicle))
    assert behind_host.sum() > 50 and (~behind_host).sum() > 50
    assert h[~behind_host].v2v_degraded.mean() > 0.95  # a human leader sends nothing
    assert h[behind_host].v2v_degraded.mean() < 0.05  # a host leader does (but for the step after a change)
