"""Evaluation sweeps: trials of a policy on every design and force cell -> performance-map trials table.

Method (paper II-C.1): per design and force cell, N trials of 2 s in the same
randomised env as training, the force drawn uniformly within the cell and the
velocity command as in training (vx opposite to fx, |vx| <= 0.3 m/s, |wz| <=
0.3 rad/s). Per trial: mean r_v and cost of transport over t >= 1 s,
COT = mean positive mechanical power / (m g |mean vx|) (`legrepurpose.task.metrics`). COT is counted only
where the measured |mean vx| > 0.1 m/s (`cot_gate="measured"`, our default: the rule of the study's code,
which made the paper's published maps and Table II); the paper's text states the commanded |vx| instead
(`cot_gate="command"`), which also counts robots that stall under a load, at a COT that grows without bound
as they stop. The mean power is the mean over every physics substep (`power_sampling="substep_mean"`) or of
one sample per control step as the study's code took it (`"step_end"`); each trial keeps both. `regate_cot`
re-counts a finished sweep under another gate or power sampling from the powers, speed and command each
trial keeps, without simulating again. A robot that fails (terminates) in a trial scores
r_v = 0 for the rest of it and gets no COT. Each trial also records its gait
(`legrepurpose.analysis.gait`): whether the robot flipped (a flipped robot is
not terminated, so its r_v counts and the maps leave its COT and speed out),
swing foot clearance, the stance load carried by slipping feet and each
joint's share of steps at its action limit; and the r_v it would have scored
with its yaw rate exactly on command (`r_v_yaw_exact`), which splits the
velocity reward it lost between speed and turning.

Results: `DIR/trials.csv` (one row per trial), `DIR/maps.csv` (per cell, via
`legrepurpose.analysis.maps`), `DIR/meta.json`. Resumable: each design's rows are
written to `DIR/parts/` when it finishes; a re-run with the same arguments
skips finished designs and gives the same table (each design's trials are
seeded from (seed, design) alone).
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import CurriculumConfig, EnvConfig, EvalConfig, SimConfig, from_dict, to_dict
from ..robot.design import DESIGNS, JOINT_NAMES
from ..tables import read_table, table_exists, table_path, write_table
from ..task.metrics import gated_cot, settle_steps, settled_mean, trial_metrics
from .gait import GAIT_COLUMNS, GaitRecorder

TRIAL_COLUMNS = ["design", "ix", "iz", "ifx", "ifz", "trial", "px", "pz", "fx", "fz", "vx_cmd", "wz_cmd", "r_v",
                 "cot", "mean_vx", "mean_wz", "mean_power_w", "terminated"] + [
                     f"mean_abs_torque_{j}" for j in JOINT_NAMES] + list(GAIT_COLUMNS) + [
                         "mean_power_step_end_w", "r_v_yaw_exact"]
"""One row per trial; the gait columns (`legrepurpose.analysis.gait`), the step-end power and the r_v with the yaw
rate exactly on command (`task.metrics.trial_metrics`) come last: tables written before them stop at the torques,
the gait or the power, and `maps.maps_from_trials` reads each of these."""

POWER_KEYS = {"substep_mean": "power", "step_end": "power_step_end"}
"""The env's power key (`envs.leg_env.INFO_KEYS`) of each `EvalConfig.power_sampling`
(`task.metrics.POWER_SAMPLINGS`)."""

POWER_COLUMNS = {sampling: f"mean_{key}_w" for sampling, key in POWER_KEYS.items()}
"""The trial column each power sampling keeps its settled mean in, and `regate_cot` takes COT's mean power from."""


# ----- cells and policy --------------------------------------------------------------------------
def checkpoint_cells(ckpt_state: dict, mode: str, n_designs: int, path=None) -> list[np.ndarray]:
    """Per design, the [k, 4] cell indices to evaluate; 'unlocked' reads them from a policy file's contents
    (a deployable policy or a training checkpoint: `rl.policy_file.unlocked_cells`)."""
    cfg = CurriculumConfig()
    if mode == "start":
        return [np.array(cfg.start_cells, dtype=int) for _ in range(n_designs)]
    if mode == "all":
        grid = np.stack(np.meshgrid(*[np.arange(s) for s in cfg.grid_shape], indexing="ij"), -1).reshape(-1, 4)
        return [grid for _ in range(n_designs)]
    from ..rl.policy_file import unlocked_cells

    return unlocked_cells(ckpt_state, n_designs, path or "policy")


def load_policy_fn(policy: str):
    """'zero' -> zeros, 'random' isn't meaningful for maps; else a policy file ('shipped', a deployable policy or a
    training checkpoint) -> deterministic policy (`rl.resolve.resolve_policy`)."""
    from ..rl.resolve import resolve_policy

    return resolve_policy(policy, allow_random=False).fn


# ----- running trials ----------------------------------------------------------------------------
def run_trials(env, policy_fn, design: int, cells: np.ndarray, forces: np.ndarray, commands: np.ndarray,
               cfg: EvalConfig, seed: int) -> dict:
    """Simulate len(cells) trials of one design at once (len <= env batch); returns per-trial metrics, the gait
    metrics of `gait.GaitRecorder.metrics` included."""
    import torch
    from tensordict import TensorDict

    n_env, k = env.n, len(cells)
    pad = n_env - k
    force = np.concatenate([forces, np.zeros((pad, 4))]) if pad else forces
    cmd = np.concatenate([commands, np.zeros((pad, 2))]) if pad else commands
    env.set_seed(seed)
    td = env.reset(TensorDict({
        "design": torch.full((n_env,), design, dtype=torch.int64),
        "force_application": torch.as_tensor(force, dtype=torch.float32),
        "velocity_command": torch.as_tensor(cmd, dtype=torch.float32),
    }, batch_size=[n_env]))
    steps = int(round(cfg.seconds / env.cfg.sim.control_dt_s))
    series = {key: np.zeros((n_env, steps)) for key in ("r_v", "vx", "wz", *POWER_KEYS.values(), "alive")}
    torque = np.zeros((n_env, 8))
    alive = np.ones(n_env, bool)
    settle = settle_steps(cfg.settle_seconds, env.cfg.sim.control_dt_s)
    gait = GaitRecorder(env, steps, cfg.slip_speed_m_per_s)
    for t in range(steps):
        td["action"] = torch.as_tensor(policy_fn(td["observation"].numpy()), dtype=torch.float32)
        out = env.step(td)
        gait.record(t, td["action"].numpy())
        nxt = out["next"]
        alive &= ~nxt["terminated"].numpy().reshape(-1)
        series["r_v"][:, t] = nxt["reward_terms", "r_v"].numpy().reshape(-1)
        series["vx"][:, t] = nxt["vx"].numpy().reshape(-1)
        series["wz"][:, t] = nxt["wz"].numpy().reshape(-1)
        for key in POWER_KEYS.values():
            series[key][:, t] = nxt[key].numpy().reshape(-1)
        series["alive"][:, t] = alive
        if t >= settle:
            torque += nxt["abs_torque"].numpy()
        td = env.step_mdp(out)
    mass = env.designs[design].total_mass_kg
    power = series[POWER_KEYS[cfg.power_sampling]]
    m = trial_metrics(series["r_v"][:k], series["vx"][:k], power[:k], series["alive"][:k], settle,
                      commands[:, 0], mass, cfg.cot_gate, cfg.cot_min_speed_m_per_s, wz=series["wz"][:k])
    m.update({POWER_COLUMNS[s]: settled_mean(series[key][:k], settle) for s, key in POWER_KEYS.items()})
    m["mean_abs_torque"] = torque[:k] / max(steps - settle, 1)
    m.update({key: value[:k] for key, value in gait.metrics(settle).items()})
    return m


def design_trials(env, policy_fn, design: int, cells: np.ndarray, cfg: EvalConfig, on_batch=None) -> list[dict]:
    """All trials (cells x cfg.trials) of one design, seeded from (cfg.seed, design) alone; rows of TRIAL_COLUMNS."""
    from ..envs.curriculum import sample_force_and_command

    rng = np.random.default_rng([cfg.seed, design])
    todo = np.repeat(cells, cfg.trials, axis=0)
    trial_idx = np.tile(np.arange(cfg.trials), len(cells))
    forces, commands = sample_force_and_command(todo, rng, CurriculumConfig())
    rows = []
    for b, start in enumerate(range(0, len(todo), env.n)):
        sl = slice(start, min(start + env.n, len(todo)))
        m = run_trials(env, policy_fn, design, todo[sl], forces[sl], commands[sl], cfg,
                       seed=int(rng.integers(2**31)) + b)
        for j in range(sl.stop - sl.start):
            i = sl.start + j
            row = {"design": design, "ix": todo[i, 0], "iz": todo[i, 1], "ifx": todo[i, 2], "ifz": todo[i, 3],
                   "trial": trial_idx[i], "px": forces[i, 0], "pz": forces[i, 1], "fx": forces[i, 2],
                   "fz": forces[i, 3], "vx_cmd": commands[i, 0], "wz_cmd": commands[i, 1], "r_v": m["r_v"][j],
                   "cot": "" if np.isnan(m["cot"][j]) else m["cot"][j], "mean_vx": m["mean_vx"][j],
                   "mean_wz": m["mean_wz"][j],
                   "terminated": int(m["terminated"][j]), "r_v_yaw_exact": m["r_v_yaw_exact"][j]}
            row.update({col: m[col][j] for col in POWER_COLUMNS.values()})
            row.update({f"mean_abs_torque_{name}": m["mean_abs_torque"][j, q] for q, name in enumerate(JOINT_NAMES)})
            row.update(_gait_fields(m, j))
            rows.append(row)
        if on_batch:
            on_batch((sl.stop - sl.start) / cfg.trials)
    return rows


def _gait_fields(m: dict, j: int) -> dict:
    """Trial j's gait columns (GAIT_COLUMNS) from `run_trials`' metrics; an undefined metric is an empty field."""
    def num(x):
        return "" if not np.isfinite(x) else x

    row = {"flipped": int(m["flipped"][j]), "min_up_z": m["min_up_z"][j],
           "swing_clearance_m": num(m["swing_clearance_m"][j]), "slip_load_share": num(m["slip_load_share"][j])}
    row.update({f"action_limit_share_{name}": num(m["action_limit_share"][j, q]) for q, name in enumerate(JOINT_NAMES)})
    return row


def _write_rows(path: Path, rows: list[dict]) -> None:
    """Rows of TRIAL_COLUMNS to `path`, floats as %.6g."""
    write_table(path, ({k: (f"{v:.6g}" if isinstance(v, (float, np.floating)) else v) for k, v in r.items()}
                       for r in rows), TRIAL_COLUMNS)


def check_designs(designs) -> list[int]:
    """The design indices of a sweep (None: all 15) as a list, or ValueError naming them: each in [0, 14], each
    once (a repeated design would double its trials and narrow its intervals)."""
    from ..argcheck import distinct

    designs = list(range(len(DESIGNS))) if designs is None else distinct("evaluate: --designs", designs)
    for d in designs:
        if not (isinstance(d, (int, np.integer)) and 0 <= d < len(DESIGNS)):
            raise ValueError(f"evaluate: design {d} is outside the allowed range [0, {len(DESIGNS) - 1}]")
    return [int(d) for d in designs]


def evaluate(policy: str, out_dir, cfg: EvalConfig = EvalConfig(), designs: list[int] | None = None,
             progress: bool = True, env_config=None) -> Path:
    """Run the sweep (resumable) and write trials.csv, maps.csv and meta.json; returns trials.csv."""
    import torch
    from tqdm import tqdm

    from ..envs.leg_env import make_env
    from ..rl.policy import action_bound, gait_clock_hz
    from ..rl.policy_file import policy_from_state, read_policy_file
    from ..runinfo import file_sha256, package_versions
    from . import maps

    cfg = cfg.validate()
    torch.set_num_threads(1)
    out = Path(out_dir)
    parts = out / "parts"
    designs = check_designs(designs)
    if cfg.cells == "unlocked" and policy == "zero":
        raise ValueError("evaluate: --cells unlocked needs a checkpoint's curriculum; use --cells start|all")
    policy_file, state = (None, {}) if policy == "zero" else read_policy_file(policy)
    cells = checkpoint_cells(state, cfg.cells, len(DESIGNS), policy_file)
    env_config = env_config or EnvConfig()
    meta = {"policy": str(policy), "policy_sha256": None if policy == "zero" else file_sha256(policy_file),
            "config": to_dict(cfg), "designs": designs, "sim": to_dict(env_config.sim), "versions": package_versions(),
            "trained_updates": state.get("update"), "trained_frames": state.get("frames")}
    meta_path = out / "meta.json"
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        # Compared as configs, so a sweep written before the JSON form had a version (or, with no sim section,
        # on the height field) resumes when its arguments are the same.
        old_cfg = from_dict(EvalConfig, old["config"]) if isinstance(old.get("config"), dict) else None
        old_sim = from_dict(SimConfig, old.get("sim"))
        if (old_cfg, old.get("policy_sha256"), old.get("designs"), old_sim) != (
                cfg, meta["policy_sha256"], meta["designs"], env_config.sim):
            raise ValueError(f"evaluate: {out} holds a sweep with other arguments; use another --out")
    policy_fn = load_policy_fn(policy) if policy == "zero" else policy_from_state(policy_file, state)
    # The policy's own observation contract (gait clock or not) decides the env's observation, and the bound it
    # trained with the env's action clip.
    env_config = replace(env_config, gait_clock_hz=gait_clock_hz(policy_fn), action_bound=action_bound(policy_fn))
    env = make_env(cfg.batch_robots, seed=cfg.seed, config=env_config)
    # Written once the inputs are checked and the policy has loaded: a failed start leaves no meta.json that would
    # refuse the corrected rerun.
    parts.mkdir(parents=True, exist_ok=True)
    meta_path.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    total = sum(len(cells[d]) for d in designs)
    resumed = [d for d in designs if (parts / f"design_{d:02d}.csv").exists()]
    bar = tqdm(total=total, unit="cell", disable=not progress, dynamic_ncols=True)
    t0 = time.time()
    try:
        for d in designs:
            part = parts / f"design_{d:02d}.csv"
            if part.exists():
                bar.update(len(cells[d]))
                continue
            rows = design_trials(env, policy_fn, d, cells[d], cfg, on_batch=bar.update)
            _write_rows(part, rows)
    except KeyboardInterrupt:
        finished = sum((parts / f"design_{d:02d}.csv").exists() for d in designs)
        raise KeyboardInterrupt(f"{finished} of {len(designs)} designs finished, kept in {parts}; rerun the same "
                                "command to go on from there") from None
    finally:
        bar.close()
        env.close()
    rows = [r for d in designs for r in read_table(parts / f"design_{d:02d}.csv")]
    trials = out / "trials.csv"
    _write_rows(trials, rows)
    maps.save_maps(maps.maps_from_trials(trials), out / "maps.csv")
    meta["elapsed_s"] = time.time() - t0  # this run's; the designs in resumed_designs took earlier runs' time
    meta["resumed_designs"] = resumed
    meta_path.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return trials


def regate_cot(out_dir, cot_gate: str | None = None, power_sampling: str | None = None) -> Path:
    """Re-count the COT of a finished sweep in `out_dir` under `cot_gate` (`task.metrics.COT_GATES`) from the mean
    power of `power_sampling` (`POWER_COLUMNS`), each None for what the sweep has now, and rewrite its trials
    (trials.csv or .csv.gz, and parts/), maps.csv and meta.json (config.cot_gate and config.power_sampling;
    `cot_regated_from` and `power_regated_from` keep what it was run with where that differs). Each trial's COT
    comes from its own mean power, mean vx, command and termination with the design's mass, as `run_trials`
    computed it, so nothing is simulated again. Returns the trials table's path; ValueError for a folder with no
    finished sweep, an unknown gate or sampling, or tables without the columns the re-count needs (a sweep older
    than the step-end power has none for 'step_end')."""
    from . import maps

    out = Path(out_dir)
    meta_path, trials = out / "meta.json", out / "trials.csv"
    if not meta_path.exists() or not table_exists(trials):
        raise ValueError(f"evaluate: {out} holds no finished sweep (meta.json and trials.csv); run it first")
    meta = json.loads(meta_path.read_text())
    now = from_dict(EvalConfig, meta["config"])
    cot_gate = now.cot_gate if cot_gate is None else cot_gate
    power_sampling = now.power_sampling if power_sampling is None else power_sampling
    cfg = replace(now, cot_gate=cot_gate, power_sampling=power_sampling).validate()
    run_gate = meta.get("cot_regated_from", meta["config"].get("cot_gate", "command"))
    run_power = meta.get("power_regated_from", meta["config"].get("power_sampling", "substep_mean"))
    power_col = POWER_COLUMNS[power_sampling]
    tables = [table_path(trials), *sorted((out / "parts").glob("design_*.csv"))]
    for path in tables:
        rows = read_table(path)
        if not rows:
            continue
        missing = {"design", power_col, "mean_vx", "vx_cmd", "terminated", "cot"} - set(rows[0])
        if missing:
            raise ValueError(f"evaluate: {path} lacks the column(s) {sorted(missing)} a re-count with "
                             f"power_sampling={power_sampling!r} needs")
        mass = np.array([DESIGNS[int(r["design"])].total_mass_kg for r in rows])
        col = {k: np.array([float(r[k]) for r in rows]) for k in (power_col, "mean_vx", "vx_cmd")}
        terminated = np.array([bool(int(float(r["terminated"]))) for r in rows])
        cot = gated_cot(col[power_col], col["mean_vx"], col["vx_cmd"], terminated, mass, cot_gate,
                        cfg.cot_min_speed_m_per_s)
        for r, c in zip(rows, cot, strict=True):
            r["cot"] = "" if np.isnan(c) else f"{c:.6g}"
        write_table(path, rows, list(rows[0]))
    maps.save_maps(maps.maps_from_trials(table_path(trials)), out / "maps.csv")
    meta["config"] = to_dict(cfg)
    meta.pop("cot_regated_from", None)
    meta.pop("power_regated_from", None)
    if run_gate != cot_gate:
        meta["cot_regated_from"] = run_gate
    if run_power != power_sampling:
        meta["power_regated_from"] = run_power
    meta_path.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return table_path(trials)
