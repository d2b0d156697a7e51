"""Functional grasp goals for the ShadowHand: synthesis in simulation, refinement, and validation.

The paper's goals are human OakInk grasps retargeted to the ShadowHand, refined for contact and force
closure (DexGraspNet's refinement), then kept only if the grasp holds the object under gravity in
simulation (the paper, Sec. V-A). OakInk cannot be downloaded here, so we synthesise
grasps on the part that an intent names (a mug's handle for "use", its body for "hold") and keep the
same test for what counts as a goal. Our stand-in for the refinement is physical: the fingers close in
simulation until they touch the object, and the object is then let go in zero gravity with the fingers
squeezing, so it settles where the contact forces balance (this removes penetration and moves contacts
along their normals). The steps, for one candidate:

  1. Place: a primitive of the part lies in front of the palm, its long axis across the fingers (tilted
     by up to 45 deg in the palm plane, rolled about itself at random), at a small gap from the palm
     and at a random height along the fingers; the hand is open, the thumb to the side.
  2. Close: the finger targets ramp to a closed hand (the thumb reaching for the part's front) while the
     object is held still; a link that touches the object freezes the joints between it and the palm,
     the joints beyond it keep closing, so the fingers wrap around the part.
  3. Settle: the object is released in zero gravity, the servos squeeze `squeeze` rad past the contact
     pose; the settled state is the goal.
  4. Validate (VALIDITY below): at least three fingertips touch the object, the thumb among them; no
     penetration exceeds 3 mm; and with gravity along each of six directions for one second (from the
     goal state, the servos at the same targets) the object drifts less than 1 cm and 0.1 rad.

Everything runs in plain MuJoCo on the CPU with the env's collision geometry, friction, solver and time
step (assets/scene.py `build_grasp_model`: the hand alone, its palm frame at the world origin), so the
pose of the object in the world frame *is* its pose w.r.t. the palm.
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Literal

import mujoco
import numpy as np
import scipy.optimize
import trimesh

from assets import objects as objects_lib
from assets import scene
from assets.dataset import NUM_HAND_POINTS

# Validity of a goal (the criteria, after the paper's "holds under gravity" test).
MIN_FINGERTIPS = 3  # distal links touching the object, the thumb's among them (_fingertips_hold)
MAX_PENETRATION = 0.003  # m
MAX_DRIFT_POS = 0.01  # m, over HOLD_SECONDS
MAX_DRIFT_ROT = 0.1  # rad
HOLD_SECONDS = 1.0
# Synthesis keeps a goal only if it passes with the thresholds scaled by this: the hold test is chaotic near its
# thresholds, and a goal re-checked from the stored (float32) data must still pass the unscaled test.
ACCEPT_MARGIN = 0.8
GRAVITY_DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)

THUMB_BASE_HEIGHT = 0.05  # m along palm z: just above the thumb's proximal link at rest
PALM_HALF_THICKNESS = 0.011  # m: the OpenAI palm collision box's half-extent along the palm normal (-y)
THUMB_AIM = 0.5  # share of the part's half-extent in front of its centre that the thumb reaches for
SETTLE_TIME_CONSTANT = 0.05  # s, of the drag on the object while it settles
WRIST_ACTUATORS = 2  # the hand's first two actuators drive the wrist
DISTAL_GEOMS = ("C_ffdistal", "C_mfdistal", "C_rfdistal", "C_lfdistal", "C_thdistal")
PALM_GEOMS = ("C_palm0", "C_palm1")

# The contact search (SynthConfig.search = "contact").
PRESS_GAP = (0.0, 0.001)  # m the object is pressed into the palm (from just touching it), so that the palm holds it
THUMB_AIMS = (0.0, 0.5, 1.0)  # the THUMB_AIMs the contact search's thumb tries per placement
# (MCP, PIP) closing targets (rad) a finger tries: flexing both fully wraps it, a straighter MCP hooks its tip over
FINGER_SYNERGIES = ((1.571, 1.571), (0.8, 1.571), (0.3, 1.571), (1.571, 0.6))
CLOSE_STEPS = 12  # steps of a finger's kinematic closing from open to closed
BISECTIONS = 4  # bisections of the step in which a link first touches
CONTACT_DISTANCE = 0.0015  # m: a hand geom this close to the grasped part is one of the grasp's contacts
PENETRATION_SLACK = 0.0005  # m of penetration the search's energy tolerates (the contacts' soft layer)
ENERGY_DISTANCE = 0.005  # m: the distance energy's unit (a contact this far off costs 1)
ENERGY_PENETRATION = 0.001  # m: the penetration energy's unit
WRENCH_LENGTH = 0.05  # m: contact torques enter the force-closure residual divided by this
MAX_FORCE_RATIO = 4.0  # the largest contact force of the residual's fit, in units of its smallest (1)
NO_CLOSURE = 3.0  # the force-closure residual of a grasp with no contact
REFINE_POS, REFINE_ROT = 0.004, 0.15  # m, rad: the local stage's first perturbations, shrinking to zero


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """Knobs of the synthesis; the validity thresholds above are fixed by the data set's definition."""

    gap: tuple[float, float] = (0.0, 0.012)
    """Gap (m) between the palm surface and the part when the hand closes."""
    height: tuple[float, float] = (0.06, 0.12)
    """Height (m) of the part's centre along the fingers (palm z)."""
    lateral: tuple[float, float] = (-0.02, 0.02)
    """Offset (m) of the part's centre across the palm (palm x)."""
    tilt_deg: float = 45.0
    """Largest tilt of the part's axis in the palm plane away from across-the-fingers."""
    close_steps: int = 30
    """Control steps over which the finger targets ramp from open to closed."""
    settle_steps: int = 30
    """Steps of the zero-gravity settle."""
    squeeze: float = 0.25
    """How far (rad) past the contact pose the finger servos aim while holding."""
    thumb_squeeze: float = 0.25
    """The same for the thumb's servos."""
    mass_range: tuple[float, float] = (0.05, 0.1)
    """The object's mass during validation is its nominal mass (at 1000 kg/m^3) clipped to this range (kg).
    The OpenAI ShadowHand's finger servos give at most 0.9 N m; at 0.5 kg, the heaviest mass the env
    draws, no synthesised grasp of a bottle, mug or box holds (0 of 160 candidates each), at 0.1 kg a
    few percent do. The paper does not state the mass its validation used."""
    search: Literal["close", "contact"] = "close"
    """How a candidate's grasp is made before the settle and the hold test: "close" (the fingers close in
    simulation onto the placed part, steps 1-2 above) or "contact" (a search over placements pressed against
    the palm for the one whose contacts come closest to force closure, `GraspSynthesizer.contact_grasp`)."""
    contact_samples: int = 16
    """"contact": placements drawn per candidate (the global stage of the search)."""
    contact_refine: int = 16
    """"contact": perturbations of the best placement tried after them (the local stage)."""
    grip: float = 0.25
    """"contact": the hold targets press the contacts with internal forces whose largest joint torque is this
    share of that servo's force range. 0.25 holds about twice as many apples as 0.5 (55 against 28 of 100
    candidates; knives 20 against 19 of 200; mugs, bowls, frying pans none either way:
    results/grasp_yield_grip.md): the harder squeeze pushes the object about twice as far while it settles."""
    balance: int = 0
    """"contact": rounds of `GraspSynthesizer.balance` before the settle (0: none): with the object held at its
    kinematic pose, the hold targets are moved to bring the net wrench of the hand's contacts on it towards zero."""


@dataclasses.dataclass
class Goal:
    part: str
    obj_pos: np.ndarray  # (3,) in the palm frame
    obj_quat: np.ndarray  # (4,) w, x, y, z in the palm frame
    hand_joints: np.ndarray  # (24,) scene.HAND_JOINTS order
    hold_ctrl: np.ndarray  # (20,) scene.HAND_ACTUATED order
    hand_points: np.ndarray  # (512, 3) palm frame
    report: dict

    @property
    def finger_joints(self) -> np.ndarray:
        idx = [scene.HAND_JOINTS.index(j) for j in scene.FINGER_JOINTS]
        return self.hand_joints[idx]


def _fingertips_hold(tips) -> bool:
    """Whether the distal links touching the object (GraspSynthesizer._contacts' names) make a grasp: at least
    MIN_FINGERTIPS of them, the thumb's among them."""
    return len(tips) >= MIN_FINGERTIPS and "C_thdistal" in tips


def _quat_from_mat(mat) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(mat, float).ravel())
    return q


def _mat_from_quat(quat) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, float))
    return m.reshape(3, 3)


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return _mat_from_quat(q / np.linalg.norm(q))


def _axis_frame(axis) -> np.ndarray:
    """A rotation whose z column is `axis`."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


class GraspSynthesizer:
    """Synthesises and validates grasps on one object (one compiled CPU model per object)."""

    def __init__(self, obj: objects_lib.ObjectGeometry, config: SynthConfig = SynthConfig()):
        self.obj, self.config = obj, config
        self.model = scene.build_grasp_model(obj)
        self.model.body_mass[self.model.body("object").id] = np.clip(obj.mass, *config.mass_range)
        self.model.body_inertia[self.model.body("object").id] = (
            obj.inertia * np.clip(obj.mass, *config.mass_range) / obj.mass)
        mujoco.mj_setConst(self.model, mujoco.MjData(self.model))
        self.data = mujoco.MjData(self.model)
        m = self.model
        p = scene.HAND_PREFIX
        self.hand_qpos = np.array([m.jnt_qposadr[m.joint(p + j).id] for j in scene.HAND_JOINTS])
        self.act_qpos = np.array([m.jnt_qposadr[m.joint(p + j).id] for j in scene.HAND_ACTUATED])
        self.act_lo, self.act_hi = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
        hand_jnt = [m.joint(p + j).id for j in scene.HAND_JOINTS]
        self.jnt_lo, self.jnt_hi = m.jnt_range[hand_jnt, 0].copy(), m.jnt_range[hand_jnt, 1].copy()
        self.unstable = False
        self.last_report: dict | None = None  # the last attempt's validity report, for the failure statistics
        self.is_thumb_act = np.array([j.startswith("TH") for j in scene.HAND_ACTUATED])
        self.is_mcp = np.array([j in ("FFJ2", "MFJ2", "RFJ2", "LFJ2") for j in scene.HAND_ACTUATED])
        self.is_pip = np.array([j in ("FFJ1", "MFJ1", "RFJ1", "LFJ1") for j in scene.HAND_ACTUATED])
        obj_joint = m.joint("object_joint").id
        self.obj_qpos, self.obj_qvel = m.jnt_qposadr[obj_joint], m.jnt_dofadr[obj_joint]
        self.obj_geoms = {m.geom(f"object_part{i}").id for i in range(len(obj.parts))}
        self.obj_geom_ids = np.array(sorted(self.obj_geoms))
        self.distal = {m.geom(p + g).id: g for g in DISTAL_GEOMS}
        self.steps_per_second = int(round(1.0 / m.opt.timestep))
        # stops[b]: the actuators whose joints lie between body b and the palm (a contact on b freezes them)
        act_body = m.jnt_bodyid[m.actuator_trnid[:, 0]]
        self.stops = {}
        for b in range(m.nbody):
            chain, a = set(), b
            while a > 0:
                chain.add(a)
                a = m.body_parentid[a]
            self.stops[b] = np.array([ab in chain for ab in act_body]) & (np.arange(m.nu) >= WRIST_ACTUATORS)
        self.open_ctrl, self.close_ctrl = self._hand_poses()
        self._mesh_cache = self._hand_meshes()

    # --------------------------------------------------------------------------------------------
    # Hand poses

    def _ctrl(self, **joints) -> np.ndarray:
        ctrl = np.zeros(self.model.nu)
        for name, value in joints.items():
            ctrl[scene.HAND_ACTUATED.index(name)] = value
        return np.clip(ctrl, self.act_lo, self.act_hi)

    def _hand_poses(self):
        """Open (fingers straight, thumb opposed) and closed (all flexed) servo targets. The thumb's
        opposition (THJ4 ~ 1 rad, THJ3 up) brings its tip in front of the palm, across from the fingers."""
        flex = {f"{f}J{k}": 1.571 for f in ("FF", "MF", "RF", "LF") for k in (1, 2)}
        open_ctrl = self._ctrl(THJ4=0.5, THJ3=0.2, THJ1=0.3)
        close_ctrl = self._ctrl(**flex, LFJ4=0.4, THJ4=1.047, THJ3=1.222, THJ2=0.2, THJ1=-0.524, THJ0=-1.2)
        return open_ctrl, close_ctrl

    def thumb_toward(self, point, iterations: int = 15) -> np.ndarray:
        """Closing targets whose thumb part reaches for `point` (palm frame), by damped least squares on
        the thumb tip's Jacobian over the five thumb joints; the thumb stops where it meets the object
        on its way there, so aiming at the part's centre closes the thumb onto the part's near side."""
        m = self.model
        d = mujoco.MjData(m)
        thumb = [j for j in scene.HAND_ACTUATED if j.startswith("TH")]
        cols = [m.jnt_dofadr[m.joint(scene.HAND_PREFIX + j).id] for j in thumb]
        adr = [m.jnt_qposadr[m.joint(scene.HAND_PREFIX + j).id] for j in thumb]
        act = [scene.HAND_ACTUATED.index(j) for j in thumb]
        lo, hi = self.act_lo[act], self.act_hi[act]
        site = m.site(scene.HAND_PREFIX + "S_thtip").id
        q = self.close_ctrl[act].copy()
        jac = np.zeros((3, m.nv))
        for _ in range(iterations):
            d.qpos[adr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, jac, None, site)
            j = jac[:, cols]
            err = np.asarray(point) - d.site_xpos[site]
            q = np.clip(q + j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), err), lo, hi)
        ctrl = self.close_ctrl.copy()
        ctrl[act] = q
        return ctrl

    # --------------------------------------------------------------------------------------------
    # Simulation helpers

    def _set_object(self, pos, quat) -> None:
        self.data.qpos[self.obj_qpos:self.obj_qpos + 3] = pos
        self.data.qpos[self.obj_qpos + 3:self.obj_qpos + 7] = quat
        self.data.qvel[self.obj_qvel:self.obj_qvel + 6] = 0

    def _start(self, qpos, ctrl) -> None:
        """A fresh state at (qpos, ctrl): also the solver's warm start is cleared, so that a test run depends
        on the goal alone, not on what was simulated before."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:], self.data.ctrl[:] = qpos, ctrl

    def _drag(self, on: bool) -> None:
        """A drag on the object's six velocities with time constant SETTLE_TIME_CONSTANT, or none."""
        m = self.model
        body = m.body("object").id
        drag = np.concatenate([np.full(3, m.body_mass[body]), m.body_inertia[body]]) / SETTLE_TIME_CONSTANT
        m.dof_damping[self.obj_qvel:self.obj_qvel + 6] = drag if on else 0.0

    def _object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        q = self.data.qpos[self.obj_qpos:self.obj_qpos + 7].copy()
        return q[:3], q[3:] / np.linalg.norm(q[3:])

    def _contacts(self):
        """(max penetration over object contacts, set of distal geoms touching the object)."""
        g1, g2, dist = self._contact_arrays()
        on_obj1, on_obj2 = np.isin(g1, self.obj_geom_ids), np.isin(g2, self.obj_geom_ids)
        mine = on_obj1 | on_obj2
        if not mine.any():
            return 0.0, set()
        other, dist = np.where(on_obj1, g2, g1)[mine], dist[mine]
        tips = {self.distal[g] for g in other[dist < 0.001] if g in self.distal}
        return max(0.0, float(-dist.min())), tips

    # --------------------------------------------------------------------------------------------
    # The four steps

    def _primitive(self, rng, part: str) -> objects_lib.Part:
        prims = [p for p in self.obj.parts if p.label == part]
        if not prims:
            raise ValueError(f"object {self.obj.name} has no part labelled {part!r}")
        volumes = np.array([_volume(p) for p in prims])
        return prims[rng.choice(len(prims), p=volumes / volumes.sum())]

    def _clear(self, pos, quat) -> bool:
        """Whether the open hand is clear of the object at (pos, quat)."""
        self.data.qpos[:] = 0
        self.data.qpos[self.act_qpos] = self.open_ctrl
        self._set_object(pos, quat)
        mujoco.mj_forward(self.model, self.data)
        return self._contacts()[0] <= 0.0005

    def _orient(self, rng, part: str):
        """A primitive of `part` and its rotation into the palm frame, its long axis across the fingers (tilted in
        the palm plane, rolled at random); its half-extent along the palm normal, and the lowest height of its
        centre along the fingers that keeps it above the thumb's base (so the thumb can swing round its front)."""
        prim = self._primitive(rng, part)
        prim_rot = _mat_from_quat(prim.quat)
        axis_obj = prim_rot @ _long_axis(prim, rng)
        tilt = np.deg2rad(rng.uniform(-self.config.tilt_deg, self.config.tilt_deg))
        axis_palm = np.array([np.cos(tilt), 0.0, np.sin(tilt)]) * rng.choice([-1.0, 1.0])
        rot = _axis_frame(axis_palm) @ _rot_z(rng.uniform(0, 2 * np.pi)) @ _axis_frame(axis_obj).T
        extent = _support(prim, rot @ prim_rot, np.array([0.0, 1.0, 0.0]))
        low = max(self.config.height[0],
                  THUMB_BASE_HEIGHT + _support(prim, rot @ prim_rot, np.array([0.0, 0.0, 1.0])))
        return prim, rot, extent, low

    def sample_placement(self, rng, part: str, tries: int = 10):
        """Step 1: (object pos, quat in the palm frame, the primitive, closing targets) with a
        primitive of `part` lying in front of the palm, its long axis across the fingers (tilted in the
        palm plane, rolled at random), at a small gap from the palm and a random height along the
        fingers; the fingers close fully and the thumb reaches for the part's front. None if the open
        hand cannot be placed clear of the object."""
        cfg = self.config
        prim, rot, extent, low = self._orient(rng, part)
        centre = np.array([rng.uniform(*cfg.lateral), -(PALM_HALF_THICKNESS + extent + rng.uniform(*cfg.gap)),
                           rng.uniform(low, max(low, cfg.height[1]))])
        pos, quat = centre - rot @ np.asarray(prim.pos), _quat_from_mat(rot)
        for _ in range(tries):  # back away along the palm normal until the open hand is clear
            if self._clear(pos, quat):
                return pos, quat, prim, self.thumb_toward(self.thumb_aim(pos, quat, prim))
            pos = pos + np.array([0.0, -(self._contacts()[0] + 0.002), 0.0])
        return None

    def thumb_aim(self, pos, quat, prim) -> np.ndarray:
        """Where the thumb reaches for: the primitive's centre, moved THUMB_AIM of its half-extent towards
        the front (away from the palm), so that the thumb closes onto the part's front face."""
        rot = _mat_from_quat(quat)
        extent = _support(prim, rot @ _mat_from_quat(prim.quat), np.array([0.0, 1.0, 0.0]))
        return pos + rot @ np.asarray(prim.pos) - np.array([0.0, THUMB_AIM * extent, 0.0])

    def close_hand(self, pos, quat, close_ctrl) -> None:
        """Step 2: ramp the servo targets from open to `close_ctrl` with the object held still. A link that
        touches the object stops the joints between it and the palm (their targets freeze where they
        are) while the joints beyond it keep closing, so a finger wraps around the part and none is
        driven into the immovable object."""
        m, d, cfg = self.model, self.data, self.config
        m.opt.gravity[:] = 0
        d.qvel[:] = 0
        d.qpos[:] = 0
        d.qpos[self.act_qpos] = self.open_ctrl
        stopped = np.zeros(m.nu, bool)
        ctrl = self.open_ctrl.copy()
        for t in range(cfg.close_steps + 10):
            alpha = min(1.0, (t + 1) / cfg.close_steps)
            for body in self._touching_bodies():
                newly = self.stops[body] & ~stopped
                ctrl[newly] = d.qpos[self.act_qpos[newly]]
                stopped |= newly
            ctrl[~stopped] = ((1 - alpha) * self.open_ctrl + alpha * close_ctrl)[~stopped]
            d.ctrl[:] = ctrl
            self._set_object(pos, quat)
            mujoco.mj_step(m, d)
        self._set_object(pos, quat)
        mujoco.mj_forward(m, d)

    def _touching_bodies(self) -> np.ndarray:
        """Bodies of the hand geoms in contact (penetrating) with the object."""
        g1, g2, dist = self._contact_arrays()
        on_obj1, on_obj2 = np.isin(g1, self.obj_geom_ids), np.isin(g2, self.obj_geom_ids)
        other = np.where(on_obj1, g2, g1)[(on_obj1 | on_obj2) & (dist < 0)]
        return np.unique(self.model.geom_bodyid[other])

    def _contact_arrays(self):
        con = self.data.contact
        return np.asarray(con.geom1), np.asarray(con.geom2), np.asarray(con.dist)

    def settle(self, close_ctrl) -> np.ndarray:
        """Step 3: let the object go in zero gravity while the servos squeeze; returns the hold targets."""
        d, cfg = self.data, self.config
        q = d.qpos[self.act_qpos]
        # the thumb opposes four fingers, so it squeezes harder (its servos have up to 2.6x the force range)
        squeeze = np.where(self.is_thumb_act, cfg.thumb_squeeze, cfg.squeeze)
        hold = np.clip(q + np.clip(close_ctrl - q, -squeeze, squeeze), self.act_lo, self.act_hi)
        return self._settle_at(hold)

    def _settle_at(self, hold) -> np.ndarray:
        """The zero-gravity settle from the current state with the servos at `hold`; returns `hold`."""
        m, d = self.model, self.data
        m.opt.gravity[:] = 0
        d.ctrl[:] = hold
        # quasi-static: a drag on the object (time constant SETTLE_TIME_CONSTANT) lets it slide to where the
        # contact forces balance instead of being flung out by the first unbalanced push
        self._drag(True)
        for _ in range(self.config.settle_steps):
            mujoco.mj_step(m, d)
        self._drag(False)
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        return hold

    def _pinned(self, hold, steps: int) -> None:
        """`steps` zero-gravity steps with the servos at `hold` and the object held at its current pose."""
        m, d = self.model, self.data
        m.opt.gravity[:] = 0
        d.ctrl[:] = hold
        q = d.qpos[self.obj_qpos:self.obj_qpos + 7].copy()
        for _ in range(steps):
            self._set_object(q[:3], q[3:])
            mujoco.mj_step(m, d)
        self._set_object(q[:3], q[3:])
        mujoco.mj_forward(m, d)

    def contact_wrench(self) -> np.ndarray:
        """The net wrench (world force, torque about the object's centre of mass / WRENCH_LENGTH) of all contacts
        on the object in self.data."""
        m, d = self.model, self.data
        com = d.xipos[m.body("object").id]
        wrench, f6 = np.zeros(6), np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            on1, on2 = c.geom1 in self.obj_geoms, c.geom2 in self.obj_geoms
            if on1 == on2:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            force = c.frame.reshape(3, 3).T @ f6[:3]  # on geom2, from geom1
            if on1:
                force = -force
            wrench[:3] += force
            wrench[3:] += np.cross(c.pos - com, force) / WRENCH_LENGTH
        return wrench

    def balance(self, hold, rounds: int, steps: int = 40, probe_steps: int = 20, delta: float = 0.05,
                max_change: float = 0.3, wrist: bool = True) -> np.ndarray:
        """Hold targets near `hold` under which the hand's contacts on the object, held at its pose in self.data,
        have a net wrench near zero: per round, the servos settle at the targets (`steps`), each servo's target
        (`wrist`: the wrist's too, which sets the palm's push, the largest) is moved by `delta` for `probe_steps` to
        measure the wrench's change (a finite difference), and the targets take the damped
        least-squares step that cancels the wrench (each at most `max_change` from `hold`); a round's targets count
        only where the thumb's and MIN_FINGERTIPS fingertips stay on the object. Leaves self.data at
        the settled state of the best targets found (the object still at its pose, at rest); returns them."""
        m, d = self.model, self.data
        acts = np.arange(0 if wrist else WRIST_ACTUATORS, m.nu)
        lo, hi = np.maximum(self.act_lo, hold - max_change), np.minimum(self.act_hi, hold + max_change)
        target = hold.copy()
        self._pinned(target, steps)
        best_norm, best_target, best_data = np.linalg.norm(self.contact_wrench()), target.copy(), mujoco.MjData(m)
        mujoco.mj_copyData(best_data, m, d)
        base = mujoco.MjData(m)
        for _ in range(rounds):
            w0 = self.contact_wrench()
            mujoco.mj_copyData(base, m, d)
            sens = np.zeros((len(w0), len(acts)))
            for k, a in enumerate(acts):
                probe = target.copy()
                step = delta if probe[a] + delta <= hi[a] else -delta
                probe[a] += step
                self._pinned(probe, probe_steps)
                sens[:, k] = (self.contact_wrench() - w0) / step
                mujoco.mj_copyData(d, m, base)
            damping = 1e-3 * max(np.max(np.abs(sens)), 1e-9)
            fit = scipy.optimize.lsq_linear(np.vstack([sens, damping * np.eye(len(acts))]),
                                            np.concatenate([-w0, np.zeros(len(acts))]),
                                            bounds=(lo[acts] - target[acts], hi[acts] - target[acts]))
            target[acts] += fit.x
            self._pinned(target, steps)
            norm = np.linalg.norm(self.contact_wrench())
            if norm < best_norm and _fingertips_hold(self._contacts()[1]):
                best_norm, best_target = norm, target.copy()
                mujoco.mj_copyData(best_data, m, d)
        mujoco.mj_copyData(d, m, best_data)
        return best_target

    def validate(self, qpos, hold, margin: float = 1.0) -> dict:
        """Step 4: contacts at the goal state, then one second under gravity along each of six directions."""
        m, d = self.model, self.data
        self._start(qpos, hold)
        m.opt.gravity[:] = 0
        mujoco.mj_forward(m, d)
        pen, tips = self._contacts()
        report = {"penetration": pen, "tips": sorted(tips), "drift_pos": 0.0, "drift_rot": 0.0}
        report["contact_ok"] = bool(pen <= margin * MAX_PENETRATION and _fingertips_hold(tips))
        if not report["contact_ok"]:
            report["valid"] = False
            return report
        pos0, quat0 = self._object_pose()
        for g in GRAVITY_DIRECTIONS:
            self._start(qpos, hold)
            m.opt.gravity[:] = 9.81 * g
            for _ in range(int(HOLD_SECONDS * self.steps_per_second)):
                mujoco.mj_step(m, d)
            pos, quat = self._object_pose()
            report["drift_pos"] = max(report["drift_pos"], float(np.linalg.norm(pos - pos0)))
            report["drift_rot"] = max(report["drift_rot"], _angle(quat, quat0))
            if not np.isfinite(d.qpos).all():
                report["drift_pos"] = np.inf
            if report["drift_pos"] > margin * MAX_DRIFT_POS or report["drift_rot"] > margin * MAX_DRIFT_ROT:
                break
        m.opt.gravity[:] = 0
        report["valid"] = bool(report["drift_pos"] < margin * MAX_DRIFT_POS
                               and report["drift_rot"] < margin * MAX_DRIFT_ROT)
        return report

    def attempt(self, rng, part: str) -> Goal | None:
        """One candidate through the four steps; the Goal if it is valid, else None. The goal is validated
        as it is stored: joints clipped to their ranges, values rounded to float32."""
        with self._quiet():
            if self.config.search == "contact":
                hold = self.contact_grasp(rng, part)
                if self.config.balance:
                    hold = self.balance(hold, self.config.balance)
                hold = self._settle_at(hold)
            else:
                placed = self.sample_placement(rng, part)
                if placed is None:
                    self.last_report = {"valid": False, "placement": False}
                    return None
                pos, quat, prim, close_ctrl = placed
                self.close_hand(pos, quat, close_ctrl)
                hold = self.settle(close_ctrl)
            if self.unstable:
                self.last_report = {"valid": False, "unstable": True}
                return None
            obj_pos, obj_quat = self._object_pose()
            joints = np.clip(self.data.qpos[self.hand_qpos], self.jnt_lo, self.jnt_hi)
            goal = dict(obj_pos=obj_pos.astype(np.float32), obj_quat=(obj_quat / np.linalg.norm(obj_quat)).astype(
                np.float32), hand_joints=joints.astype(np.float32), hold_ctrl=hold.astype(np.float32))
            report = self.last_report = self.recheck(**goal, margin=ACCEPT_MARGIN)
            if not report["valid"]:
                return None
            return Goal(part=part, **goal, hand_points=self.hand_points(seed=int(rng.integers(1 << 31))),
                        report=report)

    def recheck(self, obj_pos, obj_quat, hand_joints, hold_ctrl, margin: float = 1.0) -> dict:
        """The validity test of a goal (as stored: palm-frame object pose, 24 hand joints, 20 hold targets),
        with the thresholds scaled by `margin`."""
        qpos = np.zeros(self.model.nq)
        qpos[self.hand_qpos] = hand_joints
        qpos[self.obj_qpos:self.obj_qpos + 3] = obj_pos
        qpos[self.obj_qpos + 3:self.obj_qpos + 7] = obj_quat
        with self._quiet():
            report = self.validate(qpos, np.asarray(hold_ctrl, float), margin)
        report["valid"] = report["valid"] and not self.unstable
        return report

    @contextlib.contextmanager
    def _quiet(self):
        """Counts MuJoCo's instability warnings (a candidate that blows up is rejected: MuJoCo resets its
        state) instead of printing them."""
        self.unstable = False
        previous = mujoco.get_mju_user_warning()

        def note(message: str) -> None:
            self.unstable = True

        mujoco.set_mju_user_warning(note)
        try:
            yield
        finally:
            mujoco.set_mju_user_warning(previous)

    # --------------------------------------------------------------------------------------------
    # The contact search (SynthConfig.search = "contact")
    #
    # A stand-in for DexGraspNet's energy-based refinement, on the CPU: placements of the part pressed against
    # the palm (a power grasp: the palm is one of the contacts), each finger closed kinematically onto it (the
    # rule of close_hand: a touching link stops the joints between it and the palm), scored by
    #   E = E_fc + E_dis + E_pen,
    # E_fc the force-closure residual (min over contact forces f >= 1 of |sum of their wrenches|, frictionless:
    # the internal forces that press the object without pushing it anywhere; the contacts are the hand's on any
    # part, as one on another part pushes the object too), E_dis how far the thumb, the two nearest other
    # fingertips and the palm are from the part, E_pen the penetration; the best of
    # `contact_samples` placements, then of `contact_refine` perturbations of it. The hold targets press each
    # contact with the force that balanced the residual, so that the squeeze, not friction, holds the object
    # still; the settle and the hold test are the same as for "close".

    def _contact_tables(self):
        """Per finger (FF MF RF LF TH): its actuators (a mask over the 20) and its collision geoms; the palm's
        geoms; every hand collision geom; and the coupled distal joints (qpos of J0, of J1, J0 / J1)."""
        if hasattr(self, "_tables"):
            return self._tables
        m, p = self.model, scene.HAND_PREFIX
        hand_body = {b for b in range(m.nbody) if m.body(b).name.startswith(p)}
        hand = [g for g in range(m.ngeom) if m.geom_bodyid[g] in hand_body and m.geom_contype[g]
                and m.body(m.geom_bodyid[g]).name not in (p + "forearm", p + "wrist")]
        fingers = {}
        for f in ("FF", "MF", "RF", "LF", "TH"):
            acts = np.array([j.startswith(f) for j in scene.HAND_ACTUATED])
            geoms = [g for g in hand if m.geom(g).name.startswith(p + "C_" + f.lower())]
            fingers[f] = (acts, np.array(geoms))
        coupled = []
        for t in range(m.ntendon):  # T_*J1c: coef0 q0 + coef1 q1 held at zero
            adr = m.tendon_adr[t]
            pair = sorted(zip(m.wrap_objid[adr:adr + 2], m.wrap_prm[adr:adr + 2], strict=True),
                          key=lambda jc: not m.joint(jc[0]).name.endswith("J0"))
            (j0, c0), (j1, c1) = pair
            coupled.append((m.jnt_qposadr[j0], m.jnt_qposadr[j1], m.jnt_dofadr[j0], m.jnt_dofadr[j1], -c1 / c0))
        palm = np.array([m.geom(p + g).id for g in PALM_GEOMS])
        self._tables = fingers, palm, np.array(hand), coupled, mujoco.MjData(m)
        return self._tables

    def _pose_hand(self, pos, quat, ctrl) -> None:
        """The search's kinematic state: the object at (pos, quat), the actuated joints at `ctrl`, each coupled
        distal joint following its middle one."""
        *_, coupled, kin = self._contact_tables()
        kin.qpos[:] = 0
        kin.qpos[self.act_qpos] = ctrl
        for q0, q1, _, _, ratio in coupled:
            kin.qpos[q0] = ratio * kin.qpos[q1]
        kin.qpos[self.obj_qpos:self.obj_qpos + 3] = pos
        kin.qpos[self.obj_qpos + 3:self.obj_qpos + 7] = quat
        mujoco.mj_kinematics(self.model, kin)
        mujoco.mj_comPos(self.model, kin)  # for mj_jac

    def _distance(self, geom, targets, distmax: float = 0.05):
        """(signed distance, fromto) from the nearest of geoms `targets` to hand geom `geom` (object side first)."""
        kin = self._contact_tables()[-1]
        best, best_ft, fromto = distmax, np.zeros(6), np.zeros(6)
        for t in targets:
            dist = mujoco.mj_geomDistance(self.model, kin, int(t), int(geom), distmax, fromto)
            if dist < best:
                best, best_ft = dist, fromto.copy()
        return best, best_ft

    def close_kinematic(self, pos, quat, thumb_ctrls) -> np.ndarray:
        """Each finger's targets ramp from open to closed in CLOSE_STEPS steps with the object fixed; where a
        link first touches (to BISECTIONS bisections of the step) the joints between it and the palm stop, the
        ones beyond it go on: close_hand's rule, without dynamics. A finger's distal joint is coupled to its middle
        one, so once its middle link touches its tip cannot: each of the four fingers closes along each of
        FINGER_SYNERGIES and keeps the one that brings its tip nearest the object, and the thumb likewise
        towards each of `thumb_ctrls` (closing targets). Returns the actuated joints' values."""
        fingers, *_ = self._contact_tables()
        ctrl = self.open_ctrl.copy()
        for name, (acts, geoms) in fingers.items():
            tip, best = geoms[-1], (np.inf, ctrl)
            for synergy in (thumb_ctrls if name == "TH" else FINGER_SYNERGIES):
                if name == "TH":
                    target = synergy
                else:
                    target = self.close_ctrl.copy()
                    target[acts & self.is_mcp], target[acts & self.is_pip] = synergy
                trial = self._close_finger(pos, quat, ctrl, target, acts, geoms)
                self._pose_hand(pos, quat, trial)
                dist = self._distance(tip, self.obj_geom_ids)[0]
                if dist < best[0]:
                    best = (dist, trial)
            ctrl = best[1]
        return ctrl

    def _close_finger(self, pos, quat, ctrl, close_ctrl, acts, geoms) -> np.ndarray:
        """close_kinematic for one finger (its actuators `acts`, its geoms `geoms`)."""
        active, alpha = acts.copy(), 0.0
        for step in range(1, CLOSE_STEPS + 1):
            hi = step / CLOSE_STEPS
            trial, hit = self._finger_at(pos, quat, ctrl, close_ctrl, active, geoms, hi)
            if not hit:
                ctrl, alpha = trial, hi
                continue
            lo = alpha
            for _ in range(BISECTIONS):
                mid = (lo + hi) / 2
                trial, mid_hit = self._finger_at(pos, quat, ctrl, close_ctrl, active, geoms, mid)
                if mid_hit:
                    hi, hit = mid, mid_hit
                else:
                    lo, ctrl = mid, trial
            alpha = lo
            for g in hit:
                active &= ~self.stops[self.model.geom_bodyid[g]]
            if not active.any():
                break
        return ctrl

    def _finger_at(self, pos, quat, ctrl, close_ctrl, active, geoms, alpha):
        """`ctrl` with the `active` targets at `alpha` of the way from open to `close_ctrl`, and which of the
        finger's `geoms` then penetrate the object."""
        trial = ctrl.copy()
        trial[active] = ((1 - alpha) * self.open_ctrl + alpha * close_ctrl)[active]
        self._pose_hand(pos, quat, trial)
        return trial, [g for g in geoms if self._distance(g, self.obj_geom_ids, 0.01)[0] < 0]

    def _contact_normal(self, geom, point) -> np.ndarray:
        """The unit normal at a contact `point` on the object, pointing out of it towards hand geom `geom`: from
        the point to the nearest point of a capsule's axis, or along the box axis the point lies furthest out on."""
        kin = self._contact_tables()[-1]
        centre, rot, size = kin.geom_xpos[geom], kin.geom_xmat[geom].reshape(3, 3), self.model.geom_size[geom]
        if self.model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = rot[:, 2]
            foot = centre + axis * np.clip((point - centre) @ axis, -size[1], size[1])
            n = foot - point
        else:
            local = rot.T @ (point - centre)
            k = int(np.argmax(np.abs(local) / size))
            n = -rot[:, k] * np.sign(local[k])
        return n / max(np.linalg.norm(n), 1e-9)

    def grasp_energy(self, pos, quat, ctrl, part_geoms) -> tuple[float, list]:
        """The search's energy of the kinematic grasp (object at (pos, quat), joints `ctrl`) on `part_geoms`, and
        its contacts (geom, point, normal, force): see the section's comment."""
        fingers, palm, hand, *_ = self._contact_tables()
        self._pose_hand(pos, quat, ctrl)
        contacts, pen, near = [], 0.0, {}
        for g in hand:
            dist, fromto = self._distance(g, part_geoms)
            other, other_ft = (self._distance(g, self.obj_geom_ids, 0.01) if len(part_geoms) < len(self.obj_geom_ids)
                               else (dist, fromto))
            pen += max(0.0, -min(dist, other) - PENETRATION_SLACK)
            near[g] = max(dist, 0.0)
            if min(dist, other) < CONTACT_DISTANCE:  # a contact on another part pushes the object too
                point = (fromto if dist <= other else other_ft)[:3].copy()
                contacts.append([g, point, self._contact_normal(g, point)])
        tips = [near[self.model.geom(scene.HAND_PREFIX + g).id] for g in DISTAL_GEOMS]
        e_dis = tips[-1] + sum(sorted(tips[:-1])[:MIN_FINGERTIPS - 1]) + min(near[g] for g in palm)
        if not contacts:
            return NO_CLOSURE + e_dis / ENERGY_DISTANCE + pen / ENERGY_PENETRATION, []
        # the wrenches on the object of unit pushes at the contacts (along -normal), about its centre of mass
        push = -np.array([c[2] for c in contacts])
        arm = np.array([c[1] for c in contacts]) - pos
        wrench = np.concatenate([push, np.cross(arm, push) / WRENCH_LENGTH], axis=1).T
        fit = scipy.optimize.lsq_linear(wrench, np.zeros(6), bounds=(1.0, MAX_FORCE_RATIO))
        for c, f in zip(contacts, fit.x, strict=True):
            c.append(f)
        return float(np.linalg.norm(wrench @ fit.x)) + e_dis / ENERGY_DISTANCE + pen / ENERGY_PENETRATION, contacts

    def _press_placement(self, rng, part: str):
        """A placement of a primitive of `part` as in sample_placement (long axis across the fingers, tilted,
        rolled, at a random height), pressed against the palm (PRESS_GAP)."""
        cfg = self.config
        prim, rot, extent, low = self._orient(rng, part)
        centre = np.array([rng.uniform(*cfg.lateral), -(PALM_HALF_THICKNESS + extent),
                           rng.uniform(low, max(low, cfg.height[1]))])
        pos, quat = centre - rot @ np.asarray(prim.pos), _quat_from_mat(rot)
        # the object's nearest point to the palm (another part may stand out further than this primitive)
        _, palm, *_ = self._contact_tables()
        self._pose_hand(pos, quat, self.open_ctrl)
        gap = min(self._distance(g, self.obj_geom_ids)[0] for g in palm)
        pos = pos + np.array([0.0, gap + rng.uniform(*PRESS_GAP), 0.0])
        return pos, quat, prim

    def _score(self, pos, quat, prim, part_geoms):
        """(energy, (pos, quat, prim, joints, contacts)) of the placement, its fingers closed kinematically, the
        thumb reaching for each of THUMB_AIMS."""
        rot = _mat_from_quat(quat)
        extent = _support(prim, rot @ _mat_from_quat(prim.quat), np.array([0.0, 1.0, 0.0]))
        centre = pos + rot @ np.asarray(prim.pos)
        thumbs = [self.thumb_toward(centre - np.array([0.0, share * extent, 0.0])) for share in THUMB_AIMS]
        ctrl = self.close_kinematic(pos, quat, thumbs)
        energy, contacts = self.grasp_energy(pos, quat, ctrl, part_geoms)
        return energy, (pos, quat, prim, ctrl, contacts)

    def contact_grasp(self, rng, part: str) -> np.ndarray:
        """The search's grasp of `part`: sets self.data to it (the object free, at rest) and returns its hold
        targets."""
        cfg = self.config
        part_geoms = np.array([self.model.geom(f"object_part{i}").id for i, p in enumerate(self.obj.parts)
                               if p.label == part])
        if not len(part_geoms):
            raise ValueError(f"object {self.obj.name} has no part labelled {part!r}")
        best = min((self._score(*self._press_placement(rng, part), part_geoms) for _ in range(cfg.contact_samples)),
                   key=lambda s: s[0])
        for k in range(cfg.contact_refine):
            shrink = 1.0 - k / cfg.contact_refine
            pos, quat, prim, *_ = best[1]
            turn = np.zeros(4)
            mujoco.mju_axisAngle2Quat(turn, _unit(rng.normal(size=3)), rng.normal() * REFINE_ROT * shrink)
            new_quat = np.zeros(4)
            mujoco.mju_mulQuat(new_quat, turn, quat)
            trial = self._score(pos + rng.normal(size=3) * REFINE_POS * shrink, new_quat, prim, part_geoms)
            if trial[0] < best[0]:
                best = trial
        pos, quat, _, ctrl, contacts = best[1]
        hold = self.hold_targets(pos, quat, ctrl, contacts)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self._contact_tables()[-1].qpos
        mujoco.mj_forward(m, d)
        return hold

    def hold_targets(self, pos, quat, ctrl, contacts) -> np.ndarray:
        """Servo targets that press the contacts with their forces (grasp_energy's f, along -normal), scaled so
        that the largest joint torque is `grip` of its servo's force range: the torque a servo needs is J^T F
        over the contacts beyond it (a coupled distal joint's through its middle joint's servo), and a position
        servo of gain kp gives it at kp * (target - q)."""
        m = self.model
        *_, coupled, kin = self._contact_tables()
        self._pose_hand(pos, quat, ctrl)
        tau, jac = np.zeros(m.nv), np.zeros((3, m.nv))
        for g, point, normal, force in contacts:
            mujoco.mj_jac(m, kin, jac, None, point, m.geom_bodyid[g])
            tau += jac.T @ (-normal * force)
        for _, _, dof0, dof1, ratio in coupled:
            tau[dof1] += ratio * tau[dof0]
        act_tau = tau[m.jnt_dofadr[m.actuator_trnid[:, 0]]]
        limit = m.actuator_forcerange[:, 1]
        scale = self.config.grip / max(np.max(np.abs(act_tau) / limit), 1e-9)
        return np.clip(ctrl + scale * act_tau / m.actuator_gainprm[:, 0], self.act_lo, self.act_hi)

    # --------------------------------------------------------------------------------------------
    # Hand surface points

    def _hand_meshes(self):
        """The hand's visual meshes (vertices in each geom's frame, faces), read from the compiled model."""
        m = self.model
        meshes = []
        for g in range(m.ngeom):
            mesh_id = m.geom_dataid[g]
            if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or mesh_id < 0 or m.geom_bodyid[g] == m.body("object").id:
                continue
            v0, nv = m.mesh_vertadr[mesh_id], m.mesh_vertnum[mesh_id]
            f0, nf = m.mesh_faceadr[mesh_id], m.mesh_facenum[mesh_id]
            meshes.append((g, m.mesh_vert[v0:v0 + nv].copy(), m.mesh_face[f0:f0 + nf].copy()))
        return meshes

    def hand_points(self, seed: int = 0) -> np.ndarray:
        """NUM_HAND_POINTS points on the hand's visual surface at the current pose, in the palm frame
        (the world frame here), by area-uniform sampling and farthest-point sampling."""
        parts = []
        for g, verts, faces in self._mesh_cache:
            world = verts @ self.data.geom_xmat[g].reshape(3, 3).T + self.data.geom_xpos[g]
            parts.append(trimesh.Trimesh(world, faces, process=False))
        mesh = trimesh.util.concatenate(parts)
        # the forearm is far from any grasp; keep the hand from the wrist up
        dense, _ = trimesh.sample.sample_surface(mesh, 16 * NUM_HAND_POINTS, seed=seed)
        dense = dense[dense[:, 2] > -0.05]
        return objects_lib.farthest_point_sample(np.asarray(dense), NUM_HAND_POINTS, seed).astype(np.float32)


def _unit(v) -> np.ndarray:
    return np.asarray(v, float) / np.linalg.norm(v)


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _support(prim: objects_lib.Part, rot: np.ndarray, direction: np.ndarray) -> float:
    """Half-extent of a primitive (rotated by `rot`) along a unit `direction`."""
    local = rot.T @ direction
    if prim.kind == "box":
        return float(np.abs(local) @ np.asarray(prim.size))
    radius = prim.size[0]
    half = prim.size[1] if prim.kind == "capsule" else 0.0
    return float(radius + half * abs(local[2]))


def _long_axis(prim: objects_lib.Part, rng) -> np.ndarray:
    """A primitive's long axis in its own frame (a random direction for a sphere)."""
    if prim.kind == "box":
        return np.eye(3)[int(np.argmax(prim.size))]
    if prim.kind == "capsule":
        return np.array([0.0, 0.0, 1.0])
    return _random_rotation(rng)[:, 0]


def _volume(prim: objects_lib.Part) -> float:
    if prim.kind == "box":
        return float(8 * np.prod(prim.size))
    radius = prim.size[0]
    half = prim.size[1] if prim.kind == "capsule" else 0.0
    return float(np.pi * radius**2 * (2 * half + 4 / 3 * radius))


def _angle(q1, q2) -> float:
    """Geodesic angle between two unit quaternions (the env's orientation distance)."""
    dot = abs(float(np.dot(q1, q2)))
    return float(2 * np.arccos(min(1.0, dot)))


def synthesize(obj: objects_lib.ObjectGeometry, part: str, count: int, rng, max_attempts: int = 200,
               config: SynthConfig = SynthConfig(), synth: GraspSynthesizer | None = None):
    """Up to `count` valid goals on `part` of `obj`, from at most `max_attempts` candidates.
    Returns (goals, attempts)."""
    synth = synth or GraspSynthesizer(obj, config)
    goals, attempts = [], 0
    while len(goals) < count and attempts < max_attempts:
        attempts += 1
        goal = synth.attempt(rng, part)
        if goal is not None:
            goals.append(goal)
    return goals, attempts
