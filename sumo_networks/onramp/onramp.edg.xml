<?xml version="1.0" encoding="UTF-8"?>
<!-- cosim "onramp": motorway 100 km/h (27.777778 m/s), ramp 80 km/h (22.222222 m/s).
     Main route: mw_in mw_accel mw_out.  Ramp route: ramp mw_accel mw_out.
     mw_accel has 3 lanes: lane 0 is the acceleration lane fed by the ramp; netconvert marks it
     acceleration="1" and gives it no successor at accel_end, so ramp traffic must change left. -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="mw_in" from="start" to="merge" priority="10" numLanes="2" speed="27.777778"/>
    <edge id="mw_accel" from="merge" to="accel_end" priority="10" numLanes="3" speed="27.777778"/>
    <edge id="mw_out" from="accel_end" to="end" priority="10" numLanes="2" speed="27.777778"/>
    <!-- The ramp ends beside the motorway (6.4 m = two lane widths to the right of the node), running
         almost parallel to it, so that the merge junction stays small and netconvert builds it warning-free. -->
    <edge id="ramp" from="ramp_start" to="merge" priority="5" numLanes="1" speed="22.222222"
          shape="1000,-60 1300,-14 1420,-7 1500,-6.4"/>
</edges>
