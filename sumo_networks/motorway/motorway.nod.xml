<?xml version="1.0" encoding="UTF-8"?>
<!-- cosim "motorway": a straight, flat 12 km motorway, driving in +x (right-hand traffic).
     Own network, MIT licence (same as cosim). Built by cosim.road.networks with netconvert. -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="n0" x="0" y="0"/>      <!-- start: dead end, vehicles are inserted here -->
    <node id="n1" x="3000" y="0"/>
    <node id="n2" x="6000" y="0"/>
    <node id="n3" x="9000" y="0"/>
    <node id="n4" x="12000" y="0"/>  <!-- end: dead end -->
</nodes>
