"""Properties of the force curriculum rule (paper Section II-B.2) and of its TorchRL transform."""

from __future__ import annotations

import functools
import pickle

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, EnvCreator, TransformedEnv
from torchrl.envs.utils import RandomPolicy, check_env_specs

from legrepurpose.config import CurriculumConfig
from legrepurpose.envs.curriculum import (
    CurriculumTransform,
    ForceCurriculum,
    axis_neighbours,
    bias_corrected_ema,
    cell_centres,
    ema_update,
    episodes_to_pass,
    frontier_counts,
)

GRID = (3, 3, 8, 8)
START = {(1, 1, 3, 3), (1, 1, 3, 4), (1, 1, 4, 3), (1, 1, 4, 4)}


# ---------------------------------------------------------------- pure rule

def test_interior_cell_has_exactly_its_eight_axis_neighbours():
    """An interior cell's neighbours are exactly +-1 on each of the four axes, in +/- axis order."""
    assert axis_neighbours((1, 1, 4, 4), GRID) == [
        (2, 1, 4, 4), (0, 1, 4, 4), (1, 2, 4, 4), (1, 0, 4, 4),
        (1, 1, 5, 4), (1, 1, 3, 4), (1, 1, 4, 5), (1, 1, 4, 3)]


def test_corner_cells_have_only_in_grid_neighbours():
    """At the grid's corners only the four inward neighbours exist; nothing outside the grid is listed."""
    assert axis_neighbours((0, 0, 0, 0), GRID) == [(1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1)]
    assert axis_neighbours((2, 2, 7, 7), GRID) == [(1, 2, 7, 7), (2, 1, 7, 7), (2, 2, 6, 7), (2, 2, 7, 6)]
    assert axis_neighbours((0, 1, 7, 3), GRID) == [(1, 1, 7, 3), (0, 2, 7, 3), (0, 0, 7, 3),
                                                   (0, 1, 6, 3), (0, 1, 7, 4), (0, 1, 7, 2)]


def test_cell_centres_match_the_paper_grid():
    """Index 0 and the last index sit at the grid's bounds: -+[0.1 m, 0.05 m, 3.5 N, 3.5 N]."""
    np.testing.assert_allclose(cell_centres(np.array([0, 0, 0, 0])), [-0.1, -0.05, -3.5, -3.5])
    np.testing.assert_allclose(cell_centres(np.array([2, 2, 7, 7])), [0.1, 0.05, 3.5, 3.5])
    np.testing.assert_allclose(cell_centres(np.array([[1, 1, 3, 4]])), [[0.0, 0.0, -0.5, 0.5]])


def test_start_cells_are_exactly_the_four_around_the_origin():
    """Every design starts with p = 0 and (fx, fz) centres at (+-0.5 N, +-0.5 N), nothing else."""
    cur = ForceCurriculum(3)
    for d in range(3):
        assert set(cur.unlocked_cells(d)) == START
        np.testing.assert_allclose(np.abs(cell_centres(np.array(cur.unlocked_cells(d)))), [[0, 0, 0.5, 0.5]] * 4)
    np.testing.assert_array_equal(cur.n_unlocked(), [4, 4, 4])


def test_ema_arithmetic_by_hand():
    """Two updates from the initial 0: 0 -> 0.1 * 1.5 = 0.15 -> 0.15 + 0.1 (1.0 - 0.15) = 0.235."""
    assert ema_update(0.0, 1.5, 0.1) == pytest.approx(0.15)
    cur = ForceCurriculum(2)
    cell = np.array([[1, 1, 3, 3]])
    cur.update(np.array([1]), cell, np.array([1.5]))
    cur.update(np.array([1]), cell, np.array([1.0]))
    assert cur.ema[1, 1, 1, 3, 3] == pytest.approx(0.235, abs=1e-12)
    assert cur.count[1, 1, 1, 3, 3] == 2
    assert cur.ema[0].max() == 0.0 and cur.count[0].sum() == 0


def test_same_cell_in_one_batch_applies_sequentially():
    """Several episodes of one cell in one batch give the same EMA as one-by-one updates, in order."""
    batched, single = ForceCurriculum(1), ForceCurriculum(1)
    scores = np.array([1.9, 0.3, 1.2, 2.0, 0.7])
    cells = np.array([[1, 1, 3, 3], [1, 1, 4, 4], [1, 1, 3, 3], [1, 1, 3, 3], [1, 1, 4, 4]])
    batched.update(np.zeros(5, int), cells, scores)
    for c, s in zip(cells, scores, strict=True):
        single.update(np.zeros(1, int), c[None], np.array([s]))
    np.testing.assert_array_equal(batched.ema, single.ema)
    np.testing.assert_array_equal(batched.count, single.count)


def test_no_unlock_below_threshold():
    """An EMA that converges to 1.20 (< 1.21) after many episodes never unlocks anything."""
    cur = ForceCurriculum(2)
    before = cur.unlocked.copy()
    cells = np.array(sorted(START) * 100)
    cur.update(np.zeros(len(cells), int), cells, np.full(len(cells), 1.20))
    assert cur.ema[0, 1, 1, 3, 3] == pytest.approx(1.20, abs=1e-3)
    np.testing.assert_array_equal(cur.unlocked, before)


def test_unlock_adds_neighbours_of_the_passing_cell_in_its_own_design_only():
    """Crossing the threshold unlocks exactly the cell's in-grid neighbours, and only for that design."""
    cur = ForceCurriculum(3)
    cur.ema[1, 1, 1, 4, 4] = 1.25
    cur.update(np.array([1]), np.array([[1, 1, 4, 4]]), np.array([2.0]))
    assert set(cur.unlocked_cells(1)) == START | set(axis_neighbours((1, 1, 4, 4), GRID))
    assert set(cur.unlocked_cells(0)) == START and set(cur.unlocked_cells(2)) == START


def test_growth_never_leaves_the_grid():
    """Unlocking from corners adds only inward cells (no wrap-around to index -1); full growth stops at the grid."""
    cur = ForceCurriculum(1, CurriculumConfig(start_cells=((0, 0, 0, 0), (2, 2, 7, 7))))
    cur.update(np.zeros(2, int), np.array([[0, 0, 0, 0], [2, 2, 7, 7]]), np.full(2, 2.0))
    cur.ema[:] = 1.3
    cur.update(np.zeros(2, int), np.array([[0, 0, 0, 0], [2, 2, 7, 7]]), np.full(2, 2.0))
    assert set(cur.unlocked_cells(0)) == ({(0, 0, 0, 0), (2, 2, 7, 7)} | set(axis_neighbours((0, 0, 0, 0), GRID))
                                          | set(axis_neighbours((2, 2, 7, 7), GRID)))
    for _ in range(20):  # breadth-first growth: every open cell scores 2.0 ten times per round
        cells = np.repeat(np.argwhere(cur.unlocked[0]), 10, axis=0)
        cur.update(np.zeros(len(cells), int), cells, np.full(len(cells), 2.0))
    assert cur.unlocked.shape == (1, *GRID) and cur.n_unlocked()[0] == np.prod(GRID)


def test_sampled_forces_lie_in_their_cell_and_vx_opposes_fx():
    """Force applications lie within centre +- half a step; vx sign is opposite to fx; |v| within bounds."""
    cur = ForceCurriculum(4)
    cur.unlocked[:] = True
    rng = np.random.default_rng(1)
    designs = rng.integers(0, 4, 5000)
    cells, force, command = cur.sample(designs, rng)
    cfg = cur.config
    assert cells.dtype == np.int64 and cells.shape == (5000, 4)
    assert np.all(np.abs(force - cell_centres(cells)) <= 0.5 * cfg.steps + 1e-12)
    assert np.all(np.sign(command[:, 0]) * np.sign(force[:, 2]) <= 0)
    assert np.all(np.abs(command[:, 0]) <= 0.3) and np.all(np.abs(command[:, 1]) <= 0.3)
    assert command[:, 1].min() < -0.25 and command[:, 1].max() > 0.25


def test_sampling_only_from_unlocked_cells_of_each_design():
    """Each robot's cell is an unlocked cell of its own design."""
    cur = ForceCurriculum(2)
    cur.unlocked[1, 0, 0, 0, 0] = True
    designs = np.array([0, 1] * 500)
    cells, _, _ = cur.sample(designs, np.random.default_rng(2))
    assert np.all(cur.unlocked[designs, cells[:, 0], cells[:, 1], cells[:, 2], cells[:, 3]])
    assert {tuple(c) for c in cells[designs == 1]} == START | {(0, 0, 0, 0)}


def test_sampling_is_deterministic_for_a_seeded_generator():
    """The same seed gives the same cells, forces and commands."""
    cur = ForceCurriculum(3)
    designs = np.array([0, 1, 2, 2, 1])
    a = cur.sample(designs, np.random.default_rng(7))
    b = cur.sample(designs, np.random.default_rng(7))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_state_dict_round_trip_is_exact():
    """state_dict -> pickle -> load_state_dict restores unlocked, EMA and counts bit for bit, in place."""
    cur = ForceCurriculum(2)
    rng = np.random.default_rng(3)
    for _ in range(20):
        cells, _, _ = cur.sample(np.array([0, 1, 1]), rng)
        cur.update(np.array([0, 1, 1]), cells, rng.uniform(1.0, 2.0, 3))
    state = pickle.loads(pickle.dumps(cur.state_dict()))
    other = ForceCurriculum(2)
    mask = other.unlocked_tensor
    other.load_state_dict(state)
    assert other.unlocked_tensor is mask
    for name in ("unlocked", "ema", "count"):
        np.testing.assert_array_equal(getattr(other, name), getattr(cur, name))
        assert getattr(other, name).dtype == getattr(cur, name).dtype


def test_config_rejects_start_cells_outside_the_grid():
    """A start cell outside the grid is a configuration error."""
    with pytest.raises(ValueError):
        CurriculumConfig(start_cells=((3, 1, 3, 3),))


# ---------------------------------------------------------------- transform with a mock env

class MockForceEnv(EnvBase):
    """n robots; reset reads design / force_application / velocity_command; episodes last `horizon` steps.

    `inputs` says how the env declares those three keys: "state" (state spec), "echo" (observations
    it outputs back, as legrepurpose.envs.leg_env does) or "none" (undeclared). r_v is a fake constant `rv`;
    `"episode_rv_mean"` is its running mean. Records every reset's inputs.
    """

    INPUTS = ("design", "force_application", "velocity_command")

    def __init__(self, n: int = 6, n_designs: int = 3, horizon: int = 5, rv: float = 1.5, inputs: str = "state"):
        super().__init__(batch_size=torch.Size([n]))
        self.horizon, self.rv, self.inputs, self.resets = horizon, rv, inputs, []
        self.t = torch.zeros(n, 1, dtype=torch.int64)
        input_specs = dict(design=Categorical(n_designs, shape=(n,), dtype=torch.int64),
                           force_application=Unbounded(shape=(n, 4)), velocity_command=Unbounded(shape=(n, 2)))
        self.observation_spec = Composite(
            observation=Unbounded(shape=(n, 3)), episode_rv_mean=Unbounded(shape=(n, 1)),
            **(input_specs if inputs == "echo" else {}), shape=(n,))
        if inputs == "state":
            self.state_spec = Composite(**input_specs, shape=(n,))
        self.action_spec = Bounded(-1.0, 1.0, shape=(n, 2))
        self.reward_spec = Unbounded(shape=(n, 1))
        flag = Categorical(2, shape=(n, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(n,))
        self.values = {"design": torch.zeros(n, dtype=torch.int64), "force_application": torch.zeros(n, 4),
                       "velocity_command": torch.zeros(n, 2)}

    def _outputs(self, rv: float) -> TensorDict:
        n = self.batch_size[0]
        td = TensorDict({"observation": self.values["force_application"][:, :3].clone(),
                         "episode_rv_mean": torch.full((n, 1), rv)}, batch_size=self.batch_size)
        if self.inputs == "echo":
            td.update({k: v.clone() for k, v in self.values.items()})
        return td

    def _reset(self, tensordict):
        n = self.batch_size[0]
        mask = torch.ones(n, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(n)
        if tensordict is not None and "design" in tensordict.keys():
            for key in self.INPUTS:
                self.values[key][mask] = tensordict[key][mask]
            self.resets.append((mask.clone(), tensordict.select(*self.INPUTS).clone()))
        self.t[mask] = 0
        false = torch.zeros(n, 1, dtype=torch.bool)
        return self._outputs(0.0).update({"done": false, "terminated": false.clone(), "truncated": false.clone()})

    def _step(self, tensordict):
        self.t += 1
        n = self.batch_size[0]
        done = self.t >= self.horizon
        return self._outputs(self.rv).update({
            "reward": torch.full((n, 1), self.rv), "done": done,
            "terminated": torch.zeros(n, 1, dtype=torch.bool), "truncated": done.clone()})

    def _set_seed(self, seed):
        return seed


def make_env(curriculum: ForceCurriculum, seed: int = 0, **kwargs) -> TransformedEnv:
    """The mock env wrapped by a curriculum transform."""
    return TransformedEnv(MockForceEnv(n_designs=curriculum.n_designs, **kwargs), CurriculumTransform(curriculum, seed))


@pytest.mark.parametrize("inputs", ["state", "echo", "none"])
def test_transformed_mock_env_passes_check_env_specs(inputs):
    """TransformedEnv(mock, CurriculumTransform) satisfies check_env_specs however the env declares its inputs."""
    env = make_env(ForceCurriculum(3), inputs=inputs)
    check_env_specs(env)
    assert env.base_env.resets, "the base env received the sampled inputs"
    assert env.observation_spec["curriculum_cell"].dtype == torch.int64
    assert env.observation_spec["curriculum_cell"].shape == (6, 4)


@pytest.mark.parametrize("inputs", ["state", "echo"])
def test_reset_samples_for_masked_robots_only(inputs):
    """A partial reset draws new design / force / command / cell for masked robots; others keep theirs."""
    cur = ForceCurriculum(3)
    cur.unlocked[:] = True
    env = make_env(cur, seed=4, inputs=inputs)
    first = env.reset()
    mask = torch.tensor([True, False, True, False, False, True]).unsqueeze(-1)
    second = env.reset(first.clone().set("_reset", mask))  # as a collector does: previous data + mask
    keep = ~mask.squeeze(-1)
    seen_mask, seen = env.base_env.resets[-1]
    assert torch.equal(seen_mask, ~keep)
    for key in ("design", "force_application", "velocity_command", "curriculum_cell"):
        torch.testing.assert_close(second[key][keep], first[key][keep])
        torch.testing.assert_close(torch.as_tensor(env.transform._current[key]), second[key])
        if key != "curriculum_cell":
            torch.testing.assert_close(seen[key], second[key])
    assert not torch.equal(second["force_application"][~keep], first["force_application"][~keep])
    centres = torch.as_tensor(cell_centres(second["curriculum_cell"].numpy()), dtype=torch.float32)
    half = torch.as_tensor(cur.config.steps / 2, dtype=torch.float32) + 1e-6
    assert torch.all((second["force_application"] - centres).abs() <= half)


def test_transform_sees_trainer_updates_in_the_same_process():
    """With one process the transform samples from the trainer's curriculum object itself (no copy)."""
    cur = ForceCurriculum(1)
    env = make_env(cur, seed=5)
    cur.unlocked[0] = False
    cur.unlocked[0, 2, 2, 7, 7] = True
    td = env.reset()
    assert torch.all(td["curriculum_cell"] == torch.tensor([2, 2, 7, 7]))


def test_transform_state_adopts_a_shared_mask_and_copies_a_private_one():
    """Loading a transform state whose mask is shared links to it (as in workers); a private one is copied."""
    trainer = ForceCurriculum(1).share_memory_()
    trainer.unlocked[0] = False
    trainer.unlocked[0, 0, 0, 0, 0] = True
    state = CurriculumTransform(trainer).state_dict()
    worker = pickle.loads(pickle.dumps(CurriculumTransform(ForceCurriculum(1), seed=0)))
    worker.load_state_dict(state)
    assert worker.curriculum.unlocked_tensor is trainer.unlocked_tensor
    _, cells, _, _ = worker._sample(4)
    assert np.all(cells == [0, 0, 0, 0])
    private = CurriculumTransform(ForceCurriculum(1))
    private.load_state_dict(CurriculumTransform(ForceCurriculum(1)).state_dict())
    assert private.curriculum.unlocked_tensor is not trainer.unlocked_tensor


def test_update_from_a_collected_batch():
    """Episodes finished in a Collector batch update the cells they were sampled from, one count each."""
    cur = ForceCurriculum(3)
    env = make_env(cur, seed=6, horizon=5, rv=1.5)
    collector = Collector(env, policy=None, frames_per_batch=6 * 20, total_frames=6 * 20)
    batch = next(iter(collector))
    collector.shutdown()
    done = batch["next", "done"].squeeze(-1)
    n_done = cur.update_from_batch(batch)
    assert n_done == int(done.sum()) == 6 * 4
    assert cur.count.sum() == n_done
    designs, cells = batch["design"][done].numpy(), batch["next", "curriculum_cell"][done].numpy()
    expected = np.zeros_like(cur.count)
    np.add.at(expected, (designs, *cells.T), 1)
    np.testing.assert_array_equal(cur.count, expected)
    assert np.all(cur.unlocked[designs, *cells.T])
    for idx in np.argwhere(expected):
        k = expected[tuple(idx)]
        assert cur.ema[tuple(idx)] == pytest.approx(1.5 * (1 - 0.9**k))


def test_terminated_episodes_score_zero():
    """A terminated (fallen) episode counts as r_v = 0, as in the study's code."""
    cur = ForceCurriculum(1)
    cell = torch.tensor([[1, 1, 3, 3]])
    batch = TensorDict({"design": torch.zeros(1, dtype=torch.int64),
                        "next": {"done": torch.ones(1, 1, dtype=torch.bool),
                                 "terminated": torch.ones(1, 1, dtype=torch.bool),
                                 "curriculum_cell": cell, "episode_rv_mean": torch.full((1, 1), 2.0)}},
                       batch_size=[1])
    assert cur.update_from_batch(batch) == 1
    assert cur.ema[0, 1, 1, 3, 3] == 0.0 and cur.count[0, 1, 1, 3, 3] == 1


def test_multisync_workers_sample_from_the_trainers_mask():
    """With one EnvCreator per worker, workers of a MultiSyncCollector see the trainer's in-place updates."""
    cur = ForceCurriculum(2)
    creators = [EnvCreator(functools.partial(make_env, cur, seed=i)) for i in (1, 2)]
    policy = RandomPolicy(make_env(ForceCurriculum(2)).action_spec)
    collector = MultiSyncCollector(creators, policy=policy, frames_per_batch=120, total_frames=-1)
    try:
        batches = iter(collector)
        first = next(batches)
        assert {tuple(c) for c in first["next", "curriculum_cell"].reshape(-1, 4).tolist()} <= START
        assert cur.update_from_batch(first) == 24 and cur.count.sum() == 24
        cur.unlocked[:] = False
        cur.unlocked[:, 0, 0, 0, 0] = True
        next(batches)  # episodes begun before the change may finish here
        third = next(batches)
        assert {tuple(c) for c in third["next", "curriculum_cell"].reshape(-1, 4).tolist()} == {(0, 0, 0, 0)}
    finally:
        collector.shutdown()


def test_update_from_batch_applies_episodes_in_time_order():
    """Episodes of one cell finishing at different times of a [robots, time] batch are folded in time order."""
    done = torch.tensor([[True, False, True], [False, True, False]]).unsqueeze(-1)
    rv = torch.tensor([[1.0, 0.0, 2.0], [0.0, 0.5, 0.0]]).unsqueeze(-1)
    batch = TensorDict({"design": torch.zeros(2, 3, dtype=torch.int64),
                        "next": {"done": done, "curriculum_cell": torch.tensor([1, 1, 3, 3]).expand(2, 3, 4),
                                 "episode_rv_mean": rv}}, batch_size=[2, 3], names=[None, "time"])
    cur = ForceCurriculum(1)
    assert cur.update_from_batch(batch) == 3
    expected = 0.0
    for x in (1.0, 0.5, 2.0):  # t = 0 (robot 0), t = 1 (robot 1), t = 2 (robot 0)
        expected = expected + 0.1 * (x - expected)
    assert cur.ema[0, 1, 1, 3, 3] == pytest.approx(expected, abs=1e-12)


def test_frontier_counts_split_the_unlocked_cells_by_hand():
    """frontier_counts on a hand-built state: passed = EMA above threshold; the rest of the unlocked cells split by
    episode count at min_episodes; locked_next = locked cells with an unlocked axis neighbour (an interior cell has
    8, a corner cell 4 inside the grid); the median EMA is over the frontier only."""
    shape = (2, *GRID)
    unlocked = np.zeros(shape, bool)
    ema = np.zeros(shape)
    count = np.zeros(shape, int)
    # Design 0: one interior cell, passed; its 8 neighbours are locked.
    unlocked[0, 1, 1, 3, 3], ema[0, 1, 1, 3, 3], count[0, 1, 1, 3, 3] = True, 1.5, 100
    # Design 1: a corner cell scored often but below, and an interior cell with few episodes.
    unlocked[1, 0, 0, 0, 0], ema[1, 0, 0, 0, 0], count[1, 0, 0, 0, 0] = True, 0.9, 40
    unlocked[1, 1, 1, 4, 4], ema[1, 1, 1, 4, 4], count[1, 1, 1, 4, 4] = True, 0.3, 39
    c = frontier_counts(unlocked, ema, count, threshold=1.21, min_episodes=40)
    assert c["unlocked"].tolist() == [1, 2]
    assert c["passed"].tolist() == [1, 0]
    assert c["frontier"].tolist() == [0, 2]
    assert c["frontier_converged"].tolist() == [0, 1]
    assert c["frontier_unvisited"].tolist() == [0, 1]
    assert c["locked_next"].tolist() == [8, 4 + 8]
    assert np.isnan(c["frontier_median_ema"][0]) and c["frontier_median_ema"][1] == pytest.approx(0.6)


def test_episodes_to_pass_is_the_first_fold_above_the_threshold():
    """episodes_to_pass(s) is the least n whose n-th EMA step from the start exceeds the threshold: folding s in n
    times passes, n - 1 times does not; a score at or below the threshold never passes, a start above it needs 0."""
    scores = np.array([2.0, 1.5, 1.3, 1.22])
    n = episodes_to_pass(scores, threshold=1.21, alpha=0.1)
    for s, k in zip(scores, n):
        ema = [0.0]
        for _ in range(int(k)):
            ema.append(ema[-1] + 0.1 * (s - ema[-1]))
        assert ema[-1] > 1.21 >= ema[-2]
    assert n[0] == 9  # 2 (1 - 0.9^n) > 1.21 first at n = 9
    assert np.isinf(episodes_to_pass([1.21, 0.5], 1.21, 0.1)).all()
    assert episodes_to_pass([0.0], 1.21, 0.1, initial_ema=1.5)[0] == 0
    assert episodes_to_pass([1.5], 1.21, 1.0)[0] == 1


def test_bias_corrected_ema_is_the_weighted_mean_of_the_folded_scores():
    """The EMA a ForceCurriculum folds from a zero start, corrected by bias_corrected_ema, equals the mean of the
    scores under the EMA's own weights alpha (1 - alpha)^(n - k); a cell with no episode has none (NaN)."""
    cur = ForceCurriculum(1)
    scores = np.array([0.3, 1.8, 1.1, 1.6, 0.9])
    cells = np.tile([1, 1, 3, 3], (len(scores), 1))
    cur.update(np.zeros(len(scores), int), cells, scores)
    weights = 0.1 * 0.9 ** np.arange(len(scores))[::-1]
    corrected = bias_corrected_ema(cur.ema, cur.count, alpha=0.1)
    assert corrected[0, 1, 1, 3, 3] == pytest.approx(np.sum(weights * scores) / weights.sum(), abs=1e-12)
    assert np.isnan(corrected[0, 1, 1, 3, 4])
    assert bias_corrected_ema(1.0, 3, alpha=0.5, initial_ema=1.0) == pytest.approx(1.0)
