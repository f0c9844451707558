"""``sim://``: RunBot in MuJoCo behind the same volts, codes and pulse widths as the real board.

    sim://?track=1&seed=3&noise=1&robot=0&realtime=0&irregularity=1

``track`` is 1–5 (Table 1), ``level``, or ``ramp`` with ``slope=DEG`` (part I level, then
one constant slope over parts II–IV, sections A–F as on the paper's tracks); ``seed`` draws
the trial (start pose, UBC start, sensor noise, ground irregularity); ``robot`` draws the
hidden robot (pot offsets and gains, switch levels, accelerometer zero; robot 0's calibration
ships as calibration/sim.yaml) and, for N >= 1, its hidden physics (physics.HIDDEN_RANGES);
``physics=FILE.yaml`` (or ``physics=robot0``) replaces the physics and keeps the robot's
electronics (its motor and angle scales act on them);
``noise`` and ``irregularity`` scale the default sensor noise and ground roughness (0 turns them
off); ``realtime=1`` lets the loop pace the board to wall-clock time, otherwise each tick
advances the physics by one control period as fast as the CPU allows (lockstep).
``jig=1`` holds the trunk level in the air, as the calibration jig does (feet free; lower
``jig_height_m`` to put them down). ``lean_deg`` and ``lean_from_m`` hold the UBC at a fixed
angle from a track position on, overriding the controller, as a person holding it would (the
paper's fixed-lean trials).

Physical parameters (:class:`~firmware_io.sim.physics.Physics`: each one's unit, range and
source) are options by their names, e.g. ``hip_gear_nm=1.1``, over the robot's own (robot 0's,
a hidden robot's or the file's). :meth:`SimBoard.describe` (the log's metadata) names only the
options given, never a hidden robot's drawn values.

Ground truth (pose, true joint angles, track position, section, slope, fall) is available
from :meth:`SimBoard.truth` for the log; the controller never sees it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import mujoco
import numpy as np

from firmware_io.board import Board, check_options, flag, option
from firmware_io.errors import BoardConfigError
from firmware_io.samples import JOINTS, RawCommand, RawSample
from firmware_io.sim import tracks
from firmware_io.sim.hidden import AD_LSB_V, MID_DEG, HiddenRobot
from firmware_io.sim.physics import NAMES, PARAMETERS, Physics, hidden_physics, load_physics
from firmware_io.sim.tracks import HERE, TRACK_NAMES, Ground, lay_ground, scene_mjcf

MOTOR_V_MAX = 4.8
"""Motor supply: ctrl = motor volts / 4.8, with the amplifier doubling the DA volts."""
AMPLIFIER_GAIN = 2.0
UBC_SLEW_DEG_PER_S = 300.0
"""An RC servo's no-load speed, ~0.2 s per 60°."""
NOISE_V = {"pot": 0.002, "foot": 0.01, "accel": 0.002}
ROUGHNESS_M = 0.002
"""The ground: the std of each tile corner's height about the track's profile, which gives
each 25 cm tile a slope error of std 0.65° (firmware_io/sim/README.md)."""
FALL_PITCH_DEG = 45.0
FALL_HIP_HEIGHT_M = 0.12
START_X_M = 0.0
START_SPEED_MPS = 0.15
UBC_ZERO_DEG = 54.5
"""The UBC's zero position (robot 0's calibration): where it starts, and where ``ubc_lever_m``
keeps the robot's balance."""
JIG_HEIGHT_M = 0.40
"""With ``jig=1`` the trunk is held level with the hip axis this high: the feet hang free.
Lowering ``jig_height_m`` to 0.23 puts both feet on the ground (for the foot switches);
``jig_pitch_deg`` tilts it (positive: front down), for the accelerometer's scale."""
"""The robot is let go with a small forward push, as the experimenter does."""


CHANNELS = (*JOINTS, "lfoot", "rfoot", "accel")
MID = tuple(MID_DEG[j] for j in JOINTS)
INV_LSB = 1.0 / AD_LSB_V


@dataclass
class Outcome:
    """How a trial ended, for ``runbot sim`` and the experiments."""

    reached_end: bool
    fell: bool
    fall_direction: str | None
    section: str
    distance_m: float
    time_s: float
    mean_speed_mps: float
    steps: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def verdict(self) -> str:
        """How the trial ended, in a few words."""
        if self.reached_end:
            return f"reached G after {self.time_s:.1f} s"
        if self.fell:
            return f"fell {self.fall_direction} in section {self.section} after {self.time_s:.1f} s"
        return f"walking after {self.time_s:.1f} s (section {self.section})"

    def summary(self) -> str:
        """One line a person reads: how the trial ended, how far and how fast."""
        return (f"{self.verdict()}; {self.distance_m:.2f} m at {self.mean_speed_mps:.3f} m/s "
                f"mean, {self.steps} steps")


class SimBoard(Board):
    """Simulated RunBot: DA volts in, AD volts out, one control period per write."""

    scheme = "sim"

    def __init__(
        self,
        *,
        track: str = "level",
        seed: int = 0,
        robot: int = 0,
        noise: float = 1.0,
        irregularity: float = 1.0,
        realtime: bool = False,
        lean_deg: float | None = None,
        lean_from_m: float = 0.0,
        jig: bool = False,
        slope: float | None = None,
        physics: Physics | None = None,
        physics_file: str | None = None,
        hidden: HiddenRobot | None = None,
        **base: Any,
    ) -> None:
        """``physics`` None: robot ``robot``'s own; ``hidden`` None: robot ``robot``'s
        electronics (``HiddenRobot.from_calibration`` wires it as a calibration says);
        ``physics_file`` only names where ``physics`` came from, for :meth:`describe`."""
        named = {k: base.pop(k) for k in list(base) if k in PARAMETERS}
        super().__init__(**base)
        own = hidden_physics(robot) if physics is None else physics
        self.physics = own.with_values(named) if named else own
        self._given: dict[str, Any] = {
            **({"physics": physics_file} if physics_file else {}),
            **({} if physics is None else physics.changed()), **named,
            **({"wiring": "calibration"} if hidden is not None else {})}
        if str(track) not in (*TRACK_NAMES, tracks.RAMP):
            raise BoardConfigError(
                f"sim:// track {track!r} is unknown; tracks: {', '.join(TRACK_NAMES)}, "
                f"{tracks.RAMP} (with slope=DEG)")
        if noise < 0 or irregularity < 0:
            raise BoardConfigError("sim:// noise and irregularity must be >= 0")
        try:
            self.track = tracks.track(str(track), slope)
        except ValueError as exc:
            raise BoardConfigError(f"sim://?track={track}: {exc}") from None
        self.seed = seed
        self.robot_id = robot
        self.noise = noise
        self.irregularity = irregularity
        self.clocked = self.simulated_time = not realtime
        self.lean_deg = lean_deg
        self.lean_from_m = lean_from_m
        self.hidden = HiddenRobot.draw(robot) if hidden is None else hidden
        self.jig = jig
        self.jig_height_m = JIG_HEIGHT_M
        self.jig_pitch_deg = 0.0
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None

    @classmethod
    def from_url(
        cls, location: str, options: Mapping[str, str], overrides: Mapping[str, Any]
    ) -> Board:
        allowed = {"track", "seed", "robot", "noise", "irregularity", "realtime", "jig",
                   "lean_deg", "lean_from_m", "slope", "physics", *NAMES}
        check_options("sim", location, options, allowed)
        kwargs: dict[str, Any] = {
            "track": options.get("track", "level"),
            "seed": option(options, "seed", int, 0, 0, 2**63 - 1),
            "robot": option(options, "robot", int, 0, 0, 2**63 - 1),
            "noise": option(options, "noise", float, 1.0, 0.0, 100.0),
            "irregularity": option(options, "irregularity", float, 1.0, 0.0, 10.0),
            "realtime": option(options, "realtime", flag, False),
            "lean_deg": option(options, "lean_deg", float, None, 0.0, 180.0),
            "lean_from_m": option(options, "lean_from_m", float, 0.0, 0.0, 1000.0),
            "jig": option(options, "jig", flag, False),
            "slope": option(options, "slope", float, None, *tracks.RAMP_SLOPE_DEG),
        }
        for name, p in PARAMETERS.items():
            if name in options:
                kwargs[name] = option(options, name, float, None, p.lo, p.hi)
        if "physics" in options:
            kwargs["physics"] = load_physics(options["physics"])
            kwargs["physics_file"] = options["physics"]
        kwargs.update(overrides)
        return cls(**kwargs)

    # -- set-up -------------------------------------------------------------------------

    def _open(self) -> None:
        self._rng = np.random.default_rng([self.seed, 0x5349])
        self.ground: Ground = lay_ground(self.track, ROUGHNESS_M * self.irregularity,
                                         self.seed)
        xml = scene_mjcf(self.track, ROUGHNESS_M * self.irregularity, self.seed)
        robot_xml = (HERE / "runbot.xml").read_bytes()
        self.model = m = mujoco.MjModel.from_xml_string(xml, {"runbot.xml": robot_xml})
        self.data = d = mujoco.MjData(m)
        self._substeps = max(1, round(1.0 / (self.rate_hz * m.opt.timestep)))
        self._qadr = {n: int(m.joint(n).qposadr[0]) for n in
                      ("rootx", "rootz", "pitch", *JOINTS, "ubc")}
        self._vadr = {n: int(m.joint(n).dofadr[0]) for n in ("rootx", "rootz", "pitch")}
        self._accel_adr = int(m.sensor("accel").adr[0])
        self._touch_adr = (int(m.sensor("lfoot").adr[0]), int(m.sensor("rfoot").adr[0]))
        self._foot_geoms = (m.geom("lfoot").id, m.geom("rfoot").id)
        self._act = {n: m.actuator(n).id for n in (*JOINTS, "ubc")}
        self._apply_physics(m)
        mujoco.mj_setConst(m, d)  # the constraint solver's scales, from the edited masses
        self._place_start(m, d)
        mujoco.mj_forward(m, d)
        self._start_state(m, d)

    def _apply_physics(self, m: mujoco.MjModel) -> None:
        """Edit the compiled model where this robot's physics differ from robot 0's (which is
        runbot.xml's): robot 0 runs on the model exactly as compiled."""
        changed = self.physics.changed()
        trunk = m.body("trunk").id
        edits = {
            "pitch_damping": lambda v: m.dof_damping.__setitem__(self._vadr["pitch"], v),
            "trunk_com_x_m": lambda v: m.body_ipos[trunk].__setitem__(0, v),
            "trunk_com_z_m": lambda v: m.body_ipos[trunk].__setitem__(2, v),
            "trunk_inertia_kgm2": lambda v: m.body_inertia[trunk].__setitem__(1, v),
            "ubc_lever_m": lambda v: self._set_ubc_lever(m, v),
            "foot_radius_m": lambda v: self._set_foot_radius(m, v),
            "accel_height_m": lambda v: m.site_pos[m.site("accel").id].__setitem__(2, v),
            "foot_friction": lambda v: self._set_foot_friction(m, v),
            "boom_mass_kg": lambda v: m.dof_armature.__setitem__(self._vadr["rootx"], v),
            "boom_lift_mass_kg": lambda v: m.dof_armature.__setitem__(self._vadr["rootz"], v),
            "boom_drag_nsm": lambda v: m.dof_damping.__setitem__(self._vadr["rootx"], v),
        }
        for name, edit in edits.items():  # in this order: the lever moves the trunk's mass
            if name in changed:
                edit(changed[name])
        for joint, kind in (("lhip", "hip"), ("rhip", "hip"), ("lknee", "knee"),
                            ("rknee", "knee")):
            if f"{kind}_gear_nm" in changed:
                m.actuator_gear[m.actuator(joint).id][0] = changed[f"{kind}_gear_nm"]
            if f"{kind}_damping_nms" in changed:
                m.dof_damping[m.joint(joint).dofadr[0]] = changed[f"{kind}_damping_nms"]

    def _set_foot_friction(self, m: mujoco.MjModel, friction: float) -> None:
        for g in self._foot_geoms:  # the foot's priority makes its friction the contact's
            m.geom_friction[g][0] = friction
            m.geom_priority[g] = 1

    def _place_start(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The seeded start pose, feet on the ground (or the trunk held in the jig)."""
        rng, q = self._rng, self._qadr
        start = {"lhip": 95.0, "lknee": 175.0, "rhip": 82.0, "rknee": 175.0}
        for j in JOINTS:
            start[j] += float(rng.normal(0.0, 1.5))
        start["lknee"] = min(start["lknee"], 179.0)
        start["rknee"] = min(start["rknee"], 179.0)
        ubc0 = UBC_ZERO_DEG + float(rng.normal(0.0, 3.0))
        d.qpos[q["rootx"]] = START_X_M
        for j in ("lhip", "rhip"):
            d.qpos[q[j]] = math.radians(start[j] - 90.0)
        for j in ("lknee", "rknee"):
            d.qpos[q[j]] = math.radians(start[j] - 180.0)
        d.qpos[q["ubc"]] = math.radians(ubc0)
        self._ubc_target_deg = ubc0
        d.ctrl[self._act["ubc"]] = math.radians(ubc0)
        mujoco.mj_kinematics(m, d)
        lowest = min(d.geom_xpos[g][2] - self.ground.height(d.geom_xpos[g][0])
                     for g in self._foot_geoms)
        d.qpos[q["rootz"]] -= lowest - m.geom_size[self._foot_geoms[0]][0] - 0.0005
        if self.jig:
            # the jig: stiff, damped springs hold the trunk level in the air
            for name, stiffness in (("rootx", 1e4), ("rootz", 1e4), ("pitch", 1e3)):
                m.jnt_stiffness[m.joint(name).id] = stiffness
                m.dof_damping[self._vadr[name]] = 50.0
                m.qpos_spring[q[name]] = 0.0
            d.qpos[q["rootz"]] = m.qpos_spring[q["rootz"]] = self.jig_height_m - 0.23
        else:
            d.qvel[self._vadr["rootx"]] = START_SPEED_MPS * (1.0 + 0.2 * float(rng.normal()))
            # the boom's weight where it holds the trunk, the hip axis: on the vertical slide
            # alone (rootz is a world-z slide whose point is that axis), constant, so set once
            d.qfrc_applied[self._vadr["rootz"]] = self.physics.boom_load_kg * m.opt.gravity[2]

    def _start_state(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The board's own state at the start: sensor filter, hidden electronics, counters."""
        self._accel = float(d.sensordata[self._accel_adr])
        self._accel_k = 1.0 - math.exp(-2.0 * math.pi * self.physics.accel_bw_hz
                                       * m.opt.timestep)
        self._joint_q = tuple(self._qadr[j] for j in JOINTS)
        physics, hidden = self.physics, self.hidden
        self._motors = [(j, self._act[j], hidden.motor_sign[j],
                         hidden.motor_strength[j] * physics.motor_scale(j)) for j in JOINTS]
        # a joint that travels s degrees per degree its pot reads: s times fewer volts a degree
        self._pot_gain = [hidden.pot_gain_v_per_deg[j] / physics.angle_scale(j) for j in JOINTS]
        self._pot_mid = [self.hidden.pot_mid_v[j] for j in JOINTS]
        self._noise_block: list[list[float]] = []
        self._noise_std = self.noise * np.array(
            [NOISE_V["pot"]] * 4 + [NOISE_V["foot"]] * 2 + [NOISE_V["accel"]]
        )
        self._steps = 0
        self._contact_prev = (False, False)
        self._tick = 0
        self._fallen: str | None = None
        self._fall_section = ""
        self._t0_wall = time.monotonic_ns()

    @staticmethod
    def _set_ubc_lever(m: mujoco.MjModel, lever_m: float) -> None:
        """The UBC's mass at ``lever_m`` from its pivot, and the trunk's centre of mass moved
        so that trunk and UBC together balance as before with the UBC at its zero: only the
        lever arm changes, not where the robot's weight sits when it walks at the zero."""
        ubc, trunk = m.body("ubc_lever").id, m.body("trunk").id
        old = -float(m.body_ipos[ubc][0])
        shift = (old - lever_m) * math.cos(math.radians(UBC_ZERO_DEG))  # forward at the zero
        m.body_ipos[ubc][0] = -lever_m
        m.geom_pos[m.geom("ubc_mass").id][0] = -lever_m
        m.body_ipos[trunk][0] -= m.body_mass[ubc] * shift / m.body_mass[trunk]

    @staticmethod
    def _set_foot_radius(m: mujoco.MjModel, radius_m: float) -> None:
        """Each foot a sphere of ``radius_m`` whose bottom stays where it was on the shank: the
        legs keep their length, only the sole's curvature changes."""
        for side in ("l", "r"):
            geom, site = m.geom(f"{side}foot").id, m.site(f"{side}foot").id
            sole = float(m.geom_pos[geom][2]) - float(m.geom_size[geom][0])
            m.geom_size[geom][0] = m.geom_rbound[geom] = radius_m
            m.geom_pos[geom][2] = m.site_pos[site][2] = sole + radius_m
            m.site_size[site][0] = radius_m + 0.002

    def _close(self) -> None:
        self.model = None
        self.data = None

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(), "track": self.track.name, "seed": self.seed,
            "robot": self.robot_id, "noise": self.noise, "irregularity": self.irregularity,
            "lean_deg": self.lean_deg, "lean_from_m": self.lean_from_m, **self._given,
        }

    # -- board side -----------------------------------------------------------------------

    def _read(self) -> RawSample:
        d, h = self.data, self.hidden
        assert d is not None
        qpos, (q0, q1, q2, q3) = d.qpos, self._joint_q
        angles = (
            90.0 + math.degrees(qpos[q0]),
            180.0 + math.degrees(qpos[q1]),
            90.0 + math.degrees(qpos[q2]),
            180.0 + math.degrees(qpos[q3]),
        )
        touch = d.sensordata
        contact = (bool(touch[self._touch_adr[0]] > 0.0), bool(touch[self._touch_adr[1]] > 0.0))
        h_gain, h_mid = self._pot_gain, self._pot_mid
        volts = [h_mid[i] + h_gain[i] * (angles[i] - MID[i]) for i in range(4)]
        volts.append(h.foot_contact_v[0] if contact[0] else h.foot_open_v[0])
        volts.append(h.foot_contact_v[1] if contact[1] else h.foot_open_v[1])
        accel = self._accel if self._accel_k else touch[self._accel_adr]
        volts.append(h.accel_zero_v + h.accel_v_per_ms2 * accel)
        if self.noise:
            if not self._noise_block:
                # drawn in blocks: one numpy call per 1024 ticks instead of one per tick
                block = self._rng.standard_normal((1024, 7)) * self._noise_std
                self._noise_block = block.tolist()[::-1]
            volts = [v + n for v, n in zip(volts, self._noise_block.pop())]
        analog = {}
        for name, v in zip(CHANNELS, volts):
            code = round(v * INV_LSB)
            analog[name] = (-2048 if code < -2048 else 2047 if code > 2047 else code) * AD_LSB_V
        # the simulated robot's own clock, also when paced in real time: a tick is a period
        t_ns = round(self._tick * 1e9 / self.rate_hz)
        return RawSample(t_ns=t_ns, analog=analog, seq=self._tick)

    def _write(self, command: RawCommand) -> None:
        m, d, h = self.model, self.data, self.hidden
        assert m is not None and d is not None
        act, ctrls, motor_v = self._act, d.ctrl, command.motor_v
        for j, a, sign, strength in self._motors:
            volts = AMPLIFIER_GAIN * sign * motor_v.get(j, 0.0)
            ctrl = strength * volts / MOTOR_V_MAX
            ctrls[a] = -1.0 if ctrl < -1.0 else 1.0 if ctrl > 1.0 else ctrl
        target = h.ubc_target_deg(command.ubc_pulse_us)
        if self.lean_deg is not None and self.position_m() >= self.lean_from_m:
            target = self.lean_deg
        step = UBC_SLEW_DEG_PER_S / self.rate_hz
        self._ubc_target_deg += max(-step, min(step, target - self._ubc_target_deg))
        d.ctrl[act["ubc"]] = math.radians(self._ubc_target_deg)
        if self.jig:
            m.qpos_spring[self._qadr["rootz"]] = self.jig_height_m - 0.23
            m.qpos_spring[self._qadr["pitch"]] = math.radians(self.jig_pitch_deg)
        if self._accel_k:  # the sensor's output filter sees every physics step
            k, adr, sensed = self._accel_k, self._accel_adr, d.sensordata
            for _ in range(self._substeps):
                mujoco.mj_step(m, d)
                self._accel += k * (sensed[adr] - self._accel)
        else:
            mujoco.mj_step(m, d, nstep=self._substeps)
        self._tick += 1
        self._track_events()

    # -- ground truth ---------------------------------------------------------------------

    def position_m(self) -> float:
        assert self.data is not None
        return self.ground.position(float(self.data.qpos[self._qadr["rootx"]]))

    def pitch_deg(self) -> float:
        """The trunk's pitch against the vertical (negative: leaning back)."""
        assert self.data is not None
        return math.degrees(float(self.data.qpos[self._qadr["pitch"]]))

    def _track_events(self) -> None:
        d, q = self.data, self._qadr
        assert d is not None
        touch = d.sensordata
        contact = (bool(touch[self._touch_adr[0]] > 0.0), bool(touch[self._touch_adr[1]] > 0.0))
        prev = self._contact_prev
        self._steps += (contact[0] and not prev[0]) + (contact[1] and not prev[1])
        self._contact_prev = contact
        if self._fallen or self.jig:
            return
        qpos = d.qpos
        x = float(qpos[q["rootx"]])
        pitch = math.degrees(qpos[q["pitch"]])
        # The knees hang 0.115 m below the hip, so a hip above FALL_HIP_HEIGHT_M keeps them
        # off the ground: no separate knee check is needed.
        hip_h = float(qpos[q["rootz"]]) + 0.23 - self.ground.height(x)
        if abs(pitch) > FALL_PITCH_DEG or hip_h < FALL_HIP_HEIGHT_M:
            self._fallen = "backward" if pitch < 0 else "forward"
            self._fall_section = self.track.section_at(self.ground.position(x))

    @property
    def fallen(self) -> bool:
        return self._fallen is not None

    @property
    def reached_end(self) -> bool:
        return not self.fallen and self.track.sloped and self.position_m() >= self.track.end_m

    @property
    def done(self) -> bool:
        """The trial is over: fallen, or reached the end of a sloped track."""
        return self.fallen or self.reached_end

    @property
    def time_s(self) -> float:
        return self._tick / self.rate_hz

    def outcome(self) -> Outcome:
        distance = self.position_m() - START_X_M
        t = self.time_s
        section = self._fall_section if self.fallen else self.track.section_at(self.position_m())
        return Outcome(
            reached_end=self.reached_end, fell=self.fallen, fall_direction=self._fallen,
            section=section, distance_m=distance, time_s=t,
            mean_speed_mps=distance / t if t > 0 else 0.0, steps=self._steps,
        )

    def jig_control(self) -> SimJig | None:
        return SimJig(self) if self.jig else None

    def truth(self) -> dict[str, Any]:
        """The simulator's ground truth for the log (never for the controller)."""
        d, q = self.data, self._qadr
        assert d is not None
        qpos = d.qpos.tolist()  # Python floats: cheaper to read than numpy scalars
        x = qpos[q["rootx"]]
        s = self.ground.position(x)
        degrees = math.degrees
        return {
            "t_s": self.time_s,
            "x_m": x,
            "z_m": qpos[q["rootz"]] + 0.23,
            "pitch_deg": degrees(qpos[q["pitch"]]),
            "speed_mps": float(d.qvel[self._vadr["rootx"]]),
            "track_pos_m": s,
            "part": self.track.part_at(s)[0],
            "section": self.track.section_at(s),
            "slope_deg": self.ground.slope_deg(x),
            "joints_deg": {
                "lhip": 90.0 + degrees(qpos[q["lhip"]]),
                "lknee": 180.0 + degrees(qpos[q["lknee"]]),
                "rhip": 90.0 + degrees(qpos[q["rhip"]]),
                "rknee": 180.0 + degrees(qpos[q["rknee"]]),
            },
            "ubc_deg": degrees(qpos[q["ubc"]]),
            "contact": {"left": bool(self._contact_prev[0]), "right": bool(self._contact_prev[1])},
            "fallen": self.fallen,
            "steps": self._steps,
        }


class SimJig:
    """The simulated calibration jig: springs that hold the trunk at a height and pitch."""

    STAND_M = 0.225
    """Hip height at which both feet rest on the ground."""

    def __init__(self, board: SimBoard) -> None:
        self.board = board

    def stand(self) -> None:
        self.board.jig_height_m = self.STAND_M

    def lift(self) -> None:
        self.board.jig_height_m = JIG_HEIGHT_M

    def tilt(self, pitch_deg: float) -> None:
        self.board.jig_pitch_deg = pitch_deg
