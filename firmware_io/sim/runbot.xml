<!--
  RunBot: a 23 cm planar biped on a boom, as MuJoCo sees it. Every number is explained in
  firmware_io/sim/README.md. Units: metres, kilograms, seconds, radians.

  Sign conventions (the controller's, see docs/robot.md §2.1, §6a):
    hip joint q: hip_deg = 90 + q, larger = leg forward (axis -y);
    knee joint q: knee_deg = 180 + q, q <= 0, 0 = straight, a hard stop (axis -y);
    ubc joint q: the lever's angle from the backward horizontal, 19.0°..157.4° (axis +y);
    pitch: positive = trunk front down.
  Motors: torque = gear * ctrl - damping * qvel, ctrl = motor volts / 4.8 (in [-1, 1]).
-->
<mujoco model="runbot">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="runbot">
      <geom type="capsule" contype="0" conaffinity="0" group="2" density="0" rgba="0.75 0.75 0.8 1"/>
      <site group="3" size="0.004"/>
      <default class="foot">
        <!-- only the feet collide: contype 1 meets the track's conaffinity 1; feet never meet -->
        <geom type="sphere" size="0.04" contype="1" conaffinity="2" condim="3" friction="1"
              solref="0.005 1" solimp="0.9 0.95 0.001" group="1" rgba="0.2 0.2 0.2 1"/>
      </default>
      <default class="hip">
        <!-- stall torque 1.3 N·m, back-EMF damping 0.15 N·m·s: no-load 8.7 rad/s (fitted, README) -->
        <joint type="hinge" axis="0 -1 0" range="-0.6283 0.6283" damping="0.15" armature="0.001"/>
        <motor gear="1.3" ctrlrange="-1 1" ctrllimited="true"/>
      </default>
      <default class="knee">
        <joint type="hinge" axis="0 -1 0" range="-1.5708 0" damping="0.03" armature="0.0005"
               solreflimit="0.002 1"/>
        <motor gear="0.3" ctrlrange="-1 1" ctrllimited="true"/>
      </default>
      <default class="ubc">
        <joint type="hinge" axis="0 1 0" range="0.3316 2.7471" damping="0.1"/>
        <position kp="5" ctrlrange="0.3316 2.7471" ctrllimited="true"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.23" childclass="runbot">
      <!-- the boom: free in forward travel, height and pitch; its effective mass on rootx -->
      <joint name="rootx" type="slide" axis="1 0 0" armature="0.03" limited="false"/>
      <joint name="rootz" type="slide" axis="0 0 1" limited="false"/>
      <joint name="pitch" type="hinge" axis="0 1 0" limited="false"/>
      <inertial pos="0.021516 0 -0.0041" mass="0.32" diaginertia="0.0002 0.00028 0.0002"/>
      <geom name="trunk" type="box" pos="0.015 0 0.0225" size="0.0425 0.04 0.0325"
            rgba="0.3 0.45 0.7 1"/>
      <site name="accel" pos="0 -0.015 0.01"/>
      <site name="hip_axis" pos="0 0 0"/>
      <body name="ubc_lever" pos="0 0 0.05">
        <joint name="ubc" class="ubc"/>
        <inertial pos="-0.032 0 0" mass="0.098" diaginertia="1e-6 1e-6 1e-6"/>
        <geom name="ubc_lever" fromto="0 0 0 -0.032 0 0" size="0.004"/>
        <geom name="ubc_mass" type="sphere" pos="-0.032 0 0" size="0.014" rgba="0.8 0.3 0.2 1"/>
      </body>
      <body name="lthigh" pos="0 0.015 0">
        <joint name="lhip" class="hip"/>
        <inertial pos="0 0 -0.0575" mass="0.06" diaginertia="7e-5 7e-5 5e-6"/>
        <geom name="lthigh" fromto="0 0 0 0 0 -0.115" size="0.008"/>
        <body name="lshank" pos="0 0 -0.115">
          <joint name="lknee" class="knee"/>
          <inertial pos="0 0 -0.07" mass="0.035" diaginertia="4e-5 4e-5 3e-6"/>
          <geom name="lshank" fromto="0 0 0 0 0 -0.075" size="0.007"/>
          <geom name="lfoot" class="foot" pos="0 0 -0.075"/>
          <site name="lfoot" type="sphere" pos="0 0 -0.075" size="0.042"/>
        </body>
      </body>
      <body name="rthigh" pos="0 -0.015 0">
        <joint name="rhip" class="hip"/>
        <inertial pos="0 0 -0.0575" mass="0.06" diaginertia="7e-5 7e-5 5e-6"/>
        <geom name="rthigh" fromto="0 0 0 0 0 -0.115" size="0.008"/>
        <body name="rshank" pos="0 0 -0.115">
          <joint name="rknee" class="knee"/>
          <inertial pos="0 0 -0.07" mass="0.035" diaginertia="4e-5 4e-5 3e-6"/>
          <geom name="rshank" fromto="0 0 0 0 0 -0.075" size="0.007"/>
          <geom name="rfoot" class="foot" pos="0 0 -0.075"/>
          <site name="rfoot" type="sphere" pos="0 0 -0.075" size="0.042"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="lhip" joint="lhip" class="hip"/>
    <motor name="lknee" joint="lknee" class="knee"/>
    <motor name="rhip" joint="rhip" class="hip"/>
    <motor name="rknee" joint="rknee" class="knee"/>
    <position name="ubc" joint="ubc" class="ubc"/>
  </actuator>

  <sensor>
    <jointpos name="lhip" joint="lhip"/>
    <jointpos name="lknee" joint="lknee"/>
    <jointpos name="rhip" joint="rhip"/>
    <jointpos name="rknee" joint="rknee"/>
    <jointpos name="ubc" joint="ubc"/>
    <accelerometer name="accel" site="accel"/>
    <touch name="lfoot" site="lfoot"/>
    <touch name="rfoot" site="rfoot"/>
  </sensor>
</mujoco>
