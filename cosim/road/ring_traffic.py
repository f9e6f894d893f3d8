"""Human-driven cars on the ring road, and where the hosts sit among them (Sugiyama-style runs).

A ring scenario (``scenario.network = "ring"``, the ``[ring]`` table, docs/ring.md) puts
``ring.vehicles`` cars on every lane of a ring of ``ring.circumference`` metres, evenly spaced
(:meth:`cosim.road.ring.RingInfo.slots`) with a small random offset each (``ring.jitter``,
drawn from the scenario's seed) that seeds the instability.  On ``hosts.lane`` the cosim
hosts take some of the slots, spread evenly round the ring; every other slot is a human car
driven by SUMO with the car-following model ``ring.model`` and the vType attributes of
:data:`HUMAN_MODELS` (``ring.params`` overrides them).  So a host *replaces* a human car: the
ring holds the same number of vehicles in every variant.

Until ``ring.engage_at`` a host drives as a human car too: its vType is the human model's
(with the host vehicle's length), SUMO drives it, and the log shows no controller state for
it.  At ``engage_at`` the bridge builds its controller and plant at the speed it has then and
commands it from then on at speedMode 0 (cosim.sumo.bridge); it keeps the twin's vType.  A variant with ``human_hosts = true`` never engages: all cars are
human for the whole run, the reference the other variants are compared with (the same seed
gives both the same run up to ``engage_at``).

Pure data and XML strings: the bridge inserts the placements (cosim.sumo.bridge).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..humans import HUMAN_LENGTH, HUMAN_MODELS
from ..xmlattr import quoteattr

HUMAN_TYPE = "cosim_ring_human"
_FIXED = dict(speedFactor=1, speedDev=0)  # every human car the same (no random desired speed)


def human_attrs(model: str, params: Mapping[str, float]) -> dict[str, float]:
    """The model's vType attributes: its defaults, overridden by `params` (validated by the scenario)."""
    return {a.name: float(params.get(a.name, a.default)) for a in HUMAN_MODELS[model]}


def host_human_type(block: int) -> str:
    """The vType a host of block `block` drives with before it engages."""
    return f"cosim_ring_host{block}"


def vtypes_xml(ring: Any, host_lengths: Sequence[float]) -> str:
    """The vType lines (an additional-file fragment) of the human cars of `ring` (the scenario's Ring)
    and, per host block, its human-driven twin with the block's vehicle length."""
    attrs = {"carFollowModel": ring.model, **human_attrs(ring.model, ring.params), **_FIXED}
    if ring.model == "IDM":
        attrs["sigma"] = 0  # SUMO's IDM ignores it; said explicitly

    def vt(tid: str, ln: float, colour: str) -> str:
        body = " ".join(f"{k}={quoteattr(str(v))}" for k, v in {"id": tid, "length": ln, **attrs,
                                                                  "color": colour}.items())
        return f"    <vType {body}/>\n"

    return vt(HUMAN_TYPE, ring.length, "0.7,0.7,0.7") + "".join(
        vt(host_human_type(j), ln, "1,0,0") for j, ln in enumerate(host_lengths))


def engage_step(sc: Any, variant: Any) -> int | None:
    """The step at which the hosts of `variant` engage: 0 off the ring or with ring.engage_at = 0,
    None when they never do (variant.human_hosts)."""
    if sc.ring is None:
        return 0
    if variant.human_hosts:
        return None
    return int(round(sc.ring.engage_at / sc.step))


def ring_info(sc: Any):
    """The scenario's RingInfo (cosim.road.ring; built and cached)."""
    from .ring import ring  # noqa: PLC0415

    return ring(sc.ring.circumference, sc.ring.lanes)


def placements(sc: Any, host_types: Sequence[str]) -> list[Placement]:
    """Every vehicle of the ring scenario `sc` (the hosts with the vTypes `host_types`), see :func:`plan`."""
    r = sc.ring
    return plan(ring_info(sc), vehicles=r.vehicles, lanes=r.lanes, host_lane=sc.hosts.lane, host_types=host_types,
                jitter=r.jitter, seed=sc.seed)


def start_distances(sc: Any) -> dict[str, float]:
    """m, every vehicle's start distance from the start of e0, by ID (the placements' `s`): what the
    ring's summary adds to the log's odometer for a position on the ring (cosim.results.ring_summary)."""
    return {p.vid: round(p.s, 6) for p in placements(sc, [""] * sc.hosts.count)}


def host_slots(n_slots: int, n_hosts: int) -> list[int]:
    """Slot indices of `n_hosts` hosts among `n_slots`, spread evenly (host 0 in slot 0)."""
    if not 1 <= n_hosts <= n_slots:
        raise ValueError(f"ring: {n_hosts} hosts do not fit in {n_slots} slots")
    return [int(np.floor(i * n_slots / n_hosts)) for i in range(n_hosts)]


@dataclass(frozen=True)
class Placement:
    """One vehicle's insertion: ID, vType, route, lane, position on the edge, and ring distance."""

    vid: str
    vtype: str
    route: str
    lane: int
    pos: float  # m, lane position on the edge of `route`'s first edge
    s: float  # m, distance along the ring from the start of e0 (the space-time diagram's position)


def plan(info: Any, *, vehicles: int, lanes: int, host_lane: int, host_types: Sequence[str],
         jitter: float, seed: int) -> list[Placement]:
    """Every vehicle on the ring: the hosts (IDs host0.., vTypes `host_types`) and the human cars.

    `info` is the ring's RingInfo.  Slot k of a lane sits at -k C / vehicles from the start of
    e0 (so the car in slot k + 1 follows the one in slot k), moved by a uniform draw in
    [-jitter / 2, jitter / 2] (numpy's default_rng(seed)); lanes are filled alike."""
    rng = np.random.default_rng(seed)
    c = info.length
    spacing = c / vehicles
    hosts = dict(zip(host_slots(vehicles, len(host_types)), range(len(host_types))))
    out = []
    for lane in range(lanes):
        offsets = rng.uniform(-0.5 * jitter, 0.5 * jitter, vehicles) if jitter > 0 else np.zeros(vehicles)
        for k in range(vehicles):
            s = (-k * spacing + float(offsets[k])) % c
            edge, pos = info.locate(s)
            s = info.distance(edge, pos)  # inside a junction: moved on to the next edge
            if lane == host_lane and k in hosts:
                i = hosts[k]
                out.append(Placement(f"host{i}", host_types[i], info.route_id(edge), lane, pos, s))
            else:
                name = f"human{k}" if lanes == 1 else f"human{lane}_{k}"
                out.append(Placement(name, HUMAN_TYPE, info.route_id(edge), lane, pos, s))
    return out


def markdown_table() -> str:
    """The human models' vType attributes (docs/ring.md, generated by cosim.docgen)."""
    lines = []
    for model, attrs in HUMAN_MODELS.items():
        lines += [f"#### `ring.model = \"{model}\"`", "", "| vType attribute (`ring.params`) | default | unit | source |",
                  "|---|---|---|---|"]
        lines += [f"| `{a.name}` | {a.default:g} | {a.unit} | {a.doc} |" for a in attrs]
        lines += ["", f"Fixed: `speedFactor` 1, `speedDev` 0 (every car alike){'; `sigma` 0 (SUMO ignores it for IDM)' if model == 'IDM' else ''}; `length` = `ring.length` (default {HUMAN_LENGTH:g} m).", ""]
    return "\n".join(lines).rstrip()


__all__ = ["HUMAN_TYPE", "Placement", "engage_step", "host_human_type",
           "host_slots", "human_attrs", "markdown_table", "placements", "plan", "ring_info",
           "start_distances", "vtypes_xml"]
