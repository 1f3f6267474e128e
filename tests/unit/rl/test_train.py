"""Training end to end: self-describing run folders, atomic checkpoints, exact and crash-safe resume."""

from __future__ import annotations

import csv
import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import fresh_train

from legrepurpose.config import SimConfig, TrainConfig, from_dict, smoke, to_dict
from legrepurpose.rl import ppo
from legrepurpose.rl.checkpoint import latest_checkpoint
from legrepurpose.rl.policy_file import load_policy
from legrepurpose.rl.runner import Trainer, train
from legrepurpose.robot.design import DESIGNS
from legrepurpose.task import rewards

SMOKE_FRAMES = smoke().frames_per_update
"""Samples per smoke update (8 robots x 16 steps)."""


def read_log(run_dir: Path) -> list[dict]:
    with open(run_dir / "log.csv", newline="") as f:
        return list(csv.DictReader(f))


def checkpoint_names(run_dir: Path) -> list[str]:
    return sorted(p.name for p in (run_dir / "checkpoints").iterdir())


# ---------------------------------------------------------------- the run folder

def test_smoke_run_writes_a_self_describing_run_folder(smoke_run):
    """A smoke run writes config.json (which reads back as the same config), git.json, git.diff, versions.json."""
    run_dir, cfg = smoke_run
    assert from_dict(TrainConfig, json.loads((run_dir / "config.json").read_text())) == cfg
    git = json.loads((run_dir / "git.json").read_text())
    assert set(git) >= {"commit", "branch", "dirty"}
    assert (run_dir / "git.diff").is_file()
    versions = json.loads((run_dir / "versions.json").read_text())
    assert {"python", "torch", "torchrl", "pybullet", "numpy"} <= set(versions)
    assert versions["torch"] != "not installed" and versions["pybullet"] != "not installed"


def test_log_has_one_row_per_update_with_the_expected_columns(smoke_run):
    """log.csv holds one row per update, counting frames, with losses, each reward term and the curriculum."""
    run_dir, cfg = smoke_run
    rows = read_log(run_dir)
    expected = {"update", "frames", "time_s", "fps", "collect_fps", "lr", "loss_objective", "loss_critic",
                "loss_entropy", "kl", "entropy", "r_v", "reward", "episode_rv_mean", "terminated_frac", "episodes"}
    expected |= {f"rew_{k}" for k in rewards.REWARD_WEIGHTS} | {f"unlocked_{i}" for i in range(len(DESIGNS))}
    assert expected <= set(rows[0]), f"missing columns: {expected - set(rows[0])}"
    assert [int(r["update"]) for r in rows] == list(range(1, cfg.total_updates + 1))
    assert [int(r["frames"]) for r in rows] == [SMOKE_FRAMES * u for u in range(1, cfg.total_updates + 1)]
    for r in rows:
        assert np.isfinite([float(r[k]) for k in ("loss_objective", "loss_critic", "lr", "fps", "r_v")]).all()


def test_checkpoints_are_atomic_and_the_last_k_are_kept(smoke_run):
    """Checkpointing every update with keep_checkpoints=2 leaves exactly the last two, no .tmp file, and each
    carries what resume needs; the policy loads from one."""
    run_dir, cfg = smoke_run
    assert checkpoint_names(run_dir) == ["ckpt_0000003.pt", "ckpt_0000004.pt"]
    state = torch.load(latest_checkpoint(run_dir), weights_only=False)
    assert {"update", "frames", "lr", "actor", "critic", "optimizer", "reward_normalizer", "curriculum",
            "generator", "config"} <= set(state)
    assert state["update"] == 4 and state["frames"] == 4 * SMOKE_FRAMES
    policy = load_policy(latest_checkpoint(run_dir))
    action = policy(np.zeros((3, 46)))
    assert action.shape == (3, 8) and np.abs(action).max() <= 1.0


def test_a_failed_checkpoint_write_leaves_no_partial_checkpoint(tmp_path, monkeypatch):
    """A crash while writing a checkpoint never leaves a truncated ckpt_*.pt: the previous one stays the latest
    and loads (the file is written to .tmp, then renamed)."""
    trainer = Trainer(smoke(), tmp_path / "run")
    first = trainer.save()
    real_save = torch.save

    def crash(obj, path, *args, **kwargs):
        Path(path).write_bytes(b"partial")
        raise OSError("disk full")

    trainer.update = 1
    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(OSError):
        trainer.save()
    monkeypatch.setattr(torch, "save", real_save)
    assert latest_checkpoint(tmp_path / "run") == first
    assert torch.load(first, weights_only=False)["update"] == 0
    assert [n for n in checkpoint_names(tmp_path / "run") if n.endswith(".pt")] == [first.name]


# ---------------------------------------------------------------- resume

def test_resume_is_exact(tmp_path):
    """2 updates, a resume, then 2 more give bit-identical actor, critic, optimiser, lr and logged losses to 4
    uninterrupted updates (smoke preset, checkpoint_every=2)."""
    cfg = dataclasses.replace(smoke(), total_updates=4, checkpoint_every=2)
    straight = fresh_train(cfg, tmp_path / "a")
    fresh_train(dataclasses.replace(cfg, total_updates=2), tmp_path / "b")
    torch.manual_seed(12345)  # the resumed run must not depend on the process's global RNG
    resumed = train(cfg, tmp_path / "b", resume=True, overrides={"total_updates": 4}, progress=False)
    a, b = torch.load(straight, weights_only=False), torch.load(resumed, weights_only=False)
    assert a["update"] == b["update"] == 4
    for part in ("actor", "critic"):
        assert a[part].keys() == b[part].keys()
        for k in a[part]:
            assert torch.equal(a[part][k], b[part][k]), f"{part}.{k} differs after resume"
    for sa, sb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a["lr"] == b["lr"]
    la, lb = read_log(tmp_path / "a"), read_log(tmp_path / "b")
    for key in ("loss_objective", "loss_critic", "kl", "r_v"):
        assert [r[key] for r in la] == [r[key] for r in lb], key


def test_resume_that_changes_the_entropy_coefficient_records_it_and_trains_with_it(tmp_path):
    """A resume with a new entropy_coef writes it to config.json, trains with it (the loss's coefficient), and
    appends {from_update, changed: {field: [before, after]}, git_commit} to resumes.jsonl; a later resume that only
    runs longer records just total_updates."""
    cfg = dataclasses.replace(smoke(), total_updates=1, checkpoint_every=1)
    fresh_train(cfg, tmp_path / "r")
    train(cfg, tmp_path / "r", resume=True, overrides={"total_updates": 2, "entropy_coef": 0.0}, progress=False)
    assert json.loads((tmp_path / "r" / "config.json").read_text())["entropy_coef"] == 0.0
    trainer = Trainer(from_dict(TrainConfig, json.loads((tmp_path / "r" / "config.json").read_text())), tmp_path / "r",
                      resume=True)
    assert float(trainer.loss.entropy_coeff) == 0.0
    train(cfg, tmp_path / "r", resume=True, overrides={"total_updates": 3}, progress=False)
    lines = [json.loads(x) for x in (tmp_path / "r" / "resumes.jsonl").read_text().splitlines()]
    assert [x["from_update"] for x in lines] == [1, 2]
    assert lines[0]["changed"] == {"total_updates": [1, 2], "entropy_coef": [smoke().entropy_coef, 0.0]}
    assert lines[1]["changed"] == {"total_updates": [2, 3]}
    assert all(len(x["git_commit"]) == 40 for x in lines)


def test_config_written_before_floor_models_reads_as_the_height_field():
    """Compatibility: a run config whose sim section has no floor (written before box floors existed, like the
    shipped run's) reads back as the height field with PyBullet's contacts (threshold 0.02, ERP 0.08), so it
    resumes in the physics it trained in; a config that names its floor keeps it, and new configs are box floors."""
    d = to_dict(smoke())
    del d["version"]  # a config written before floor models had no version either
    assert d["env"]["sim"]["floor"] == "box"
    for key in ("floor", "contact_breaking_threshold", "contact_erp"):
        del d["env"]["sim"][key]
    sim = from_dict(TrainConfig, d).env.sim
    assert (sim.floor, sim.contact_breaking_threshold, sim.contact_erp) == ("height_field", 0.02, 0.08)
    assert from_dict(TrainConfig, to_dict(smoke())).env.sim == smoke().env.sim


def test_resume_on_another_floor_records_it_and_trains_on_it(tmp_path):
    """A resume with floor 'box' of a height-field run writes the box floor and its contact settings to
    config.json (which the envs are built from), trains on, and records {env.sim: [before, after]} in resumes.jsonl."""
    height_field = SimConfig.for_floor("height_field")
    cfg = dataclasses.replace(smoke(), total_updates=1, checkpoint_every=1,
                              env=dataclasses.replace(smoke().env, sim=height_field))
    fresh_train(cfg, tmp_path / "r")
    train(cfg, tmp_path / "r", resume=True, overrides={"total_updates": 2, "floor": "box"}, progress=False)
    saved = from_dict(TrainConfig, json.loads((tmp_path / "r" / "config.json").read_text()))
    assert saved.env.sim == dataclasses.replace(height_field, floor="box", contact_breaking_threshold=0.6,
                                                contact_erp=0.8)
    line = json.loads((tmp_path / "r" / "resumes.jsonl").read_text().splitlines()[-1])
    assert line["changed"]["env.sim"] == [
        {"floor": "height_field", "contact_breaking_threshold": 0.02, "contact_erp": 0.08},
        {"floor": "box", "contact_breaking_threshold": 0.6, "contact_erp": 0.8}]
    assert torch.load(latest_checkpoint(tmp_path / "r"), weights_only=False)["update"] == 2


def test_a_resume_with_action_bound_2_records_it_and_trains_with_it(tmp_path):
    """`legrepurpose train --resume DIR --action-bound 2` (a nested field a resume may change) writes
    env.action_bound 2 to config.json, which the envs are built from, trains on (the new checkpoint's config holds
    it) and records {"env.action_bound": [1.0, 2.0]} in resumes.jsonl; nothing else of the env changes."""
    from legrepurpose import cli

    cfg = dataclasses.replace(smoke(), total_updates=1, checkpoint_every=1)
    fresh_train(cfg, tmp_path / "r")
    assert cli.main(["train", "--resume", str(tmp_path / "r"), "--action-bound", "2", "--total-updates", "2",
                     "--quiet"]) == 0
    saved = from_dict(TrainConfig, json.loads((tmp_path / "r" / "config.json").read_text()))
    assert saved.env == dataclasses.replace(cfg.env, action_bound=2.0)
    line = json.loads((tmp_path / "r" / "resumes.jsonl").read_text().splitlines()[-1])
    assert line["from_update"] == 1 and line["changed"] == {"total_updates": [1, 2], "env.action_bound": [1.0, 2.0]}
    last = torch.load(latest_checkpoint(tmp_path / "r"), weights_only=False)
    assert last["update"] == 2 and last["config"]["env"]["action_bound"] == 2.0


def test_entropy_coefficient_out_of_range_is_refused():
    """A negative entropy_coef is refused with a message naming the field and its range."""
    with pytest.raises(ValueError, match=r"'entropy_coef' = -0.1 is outside the allowed range \[0.0, 1.0\]"):
        dataclasses.replace(smoke(), entropy_coef=-0.1).validate()


@pytest.mark.parametrize("gait_noise_std", [0.0, 0.2])
def test_kl_from_the_loss_pass_equals_a_fresh_actor_pass_and_the_closed_form(gait_noise_std):
    """The learning-rate rule's KL, read from the distribution of ClipPPOLoss's own forward pass
    (KLClipPPOLoss.last_kl), is 0 before the actor changes, equals the KL from a separate actor pass after it
    changes, and for the diagonal head with only the mean shifted by d equals the closed form sum d^2 / (2 s^2)."""
    from tensordict import TensorDict

    from legrepurpose.rl.policy import actor_head, make_actor, make_critic

    torch.manual_seed(0)
    obs_dim, n = 48, 256
    actor, critic = make_actor(obs_dim, 8, gait_noise_std=gait_noise_std), make_critic(obs_dim)
    loss, _ = ppo.make_loss(smoke(), actor, critic)
    with torch.no_grad():
        mb = actor(TensorDict({"observation": torch.randn(n, obs_dim)}, batch_size=[n]))
        mb["advantage"], mb["value_target"] = torch.randn(n, 1), torch.randn(n, 1)
        mb["state_value"] = critic(mb.clone())["state_value"]
    loss(mb)
    assert float(loss.last_kl(mb)) == pytest.approx(0.0, abs=1e-7)
    head = actor_head(actor)
    shift = 0.05
    with torch.no_grad():
        head.mlp[-1].bias += shift
    loss(mb)
    kl = loss.last_kl(mb)
    assert torch.equal(kl, ppo._kl_to(mb, head(mb["observation"])))
    if gait_noise_std == 0.0:
        assert float(kl) == pytest.approx(float((shift**2 / (2 * mb["scale"] ** 2)).sum(-1).mean()), rel=1e-4)
    else:
        assert float(kl) > 0.0


def test_two_trainers_with_the_same_seed_start_from_the_same_weights(tmp_path):
    """Two Trainers built one after the other in one process with the same config start from identical weights."""
    a, b = Trainer(smoke(), tmp_path / "a"), Trainer(smoke(), tmp_path / "b")
    for (name, pa), (_, pb) in zip(a.actor.named_parameters(), b.actor.named_parameters()):
        assert torch.equal(pa, pb), name


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "legrepurpose.cli", *args]


def test_sigkilled_training_resumes_from_its_last_checkpoint(tmp_path):
    """`legrepurpose train` killed with SIGKILL after its first checkpoint resumes from its last checkpoint and
    finishes at update 6; the log covers updates 1-6 with no gap, each once (updates after the checkpoint are redone,
    and their first rows dropped)."""
    run_dir = tmp_path / "run"
    log = open(tmp_path / "first.err", "w")
    proc = subprocess.Popen(_cli("train", "--preset", "smoke", "--total-updates", "6", "--checkpoint-every", "2",
                                 "--run-dir", str(run_dir), "--quiet"), stdout=log, stderr=log)
    deadline = time.time() + 240
    try:
        while proc.poll() is None and time.time() < deadline:
            if (run_dir / "checkpoints").is_dir() and list((run_dir / "checkpoints").glob("ckpt_*.pt")):
                break
            time.sleep(0.02)
        assert proc.poll() is None, f"training ended before it could be killed: {(tmp_path / 'first.err').read_text()}"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    assert proc.returncode == -signal.SIGKILL
    resumed_from = int(torch.load(latest_checkpoint(run_dir), weights_only=False)["update"])
    assert 2 <= resumed_from < 6
    logged_before = [int(r["update"]) for r in read_log(run_dir)]
    assert logged_before == list(range(1, len(logged_before) + 1)) and len(logged_before) >= resumed_from

    done = subprocess.run(_cli("train", "--resume", str(run_dir), "--quiet"), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert latest_checkpoint(run_dir).name == "ckpt_0000006.pt"
    rows = read_log(run_dir)
    updates = [int(r["update"]) for r in rows]
    assert updates[:resumed_from] == logged_before[:resumed_from]
    assert updates[resumed_from:] == list(range(resumed_from + 1, 7)), updates
    assert sorted(set(updates)) == list(range(1, 7)) and len(updates) == 6
    assert [int(r["frames"]) for r in rows[resumed_from:]] == [SMOKE_FRAMES * u for u in range(resumed_from + 1, 7)]


# ---------------------------------------------------------------- the log between runs

def test_pack_and_unpack_keep_the_log_byte_for_byte_and_the_plain_copy_wins(tmp_path):
    """pack_log leaves a log at or below its threshold plain and stores a larger one as log.csv.gz holding the same
    bytes (the plain file gone); unpack_log gives back the plain file byte for byte; with both present (a kill
    between writing one copy and removing the other) the plain one is the log and the .gz goes."""
    import gzip

    from legrepurpose.rl.logger import pack_log, unpack_log

    log = tmp_path / "log.csv"
    text = "update,frames\n" + "".join(f"{k},{10 * k}\n" for k in range(1, 500))
    log.write_text(text)
    assert pack_log(log, min_bytes=len(text)) == log and not (tmp_path / "log.csv.gz").exists()
    packed = pack_log(log, min_bytes=100)
    assert packed == tmp_path / "log.csv.gz" and not log.exists()
    assert gzip.decompress(packed.read_bytes()).decode() == text
    unpack_log(log)
    assert log.read_text() == text and not packed.exists()
    pack_log(log, min_bytes=0)
    log.write_text(text + "500,5000\n")
    unpack_log(log)
    assert log.read_text() == text + "500,5000\n" and not packed.exists()


def test_a_packed_log_resumes_with_each_update_once(tmp_path, monkeypatch):
    """With every log packed when a run ends (threshold 0), a run of 2 updates leaves log.csv.gz only; resumed to
    4 it is unpacked, appended and packed again, and reads (through `tables`) as updates 1-4, each once; a new run
    is refused in that folder as in one with a plain log."""
    from legrepurpose.rl import logger
    from legrepurpose.rl.checkpoint import refuse_existing_run
    from legrepurpose.tables import read_table

    monkeypatch.setattr(logger, "LOG_PACK_BYTES", 0)
    cfg = dataclasses.replace(smoke(), total_updates=2, checkpoint_every=2)
    fresh_train(cfg, tmp_path / "r")
    assert (tmp_path / "r" / "log.csv.gz").is_file() and not (tmp_path / "r" / "log.csv").exists()
    train(cfg, tmp_path / "r", resume=True, overrides={"total_updates": 4}, progress=False)
    assert not (tmp_path / "r" / "log.csv").exists()
    assert [int(r["update"]) for r in read_table(tmp_path / "r" / "log.csv")] == [1, 2, 3, 4]
    (tmp_path / "r" / "checkpoints").rename(tmp_path / "r" / "moved")
    with pytest.raises(ValueError, match="log.csv"):
        refuse_existing_run(tmp_path / "r")
