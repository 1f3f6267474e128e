"""Gait metrics of evaluation trials: flips, foot clearance, slipping stance load, joints at their action limit.

Read from the simulator's state once per control step (`GaitRecorder`,
numpy and one `getContactPoints` call per robot) and reduced per trial by
pure functions on [n, ...] arrays:

- flipped: the body's up axis had a world-up component below the
  termination's flip threshold (`config.Termination.min_up_z`, 0:
  below horizontal) at some step of the trial.
- swing clearance (m): per foot, each swing phase (a run of steps with no
  foot-floor normal force) contributes its peak height of the foot's lowest
  point above the floor under it; the trial's value is the mean over its
  feet's swing phases in the settled window.
- slip load share: of the normal force the feet carried in the settled window,
  the share carried by feet whose centre moved horizontally faster than
  `slip_speed_m_per_s` (weighted by normal force, so a foot grazing the floor
  while it swings counts for little).
- action-limit share per joint: the share of settled steps at which the
  policy's action was at the clip bound (|a| = 1; the deterministic policy
  clips its mean to [-1, 1]).

Per design, `design_gait_summary` averages them over a trials table.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import EvalConfig
from ..robot.design import JOINT_NAMES

SLIP_SPEED_M_PER_S = EvalConfig.slip_speed_m_per_s
"""A loaded foot whose centre moves faster than this horizontally is slipping (a third of the top commanded speed;
a 6 mm foot rolling with its leg at 10 rad/s moves its centre 0.06 m/s without slipping)."""
CONTACT_FORCE_N = 1e-3
"""A foot carrying more normal force than this is in stance."""
ACTION_LIMIT = 1.0 - 1e-6
"""|action| at or above this is at the clip bound (actions are clipped to [-1, 1])."""
GAIT_COLUMNS = ("flipped", "min_up_z", "swing_clearance_m", "slip_load_share",
                *(f"action_limit_share_{j}" for j in JOINT_NAMES))
"""Trial-table columns of the gait metrics, in order."""


def up_z_from_quat(quat_xyzw: np.ndarray) -> np.ndarray:
    """[n] world-up component of the body's z axis for [n, 4] quaternions (x, y, z, w): 1 - 2 (qx^2 + qy^2)."""
    q = np.asarray(quat_xyzw, float)
    return 1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2)


def swing_clearance_m(height_m: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """[n] mean over swing phases of each phase's peak foot height (m), from [n, 4, T] heights and stance flags.

    A swing phase is a maximal run of steps with stance False along T (runs
    cut by the window's ends count too). NaN for a trial with no swing step.
    """
    h, swing = np.asarray(height_m, float), ~np.asarray(stance, bool)
    n, feet, steps = h.shape
    rows_h, rows_s = h.reshape(-1, steps), swing.reshape(-1, steps)
    starts = rows_s & ~np.concatenate([np.zeros((len(rows_s), 1), bool), rows_s[:, :-1]], axis=1)
    phase = np.cumsum(starts, axis=1)  # phase number of each step within its row (valid where swing)
    out_sum, out_n = np.zeros(n * feet), np.zeros(n * feet)
    for r in np.flatnonzero(rows_s.any(1)):
        peaks = np.full(phase[r].max() + 1, -np.inf)
        np.maximum.at(peaks, phase[r][rows_s[r]], rows_h[r][rows_s[r]])
        peaks = peaks[np.isfinite(peaks)]
        out_sum[r], out_n[r] = peaks.sum(), len(peaks)
    total, count = out_sum.reshape(n, feet).sum(1), out_n.reshape(n, feet).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def slip_load_share(speed_m_per_s: np.ndarray, normal_force_n: np.ndarray,
                    threshold_m_per_s: float = SLIP_SPEED_M_PER_S) -> np.ndarray:
    """[n] share of the normal force ([n, 4, T], N) carried while the foot's horizontal speed ([n, 4, T], m/s)
    exceeded `threshold_m_per_s`; NaN where the feet carried no force."""
    f = np.clip(np.asarray(normal_force_n, float), 0.0, None)
    slipping = np.asarray(speed_m_per_s, float) > threshold_m_per_s
    total = f.sum((1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, (f * slipping).sum((1, 2)) / total, np.nan)


def action_limit_share(action: np.ndarray) -> np.ndarray:
    """[n, 8] share of steps at which each joint's action ([n, T, 8]) was at the clip bound; NaN for T = 0."""
    a = np.abs(np.asarray(action, float))
    if a.shape[1] == 0:
        return np.full((a.shape[0], a.shape[2]), np.nan)
    return (a >= ACTION_LIMIT).mean(1)


class GaitRecorder:
    """The gait state of every robot of a `LegEnv` at each control step of a trial, and its per-trial metrics.

    Call `record(t, action)` after each `env.step`; `metrics(settle)` reduces the series.
    """

    def __init__(self, env, steps: int, slip_speed_m_per_s: float = SLIP_SPEED_M_PER_S):
        n = env.n
        self.env, self.dt_s, self.slip = env, env.cfg.sim.control_dt_s, slip_speed_m_per_s
        self.min_up_z = env.cfg.termination.min_up_z
        self.up_z = np.ones((n, steps))
        self.height = np.zeros((n, 4, steps))
        self.speed = np.zeros((n, 4, steps))
        self.load = np.zeros((n, 4, steps))
        self.action = np.zeros((n, steps, 8))
        self._feet = self._feet_world()

    def _feet_world(self) -> np.ndarray:
        return np.concatenate([g.feet_world() for g in self.env.groups])

    def _floor_clearance(self, feet: np.ndarray) -> np.ndarray:
        """[n, 4] height (m) of each foot point (the foot's bottom, `RobotGroup.feet_world`) above the floor."""
        out = []
        for g, sl in zip(self.env.groups, self.env.slices, strict=True):
            ids = np.repeat(np.arange(g.n), 4)
            floor_z = g.floor.planes(ids, feet[sl, :, :2].reshape(-1, 2))[0].reshape(g.n, 4)
            out.append(feet[sl, :, 2] - floor_z)
        return np.concatenate(out)

    def _foot_loads(self) -> np.ndarray:
        """[n, 4] normal force (N) on each foot from Bullet's contact points (one query per robot)."""
        from ..sim.floors import FOOT_LINKS  # here: summarising a trials table needs no simulator installed

        column = {link: k for k, link in enumerate(FOOT_LINKS)}
        out = np.zeros((self.env.n, 4))
        i = 0
        for g in self.env.groups:
            for b in g.bodies:
                for p in g.c.getContactPoints(bodyA=b):
                    k = column.get(p[3])
                    if k is not None:
                        out[i, k] += p[9]
                i += 1
        return out

    def record(self, t: int, action: np.ndarray) -> None:
        """Store step t's state (after the env stepped with `action`, [n, 8])."""
        feet = self._feet_world()
        quat = np.concatenate([g.base_quat for g in self.env.groups])
        self.up_z[:, t] = up_z_from_quat(quat)
        self.height[:, :, t] = self._floor_clearance(feet)
        self.speed[:, :, t] = np.linalg.norm(feet[..., :2] - self._feet[..., :2], axis=-1) / self.dt_s
        self.load[:, :, t] = self._foot_loads()
        self.action[:, t] = action
        self._feet = feet

    def metrics(self, settle: int) -> dict[str, np.ndarray]:
        """Per robot: flipped (any step), min_up_z, and the settled-window gait metrics (module docstring)."""
        sl = slice(settle, None)
        load = self.load[:, :, sl]
        return {"flipped": (self.up_z < self.min_up_z).any(1), "min_up_z": self.up_z.min(1),
                "swing_clearance_m": swing_clearance_m(self.height[:, :, sl], load > CONTACT_FORCE_N),
                "slip_load_share": slip_load_share(self.speed[:, :, sl], load, self.slip),
                "action_limit_share": action_limit_share(self.action[:, sl])}


def _mean(values: list[str]) -> float:
    x = np.array([float(v) for v in values if v not in (None, "")])
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else math.nan


def design_gait_summary(rows: list[dict]) -> list[dict]:
    """Per design of a trials table (rows of dicts): trials, flipped share, and the mean of each gait metric
    (`GAIT_COLUMNS`; NaN where the table has none). Action-limit shares are summarised as their mean over
    the joints and the largest joint's."""
    by: dict[int, list[dict]] = {}
    for r in rows:
        by.setdefault(int(r["design"]), []).append(r)
    out = []
    for d, rs in sorted(by.items()):
        limits = {j: _mean([r.get(f"action_limit_share_{j}") for r in rs]) for j in JOINT_NAMES}
        worst = max(limits, key=lambda j: -np.inf if math.isnan(limits[j]) else limits[j])
        out.append({"design": d, "trials": len(rs), "flipped_share": _mean([r.get("flipped") for r in rs]),
                    "swing_clearance_mm": 1e3 * _mean([r.get("swing_clearance_m") for r in rs]),
                    "slip_load_share": _mean([r.get("slip_load_share") for r in rs]),
                    "action_limit_share_mean": _mean([str(v) for v in limits.values()]),
                    "action_limit_share_max": limits[worst], "most_limited_joint": worst})
    return out
