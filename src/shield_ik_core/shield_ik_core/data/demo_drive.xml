<?xml version="1.0" encoding="UTF-8"?>
<!-- shield_ik demo drive: the designed tunnel axis of docs/alignment.md.
     Plan: line, clothoid, 350 m curve to the right, clothoid, line (1070 m from chainage
     1000.0). Profile: -1.0 % to +0.5 % through a 160 m parabola, +0.5 % to -0.3 % through a
     15000 m circular crest. Survey-size coordinates ("north east", m). -->
<LandXML xmlns="http://www.landxml.org/schema/LandXML-1.2" version="1.2">
  <Units>
    <Metric linearUnit="meter" areaUnit="squareMeter" volumeUnit="cubicMeter" angularUnit="decimal degrees" directionUnit="decimal degrees"/>
  </Units>
  <Project name="shield_ik demo"/>
  <Alignments name="demo">
    <Alignment name="DEMO-DRIVE" staStart="1000.0000" length="1070.0000">
      <CoordGeom>
        <Line name="L1" staStart="1000.0000" length="250.0000">
          <Start>5401234.5678 512345.6789</Start>
          <End>5401346.1173 512569.4125</End>
        </Line>
        <Spiral name="S1" staStart="1250.0000" length="60.0000" rot="cw" spiType="clothoid" radiusStart="INF" radiusEnd="350.0000">
          <Start>5401346.1173 512569.4125</Start>
          <PI>5401363.9720 512605.2237</PI>
          <End>5401371.3361 512623.8336</End>
        </Spiral>
        <Curve name="C1" staStart="1310.0000" length="300.0000" rot="cw" radius="350.0000" crvType="arc">
          <Start>5401371.3361 512623.8336</Start>
          <Center>5401045.8894 512752.6144</Center>
          <End>5401356.2819 512914.3441</End>
          <PI>5401430.1751 512772.5280</PI>
        </Curve>
        <Spiral name="S2" staStart="1610.0000" length="60.0000" rot="cw" spiType="clothoid" radiusStart="350.0000" radiusEnd="INF">
          <Start>5401356.2819 512914.3441</Start>
          <PI>5401347.0337 512932.0933</PI>
          <End>5401325.5731 512965.8671</End>
        </Spiral>
        <Line name="L2" staStart="1670.0000" length="400.0000">
          <Start>5401325.5731 512965.8671</Start>
          <End>5401111.0490 513303.4755</End>
        </Line>
      </CoordGeom>
      <Profile>
        <ProfAlign name="DEMO-PROFILE">
          <PVI>1000.0000 512.3000</PVI>
          <ParaCurve length="160.0000">1400.0000 508.3000</ParaCurve>
          <CircCurve radius="15000.0000" length="119.9992">1850.0000 510.5500</CircCurve>
          <PVI>2070.0000 509.8900</PVI>
        </ProfAlign>
      </Profile>
    </Alignment>
  </Alignments>
</LandXML>
