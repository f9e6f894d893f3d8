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
