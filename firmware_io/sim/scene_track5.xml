<!-- RunBot on track #5 of Table 1, angles 0°, 0.9°, 1.3°, 1.3°; written by firmware_io/sim/tracks.py -->
<mujoco model="runbot track 5">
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
    <geom name="tile16" class="floor" type="box" pos="3.073768 0 -0.009403" size="0.134333 0.3 0.025" euler="0 -0.02268928 0"/>
    <geom name="tile17" class="floor" type="box" pos="3.340366 0 -0.003353" size="0.134333 0.3 0.025" euler="0 -0.02268928 0"/>
    <geom name="tile18" class="floor" type="box" pos="3.606964 0 0.002697" size="0.134333 0.3 0.025" euler="0 -0.02268928 0"/>
    <geom name="tile19" class="floor" type="box" pos="3.874228 0 0.008762" size="0.135000 0.3 0.025" euler="0 -0.02268928 0"/>
    <geom name="tile20" class="floor" type="box" pos="4.142159 0 0.014842" size="0.135000 0.3 0.025" euler="0 -0.02268928 0"/>
    <geom name="tile21" class="floor" type="box" pos="4.410090 0 0.020923" size="0.135000 0.3 0.025" euler="0 -0.02268928 0"/>
    <geom name="tile22" class="floor" type="box" pos="4.678021 0 0.027003" size="0.135000 0.3 0.025" euler="0 -0.02268928 0"/>
    <geom name="tile23" class="floor" type="box" pos="4.945952 0 0.033083" size="0.135000 0.3 0.025" euler="0 -0.02268928 0"/>
    <geom name="tile24" class="floor" type="box" pos="5.204350 0 0.036117" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile25" class="floor" type="box" pos="5.454350 0 0.036117" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile26" class="floor" type="box" pos="5.704350 0 0.036117" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile27" class="floor" type="box" pos="5.954350 0 0.036117" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile28" class="floor" type="box" pos="6.204350 0 0.036117" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile29" class="floor" type="box" pos="6.454350 0 0.036117" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile30" class="floor" type="box" pos="6.704350 0 0.036117" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile31" class="floor" type="box" pos="6.954350 0 0.036117" size="0.126000 0.3 0.025" euler="0 -0.00000000 0"/>
    <geom name="tile32" class="floor" type="box" pos="57.079350 0 0.036117" size="50.001000 0.3 0.025" euler="0 -0.00000000 0"/>
  </worldbody>
</mujoco>
