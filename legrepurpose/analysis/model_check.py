"""The model check a lab can rerun: stance height, drop settling and an open-loop trot, per design.

For each design, on the default (box) floor, level, no randomisation, seeded:

- **stance height**: the body centre's height above the floor, settled at the nominal pose with no force,
  next to its static prediction (`sim.statics.standing_statics`: the linkage's curves, the series flexure's
  twist, the knee servo against the parallel flexure with stiction, the foot spheres on the floor);
- **drop settling**: released with the lowest foot `drop_m` above the floor, the servos holding the
  nominal pose: the time until the body height stays within +-`band_m` of its final value
  (`settling_time_s`) and how far it undershoots that value (`overshoot`);
- **open-loop trot**: the warm-start prior's scripted trot (`rl.prior.trot_action`, one frequency and one
  amplitude for every design), its heading-frame forward speed averaged after a transient, and the body's
  pitch and roll swing (peak to peak) over the same window.

`run_model_check` writes `model_check.csv`, `model_check.md` (the same table in markdown) and
`config.json` (the settings, git state and package versions) into its folder.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..config import SimConfig
from ..robot.design import check_range, get_design
from ..sim import laws
from ..sim.bullet import new_client
from ..sim.robot_group import RobotGroup
from ..sim.statics import standing_statics
from .physics_check import series_loads_n


@dataclass(frozen=True)
class ModelCheckConfig:
    """Settings of the model check (the same for every design)."""

    stance_s: float = 2.0
    """Simulated time the robot stands before its height is read."""
    drop_m: float = 0.010
    """Height of the lowest foot above the floor when the robot is released."""
    drop_record_s: float = 2.0
    """Simulated time recorded after the release; the last `final_window_s` of it give the final height."""
    final_window_s: float = 0.2
    """Tail of the drop record averaged for the final height."""
    band_m: float = 0.0005
    """Settling band: the height stays within +- this of its final value."""
    trot_hz: float = 6.0
    """Gait clock of the trot (the warm start's, `rl.prior.WarmStartConfig.gait_clock_hz`)."""
    trot_amplitude: float = 0.3
    """Signed side amplitude of the trot, both sides (action units of the hip; the knees follow the prior's law)."""
    trot_s: float = 4.0
    """Simulated time of the trot, transient included."""
    transient_s: float = 1.0
    """Start of the trot left out of its averages."""
    seed: int = 0
    """Seed of the trot env (its gait clock's start phase)."""

    def __post_init__(self):
        """Refuse values outside what the check is built for, naming the field and the range."""
        ranges = {"stance_s": (0.05, 60.0), "drop_m": (0.0, 0.05), "drop_record_s": (0.1, 60.0),
                  "final_window_s": (0.01, self.drop_record_s / 2), "band_m": (1e-5, 0.01),
                  "trot_hz": (0.5, 10.0), "trot_amplitude": (-0.45, 0.45), "trot_s": (0.1, 60.0),
                  "transient_s": (0.0, self.trot_s - 0.05), "seed": (0, 2**31 - 1)}
        for name, (low, high) in ranges.items():
            check_range("model check", name, getattr(self, name), low, high, error=ValueError)


def settling_time_s(t_s, y, final: float, band: float) -> float:
    """Time from t_s[0] until y stays within +-band of `final`, the last exit from the band linearly interpolated
    between samples; 0 if y never leaves it, nan if it is still outside at the last sample."""
    t_s, err = np.asarray(t_s, float), np.abs(np.asarray(y, float) - final)
    outside = np.flatnonzero(err > band)
    if len(outside) == 0:
        return 0.0
    k = outside[-1]
    if k == len(err) - 1:
        return float("nan")
    frac = (err[k] - band) / (err[k] - err[k + 1])
    return float(t_s[k] + frac * (t_s[k + 1] - t_s[k]) - t_s[0])


def overshoot(y, final: float) -> float:
    """How far y goes past `final` on the side opposite to where it started (>= 0, y's unit)."""
    y = np.asarray(y, float)
    side = np.sign(y[0] - final)
    return float(max(0.0, np.max(side * (final - y))))


def _heights(group) -> np.ndarray:
    """[n] body-centre heights (the hips' plane) above each robot's floor (m); PyBullet's base position is the
    body link's centre of mass, `body_com` above the centre."""
    centre = group.base_pos - np.einsum("nij,nj->ni", laws.quat_to_matrix(group.base_quat), group.body_com)
    return np.array([centre[i, 2] - group.floor.height(i, centre[i:i + 1, :2])[0] for i in range(group.n)])


def stance(designs, cfg: ModelCheckConfig) -> list[dict]:
    """Per design: measured and predicted stance height (m), settled `stance_s` at the nominal pose."""
    client = new_client()
    try:
        g = RobotGroup(client, designs)
        g.reset(np.arange(g.n))
        for _ in range(int(round(cfg.stance_s / g.cfg.control_dt_s))):
            g.step()
        height = _heights(g)
        load = np.array([series_loads_n(g, i) for i in range(g.n)])
        predicted = standing_statics(g, load).height_m
        return [{"stance_height_m": float(height[i]), "predicted_height_m": float(predicted[i]),
                 "nominal_pose_height_m": g.standing_pose(i)[1], "series_load_n": load[i]} for i in range(g.n)]
    finally:
        client.disconnect()


def drop(designs, cfg: ModelCheckConfig) -> list[dict]:
    """Per design: settling time (s) and overshoot (m) of the body height after a `drop_m` release, sampled at
    every 2 ms physics step (one substep per control step: the same physics)."""
    client = new_client()
    try:
        g = RobotGroup(client, designs, SimConfig(substeps=1))
        g.reset(np.arange(g.n), clearance_m=cfg.drop_m)
        dt, steps = g.cfg.control_dt_s, int(round(cfg.drop_record_s / g.cfg.control_dt_s))
        record = np.empty((steps + 1, g.n))
        record[0] = _heights(g)
        for k in range(steps):
            g.step()
            record[k + 1] = _heights(g)
        t = dt * np.arange(steps + 1)
        tail = t >= t[-1] - cfg.final_window_s
        out = []
        for i in range(g.n):
            final = float(record[tail, i].mean())
            out.append({"settling_time_s": settling_time_s(t, record[:, i], final, cfg.band_m),
                        "overshoot_m": overshoot(record[:, i], final), "final_height_m": final})
        return out
    finally:
        client.disconnect()


def roll_pitch_rad(rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad, PyBullet's Z-Y-X Euler angles) of rotations [n, 3, 3]."""
    return np.arctan2(rot[:, 2, 1], rot[:, 2, 2]), np.arctan2(-rot[:, 2, 0], np.hypot(rot[:, 2, 1], rot[:, 2, 2]))


def trot(design_indices, cfg: ModelCheckConfig) -> list[dict]:
    """Per design: mean heading-frame forward speed (m/s) of the prior's open-loop trot after the transient,
    and the body's pitch and roll swing (rad, peak to peak) over the same window."""
    import torch
    from tensordict import TensorDict

    from ..config import EnvConfig, Randomization
    from ..envs.leg_env import make_env
    from ..rl.prior import trot_action

    n = len(design_indices)
    env = make_env(n, seed=cfg.seed, config=EnvConfig(randomization=Randomization.none(), gait_clock_hz=cfg.trot_hz))
    try:
        td = env.reset(TensorDict({"design": torch.as_tensor(design_indices, dtype=torch.int64),
                                   "force_application": torch.zeros(n, 4), "velocity_command": torch.zeros(n, 2)},
                                  batch_size=[n]))
        side = np.full((n, 2), cfg.trot_amplitude)
        dt = env.cfg.sim.control_dt_s
        steps, skip = int(round(cfg.trot_s / dt)), int(round(cfg.transient_s / dt))
        vx, roll, pitch = [], [], []
        for k in range(steps):
            td["action"] = torch.as_tensor(trot_action(td["observation"].numpy(), side), dtype=torch.float32)
            td = env.step(td)["next"]
            if k < skip:
                continue
            vx.append(td["vx"].numpy().ravel().astype(float))
            r, p = roll_pitch_rad(np.concatenate([laws.quat_to_matrix(g.base_quat) for g in env.groups]))
            roll.append(r)
            pitch.append(p)
        vx, roll, pitch = np.array(vx), np.array(roll), np.array(pitch)
        return [{"trot_vx_m_per_s": float(vx[:, i].mean()), "trot_pitch_pp_rad": float(np.ptp(pitch[:, i])),
                 "trot_roll_pp_rad": float(np.ptp(roll[:, i]))} for i in range(n)]
    finally:
        env.close()


COLUMNS = {
    "design": ("design", "{}"), "name": ("name", "{}"),
    "stance_height_mm": ("stance height (mm)", "{:.2f}"), "predicted_height_mm": ("predicted (mm)", "{:.2f}"),
    "nominal_pose_height_mm": ("nominal pose (mm)", "{:.2f}"), "settling_time_s": ("settling (s)", "{:.3f}"),
    "overshoot_mm": ("overshoot (mm)", "{:.2f}"), "trot_vx_m_per_s": ("trot vx (m/s)", "{:.3f}"),
    "trot_pitch_pp_deg": ("pitch p-p (deg)", "{:.2f}"), "trot_roll_pp_deg": ("roll p-p (deg)", "{:.2f}"),
}
"""The table's columns: CSV name -> (markdown header, format)."""


def model_check_rows(design_indices, cfg: ModelCheckConfig = ModelCheckConfig()) -> list[dict]:
    """One row per design (keys of COLUMNS, SI-derived units in the names), formatted as strings."""
    design_indices = [int(d) for d in design_indices]
    designs = [get_design(d) for d in design_indices]
    rows = []
    for d, design, st, dr, tr in zip(design_indices, designs, stance(designs, cfg), drop(designs, cfg),
                                     trot(design_indices, cfg)):
        values = {"design": d, "name": design.name, "stance_height_mm": 1e3 * st["stance_height_m"],
                  "predicted_height_mm": 1e3 * st["predicted_height_m"],
                  "nominal_pose_height_mm": 1e3 * st["nominal_pose_height_m"],
                  "settling_time_s": dr["settling_time_s"], "overshoot_mm": 1e3 * dr["overshoot_m"],
                  "trot_vx_m_per_s": tr["trot_vx_m_per_s"], "trot_pitch_pp_deg": np.degrees(tr["trot_pitch_pp_rad"]),
                  "trot_roll_pp_deg": np.degrees(tr["trot_roll_pp_rad"])}
        rows.append({k: COLUMNS[k][1].format(v) for k, v in values.items()})
    return rows


def markdown_table(rows: list[dict]) -> str:
    """The rows as a markdown table under COLUMNS' headers."""
    lines = ["| " + " | ".join(h for h, _ in COLUMNS.values()) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r[k] for k in COLUMNS) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def run_model_check(design_indices, out_dir, cfg: ModelCheckConfig = ModelCheckConfig()) -> Path:
    """Measure the designs, write model_check.csv, model_check.md and config.json into out_dir; returns the CSV."""
    from ..runinfo import write_run_info
    from ..tables import write_table

    out = Path(out_dir)
    rows = model_check_rows(design_indices, cfg)
    write_run_info(out, {"designs": [int(d) for d in design_indices], **asdict(cfg)})
    path = write_table(out / "model_check.csv", rows, list(COLUMNS))
    (out / "model_check.md").write_text(markdown_table(rows))
    return path
