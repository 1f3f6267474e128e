"""Policy files: the deployable format (actor weights and what it takes to run them), the training checkpoint it
comes from, the one reader every consumer goes through, and its refusals."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import write_small_checkpoint

from legrepurpose.resources import shipped_policy_path
from legrepurpose.rl.policy_file import (
    DEPLOYABLE_FORMAT,
    PolicyFileError,
    load_policy,
    read_policy_file,
    unlocked_cells,
    write_deployable,
)
from legrepurpose.robot.design import DESIGNS

REPO = Path(__file__).resolve().parents[3]
MAX_DEPLOYABLE_BYTES = 1_000_000


def _observations(obs_dim: int, n: int = 512) -> np.ndarray:
    """Observations spread well beyond the training range, so that clipped and unclipped actions both occur."""
    return np.random.default_rng(7).normal(0.0, 2.0, (n, obs_dim)).astype(np.float32)


@pytest.fixture
def small_pair(tmp_path):
    """(training checkpoint, the deployable file written from it)."""
    ckpt = write_small_checkpoint(tmp_path / "run" / "checkpoints" / "ckpt_0000004.pt")
    return ckpt, write_deployable(ckpt, tmp_path / "policy.pt")


def test_deployable_file_is_small_and_holds_what_running_it_needs(small_pair):
    """The deployable file is under 1 MB and carries format, weights, sizes, gait clock, network class and hidden
    sizes, the action rule, unlocked cells per design and provenance (checkpoint sha256, update, samples, floor)."""
    from legrepurpose.runinfo import file_sha256

    ckpt, deployable = small_pair
    assert deployable.stat().st_size < MAX_DEPLOYABLE_BYTES
    state = torch.load(deployable, weights_only=True)  # plain tensors and values: no pickled code needed
    assert state["format"] == DEPLOYABLE_FORMAT and state["format_version"] == 1
    assert (state["obs_dim"], state["act_dim"], state["gait_clock_hz"]) == (48, 8, 6.0)
    assert state["network"] == {"class": "GaussianHead", "activation": "ELU", "hidden": [512, 256, 128]}
    assert state["action"]["low"] == -1.0 and state["action"]["high"] == 1.0
    assert "optimizer" not in state and "critic" not in state
    prov = state["provenance"]
    assert prov["checkpoint"] == "ckpt_0000004.pt" and prov["checkpoint_sha256"] == file_sha256(ckpt)
    assert (prov["update"], prov["samples"], prov["floor"]) == (4, 4000, "box")
    assert len(state["unlocked_cells"]) == len(DESIGNS)


def test_deployable_gives_bit_identical_actions_to_its_checkpoint(small_pair):
    """On the same observations the deployable file's deterministic actions equal the checkpoint's bit for bit,
    and both expect the same gait clock."""
    ckpt, deployable = small_pair
    a, b = load_policy(ckpt), load_policy(deployable)
    obs = _observations(48)
    assert np.array_equal(a(obs), b(obs))
    assert a.gait_clock_hz == b.gait_clock_hz == 6.0


def test_deployable_unlocked_cells_equal_the_checkpoints(small_pair):
    """The unlocked cells per design read from the deployable file equal those of the checkpoint's curriculum
    (design 1 has three more than the start cells), and evaluate's 'unlocked' mode reads them from either."""
    from legrepurpose.analysis.evaluate import checkpoint_cells

    ckpt, deployable = small_pair
    from_ckpt = checkpoint_cells(read_policy_file(ckpt)[1], "unlocked", len(DESIGNS))
    from_file = checkpoint_cells(read_policy_file(deployable)[1], "unlocked", len(DESIGNS))
    assert [c.tolist() for c in from_ckpt] == [c.tolist() for c in from_file]
    assert len(from_file[1]) == len(from_file[0]) + 3


def _resumable_checkpoint() -> Path | None:
    """The checkout's resumable checkpoint (results/policy/run keeps exactly one), or None outside a checkout."""
    found = sorted((REPO / "results" / "policy" / "run" / "checkpoints").glob("ckpt_*.pt"))
    return found[-1] if found else None


@pytest.mark.skipif(not (shipped_policy_path().is_file() and _resumable_checkpoint()),
                    reason="needs the shipped policy and the checkout's resumable checkpoint")
def test_shipped_policy_comes_from_the_resumable_run():
    """The package's shipped policy is under 1 MB and names the checkout's run and a checkpoint of it by update
    and samples: the run's log has that update at those samples, and its one resumable checkpoint is that update
    or a later one. Where it is that update, the checkpoint has the named sha256, acts bit-identically and lists
    the same unlocked cells; 'shipped' loads it."""
    from legrepurpose.runinfo import file_sha256
    from legrepurpose.tables import read_columns

    checkpoint = _resumable_checkpoint()
    shipped = shipped_policy_path()
    assert shipped.stat().st_size < MAX_DEPLOYABLE_BYTES
    _, state = read_policy_file("shipped")
    _, ckpt_state = read_policy_file(checkpoint)
    provenance = state["provenance"]
    assert provenance["source_run"] == "results/policy/run" and state["update"] == provenance["update"]
    log = read_columns(checkpoint.parents[1] / "log.csv")
    row = np.flatnonzero(log["update"] == provenance["update"])
    assert len(row) == 1 and log["frames"][row[0]] == provenance["samples"]
    assert ckpt_state["update"] >= provenance["update"]
    if ckpt_state["update"] == provenance["update"]:
        assert provenance["checkpoint_sha256"] == file_sha256(checkpoint)
        obs = _observations(state["obs_dim"])
        assert np.array_equal(load_policy("shipped")(obs), load_policy(checkpoint)(obs))
        cells, ckpt_cells = unlocked_cells(state, len(DESIGNS)), unlocked_cells(ckpt_state, len(DESIGNS))
        assert [c.tolist() for c in cells] == [c.tolist() for c in ckpt_cells]


def _pickled_globals(path: Path) -> set[str]:
    """'module name' of every global a torch file's pickle refers to."""
    import io
    import pickletools
    import zipfile

    with zipfile.ZipFile(path) as z:
        data = z.read(next(n for n in z.namelist() if n.endswith("data.pkl")))
    names, strings = set(), []
    for op, arg, _ in pickletools.genops(io.BytesIO(data)):
        if op.name == "GLOBAL":
            names.add(arg)
        elif op.name == "STACK_GLOBAL":  # module and name are the last two strings pushed
            names.add(f"{strings[-2]} {strings[-1]}")
        elif isinstance(arg, str):
            strings.append(arg)
    return names


@pytest.mark.skipif(not (shipped_policy_path().is_file() and _resumable_checkpoint()),
                    reason="needs the shipped policy and the checkout's resumable checkpoint")
def test_shipped_policy_and_resumable_checkpoint_hold_plain_data_and_load_into_a_trainer(tmp_path):
    """Neither file pickles anything of this package (only torch, numpy and builtins: module paths do not matter
    to them); the checkpoint reads as a training checkpoint and loads into a Trainer built from its config."""
    from legrepurpose.config import TrainConfig, from_dict
    from legrepurpose.rl.checkpoint import read_checkpoint
    from legrepurpose.rl.runner import Trainer

    checkpoint = _resumable_checkpoint()
    for path in (shipped_policy_path(), checkpoint):
        modules = {name.split(" ")[0].split(".")[0] for name in _pickled_globals(path)}
        assert modules and modules <= {"torch", "numpy", "collections", "_codecs"}, (path, modules)
    state = read_checkpoint(checkpoint)
    cfg = dataclasses.replace(from_dict(TrainConfig, state["config"]), init_actor="")  # its warm start is history
    trainer = Trainer(cfg, tmp_path / "run")
    trainer.load(checkpoint)
    assert (trainer.update, trainer.frames, trainer.lr) == (state["update"], state["frames"], state["lr"])
    assert trainer.curriculum.n_unlocked().sum() == sum(len(c) for c in unlocked_cells(state, len(DESIGNS)))


def test_one_resolver_answers_for_rollout_evaluation_and_the_host(small_pair):
    """'zero', 'random' (seeded; rollout only: evaluation and the host read it as a file name) and a policy file
    resolve alike through rollout's make_policy, evaluation's load_policy_fn and the host's resolve_policy."""
    from legrepurpose.analysis.evaluate import load_policy_fn
    from legrepurpose.analysis.rollout import make_policy
    from legrepurpose.hardware.host_policy import resolve_policy as host_policy
    from legrepurpose.rl.resolve import resolve_policy

    ckpt, _ = small_pair
    obs = _observations(48, 4)
    for fn in (make_policy("zero"), load_policy_fn("zero"), host_policy("zero"), resolve_policy("zero")):
        assert np.array_equal(fn(obs), np.zeros((4, 8)))
    assert host_policy("zero").label == resolve_policy("zero").label == "zero"
    expected = np.random.default_rng(3).uniform(-1.0, 1.0, (4, 8))
    assert np.array_equal(make_policy("random", seed=3)(obs), expected)
    for refuse in (load_policy_fn, host_policy):
        with pytest.raises(PolicyFileError, match="random: no such file"):
            refuse("random")
    resolved = resolve_policy(str(ckpt))
    assert resolved.path == ckpt and resolved.label == str(ckpt.resolve()) and resolved.state["update"] == 4
    for fn in (make_policy(str(ckpt)), load_policy_fn(str(ckpt)), host_policy(str(ckpt))):
        assert np.array_equal(fn(obs), resolved(obs))


def test_truncated_empty_random_and_foreign_files_are_refused_by_name(small_pair, tmp_path):
    """A truncated policy file, random bytes, an empty file, a torch file of another structure and a missing path
    are each refused with one PolicyFileError (a ValueError) whose message names the file and what is wrong."""
    _, deployable = small_pair
    data = deployable.read_bytes()
    cases = {
        "truncated.pt": (data[: len(data) // 2], "not a readable torch file"),
        "random.pt": (np.random.default_rng(1).bytes(4096), "not a readable torch file"),
        "empty.pt": (b"", "empty"),
    }
    for name, (content, what) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(PolicyFileError, match=what) as err:
            load_policy(tmp_path / name)
        assert str(tmp_path / name) in str(err.value) and "\n" not in str(err.value)
        assert err.value.__cause__ is None and (err.value.__context__ is None or err.value.__suppress_context__)
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    torch.save([1, 2, 3], tmp_path / "list.pt")
    for name, what in (("other.pt", "neither a deployable policy nor a training checkpoint"), ("list.pt", "list")):
        with pytest.raises(PolicyFileError, match=what) as err:
            load_policy(tmp_path / name)
        assert str(tmp_path / name) in str(err.value)
    with pytest.raises(ValueError, match="no such file"):
        load_policy(tmp_path / "absent.pt")
    state = torch.load(deployable, weights_only=True)
    state["actor_head"] = {k: v[:1] for k, v in state["actor_head"].items()}
    torch.save(state, tmp_path / "wrong_sizes.pt")
    with pytest.raises(PolicyFileError, match="actor weights do not fit") as err:
        load_policy(tmp_path / "wrong_sizes.pt")
    assert "wrong_sizes.pt" in str(err.value)


def test_every_consumer_takes_the_deployable_file_and_the_word_shipped(small_pair, tmp_path):
    """rollout's make_policy, the host's resolve_policy and evaluate (with --cells unlocked) take the deployable
    file as they take a checkpoint; 'shipped' names the package's file; a bad file reaches them as the loader's
    PolicyFileError."""
    from legrepurpose.analysis.evaluate import evaluate
    from legrepurpose.analysis.rollout import make_policy
    from legrepurpose.config import EvalConfig
    from legrepurpose.hardware.host_policy import resolve_policy

    ckpt, deployable = small_pair
    obs = _observations(48, 4)
    for spec in (ckpt, deployable):
        assert np.array_equal(make_policy(str(spec))(obs), resolve_policy(str(spec))(obs))
    assert resolve_policy(str(deployable)).gait_clock_hz == 6.0
    cfg = EvalConfig(trials=1, seconds=0.2, settle_seconds=0.1, cells="unlocked", batch_robots=8)
    trials = evaluate(str(deployable), tmp_path / "eval", cfg, designs=[1], progress=False)
    rows = trials.read_text().splitlines()
    assert len(rows) == 1 + 7  # header, 4 start cells + 3 more
    meta = json.loads((tmp_path / "eval" / "meta.json").read_text())
    assert meta["trained_updates"] == 4
    (tmp_path / "bad.pt").write_bytes(b"not a policy")
    with pytest.raises(PolicyFileError, match="bad.pt"):
        make_policy(str(tmp_path / "bad.pt"))
    with pytest.raises(PolicyFileError, match="bad.pt"):
        resolve_policy(str(tmp_path / "bad.pt"))
    if shipped_policy_path().is_file():
        named = resolve_policy("shipped")
        assert named.label == "shipped" and named.gait_clock_hz == 6.0
        assert make_policy("shipped")(obs).shape == (4, 8)


def test_a_deployable_file_is_not_converted_again(small_pair, tmp_path):
    """Writing a deployable file from a deployable file is refused by name (it has no curriculum state or run)."""
    _, deployable = small_pair
    with pytest.raises(PolicyFileError, match="already a deployable policy"):
        write_deployable(deployable, tmp_path / "again.pt")


def test_a_warm_start_takes_the_deployable_file_as_it_takes_the_checkpoint(small_pair):
    """`train --init-actor` (load_actor_mean) copies the same mean network from the deployable file as from the
    checkpoint it was written from."""
    from legrepurpose.rl.policy import make_actor
    from legrepurpose.rl.policy_file import load_actor_mean

    ckpt, deployable = small_pair
    a, b = make_actor(48, 8), make_actor(48, 8)
    load_actor_mean(a, ckpt)
    load_actor_mean(b, deployable)
    sa, sb = a.state_dict(), b.state_dict()
    means = [k for k in sa if ".mlp." in k]
    assert means and all(torch.equal(sa[k], sb[k]) for k in means)


def test_the_cli_takes_the_word_shipped_where_it_checks_a_policy_file():
    """`rollout --policy shipped` passes the CLI's policy-file check (made before torch loads) and runs."""
    from legrepurpose import cli

    assert cli.main(["rollout", "--design", "2", "--policy", "shipped", "--seconds", "0.2", "--vx", "0.2"]) == 0


def test_a_bound_2_checkpoint_deploys_with_its_bound_and_every_consumer_clips_there(tmp_path, monkeypatch):
    """The deployable file of a checkpoint trained with action_bound 2 records action low/high -2/2; the policy
    loaded from either file clamps the mean action to [-2, 2] exactly (means beyond 2 at 2, those between 1 and 2
    kept), the host's policy and controller clip at 2 (target = nominal + 0.5 x clip(action, -2, 2), clipped to
    the joint limits) and evaluation builds its env with bound 2; a checkpoint without the field keeps 1."""
    from legrepurpose.analysis.evaluate import evaluate
    from legrepurpose.config import EvalConfig
    from legrepurpose.envs import leg_env
    from legrepurpose.hardware import protocol as p
    from legrepurpose.hardware.deploy import Controller, float32_safe_limits
    from legrepurpose.hardware.host_policy import resolve_policy as host_policy

    ckpt = write_small_checkpoint(tmp_path / "run" / "checkpoints" / "ckpt_0000004.pt", action_bound=2.0)
    deployable = write_deployable(ckpt, tmp_path / "policy.pt")
    action = torch.load(deployable, weights_only=True)["action"]
    assert (action["low"], action["high"]) == (-2.0, 2.0) and "[-2, 2]" in action["deterministic"]
    obs = np.random.default_rng(7).normal(0.0, 5.0, (512, 48)).astype(np.float32)  # means beyond 2 occur
    with torch.no_grad():
        raw = load_policy(ckpt).head(torch.as_tensor(obs))[0].numpy()
    assert np.any(np.abs(raw) > 2.0) and np.any((np.abs(raw) > 1.0) & (np.abs(raw) < 2.0))
    for policy in (load_policy(ckpt), load_policy(deployable), host_policy(str(deployable))):
        assert policy.action_bound == 2.0
        assert np.array_equal(policy(obs), np.clip(raw, -2.0, 2.0).astype(np.float64))

    design = DESIGNS[2]
    host = host_policy(str(deployable))
    ctl = Controller(design, lambda o: np.array([[1.5, 0.0, 3.0, 0.0, -3.0, 0.0, 0.0, 3.0]]), 0.0, 0.0, 0.0, 0.0)
    ctl.action_bound = host.action_bound  # as the host's policy declares it
    tel = p.Telemetry(t_us=0, q_rad=(0.0,) * 8, dq_rad_per_s=(0.0,) * 8, current_a=(0.0,) * 8,
                      gyro_rad_per_s=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, -1.0), battery_v=7.4, status=0)
    lower, upper = float32_safe_limits(design)
    nominal = np.array(design.nominal_joint_angles_rad())
    expected = np.clip(nominal + np.array([0.75, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 1.0]), lower, upper)
    np.testing.assert_allclose(ctl.step(tel), expected, rtol=0, atol=1e-15)
    assert np.array_equal(ctl.last_action, [[1.5, 0.0, 2.0, 0.0, -2.0, 0.0, 0.0, 2.0]])
    assert Controller(design, host, 0.0, 0.0, 0.0, 0.0).action_bound == 2.0

    built = []

    def make_env(n, seed=0, config=None):  # the config evaluation builds its env from; then stop
        built.append(config)
        raise KeyboardInterrupt

    monkeypatch.setattr(leg_env, "make_env", make_env)
    with pytest.raises(KeyboardInterrupt):
        evaluate(str(deployable), tmp_path / "eval", EvalConfig(cells="start"), designs=[2], progress=False)
    assert built[0].action_bound == 2.0 and built[0].gait_clock_hz == 6.0
    assert load_policy(write_small_checkpoint(tmp_path / "old" / "ckpt_0000004.pt")).action_bound == 1.0
