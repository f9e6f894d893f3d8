"""One SUMO simulation held in an object: in-process through libsumo, or sumo-gui through traci.

This and cosim.sumo.sensing / cosim.sumo.bridge are the only modules that call SUMO; the
simulator module is imported when a session starts and kept on it (`session.api`), never
in a module-level global.  libsumo allows one simulation per process, so the runner starts
every variant in a process of its own.

`session.calls` binds, once, the functions a step calls per vehicle.  Under libsumo these
are the `_libsumo` functions themselves, which skip the Python wrapper of `libsumo.vehicle`
(shared/notes/libsumo.md: about 30% less read time; benchmarks/bench_calls.py measures it).
Direct getters, not subscriptions: subscriptions were measured 2-4 times slower under
libsumo, and they slow `simulationStep` too.
"""

from __future__ import annotations

from typing import Any, Callable

from ..road import sumo_home


class Calls:
    """The per-vehicle SUMO functions of a step, bound once (plain attributes, no lookups per call).

    leader(vid, dist) -> (leader ID, gap minus the follower's minGap), with ID "" when none."""

    speed: Callable[[str], float]
    leader: Callable[[str, float], tuple[str, float]]
    lane_id: Callable[[str], str]
    distance: Callable[[str], float]
    slope: Callable[[str], float]
    neighbors: Callable[[str, int], list]
    set_speed: Callable[[str, float], None]
    lane_max_speed: Callable[[str], float]
    lane_edge: Callable[[str], str]
    edge_lanes: Callable[[str], int]
    # per step, not per vehicle
    step: Callable[[], None]
    collisions: Callable[[], tuple]
    teleports: Callable[[], int]
    arrived: Callable[[], tuple]
    departed: Callable[[], tuple]

    def __init__(self, api: Any):
        raw = getattr(api, "_libsumo", None)
        if raw is not None:  # libsumo: the C++ functions directly
            self.speed = raw.vehicle_getSpeed
            self.leader = raw.vehicle_getLeader  # ("", -1.0) when none, whatever setLegacyGetLeader says
            self.lane_id = raw.vehicle_getLaneID
            self.distance = raw.vehicle_getDistance
            self.slope = raw.vehicle_getSlope
            self.neighbors = raw.vehicle_getNeighbors
            self.set_speed = raw.vehicle_setSpeed
            self.lane_max_speed = raw.lane_getMaxSpeed
            self.lane_edge = raw.lane_getEdgeID
            self.edge_lanes = raw.edge_getLaneNumber
            # libsumo.simulationStep without its step-listener loop (cosim registers no step listener)
            self.step = raw.simulation_step
            self.collisions = raw.simulation_getCollisions
            self.teleports = raw.simulation_getStartingTeleportNumber
            self.arrived = raw.simulation_getArrivedIDList
            self.departed = raw.simulation_getDepartedIDList
        else:  # traci (sumo-gui): its methods; getLeader returns None when there is no leader
            V = api.vehicle
            get_leader = V.getLeader
            self.speed = V.getSpeed
            self.leader = lambda vid, dist: get_leader(vid, dist) or ("", -1.0)
            self.lane_id = V.getLaneID
            self.distance = V.getDistance
            self.slope = V.getSlope
            self.neighbors = V.getNeighbors
            self.set_speed = V.setSpeed
            self.lane_max_speed = api.lane.getMaxSpeed
            self.lane_edge = api.lane.getEdgeID
            self.edge_lanes = api.edge.getLaneNumber
            self.step = api.simulationStep
            self.collisions = api.simulation.getCollisions
            self.teleports = api.simulation.getStartingTeleportNumber
            self.arrived = api.simulation.getArrivedIDList
            self.departed = api.simulation.getDepartedIDList


class SumoSession:
    """One SUMO simulation, in-process through libsumo (or sumo-gui through traci); a context manager."""

    def __init__(self, args: list[str], gui: bool = False):
        self.args = list(args)
        self.gui = gui
        self.api: Any = None
        self.calls: Calls | None = None

    def __enter__(self) -> "SumoSession":
        home = sumo_home()
        if self.gui:
            import traci as api  # sumo-gui cannot run in-process

            api.start([str(home / "bin" / "sumo-gui"), "--start", "--quit-on-end"] + self.args)
        else:
            import libsumo as api

            api.start([str(home / "bin" / "sumo")] + self.args)
        self.api = api
        self.calls = Calls(api)
        return self

    def __exit__(self, *exc) -> None:
        if self.api is not None:
            try:
                self.api.close()
            except Exception:  # noqa: BLE001 - closing a dead session must not hide the real error
                pass
            self.api = None
            self.calls = None

    @property
    def version(self) -> str:
        if self.api is None:
            return ""
        return str(self.api.getVersion()[1]).removeprefix("SUMO ").strip()


__all__ = ["Calls", "SumoSession"]
