"""cosim: co-simulation of an Event-Driven Adaptive Cruise Controller with SUMO."""

__version__ = "0.1.0"
