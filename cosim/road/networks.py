"""Road networks: cosim's own plain-XML networks and the A10KW network shipped with SUMO.

* ``motorway`` and ``onramp`` are cosim's own networks (MIT).  Their plain node/edge XML lives in
  ``sumo_networks/<name>/``.  They are built with netconvert the first time they are used and
  cached outside the repository (see :func:`cache_root`).  A scenario may declare speed-limit
  zones on them (:class:`SpeedZone`).  These are written into the edge file as netconvert
  ``<split pos=".." speed=".."/>`` elements before the build, so each set of zones is a network
  of its own, with its own cache folder.
* ``ring`` is cosim's own ring road (cosim.road.ring): a circle of a given circumference
  (default 230 m, Sugiyama et al. 2008) and lane count, built from generated plain XML, with
  rerouters in an additional file so that vehicles circulate forever.  Its main route is the
  ring's edges once round, and ``NetworkInfo.additional_files`` names the file to load.
* ``A10KW`` is OpenStreetMap data (ODbL-1.0) shipped inside the eclipse-sumo wheel.  It is loaded
  from the installed package and never copied.

This module does not import libsumo; only the bridge does.  sumolib and sumo are imported lazily
inside functions.  The module has no import-time side effects; its only module-level state is a memo of
`netconvert --version` per binary (see :func:`_netconvert_version`), which is also kept on disk in
the cache folder.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from ..resources import data_dir

# SpeedZone, NetworkError, MIN_ZONE_LENGTH, MAX_LANES, RING_DEFAULT_CIRCUMFERENCE and sumo_home live in
# cosim.road (the package: what the scenario's model reads without building a network); re-exported here
# beside network() for the modules that build or check networks (the scenario's checks, the OSM and ring
# modules, the fuzzer) and the tests.
from . import (  # noqa: F401
    MAX_LANES,
    MAX_ROAD_LENGTH,
    MIN_ZONE_LENGTH,
    RING_DEFAULT_CIRCUMFERENCE,
    NetworkError,
    SpeedZone,
    check_zones,
    sumo_home,
)

# The plain XML of the own networks: sumo_networks/ at the top of the repository, shipped in the
# wheel as package data (cosim.resources finds either).  Built networks go to cache_root().
NETWORKS_DIR = data_dir("sumo_networks")

# Options for every build of an own network.  They are part of the cache key.  With --precision 6
# a limit of 50 km/h reaches SUMO as 13.888889 m/s; the default of 2 decimals would give 13.89.
# With --offset.disable-normalization the net keeps the plain-XML coordinates, so x is the
# distance along the motorway.
NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--no-turnarounds", "true",
    "--precision", "6",
    "--offset.disable-normalization", "true",
)

MIT_LICENCE = "MIT (cosim's own network)"
OSM_LICENCE = (
    "ODbL-1.0: OpenStreetMap data (c) OpenStreetMap contributors; "
    "shipped in the eclipse-sumo wheel (SUMO: EPL-2.0 OR GPL-2.0-or-later)"
)
A10KW_ZONE_MESSAGE = "speed zones by position are only for own networks; use timed speed signs on A10KW"

SNAP = 0.5  # m: a zone boundary this close to an edge end moves onto the node (no tiny edges)
_META_FORMAT = 1  # bump when meta.json changes; it is part of the cache key
_META_FILE = "meta.json"
_TOL = 1e-6  # m


@dataclass(frozen=True)
class NetworkInfo:
    name: str  # "motorway", "onramp", "A10KW"
    kind: str  # "plain" (own XML, built by netconvert) or "osm" (shipped with SUMO)
    net_file: Path  # the .net.xml to load (built/cached, or the file inside the wheel)
    main_route: tuple[str, ...]  # edge IDs of the main carriageway, in driving order
    ramp_route: tuple[str, ...]  # edge IDs from the on-ramp into the main carriageway (empty when none)
    length: float  # m, length of main_route
    lanes: tuple[int, ...]  # lane count of each edge of main_route
    speed_limits: tuple[float, ...]  # m/s, distinct lane speed limits along main_route, sorted
    licence: str
    additional_files: tuple[Path, ...] = ()  # SUMO additional files the net needs (the ring's rerouters)


@dataclass(frozen=True)
class _Spec:
    name: str
    kind: str
    main_route: tuple[str, ...]
    ramp_route: tuple[str, ...]
    licence: str
    resizable: bool = False  # a straight road whose length and lane count a caller may choose
    osm_net: str = "osm.net.xml"  # kind "osm": the net file's name in tools/game/<name>/


# The ramp route runs from the ramp to the end of the main carriageway: its tail is the tail of
# main_route, so a vehicle can be given it as is.
_SPECS: tuple[_Spec, ...] = (
    _Spec("motorway", "plain", ("mw0", "mw1", "mw2", "mw3"), (), MIT_LICENCE, resizable=True),
    _Spec("onramp", "plain", ("mw_in", "mw_accel", "mw_out"), ("ramp", "mw_accel", "mw_out"), MIT_LICENCE),
    _Spec("ring", "ring", ("e0", "e1", "e2", "e3"), (), MIT_LICENCE, resizable=True),
    _Spec("A10KW", "osm", ("264306385", "264308375", "264308383", "4054057", "264308376"), (), OSM_LICENCE),
    # Bremen (tools/game/highway): the hosts' route is the motorway route bremen_main (cosim.road.osm),
    # which the on-ramp bremen_ramp (the ramp route here) merges into at 827-1040 m
    _Spec("highway", "osm", ("145354574", "189597495", "E0", "191842213", "153177809", "153177820"),
          ("153180751", "201283198", "201283198.145", "201283198.145.16", "E0", "191842213", "153177809", "153177820"),
          OSM_LICENCE, osm_net="highway.net.xml"),
)


# --------------------------------------------------------------------------------------- public API


def available() -> list[str]:
    """The names of all networks, own ones first."""
    return [s.name for s in _SPECS]


def network(name: str, zones: Sequence[SpeedZone] = (), *, length: float | None = None,
            lanes: int | None = None, cache_dir: Path | None = None) -> NetworkInfo:
    """The network `name`, with `zones` applied, built and cached if needed.

    `length` (m) and `lanes` resize a resizable network (the motorway: default 12 km, 3 lanes;
    its four edges keep equal lengths), so that a long string fits in one lane; every size is
    a network of its own, with its own cache folder.  For the ring, `length` is its
    circumference (default :data:`RING_DEFAULT_CIRCUMFERENCE`) and `lanes` its lane count
    (default 1); zones are refused on it.  `cache_dir` is the folder the built
    networks go in (default: :func:`cache_root`).  Raises NetworkError for an unknown name, a
    size on a network that cannot be resized or out of range, zones that do not fit the
    route, zones on A10KW, and when netconvert fails.
    """
    spec = _spec(name)
    if (length is not None or lanes is not None) and not spec.resizable:
        raise NetworkError(f"{name}: only {', '.join(s.name for s in _SPECS if s.resizable)} can be resized")
    return _network(spec, zones, cache_dir, version=None, size=(length, lanes))


def network_size(sc: Any) -> dict[str, Any]:
    """The keyword arguments of :func:`network` for the scenario `sc` (a cosim.scenario.model.Scenario):
    its ring's size ([ring]), or its motorway's ([motorway]); {} for a network of fixed size."""
    if sc.ring is not None:
        return {"length": sc.ring.circumference, "lanes": sc.ring.lanes}
    if sc.motorway is not None:
        return sc.motorway.size()
    return {}


def describe_all(*, cache_dir: Path | None = None) -> list[NetworkInfo]:
    """NetworkInfo of every network without zones (for `cosim networks`)."""
    version: str | None = None
    infos = []
    for spec in _SPECS:
        if spec.kind in ("plain", "ring") and version is None:
            version = _netconvert_version(_netconvert())
        infos.append(_network(spec, (), cache_dir, version=version))
    return infos


def format_table(infos: Iterable[NetworkInfo]) -> str:
    """A plain-text table: name, kind, length km, lanes, limits km/h, licence."""
    header = ("name", "kind", "length km", "lanes", "limits km/h", "licence")
    rows = [header]
    for i in infos:
        lo, hi = min(i.lanes), max(i.lanes)
        lanes = str(lo) if lo == hi else f"{lo}-{hi}"
        limits = "/".join(f"{round(v * 3.6, 1):g}" for v in i.speed_limits)
        rows.append((i.name, i.kind, f"{i.length / 1000:.2f}", lanes, limits, i.licence))
    widths = [max(len(r[c]) for r in rows) for c in range(len(header) - 1)]
    right = {2}  # numbers right-aligned
    lines = []
    for r in rows:
        cells = [r[c].rjust(w) if c in right else r[c].ljust(w) for c, w in enumerate(widths)]
        lines.append("  ".join(cells + [r[-1]]).rstrip())
    return "\n".join(lines)


def cache_root(cache_dir: Path | None = None) -> Path:
    """Where built networks are cached, per user and never in the install tree: `cache_dir`,
    else ``$COSIM_CACHE_DIR/networks`` (``$COSIM_CACHE``, its older name, too), else
    ``$XDG_CACHE_HOME/cosim/networks`` (``~/.cache/cosim/networks``)."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("COSIM_CACHE_DIR") or os.environ.get("COSIM_CACHE")
    if env:
        return Path(env).expanduser() / "networks"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "cosim" / "networks"


# ----------------------------------------------------------------------------------------- dispatch


def _spec(name: str) -> _Spec:
    for s in _SPECS:
        if s.name == name:
            return s
    raise NetworkError(f"unknown network {name!r}; available: {', '.join(available())}")


def _network(spec: _Spec, zones: Sequence[SpeedZone], cache_dir: Path | None, version: str | None,
             size: tuple[float | None, int | None] = (None, None)) -> NetworkInfo:
    zones = tuple(_as_zone(z) for z in zones)
    if spec.kind == "osm":
        if zones:
            raise NetworkError(A10KW_ZONE_MESSAGE)
        return _osm_network(spec)
    if spec.kind == "ring":
        if zones:
            raise NetworkError("ring: speed zones by position are not supported on the ring; use timed speed signs")
        return _ring_network(spec, cache_dir, *size)
    return _plain_network(spec, zones, cache_root(cache_dir), version, size)


def _as_zone(z: Any) -> SpeedZone:
    if isinstance(z, SpeedZone):
        return z
    try:
        return SpeedZone(float(z.start), float(z.end), float(z.speed))
    except AttributeError as exc:
        raise NetworkError(f"not a speed zone: {z!r}") from exc


def _osm_network(spec: _Spec) -> NetworkInfo:
    # readNet of A10KW takes about 0.08 s, so its metadata is not cached.
    net_file = sumo_home() / "tools" / "game" / spec.name / spec.osm_net
    if not net_file.is_file():
        raise NetworkError(f"{spec.name}: {net_file} not found in the eclipse-sumo package")
    m = _measure(net_file, spec.main_route, spec.ramp_route)
    return NetworkInfo(spec.name, spec.kind, net_file, spec.main_route, spec.ramp_route,
                       m["length"], tuple(m["lanes"]), tuple(m["speed_limits"]), spec.licence)


def _ring_network(spec: _Spec, cache_dir: Path | None, length: float | None, lanes: int | None) -> NetworkInfo:
    """The ring road (cosim.road.ring) as a NetworkInfo: its edges once round are the main route."""
    from . import ring as ringmod  # noqa: PLC0415  (ring imports this module)

    circumference = RING_DEFAULT_CIRCUMFERENCE if length is None else length
    n_lanes = 1 if lanes is None else lanes
    if isinstance(n_lanes, bool) or not isinstance(n_lanes, int) or not 1 <= n_lanes <= MAX_LANES:
        raise NetworkError(f"ring: lanes must be an integer from 1 to {MAX_LANES}, not {n_lanes!r}")
    info = ringmod.ring(circumference, n_lanes, cache_dir=cache_dir)
    return NetworkInfo(spec.name, spec.kind, info.net_file, info.edges, (), info.length, (n_lanes,) * info.n_edges,
                       (round(info.speed, 6),), spec.licence, (info.additional_file,))


# ------------------------------------------------------------------------------ own (plain) networks


def _plain_network(spec: _Spec, zones: tuple[SpeedZone, ...], root: Path, version: str | None,
                   size: tuple[float | None, int | None] = (None, None)) -> NetworkInfo:
    src = NETWORKS_DIR / spec.name
    nod_path, edg_path = src / f"{spec.name}.nod.xml", src / f"{spec.name}.edg.xml"
    try:
        nod_text = nod_path.read_text(encoding="utf-8")
        edg_text = edg_path.read_text(encoding="utf-8")
    except OSError as exc:
        raise NetworkError(f"{spec.name}: cannot read its plain XML: {exc}") from exc
    if size != (None, None):
        nod_text, edg_text = _resized(spec.name, nod_text, edg_text, *size)

    main_route, ramp_route = spec.main_route, spec.ramp_route
    if zones:
        edg_text, pieces = _zoned_edges(spec.name, nod_text, edg_text, spec.main_route, zones)
        main_route = tuple(p for e in spec.main_route for p in pieces[e])
        ramp_route = tuple(p for e in spec.ramp_route for p in pieces.get(e, (e,)))

    exe = _netconvert()
    if version is None:
        version = _netconvert_version(exe)
    key = _cache_key(spec.name, nod_text, edg_text, version)
    folder = root / f"{spec.name}-{key[:16]}"
    meta = _read_meta(folder)
    if meta is None:
        meta = _build(spec, folder, nod_text, edg_text, main_route, ramp_route, zones, exe, version, key)
    return NetworkInfo(spec.name, spec.kind, folder / meta["net_file"], tuple(meta["main_route"]),
                       tuple(meta["ramp_route"]), meta["length"], tuple(meta["lanes"]),
                       tuple(meta["speed_limits"]), spec.licence)


def _cache_key(name: str, nod_text: str, edg_text: str, version: str) -> str:
    h = hashlib.sha256()
    for part in (f"cosim-network/{_META_FORMAT}", name, nod_text, edg_text, version, " ".join(NETCONVERT_OPTIONS)):
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()


def _read_meta(folder: Path) -> dict | None:
    """The metadata of a complete cached build in `folder`, or None."""
    try:
        meta = json.loads((folder / _META_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if meta.get("format") != _META_FORMAT or not (folder / str(meta.get("net_file"))).is_file():
        return None
    return meta


def build_atomically(folder: Path, fill: Callable[[Path], dict]) -> dict:
    """Build a network folder in one step: `fill(tmp)` writes the files into a temp folder beside
    `folder` and returns their meta (saved as meta.json), then the temp folder is renamed into place.
    A folder another process finished first is used as it is; an incomplete one is replaced."""
    root = folder.parent
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=root))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp makes it 0700; the cache may be shared read-only
        meta = fill(tmp)
        (tmp / _META_FILE).write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
        if folder.exists() and _read_meta(folder) is None:
            shutil.rmtree(folder, ignore_errors=True)  # an incomplete folder left by hand
        try:
            os.replace(tmp, folder)
        except OSError:
            # Another process put its (identical) build there first: use it.
            done = _read_meta(folder)
            if done is None:
                raise
            return done
        return meta
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _build(spec: _Spec, folder: Path, nod_text: str, edg_text: str, main_route: tuple[str, ...],
           ramp_route: tuple[str, ...], zones: tuple[SpeedZone, ...], exe: Path, version: str,
           key: str) -> dict:
    """Build into a temp folder beside `folder`, then rename it into place in one step."""

    def fill(tmp: Path) -> dict:
        nod, edg, net = f"{spec.name}.nod.xml", f"{spec.name}.edg.xml", f"{spec.name}.net.xml"
        (tmp / nod).write_text(nod_text, encoding="utf-8")
        (tmp / edg).write_text(edg_text, encoding="utf-8")
        cmd = [str(exe), "--node-files", nod, "--edge-files", edg, *NETCONVERT_OPTIONS, "-o", net]
        try:
            proc = subprocess.run(cmd, cwd=tmp, env=_sumo_env(), capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.SubprocessError) as exc:
            raise NetworkError(f"{spec.name}: cannot run netconvert: {exc}") from exc
        (tmp / "netconvert.log").write_text(
            " ".join(cmd) + "\n" + proc.stdout + proc.stderr, encoding="utf-8")
        if proc.returncode != 0 or not (tmp / net).is_file():
            raise NetworkError(
                f"{spec.name}: netconvert failed (exit code {proc.returncode}): {proc.stderr.strip()}")
        m = _measure(tmp / net, main_route, ramp_route)
        return {
            "format": _META_FORMAT,
            "name": spec.name,
            "kind": spec.kind,
            "net_file": net,
            "main_route": list(main_route),
            "ramp_route": list(ramp_route),
            **m,
            "zones": [[z.start, z.end, z.speed] for z in zones],
            "netconvert_version": version,
            "netconvert_warnings": [ln for ln in proc.stderr.splitlines() if ln.startswith("Warning")],
            "sha256": key,
        }

    return build_atomically(folder, fill)


def _netconvert() -> Path:
    exe = sumo_home() / "bin" / ("netconvert.exe" if sys.platform == "win32" else "netconvert")
    if not exe.is_file():
        raise NetworkError(f"netconvert not found at {exe}")
    return exe


def _sumo_env() -> dict[str, str]:
    # With SUMO_HOME set netconvert validates the XML against its schemas and warns about nothing.
    return {**os.environ, "SUMO_HOME": str(sumo_home())}


def _netconvert_version(exe: Path) -> str:
    """The first line of `netconvert --version`, e.g. 'Eclipse SUMO netconvert 1.28.0'.

    Running netconvert costs about 0.1 s, which every run paid in its parent and again in each
    worker.  The answer is remembered per process (workers forked from the parent inherit it),
    keyed by the binary's path, size, mtime and inode, so that a replaced netconvert is asked
    again."""
    try:
        st = Path(exe).stat()
        stamp = (str(exe), st.st_size, st.st_mtime_ns, st.st_ino)
    except OSError:
        return _ask_netconvert_version(exe)
    return _known_version(stamp)


@functools.lru_cache(maxsize=8)
def _known_version(stamp: tuple[str, int, int, int]) -> str:
    # the one memo of this module: an answer of netconvert, a pure function of its binary; also kept
    # in the network cache (VERSION_FILE), as starting netconvert cost every run 0.1-0.2 s
    path = cache_root() / VERSION_FILE
    try:
        known = json.loads(path.read_text(encoding="utf-8"))
        if known.get("stamp") == list(stamp) and isinstance(known.get("version"), str):
            return known["version"]
    except (OSError, ValueError, AttributeError):
        pass
    version = _ask_netconvert_version(Path(stamp[0]))
    try:  # atomically: a unique temporary file renamed onto it; a cache that cannot be written is no error
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{VERSION_FILE}.", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump({"stamp": list(stamp), "version": version}, f)
        os.replace(tmp, path)
    except OSError:
        pass
    return version


VERSION_FILE = "netconvert-version.json"  # in cache_root(): the last `netconvert --version` and its binary's stamp


def _ask_netconvert_version(exe: Path) -> str:
    try:
        proc = subprocess.run([str(exe), "--version"], env=_sumo_env(), capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError) as exc:
        raise NetworkError(f"cannot run netconvert: {exc}") from exc
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        raise NetworkError(f"netconvert --version failed (exit code {proc.returncode}): {proc.stderr.strip()}")
    return lines[0].strip()


# ----------------------------------------------------------------------------------------- resize


def _resized(name: str, nod_text: str, edg_text: str, length: float | None,
             lanes: int | None) -> tuple[str, str]:
    """The plain XML of a straight road stretched to `length` (m) and with `lanes` lanes per edge.

    Node x coordinates scale about the first node, so every edge keeps its share of the length."""
    nodes_root, edges_root = _parse_xml(nod_text), _parse_xml(edg_text)
    notes = []
    if length is not None:
        if not (isinstance(length, (int, float)) and math.isfinite(length) and 0 < length <= MAX_ROAD_LENGTH):
            raise NetworkError(f"{name}: length must be > 0 and <= {MAX_ROAD_LENGTH:g} m, not {length!r}")
        nodes = list(nodes_root.iter("node"))
        xs = [float(n.get("x")) for n in nodes]
        x0, base = min(xs), max(xs) - min(xs)
        if any(float(n.get("y")) != 0.0 for n in nodes) or any(e.get("shape") for e in edges_root.iter("edge")):
            raise NetworkError(f"{name}: only a straight road along x can be resized")
        for n, x in zip(nodes, xs):
            n.set("x", repr(x0 + (x - x0) * float(length) / base))
        notes.append(f"length {float(length):g} m")
    if lanes is not None:
        if isinstance(lanes, bool) or not isinstance(lanes, int) or not 1 <= lanes <= MAX_LANES:
            raise NetworkError(f"{name}: lanes must be an integer from 1 to {MAX_LANES}, not {lanes!r}")
        for e in edges_root.iter("edge"):
            e.set("numLanes", str(lanes))
        notes.append(f"{lanes} lane(s)")
    desc = ", ".join(notes)
    out = []
    for root in (nodes_root, edges_root):
        ET.indent(root, space="    ")
        out.append(f'<?xml version="1.0" encoding="UTF-8"?>\n<!-- generated by cosim from {name}: {desc} -->\n'
                   f"{ET.tostring(root, encoding='unicode')}\n")
    return out[0], out[1]


# ------------------------------------------------------------------------------------------ zones


def _parse_xml(text: str) -> ET.Element:
    return ET.fromstring(text, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))


def _plain_route(name: str, nod_text: str, edg_text: str, route: tuple[str, ...]) -> list[tuple[str, float, float]]:
    """(edge ID, geometric length, speed) of each route edge, as written in the plain XML."""
    nodes = {n.get("id"): (float(n.get("x")), float(n.get("y"))) for n in _parse_xml(nod_text).iter("node")}
    edges = {e.get("id"): e for e in _parse_xml(edg_text).iter("edge")}
    out = []
    for eid in route:
        e = edges.get(eid)
        if e is None:
            raise NetworkError(f"{name}: edge {eid!r} of the main route is not in its edge file")
        if e.get("speed") is None:
            raise NetworkError(f"{name}: edge {eid!r} has no speed attribute")
        shape = e.get("shape")
        if shape:
            pts = [tuple(float(c) for c in p.split(",")[:2]) for p in shape.split()]
        else:
            pts = [nodes[e.get("from")], nodes[e.get("to")]]
        length = sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))
        out.append((eid, length, float(e.get("speed"))))
    return out


def _zone_plan(edges: Sequence[tuple[str, float, float]],
               zones: Sequence[SpeedZone]) -> list[list[tuple[float, float]]]:
    """For each route edge (id, length, speed): its pieces as (start pos on the edge, speed).

    The first piece starts at 0.  Consecutive pieces differ in speed.  Zone boundaries within
    SNAP of an edge end or of another boundary are moved there.  Raises NetworkError for
    zones outside the route or overlapping each other.
    """
    total = sum(length for _, length, _ in edges)
    ordered = check_zones(zones)
    for z in ordered:
        if z.end > total + _TOL:
            raise NetworkError(
                f"speed zone {z.start:g}-{z.end:g} m lies outside the main route (0-{total:g} m)")

    plan = []
    offset = 0.0
    for _, length, base in edges:
        cuts = [0.0]
        bounds = sorted(p - offset for z in ordered for p in (z.start, z.end))
        for p in bounds:
            if SNAP <= p <= length - SNAP and p - cuts[-1] >= SNAP:
                cuts.append(p)
        cuts.append(length)
        pieces: list[tuple[float, float]] = []
        for a, b in zip(cuts, cuts[1:]):
            mid = offset + (a + b) / 2
            speed = next((z.speed for z in ordered if z.start <= mid < z.end), base)
            if not pieces or pieces[-1][1] != speed:
                pieces.append((a, speed))
        plan.append(pieces)
        offset += length
    return plan


def _fmt_pos(pos: float) -> str:
    return f"{pos:.2f}".rstrip("0").rstrip(".")


def _zoned_edges(name: str, nod_text: str, edg_text: str, route: tuple[str, ...],
                 zones: Sequence[SpeedZone]) -> tuple[str, dict[str, tuple[str, ...]]]:
    """The edge file with the zones as <split> elements, and the IDs each route edge is split into."""
    plan = _zone_plan(_plain_route(name, nod_text, edg_text, route), zones)
    root = _parse_xml(edg_text)
    by_id = {e.get("id"): e for e in root.iter("edge")}
    pieces_of: dict[str, tuple[str, ...]] = {}
    for eid, pieces in zip(route, plan):
        e = by_id[eid]
        base = float(e.get("speed"))
        if len(pieces) > 1 and e.find("split") is not None:
            raise NetworkError(f"{name}: edge {eid!r} already has <split> elements; zones cannot split it")
        if pieces[0][1] != base:
            e.set("speed", repr(pieces[0][1]))
        ids = [eid]
        for pos, speed in pieces[1:]:
            new = f"{eid}.{_fmt_pos(pos)}"
            while new in by_id or new in ids:
                new += "_"
            ET.SubElement(e, "split", {"pos": repr(pos), "speed": repr(speed), "id": new,
                                       "idBefore": ids[-1], "idAfter": new})
            ids.append(new)
        pieces_of[eid] = tuple(ids)
    ET.indent(root, space="    ")
    desc = ", ".join(f"{z.start:g}-{z.end:g} m at {z.speed:g} m/s" for z in sorted(zones, key=lambda z: z.start))
    text = ET.tostring(root, encoding="unicode")
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f"<!-- generated by cosim from {name}.edg.xml with speed zones: {desc} -->\n{text}\n"), pieces_of


# ---------------------------------------------------------------------------------------- measure


def _measure(net_file: Path, main_route: tuple[str, ...], ramp_route: tuple[str, ...]) -> dict:
    """Length, lanes and speed limits of the main route in a built net (read with sumolib)."""
    import sumolib  # noqa: PLC0415  (lazy)

    try:
        net = sumolib.net.readNet(str(net_file), withInternal=True)
    except Exception as exc:  # sumolib raises whatever the XML parser raises
        raise NetworkError(f"cannot read {net_file}: {exc}") from exc
    for label, route in (("main", main_route), ("ramp", ramp_route)):
        for eid in route:
            if not net.hasEdge(eid):
                raise NetworkError(f"{net_file}: edge {eid!r} of the {label} route is missing")
    edges = [net.getEdge(eid) for eid in main_route]
    length = sum(e.getLength() for e in edges)
    for a, b in zip(main_route, main_route[1:]):
        length += _passage(net, a, b, net_file)
    for a, b in zip(ramp_route, ramp_route[1:]):
        _passage(net, a, b, net_file)
    return {
        "length": round(length, 6),
        "lanes": [e.getLaneNumber() for e in edges],
        "speed_limits": sorted({round(lane.getSpeed(), 6) for e in edges for lane in e.getLanes()}),
    }


def _passage(net: Any, a: str, b: str, net_file: Path) -> float:
    """The length driven through the junction from edge a to edge b (shortest lane connection)."""
    conns = net.getEdge(a).getOutgoing().get(net.getEdge(b), [])
    if not conns:
        raise NetworkError(f"{net_file}: edge {a!r} is not connected to {b!r}")
    best = math.inf
    for c in conns:
        total, via = 0.0, c.getViaLaneID()
        for _ in range(100):  # a chain of internal lanes (internal junctions)
            if not via:
                break
            lane = net.getLane(via)
            total += lane.getLength()
            outs = lane.getOutgoing()
            via = outs[0].getViaLaneID() if outs else ""
        best = min(best, total)
    return best
