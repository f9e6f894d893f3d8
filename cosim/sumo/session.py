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

import sys
from typing import Any, Callable

from ..road import sumo_home


def preload_library() -> Callable[[], None]:
    """Start loading libsumo's shared library (`_libsumo.so`: dlopen, no Python import) in a thread;
    returns the function that waits for it.

    For the runner's fork start (cosim.procs): a worker's `import libsumo` spends about 0.1 s in
    dlopen and SUMO's static initialisers, in every worker.  Loaded in the parent while it warms the
    kernels (cosim.prewarm.warm_kernels), the library is inherited by every worker, whose import then
    only runs the extension's init and traci's Python (about 0.04 s).  libc's dlopen is called
    through ctypes, which releases the GIL for a foreign call (ctypes.CDLL itself would hold it and
    stop the warm-up): measured in the fifth session, the warm-up took 0.08 s longer while the
    library loaded beside it (the loader's lock, which numba's symbol lookups need too) and each
    worker's start 0.09 s less.  No simulation starts and `libsumo` is not imported (not in
    sys.modules: the parent stays clean for fork).  Without libsumo, or if dlopen fails, it does
    nothing: the worker's import then reports the problem as before.  Call the returned function
    before forking (no thread may run then).

    While the library loads, the calling thread imports what the worker's `import libsumo` takes from
    Python: the pure-Python traci package (libsumo's __init__ imports traci's constants, exceptions and
    domain modules; traci imports sumolib), Python work that runs beside the loader instead of after it.
    Measured on the 2-core machine (tenth session, 4 rounds): the parent's preload and warm-up together
    took 0.19-0.25 s instead of 0.26-0.28 s, and each worker's `import libsumo` 0.02-0.045 s instead of
    0.053-0.093 s.  traci opens no connection on import (cosim.procs still forks); where
    LIBSUMO_AS_TRACI or LIBTRACI_AS_TRACI is set, `import traci` would load libsumo itself, and is left
    to the worker."""
    import ctypes
    import importlib.machinery
    import importlib.util
    import os
    import threading

    try:
        spec = importlib.util.find_spec("libsumo")  # the package's location only: its __init__ is not run
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.submodule_search_locations:
        return lambda: None
    names = [os.path.join(d, "_libsumo" + suffix) for d in spec.submodule_search_locations
             for suffix in importlib.machinery.EXTENSION_SUFFIXES]
    path = next((p for p in names if os.path.isfile(p)), None)
    if path is None:
        return lambda: None
    try:
        libc = ctypes.CDLL(None)
        dlopen = libc.dlopen
    except (OSError, AttributeError):  # no libc dlopen here (not Linux)
        return lambda: None
    dlopen.restype, dlopen.argtypes = ctypes.c_void_p, [ctypes.c_char_p, ctypes.c_int]
    flags = sys.getdlopenflags()  # the flags Python's import will use: the same handle is found then
    thread = threading.Thread(target=dlopen, args=(os.fsencode(path), flags), name="cosim-libsumo-preload",
                              daemon=True)
    thread.start()
    if "LIBSUMO_AS_TRACI" not in os.environ and "LIBTRACI_AS_TRACI" not in os.environ:
        try:
            import traci  # noqa: F401
        except Exception:  # noqa: BLE001, S110 - a broken traci: the worker's `import libsumo` reports it, as before
            pass
    return thread.join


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
    lane_vehicles: Callable[[str], tuple]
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
            self.lane_vehicles = raw.lane_getLastStepVehicleIDs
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
            self.lane_vehicles = api.lane.getLastStepVehicleIDs
            self.step = api.simulationStep
            self.collisions = api.simulation.getCollisions
            self.teleports = api.simulation.getStartingTeleportNumber
            self.arrived = api.simulation.getArrivedIDList
            self.departed = api.simulation.getDepartedIDList


def api_errors(api: Any) -> tuple[type[Exception], ...]:
    """The exception classes through which `api` (the libsumo or the traci module) reports SUMO's
    errors: TraCIException (a bad command: no such lane, a vehicle that cannot be inserted) and
    FatalTraCIError (SUMO itself stopped).  libsumo defines its own two classes, traci its two.
    (Importing libsumo rebinds traci.exceptions.TraCIException to libsumo's class; traci's own
    connection raises the class its package exports, `traci.TraCIException`, which is the one here.)"""
    return api.TraCIException, api.FatalTraCIError


class SumoSession:
    """One SUMO simulation, in-process through libsumo (or sumo-gui through traci); a context manager.

    `errors`: the exception classes of SUMO's errors through the API in use (`api_errors`), known
    from the start of `with` on, so that a caller can tell them from any other exception, a failed
    start of SUMO included."""

    def __init__(self, args: list[str], gui: bool = False):
        self.args = list(args)
        self.gui = gui
        self.api: Any = None
        self.calls: Calls | None = None
        self.errors: tuple[type[Exception], ...] = ()

    def __enter__(self) -> "SumoSession":
        home = sumo_home()
        if self.gui:
            import traci as api  # sumo-gui cannot run in-process

            command = [str(home / "bin" / "sumo-gui"), "--start", "--quit-on-end"]
        else:
            import libsumo as api

            command = [str(home / "bin" / "sumo")]
        self.errors = api_errors(api)
        api.start(command + self.args)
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


__all__ = ["Calls", "SumoSession", "api_errors", "preload_library"]
