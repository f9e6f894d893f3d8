"""A ring road of a given circumference, on which SUMO vehicles circulate forever.

For Sugiyama-style experiments (Sugiyama et al. 2008: 22 cars on a 230 m ring) and long runs.

The network.  `n_edges` (default 4) edges e0 .. e{n-1}, each a quarter (1/n) of a circle,
from node n_i to n_{i+1}, closing the loop; `lanes` lanes per edge (spreadType "center", so
the lanes lie symmetrically about the circle).  Plain node/edge XML is written and built with
netconvert, through cosim.road.networks (its netconvert, options, environment, cache folder
and cache check are reused, not copied), and cached per (circumference, lanes, n_edges, speed,
netconvert version).

Exact circumference.  netconvert cuts every edge back at its junction and adds an internal
lane (about 0.3 m here) through it, and SUMO gives all lanes of an edge one length.  The build
therefore runs twice: once to measure the internal lanes, then with each edge's `length`
attribute set to (circumference - sum of internal lanes) / n_edges.  The loop a vehicle drives
(edges plus internal lanes, measured with sumolib) is then the requested circumference on every
lane, to 1e-3 m (checked).

Circulating forever (measured with libsumo 1.28, tests/test_ring.py).  A route that ends
makes the vehicle leave the network at its last edge.  Four ways kept 22 Krauss cars on a
230 m ring for 600 s with no arrival, with identical trajectories (same seed):
1. two rerouters on opposite edges, each giving the vehicles a destination on the other one
   (``<destProbReroute>``, the method of SUMO's own tools/game/racing), so every route is
   extended before it ends;
2. a ``<routeProbReroute>`` on every edge with the loop route starting (and ending) there;
3. a route with ``repeat="100000"`` (finite: 100000 laps);
4. ``vehicle.setRoute`` from Python whenever a vehicle reaches the last edges of its route
   (a per-vehicle call every step).
cosim uses (1): no Python in the loop and no end.  The build writes
``ring.add.xml`` beside the net: the two rerouters (active from 0 to 1e9 s) and one route per
start edge, ``ring_from_e<i>`` = the edges from e<i> once round, to insert vehicles with.
Load it with ``-a``/``--additional-files``.  :meth:`RingInfo.slots` gives evenly spaced
insertion positions (edge, lane position).

This module does not import libsumo (only the bridge does); sumolib is imported lazily.
"""

from __future__ import annotations

import hashlib
import math
import subprocess
from dataclasses import dataclass
from pathlib import Path

from . import networks
from .networks import NetworkError

RING_FORMAT = 1  # part of the cache key; bump when the generated files change
LANE_WIDTH = 3.2  # m, netconvert's default lane width
DEFAULT_SPEED = 50.0 / 3.6  # m/s, lane speed limit (urban 50 km/h; the ring's cars are far slower)
REROUTER_END = 1e9  # s, the rerouters' interval end ("forever")
POINTS_PER_M = 0.5  # shape points per metre of arc (at least 8 per edge)
_ADD_FILE = "ring.add.xml"
_NET_FILE = "ring.net.xml"
_LENGTH_TOL = 1e-3  # m


@dataclass(frozen=True)
class RingInfo:
    circumference: float  # m, as requested, and the loop length driven on every lane
    lanes: int
    n_edges: int
    speed: float  # m/s, lane speed limit
    net_file: Path
    additional_file: Path  # rerouters + ring_from_e<i> routes
    edges: tuple[str, ...]  # e0 .. e{n-1}, in driving order
    edge_length: float  # m, each edge (its `length` attribute)
    internal_lengths: tuple[float, ...]  # m, the internal lane after each edge (junction n_{i+1})
    length: float  # m, measured loop length (edges + internal lanes)

    def route_id(self, edge: str) -> str:
        """The route that starts on `edge` and goes once round (defined in the additional file)."""
        if edge not in self.edges:
            raise NetworkError(f"ring: no edge {edge!r} (edges: {', '.join(self.edges)})")
        return f"ring_from_{edge}"

    def edge_start(self, i: int) -> float:
        """m, distance along the ring from the start of e0 to the start of edge i."""
        return sum(self.edge_length + self.internal_lengths[j] for j in range(i))

    def locate(self, s: float) -> tuple[str, float]:
        """(edge, lane position) of the point at distance s (m) from the start of e0, round the ring.

        A point inside a junction's internal lane moves on to the start of the next edge."""
        s = s % self.length
        for i, e in enumerate(self.edges):
            start = self.edge_start(i)
            if s < start + self.edge_length:
                return e, max(s - start, 0.0)
            if s < start + self.edge_length + self.internal_lengths[i]:
                return self.edges[(i + 1) % self.n_edges], 0.0
        return self.edges[0], 0.0

    def distance(self, edge: str, pos: float) -> float:
        """m, distance along the ring from the start of e0 to (edge, lane position)."""
        return self.edge_start(self.edges.index(edge)) + pos

    def slots(self, n: int, offset: float = 0.0) -> list[tuple[str, float]]:
        """n evenly spaced insertion points (edge, lane position), the first at distance `offset`,
        the others following it backwards (vehicle k is at offset - k L / n), so that vehicle k + 1
        is the follower of vehicle k."""
        if n < 1:
            raise ValueError(f"ring: n = {n!r} vehicles must be >= 1")
        return [self.locate(offset - k * self.length / n) for k in range(n)]


def _check(circumference: float, lanes: int, n_edges: int, speed: float) -> None:
    def finite(x) -> bool:
        return isinstance(x, (int, float)) and math.isfinite(x)

    if int(lanes) != lanes or lanes < 1:
        raise NetworkError(f"ring: lanes = {lanes!r} must be an integer >= 1")
    if int(n_edges) != n_edges or n_edges < 3:
        raise NetworkError(f"ring: n_edges = {n_edges!r} must be an integer >= 3")
    if not (finite(speed) and speed > 0):
        raise NetworkError(f"ring: speed = {speed!r} must be > 0 m/s")
    if not finite(circumference):
        raise NetworkError(f"ring: circumference = {circumference!r} must be a finite number of metres")
    radius = circumference / (2 * math.pi)
    if radius <= lanes * LANE_WIDTH or circumference / n_edges < 10.0:
        raise NetworkError(f"ring: circumference = {circumference!r} m is too small for {lanes} lane(s) and "
                           f"{n_edges} edges (needs a radius > {lanes * LANE_WIDTH:g} m and >= 10 m per edge)")


def plain_xml(circumference: float, lanes: int = 1, n_edges: int = 4, speed: float = DEFAULT_SPEED,
              edge_length: float | None = None) -> tuple[str, str]:
    """(nodes, edges) plain XML of the ring; `edge_length` sets each edge's length attribute (m)."""
    _check(circumference, lanes, n_edges, speed)
    r = circumference / (2 * math.pi)
    nod = ['<?xml version="1.0" encoding="UTF-8"?>',
           f"<!-- cosim ring road: circumference {circumference!r} m, {n_edges} edges -->", "<nodes>"]
    for i in range(n_edges):
        a = 2 * math.pi * i / n_edges
        nod.append(f'    <node id="n{i}" x="{r * math.cos(a):.6f}" y="{r * math.sin(a):.6f}" type="priority"/>')
    nod.append("</nodes>")
    edg = ['<?xml version="1.0" encoding="UTF-8"?>', "<edges>"]
    arc = circumference / n_edges
    k = max(8, int(math.ceil(arc * POINTS_PER_M)))
    length = f' length="{edge_length:.6f}"' if edge_length is not None else ""
    for i in range(n_edges):
        a0, a1 = 2 * math.pi * i / n_edges, 2 * math.pi * (i + 1) / n_edges
        pts = " ".join(f"{r * math.cos(a0 + (a1 - a0) * j / k):.6f},{r * math.sin(a0 + (a1 - a0) * j / k):.6f}"
                       for j in range(k + 1))
        edg.append(f'    <edge id="e{i}" from="n{i}" to="n{(i + 1) % n_edges}" numLanes="{lanes}" '
                   f'speed="{speed:.6f}" spreadType="center" shape="{pts}"{length}/>')
    edg.append("</edges>")
    return "\n".join(nod) + "\n", "\n".join(edg) + "\n"


def additional_xml(n_edges: int) -> str:
    """The rerouters that keep vehicles circulating, and the ring_from_e<i> routes."""
    edges = [f"e{i}" for i in range(n_edges)]
    a, b = edges[0], edges[n_edges // 2]
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             "<!-- cosim ring road: vehicles circulate forever (see cosim/road/ring.py) -->", "<additional>"]
    for i in range(n_edges):
        lines.append(f'    <route id="ring_from_{edges[i]}" edges="{" ".join(edges[i:] + edges[:i])}"/>')
    for name, on, dest in (("ring_rr_a", a, b), ("ring_rr_b", b, a)):
        lines.append(f'    <rerouter id="{name}" edges="{on}">')
        lines.append(f'        <interval begin="0" end="{REROUTER_END:g}"><destProbReroute id="{dest}"/></interval>')
        lines.append("    </rerouter>")
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def ring(circumference: float, lanes: int = 1, *, n_edges: int = 4, speed: float = DEFAULT_SPEED,
         cache_dir: Path | None = None) -> RingInfo:
    """The ring network, built with netconvert and cached (see the module doc).

    Raises NetworkError for bad arguments or a failed build."""
    _check(circumference, lanes, n_edges, speed)
    exe = networks._netconvert()
    version = networks._netconvert_version(exe)
    h = hashlib.sha256()
    for part in (f"cosim-ring/{RING_FORMAT}", repr(float(circumference)), str(int(lanes)), str(int(n_edges)),
                 repr(float(speed)), version, " ".join(networks.NETCONVERT_OPTIONS)):
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    key = h.hexdigest()
    folder = networks.cache_root(cache_dir) / f"ring-{key[:16]}"
    meta = networks._read_meta(folder)
    if meta is None or meta.get("kind") != "ring":
        meta = _build(folder, float(circumference), int(lanes), int(n_edges), float(speed), exe, version, key)
    return RingInfo(float(circumference), int(lanes), int(n_edges), float(speed), folder / meta["net_file"],
                    folder / meta["additional_file"], tuple(meta["edges"]), meta["edge_length"],
                    tuple(meta["internal_lengths"]), meta["length"])


def _netconvert(exe: Path, cwd: Path, nod: str, edg: str) -> subprocess.CompletedProcess:
    (cwd / "ring.nod.xml").write_text(nod, encoding="utf-8")
    (cwd / "ring.edg.xml").write_text(edg, encoding="utf-8")
    cmd = [str(exe), "--node-files", "ring.nod.xml", "--edge-files", "ring.edg.xml", *networks.NETCONVERT_OPTIONS,
           "-o", _NET_FILE]
    try:
        proc = subprocess.run(cmd, cwd=cwd, env=networks._sumo_env(), capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.SubprocessError) as exc:
        raise NetworkError(f"ring: cannot run netconvert: {exc}") from exc
    (cwd / "netconvert.log").write_text(" ".join(cmd) + "\n" + proc.stdout + proc.stderr, encoding="utf-8")
    if proc.returncode != 0 or not (cwd / _NET_FILE).is_file():
        raise NetworkError(f"ring: netconvert failed (exit code {proc.returncode}): {proc.stderr.strip()}")
    return proc


def _measure(net_file: Path, edges: list[str]) -> tuple[list[float], list[float]]:
    """(edge lengths, internal passage after each edge) of the built ring, lane 0, with sumolib."""
    import sumolib  # noqa: PLC0415  (lazy)

    try:
        net = sumolib.net.readNet(str(net_file), withInternal=True)
    except Exception as exc:  # sumolib raises whatever the XML parser raises
        raise NetworkError(f"cannot read {net_file}: {exc}") from exc
    lengths = [net.getEdge(e).getLength() for e in edges]
    passages = [networks._passage(net, edges[i], edges[(i + 1) % len(edges)], net_file) for i in range(len(edges))]
    return lengths, passages


def _build(folder: Path, circumference: float, lanes: int, n_edges: int, speed: float, exe: Path, version: str,
           key: str) -> dict:
    edges = [f"e{i}" for i in range(n_edges)]

    def fill(tmp: Path) -> dict:
        nod, edg = plain_xml(circumference, lanes, n_edges, speed)
        _netconvert(exe, tmp, nod, edg)
        _, passages = _measure(tmp / _NET_FILE, edges)
        edge_length = (circumference - sum(passages)) / n_edges
        nod, edg = plain_xml(circumference, lanes, n_edges, speed, edge_length=edge_length)
        proc = _netconvert(exe, tmp, nod, edg)
        lengths, passages = _measure(tmp / _NET_FILE, edges)
        total = sum(lengths) + sum(passages)
        if abs(total - circumference) > _LENGTH_TOL:
            raise NetworkError(f"ring: the built loop is {total:.6f} m long, not {circumference:g} m")
        (tmp / _ADD_FILE).write_text(additional_xml(n_edges), encoding="utf-8")
        return {
            "format": networks._META_FORMAT,  # networks._read_meta checks it
            "kind": "ring",
            "ring_format": RING_FORMAT,
            "net_file": _NET_FILE,
            "additional_file": _ADD_FILE,
            "edges": edges,
            "edge_length": round(edge_length, 6),
            "internal_lengths": [round(p, 6) for p in passages],
            "length": round(total, 6),
            "circumference": circumference,
            "lanes": lanes,
            "speed": speed,
            "netconvert_version": version,
            "netconvert_warnings": [ln for ln in proc.stderr.splitlines() if ln.startswith("Warning")],
            "sha256": key,
        }

    return networks.build_atomically(folder, fill)
