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

Leg model (docs/model.md, "The leg"): the hip is a PyBullet revolute joint
driven by the hip servo law, its Coulomb friction a PyBullet velocity motor
(target 0, force = friction: exact stiction in the solver). The knee servo's
rotor is integrated here in numpy, with exact stiction
(`laws.step_knee_rotor`); it drives the leg's four-bar linkage through the
torsional series flexure at the crank, against the parallel flexure's concave
torque curve. The linkage past the crank is rigid and massless: the foot (a
PyBullet prismatic joint along the leg axis) sits at s(crank angle), so the
crank angle follows from the foot's position and the flexure's torsion
reaches the foot as torsion / (ds/dtheta) (`laws.crank_series_spring`). The
curves are `legrepurpose.robot.linkage`'s polynomial fits (`LegCurves`).
Series springs whose foot mode the step cannot resolve get a damper (see
`series_damping_ns_per_m`). The foot slider's travel ends on Bullet joint
limits, which we keep engaged under load (`_hold_foot_stops`).
"""

from __future__ import annotations

import time
from itertools import chain
from operator import itemgetter

import numpy as np

from ..config import SimConfig
from ..robot.design import GRAVITY_M_PER_S2, Design, Leg
from ..robot.linkage import leg_curves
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
_FOOT_LINKS = frozenset(FOOT.tolist())
"""PyBullet link indices of the feet (each foot slider's child link has the slider's joint index)."""
TOUCH_M = 5e-4
"""A contact point closer than this is touching (`body_contacts`); farther ones are speculative."""


def series_stiffness_range_n_per_m(leg: Leg) -> tuple[float, float]:
    """(least, greatest) stiffness (N/m) of the leg's series flexure along the foot's travel: k / (ds/dtheta)^2
    over the input range (Table I's linear leg: k / moment arm^2 at both ends)."""
    curves = leg_curves(leg)
    jac = np.polyval(curves.jacobian, np.linspace(0.0, leg.input_range_rad, 101))
    k = curves.series_k_nm_per_rad / jac**2
    return float(k.min()), float(k.max())


def series_damping_ns_per_m(k_n_per_m: float, foot_mass_kg: float, cfg: SimConfig) -> float:
    """Damper (N s/m) beside a series flexure of stiffness k (N/m, at its stiffest) on its foot mass.

    Every flexure gets the laminate's `flexure_damping_ratio`. The foot carriage
    on the stiffest (d_h, d_k, and d_l near full extension) vibrates at 266-520
    rad/s, omega dt = 0.53-1.04 at 2 ms: near the explicit limit and coupled to
    contacts it rings. Such modes get `unresolved_damping_ratio` instead. Statics
    are unchanged.
    """
    omega = np.sqrt(k_n_per_m / foot_mass_kg)
    ratio = cfg.flexure_damping_ratio
    if omega * cfg.physics_dt_s > cfg.resolved_omega_dt:
        ratio = max(ratio, cfg.unresolved_damping_ratio)
    return 2.0 * ratio * np.sqrt(k_n_per_m * foot_mass_kg)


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
        self.backlash_rad = np.full((n, N_JOINTS), servo.backlash_rad)
        """Dead band of each servo's gear train (rad; 0 = rigid). Not in FIELDS: it is set, not scaled."""

    def set_scales(self, ids, scales: np.ndarray) -> None:
        """Set robots `ids` to nominal x scales; scales [len(ids), 5, 8] in FIELDS order. The hips' friction
        reaches PyBullet at the next `RobotGroup.reset` (`set_hip_friction`)."""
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
        self.set_hip_friction(np.arange(n))
        self.floor.build()
        self.q_des = np.zeros((n, N_JOINTS))
        self.wrench_force = np.zeros((n, 3))
        self.wrench_moment = np.zeros((n, 3))
        self.load_frame = LoadFrame(n)
        """Each robot's frame of the external load (`legrepurpose.sim.load_frame`): held while it is tipped."""
        self.knee = np.zeros((n, 4))
        self.knee_speed = np.zeros((n, 4))
        self.backlash_gap = np.zeros((n, N_JOINTS))
        """Servo output angle - joint angle (rad) in each dead band; 0 while every band is 0."""
        self._tau_parallel = np.zeros((n, 4))
        self._read_state()
        self.torque = np.zeros((n, N_JOINTS))
        self.power_sum = np.zeros((n, N_JOINTS))
        self.power_last = np.zeros((n, N_JOINTS))
        """[n, 8] positive power of each servo at the last substep (W)."""
        self.physics_time_s = 0.0
        """Wall time spent inside stepSimulation (benchmarks: the physics share of a step)."""

    # ----- construction -------------------------------------------------------------------------
    def _load(self, i: int, design: Design, origin) -> int:
        import os
        import tempfile

        if design.name not in self._urdf_cache:
            fd, path = tempfile.mkstemp(suffix=".urdf")
            with os.fdopen(fd, "w") as f:
                f.write(design_to_urdf(design, visuals=self.visuals, leg_collisions=self.cfg.leg_collisions))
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
        """Table I's linear series stiffness along the travel (N/m); the flexure's varies about it."""
        self.k_parallel_rot = np.array([[lg.parallel_stiffness_nm_per_rad for lg in ls] for ls in legs])
        """Table I's linear parallel stiffness (N m/rad); the flexure's torque is `_parallel_poly`'s curve."""
        # The flexure's stiffest point along the travel decides whether the step resolves the foot mode.
        self.c_series = np.array([[series_damping_ns_per_m(series_stiffness_range_n_per_m(lg)[1], lg.foot_mass_kg,
                                                           self.cfg) for lg in ls] for ls in legs])
        curves = [[leg_curves(lg) for lg in ls] for ls in legs]
        # Per-leg polynomial coefficients as [degree + 1, n, 4], for `laws.polyval_rows`.
        self._travel_poly, self._jacobian_poly, self._crank_poly, self._crank_jacobian_poly, self._parallel_poly = (
            np.moveaxis(np.array([[getattr(c, name) for c in cs] for cs in curves]), -1, 0)
            for name in ("travel", "jacobian", "crank_angle", "crank_jacobian", "parallel_torque"))
        self._hot_poly = np.stack((self._crank_poly, self._crank_jacobian_poly, self._parallel_poly), 1)
        """[degree + 1, 3, n, 4]: the substep's three curves (`_substep_forces`)."""
        self._hot_coeffs = tuple(self._hot_poly)
        """`_hot_poly` as a tuple of its [3, n, 4] coefficient arrays: Horner's loop then makes no views."""
        self._hot_x = np.empty(self._hot_poly.shape[1:])
        """[3, n, 4]: where `_substep_forces` puts the three curves' arguments."""
        self._q, self._dq = np.empty((self.n, N_JOINTS)), np.empty((self.n, N_JOINTS))
        """[n, 8]: where `_substep_forces` puts the servo angles and speeds (rad, rad/s)."""
        self.k_series_rot = np.array([[c.series_k_nm_per_rad for c in cs] for cs in curves])
        """Torsional stiffness of each series flexure at its crank (N m/rad)."""
        self.mass = np.array([d.total_mass_kg for d in self.designs])
        # Foot kinematics (`feet_world`): hip joint origins from the body link's centre of mass (PyBullet's base
        # position is that, not the URDF body frame) and the slider's zero, the full leg length below the hip.
        self.body_com = np.array([d.body.com_m for d in self.designs])
        """[n, 3] the body link's centre of mass in the body frame (from the body centre, the hips' plane)."""
        self._hip_origin = np.array([[[sx * d.body.hip_x_m, sy * d.body.hip_y_m, d.body.hip_z_m]
                                      for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1))] for d in self.designs])
        self._hip_origin -= self.body_com[:, None, :]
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
        self.set_hip_friction([i])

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
        """[n, 8] servo angles in protocol order: hips from PyBullet (plus the output's place in its dead band),
        knees from the rotor."""
        q = np.empty((self.n, N_JOINTS))
        q[:, HIP_COLS], q[:, FOOT_COLS] = self.joint_pos[:, HIP_COLS], self.knee
        if self._backlash:
            q[:, HIP_COLS] += self.backlash_gap[:, HIP_COLS]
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
        """[n, 4, 3] foot points (world; each foot's bottom, its link frame) from the state last read (after each
        substep): forward kinematics in numpy, at a fraction of `getLinkStates`' cost; equal to PyBullet's link
        frames (which it hands over as float32) to their precision (test)."""
        n = self.n
        # [n, 7] (position, quaternion) from PyBullet's tuples through one flat iterator: half np.array's cost.
        pose = np.fromiter(chain.from_iterable(chain.from_iterable(self._poses)), float, 7 * n).reshape(n, 7)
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
    def crank_angle(self) -> np.ndarray:
        """[n, 4] crank angle (rad) the foot sliders' positions imply through each leg's linkage."""
        return laws.polyval_rows(self._crank_poly, self.joint_pos[:, FOOT_COLS])

    def carriage_retraction_m(self, knee_rad: np.ndarray | None = None) -> np.ndarray:
        """[n, 4] where each foot sits with its series flexure relaxed, s(knee) (m), for knee_rad [n, 4] (default
        the knees' angles now): the exact inverse of `crank_angle`'s fit (Newton from the travel fit), so that
        a foot put there loads no flexure."""
        knee = self.knee if knee_rad is None else knee_rad
        s = laws.polyval_rows(self._travel_poly, knee)
        for _ in range(3):
            s = s - (laws.polyval_rows(self._crank_poly, s) - knee) * laws.polyval_rows(self._crank_jacobian_poly, s)
        return s

    def travel_jacobian_m_per_rad(self, angle_rad: np.ndarray) -> np.ndarray:
        """[n, 4] ds/dtheta (m/rad) of each leg's linkage at `angle_rad` [n, 4]."""
        return laws.polyval_rows(self._jacobian_poly, angle_rad)

    @property
    def _backlash(self) -> bool:
        """Whether any servo has a dead band (else the rigid path runs, unchanged)."""
        return bool(np.count_nonzero(self.servo.backlash_rad))

    def _substep_forces(self) -> np.ndarray:
        """Servo and spring laws for one substep; advances the knee rotor. Returns PyBullet joint efforts [n, 8].

        Friction is not in the torques: the hips' is a PyBullet motor (`set_hip_friction`), the knees' is
        applied with stiction by the rotor step.
        """
        if self._backlash:
            return self._substep_forces_with_backlash()
        s, knee = self.servo, self.knee
        # The servo state into buffers of this substep (the properties' arrays, without their allocations).
        q, dq, x = self._q, self._dq, self._hot_x
        q[:, HIP_COLS], q[:, FOOT_COLS] = self.joint_pos[:, HIP_COLS], knee
        dq[:, HIP_COLS], dq[:, FOOT_COLS] = self.joint_vel[:, HIP_COLS], self.knee_speed
        tau = laws.servo_drive_torque(self.q_des, q, dq, s.gain, s.limit, s.damping)
        # The three curves in one vectorised Horner pass: crank angle and ds/dtheta from the foot's position,
        # the parallel flexure's torque from the knee's angle.
        x[0] = x[1] = self.joint_pos[:, FOOT_COLS]
        x[2] = knee
        crank, jacobian, tau_knee = laws.polyval_rows(self._hot_coeffs, x)
        f_series, tau_series = laws.crank_series_spring(knee, self.knee_speed, crank, jacobian,
                                                        self.joint_vel[:, FOOT_COLS], self.k_series_rot,
                                                        self.c_series)
        # tau_knee = servo + parallel + series, summed in that order (in the parallel torque's array).
        np.add(tau[:, FOOT_COLS], tau_knee, out=tau_knee)
        tau_knee += tau_series
        return self._finish_substep(tau, dq, tau_knee, f_series)

    def _finish_substep(self, tau: np.ndarray, dq: np.ndarray, tau_knee: np.ndarray, f_series: np.ndarray):
        """The end of every substep's laws: the knee rotor's step under tau_knee [n, 4] (N m), the servo torques
        [n, 8] kept, positive power added; returns the PyBullet efforts [n, 8] (hip torques, foot forces)."""
        s = self.servo
        # Contiguous copies of the knees' columns: the rotor step's ufuncs on strided views cost about twice as much.
        inertia = np.ascontiguousarray(s.rotor_inertia[:, FOOT_COLS])
        friction = np.ascontiguousarray(s.friction[:, FOOT_COLS])
        self.knee, self.knee_speed = laws.step_knee_rotor(self.knee, self.knee_speed, tau_knee, inertia,
                                                          self.cfg.physics_dt_s, self.input_range, friction)
        efforts = tau.copy()
        efforts[:, FOOT_COLS] = f_series
        self.torque = tau
        self.power_last = laws.positive_power(tau, dq)
        self.power_sum += self.power_last
        return efforts

    def _substep_forces_with_backlash(self) -> np.ndarray:
        """`_substep_forces` with dead bands between the servos and their joints (`laws.hip_backlash`,
        `laws.knee_backlash`): the hip servos' outputs are massless, the knee's joint side (horn, crank) is;
        inside a band no torque crosses it."""
        s, dt, band, gap = self.servo, self.cfg.physics_dt_s, self.servo.backlash_rad, self.backlash_gap
        q, dq = self.servo_angles, self.servo_speeds
        drive = laws.servo_drive_torque(self.q_des, q, 0.0, s.gain, s.limit, 0.0)
        tau = drive - s.damping * dq
        tau[:, HIP_COLS], gap[:, HIP_COLS] = laws.hip_backlash(gap[:, HIP_COLS], dq[:, HIP_COLS], drive[:, HIP_COLS],
                                                               s.damping[:, HIP_COLS], band[:, HIP_COLS], dt)
        s_f = self.joint_pos[:, FOOT_COLS]
        crank = laws.polyval_rows(self._crank_poly, s_f)
        # The massless joint side settles where its flexures balance: k (crank - joint) + tau_p(joint) = 0
        # (tau_p from the last substep), unless the band holds it.
        free_joint = crank + self._tau_parallel / self.k_series_rot
        gap[:, FOOT_COLS], engaged = laws.knee_backlash(self.knee, free_joint, band[:, FOOT_COLS])
        joint = self.knee - gap[:, FOOT_COLS]
        self._tau_parallel = laws.polyval_rows(self._parallel_poly, joint)
        f_series, tau_series = laws.crank_series_spring(joint, np.where(engaged, self.knee_speed, 0.0), crank,
                                                        laws.polyval_rows(self._crank_jacobian_poly, s_f),
                                                        self.joint_vel[:, FOOT_COLS], self.k_series_rot,
                                                        self.c_series)
        # Summed in the rigid path's order, so that a band of 0 gives its result bit for bit.
        tau_knee = tau[:, FOOT_COLS] + np.where(engaged, self._tau_parallel, 0.0) + np.where(engaged, tau_series, 0.0)
        return self._finish_substep(tau, dq, tau_knee, f_series)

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

    @property
    def step_end_positive_power(self) -> np.ndarray:
        """[n, 8] positive mechanical power of each servo at the end of the last control step (W): one sample per
        step, as the study's code reads it (`task.metrics.POWER_SAMPLINGS`)."""
        return self.power_last

    # ----- resets -------------------------------------------------------------------------------
    def standing_pose(self, i: int) -> tuple[float, float, np.ndarray]:
        """Pitch (rad), body-centre height above the foot points (m) and body-frame foot points [4, 3] at the nominal
        pose (body centre: the hips' plane, the URDF body frame; not the body link's centre of mass).

        Hips at 0 keep the legs perpendicular to the body, so unequal front and
        rear lengths pitch the body until all four feet are level:
        tan(pitch) = (L_rear - L_front) / (2 hip_x).
        """
        d = self.designs[i]
        retraction = self.carriage_retraction_m(self.nominal[:, FOOT])[i]
        length = np.array([lg.total_length_m for lg in d.legs]) - retraction
        hx, hy = d.body.hip_x_m, d.body.hip_y_m
        pitch = np.arctan2(0.5 * (length[2] + length[3] - length[0] - length[1]), 2 * hx)
        feet = np.array([[hx, hy, -length[0]], [hx, -hy, -length[1]], [-hx, hy, -length[2]], [-hx, -hy, -length[3]]])
        # The foot point is the bottom of the foot (its capsule's lowest line while the leg is upright).
        height = hx * np.sin(pitch) + length[0] * np.cos(pitch)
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
            # Foot points with the body centre `height` above the origin; lift the lowest one clear of the floor.
            bottoms = feet_w[:, 2] + height
            lift = max(float(np.max(self.floor.height(i, feet_w[:, :2]) - bottoms)), 0.0)
            # PyBullet places the base by its centre of mass, which sits body_com above the body centre.
            pos = self.origins[i] + [0.0, 0.0, height + lift + clearance_m] + rot @ self.body_com[i]
            self.c.resetBasePositionAndOrientation(b, pos.tolist(), quat)
            self.c.resetBaseVelocity(b, [0, 0, 0], [0, 0, 0])
            self.knee[i], self.knee_speed[i] = self.nominal[i, FOOT], 0.0
            self.backlash_gap[i] = 0.0
        # Each foot where the relaxed series flexure puts it.
        feet_s = self.carriage_retraction_m()
        for i in ids:
            b = self.bodies[i]
            for leg in range(4):
                self.c.resetJointState(b, int(HIP[leg]), 0.0, 0.0)
                self.c.resetJointState(b, int(FOOT[leg]), float(feet_s[i, leg]), 0.0)
        self.set_hip_friction(ids)
        self.q_des[ids] = self.nominal[ids]
        self._read_state()
        self._read_velocities()
        self.load_frame.reset(ids, laws.quat_to_matrix(self.base_quat[ids]))
        self.floor.after_reset(ids, self.feet_world)

    def set_hip_friction(self, ids) -> None:
        """Give robots `ids`' hips their Coulomb friction (`servo.friction`) as PyBullet velocity motors.

        A velocity motor with target 0 and maximum force f is a friction joint
        in Bullet's solver: it holds the hip while the other torques on it stay
        below f (stiction) and opposes its motion with at most f otherwise. It
        acts alongside the TORQUE_CONTROL efforts, which do not touch the motor.
        Called at reset: after a randomiser changes `servo.friction`, call it (or
        `reset`) again.
        """
        hips, mode = HIP.tolist(), pb.VELOCITY_CONTROL
        for i in np.atleast_1d(ids):
            self.c.setJointMotorControlArray(self.bodies[i], hips, mode, targetVelocities=[0.0] * len(hips),
                                             forces=self.servo.friction[i, HIP_COLS].tolist())

    def body_contacts(self) -> np.ndarray:
        """[n] number of contact points that are not a foot's (the body or a thigh touching anything).

        Only points closer than `TOUCH_M` count: with speculative contacts (box
        floors) Bullet also reports points up to the breaking threshold away.
        """
        get, touch, feet = self.c.getContactPoints, TOUCH_M, _FOOT_LINKS
        return np.array([sum(p[8] < touch and p[3] not in feet for p in get(bodyA=b)) for b in self.bodies], float)

    def foot_penetration_m(self) -> np.ndarray:
        """[n] deepest foot-floor penetration (m, >= 0), from Bullet's contacts (plates included on box floors)."""
        out = np.zeros(self.n)
        for i in range(self.n):
            depths = [-p[8] for p in self.floor.foot_contacts(i)]
            if depths:
                out[i] = max(0.0, max(depths))
        return out
