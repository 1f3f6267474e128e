"""Every run config of the package, each field declared once, and their JSON form (numpy only: no torch, no
PyBullet, so the command line builds its flags from here without loading them).

A field is `param(default, doc, low=, high=, choices=)` (`legrepurpose.fields`): its default, its docstring and
its allowed range or choices live in the dataclass field's metadata. `check_fields` (called by each config's
`__post_init__`) refuses a value outside them, naming the config, the field and the range; rules that tie two
fields together are small explicit checks beside it. The command line's flags are generated from the same metadata
(`legrepurpose.argcheck.add_config_flags`).

JSON form: `to_dict(cfg)` is `{"version": CONFIG_VERSION, ...fields}`, nested configs as nested objects;
`from_dict(cls, d)` reads it back, first upgrading an older form through `MIGRATIONS`, one function per version
step, in order. A form without "version" is version 0: what run folders held before the version was written.

Configs: `SimConfig` (physics), `TaskRanges`, `Randomization`, `Termination` (the task), `EnvConfig` (the
environment, holding those), `CurriculumConfig` (the force curriculum), `TrainConfig` and its presets (`smoke`,
`laptop`, `paper`), `WarmStartConfig` (the scripted-gait warm start) and `EvalConfig` (an evaluation sweep).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, fields, replace

import numpy as np

from .fields import check_fields, check_range, owner_name, param
from .task.limits import INPUT_LIMITS, UNLOCK_THRESHOLD_RV
from .task.metrics import COT_GATES, COT_MIN_SPEED_M_PER_S, POWER_SAMPLINGS, SETTLE_S

CONFIG_VERSION = 1
"""Version of the JSON form `to_dict` writes (`MIGRATIONS` upgrades older ones)."""


# ---------------------------------------------------------------- physics

FLOOR_CONTACTS: dict[str, dict[str, float]] = {
    "box": {"contact_breaking_threshold": 0.6, "contact_erp": 0.8},
    "height_field": {"contact_breaking_threshold": 0.02, "contact_erp": 0.08},
}
"""The floor models (`legrepurpose.sim.floors.FLOOR_MODELS`, chosen by `SimConfig.floor`) and the contact
settings each is built and tested with (`SimConfig.for_floor`)."""


@dataclass(frozen=True)
class SimConfig:
    """Numerical settings of the physics model."""

    physics_dt_s: float = param(0.002, "PyBullet step.", low=1e-4, high=0.01)
    substeps: int = param(5, "stepSimulation calls per 10 ms control step.", low=1, high=100)
    solver_iterations: int = param(10, "Bullet constraint solver iterations (contacts, limits).", low=1, high=1000)
    robot_spacing_m: float = param(6.0, "Distance between robots' floor patches in one client (at least "
                                   "`floor_size_m`).", low=0.5, high=1000.0)
    floor_size_m: float = param(4.0, "Side of each robot's square floor patch.", low=0.5, high=100.0)
    floor_cell_m: float = param(0.1, "Height-field resolution (and wavelength of the roughness); at most half "
                                "`floor_size_m`.", low=0.005, high=50.0)
    resolved_omega_dt: float = param(0.5, "A foot mode with omega x dt above this is deemed unresolved and damped.",
                                     low=0.0, high=2.0)
    unresolved_damping_ratio: float = param(0.2, "Damping ratio given to unresolved series-spring foot modes.",
                                            low=0.0, high=2.0)
    friction_speed_rad_per_s: float = param(0.5, "Unused since friction is exact (stiction: the hips' PyBullet "
                                            "motors, the knee rotor's step); kept so that configs written with it "
                                            "still load. It was the speed below which friction was linear.",
                                            low=1e-3, high=100.0)
    stop_snap_m: float = param(5e-5, "A foot slider this close inside one of its stops is put on it (see "
                               "`RobotGroup._hold_foot_stops`).", low=0.0, high=1e-3)
    floor: str = param("box", 'Floor model: "box" (a tilted box for the body and legs, and one plate per foot '
                       'tangent to the rough floor under it) or "height_field" (tilt and roughness in Bullet\'s '
                       "triangles; what the shipped policy trained on, where fast feet sink up to 5 mm and, on "
                       "rough floors, can fall through). See `for_floor`.", choices=tuple(FLOOR_CONTACTS))
    contact_breaking_threshold: float = param(
        0.6, "Bullet's `contactBreakingThreshold` factor (x a shape's size: 6 mm ahead of the 6 mm foot at 0.6; the "
        "height field's 0.02, PyBullet's default, is 0.2 mm). It is one global of the Bullet library, shared by "
        "every client in the process, read when a contact pair first meets: keep one floor kind per process.",
        low=1e-3, high=0.6)
    contact_erp: float = param(0.8, "Fraction of a contact's penetration the solver removes per step "
                               "(`contactERP`; PyBullet's default, and the height field's, is 0.08).",
                               low=0.0, high=1.0)
    plate_recentre_m: float = param(0.002, "Box floors: a foot plate is moved under its foot once the foot is this "
                                    "far (sideways) from where the plate was put; the plate is the plane of the "
                                    "floor's triangle there, so this bounds the error at creases.",
                                    low=1e-4, high=0.01)
    plate_reach_m: float = param(0.02, "Box floors: plates follow only feet whose foot point is within this (plus "
                                 "the foot radius) of the floor.", low=0.0, high=0.1)
    leg_collisions: bool = param(True, "Thighs collide too (a capsule along each femur, `Body.femur_radius_m`), so "
                                 "that a crouched or flipped robot lands on its knees; False: only body and feet "
                                 "collide (docs/model.md gives the measured cost).")
    flexure_damping_ratio: float = param(0.1, "Damping ratio of every series flexure's foot mode (the laminate's "
                                         "loss; at the flexure's stiffest point). With the knee rotor held by "
                                         "stiction nothing else damps a standing robot's bounce on its flexures.",
                                         low=0.0, high=2.0)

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
        (`tests/unit/sim/test_physics.py`, `PENETRATION_AT_2MS_M`).
        """
        # An unknown floor gets no contact settings here and is refused by __post_init__.
        return cls(**{"floor": floor, **FLOOR_CONTACTS.get(floor, {}), **overrides})

    def __post_init__(self):
        """Refuse values outside what the model is built and tested for, naming the field and the range."""
        check_fields(self)
        check_range("sim config", "robot_spacing_m", self.robot_spacing_m, self.floor_size_m, 1000.0,
                    error=ValueError)
        check_range("sim config", "floor_cell_m", self.floor_cell_m, 0.005, self.floor_size_m / 2, error=ValueError)

    @property
    def control_dt_s(self) -> float:
        """Duration of one control step."""
        return self.physics_dt_s * self.substeps


# ---------------------------------------------------------------- the task

@dataclass(frozen=True)
class TaskRanges:
    """Ranges of the task inputs a reset samples when none are given."""

    force_box: tuple[float, float, float, float] = param(
        tuple(INPUT_LIMITS[k] for k in ("px", "pz", "fx", "fz")),
        "Half-widths of the uniform box of [px, pz, fx, fz] (m, m, N, N).")
    vx_max_m_per_s: float = param(INPUT_LIMITS["vx"], "Commanded |vx| is uniform in [0, this].", low=0.0, high=10.0)
    wz_max_rad_per_s: float = param(INPUT_LIMITS["wz"], "Commanded wz is uniform in [-this, this].", low=0.0,
                                    high=10.0)

    def __post_init__(self):
        check_fields(self)


@dataclass(frozen=True)
class Randomization:
    """Domain randomisation ranges (the study's, legrepurpose/data/reference/README.md)."""

    floor_friction: tuple[float, float] = param((0.4, 1.0), "Floor friction coefficient, uniform in this range.")
    max_tilt_rad: float = param(float(np.deg2rad(5.0)), "Floor tilt about each horizontal axis, uniform up to this.",
                                low=0.0, high=0.5)
    max_roughness_m: float = param(0.01, "Peak height of the floor's random bumps, uniform up to this.",
                                   low=0.0, high=0.1)
    servo_scale: tuple[float, float] = param((0.9, 1.1), "Each servo parameter times a factor uniform in this range.")
    latency_s: tuple[float, float] = param((0.030, 0.070), "Observation latency, uniform in this range.")
    latency_jitter_s: float = param(0.005, "Step-to-step jitter of the latency.", low=0.0, high=0.1)
    disturbance_fraction: float = param(0.1, "Disturbance wrench: uniform up to this fraction of the applied force "
                                        "and moment, per axis, every step.", low=0.0, high=1.0)
    sensor_noise: bool = param(True, "Add the study's sensor noise to the observation.")
    random_yaw: bool = param(True, "Start each episode at a random heading.")
    terrain: bool = param(True, "Re-draw floor friction, tilt and roughness at each reset.")
    backlash_rad: tuple[float, float] = param((0.0, 0.0), "Servo backlash (rad), drawn uniformly per robot and joint "
                                              "at each reset; (0, 0) draws nothing (rigid).")

    def __post_init__(self):
        check_fields(self)
        low, high = self.backlash_rad
        if not 0.0 <= low <= high <= 0.2:
            raise ValueError(f"randomization: field 'backlash_rad' = {self.backlash_rad!r} must be (low, high) with "
                             "0 <= low <= high <= 0.2 rad")

    @staticmethod
    def none() -> Randomization:
        """No randomisation at all (tests, deterministic demos)."""
        return Randomization((0.8, 0.8), 0.0, 0.0, (1.0, 1.0), (0.0, 0.0), 0.0, 0.0, False, False, False)


@dataclass(frozen=True)
class Termination:
    """When an episode ends before its time limit.

    As in the study, an episode is *terminated* only when the simulation has
    failed (NaN state, a hip far beyond its limit). A flipped robot is not a
    failure: it lies there, penalised for each body contact, until the time
    limit. Ending it early would pay whenever the per-step reward is negative,
    as it is under the study's initial action noise (std 1: the action-rate
    term alone is about -0.8 per step), and would teach the policy to flip;
    our third laptop run showed exactly that. Leaving the robot's floor patch
    *truncates* the episode (bootstrapped), like the study's out-of-bounds.
    """

    max_hip_excess_rad: float = param(0.3, "A hip this far beyond its limit: the simulation has failed.",
                                      low=0.0, high=10.0)
    end_on_flip: bool = param(False, "Also terminate a flipped robot (body z axis' world-up component below "
                              "`min_up_z`).")
    min_up_z: float = param(0.0, "Flip threshold used when `end_on_flip` is set.", low=-1.0, high=1.0)
    max_patch_radius_m: float = param(1.8, "Leaving the robot's own floor patch (4 m square) truncates the episode.",
                                      low=0.0, high=1000.0)

    def __post_init__(self):
        check_fields(self)


# ---------------------------------------------------------------- the environment and the curriculum

@dataclass(frozen=True)
class EnvConfig:
    """Settings of the locomotion environment."""

    episode_steps: int = param(500, "5 s at 100 Hz, then truncation.", low=1, high=10**6)
    robots_per_client: int = param(16, "Robots in one PyBullet world (docs/model.md: 8 to 32 is fastest).",
                                   low=1, high=4096)
    sim: SimConfig = param(doc="The physics model.", factory=SimConfig)
    randomization: Randomization = param(doc="Domain randomisation.", factory=Randomization)
    task_ranges: TaskRanges = param(doc="Task inputs a reset samples when none are given.", factory=TaskRanges)
    termination: Termination = param(doc="When an episode ends early.", factory=Termination)
    gait_clock_hz: float = param(0.0, "Frequency of the gait clock appended to the observation (observation "
                                 "module); 0 = none, the study's.", low=0.0, high=10.0)
    action_bound: float = param(1.0, "Actions are clipped to [-this, this] before the joint targets nominal + "
                                "ACTION_SCALE_RAD x action are formed (then clipped to the joint limits); in (0, 3]. "
                                "1: hip targets within +-0.5 rad of nominal, what the shipped policy trained with; "
                                "the study's env does not clip at all, and 3 matches its observation clip.",
                                low=0.0, high=3.0)

    def __post_init__(self):
        check_fields(self)
        if not self.action_bound > 0.0:
            raise ValueError(f"env config: field 'action_bound' = {self.action_bound!r} is outside the allowed range "
                             "(0, 3]")


@dataclass(frozen=True)
class CurriculumConfig:
    """The curriculum rule's constants (paper Section II-B.2)."""

    grid_shape: tuple[int, int, int, int] = param((3, 3, 8, 8), "Number of cells along (px, pz, fx, fz).")
    step_px_m: float = param(0.1, "Cell width along the application point's x (body frame).")
    step_pz_m: float = param(0.05, "Cell width along the application point's z (body frame).")
    step_fx_n: float = param(1.0, "Cell width along the horizontal force.")
    step_fz_n: float = param(1.0, "Cell width along the vertical force.")
    lowest_px_m: float = param(-0.1, "Centre of the first cell along px (index 0).")
    lowest_pz_m: float = param(-0.05, "Centre of the first cell along pz (index 0).")
    lowest_fx_n: float = param(-3.5, "Centre of the first cell along fx (index 0).")
    lowest_fz_n: float = param(-3.5, "Centre of the first cell along fz (index 0).")
    threshold_rv: float = param(UNLOCK_THRESHOLD_RV, "EMA of episode-mean r_v (max 2) above which a cell unlocks "
                                "its neighbours (`task.limits.UNLOCK_THRESHOLD_RV`).", low=0.0, high=2.0)
    smoothing: float = param(0.1, "EMA smoothing factor alpha: ema <- ema + alpha (x - ema); in (0, 1].",
                             low=0.0, high=1.0)
    initial_ema: float = param(0.0, "EMA of a never-finished cell; the study's code starts every cell at 0 (not at "
                               "the first score).", low=0.0, high=2.0)
    start_cells: tuple[tuple[int, int, int, int], ...] = param(
        ((1, 1, 3, 3), (1, 1, 3, 4), (1, 1, 4, 3), (1, 1, 4, 4)),
        "Cells unlocked at the start for every design: p = 0, fx and fz centres at +-0.5 N.")
    vx_max_m_per_s: float = param(INPUT_LIMITS["vx"], "Commanded |vx| is uniform in [0, vx_max]; its sign is "
                                  "opposite to fx.", low=0.0, high=10.0)
    wz_max_rad_per_s: float = param(INPUT_LIMITS["wz"], "Commanded wz is uniform in [-wz_max, wz_max].",
                                    low=0.0, high=10.0)
    zero_score_if_terminated: bool = param(True, "Score a terminated (not truncated) episode as 0 instead of its "
                                           "mean r_v, as the study's code does.")

    def __post_init__(self) -> None:
        check_fields(self)
        if len(self.grid_shape) != 4 or min(self.grid_shape) < 1:
            raise ValueError(f"grid_shape must be 4 positive ints, got {self.grid_shape}")
        if np.any(self.steps <= 0):
            raise ValueError(f"steps must be positive, got {self.steps}")
        if not 0.0 < self.smoothing <= 1.0:
            raise ValueError(f"smoothing must be in (0, 1], got {self.smoothing}")
        cells = np.asarray(self.start_cells, dtype=np.int64).reshape(-1, 4)
        if len(cells) == 0 or np.any(cells < 0) or np.any(cells >= np.asarray(self.grid_shape)):
            raise ValueError(f"start_cells must be non-empty and inside {self.grid_shape}, got {self.start_cells}")

    @property
    def steps(self) -> np.ndarray:
        """Cell widths [4]: (m, m, N, N)."""
        return np.array([self.step_px_m, self.step_pz_m, self.step_fx_n, self.step_fz_n])

    @property
    def lower_centres(self) -> np.ndarray:
        """Centres of index-0 cells [4]: (m, m, N, N)."""
        return np.array([self.lowest_px_m, self.lowest_pz_m, self.lowest_fx_n, self.lowest_fz_n])

    @property
    def force_low(self) -> np.ndarray:
        """Lowest force application the grid can produce [4]: (m, m, N, N)."""
        return self.lower_centres - 0.5 * self.steps

    @property
    def force_high(self) -> np.ndarray:
        """Highest force application the grid can produce [4]: (m, m, N, N)."""
        return self.lower_centres + (np.asarray(self.grid_shape) - 0.5) * self.steps


# ---------------------------------------------------------------- training

MAX_MINUTES = 1e6
"""Largest `max_minutes` (about two years; 0 means no limit)."""
PRESET_NAMES = ("smoke", "laptop", "paper")
"""The named presets (`PRESETS`)."""


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run (a preset, optionally edited on the command line)."""

    preset: str = param("laptop", "The preset this config started from.", choices=PRESET_NAMES)
    num_workers: int = param(2, "Collector processes (0 = collect in the trainer's process with `Collector`).",
                             low=0, high=1024)
    robots_per_worker: int = param(32, "Robots in each worker's batched env.", low=1, high=4096)
    steps_per_update: int = param(32, "Control steps per robot per update.", low=2, high=10_000)
    epochs: int = param(5, "PPO epochs over each batch.", low=1, high=100)
    minibatches: int = param(4, "Minibatches per PPO epoch.", low=1, high=1024)
    total_updates: int = param(100_000, "Stop after this many updates.", low=1, high=10**9)
    max_minutes: float = param(0.0, "Stop (after a checkpoint) once this much wall time has passed; 0 = no limit.",
                               low=0.0, high=MAX_MINUTES)
    gamma: float = param(0.99, "Discount factor.", low=0.0, high=1.0)
    lmbda: float = param(0.95, "GAE lambda.", low=0.0, high=1.0)
    clip_epsilon: float = param(0.2, "PPO ratio clip.", low=0.0, high=1.0)
    entropy_coef: float = param(0.01, "PPO entropy bonus (the study's 0.01).", low=0.0, high=1.0)
    value_coef: float = param(0.5, "Weight of the value loss.", low=0.0, high=100.0)
    value_clip: float = param(0.2, "Clip of the value update.", low=0.0, high=100.0)
    max_grad_norm: float = param(0.5, "Gradient norm clip.", low=0.0, high=1e6)
    lr: float = param(1e-3, "Initial learning rate (then adapted on the KL; the study's 1e-3).", low=1e-7, high=1.0)
    kl_target: float = param(0.01, "KL per update the learning-rate rule aims at.", low=0.0, high=10.0)
    lr_factor: float = param(1.5, "Learning-rate change per update when the KL is off target.", low=1.0, high=100.0)
    lr_min: float = param(1e-5, "Lowest learning rate of the KL rule.", low=0.0, high=1.0)
    lr_max: float = param(1e-2, "Highest learning rate of the KL rule.", low=0.0, high=1.0)
    adam_eps: float = param(1e-5, "Adam's epsilon (the study's): below it, tiny noisy gradients no longer make "
                            "full lr-sized steps.", low=0.0, high=1.0)
    init_std: float = param(1.0, "Initial std of the white action noise (action units; the study's 1).",
                            low=0.01, high=2.7)
    gait_noise_std: float = param(0.0, "Initial sigma of the gait exploration noise (`exploration`; needs a gait "
                                  "clock); 0 = white noise only, the study's.", low=0.0, high=2.7)
    gait_noise_steps: int = param(100, "Steps between redraws of each robot's gait noise (and at every reset).",
                                  low=1, high=10**6)
    gait_noise_min: float = param(0.0, "Floor of the learned gait sigmas during training (0: none); evaluation uses "
                                  "the mean action anyway.", low=0.0, high=2.7)
    init_actor: str = param("", "Actor file (`legrepurpose warmstart`, or a checkpoint) whose mean network starts a "
                            "fresh run; '' = random.")
    critic_warmup_updates: int = param(0, "First updates that train the critic alone (the actor and the learning "
                                       "rate held), for a warm-started actor.", low=0, high=10**6)
    checkpoint_every: int = param(50, "Updates between checkpoints.", low=1, high=10**9)
    keep_checkpoints: int = param(3, "Newest checkpoints kept.", low=1, high=1000)
    seed: int = param(0, "Seed of the run (actor, critic, envs).")
    backend: str = param("local", "'local' (torch.multiprocessing workers) or 'ray' (TorchRL's Ray collector).",
                         choices=("local", "ray"))
    trainer_threads: int = param(1, "Torch threads of the PPO update (collector workers are idle meanwhile); 1 "
                                 "keeps updates bit-exact.", low=1, high=1024)
    env: EnvConfig = param(doc="The environment every worker builds.", factory=EnvConfig)
    symmetry: str = param("none", "Left-right symmetry in PPO (rl.symmetry): 'none', 'augment' (each minibatch plus "
                          "its mirror twins) or 'augment+loss' (also the mirror loss on the actor's mean); 'none' "
                          "trains exactly as before the option existed.", choices=("none", "augment", "augment+loss"))
    mirror_loss_coef: float = param(1.0, "Weight of the mirror loss (action units squared) in 'augment+loss'.",
                                    low=0.0, high=100.0)

    def __post_init__(self):
        check_fields(self)

    @property
    def n_envs(self) -> int:
        """Robots collecting in parallel over all workers."""
        return max(self.num_workers, 1) * self.robots_per_worker

    @property
    def frames_per_update(self) -> int:
        """Samples per PPO update."""
        return self.n_envs * self.steps_per_update

    def validate(self) -> TrainConfig:
        """The rules between fields (each field's own range is checked at construction): ValueError naming them."""
        if self.gait_noise_std > 0 and self.env.gait_clock_hz <= 0:
            raise ValueError("train config: field 'gait_noise_std' > 0 needs the gait clock: env.gait_clock_hz must be "
                             "in (0, 10] Hz")
        return self


def smoke() -> TrainConfig:
    """CI: a few updates in one process, in well under a minute."""
    return TrainConfig(preset="smoke", num_workers=0, robots_per_worker=8, steps_per_update=16, epochs=2,
                       minibatches=2, total_updates=4, checkpoint_every=2, env=EnvConfig(robots_per_client=8))


def laptop() -> TrainConfig:
    """The default: one collector worker per core of a 2-core machine, 128 robots x 128 steps = 16,384 samples
    per update.

    The study's PPO settings (entropy 0.01, initial action std 1, Adam eps
    1e-5) at a batch a third of its 51,200. Smaller batches fail here: the KL
    rule takes a constant step per update along the gradient, so a noisy
    gradient random-walks a warm-started gait away (docs/history.md). The
    longer rollouts also spend a smaller share of each update on starting the
    collector's iteration.
    """
    return TrainConfig(preset="laptop", robots_per_worker=64, steps_per_update=128, trainer_threads=2)


def paper() -> TrainConfig:
    """The study's scale: 1024 envs x 50 steps, 5 epochs of 5 minibatches, 300k updates (a cluster)."""
    return TrainConfig(preset="paper", num_workers=32, robots_per_worker=32, steps_per_update=50, epochs=5,
                       minibatches=5, total_updates=300_000, checkpoint_every=500)


PRESETS = {"smoke": smoke, "laptop": laptop, "paper": paper}
"""The presets by name (`PRESET_NAMES`)."""

TRAIN_FLAGS = ("num_workers", "robots_per_worker", "steps_per_update", "total_updates", "max_minutes", "seed",
               "backend", "checkpoint_every", "init_std", "gait_noise_std", "gait_noise_steps", "gait_noise_min",
               "init_actor", "critic_warmup_updates", "lr", "entropy_coef", "symmetry", "mirror_loss_coef",
               "env.gait_clock_hz", "env.action_bound")
"""The TrainConfig fields (dotted: nested) that `legrepurpose train` sets from flags over its preset."""
RESUME_OVERRIDABLE = ("max_minutes", "total_updates", "checkpoint_every", "entropy_coef", "steps_per_update",
                      "symmetry", "mirror_loss_coef", "env.action_bound")
"""Fields (dotted: nested) a resume may change. The first three only say how long to run; `entropy_coef`,
`steps_per_update`, `symmetry`, `mirror_loss_coef` and `env.action_bound` change the training itself from the
resume on, and each such change is recorded in the run's `resumes.jsonl` (rl.runner.train)."""


# ---------------------------------------------------------------- warm start and evaluation

SETTLE_STEPS = 100
"""Steps of each calibration trial left out of its means (gait start-up; `rl.prior`)."""


@dataclass(frozen=True)
class WarmStartConfig:
    """Settings of `warm_start` (the `legrepurpose warmstart` command)."""

    gait_clock_hz: float = param(6.0, "Gait clock of the trot and the actor, Hz. At 6 Hz a trot of amplitude 0.3 "
                                 "walks about as fast as at 4 Hz with a quarter of the yaw wobble.", low=0.5, high=10.0)
    grid_points: int = param(9, "Amplitudes per side in the calibration sweep, evenly over [-AMPLITUDE_MAX, "
                             "AMPLITUDE_MAX].", low=3, high=33)
    calibration_repeats: int = param(2, "Trials per design and amplitude pair.", low=1, high=100)
    calibration_steps: int = param(300, "Steps per calibration trial (the first SETTLE_STEPS left out).",
                                   low=SETTLE_STEPS + 1, high=10_000)
    robots: int = param(64, "Robots of the demonstration env.", low=1, high=4096)
    episodes: int = param(6, "Demonstration episodes.", low=1, high=10_000)
    steps: int = param(250, "Steps per demonstration episode.", low=1, high=500)
    noise_std: float = param(0.2, "Std of the noise added to the demonstrated actions.", low=0.0, high=1.0)
    epochs: int = param(30, "Behaviour-cloning epochs.", low=1, high=10_000)
    init_std: float = param(0.3, "Std of the saved actor's white noise (PPO may start from it, or set its own).",
                            low=0.01, high=2.7)
    seed: int = param(0, "Seed of the calibration, the demonstrations and the cloning.")

    def __post_init__(self):
        check_fields(self)


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation sweep."""

    trials: int = param(20, "Trials per cell (the paper used 200).", low=1, high=100_000)
    seconds: float = param(2.0, "Trial length.", low=0.0, high=60.0)
    settle_seconds: float = param(SETTLE_S, "Metrics are averaged from this time on (steady state); in (0, "
                                  "seconds).", low=0.0, high=60.0)
    cells: str = param("unlocked", "'unlocked' (the policy's curriculum), 'all' (the whole 3x3x8x8 grid) or 'start' "
                       "(four start cells).", choices=("unlocked", "all", "start"))
    cot_gate: str = param("measured", "'measured': COT where |mean vx| > 0.1 m/s (the study's code, which made the "
                          "paper's maps); 'command': where |vx_cmd| > 0.1 m/s (the paper's text).",
                          choices=COT_GATES)
    power_sampling: str = param("substep_mean", "COT's mean power: 'substep_mean' (every physics substep; ours) or "
                                "'step_end' (one sample per control step, as the study's code).",
                                choices=POWER_SAMPLINGS)
    cot_min_speed_m_per_s: float = param(COT_MIN_SPEED_M_PER_S, "COT is counted above this speed (`cot_gate`).",
                                         low=0.0, high=10.0)
    slip_speed_m_per_s: float = param(0.1, "A loaded foot moving faster than this horizontally counts as slipping "
                                      "(gait metric `slip_load_share`).", low=1e-3, high=10.0)
    batch_robots: int = param(64, "Robots simulated at once.", low=1, high=4096)
    seed: int = param(0, "Seed of the sampled forces and commands and of the env.")

    def __post_init__(self):
        check_fields(self)

    def validate(self) -> EvalConfig:
        """The rule between fields (each field's own range is checked at construction): ValueError naming them."""
        if not 0 < self.settle_seconds < self.seconds <= 60:
            raise ValueError("eval config: fields 'settle_seconds' < 'seconds' must lie in (0, 60] s")
        return self


# ---------------------------------------------------------------- JSON form and its versions

def to_dict(cfg) -> dict:
    """The JSON form of a config: {"version": CONFIG_VERSION, field: value, ...}, nested configs as objects and
    tuples as lists."""
    return {"version": CONFIG_VERSION, **json.loads(json.dumps(dataclasses.asdict(cfg), default=str))}


def _sim_v0(d: dict) -> dict:
    """Version 0 -> 1 of a sim section: one written before floors had a choice (no 'floor') is the height field with
    PyBullet's contacts, the only floor model then."""
    if "floor" not in d:
        d = {"floor": "height_field", **FLOOR_CONTACTS["height_field"], **d}
    return d


def _train_v0(d: dict) -> dict:
    """Version 0 -> 1 of a train config: runs written before `adam_eps` existed used torch's default epsilon (resume
    them as they ran); `robots_per_client` was a train field that the trainer put into the env config, and is now
    the env config's own."""
    d = {"adam_eps": 1e-8, **d}
    if "robots_per_client" in d:
        d["env"] = {**d.get("env", {}), "robots_per_client": d.pop("robots_per_client")}
    return d


MIGRATIONS: dict[type, dict[int, typing.Callable[[dict], dict]]] = {
    SimConfig: {0: _sim_v0},
    TrainConfig: {0: _train_v0},
}
"""Per config class, the function that upgrades its JSON form from version k to k + 1 (applied in order, from the
form's version up to CONFIG_VERSION; a class or step with none needs no change). A nested config is upgraded with
its parent's version."""


def _tuples(value):
    """JSON lists back to tuples (nested ones too)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def from_dict(cls, d: dict | None, version: int | None = None):
    """The config of class `cls` from its JSON form (`to_dict`), upgraded from an older version through
    MIGRATIONS; fields it lacks take their defaults. `version` is that of the enclosing form (for a section read
    on its own, like meta.json's sim); by default the form's own "version", 0 when absent."""
    d = dict(d or {})
    version = d.pop("version", 0) if version is None else version
    d.pop("version", None)
    if not isinstance(version, int) or not 0 <= version <= CONFIG_VERSION:
        raise ValueError(f"{owner_name(cls)}: version {version!r} is not one this code reads (0 to {CONFIG_VERSION})")
    for step in range(version, CONFIG_VERSION):
        migrate = MIGRATIONS.get(cls, {}).get(step)
        d = migrate(d) if migrate else d
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"{owner_name(cls)}: unknown field(s) {', '.join(map(repr, unknown))}; allowed: "
                         f"{', '.join(sorted(names))}")
    values = {}
    for name, value in d.items():
        kind = hints[name]
        values[name] = from_dict(kind, value, version) if dataclasses.is_dataclass(kind) else _tuples(value)
    return cls(**values)


def with_overrides(cfg, overrides: dict):
    """`cfg` with dotted field paths set (e.g. {"lr": 1e-4, "env.gait_clock_hz": 6.0}); each level is rebuilt, so
    every value is checked."""
    top, nested = {}, {}
    for path, value in overrides.items():
        head, _, rest = path.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            top[head] = value
    for head, sub in nested.items():
        top[head] = with_overrides(getattr(cfg, head), sub)
    return replace(cfg, **top)


def field_at(cls, path: str):
    """(config class, dataclass field) of a dotted field path of `cls`, e.g. (EnvConfig, gait_clock_hz's field)."""
    head, _, rest = path.partition(".")
    f = next((f for f in fields(cls) if f.name == head), None)
    if f is None:
        raise ValueError(f"{owner_name(cls)}: no field {head!r}")
    return field_at(typing.get_type_hints(cls)[head], rest) if rest else (cls, f)


RUN_CONFIGS = (SimConfig, TaskRanges, Randomization, Termination, EnvConfig, CurriculumConfig, TrainConfig,
               WarmStartConfig, EvalConfig)
"""Every run config declared here."""
