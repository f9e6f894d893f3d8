"""The resizable motorway: a length and a lane count, built by the real netconvert into tmp_path."""

from __future__ import annotations

import pytest

from cosim.road import networks
from cosim.road.networks import NetworkError, SpeedZone

KMH = 1 / 3.6


def test_long_one_lane_motorway(tmp_path):
    info = networks.network("motorway", length=100_000.0, lanes=1, cache_dir=tmp_path)
    assert info.main_route == ("mw0", "mw1", "mw2", "mw3")
    assert info.lanes == (1, 1, 1, 1)
    # four equal edges of 25 km and three junction passages of ~0.1 m
    assert info.length == pytest.approx(100_000.0, abs=1.0)
    import sumolib

    net = sumolib.net.readNet(str(info.net_file))
    assert [round(net.getEdge(e).getLength(), 3) for e in info.main_route] == pytest.approx([25_000.0] * 4, abs=0.2)
    # the default network is another build, unchanged
    default = networks.network("motorway", cache_dir=tmp_path)
    assert default.net_file != info.net_file and default.lanes == (3, 3, 3, 3)
    assert default.length == pytest.approx(12_000.3, abs=0.01)


def test_zones_on_a_resized_motorway(tmp_path):
    info = networks.network("motorway", [SpeedZone(40_000.0, 41_000.0, 50 * KMH)], length=60_000.0, lanes=2,
                            cache_dir=tmp_path)
    assert set(info.lanes) == {2} and len(info.main_route) > 4
    assert info.speed_limits == pytest.approx(sorted([50 * KMH, 120 * KMH]), abs=1e-6)
    with pytest.raises(NetworkError, match="outside the main route"):
        networks.network("motorway", [SpeedZone(70_000.0, 71_000.0, 50 * KMH)], length=60_000.0, cache_dir=tmp_path)


@pytest.mark.parametrize("kw, message", [
    (dict(length=0.0), "length must be"),
    (dict(length=2e6), "length must be"),
    (dict(length=float("nan")), "length must be"),
    (dict(lanes=0), "lanes must be"),
    (dict(lanes=2.5), "lanes must be"),
    (dict(lanes=True), "lanes must be"),
])
def test_bad_sizes(tmp_path, kw, message):
    with pytest.raises(NetworkError, match=message):
        networks.network("motorway", cache_dir=tmp_path, **kw)


def test_only_the_motorway_resizes(tmp_path):
    for name in ("onramp", "A10KW"):
        with pytest.raises(NetworkError, match="only motorway, ring can be resized"):
            networks.network(name, length=20_000.0, cache_dir=tmp_path)


STRING = """
[scenario]
name = "long-string"
network = "motorway"
duration = 2.0
log_traffic = "none"
[hosts]
count = 400
speed = 20.0
set_speed = 25.0
gap = 35.0
[lead]
speed = 20.0
gap = 35.0
[variants.v]
controller = "sumo-acc"
"""


@pytest.mark.sumo
def test_a_string_longer_than_the_default_motorway_runs_on_a_motorway_table(tmp_path):
    """400 hosts (15.9 km of string) do not fit the default 12 km motorway; with [motorway] length and
    lanes the CLI runs them on a 20 km one-lane road, and the written scenario keeps the table."""
    import subprocess
    import sys
    from pathlib import Path

    import pandas as pd

    from cosim.road.networks import network_size
    from cosim.scenario.model import load

    root = Path(__file__).resolve().parents[1]
    env = {**__import__("os").environ, "PYTHONPATH": str(root)}
    short, long_ = tmp_path / "short.toml", tmp_path / "long.toml"
    short.write_text(STRING)
    long_.write_text(STRING + "[motorway]\nlength = 20000.0\nlanes = 1\n")
    out = subprocess.run([sys.executable, "-m", "cosim", "validate", str(short)], capture_output=True, text=True, env=env)
    assert out.returncode == 2 and "[motorway] length sets a longer one" in out.stderr
    sc = load(long_)
    assert network_size(sc) == {"length": 20000.0, "lanes": 1}
    assert network_size(load(short)) == {}
    out = subprocess.run([sys.executable, "-m", "cosim", "run", str(long_), "--no-plot", "--quiet", "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    df = pd.read_parquet(tmp_path / "out" / "log.parquet")
    hosts = df[df.role == "host"]
    # every host inserted (the front one 15.9 km along the road) and driving, all in the one lane
    assert hosts.vehicle.nunique() == 400 and (hosts.lane == 0).all() and (hosts.v > 15.0).all()
    assert set(hosts.edge) <= {"mw0", "mw1", "mw2", "mw3", ":n1_0", ":n2_0", ":n3_0"} and "mw3" in set(hosts.edge)
    assert load(tmp_path / "out" / "scenario.toml").motorway == sc.motorway
