"""PyBullet model of a batch of robots in one BulletClient: servos, springs, external wrench.

Each `RobotGroup` owns several robots (each on its own floor patch, far
apart: a height field, or a tilted box and, for each foot, a plate tangent
to the rough floor under it; `SimConfig.floor`) in a client it is given; an
env spreads its robots over several groups (docs/model.md: 8 to 32 robots per
client is fastest). One control
step is `SimConfig.substeps` separate `stepSimulation` calls of
`physics_dt_s`; before each, servo and spring forces are computed in numpy
over all robots and applied with TORQUE_CONTROL (the default motors are off),
and the external wrench is re-applied (PyBullet clears it after each call).

Leg model: the hip is a PyBullet revolute joint driven by the hip servo law.
The knee servo's rotor is integrated here in numpy; it drives a massless
carriage (retraction = knee angle x moment arm) against the parallel spring,
and the carriage pulls the foot (a PyBullet prismatic joint) through the
series spring. Series springs whose foot mode the step cannot resolve get a
damper (see `series_damping_ns_per_m`). The foot slider's travel ends on
Bullet joint limits, which we keep engaged under load (`_hold_foot_stops`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from operator import itemgetter
from typing import ClassVar

import numpy as np

from ..robot.design import GRAVITY_M_PER_S2, Design, check_range
from ..robot.urdf import design_to_urdf
from . import laws
from .bullet import pb
from .floors import FLOOR_MODELS
from .load_frame import LoadFrame

N_JOINTS = 8
HIP, FOOT = np.arange(0, 8, 2), np.arange(1, 8, 2)
_JOINT_LIST = list(range(N_JOINTS))
"""PyBullet joint indices of the hips and foot sliders (URDF order FL, FR, RL, RR)."""
HIP_COLS, FOOT_COLS = slice(0, None, 2), slice(1, None, 2)
"""The HIP and FOOT columns of an [n, 8] array as slices: a view, not a fancy-index copy (for the hot loop)."""
_FIRST, _SECOND = itemgetter(0), itemgetter(1)
TOUCH_M = 5e-4
"""A contact point closer than this is touching (`body_contacts`); farther ones are speculative."""


@dataclass(frozen=True)
class SimConfig:
    """Numerical settings of the physics model."""

    physics_dt_s: float = 0.002
    """PyBullet step."""
    substeps: int = 5
    """stepSimulation calls per 10 ms control step."""
    solver_iterations: int = 10
    """Bullet constraint solver iterations (contacts, limits)."""
    robot_spacing_m: float = 6.0
    """Distance between robots' floor patches in one client."""
    floor_size_m: float = 4.0
    """Side of each robot's square floor patch."""
    floor_cell_m: float = 0.1
    """Height-field resolution (and wavelength of the roughness)."""
    resolved_omega_dt: float = 0.5
    """A foot mode with omega x dt above this is deemed unresolved and damped."""
    unresolved_damping_ratio: float = 0.2
    """Damping ratio given to unresolved series-spring foot modes."""
    friction_speed_rad_per_s: float = 0.5
    """Coulomb friction is linear below this speed (explicit-step stability)."""
    stop_snap_m: float = 5e-5
    """A foot slider this close inside one of its stops is put on it (see `RobotGroup._hold_foot_stops`)."""
    floor: str = "box"
    """Floor model: "box" (a tilted box for the body and legs, and one plate per foot tangent to the rough floor
    under it) or "height_field" (tilt and roughness in Bullet's triangles; what the shipped policy trained on,
    where fast feet sink up to 5 mm and, on rough floors, can fall through). See `for_floor`."""
    contact_breaking_threshold: float = 0.6
    """Bullet's `contactBreakingThreshold` factor (x a shape's size: 6 mm ahead of the 6 mm foot at 0.6; the
    height field's 0.02, PyBullet's default, is 0.2 mm). It is one global of the Bullet library, shared by every
    client in the process, read when a contact pair first meets: keep one floor kind per process."""
    contact_erp: float = 0.8
    """Fraction of a contact's penetration the solver removes per step (`contactERP`; PyBullet's default, and
    the height field's, is 0.08)."""
    plate_recentre_m: float = 0.002
    """Box floors: a foot plate is moved under its foot once the foot is this far (sideways) from where the
    plate was put; the plate is the plane of the floor's triangle there, so this bounds the error at creases."""
    plate_reach_m: float = 0.02
    """Box floors: plates follow only feet whose centre is within this (plus the foot radius) of the floor."""

    FLOOR_CONTACTS: ClassVar[dict[str, dict[str, float]]] = {name: m.CONTACTS for name, m in FLOOR_MODELS.items()}
    """The contact settings each floor model (`legrepurpose.sim.floors`) is built and tested with (`for_floor`)."""

    @classmethod
    def for_floor(cls, floor: str, **overrides) -> SimConfig:
        """The config of a floor model with its contact settings (`FLOOR_CONTACTS`), plus `overrides`.

        "box": convex floors with speculative contacts, where no foot sinks 2 mm
        under 100 Hz random targets, rough or not (the default). "height_field":
        Bullet's triangles with PyBullet's contact defaults, what the shipped
        policy trained on, where fast feet sink up to 5 mm and, on rough floors,
        can fall through (a foot under a triangle meets nothing from below).

        On a height field a foot more than about 0.2 mm above the floor has no
        contact, so a foot arriving at 1-3 m/s sinks up to speed x dt (4.5 mm)
        in one 2 ms step. A larger breaking threshold cannot fix it there: Bullet's
        sphere-triangle test also reports the neighbouring triangle's edge (a
        tilted normal), and the contact cache merges points that lie within the
        threshold of each other, so from about 0.5 on the real contact is replaced
        and feet sink or fall through (a triangle mesh with internal-edge info
        does the same). A compound of convex cells does not help either: Bullet
        tests a compound's child only once the foot's bounding box touches the
        child's, so there is no contact ahead of the foot (measured: 1.3-3.8 mm).
        A sphere on a box gives one exact point, found up to the breaking
        threshold ahead of the foot. So each robot gets a tilted box (what the
        body and legs meet; at the rough floor's mean height) and each foot a
        plate, a small box whose top is the plane of the floor's triangle under
        the foot, moved with the foot (`floors.BoxFloor`). With the
        threshold at 0.6 (6 mm ahead of the foot) and a contact ERP of 0.8 (at
        PyBullet's 0.08 a loaded foot keeps sinking for several steps) the deepest
        foot is under 1.5 mm over 10 s, on 1 cm roughness too
        (`tests/test_physics.py`, `PENETRATION_AT_2MS_M`).
        """
        # An unknown floor gets no contact settings here and is refused by __post_init__.
        return cls(**{"floor": floor, **cls.FLOOR_CONTACTS.get(floor, {}), **overrides})

    @classmethod
    def from_dict(cls, d: dict | None) -> SimConfig:
        """A config from its `asdict` form; one written before floors had a choice (no 'floor', or no sim
        section at all) is the height field with PyBullet's contacts, the only floor model then."""
        d = dict(d or {})
        if "floor" not in d:
            d = {"floor": "height_field", **cls.FLOOR_CONTACTS["height_field"], **d}
        return cls(**d)

    def __post_init__(self):
        """Refuse values outside what the model is built and tested for, naming the field and the range."""
        ranges = {
            "physics_dt_s": (1e-4, 0.01), "substeps": (1, 100), "solver_iterations": (1, 1000),
            "floor_size_m": (0.5, 100.0), "robot_spacing_m": (self.floor_size_m, 1000.0),
            "floor_cell_m": (0.005, self.floor_size_m / 2), "resolved_omega_dt": (0.0, 2.0),
            "unresolved_damping_ratio": (0.0, 2.0), "friction_speed_rad_per_s": (1e-3, 100.0),
            "stop_snap_m": (0.0, 1e-3), "contact_breaking_threshold": (1e-3, 0.6), "contact_erp": (0.0, 1.0),
            "plate_recentre_m": (1e-4, 0.01), "plate_reach_m": (0.0, 0.1),
        }
        for name, (low, high) in ranges.items():
            check_range("sim config", name, getattr(self, name), low, high, error=ValueError)
        if self.floor not in self.FLOOR_CONTACTS:
            raise ValueError(f"sim config: field 'floor' is {self.floor!r}; allowed: {', '.join(self.FLOOR_CONTACTS)}")
        if int(self.substeps) != self.substeps or int(self.solver_iterations) != self.solver_iterations:
            raise ValueError("sim config: fields 'substeps' and 'solver_iterations' must be whole numbers")

    @property
    def control_dt_s(self) -> float:
        """Duration of one control step."""
        return self.physics_dt_s * self.substeps


def series_damping_ns_per_m(k_n_per_m: float, foot_mass_kg: float, cfg: SimConfig) -> float:
    """Damper (N s/m) beside a series spring, zero where the 2 ms step resolves its foot mode.

    The foot carriage on the stiffest series springs (d_h 1800 N/m, d_k 4050 N/m)
    vibrates at 420-640 rad/s, omega dt = 0.85-1.3 at 2 ms: near the explicit
    limit and coupled to contacts it rings. Such modes get a damper of ratio
    `unresolved_damping_ratio` (the laminate flexure is lossy too); statics (F/k)
    are unchanged.
    """
    omega = np.sqrt(k_n_per_m / foot_mass_kg)
    if omega * cfg.physics_dt_s <= cfg.resolved_omega_dt:
        return 0.0
    return 2.0 * cfg.unresolved_damping_ratio * np.sqrt(k_n_per_m * foot_mass_kg)


class ServoParams:
    """Per-robot, per-joint servo parameters [n, 8] (randomisable)."""

    FIELDS = ("gain", "limit", "damping", "friction", "rotor_inertia")

    def __init__(self, n: int, servo):
        self.gain = np.full((n, N_JOINTS), servo.gain_nm_per_rad)
        self.limit = np.full((n, N_JOINTS), servo.torque_limit_nm)
        self.damping = np.full((n, N_JOINTS), servo.damping_nms_per_rad)
        self.friction = np.full((n, N_JOINTS), servo.friction_nm)
        self.rotor_inertia = np.full((n, N_JOINTS), servo.rotor_inertia_kgm2)
        self.nominal = {f: getattr(self, f)[0, 0] for f in self.FIELDS}

    def set_scales(self, ids, scales: np.ndarray) -> None:
        """Set robots `ids` to nominal x scales; scales [len(ids), 5, 8] in FIELDS order."""
        for k, f in enumerate(self.FIELDS):
            getattr(self, f)[ids] = self.nominal[f] * scales[:, k]


class RobotGroup:
    """Several robots in one BulletClient, stepped together with vectorised servo and spring laws."""

    def __init__(self, client, designs: list[Design], cfg: SimConfig = SimConfig(), visuals: bool = False):
        self.c, self.designs, self.cfg, self.visuals = client, list(designs), cfg, visuals
        # Hot loops call pybullet directly with the client id: BulletClient's attribute lookup costs 2 us a call.
        self.cid = client._client
        n = self.n = len(self.designs)
        self.c.setGravity(0, 0, -GRAVITY_M_PER_S2)
        self.c.setPhysicsEngineParameter(
            fixedTimeStep=cfg.physics_dt_s, numSubSteps=0, numSolverIterations=cfg.solver_iterations,
            deterministicOverlappingPairs=1, contactBreakingThreshold=cfg.contact_breaking_threshold,
            contactERP=cfg.contact_erp,
        )
        side = int(np.ceil(np.sqrt(n)))
        self.origins = np.array([[(i % side) * cfg.robot_spacing_m, (i // side) * cfg.robot_spacing_m, 0.0]
                                 for i in range(n)])
        self.floor = FLOOR_MODELS[cfg.floor](client, cfg, self.origins)
        """Each robot's floor patch (`legrepurpose.sim.floors`): its terrain, geometry and bodies."""
        self.terrain = self.floor.terrain
        self._urdf_cache: dict[str, str] = {}
        self.bodies = [self._load(i, d, o) for i, (d, o) in enumerate(zip(self.designs, self.origins))]
        self._init_leg_arrays()
        self.servo = ServoParams(n, self.designs[0].body.servo)
        self.floor.build()
        self.q_des = np.zeros((n, N_JOINTS))
        self.wrench_force = np.zeros((n, 3))
        self.wrench_moment = np.zeros((n, 3))
        self.load_frame = LoadFrame(n)
        """Each robot's frame of the external load (`legrepurpose.sim.load_frame`): held while it is tipped."""
        self.knee = np.zeros((n, 4))
        self.knee_speed = np.zeros((n, 4))
        self._read_state()
        self.torque = np.zeros((n, N_JOINTS))
        self.power_sum = np.zeros((n, N_JOINTS))
        self.physics_time_s = 0.0
        """Wall time spent inside stepSimulation (benchmarks: the physics share of a step)."""

    # ----- construction -------------------------------------------------------------------------
    def _load(self, i: int, design: Design, origin) -> int:
        import os
        import tempfile

        if design.name not in self._urdf_cache:
            fd, path = tempfile.mkstemp(suffix=".urdf")
            with os.fdopen(fd, "w") as f:
                f.write(design_to_urdf(design, visuals=self.visuals))
            self._urdf_cache[design.name] = path
        body = self.c.loadURDF(self._urdf_cache[design.name], basePosition=list(origin + [0, 0, 0.3]),
                               flags=pb.URDF_USE_INERTIA_FROM_FILE)
        # PyBullet enables velocity motors by default: they would lock every joint.
        self.c.setJointMotorControlArray(body, list(range(N_JOINTS)), pb.VELOCITY_CONTROL, forces=[0.0] * N_JOINTS)
        self.c.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0)
        self.floor.attach(i, body, design)
        for j in range(N_JOINTS):
            # The default 100 rad/s clamp silently damps stiff springs.
            self.c.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                                  maxJointVelocity=1000.0)
        return body

    def _init_leg_arrays(self) -> None:
        legs = [d.legs for d in self.designs]
        self.moment_arm = np.array([[lg.moment_arm_m for lg in ls] for ls in legs])
        self.input_range = np.array([[lg.input_range_rad for lg in ls] for ls in legs])
        self.travel = np.array([[lg.travel_m for lg in ls] for ls in legs])
        self.k_series = np.array([[lg.series_stiffness_n_per_m for lg in ls] for ls in legs])
        self.k_parallel_rot = np.array([[lg.parallel_stiffness_nm_per_rad for lg in ls] for ls in legs])
        self.c_series = np.array([[series_damping_ns_per_m(lg.series_stiffness_n_per_m, lg.foot_mass_kg, self.cfg)
                                   for lg in ls] for ls in legs])
        self.mass = np.array([d.total_mass_kg for d in self.designs])
        # Foot kinematics (`feet_world`): hip joint origins in the body frame (the body's COM is its origin) and the
        # slider's zero, the full leg length below the hip.
        self._hip_origin = np.array([[[sx * d.body.hip_x_m, sy * d.body.hip_y_m, d.body.hip_z_m]
                                      for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1))] for d in self.designs])
        self._leg_length = np.array([[lg.total_length_m for lg in ls] for ls in legs])
        self.lower = np.array([[lim[0] for lim in d.joint_limits_rad()] for d in self.designs])
        self.upper = np.array([[lim[1] for lim in d.joint_limits_rad()] for d in self.designs])
        self.nominal = np.array([d.nominal_joint_angles_rad() for d in self.designs])
        # The foot sliders' stops exactly as Bullet holds them (parsed from the URDF text), as [n, 8] bands for
        # `_hold_foot_stops`; the hips' bands are (-inf, inf), so that it never moves a hip.
        stops = np.array([[self.c.getJointInfo(b, int(j))[8:10] for j in FOOT] for b in self.bodies])
        self._stop_low = np.full((len(self.bodies), N_JOINTS), -np.inf)
        self._stop_high = np.full((len(self.bodies), N_JOINTS), np.inf)
        self._stop_low[:, FOOT_COLS], self._stop_high[:, FOOT_COLS] = stops[..., 0], stops[..., 1]

    @property
    def foot_stops(self) -> np.ndarray:
        """[n, 4, 2] (extended, retracted) stop of each foot slider (m), as Bullet holds them."""
        return np.stack([self._stop_low[:, FOOT_COLS], self._stop_high[:, FOOT_COLS]], -1)

    def set_design(self, i: int, design: Design) -> None:
        """Swap robot i to another design (reloads its body; a no-op when unchanged)."""
        if self.designs[i].name == design.name:
            return
        self.c.removeBody(self.bodies[i])
        self.designs[i] = design
        self.bodies[i] = self._load(i, design, self.origins[i])
        self._init_leg_arrays()

    # ----- state --------------------------------------------------------------------------------
    def _read_state(self) -> None:
        """Read base pose/velocity and joint states of all robots into [n, ...] arrays."""
        self._read_joints_and_poses()
        self._pose_arrays()

    def _read_joints_and_poses(self) -> None:
        """Joint states into `joint_pos`/`joint_vel` [n, 8]; base poses kept as PyBullet's tuples (`_poses`).

        The per-substep read: the poses are only needed as numpy at the end of a
        control step (`_pose_arrays`), while `step` passes the positions back to
        PyBullet as they are.
        """
        cid, joints, get_states = self.cid, _JOINT_LIST, pb.getJointStates
        pos, vel = [], []
        add_pos, add_vel = pos.extend, vel.extend
        for b in self.bodies:
            # Plain floats into two flat lists (C-level maps), each converted once: per-robot numpy work, or a
            # Python loop over the joints, costs more than the call. Two contiguous arrays, not views of one.
            states = get_states(b, joints, physicsClientId=cid)
            add_pos(map(_FIRST, states))
            add_vel(map(_SECOND, states))
        self.joint_pos = np.array(pos).reshape(self.n, N_JOINTS)
        self.joint_vel = np.array(vel).reshape(self.n, N_JOINTS)
        get_pose = pb.getBasePositionAndOrientation
        self._poses = [get_pose(b, physicsClientId=cid) for b in self.bodies]

    def _pose_arrays(self) -> None:
        self.base_pos = np.array([p for p, _ in self._poses])
        self.base_quat = np.array([q for _, q in self._poses])

    def _read_velocities(self) -> None:
        vel, ang = np.empty((self.n, 3)), np.empty((self.n, 3))
        for i, b in enumerate(self.bodies):
            vel[i], ang[i] = pb.getBaseVelocity(b, physicsClientId=self.cid)
        self.base_vel, self.base_ang_vel = vel, ang

    @property
    def servo_angles(self) -> np.ndarray:
        """[n, 8] servo joint angles in protocol order: hips from PyBullet, knees from the rotor."""
        q = np.empty((self.n, N_JOINTS))
        q[:, HIP_COLS], q[:, FOOT_COLS] = self.joint_pos[:, HIP_COLS], self.knee
        return q

    @property
    def servo_speeds(self) -> np.ndarray:
        """[n, 8] servo joint speeds in protocol order."""
        dq = np.empty((self.n, N_JOINTS))
        dq[:, HIP_COLS], dq[:, FOOT_COLS] = self.joint_vel[:, HIP_COLS], self.knee_speed
        return dq

    def kinematics(self) -> dict[str, np.ndarray]:
        """True body kinematics for rewards and metrics (not what sensors see).

        rot [n, 3, 3] body-to-world; yaw [n] the load frame's heading (the
        body's while upright, held while tipped: `load_frame`); v_heading [n, 3]
        body velocity in that heading frame (x along the floor in the heading
        direction, z up);
        wz [n] yaw rate; gyro [n, 3] body-frame angular velocity; gravity [n, 3]
        unit gravity direction in the body frame.
        """
        rot = laws.quat_to_matrix(self.base_quat)
        yaw = self.load_frame.heading(rot)
        v_heading = np.einsum("nji,nj->ni", laws.yaw_rotation(yaw), self.base_vel)
        return {
            "rot": rot,
            "yaw": yaw,
            "v_heading": v_heading,
            "wz": self.base_ang_vel[:, 2],
            "gyro": np.einsum("nji,nj->ni", rot, self.base_ang_vel),
            "gravity": -rot[:, 2, :],
        }

    def feet_world(self) -> np.ndarray:
        """[n, 4, 3] foot centres (world) from the state last read (after each substep): forward kinematics in
        numpy, at a fraction of `getLinkStates`' cost; equal to PyBullet's link frames (which it hands over as
        float32) to their precision (test)."""
        pose = np.array([(*p, *q) for p, q in self._poses])
        hip, slide = self.joint_pos[:, HIP_COLS], self.joint_pos[:, FOOT_COLS]
        # The hip turns about -y; the slider runs along the thigh's z from the full leg length below the hip.
        z = slide - self._leg_length
        vx = self._hip_origin[..., 0] - np.sin(hip) * z
        vy = self._hip_origin[..., 1]
        vz = self._hip_origin[..., 2] + np.cos(hip) * z
        # Rotate by the base quaternion (x, y, z, w): v + w t + q x t with t = 2 q x v (few numpy calls: every substep).
        qx, qy, qz, qw = (pose[:, j:j + 1] for j in range(3, 7))
        tx, ty, tz = 2 * (qy * vz - qz * vy), 2 * (qz * vx - qx * vz), 2 * (qx * vy - qy * vx)
        out = np.empty((self.n, 4, 3))
        out[..., 0] = pose[:, 0:1] + vx + qw * tx + qy * tz - qz * ty
        out[..., 1] = pose[:, 1:2] + vy + qw * ty + qz * tx - qx * tz
        out[..., 2] = pose[:, 2:3] + vz + qw * tz + qx * ty - qy * tx
        return out

    # ----- commands -----------------------------------------------------------------------------
    def set_targets(self, q_des: np.ndarray) -> None:
        """Desired servo angles [n, 8] (rad, protocol order); clipped to the joint limits like the firmware."""
        self.q_des = np.clip(q_des, self.lower, self.upper)

    def set_wrench(self, force_world: np.ndarray, moment_world: np.ndarray) -> None:
        """External force [n, 3] (N) and moment about the COM [n, 3] (N m), world frame, held until changed."""
        self.wrench_force = np.asarray(force_world, float)
        self.wrench_moment = np.asarray(moment_world, float)

    def load_wrench(self, force_application, ids=None):
        """World force [k, 3] (N), moment about the body centre [k, 3] (N m) and application point relative to
        the body centre [k, 3] (m) of loads [k, 4] (px, pz, fx, fz, load frame) on robots `ids` (default all),
        at their present pose (`legrepurpose.sim.load_frame`)."""
        ids = slice(None) if ids is None else np.atleast_1d(ids)
        return self.load_frame.wrench(force_application, laws.quat_to_matrix(self.base_quat[ids]), ids)

    # ----- stepping -----------------------------------------------------------------------------
    def _substep_forces(self) -> np.ndarray:
        """Servo and spring laws for one substep; advances the knee rotor. Returns PyBullet joint efforts [n, 8]."""
        s, dt = self.servo, self.cfg.physics_dt_s
        q, dq = self.servo_angles, self.servo_speeds
        tau = laws.servo_torque(self.q_des, q, dq, s.gain, s.limit, s.damping, s.friction,
                                self.cfg.friction_speed_rad_per_s)
        s_f, v_f = self.joint_pos[:, FOOT_COLS], self.joint_vel[:, FOOT_COLS]
        r = self.moment_arm
        f_series = laws.series_spring_force(s_f, r * self.knee, v_f, r * self.knee_speed,
                                            self.k_series, self.c_series)
        tau_knee = tau[:, FOOT_COLS] + laws.parallel_spring_torque(self.knee, self.k_parallel_rot) - r * f_series
        self.knee, self.knee_speed = laws.step_knee_rotor(self.knee, self.knee_speed, tau_knee,
                                                          s.rotor_inertia[:, FOOT_COLS], dt, self.input_range)
        efforts = tau.copy()
        efforts[:, FOOT_COLS] = f_series
        self.torque = tau
        self.power_sum += laws.positive_power(tau, dq)
        return efforts

    def step(self) -> None:
        """Advance one control step (substeps x physics_dt_s); accumulates positive power."""
        cid, bodies = self.cid, self.bodies
        self.power_sum[:] = 0.0
        joints, torque_mode, world = _JOINT_LIST, pb.TORQUE_CONTROL, pb.WORLD_FRAME
        set_efforts, push, twist, step = (pb.setJointMotorControlArray, pb.applyExternalForce,
                                          pb.applyExternalTorque, pb.stepSimulation)
        force, moment = self.wrench_force.tolist(), self.wrench_moment.tolist()
        clock, floor_substep, feet_world = time.perf_counter, self.floor.before_substep, self.feet_world
        for _ in range(self.cfg.substeps):
            efforts = self._substep_forces().tolist()
            # The force acts at the centre of mass: the base position PyBullet returned after the last substep.
            for b, e, f, m, (pos, _) in zip(bodies, efforts, force, moment, self._poses):
                set_efforts(b, joints, torque_mode, forces=e, physicsClientId=cid)
                push(b, -1, f, pos, world, physicsClientId=cid)
                twist(b, -1, m, world, physicsClientId=cid)
            floor_substep(feet_world)
            t0 = clock()
            step(physicsClientId=cid)
            self.physics_time_s += clock() - t0
            self._read_joints_and_poses()
            self._hold_foot_stops()
        self._pose_arrays()
        self.load_frame.update(laws.quat_to_matrix(self.base_quat))
        self.power_sum /= self.cfg.substeps
        self._read_velocities()

    def _hold_foot_stops(self) -> None:
        """Put foot sliders that sit a hair inside a stop exactly on it, so that Bullet keeps holding them there.

        Bullet's multibody joint limit makes a constraint row only while the joint
        is at or past its limit (btMultiBodyJointLimitConstraint::createConstraintRows,
        `if (penetration > 0) continue;`). A foot pressed onto its stop is pushed
        back by the limit's error correction, which converges onto the stop from
        outside; once rounding puts it a hair inside, the next step has no row and
        the whole excess load throws the foot past the stop by excess x dt^2 / m
        (2 mm at 5 N on 10 g). Moving such a foot by at most `stop_snap_m` onto
        the stop (its velocity kept) keeps the row, hence the stop, in place.
        """
        # Every substep, so in few numpy calls on all 8 joints (the hips' bands are never near).
        # gap = distance inside the nearer stop; near <=> 0 < gap < eps <=> |gap - eps/2| < eps/2.
        jp, half = self.joint_pos, 0.5 * self.cfg.stop_snap_m
        gap = np.minimum(jp - self._stop_low, self._stop_high - jp)
        gap -= half
        near = np.abs(gap, out=gap) < half
        if not np.count_nonzero(near):  # a third of .any()'s cost on small arrays
            return
        for i, j in zip(*np.nonzero(near)):
            high = self._stop_high[i, j]
            target = float(high if high - jp[i, j] < 2 * half else self._stop_low[i, j])
            pb.resetJointState(self.bodies[i], int(j), target, float(self.joint_vel[i, j]), physicsClientId=self.cid)
            jp[i, j] = target

    @property
    def mean_positive_power(self) -> np.ndarray:
        """[n, 8] positive mechanical power of each servo averaged over the last control step (W)."""
        return self.power_sum

    # ----- resets -------------------------------------------------------------------------------
    def standing_pose(self, i: int) -> tuple[float, float, np.ndarray]:
        """Pitch (rad), body-centre height above the feet (m) and body-frame foot points [4, 3] at the nominal pose.

        Hips at 0 keep the legs perpendicular to the body, so unequal front and
        rear lengths pitch the body until all four feet are level:
        tan(pitch) = (L_rear - L_front) / (2 hip_x).
        """
        d = self.designs[i]
        length = np.array([lg.total_length_m for lg in d.legs]) - self.moment_arm[i] * self.nominal[i, FOOT]
        hx, hy = d.body.hip_x_m, d.body.hip_y_m
        pitch = np.arctan2(0.5 * (length[2] + length[3] - length[0] - length[1]), 2 * hx)
        feet = np.array([[hx, hy, -length[0]], [hx, -hy, -length[1]], [-hx, hy, -length[2]], [-hx, -hy, -length[3]]])
        height = d.body.foot_radius_m + hx * np.sin(pitch) + length[0] * np.cos(pitch)
        return float(pitch), float(height), feet

    def reset(self, ids, yaw=None, clearance_m: float = 0.002) -> None:
        """Place robots `ids` at rest in the nominal standing pose, lowest foot `clearance_m` above the floor.

        (The study dropped the body from the longer leg's full length; from there
        designs 1 and 8 tip over before any action, so we start from standing.)
        """
        ids = np.atleast_1d(ids)
        yaw = np.zeros(len(ids)) if yaw is None else np.asarray(yaw, float)
        for k, i in enumerate(ids):
            b = self.bodies[i]
            pitch, height, feet = self.standing_pose(i)
            quat = pb.getQuaternionFromEuler([0.0, pitch, float(yaw[k])])
            rot = laws.quat_to_matrix(np.array([quat]))[0]
            feet_w = feet @ rot.T + self.origins[i]
            # Foot bottoms with the body centre `height` above the origin; lift the lowest one clear of the floor.
            bottoms = feet_w[:, 2] + height - self.designs[i].body.foot_radius_m
            lift = max(float(np.max(self.floor.height(i, feet_w[:, :2]) - bottoms)), 0.0)
            pos = self.origins[i] + [0.0, 0.0, height + lift + clearance_m]
            self.c.resetBasePositionAndOrientation(b, pos.tolist(), quat)
            self.c.resetBaseVelocity(b, [0, 0, 0], [0, 0, 0])
            self.knee[i], self.knee_speed[i] = self.nominal[i, FOOT], 0.0
            for leg in range(4):
                self.c.resetJointState(b, int(HIP[leg]), 0.0, 0.0)
                self.c.resetJointState(b, int(FOOT[leg]), float(self.moment_arm[i, leg] * self.knee[i, leg]), 0.0)
        self.q_des[ids] = self.nominal[ids]
        self._read_state()
        self._read_velocities()
        self.load_frame.reset(ids, laws.quat_to_matrix(self.base_quat[ids]))
        self.floor.after_reset(ids, self.feet_world)

    def body_contacts(self) -> np.ndarray:
        """[n] number of contact points that are not foot-floor (the body touching anything).

        Only points closer than `TOUCH_M` count: with speculative contacts (box
        floors) Bullet also reports points up to the breaking threshold away.
        """
        get, touch = self.c.getContactPoints, TOUCH_M
        return np.array([sum(p[8] < touch for p in get(bodyA=b, linkIndexA=-1)) for b in self.bodies], float)

    def foot_penetration_m(self) -> np.ndarray:
        """[n] deepest foot-floor penetration (m, >= 0), from Bullet's contacts (plates included on box floors)."""
        out = np.zeros(self.n)
        for i in range(self.n):
            depths = [-p[8] for p in self.floor.foot_contacts(i)]
            if depths:
                out[i] = max(0.0, max(depths))
        return out
