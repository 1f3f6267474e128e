"""Evaluation sweep: metrics on hand-built trajectories, determinism, resume, the CLI smoke path, and pool workers
that die with their parent."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from legrepurpose.analysis.evaluate import TRIAL_COLUMNS, evaluate
from legrepurpose.config import EvalConfig
from legrepurpose.robot.design import DESIGNS, GRAVITY_M_PER_S2, JOINT_NAMES
from legrepurpose.task.metrics import cost_of_transport, trial_metrics
from legrepurpose.task.rewards import velocity_reward

REPO = Path(__file__).resolve().parents[3]
TINY = EvalConfig(trials=2, cells="start", batch_robots=8, seconds=0.3, settle_seconds=0.1, seed=3)


def test_cost_of_transport_closed_form():
    """COT = P / (m g |v|): 2 W moving a 0.5 kg robot at 0.2 m/s is 2 / (0.5 * 9.81 * 0.2)."""
    assert cost_of_transport(2.0, 0.5, -0.2) == pytest.approx(2.0 / (0.5 * GRAVITY_M_PER_S2 * 0.2))


def test_trial_metrics_average_after_settling_and_gate_cot_on_command():
    """Trial metrics: r_v and power are averaged over steps >= settle only; COT is counted only where the
    commanded |vx| > 0.1 m/s (paper rule), and a terminated trial scores r_v 0 after failing and gets no COT."""
    t = 10
    r_v = np.array([[0.0] * 5 + [2.0] * 5, [1.0] * 10, [1.5] * 10])
    vx = np.array([[0.0] * 5 + [0.2] * 5, [0.05] * 10, [0.2] * 10])
    power = np.array([[9.0] * 5 + [1.0] * 5, [1.0] * 10, [1.0] * 10])
    alive = np.ones((3, t))
    alive[2, 8:] = 0
    m = trial_metrics(r_v, vx, power, alive, settle_steps=5, vx_cmd=np.array([0.2, 0.05, 0.2]), mass_kg=0.5)
    np.testing.assert_allclose(m["r_v"], [2.0, 1.0, 1.5 * 3 / 5])
    np.testing.assert_allclose(m["mean_power_w"], [1.0, 1.0, 1.0])
    assert m["cot"][0] == pytest.approx(1.0 / (0.5 * GRAVITY_M_PER_S2 * 0.2))
    assert np.isnan(m["cot"][1]) and np.isnan(m["cot"][2])
    assert list(m["terminated"]) == [False, False, True]
    assert np.isnan(m["mean_wz"]).all()
    wz = np.array([[9.0] * 5 + [0.3] * 5, [0.0] * 10, [-0.1] * 10])
    m = trial_metrics(r_v, vx, power, alive, 5, np.array([0.2, 0.05, 0.2]), 0.5, wz=wz)
    np.testing.assert_allclose(m["mean_wz"], [0.3, 0.0, -0.1])


def test_yaw_exact_r_v_is_the_velocity_reward_with_no_yaw_error():
    """r_v_yaw_exact is the settled mean of 2 exp(-25 (vx - vx_cmd)^2) over live steps (dead steps 0): with a
    0.1 m/s speed error and any yaw error it is 2 exp(-0.25), at least the r_v scored with that yaw error."""
    vx_cmd = np.array([0.2, 0.2])
    vx = np.full((2, 10), 0.1)
    wz = np.full((2, 10), 0.2)
    r_v = velocity_reward(vx, wz, vx_cmd[:, None], 0.0)
    alive = np.ones((2, 10))
    alive[1, 5:] = 0
    m = trial_metrics(r_v, vx, np.ones((2, 10)), alive, 0, vx_cmd, 0.5, wz=wz)
    np.testing.assert_allclose(m["r_v_yaw_exact"], [2 * np.exp(-0.25), np.exp(-0.25)])
    np.testing.assert_allclose(m["r_v"], m["r_v_yaw_exact"] * np.exp(-25 * 0.2**2))


def test_trial_metrics_measured_gate():
    """The study-code gate counts COT where the measured |mean vx| > 0.1 m/s, whatever the command."""
    r_v, vx, power = np.ones((1, 4)), np.full((1, 4), 0.15), np.ones((1, 4))
    m = trial_metrics(r_v, vx, power, np.ones((1, 4)), 0, np.array([0.05]), 0.5, cot_gate="measured")
    assert np.isfinite(m["cot"][0])


def _read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_evaluation_is_deterministic_and_complete(tmp_path):
    """Same arguments, same table: two sweeps into fresh folders give identical trials.csv, with one row per
    (cell, trial), the documented columns, forces inside their cells and vx opposite to fx."""
    a = evaluate("zero", tmp_path / "a", TINY, designs=[0, 11], progress=False)
    b = evaluate("zero", tmp_path / "b", TINY, designs=[0, 11], progress=False)
    assert a.read_text() == b.read_text()
    rows = _read(a)
    assert list(rows[0]) == TRIAL_COLUMNS
    assert len(rows) == 2 * 4 * TINY.trials
    for r in rows:
        assert abs(float(r["fx"]) - (-3.5 + int(r["ifx"]))) <= 0.5 + 1e-6
        assert float(r["vx_cmd"]) * float(r["fx"]) <= 0
        assert float(r["r_v_yaw_exact"]) >= float(r["r_v"]) - 1e-5  # the env's r_v is the reward of this vx
    meta = json.loads((tmp_path / "a" / "meta.json").read_text())
    assert meta["designs"] == [0, 11] and "versions" in meta
    assert (tmp_path / "a" / "maps.csv").exists()


def test_a_sweep_in_two_processes_gives_the_same_table(tmp_path):
    """`evaluate_jobs` (each design in its own spawned process, the parts then assembled) writes the same trials.csv
    as one process, and leaves no per-design folders behind; its meta.json times the whole sweep (at least the
    wall time of the call, not the assembly alone) and names the backend and the jobs."""
    from legrepurpose.analysis.sweep import evaluate_jobs

    one = evaluate("zero", tmp_path / "one", TINY, designs=[0, 11], progress=False)
    t0 = time.time()
    two = evaluate_jobs("zero", tmp_path / "two", TINY, designs=[0, 11], jobs=2)
    wall = time.time() - t0
    assert two.read_text() == one.read_text()
    assert sorted(p.name for p in (tmp_path / "two").iterdir() if p.is_dir()) == ["parts"]
    meta = json.loads((tmp_path / "two" / "meta.json").read_text())
    assert 0.5 * wall <= meta["elapsed_s"] <= wall and meta["backend"] == "local" and meta["jobs"] == 2
    assert meta["resumed_designs"] == []
    evaluate_jobs("zero", tmp_path / "two", TINY, designs=[0, 11], jobs=2)  # finished: nothing runs again
    assert json.loads((tmp_path / "two" / "meta.json").read_text())["resumed_designs"] == [0, 11]


def test_evaluation_records_flips_and_gait(tmp_path):
    """The zero-action robot standing on the start cells: it never flips (its up axis stays near vertical), no joint
    is ever at its action limit (every action is 0), its feet carry load (a slip share is defined, in [0, 1]), and
    the maps record the cells' flip counts (0) and COT medians."""
    from legrepurpose.analysis.maps import load_maps

    rows = _read(evaluate("zero", tmp_path, TINY, designs=[4], progress=False))
    for r in rows:
        assert r["flipped"] == "0" and float(r["min_up_z"]) > 0.5
        assert all(float(r[f"action_limit_share_{j}"]) == 0 for j in JOINT_NAMES)
        assert r["slip_load_share"] != "" and 0 <= float(r["slip_load_share"]) <= 1
    m = load_maps(tmp_path / "maps.csv")
    assert (m.n_flipped == 0).all() and len(m) == 4


def test_resumed_evaluation_gives_the_same_table(tmp_path):
    """Resume: a sweep interrupted after its first design (its part file kept, the rest lost) and re-run with
    the same arguments skips the finished design and writes the same table as an uninterrupted sweep; its
    meta.json names the design an earlier run finished (resumed_designs), whose time its elapsed_s leaves out."""
    full = evaluate("zero", tmp_path / "full", TINY, designs=[2, 8], progress=False)
    partial = tmp_path / "partial"
    evaluate("zero", partial, TINY, designs=[2], progress=False)
    meta = json.loads((partial / "meta.json").read_text())
    meta["designs"] = [2, 8]
    (partial / "meta.json").write_text(json.dumps(meta))
    (partial / "trials.csv").unlink()
    resumed = evaluate("zero", partial, TINY, designs=[2, 8], progress=False)
    assert resumed.read_text() == full.read_text()
    assert json.loads((partial / "meta.json").read_text())["resumed_designs"] == [2]
    assert json.loads((tmp_path / "full" / "meta.json").read_text())["resumed_designs"] == []


def test_a_sweep_written_before_configs_had_a_version_resumes(tmp_path):
    """Compatibility: a sweep folder whose meta.json holds its config and sim in the unversioned form (as every
    sweep under results/ does) resumes with the same arguments: it is not taken for one with other arguments,
    and the finished design's part is kept."""
    first = evaluate("zero", tmp_path, TINY, designs=[1], progress=False).read_text()
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["config"].pop("version") == meta["sim"].pop("version") == 1
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    part = (tmp_path / "parts" / "design_01.csv").read_bytes()
    assert evaluate("zero", tmp_path, TINY, designs=[1], progress=False).read_text() == first
    assert (tmp_path / "parts" / "design_01.csv").read_bytes() == part


def test_evaluation_refuses_other_arguments_in_the_same_folder(tmp_path):
    """No lost data: re-using a results folder with different arguments is refused, naming the problem."""
    evaluate("zero", tmp_path, TINY, designs=[0], progress=False)
    with pytest.raises(ValueError, match="other arguments"):
        evaluate("zero", tmp_path, EvalConfig(trials=3, cells="start", batch_robots=8, seconds=0.3,
                                              settle_seconds=0.1), designs=[0], progress=False)


def test_bad_evaluation_input_names_the_field():
    """Bad input: an out-of-range design or trial count is refused with the field and its range."""
    with pytest.raises(ValueError, match="trials"):
        EvalConfig(trials=0).validate()
    with pytest.raises(ValueError, match=r"\[0, 14\]"):
        evaluate("zero", "/tmp/never", TINY, designs=[len(DESIGNS)], progress=False)


def test_evaluate_cli_smoke(tmp_path, capsys):
    """CLI smoke path: `legrepurpose evaluate --policy zero --cells start` writes trials.csv and maps.csv."""
    from legrepurpose.cli import main

    code = main(["evaluate", "--policy", "zero", "--cells", "start", "--trials", "1", "--designs", "5",
                 "--seconds", "0.3", "--batch-robots", "4", "--out", str(tmp_path), "--quiet"])
    assert code == 0
    assert (tmp_path / "trials.csv").exists() and (tmp_path / "maps.csv").exists()
    assert json.loads((tmp_path / "meta.json").read_text())["sim"]["floor"] == "box"


def test_evaluate_on_the_height_field_records_it_and_refuses_to_mix_floors(tmp_path):
    """`evaluate --floor height_field` runs on the height field with its contact settings, says so in meta.json,
    and a later sweep into the same folder on another floor is refused (its parts would mix two physics)."""
    from legrepurpose.cli import main

    args = ["evaluate", "--policy", "zero", "--cells", "start", "--trials", "1", "--designs", "5",
            "--seconds", "0.3", "--batch-robots", "4", "--out", str(tmp_path), "--quiet"]
    assert main(args + ["--floor", "height_field"]) == 0
    sim = json.loads((tmp_path / "meta.json").read_text())["sim"]
    assert (sim["floor"], sim["contact_breaking_threshold"], sim["contact_erp"]) == ("height_field", 0.02, 0.08)
    with pytest.raises(ValueError, match="holds a sweep with other arguments"):
        evaluate("zero", tmp_path, EvalConfig(trials=1, cells="start", seconds=0.3, settle_seconds=0.15,
                                              batch_robots=4), designs=[5], progress=False)


def _write_csv(path, columns, rows):
    """A hand-built trials table: `columns` as the header, one line per tuple of `rows`; returns path."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        w.writerows(rows)
    return path


def test_start_cell_comparison_counts_designs_over_the_threshold(tmp_path):
    """Shipping report: per-design mean r_v of policy and baseline from trials tables, and the count of designs
    whose policy mean reaches the 1.21 unlock threshold (hand-built: design 0 at 1.3, design 1 at 1.0)."""
    from legrepurpose.analysis.report import format_comparison, start_cell_comparison

    def table(path, values):
        return _write_csv(path, ("design", "r_v"), values)

    pol = table(tmp_path / "p.csv", [(0, 1.2), (0, 1.4), (1, 0.9), (1, 1.1)])
    zero = table(tmp_path / "z.csv", [(0, 0.6), (0, 0.6), (1, 0.7), (1, 0.7)])
    rows = start_cell_comparison(pol, zero)
    assert [r["policy_r_v"] for r in rows] == pytest.approx([1.3, 1.0])
    assert [r["zero_r_v"] for r in rows] == pytest.approx([0.6, 0.7])
    assert [r["reaches_threshold"] for r in rows] == [True, False]
    assert "1 of 2" in format_comparison(rows)


def test_command_following_slope_is_one_when_tracking_and_zero_when_standing(tmp_path):
    """Shipping report: the slope of mean vx on the vx command is 1 for trials that move exactly as commanded,
    0 for trials that stand still, and 0.5 for half speed (hand-built tables)."""
    from legrepurpose.analysis.report import command_following, has_yaw_rates

    def table(path, pairs):
        return _write_csv(path, ("vx_cmd", "mean_vx"), pairs)

    cmds = [-0.3, -0.1, 0.05, 0.2]
    tracking = command_following(table(tmp_path / "t.csv", [(c, c) for c in cmds]))
    assert tracking["slope"] == pytest.approx(1.0) and tracking["correlation"] == pytest.approx(1.0)
    assert tracking["mean_abs_vx_m_per_s"] == pytest.approx(np.mean(np.abs(cmds)))
    assert command_following(table(tmp_path / "h.csv", [(c, c / 2) for c in cmds]))["slope"] == pytest.approx(0.5)
    standing = command_following(table(tmp_path / "s.csv", [(c, 0.0) for c in cmds]))
    assert standing["slope"] == pytest.approx(0.0, abs=1e-12) and standing["mean_abs_vx_m_per_s"] == 0.0
    assert np.isnan(standing["wz_slope"])  # a table without mean_wz (older evaluations)
    assert not has_yaw_rates(tmp_path / "s.csv")


def test_command_following_measures_yaw_where_the_table_has_it(tmp_path):
    """Shipping report: with a mean_wz column the yaw rate's slope on its command is reported too (0.5 for a
    robot that turns at half the commanded rate), and the report line names it; has_yaw_rates tells such a table
    from an older one."""
    from legrepurpose.analysis.report import command_following, format_following, has_yaw_rates

    rows = [(c, c, w, w / 2) for c, w in zip([-0.3, -0.1, 0.05, 0.2], [0.3, -0.2, 0.1, -0.05])]
    f = command_following(_write_csv(tmp_path / "w.csv", ("vx_cmd", "mean_vx", "wz_cmd", "mean_wz"), rows))
    assert f["slope"] == pytest.approx(1.0) and f["wz_slope"] == pytest.approx(0.5)
    assert f["wz_correlation"] == pytest.approx(1.0)
    assert "x wz command" in format_following("policy", f)
    assert has_yaw_rates(tmp_path / "w.csv")


def test_ship_checkpoint_makes_a_resumable_copy(tmp_path):
    """Shipping: the latest checkpoint becomes the deployable policy file (its provenance names that checkpoint
    and its sha256), and out/run/ holds config, log and that checkpoint alone, so that `--resume out/run` finds
    what a resume needs; no second copy of the checkpoint or the run files lies beside run/."""
    from conftest import write_small_checkpoint

    from legrepurpose.analysis.report import ship_checkpoint
    from legrepurpose.rl.checkpoint import latest_checkpoint
    from legrepurpose.rl.policy_file import read_policy_file
    from legrepurpose.runinfo import file_sha256

    run = tmp_path / "run_src"
    for update in (2, 4):
        write_small_checkpoint(run / "checkpoints" / f"ckpt_{update:07d}.pt", update=update, seed=update)
    (run / "config.json").write_text("{}")
    (run / "log.csv").write_text("update\n1\n")
    out = tmp_path / "out"
    (out).mkdir()
    (out / "policy.pt").write_bytes(b"an older version's full copy")
    policy = ship_checkpoint(run, out, tmp_path / "deployable.pt")
    assert policy == tmp_path / "deployable.pt"
    prov = read_policy_file(policy)[1]["provenance"]
    assert prov["checkpoint"] == "ckpt_0000004.pt"
    assert prov["checkpoint_sha256"] == file_sha256(run / "checkpoints" / "ckpt_0000004.pt")
    assert latest_checkpoint(out / "run").name == "ckpt_0000004.pt"
    assert sorted(p.name for p in (out / "run" / "checkpoints").iterdir()) == ["ckpt_0000004.pt"]
    assert (out / "run" / "config.json").exists()
    assert sorted(p.name for p in out.iterdir()) == ["run", "source.json"]
    source = json.loads((out / "source.json").read_text())
    assert source["policy_sha256"] == file_sha256(policy) and source["checkpoint"] == "ckpt_0000004.pt"


def test_ship_checkpoint_from_a_run_resumed_in_place(tmp_path):
    """Shipping a run that was resumed in place (`train --resume out/run`) keeps that folder, its log and its
    latest checkpoint (the old code deleted out/run before copying from it) and drops its older checkpoints;
    the deployable file comes from that latest checkpoint."""
    from conftest import write_small_checkpoint

    from legrepurpose.analysis.report import ship_checkpoint
    from legrepurpose.rl.policy_file import read_policy_file

    run = tmp_path / "out" / "run"
    for update in (2, 4):
        write_small_checkpoint(run / "checkpoints" / f"ckpt_{update:07d}.pt", update=update, seed=update)
    (run / "log.csv").write_text("update\n1\n2\n")
    policy = ship_checkpoint(run, tmp_path / "out", tmp_path / "deployable.pt")
    assert read_policy_file(policy)[1]["update"] == 4
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["ckpt_0000004.pt"]
    assert (run / "log.csv").read_text() == "update\n1\n2\n"
    assert not (tmp_path / "out" / "log.csv").exists()  # one copy: the run's own


def test_tracking_budget_separates_mean_error_from_variation_within_a_trial(tmp_path):
    """Report: trials whose mean speeds equal their commands have a steady r_v of exactly 2, whatever their actual
    r_v (the gap is variation within the trial); a mean yaw error of 0.2 rad/s gives 2 exp(-25 x 0.04) with the vx
    part at 2; a table without mean_wz is refused by name."""
    from legrepurpose.analysis.report import format_budget, tracking_budget

    cols = ("r_v", "vx_cmd", "wz_cmd", "mean_vx", "mean_wz")
    exact = tracking_budget(_write_csv(tmp_path / "a.csv", cols, [(1.2, 0.1, 0.2, 0.1, 0.2), (1.0, -0.2, 0, -0.2, 0)]))
    assert exact["r_v"] == pytest.approx(1.1) and exact["steady_r_v"] == pytest.approx(2.0)
    yaw = tracking_budget(_write_csv(tmp_path / "b.csv", cols, [(1.0, 0.1, 0.2, 0.1, 0.0)]))
    assert yaw["steady_r_v"] == pytest.approx(2 * np.exp(-1.0)) == yaw["steady_r_v_wz_only"]
    assert yaw["steady_r_v_vx_only"] == pytest.approx(2.0)
    assert "wz error alone" in format_budget("policy", yaw)
    with pytest.raises(ValueError, match="mean_wz"):
        tracking_budget(_write_csv(tmp_path / "c.csv", ("r_v", "vx_cmd", "wz_cmd", "mean_vx"), [(1, 0, 0, 0)]))


POOL_TASKS = '''"""Tasks for a pool started by the tests: where a worker runs, and a long sleep."""
import os
import time


def pid_after(seconds):
    time.sleep(seconds)
    return os.getpid()
'''
POOL_PARENT = '''import sys, time
from legrepurpose.analysis.sweep import worker_pool
from pool_tasks import pid_after
with worker_pool(2) as pool:
    seen = set()
    while len(seen) < 2:  # every worker has started (its initializer ran before its first task)
        seen |= set(pool.map(pid_after, [0.2, 0.2], chunksize=1))
    pool.map_async(time.sleep, [60, 60], chunksize=1)  # both busy, as in a design's evaluation
    time.sleep(0.2)
    print(*sorted(seen), flush=True)
    time.sleep(60)
'''


def _alive(pid: int) -> bool:
    """Whether process `pid` still runs: it exists (`os.kill(pid, 0)`) and is not a zombie (exited, unreaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:  # no /proc (not Linux): existence is all there is to go by
        return not Path("/proc").is_dir()


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_pool_workers_die_with_their_parent(tmp_path, sig):
    """`sweep.worker_pool`: a parent process whose two workers are busy in a 60 s task is killed (SIGKILL: no
    handler runs) or terminated (SIGTERM: its handler terminates the pool); within 5 s both workers are gone."""
    (tmp_path / "pool_tasks.py").write_text(POOL_TASKS)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(REPO), os.environ.get("PYTHONPATH", "")])}
    parent = subprocess.Popen([sys.executable, "-c", POOL_PARENT], stdout=subprocess.PIPE, text=True, env=env)
    workers = []
    try:
        workers = [int(p) for p in parent.stdout.readline().split()]
        assert len(workers) == 2 and all(_alive(p) for p in workers)
        parent.send_signal(sig)
        assert parent.wait(timeout=5) == (-signal.SIGKILL if sig == signal.SIGKILL else 128 + signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in workers), workers
    finally:  # leave nothing running, whatever failed
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for p in workers:
            if _alive(p):
                os.kill(p, signal.SIGKILL)


def test_coverage_limits_counts_the_frontier_and_projects_the_rate(tmp_path):
    """coverage_limits on a hand-made run: per-design counts come from the checkpoint's curriculum state, the aim is
    ceil(0.9 x the paper's cells), the rate is the window's new cells per million samples, and the hours sum the
    log's time steps across a resume (where time_s restarts), so the projection is missing / rate x hours per
    sample. The three limits: episodes per unlocked cell per hour are the window's episodes over designs and
    cells; a frontier cell whose start-free mean is above the threshold is held by the EMA's start; a converged
    frontier cell counts as one the paper's policy manages where the paper's map scores it above the threshold, and
    is counted under its |fx| centre."""
    import torch

    from legrepurpose.analysis.maps import load_paper_maps
    from legrepurpose.analysis.report import coverage_limits, format_coverage_limits
    from legrepurpose.envs.curriculum import ForceCurriculum

    cur = ForceCurriculum(len(DESIGNS))  # 4 start cells per design, EMA 0, no episodes
    cur.ema[0, 1, 1, 3, 3], cur.count[0, 1, 1, 3, 3] = 1.5, 100
    cur.ema[1, 1, 1, 3, 3], cur.count[1, 1, 1, 3, 3] = 1.0, 6  # start-free mean 1.0 / (1 - 0.9^6) = 2.13
    cur.ema[2, 1, 1, 3, 3], cur.count[2, 1, 1, 3, 3] = 1.0, 3  # start-free mean above, but too few episodes
    paper = load_paper_maps()
    row = np.flatnonzero((paper.design == 3) & np.all(paper.cell == [1, 1, 3, 3], axis=1))[0]
    cur.ema[3, 1, 1, 3, 3], cur.count[3, 1, 1, 3, 3] = 0.5, 50  # converged below
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    torch.save({"curriculum": cur.state_dict()}, run / "checkpoints" / "ckpt_0000003.pt")
    n = len(DESIGNS)
    header = ["update", "frames", "time_s", "episodes", *(f"unlocked_{d}" for d in range(n))]
    # 3 updates of 1e6 samples; a resume restarts time_s between the second and third (1 h + 1 h in all).
    log = [[1, 1e6, 3600.0, 7, *([2] * n)], [2, 2e6, 7200.0, 600, *([3] * n)], [3, 3e6, 3600.0, 0, *([4] * n)]]
    (run / "log.csv").write_text("\n".join(",".join(str(v) for v in r) for r in [header, *log]) + "\n")
    c = coverage_limits(run, window_samples=2e6)
    aim = [int(np.ceil(0.9 * np.count_nonzero(paper.design == d))) for d in range(n)]
    assert [r["aim"] for r in c["designs"]] == aim
    assert [r["unlocked"] for r in c["designs"]] == [4] * n
    assert c["designs"][0]["passed"] == 1 and c["designs"][0]["frontier_unvisited"] == 3
    assert c["designs"][1]["passed"] == 0 and c["designs"][1]["frontier_converged"] == 0
    assert c["window"]["new_cells"] == 2 * n and c["window"]["cells_per_million_samples"] == pytest.approx(n)
    assert c["window"]["hours"] == pytest.approx(1.0)  # the restart's negative step is not counted
    missing = sum(a - 4 for a in aim)
    assert c["missing_cells"] == missing
    assert c["samples_to_aim"] == pytest.approx(missing / n * 1e6)
    assert c["hours_to_aim"] == pytest.approx(c["samples_to_aim"] / 2e6)
    assert f"{missing} missing" in format_coverage_limits(c)
    assert c["window"]["episodes_per_hour"] == pytest.approx(600.0)  # the window's episodes (600 + 0) over 1 h
    assert c["designs"][0]["episodes_per_cell_hour"] == pytest.approx(600.0 / n / 4)
    assert c["designs"][0]["hours_to_pass_at_best"] == pytest.approx(9 / (600.0 / n / 4))
    assert [r["frontier_held_by_start"] for r in c["designs"][:3]] == [0, 1, 0]
    paper_passes = int(paper.velocity_reward[row] > 1.21)
    assert c["designs"][3]["converged_paper_passes"] == paper_passes
    assert c["designs"][3]["converged_paper_fails"] == 1 - paper_passes
    assert sum(r["converged_paper_passes"] + r["converged_paper_fails"] for r in c["designs"]) == 1
    by_fx = {r["abs_fx_N"]: r for r in c["converged_by_abs_fx"]}  # the converged cell's fx centre is -0.5 N
    assert sorted(by_fx) == [0.5, 1.5, 2.5, 3.5] and by_fx[0.5]["frontier_converged"] == 1
    assert by_fx[0.5]["converged_paper_passes"] == paper_passes and by_fx[1.5]["frontier_converged"] == 0


def test_gated_cot_counts_by_the_chosen_speed_and_never_a_failed_trial():
    """gated_cot: 'measured' counts |mean vx| > 0.1 whatever the command, 'command' counts |vx_cmd| > 0.1 whatever
    the robot did, a terminated trial counts under neither, and a counted COT is P / (m g |v|)."""
    from legrepurpose.task.metrics import gated_cot

    power, vx, cmd = np.array([1.0, 1.0, 1.0]), np.array([0.2, 0.05, 0.2]), np.array([0.05, 0.2, 0.2])
    alive = np.array([False, False, True])
    expect = 1.0 / (0.5 * GRAVITY_M_PER_S2 * 0.2)
    np.testing.assert_allclose(gated_cot(power, vx, cmd, alive, 0.5, "measured"), [expect, np.nan, np.nan])
    np.testing.assert_allclose(gated_cot(power, vx, cmd, alive, 0.5, "command"),
                               [np.nan, 1.0 / (0.5 * GRAVITY_M_PER_S2 * 0.05), np.nan])
    with pytest.raises(ValueError, match="cot_gate"):
        gated_cot(power, vx, cmd, alive, 0.5, "either")


def _hand_sweep(out: Path, gate: str) -> list[dict]:
    """A finished sweep folder written by hand: meta.json under `gate` and four trials of design 2 in one cell
    (a stall under a 0.2 m/s command, a walk, a slow command the robot outran, a failed walk)."""
    from legrepurpose.analysis.evaluate import _write_rows
    from legrepurpose.config import to_dict

    out.mkdir(parents=True)
    mass = DESIGNS[2].total_mass_kg
    rows = []
    for trial, (vx, cmd, dead) in enumerate([(0.02, 0.2, 0), (0.15, 0.2, 0), (0.12, 0.05, 0), (0.15, 0.2, 1)]):
        row = dict.fromkeys(TRIAL_COLUMNS, "")
        row.update({"design": 2, "ix": 1, "iz": 1, "ifx": 3, "ifz": 3, "trial": trial, "px": 0.0, "pz": 0.0,
                    "fx": -0.5, "fz": -0.5, "vx_cmd": cmd, "wz_cmd": 0.0, "r_v": 1.0, "mean_vx": vx, "mean_wz": 0.0,
                    "mean_power_w": 0.8, "terminated": dead, "flipped": 0, "mean_power_step_end_w": 0.6})
        row.update({f"mean_abs_torque_{j}": 0.1 for j in JOINT_NAMES})
        counted = not dead and abs(cmd if gate == "command" else vx) > 0.1
        row["cot"] = 0.8 / (mass * GRAVITY_M_PER_S2 * vx) if counted else ""
        rows.append(row)
    _write_rows(out / "trials.csv", rows)
    (out / "meta.json").write_text(json.dumps({"config": to_dict(EvalConfig(cot_gate=gate)), "trained_updates": 1}))
    return rows


def test_regate_recounts_a_finished_sweep_without_simulating_and_back(tmp_path):
    """regate_cot: a sweep run under 'command' re-counted under 'measured' drops the stall and counts the outrun
    slow command, each at P / (m g |v|) from its own columns; maps.csv and meta.json follow, and re-counting back
    to 'command' restores the table's COTs and forgets the re-count."""
    from legrepurpose.analysis.evaluate import regate_cot
    from legrepurpose.analysis.maps import load_maps_dir

    out = tmp_path / "sweep"
    _hand_sweep(out, "command")
    before = [r["cot"] for r in _read(out / "trials.csv")]
    expected = [r["cot"] for r in _hand_sweep(tmp_path / "measured", "measured")]
    regate_cot(out, "measured")
    got = [r["cot"] for r in _read(out / "trials.csv")]
    assert [g == "" for g in got] == [e == "" for e in expected] == [True, False, False, True]
    np.testing.assert_allclose([float(g) for g in got if g], [e for e in expected if e != ""], rtol=1e-5)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["config"]["cot_gate"] == "measured" and meta["cot_regated_from"] == "command"
    pmap = load_maps_dir(out)
    assert int(pmap.n_cot_trials[0]) == 2 and pmap.meta["cot_gate"] == "measured"
    regate_cot(out, "command")
    back = [r["cot"] for r in _read(out / "trials.csv")]
    assert [b == "" for b in back] == [b == "" for b in before]
    np.testing.assert_allclose([float(b) for b in back if b], [float(b) for b in before if b], rtol=1e-5)
    assert "cot_regated_from" not in json.loads((out / "meta.json").read_text())


def test_regate_to_step_end_power_takes_cot_from_that_column(tmp_path):
    """regate_cot with power_sampling 'step_end' counts the same trials at P_end / (m g |v|) from each trial's
    step-end power; meta.json and the maps record the sampling and what the sweep was run with, and a table
    from before the step-end power is refused, naming the column."""
    from legrepurpose.analysis.evaluate import regate_cot
    from legrepurpose.analysis.maps import load_maps_dir

    out = tmp_path / "sweep"
    rows = _hand_sweep(out, "measured")
    regate_cot(out, "measured", "step_end")
    got = [r["cot"] for r in _read(out / "trials.csv")]
    assert [g == "" for g in got] == [r["cot"] == "" for r in rows]
    np.testing.assert_allclose([float(g) for g in got if g], [0.75 * r["cot"] for r in rows if r["cot"] != ""],
                               rtol=1e-5)  # 0.6 W instead of 0.8 W
    meta = json.loads((out / "meta.json").read_text())
    assert meta["config"]["power_sampling"] == "step_end" and meta["power_regated_from"] == "substep_mean"
    assert "cot_regated_from" not in meta
    pmap = load_maps_dir(out)
    assert pmap.meta["power_sampling"] == "step_end" and pmap.meta["power_regated_from"] == "substep_mean"
    old = _read(out / "trials.csv")
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[k for k in old[0] if k != "mean_power_step_end_w"], extrasaction="ignore")
        w.writeheader()
        w.writerows(old)
    with pytest.raises(ValueError, match=r"\['mean_power_step_end_w'\].*step_end"):
        regate_cot(out, "measured", "step_end")


def test_regate_cli_and_its_errors(tmp_path, capsys):
    """`legrepurpose evaluate --out DIR --regate --cot-gate measured` re-counts a finished sweep, and a setting not
    given keeps the sweep's own; a folder without
    one, a sweep run without --policy and a trials table without its power column are answered with one line
    naming what is missing (exit 2)."""
    from legrepurpose.cli import main

    _hand_sweep(tmp_path / "sweep", "command")
    assert main(["evaluate", "--out", str(tmp_path / "sweep"), "--regate", "--cot-gate", "measured"]) == 0
    assert "cot_gate='measured'" in capsys.readouterr().out
    # A flag not given keeps the sweep's own: the gate stays 'measured' (not the flag's default) as power changes.
    assert main(["evaluate", "--out", str(tmp_path / "sweep"), "--regate", "--power-sampling", "step_end"]) == 0
    assert "cot_gate='measured', power_sampling='step_end'" in capsys.readouterr().out
    assert main(["evaluate", "--out", str(tmp_path / "sweep"), "--regate", "--power-sampling", "substep_mean"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--out", str(tmp_path / "empty"), "--regate"]) == 2
    assert "no finished sweep" in capsys.readouterr().err
    assert main(["evaluate", "--out", str(tmp_path / "x"), "--cells", "start"]) == 2
    assert "--policy is required" in capsys.readouterr().err
    old = _read(tmp_path / "sweep" / "trials.csv")
    with open(tmp_path / "sweep" / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[k for k in old[0] if k != "mean_power_w"], extrasaction="ignore")
        w.writeheader()
        w.writerows(old)
    assert main(["evaluate", "--out", str(tmp_path / "sweep"), "--regate"]) == 2
    assert "['mean_power_w']" in capsys.readouterr().err
