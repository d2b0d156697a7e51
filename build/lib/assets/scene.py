"""The tabletop scene: a UR10e arm built from its DH parameters, the OpenAI ShadowHand on its flange,
a table, and one free object made of a fixed template of primitive geom slots.

Everything is built with `mujoco.MjSpec`, so the MJCF is generated, never hand-edited. The object's
geoms are *slots* (a few boxes and capsules; a capsule of zero half-length is a sphere): their sizes,
poses and the body's mass and inertia are overwritten per environment by `env.py`, which keeps one
compiled MJX program for a batch of different objects (measured with mujoco-mjx 3.17: box, capsule and
sphere sizes are honoured under `vmap`; cylinders and ellipsoids are not, against boxes/capsules).

Collision is filtered for speed (collision and contact solving were ~78% of an MJX step of a hand and a block,
measured on an H100):
  * hand geoms collide with the object and with the table plane, never with each other;
  * object geoms collide with the hand and with the table box;
  * the table is two geoms at the same top surface: a box that supports the object (so that an object
    pushed over the edge falls off, which ends the episode) and a plane that only the robot touches
    (capsule-plane is far cheaper than capsule-box; the hand never goes below the table top, not even
    beyond the table's edge, where the authors' hand can: build_spec(robot_table="box") has the robot
    collide with the box instead, the plane then colliding with nothing);
  * arm links collide only with the table plane (or box; their collisions with the object are off);
  * visual meshes never collide. The one mesh collision geom of the model (the forearm's convex
    hull) is replaced by a capsule.
"""

from __future__ import annotations

import contextlib
import pathlib
import warnings

import mujoco
import numpy as np

ASSETS = pathlib.Path(__file__).resolve().parent
HAND_XML = ASSETS / "shadow_hand" / "hand.xml"

# ---------------------------------------------------------------------------------------------
# Table (the authors' code: a 1.0 x 0.8 x 0.05 m box at z 0.3).
TABLE_SIZE = (1.0, 0.8, 0.05)
TABLE_CENTER = (0.0, 0.0, 0.3)
TABLE_TOP_Z = TABLE_CENTER[2] + TABLE_SIZE[2] / 2

# UR10e arm: Universal Robots' published DH parameters (d, a, alpha) per joint, link masses (kg) and
# centres of mass in each link's DH frame (m), joint limits, torque limits (N m).
UR10E_DH = (
    (0.1807, 0.0, np.pi / 2),
    (0.0, -0.6127, 0.0),
    (0.0, -0.57155, 0.0),
    (0.17415, 0.0, np.pi / 2),
    (0.11985, 0.0, -np.pi / 2),
    (0.11655, 0.0, 0.0),
)
UR10E_MASS = (7.369, 13.051, 3.989, 2.1, 1.98, 0.615)
UR10E_COM = ((0.021, -0.027, 0.0), (0.38, 0.0, 0.158), (0.24, 0.0, 0.068),
             (0.0, 0.007, 0.018), (0.0, 0.007, 0.018), (0.0, 0.0, -0.026))
UR10E_LIMIT = (2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi)
UR10E_TORQUE = (330.0, 330.0, 150.0, 56.0, 56.0, 56.0)
UR10E_RADIUS = (0.075, 0.065, 0.055, 0.047, 0.047, 0.045)  # collision capsule radii
ARM_JOINTS = tuple(f"ur_joint{i + 1}" for i in range(6))
# The arm stands on a pedestal 0.55 m beyond the table's -x edge, its base at the table-top height: far enough
# that the start pose is well away from singularities (smallest Jacobian singular value 0.3).
ARM_BASE_POS = (-1.05, 0.0, TABLE_TOP_Z)

# Position servos. MuJoCo's gains are not PhysX's (the authors' arm drives: stiffness 4000, damping
# 80); these are tuned for MuJoCo at the control step below: stiff enough to track a 1/30 s IK step,
# stable at the physics step, with the reflected rotor inertia (armature) of a geared joint.
ARM_KP = (4000.0, 4000.0, 3000.0, 1000.0, 1000.0, 1000.0)
ARM_DAMPING = (400.0, 400.0, 300.0, 100.0, 100.0, 100.0)
ARM_ARMATURE = (2.0, 2.0, 1.0, 0.3, 0.3, 0.3)

# The 24 hand joints in the OpenAI model's naming (its J0 is the Shadow distal joint J1, coupled to J1
# by a tendon), the 20 actuated ones (2 wrist + 18 finger), and the 18 actuated finger joints that a
# goal's joint distance is measured on (the paper, Sec. III).
HAND_JOINTS = ("WRJ1", "WRJ0", "FFJ3", "FFJ2", "FFJ1", "FFJ0", "MFJ3", "MFJ2", "MFJ1", "MFJ0",
               "RFJ3", "RFJ2", "RFJ1", "RFJ0", "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
               "THJ4", "THJ3", "THJ2", "THJ1", "THJ0")
HAND_ACTUATED = tuple(j for j in HAND_JOINTS if not (j.endswith("J0") and not j.startswith(("TH", "WR"))))
FINGER_JOINTS = tuple(j for j in HAND_ACTUATED if not j.startswith("WR"))
FINGERTIPS = ("fftip", "mftip", "rftip", "lftip", "thtip")
HAND_PREFIX = "robot0:"

# Contact bits: (contype & other.conaffinity) or (other.contype & conaffinity) decides a pair.
OBJECT_BITS = (1, 0)  # contype, conaffinity
ROBOT_BITS = (2, 1)  # hand and arm: touch the object (bit 1), not each other
TABLE_BOX_BITS = (4, 1)  # supports the object only
TABLE_PLANE_BITS = (8, 2)  # supports the robot only
ARM_BITS = (2, 0)  # arm links: the table plane only

# Physics. Control at 30 Hz with 2 substeps, as the authors' code.
CTRL_DT = 1.0 / 30.0
N_SUBSTEPS = 2
# Constraint solver (Newton) iterations. At 4, MJX's solver sometimes stops unconverged when a light, slender
# object rests on the table with several overlapping contacts, and the unconverged forces launch it (a 13 g
# hammer: 4.5 m/s up and 160 rad/s in one substep); the spin then grows without bound under the explicit
# gyroscopic term until the state is non-finite. Random actions on the default data set, 64 envs x 600 steps
# on the CPU: 4 iterations gave 31 env steps with the object spinning over 100 rad/s and 3 non-finite
# states; 6 and 8 iterations gave none of either.
SOLVER_ITERATIONS = 6
SOLVER_LS_ITERATIONS = 8
FRICTION = (1.0, 0.005, 0.0001)
# Semi-implicit Euler (joint damping integrated implicitly; the servos have no velocity gain, so nothing
# else would be). MuJoCo 4.0.1's CPU implicitfast adds momentum to a ball that falls from the palm into
# the fingers at this step (the velocity update disagrees with the solved acceleration; Euler, implicit
# and MJX's implicitfast agree with it), and Euler is the cheaper step in MJX.
INTEGRATOR = mujoco.mjtIntegrator.mjINT_EULER
# Pyramidal friction cones. Elliptic ones hold grasps better (with pyramidal, a held knife creeps 0.1-0.3 rad
# in 1 s, and about half as many synthesised grasps pass assets/grasps.py's test), but MJX-JAX runs this scene
# 24x slower with them on an H100 (results/env_speed.jsonl: 2.8K against 68K control steps/s at 1024 envs,
# both with all 222 contacts; with MAX_CONTACT_POINTS below, elliptic on a 2-core CPU runs at 401 against
# pyramidal's 1012, and its GPU figure is unmeasured).
CONE = mujoco.mjtCone.mjCONE_PYRAMIDAL
# Contact impedance of hand and object geoms. MuJoCo's default (dmax 0.95) lets a finger sink 5-10 mm into a
# held object at this time step (a finger link is light, and the contact time constant is clamped to two
# steps, 1/30 s); dmax 0.99 keeps grasp penetration near 1 mm (assets/grasps.py validates at 3 mm).
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)  # hand, object and table; MuJoCo takes the max of a pair

# Contacts handed to the constraint solver per physics step (MJX's `max_contact_points` numeric: the most
# penetrating ones of the 222 that the candidate pairs emit). MJX-JAX solves for every contact it emits,
# touching or not, so this cap is the solver's size; it changes nothing while no more contacts touch at once.
# benchmarks/contact_budget.py on the default data set: every goal grasp held 0.5 s touches at most 20 at once
# (24 in float64), random-action rollouts at most 17, and the per-function maxima of both together sum to 55
# (results/contact_budget.json); on the paper data set's 11633 grasps at most 30 (26 in float64), rollouts 18
# (results/contact_budget_paper*.json). 0 turns the cap off.
MAX_CONTACT_POINTS = 64

# Object template: slots for a compound of primitives (env.py fills them per env).
NUM_BOX_SLOTS = 2
NUM_CAPSULE_SLOTS = 3


def _quat_axis_angle(axis, angle) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), float(angle))
    return q


def _add_arm(spec: mujoco.MjSpec) -> mujoco.MjsSite:
    """Adds the UR10e as a chain of DH frames; returns the flange site (tool frame).

    Body i+1 sits at link i's DH transform (translate (a, 0, d), rotate alpha about x) and turns about its
    own z axis. The transforms go into the bodies themselves, with no massless frame bodies in between:
    MJX-JAX runs a deep chain of massless bodies orders of magnitude slower (a 6-joint chain with a frame
    body per joint: 27 s per step on a CPU, against 15 ms without).
    """
    base = spec.worldbody.add_body(name="ur_base", pos=ARM_BASE_POS)
    base.add_geom(name="ur_base_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.09, 0.04, 0],
                  pos=[0, 0, 0.04], contype=0, conaffinity=0, rgba=[0.3, 0.3, 0.35, 1])
    # pedestal down to the floor (visual only)
    base.add_geom(name="ur_pedestal", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.12, 0.12, TABLE_TOP_Z / 2],
                  pos=[0, 0, -TABLE_TOP_Z / 2], contype=0, conaffinity=0, rgba=[0.25, 0.25, 0.25, 1])
    parent, pos, quat = base, np.zeros(3), np.array([1.0, 0, 0, 0])
    for i, ((d, a, alpha), mass, com) in enumerate(zip(UR10E_DH, UR10E_MASS, UR10E_COM, strict=True)):
        body = parent.add_body(name=f"ur_link{i + 1}", pos=pos, quat=quat, gravcomp=1.0)
        body.add_joint(name=ARM_JOINTS[i], type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                       range=[-UR10E_LIMIT[i], UR10E_LIMIT[i]], damping=ARM_DAMPING[i],
                       armature=ARM_ARMATURE[i], limited=True)
        # The link's DH frame i, in this body's frame: translate (a, 0, d), then rotate alpha about x.
        pos, quat = np.array([a, 0.0, d]), _quat_axis_angle([1, 0, 0], alpha)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        length = float(np.linalg.norm(pos))
        r = UR10E_RADIUS[i]
        body.mass = mass
        body.ipos = pos + rot.reshape(3, 3) @ np.asarray(com)  # UR's centre of mass is given in frame i
        # solid-cylinder inertia about the link's segment, a fair stand-in for the cast links
        ia = 0.5 * mass * r**2
        it = mass * (3 * r**2 + max(length, 2 * r) ** 2) / 12
        body.inertia = [it, it, ia] if abs(a) < 1e-9 else [ia, it, it]
        body.explicitinertial = True
        contype, conaffinity = ARM_BITS if i >= 2 else (0, 0)  # shoulder links sit at the table plane
        body.add_geom(name=f"ur_link{i + 1}_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, 0, 0],
                      fromto=[0, 0, 0, *pos] if length > 1e-6 else [0, 0, -r / 2, 0, 0, r / 2],
                      contype=contype, conaffinity=conaffinity, rgba=[0.55, 0.6, 0.68, 1], group=0)
        parent = body
    return parent.add_site(name="flange", pos=pos, quat=quat, size=[0.01, 0.01, 0.01], group=3)


@contextlib.contextmanager
def _without_prefix_notice():
    """Drops MuJoCo's notice that a spec was attached without a prefix (the hand file's names already carry
    "robot0:"), which MuJoCo issues from C at attach and warns again in Python; other MuJoCo warnings
    raised meanwhile pass on as Python warnings."""
    previous = mujoco.get_mju_user_warning()

    def forward(message: str) -> None:
        if "empty prefix" not in message:
            warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*empty prefix.*")
        mujoco.set_mju_user_warning(forward)
        try:
            yield
        finally:
            mujoco.set_mju_user_warning(previous)


def _add_hand(spec: mujoco.MjSpec, flange: mujoco.MjsSite) -> None:
    """Loads the OpenAI ShadowHand, makes it MJX-friendly, and mounts its forearm on the flange."""
    hand = mujoco.MjSpec.from_file(str(HAND_XML))
    for sensor in list(hand.sensors):  # the env reads no sensors; each costs time
        hand.delete(sensor)
    for pair in list(hand.pairs):  # hand-hand contacts off (measured: about halves the step time)
        hand.delete(pair)
    for exclude in list(hand.excludes):
        hand.delete(exclude)
    # Of the model's 44 limited tendons, only the four T_*J1c couple joints (a finger's distal joint to its
    # middle one); the other 40 restate joint ranges more loosely than the joints' own limits and never
    # engage, yet each would be a constraint row in every MJX step.
    for tendon in list(hand.tendons):
        if not tendon.name.endswith("J1c"):
            hand.delete(tendon)
    for geom in hand.geoms:
        geom.margin = 0.0  # MJX rejects margins/gaps on several pairs
        geom.gap = 0.0
        geom.friction = FRICTION
        geom.condim = 3
        geom.solimp = CONTACT_SOLIMP
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH or geom.contype == 0 and geom.conaffinity == 0:
            geom.contype, geom.conaffinity = 0, 0
        elif geom.name.endswith("V_thbase") or geom.name.endswith("V_thhub"):
            geom.contype, geom.conaffinity = 0, 0
        else:
            geom.contype, geom.conaffinity = ROBOT_BITS
    for joint in hand.joints:
        joint.margin = 0.0
    forearm_mesh = hand.geom(HAND_PREFIX + "C_forearm")
    forearm_mesh.contype, forearm_mesh.conaffinity = 0, 0
    forearm_mesh.group = 5
    mount = hand.body(HAND_PREFIX + "hand mount")
    mount.pos = [0, 0, 0]
    mount.quat = [1, 0, 0, 0]
    mount.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT  # drop the file's euler angles
    forearm = hand.body(HAND_PREFIX + "forearm")
    # the forearm's convex hull, as a capsule the table plane can stop
    forearm.add_geom(name=HAND_PREFIX + "C_forearm_capsule", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                     fromto=[0, 0.01, 0.06, 0, 0.01, 0.2], size=[0.045, 0, 0], contype=ROBOT_BITS[0],
                     conaffinity=0, group=4, rgba=[0.4, 0.5, 0.6, 0.3])
    forearm.add_site(name="hand_base", size=[0.01, 0.01, 0.01], group=3)
    palm = hand.body(HAND_PREFIX + "palm")
    palm.add_site(name="palm", size=[0.01, 0.01, 0.01], group=3)
    for body in hand.bodies:
        if body.name:
            body.gravcomp = 1.0
    for attr in ("njmax", "nconmax", "nuser_jnt", "nuser_site", "nuser_tendon", "nuser_actuator",
                 "nuser_sensor"):
        setattr(hand, attr, -1)  # sizes from the old file format; the scene keeps MuJoCo's defaults
    with _without_prefix_notice():
        spec.attach(hand, site=flange, prefix="")  # the file's names already carry "robot0:"


ROBOT_TABLES = ("plane", "box")  # what the robot collides with: the table-top plane (ours), the table's box


def _add_table_and_object(spec: mujoco.MjSpec, num_boxes: int, num_capsules: int, robot_table: str = "plane") -> None:
    if robot_table not in ROBOT_TABLES:
        raise ValueError(f"robot_table must be one of {ROBOT_TABLES}, got {robot_table!r}")
    box = robot_table == "box"
    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], contype=0,
                   conaffinity=0, rgba=[0.6, 0.6, 0.62, 1])
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=np.asarray(TABLE_SIZE) / 2,
                   pos=TABLE_CENTER, contype=TABLE_BOX_BITS[0],
                   conaffinity=TABLE_BOX_BITS[1] | (ROBOT_BITS[0] if box else 0),
                   friction=FRICTION, condim=3, rgba=[0.72, 0.58, 0.42, 1])
    world.add_geom(name="table_plane", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                   pos=[0, 0, TABLE_TOP_Z], contype=0 if box else TABLE_PLANE_BITS[0],
                   conaffinity=0 if box else TABLE_PLANE_BITS[1],
                   friction=FRICTION, condim=3, rgba=[0, 0, 0, 0], group=5)
    for leg, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)]):
        world.add_geom(name=f"table_leg{leg}", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[0.025, 0.025, TABLE_CENTER[2] / 2],
                       pos=[sx * (TABLE_SIZE[0] / 2 - 0.05), sy * (TABLE_SIZE[1] / 2 - 0.05), TABLE_CENTER[2] / 2],
                       contype=0, conaffinity=0, rgba=[0.5, 0.4, 0.3, 1])
    _add_object(world, [TABLE_CENTER[0], TABLE_CENTER[1], TABLE_TOP_Z + 0.05], num_boxes, num_capsules)


# The template object's principal axes: any rotation but the identity. Its inertia is isotropic, so the rotation
# changes nothing physical, but with the identity MuJoCo marks the body "simple" and stores its block of the mass
# matrix as a diagonal; env.py's per-env inertias are anisotropic and rotated, and MuJoCo Warp, which lays M out
# from the model's sparsity, would drop their off-diagonal terms (non-finite accelerations on elongated objects).
TEMPLATE_IQUAT = (0.9689124, 0.1428387, 0.1428387, 0.1428387)  # 0.5 rad about (1, 1, 1)


def _add_object(parent: mujoco.MjsBody, pos, num_boxes: int, num_capsules: int, parts=None, mass=0.1,
                inertia=(1e-4, 1e-4, 1e-4), iquat=TEMPLATE_IQUAT) -> mujoco.MjsBody:
    """The free object body: a template of slots (num_boxes boxes, then num_capsules capsules) that env.py
    fills per env, or, when `parts` (assets.objects.Part, centre-of-mass frame) are given, exactly those
    primitives (CPU models for grasp validation and rendering)."""
    obj = parent.add_body(name="object", pos=pos)
    obj.add_freejoint(name="object_joint")
    obj.mass = mass
    obj.ipos = [0, 0, 0]  # the body frame is the centre of mass (unset, the compiler puts it at body pos)
    obj.iquat = iquat
    obj.inertia = inertia
    obj.explicitinertial = True
    common = dict(contype=OBJECT_BITS[0], conaffinity=OBJECT_BITS[1], friction=FRICTION, condim=3, mass=0,
                  solimp=CONTACT_SOLIMP)
    if parts is None:
        for i in range(num_boxes):
            obj.add_geom(name=f"object_box{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.02, 0.02],
                         rgba=[0.85, 0.35, 0.25, 1], **common)
        for i in range(num_capsules):
            obj.add_geom(name=f"object_capsule{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.02, 0.02, 0],
                         rgba=[0.25, 0.45, 0.85, 1], **common)
    else:
        kinds = {"box": mujoco.mjtGeom.mjGEOM_BOX, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
                 "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}
        for i, part in enumerate(parts):
            size = list(part.size) + [0.0] * (3 - len(part.size))
            obj.add_geom(name=f"object_part{i}", type=kinds[part.kind], size=size, pos=part.pos, quat=part.quat,
                         rgba=[0.85, 0.35, 0.25, 1] if part.kind == "box" else [0.25, 0.45, 0.85, 1], **common)
    obj.add_site(name="object_center", size=[0.005, 0.005, 0.005], group=3)
    return obj


def _add_actuators(spec: mujoco.MjSpec) -> None:
    """Position servos: 6 arm joints first, then the hand's 20 (kept as the OpenAI model has them)."""
    hand_acts = list(spec.actuators)
    for act in hand_acts:  # re-add after the arm's so that ctrl = [arm 6, hand 20]
        spec.delete(act)
    for i, name in enumerate(ARM_JOINTS):
        spec.add_actuator(name=f"A_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                          gainprm=[ARM_KP[i]] + [0] * 9, biasprm=[0, -ARM_KP[i], 0] + [0] * 7,
                          ctrlrange=[-UR10E_LIMIT[i], UR10E_LIMIT[i]], ctrllimited=True,
                          forcerange=[-UR10E_TORQUE[i], UR10E_TORQUE[i]], forcelimited=True)
    for act in hand_acts:
        spec.add_actuator(name=act.name, target=act.target, trntype=act.trntype, gaintype=act.gaintype,
                          biastype=act.biastype, gainprm=act.gainprm, biasprm=act.biasprm,
                          ctrlrange=act.ctrlrange, ctrllimited=True, forcerange=act.forcerange,
                          forcelimited=True)


def build_spec(num_boxes: int = NUM_BOX_SLOTS, num_capsules: int = NUM_CAPSULE_SLOTS,
               max_contact_points: int = MAX_CONTACT_POINTS, robot_table: str = "plane") -> mujoco.MjSpec:
    """The whole scene as an MjSpec (arm, hand, table, object template with the given slot counts, at most
    `max_contact_points` contacts per step in MJX; 0: all; the robot colliding with the table-top plane or the
    table's box: ROBOT_TABLES)."""
    spec = _new_spec("pregrasp_scene")
    if max_contact_points < 0:
        raise ValueError(f"max_contact_points must be 0 (no cap) or positive, got {max_contact_points}")
    if max_contact_points:
        spec.add_numeric(name="max_contact_points", data=[max_contact_points])
    flange = _add_arm(spec)
    _add_hand(spec, flange)
    _add_table_and_object(spec, num_boxes, num_capsules, robot_table)
    _add_actuators(spec)
    return spec


def _new_spec(name: str) -> mujoco.MjSpec:
    """An empty spec with the scene's physics options, light and camera."""
    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.compiler.degree = False
    spec.option.timestep = CTRL_DT / N_SUBSTEPS
    spec.option.integrator = INTEGRATOR
    spec.option.iterations = SOLVER_ITERATIONS
    spec.option.ls_iterations = SOLVER_LS_ITERATIONS
    spec.option.cone = CONE
    spec.stat.extent = 1.5
    spec.stat.center = [0, 0, 0.4]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    spec.worldbody.add_light(name="sun", pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                             diffuse=[0.8, 0.8, 0.8], ambient=[0.3, 0.3, 0.3])
    spec.worldbody.add_camera(name="front", pos=[1.4, -1.2, 1.1], xyaxes=[0.65, 0.76, 0, -0.35, 0.3, 0.89])
    return spec


# The start pose (clear of the object, as the authors' code): palm 22 cm above the table top, facing
# down, fingers pointing away from the arm (+x), the hand open.
HOME_PALM_POS = (-0.12, 0.0, TABLE_TOP_Z + 0.22)
HOME_PALM_MAT = ((0, 0, 1), (1, 0, 0), (0, 1, 0))  # palm z (fingers) -> +x, palm y (back of hand) -> +z
_HOME_SEED = (np.pi, -2.0, 2.0, -1.5, -1.5, 0.0)  # elbow up


def solve_arm_ik(model: mujoco.MjModel, pos, mat, seed=_HOME_SEED, site: str = "palm",
                 iterations: int = 200) -> np.ndarray:
    """Arm joints that put `site` at (pos, mat), by damped least squares on MuJoCo's Jacobian (CPU)."""
    data = mujoco.MjData(model)
    sid = model.site(site).id
    target_quat = np.zeros(4)
    mujoco.mju_mat2Quat(target_quat, np.asarray(mat, float).ravel())
    q = np.asarray(seed, float).copy()
    for _ in range(iterations):
        data.qpos[:6] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, jacr, sid)
        rot = data.site_xmat[sid].reshape(3, 3)
        quat, err_rot = np.zeros(4), np.zeros(3)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        mujoco.mju_subQuat(err_rot, target_quat, quat)
        err = np.concatenate([np.asarray(pos) - data.site_xpos[sid], rot @ err_rot])
        jac = np.concatenate([jacp[:, :6], jacr[:, :6]])
        q = q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-3 * np.eye(6), err)
    if np.linalg.norm(err) > 1e-6:
        raise RuntimeError(f"arm IK did not converge (error {np.linalg.norm(err):.2e}); pick another target")
    return (q + np.pi) % (2 * np.pi) - np.pi


def build_model(num_boxes: int = NUM_BOX_SLOTS, num_capsules: int = NUM_CAPSULE_SLOTS,
                max_contact_points: int = MAX_CONTACT_POINTS, robot_table: str = "plane") -> mujoco.MjModel:
    """The compiled scene, with a keyframe "home": the arm at the start pose, the hand open, the object
    resting at the table centre."""
    spec = build_spec(num_boxes, num_capsules, max_contact_points, robot_table)
    with _without_prefix_notice():
        model = spec.compile()
    qpos = model.qpos0.copy()
    qpos[:6] = solve_arm_ik(model, HOME_PALM_POS, HOME_PALM_MAT)
    spec.add_key(name="home", qpos=qpos, ctrl=np.concatenate([qpos[:6], np.zeros(model.nu - 6)]))
    with _without_prefix_notice():
        return spec.compile()


def build_grasp_model(obj) -> mujoco.MjModel:
    """A CPU model for grasp synthesis and validation: the ShadowHand alone, its forearm fixed with the
    palm frame at the world origin (wrist joints at zero), and `obj` (assets.objects.ObjectGeometry) as a
    free body made of exactly its primitives. Collision bits, friction, solver and time step are the
    scene's, so a grasp that holds here is judged on the env's contact model. Gravity is the caller's
    to set (model.opt.gravity)."""
    spec = _new_spec("grasp_" + obj.name)
    spec.worldbody.add_camera(name="palm_view", pos=[0.0, -0.45, 0.1], xyaxes=[1, 0, 0, 0, 0, 1])
    mount = spec.worldbody.add_site(name="hand_mount", pos=[0, 0, 0])
    _add_hand(spec, mount)
    _add_object(spec.worldbody, [0, 0, 0], 0, 0, parts=obj.parts, mass=obj.mass, inertia=obj.inertia,
                iquat=obj.iquat)
    with _without_prefix_notice():
        model = spec.compile()
    # move the forearm so that the palm frame (wrist joints at zero) is the world frame
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    palm = model.site("palm").id
    rot = data.site_xmat[palm].reshape(3, 3)
    forearm = model.body(HAND_PREFIX + "forearm").id
    root = model.body_rootid[forearm]
    inv_pos, inv_quat, quat = np.zeros(3), np.zeros(4), np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.ravel())
    mujoco.mju_negPose(inv_pos, inv_quat, data.site_xpos[palm], quat)
    # the root body's current world pose is (body_pos, body_quat); compose the palm's inverse onto it
    new_pos, new_quat = np.zeros(3), np.zeros(4)
    mujoco.mju_mulPose(new_pos, new_quat, inv_pos, inv_quat, model.body_pos[root], model.body_quat[root])
    model.body_pos[root], model.body_quat[root] = new_pos, new_quat
    return model
