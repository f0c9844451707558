<!-- RunBot on track #3 of Table 1, angles 0°, 0.9°, 2.6°, 4.7°; written by firmware_io/sim/tracks.py -->
<mujoco model="runbot track 3">
  <include file="runbot.xml"/>

  <visual>
    <global azimuth="90" elevation="-10"/>
  </visual>

  <default>
    <default class="floor">
      <geom contype="2" conaffinity="1" condim="3" friction="1" solref="0.005 1" solimp="0.9 0.95 0.001" rgba="0.55 0.5 0.45 1"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1" directional="true"/>
    <geom name="tile0" class="floor" type="box" pos="-0.875000 0 -0.025000" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile1" class="floor" type="box" pos="-0.625000 0 -0.025000" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile2" class="floor" type="box" pos="-0.375000 0 -0.025000" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile3" class="floor" type="box" pos="-0.125000 0 -0.025000" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile4" class="floor" type="box" pos="0.118889 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile5" class="floor" type="box" pos="0.356667 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile6" class="floor" type="box" pos="0.594444 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile7" class="floor" type="box" pos="0.832222 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile8" class="floor" type="box" pos="1.070000 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile9" class="floor" type="box" pos="1.307778 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile10" class="floor" type="box" pos="1.545556 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile11" class="floor" type="box" pos="1.783333 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile12" class="floor" type="box" pos="2.021111 0 -0.025000" size="0.119889 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile13" class="floor" type="box" pos="2.273710 0 -0.022903" size="0.134333 0.3 0.025" euler="0 -0.01570796 0"/>
    <geom name="tile14" class="floor" type="box" pos="2.540343 0 -0.018714" size="0.134333 0.3 0.025" euler="0 -0.01570796 0"/>
    <geom name="tile15" class="floor" type="box" pos="2.806977 0 -0.014525" size="0.134333 0.3 0.025" euler="0 -0.01570796 0"/>
    <geom name="tile16" class="floor" type="box" pos="3.074231 0 -0.006360" size="0.134333 0.3 0.025" euler="0 -0.04537856 0"/>
    <geom name="tile17" class="floor" type="box" pos="3.340624 0 0.005737" size="0.134333 0.3 0.025" euler="0 -0.04537856 0"/>
    <geom name="tile18" class="floor" type="box" pos="3.607016 0 0.017834" size="0.134333 0.3 0.025" euler="0 -0.04537856 0"/>
    <geom name="tile19" class="floor" type="box" pos="3.874676 0 0.034920" size="0.135000 0.3 0.025" euler="0 -0.08203047 0"/>
    <geom name="tile20" class="floor" type="box" pos="4.141774 0 0.056880" size="0.135000 0.3 0.025" euler="0 -0.08203047 0"/>
    <geom name="tile21" class="floor" type="box" pos="4.408873 0 0.078839" size="0.135000 0.3 0.025" euler="0 -0.08203047 0"/>
    <geom name="tile22" class="floor" type="box" pos="4.675972 0 0.100799" size="0.135000 0.3 0.025" euler="0 -0.08203047 0"/>
    <geom name="tile23" class="floor" type="box" pos="4.943071 0 0.122758" size="0.135000 0.3 0.025" euler="0 -0.08203047 0"/>
    <geom name="tile24" class="floor" type="box" pos="5.199572 0 0.133654" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile25" class="floor" type="box" pos="5.449572 0 0.133654" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile26" class="floor" type="box" pos="5.699572 0 0.133654" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile27" class="floor" type="box" pos="5.949572 0 0.133654" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile28" class="floor" type="box" pos="6.199572 0 0.133654" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile29" class="floor" type="box" pos="6.449572 0 0.133654" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile30" class="floor" type="box" pos="6.699572 0 0.133654" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile31" class="floor" type="box" pos="6.949572 0 0.133654" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile32" class="floor" type="box" pos="57.074572 0 0.133654" size="50.001000 0.3 0.025" euler="0 -0.00000000 0"/>
  </worldbody>
</mujoco>
