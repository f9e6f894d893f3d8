"""The road: what the scenario, the SUMO-free harness and the SUMO bridge share about it.

The package holds the road's data, below all three: this module's facts, and the networks in
its submodules (:mod:`cosim.road.networks`: cosim's own networks and SUMO's OSM ones, built
with netconvert and read with sumolib; :mod:`cosim.road.osm`: the OSM networks' routes and
demand; :mod:`cosim.road.ring` and :mod:`cosim.road.ring_traffic`: the ring road and its
cars).  None of them imports libsumo: only the bridge (:mod:`cosim.sumo`) runs SUMO.

* `SpeedZone`: a speed-limit zone by position along a route, with `check_zones` (no
  overlap), the one place these rules live;
* `ZoneLimits`: the legal limit, and the next different limit ahead with its distance,
  at positions along one lane with zones (what a GPS with pre-entered limits reports);
* `sumo_home`: where the SUMO installation of the eclipse-sumo wheel is (its binaries, and
  the networks and route files shipped in ``tools/game``).

This module is pure Python and numpy: it imports nothing of cosim and nothing of SUMO at import
time (`sumo_home` imports the `sumo` package lazily, which only locates the wheel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

MIN_ZONE_LENGTH = 1.0  # m, shorter zones are refused
MAX_LANES = 8  # lanes of the largest own motorway or ring cosim builds (cosim.road.networks; a scenario bound)
MAX_ROAD_LENGTH = 1_000_000.0  # m, the longest resizable road (1000 km; a string of 1000 hosts needs ~50 km)
RING_DEFAULT_CIRCUMFERENCE = 230.0  # m, Sugiyama et al. (2008): 22 cars on a 230 m circuit
_TOL = 1e-6  # m, zones closer than this do not overlap


class NetworkError(ValueError):
    """A road that cannot be: an unknown network, a bad or overlapping speed zone, a failed build."""


@dataclass(frozen=True)
class SpeedZone:
    """A speed-limit zone along the main route (own networks and the harness's lane)."""

    start: float  # m, distance along the main route where the zone starts
    end: float  # m, where it ends (the road's own limit resumes)
    speed: float  # m/s, the legal limit inside

    def __post_init__(self) -> None:
        try:
            finite = all(math.isfinite(v) for v in (self.start, self.end, self.speed))
        except TypeError:
            finite = False
        if not finite:
            raise NetworkError(f"speed zone {self}: start, end and speed must be finite numbers")
        if self.start < 0:
            raise NetworkError(f"speed zone {self}: start must be >= 0 m")
        if self.end - self.start < MIN_ZONE_LENGTH:
            raise NetworkError(f"speed zone {self}: end must be at least {MIN_ZONE_LENGTH:g} m after start")
        if self.speed <= 0:
            raise NetworkError(f"speed zone {self}: speed must be > 0 m/s")


def check_zones(zones: Iterable[SpeedZone]) -> tuple[SpeedZone, ...]:
    """The zones sorted by start; NetworkError if two of them overlap (by more than 1e-6 m)."""
    ordered = tuple(sorted(zones, key=lambda z: z.start))
    for a, b in zip(ordered, ordered[1:]):
        if b.start < a.end - _TOL:
            raise NetworkError(f"speed zones {a.start:g}-{a.end:g} m and {b.start:g}-{b.end:g} m overlap")
    return ordered


class ZoneLimits:
    """Legal limits along one lane: `base` (m/s, inf for none) outside the zones, each zone's inside.

    `at(x)` gives, for positions x (m), (v_limit, next_limit, next_limit_dist): the limit at x,
    the next different limit ahead (inf when none) and the distance to where it starts (inf).
    A few numpy calls per zone boundary, none per position."""

    def __init__(self, zones: Iterable[SpeedZone], base: float = math.inf):
        self.zones = tuple(zones)
        self.base = float(base)
        bounds = sorted({z.start for z in self.zones} | {z.end for z in self.zones})
        # the limit that holds from each boundary on, farthest first (the nearest one ahead wins)
        self._ahead = [(b, self.limit_at(b)) for b in reversed(bounds)]

    def limit_at(self, x: float) -> float:
        """m/s, the limit at one position x (m); a later zone wins where zones touch."""
        lim = self.base
        for z in self.zones:
            if z.start <= x < z.end:
                lim = z.speed
        return lim

    def at(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v_lim = np.full(x.shape, self.base, dtype=float)
        for z in self.zones:
            v_lim = np.where((x >= z.start) & (x < z.end), z.speed, v_lim)
        nxt = np.full(x.shape, np.inf)
        dist = np.full(x.shape, np.inf)
        for b, lim_after in self._ahead:
            ahead = (b > x) & (lim_after != v_lim)
            nxt = np.where(ahead, lim_after, nxt)
            dist = np.where(ahead, b - x, dist)
        return v_lim, nxt, dist


def sumo_home() -> Path:
    """The SUMO installation of the eclipse-sumo wheel (``sumo.SUMO_HOME``: the `sumo` package's folder).

    Found without importing the package, whose import reads the wheel's version through
    importlib.metadata (12 ms of `cosim validate`, python -X importtime; a run's numba imports
    importlib.metadata anyway); as that import does,
    SUMO_HOME and PROJ_LIB/PROJ_DATA are set in os.environ where they are not (SUMO's tools and
    its geo-projection library read them), so that what follows sees the same environment."""
    import importlib.util  # noqa: PLC0415
    import os  # noqa: PLC0415

    spec = importlib.util.find_spec("sumo")
    if spec is None or not spec.submodule_search_locations:  # pragma: no cover - the wheel is a dependency
        raise NetworkError("the eclipse-sumo package is not installed (pip install eclipse-sumo)")
    home = next(iter(spec.submodule_search_locations))  # the package's folder (sumo.SUMO_HOME is its __file__'s)
    os.environ.setdefault("SUMO_HOME", home)
    if not os.environ.get("PROJ_LIB") and not os.environ.get("PROJ_DATA"):
        os.environ["PROJ_LIB"] = os.environ["PROJ_DATA"] = os.path.join(home, "data", "proj")
    return Path(home)


__all__ = ["MAX_LANES", "MAX_ROAD_LENGTH", "MIN_ZONE_LENGTH", "NetworkError", "RING_DEFAULT_CIRCUMFERENCE", "SpeedZone", "ZoneLimits",
           "check_zones", "sumo_home"]
