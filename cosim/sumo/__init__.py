"""The SUMO side of cosim: road networks (:mod:`cosim.sumo.networks`) and the libsumo bridge."""
