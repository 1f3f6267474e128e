"""Training configuration: the typed `TrainConfig`, its presets, and its JSON form (run folders, checkpoints)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from .envs.leg_env import EnvConfig
from .robot.design import check_range
from .task import locomotion as task

SYMMETRY_MODES = ("none", "augment", "augment+loss")
"""Allowed `symmetry` values (rl.symmetry)."""
MAX_MINUTES = 1e6
"""Largest `max_minutes` (about two years; 0 means no limit)."""


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run (a preset, optionally edited on the command line)."""

    preset: str = "laptop"
    num_workers: int = 2
    """Collector processes (0 = collect in the trainer's process with `Collector`)."""
    robots_per_worker: int = 32
    """Robots in each worker's batched env."""
    steps_per_update: int = 32
    """Control steps per robot per update."""
    epochs: int = 5
    minibatches: int = 4
    total_updates: int = 100_000
    max_minutes: float = 0.0
    """Stop (after a checkpoint) once this much wall time has passed; 0 = no limit."""
    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coef: float = 0.01
    value_coef: float = 0.5
    value_clip: float = 0.2
    max_grad_norm: float = 0.5
    lr: float = 1e-3
    kl_target: float = 0.01
    lr_factor: float = 1.5
    lr_min: float = 1e-5
    lr_max: float = 1e-2
    adam_eps: float = 1e-5
    """Adam's epsilon (the study's): below it, tiny noisy gradients no longer make full lr-sized steps."""
    init_std: float = 1.0
    """Initial std of the white action noise (action units; the study's 1)."""
    gait_noise_std: float = 0.0
    """Initial sigma of the gait exploration noise (`exploration`); 0 = white noise only, the study's."""
    gait_noise_steps: int = 100
    """Steps between redraws of each robot's gait noise (and at every reset)."""
    gait_noise_min: float = 0.0
    """Floor of the learned gait sigmas during training (0: none); evaluation uses the mean action anyway."""
    init_actor: str = ""
    """Actor file (`legrepurpose warmstart`, or a checkpoint) whose mean network starts a fresh run; '' = random."""
    critic_warmup_updates: int = 0
    """First updates that train the critic alone (the actor and the learning rate held), for a warm-started actor."""
    checkpoint_every: int = 50
    keep_checkpoints: int = 3
    seed: int = 0
    backend: str = "local"
    """'local' (torch.multiprocessing workers) or 'ray' (TorchRL's Ray collector)."""
    robots_per_client: int = 16
    trainer_threads: int = 1
    """Torch threads of the PPO update (collector workers are idle meanwhile); 1 keeps updates bit-exact."""
    env: EnvConfig = field(default_factory=EnvConfig)
    symmetry: str = "none"
    """Left-right symmetry in PPO (rl.symmetry): 'none', 'augment' (each minibatch plus its mirror twins) or
    'augment+loss' (also the mirror loss on the actor's mean); 'none' trains exactly as before the option existed."""
    mirror_loss_coef: float = 1.0
    """Weight of the mirror loss (action units squared) in 'augment+loss'."""

    @property
    def n_envs(self) -> int:
        """Robots collecting in parallel over all workers."""
        return max(self.num_workers, 1) * self.robots_per_worker

    @property
    def frames_per_update(self) -> int:
        """Samples per PPO update."""
        return self.n_envs * self.steps_per_update

    def validate(self) -> TrainConfig:
        """Raise ValueError naming the field and the allowed range for any bad value."""
        checks = {
            "num_workers": (self.num_workers, 0, 1024), "robots_per_worker": (self.robots_per_worker, 1, 4096),
            "steps_per_update": (self.steps_per_update, 2, 10_000), "epochs": (self.epochs, 1, 100),
            "minibatches": (self.minibatches, 1, 1024), "total_updates": (self.total_updates, 1, 10**9),
            "lr": (self.lr, 1e-7, 1.0), "checkpoint_every": (self.checkpoint_every, 1, 10**9),
            "keep_checkpoints": (self.keep_checkpoints, 1, 1000), "init_std": (self.init_std, 0.01, 2.7),
            "gait_noise_std": (self.gait_noise_std, 0.0, 2.7), "gait_noise_steps": (self.gait_noise_steps, 1, 10**6),
            "gait_noise_min": (self.gait_noise_min, 0.0, 2.7),
            "critic_warmup_updates": (self.critic_warmup_updates, 0, 10**6),
            "entropy_coef": (self.entropy_coef, 0.0, 1.0), "max_minutes": (self.max_minutes, 0.0, MAX_MINUTES),
            "mirror_loss_coef": (self.mirror_loss_coef, 0.0, 100.0),
        }
        for name, (value, low, high) in checks.items():
            check_range("train config", name, value, low, high, error=ValueError)
        if self.gait_noise_std > 0 and self.env.gait_clock_hz <= 0:
            raise ValueError("train config: field 'gait_noise_std' > 0 needs the gait clock: env.gait_clock_hz must be "
                             "in (0, 10] Hz")
        if self.symmetry not in SYMMETRY_MODES:
            raise ValueError(f"train config: field 'symmetry' = {self.symmetry!r}; allowed: "
                             + ", ".join(repr(m) for m in SYMMETRY_MODES))
        if self.backend not in ("local", "ray"):
            raise ValueError(f"train config: field 'backend' = {self.backend!r}; allowed: 'local', 'ray'")
        return self


def smoke() -> TrainConfig:
    """CI: a few updates in one process, in well under a minute."""
    return TrainConfig(preset="smoke", num_workers=0, robots_per_worker=8, steps_per_update=16, epochs=2,
                       minibatches=2, total_updates=4, checkpoint_every=2, robots_per_client=8)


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


def config_to_dict(cfg: TrainConfig) -> dict:
    """JSON-ready config."""
    return json.loads(json.dumps(asdict(cfg), default=str))


def config_from_dict(d: dict) -> TrainConfig:
    """Inverse of config_to_dict (nested env config included)."""
    from .sim.robot_group import SimConfig

    env = dict(d.get("env", {}))
    env_cfg = EnvConfig(
        episode_steps=env.get("episode_steps", 500), robots_per_client=env.get("robots_per_client", 16),
        sim=SimConfig.from_dict(env.get("sim")), randomization=task.Randomization(**{
            k: tuple(v) if isinstance(v, list) else v for k, v in env.get("randomization", {}).items()}),
        task_ranges=task.TaskRanges(**{k: tuple(v) if isinstance(v, list) else v
                                       for k, v in env.get("task_ranges", {}).items()}),
        termination=task.Termination(**env.get("termination", {})),
        gait_clock_hz=env.get("gait_clock_hz", 0.0),
    )
    top = {k: v for k, v in d.items() if k != "env"}
    # Runs written before the field existed used torch's default epsilon: resume them as they ran.
    top.setdefault("adam_eps", 1e-8)
    return TrainConfig(**top, env=env_cfg)


RESUME_OVERRIDABLE = ("max_minutes", "total_updates", "checkpoint_every", "entropy_coef", "steps_per_update",
                      "symmetry", "mirror_loss_coef")
"""Fields a resume may change. The first three only say how long to run; `entropy_coef`, `steps_per_update`,
`symmetry` and `mirror_loss_coef` change the training itself from the resume on, and each such change is
recorded in the run's `resumes.jsonl` (rl.runner.train)."""
