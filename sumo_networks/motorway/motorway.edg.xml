<?xml version="1.0" encoding="UTF-8"?>
<!-- cosim "motorway": 4 edges of 3 km, 3 lanes each, 120 km/h (33.333333 m/s).
     Main route: mw0 mw1 mw2 mw3. Speed zones are added as <split> elements by cosim. -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="mw0" from="n0" to="n1" priority="10" numLanes="3" speed="33.333333"/>
    <edge id="mw1" from="n1" to="n2" priority="10" numLanes="3" speed="33.333333"/>
    <edge id="mw2" from="n2" to="n3" priority="10" numLanes="3" speed="33.333333"/>
    <edge id="mw3" from="n3" to="n4" priority="10" numLanes="3" speed="33.333333"/>
</edges>
