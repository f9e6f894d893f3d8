"""Sensor models between what the world gives (a `cosim.sensing.Snapshot`) and what the controllers read.

* cosim.sensors.radar: the nominal radar of a production ACC sensor (latency and an alpha-beta
  tracking filter), and the pieces it is built of (`DelayLine`, `AlphaBeta`);
* cosim.sensors.faults: the fault models a scenario injects (noise, dropouts, latency, a stuck
  value, a false target, a wrong speed limit from the map), as data;
* cosim.sensors.suite: `SensorSuite`, one object per string that applies both every step.

Pure numpy, vectorised over the hosts; random draws come from the scenario seed through a
SeedSequence with its own spawn key (SENSOR_STREAM), as cosim.v2v does for the V2V channel.
"""

from .faults import FAULT_KINDS, FaultSpec
from .radar import AlphaBeta, DelayLine, RadarParams


def __getattr__(name: str):
    """The suite on first use (PEP 562): it reads the snapshot (cosim.sensing) and compiles its kernel,
    so that the scenario reads the radar and fault parameters without them (tests/test_layers.py)."""
    if name in ("SENSOR_STREAM", "SensorSuite"):
        from . import suite

        return getattr(suite, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = ["AlphaBeta", "DelayLine", "FAULT_KINDS", "FaultSpec", "RadarParams", "SENSOR_STREAM", "SensorSuite"]
