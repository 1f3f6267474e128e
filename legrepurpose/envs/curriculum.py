"""Per-design force curriculum (paper Section II-B.2) and the TorchRL Transform that samples from it.

The force application space is a 3 x 3 x 8 x 8 grid over (px, pz, fx, fz). A
cell is an index tuple (ix, iz, ifx, ifz); its centre is
``lower_centre + index * step``. Each design starts with the four cells around
the origin and grows by unlocking the eight axis neighbours (+-1 on each axis,
inside the grid) of any cell whose EMA of the per-episode mean velocity reward
exceeds the threshold.

Who owns what:

- `ForceCurriculum` holds the whole state (unlocked mask, EMA, counts). The
  trainer owns it, updates it from collected batches
  (`ForceCurriculum.update_from_batch`) and checkpoints it (`state_dict`).
- `CurriculumTransform` only samples: at each reset it draws a design, a cell,
  a force application and a velocity command for the robots being reset and
  writes them into the reset tensordict, and it stamps every step with the
  robot's `"curriculum_cell"` so the trainer can attribute finished episodes.

Across processes: statistics flow worker -> trainer inside the rollout (root
`"design"`; under `"next"`: `"curriculum_cell"`, `"episode_rv_mean"`, `"done"`,
`"terminated"`), and the trainer calls `curriculum.update_from_batch(batch)` on
each collected batch. The unlocked mask flows trainer -> workers by shared
memory handed over by reference, never looked up by name:

- single-process `Collector`: the transform holds the trainer's
  `ForceCurriculum` itself; updates are seen at the next reset.
- `MultiSyncCollector` (tested; other multi-process wrappers untested): give one
  ``EnvCreator(functools.partial(make_env, curriculum, seed=i))`` per worker.
  `EnvCreator` builds a shadow env in the trainer's process, takes its
  `state_dict()` (the transform's extra state, the tensordict
  ``{"unlocked_mask": curriculum.unlocked_tensor}``), moves it to shared memory
  in place and passes it to each worker, whose transform adopts it in
  `set_extra_state`. From then on the trainer's in-place writes to
  `curriculum.unlocked` are what workers sample from. (A plain callable would be
  cloudpickled by value, and `update_policy_weights_(model_id="env.transform[0]")`
  fails in torchrl 0.15 because the multi-process collector's own process has no
  `env` to resolve the model id against.)

Growth is monotone, so a worker reading the mask while the trainer writes it
sees a valid (old or new) set for every cell.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform

from ..config import CurriculumConfig

# Keys of the contract with the env (legrepurpose.envs.leg_env) and the trainer.
DESIGN_KEY = "design"
FORCE_KEY = "force_application"
VELOCITY_KEY = "velocity_command"
CELL_KEY = "curriculum_cell"
RV_MEAN_KEY = "episode_rv_mean"


# ---------------------------------------------------------------- pure maths

def cell_centres(idx: np.ndarray, config: CurriculumConfig = CurriculumConfig()) -> np.ndarray:
    """Centres [..., 4] (px m, pz m, fx N, fz N) of cells with indices idx [..., 4] (int)."""
    return config.lower_centres + np.asarray(idx) * config.steps


def axis_neighbour_candidates(cells: np.ndarray, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """All 8 axis neighbours of cells [m, 4]: (neighbours [m, 8, 4], inside-the-grid mask [m, 8]).

    Order: +axis0, -axis0, +axis1, -axis1, ... (rows of I_4 and -I_4 interleaved).
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 4)
    eye = np.eye(4, dtype=np.int64)
    offsets = np.stack([eye, -eye], axis=1).reshape(8, 4)
    neighbours = cells[:, None, :] + offsets[None, :, :]
    inside = np.all((neighbours >= 0) & (neighbours < np.asarray(shape)), axis=-1)
    return neighbours, inside


def axis_neighbours(idx: tuple[int, int, int, int], shape: tuple[int, ...]) -> list[tuple[int, ...]]:
    """The axis neighbours of one cell that lie inside the grid (8 for an interior cell), as index tuples."""
    neighbours, inside = axis_neighbour_candidates(np.asarray(idx)[None], shape)
    return [tuple(int(v) for v in n) for n in neighbours[0][inside[0]]]


def ema_update(ema: np.ndarray, x: np.ndarray, alpha: float) -> np.ndarray:
    """Exponential moving average step: ema + alpha (x - ema), elementwise."""
    return ema + alpha * (np.asarray(x) - ema)


def episodes_to_pass(score, threshold: float, alpha: float, initial_ema: float = 0.0) -> np.ndarray:
    """Episodes, each scoring `score`, that take an EMA from `initial_ema` above `threshold`.

    After n such episodes the EMA is s + (e0 - s) (1 - alpha)^n, so n is the least integer with
    (1 - alpha)^n < (s - threshold) / (s - e0): 0 where e0 already exceeds the threshold, inf where the score
    does not. Elementwise over `score`; float, so that inf fits.
    """
    s = np.asarray(score, dtype=float)
    if initial_ema > threshold:
        return np.zeros_like(s)
    out = np.full_like(s, np.inf)
    above = s > threshold
    if alpha >= 1.0:
        out[above] = 1.0
        return out
    ratio = (s[above] - threshold) / (s[above] - initial_ema)
    out[above] = np.floor(np.log(ratio) / np.log1p(-alpha)) + 1.0
    return out


def bias_corrected_ema(ema, count, alpha: float, initial_ema: float = 0.0) -> np.ndarray:
    """The EMA without its start: (ema - e0 w^n) / (1 - w^n) with w = 1 - alpha, the mean of the n scores it has
    folded in, weighted as the EMA weighs them (weights alpha w^(n-k) sum to 1 - w^n). NaN where n = 0."""
    ema = np.asarray(ema, dtype=float)
    n = np.asarray(count)
    start = (1.0 - alpha) ** n
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (ema - initial_ema * start) / (1.0 - start), np.nan)


def sample_cells(unlocked: np.ndarray, designs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One cell [n, 4] uniformly among the unlocked cells of each design; unlocked [D, *grid] bool, designs [n]."""
    designs = np.asarray(designs, dtype=np.int64).reshape(-1)
    flat = unlocked.reshape(unlocked.shape[0], -1)[designs]  # [n, n_cells]
    n_open = flat.sum(axis=1)
    if np.any(n_open == 0):
        raise ValueError("a design has no unlocked cell")
    k = rng.integers(0, n_open)  # [n], k-th open cell of each row
    flat_index = np.argmax(np.cumsum(flat, axis=1) > k[:, None], axis=1)
    return np.stack(np.unravel_index(flat_index, unlocked.shape[1:]), axis=-1).astype(np.int64)


def sample_force_and_command(cells: np.ndarray, rng: np.random.Generator,
                             config: CurriculumConfig) -> tuple[np.ndarray, np.ndarray]:
    """Force applications [n, 4] uniform within the cells [n, 4], and velocity commands [n, 2] (vx m/s, wz rad/s).

    vx has magnitude uniform in [0, vx_max] and the sign opposite to fx (positive when fx <= 0,
    as in the study's code); wz is uniform in [-wz_max, wz_max].
    """
    n = len(cells)
    centres = cell_centres(cells, config)
    force = centres + (rng.random((n, 4)) - 0.5) * config.steps
    speed = rng.uniform(0.0, config.vx_max_m_per_s, n)
    vx = np.where(force[:, 2] > 0, -speed, speed)
    wz = rng.uniform(-config.wz_max_rad_per_s, config.wz_max_rad_per_s, n)
    return force, np.stack([vx, wz], axis=-1)


def frontier_masks(unlocked: np.ndarray, ema: np.ndarray, count: np.ndarray, threshold: float,
                   min_episodes: int) -> dict[str, np.ndarray]:
    """Masks [D, *grid] of `frontier_counts`' kinds of cell: "passed", "frontier", "frontier_converged" and
    "frontier_unvisited"."""
    unlocked = np.asarray(unlocked, bool)
    passed = unlocked & (np.asarray(ema) > threshold)
    frontier = unlocked & ~passed
    converged = frontier & (np.asarray(count) >= min_episodes)
    return {"passed": passed, "frontier": frontier, "frontier_converged": converged,
            "frontier_unvisited": frontier & ~converged}


def frontier_counts(unlocked: np.ndarray, ema: np.ndarray, count: np.ndarray, threshold: float,
                    min_episodes: int) -> dict[str, np.ndarray]:
    """Per design [D] counts of what holds the curriculum back, from its state arrays [D, *grid].

    - ``unlocked``: cells open for training; ``passed``: unlocked with EMA above `threshold` (their
      neighbours are open);
    - ``frontier``: unlocked but not passed; of these, ``frontier_converged`` have at least `min_episodes`
      finished episodes, so their EMA no longer remembers its start (weight (1 - alpha)^n) and reads what
      the policy does there, while ``frontier_unvisited`` have fewer: more samples alone would settle them;
    - ``locked_next``: locked cells with an unlocked axis neighbour (what the next passes would open);
    - ``frontier_median_ema``: the median EMA over the frontier cells (NaN if none).
    """
    unlocked = np.asarray(unlocked, bool)
    d = unlocked.shape[0]
    masks = frontier_masks(unlocked, ema, count, threshold, min_episodes)
    frontier = masks["frontier"]
    grown = np.zeros_like(unlocked)
    for axis in range(1, unlocked.ndim):
        for shift in (1, -1):
            moved = np.roll(unlocked, shift, axis=axis)
            edge = [slice(None)] * unlocked.ndim
            edge[axis] = 0 if shift == 1 else -1
            moved[tuple(edge)] = False
            grown |= moved
    flat = lambda m: m.reshape(d, -1).sum(axis=1)  # noqa: E731
    median = np.array([np.median(ema[i][frontier[i]]) if frontier[i].any() else np.nan for i in range(d)])
    return {"unlocked": flat(unlocked), **{k: flat(m) for k, m in masks.items()},
            "locked_next": flat(grown & ~unlocked), "frontier_median_ema": median}


# ---------------------------------------------------------------- state

class ForceCurriculum:
    """Curriculum state of every design: unlocked mask, EMA and episode count per cell.

    Arrays (all [n_designs, 3, 3, 8, 8]): `unlocked` bool, `ema` float64 (r_v units, 0..2),
    `count` int64 (finished episodes). The unlocked mask lives in the CPU torch tensor
    `unlocked_tensor` (the only part collector workers need; `share_memory_()` puts it in
    shared memory) and `unlocked` is a fresh zero-copy numpy view of it. All state is
    modified in place only.
    """

    def __init__(self, n_designs: int, config: CurriculumConfig = CurriculumConfig()) -> None:
        self.config = config
        self.n_designs = int(n_designs)
        shape = (self.n_designs, *config.grid_shape)
        self.unlocked_tensor = torch.zeros(shape, dtype=torch.bool)
        self.ema = np.full(shape, config.initial_ema, dtype=np.float64)
        self.count = np.zeros(shape, dtype=np.int64)
        start = np.asarray(config.start_cells, dtype=np.int64)
        self.unlocked[:, start[:, 0], start[:, 1], start[:, 2], start[:, 3]] = True

    @property
    def unlocked(self) -> np.ndarray:
        """Unlocked mask [n_designs, *grid] bool: a view of `unlocked_tensor` (writes go through).

        Taken afresh at each access, because `share_memory_()` moves the tensor's storage.
        """
        return self.unlocked_tensor.numpy()

    def share_memory_(self) -> ForceCurriculum:
        """Move the unlocked mask to shared memory, so worker copies (pickled by torch.multiprocessing) see updates."""
        self.unlocked_tensor.share_memory_()
        return self

    def sample(self, designs: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For designs [n]: cells [n, 4] int64, force applications [n, 4] (px m, pz m, fx N, fz N),
        velocity commands [n, 2] (vx m/s, wz rad/s). Draws cells first, then forces, then commands."""
        cells = sample_cells(self.unlocked, designs, rng)
        force, command = sample_force_and_command(cells, rng, self.config)
        return cells, force, command

    def update(self, designs: np.ndarray, cells: np.ndarray, episode_mean_rv: np.ndarray) -> None:
        """Fold finished episodes (designs [m], cells [m, 4], scores [m]) into the EMAs, unlocking as it goes.

        Episodes are applied in the given order. Episodes of the same (design, cell) are applied
        one after another (in rounds: each round takes the earliest remaining episode of every cell),
        and the unlock test runs after every single update, as in the study's per-episode loop.
        """
        designs = np.asarray(designs, dtype=np.int64).reshape(-1)
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 4)
        scores = np.asarray(episode_mean_rv, dtype=np.float64).reshape(-1)
        flat = np.ravel_multi_index((designs, *cells.T), self.unlocked.shape)
        remaining = np.arange(len(flat))
        while remaining.size:
            _, first = np.unique(flat[remaining], return_index=True)
            batch = remaining[first]
            self._update_distinct(flat[batch], scores[batch])
            remaining = np.delete(remaining, first)

    def _update_distinct(self, flat: np.ndarray, scores: np.ndarray) -> None:
        """One EMA step on distinct flat cell indices [k], then unlock neighbours of those above threshold."""
        ema, count = self.ema.reshape(-1), self.count.reshape(-1)
        ema[flat] = ema_update(ema[flat], scores, self.config.smoothing)
        count[flat] += 1
        passed = flat[ema[flat] > self.config.threshold_rv]
        if passed.size == 0:
            return
        design, *cell = np.unravel_index(passed, self.unlocked.shape)
        neighbours, inside = axis_neighbour_candidates(np.stack(cell, axis=-1), self.config.grid_shape)
        design = np.broadcast_to(design[:, None], inside.shape)[inside]
        neighbours = neighbours[inside]
        self.unlocked[design, neighbours[:, 0], neighbours[:, 1], neighbours[:, 2], neighbours[:, 3]] = True

    def update_from_batch(self, batch: TensorDictBase) -> int:
        """Update from a collected rollout batch; returns the number of finished episodes used.

        Reads root `"design"` [..., ] and, under `"next"`, `"done"`, `"curriculum_cell"`,
        `"episode_rv_mean"` and (optional) `"terminated"`. Episodes are applied in time order
        (the batch's `"time"` dimension, if named, else the last batch dimension), then robot order.
        """
        dims = list(batch.names) if any(n is not None for n in batch.names) else [None] * batch.batch_dims
        t = dims.index("time") if "time" in dims else batch.batch_dims - 1

        def flat(key, width: int | None = None) -> np.ndarray:
            value = batch.get(key).movedim(t, 0) if batch.batch_dims else batch.get(key)
            value = value.reshape(-1, width) if width else value.reshape(-1)
            return value.detach().cpu().numpy()

        done = flat(("next", "done")).astype(bool)
        if not done.any():
            return 0
        scores = flat(("next", RV_MEAN_KEY)).astype(np.float64)
        if self.config.zero_score_if_terminated and ("next", "terminated") in batch.keys(True):
            scores = np.where(flat(("next", "terminated")).astype(bool), 0.0, scores)
        cell_key = ("next", CELL_KEY) if ("next", CELL_KEY) in batch.keys(True) else CELL_KEY
        self.update(flat(DESIGN_KEY)[done], flat(cell_key, 4)[done], scores[done])
        return int(done.sum())

    def n_unlocked(self) -> np.ndarray:
        """Number of unlocked cells per design [n_designs]."""
        return self.unlocked.reshape(self.n_designs, -1).sum(axis=1)

    def unlocked_cells(self, design: int) -> list[tuple[int, int, int, int]]:
        """Index tuples of one design's unlocked cells, in C order."""
        return [tuple(int(v) for v in c) for c in np.argwhere(self.unlocked[design])]

    def state_dict(self) -> dict:
        """Plain, picklable copy of the whole state (numpy arrays and python values)."""
        return {"version": 1, "config": asdict(self.config), "n_designs": self.n_designs,
                "unlocked": self.unlocked.copy(), "ema": self.ema.copy(), "count": self.count.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore a `state_dict()` exactly, in place (shared memory stays shared); do it before collecting."""
        if state["n_designs"] != self.n_designs or tuple(state["config"]["grid_shape"]) != self.config.grid_shape:
            raise ValueError("curriculum state has a different number of designs or grid shape")
        self.unlocked[...] = state["unlocked"]
        self.ema[...] = state["ema"]
        self.count[...] = state["count"]


# ---------------------------------------------------------------- transform

class CurriculumTransform(Transform):
    """Samples design, force application and velocity command at each reset, from a ForceCurriculum.

    Before the base env's reset, for the robots in `"_reset"` (all if absent or at the first
    reset) it draws a design uniformly over the curriculum's designs, then a cell, a force
    application and a velocity command, and writes `"design"` int64 [n], `"force_application"`
    float32 [n, 4] (px m, pz m, fx N, fz N) and `"velocity_command"` float32 [n, 2] (vx m/s,
    wz rad/s) for all robots (others keep their values). It writes `"curriculum_cell"` int64 [n, 4]
    into every reset and step output. It never updates the curriculum: the trainer does.

    Its module state (`state_dict()`, via `get_extra_state`) is the tensordict
    ``{"unlocked_mask": curriculum.unlocked_tensor}``, the sampling state, shared not copied:
    loading a state whose mask is in shared memory adopts that memory (as `VecNorm` does),
    which is how `EnvCreator` links worker copies to the trainer's mask (module docstring).
    Give each worker its own `seed`.
    """

    def __init__(self, curriculum: ForceCurriculum, seed: int | None = None) -> None:
        super().__init__(in_keys=[], out_keys=[CELL_KEY])
        self.curriculum = curriculum
        self.rng = np.random.default_rng(seed)
        self._current: dict[str, np.ndarray] | None = None

    def get_extra_state(self) -> TensorDict:
        """The sampling state: the curriculum's unlocked mask itself (no copy)."""
        return TensorDict({"unlocked_mask": self.curriculum.unlocked_tensor}, batch_size=[])

    def set_extra_state(self, state: TensorDictBase) -> None:
        """Adopt a shared-memory mask (link to the trainer's); copy any other mask in place."""
        mask = state["unlocked_mask"]
        if mask.is_shared() and mask.shape == self.curriculum.unlocked_tensor.shape:
            self.curriculum.unlocked_tensor = mask
        else:
            self.curriculum.unlocked_tensor.copy_(mask)

    @property
    def config(self) -> CurriculumConfig:
        """The curriculum's constants."""
        return self.curriculum.config

    def curriculum_state_dict(self) -> dict:
        """The wrapped curriculum's full state (for checkpoints; the trainer's object is authoritative)."""
        return self.curriculum.state_dict()

    def load_curriculum_state_dict(self, state: dict) -> None:
        """Load a full curriculum state in place (seen by workers sharing the mask's memory)."""
        self.curriculum.load_state_dict(state)

    def _generator(self) -> np.random.Generator:
        """The base env's seeded generator when it has one (so env.set_seed reseeds sampling), else our own."""
        parent = self.parent
        base = getattr(parent, "base_env", None) if parent is not None else None
        rng = getattr(base, "rng", None)
        return rng if isinstance(rng, np.random.Generator) else self.rng

    def _sample(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """n designs [n], cells [n, 4], forces [n, 4] and commands [n, 2] from the env's (or own) generator."""
        rng = self._generator()
        designs = rng.integers(0, self.curriculum.n_designs, n)
        cells = sample_cells(self.curriculum.unlocked, designs, rng)
        force, command = sample_force_and_command(cells, rng, self.config)
        return designs, cells, force, command

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        tensordict = super()._reset_env_preprocess(tensordict)
        if tensordict is None:
            parent = self.parent
            tensordict = TensorDict(batch_size=parent.batch_size, device=parent.device)
        n = int(np.prod(tensordict.batch_size))
        mask = tensordict.get("_reset", None)
        mask = np.ones(n, bool) if mask is None else mask.reshape(n, -1).any(-1).cpu().numpy()
        if self._current is None or len(self._current[CELL_KEY]) != n:
            mask = np.ones(n, bool)
            self._current = {DESIGN_KEY: np.zeros(n, np.int64), CELL_KEY: np.zeros((n, 4), np.int64),
                             FORCE_KEY: np.zeros((n, 4), np.float32), VELOCITY_KEY: np.zeros((n, 2), np.float32)}
        drawn = self._sample(int(mask.sum()))
        for key, value in zip((DESIGN_KEY, CELL_KEY, FORCE_KEY, VELOCITY_KEY), drawn, strict=True):
            self._current[key][mask] = value
        for key in (DESIGN_KEY, FORCE_KEY, VELOCITY_KEY):
            tensordict.set(key, self._as_tensor(key, tensordict))
        return tensordict

    def _as_tensor(self, key: str, like: TensorDictBase) -> torch.Tensor:
        """The current per-robot value of key, shaped to like's batch size and on its device."""
        value = torch.as_tensor(self._current[key].copy(), device=like.device)
        return value.reshape(*like.batch_size, *value.shape[1:])

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        for key in (DESIGN_KEY, FORCE_KEY, VELOCITY_KEY):
            if key not in tensordict_reset.keys():
                tensordict_reset.set(key, self._as_tensor(key, tensordict_reset))
        tensordict_reset.set(CELL_KEY, self._as_tensor(CELL_KEY, tensordict_reset))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(CELL_KEY, self._as_tensor(CELL_KEY, next_tensordict))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch, device = observation_spec.shape, observation_spec.device
        high = torch.tensor(self.config.grid_shape, dtype=torch.int64) - 1
        observation_spec[CELL_KEY] = Bounded(low=torch.zeros(4, dtype=torch.int64).expand(*batch, 4),
                                             high=high.expand(*batch, 4), shape=(*batch, 4),
                                             dtype=torch.int64, device=device)
        return observation_spec

    def transform_state_spec(self, state_spec: Composite) -> Composite:
        batch, device, cfg = state_spec.shape, state_spec.device, self.config
        specs = {
            DESIGN_KEY: Bounded(low=0, high=self.curriculum.n_designs - 1, shape=batch,
                                dtype=torch.int64, device=device),
            FORCE_KEY: Bounded(low=torch.tensor(cfg.force_low, dtype=torch.float32).expand(*batch, 4),
                               high=torch.tensor(cfg.force_high, dtype=torch.float32).expand(*batch, 4),
                               shape=(*batch, 4), dtype=torch.float32, device=device),
            VELOCITY_KEY: Bounded(
                low=torch.tensor([-cfg.vx_max_m_per_s, -cfg.wz_max_rad_per_s]).expand(*batch, 2),
                high=torch.tensor([cfg.vx_max_m_per_s, cfg.wz_max_rad_per_s]).expand(*batch, 2),
                shape=(*batch, 2), dtype=torch.float32, device=device),
        }
        parent = self.parent
        observed = parent.full_observation_spec.keys() if parent is not None else ()
        for key, spec in specs.items():
            # The env may already declare these, as state or (echoed back) as observations.
            if key not in state_spec.keys() and key not in observed:
                state_spec[key] = spec
        return state_spec
