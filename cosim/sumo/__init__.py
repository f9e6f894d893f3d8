"""The libsumo bridge: cosim's one way into a running SUMO (the road networks it runs on are
:mod:`cosim.road`'s)."""
