<?xml version="1.0" encoding="UTF-8"?>
<!-- cosim "onramp": a 4 km, 2-lane motorway (driving in +x) with a 1-lane on-ramp joining from the right
     at x = 1500 m onto a 300 m acceleration lane. Own network, MIT licence (same as cosim). -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="start" x="0" y="0"/>          <!-- motorway start: dead end -->
    <node id="merge" x="1500" y="0"/>       <!-- the ramp joins; the acceleration lane begins -->
    <node id="accel_end" x="1800" y="0"/>   <!-- the acceleration lane ends: 3 lanes drop to 2 -->
    <node id="end" x="4000" y="0"/>         <!-- motorway end: dead end -->
    <node id="ramp_start" x="1000" y="-60"/> <!-- ramp start: dead end, 60 m right of the motorway -->
</nodes>
