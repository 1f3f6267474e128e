"""End to end over a pseudo-terminal: the host (deploy, experiment, CLI) against the virtual robot's firmware.

Tests that check rates or time run the virtual robot in real time; the others
use its lockstep mode (one physics step per TARGETS frame), which is faster.
"""

from __future__ import annotations

import ast
import csv
import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from legrepurpose.figures.conditions import condition_figure
from legrepurpose.hardware import framing
from legrepurpose.hardware import protocol as p
from legrepurpose.hardware.deploy import TrialAborted, float32_safe_limits, run_trial
from legrepurpose.hardware.experiment import (
    Condition,
    load_trials,
    paper_conditions,
    read_trials,
    run_experiment,
    virtual_label,
)
from legrepurpose.hardware.link import RobotLink
from legrepurpose.hardware.trial_log import TELEMETRY_COLUMNS, read_meta, read_telemetry, trial_power_w
from legrepurpose.hardware.virtual_config import Faults, VirtualRobotConfig
from legrepurpose.hardware.virtual_robot import VirtualRobot
from legrepurpose.robot.design import DESIGNS

REPO = Path(__file__).resolve().parents[2]
FIGURES = REPO / "paper_figures"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DESIGN = 2


@pytest.fixture
def robot():
    """Factory: a started VirtualRobot on a fresh pty (stopped after the test)."""
    made = []

    def make(realtime: bool = True, design: int = DESIGN, **kwargs) -> VirtualRobot:
        r = VirtualRobot(VirtualRobotConfig(design_index=design, realtime=realtime, **kwargs)).start()
        made.append(r)
        return r

    yield make
    for r in made:
        r.stop()


class Gait:
    """A fake policy: a 2 Hz sine on every joint at the given amplitude, one policy step per call."""

    def __init__(self, amplitude: float = 0.3, stall_at: int | None = None, stall_s: float = 0.0,
                 raise_at: int | None = None, exc: BaseException | None = None) -> None:
        self.amplitude, self.calls = amplitude, 0
        self.stall_at, self.stall_s, self.raise_at, self.exc = stall_at, stall_s, raise_at, exc

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        assert obs.shape == (1, 46) and obs.dtype == np.float32
        self.calls += 1
        if self.calls == self.stall_at:
            time.sleep(self.stall_s)
        if self.calls == self.raise_at:
            raise self.exc
        phase = 2 * np.pi * 2.0 * self.calls * 0.01 + np.arange(8) * np.pi / 2
        return self.amplitude * np.sin(phase)[None]


def csv_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def decoded_raw(trial_dir: Path) -> list[framing.Frame]:
    """The frames in raw.bin, decoded offline."""
    return framing.FrameDecoder().feed((trial_dir / "raw.bin").read_bytes())


# --- one trial ---


def test_five_second_trial_rows_and_rates(robot, tmp_path):
    """Real time: a 5 s trial logs 500 +- 5 telemetry rows, sends ~100 TARGETS per second, loses no frame,
    and raw.bin holds exactly the frames that the CSV rows came from."""
    r = robot()
    res = run_trial(r.path, DESIGN, Gait(), 0.2, 0.0, -1.0, 0.0, 5.0, tmp_path / "t")
    assert res.completed and res.virtual
    assert abs(res.telemetry_rows - 500) <= 5
    rate = res.target_frames / res.host_elapsed_s
    # 100.0/s on an idle 2-core machine; a busy core makes the host take two samples at once now and then
    # (it acts on the newest), measured 93/s with one CPU hog beside the test.
    assert 90 <= rate <= 102, rate
    assert abs(res.host_elapsed_s - 5.0) < 0.1 and abs(res.robot_elapsed_s - 5.0) < 0.02
    header, rows = csv_rows(tmp_path / "t" / "telemetry.csv")
    assert tuple(header) == TELEMETRY_COLUMNS and len(rows) == res.telemetry_rows
    assert len(csv_rows(tmp_path / "t" / "commands.csv")[1]) == res.target_frames
    dt = np.diff(read_telemetry(tmp_path / "t")["t_us"])
    assert abs(np.median(dt) - 10_000) < 200
    meta = read_meta(tmp_path / "t")
    assert meta["completed"] and meta["safe_stop_confirmed"] and meta["link_stats"]["frames_missed"] == 0
    assert meta["torque_constants_nm_per_a"] == pytest.approx([0.6] * 8) and meta["virtual"] is True
    telemetry = [f for f in decoded_raw(tmp_path / "t") if isinstance(f.message, p.Telemetry)]
    assert len(telemetry) == res.telemetry_rows and meta["frames_received"] == len(decoded_raw(tmp_path / "t"))
    assert r.stats.targets_refused == 0 and r.stats.targets_clipped == 0 and r.stats.overruns == 0
    assert trial_power_w(tmp_path / "t") > 0


def test_500_hz_telemetry_keeps_the_policy_at_100_hz(robot, tmp_path):
    """Real time: STREAM 500 gives ~500 rows per second while the policy still steps at ~100 Hz."""
    r = robot()
    res = run_trial(r.path, DESIGN, Gait(), 0.2, 0.0, 0.0, 0.0, 1.0, tmp_path / "t", telemetry_hz=500)
    assert res.completed and abs(res.telemetry_rows - 500) <= 10
    assert 90 <= res.target_frames <= 102


def test_injected_corruption_is_counted_and_survived(robot, tmp_path):
    """Real time: with 0.2 % of the robot's bytes corrupted the trial completes; the link counts the bad frames
    and the gaps they leave, and never logs more rows than the robot sent."""
    r = robot(faults=Faults(corrupt_fraction=0.002), seed=3)
    res = run_trial(r.path, DESIGN, Gait(), 0.2, 0.0, 0.0, 0.0, 2.0, tmp_path / "t")
    assert res.completed
    stats = read_meta(tmp_path / "t")["link_stats"]
    assert r.stats.frames_corrupted > 0
    assert res.bad_frames > 0 and stats["frames_missed"] > 0
    assert res.bad_frames + stats["garbage_bytes"] > 0
    assert res.telemetry_rows < r.stats.telemetry_sent
    assert res.telemetry_rows > 0.6 * 200
    telemetry = [f for f in decoded_raw(tmp_path / "t") if isinstance(f.message, p.Telemetry)]
    assert len(telemetry) == res.telemetry_rows


def test_dropped_telemetry_shows_as_sequence_gaps(robot, tmp_path):
    """Real time: telemetry frames dropped by the robot are seen by the host as missed sequence numbers."""
    r = robot(faults=Faults(drop_fraction=0.05), seed=1)
    res = run_trial(r.path, DESIGN, Gait(), 0.2, 0.0, 0.0, 0.0, 1.0, tmp_path / "t")
    assert res.completed
    assert read_meta(tmp_path / "t")["link_stats"]["frames_missed"] == r.stats.telemetry_dropped > 0


def test_disconnect_leaves_a_complete_log_marked_incomplete(robot, tmp_path):
    """Real time: the port closing 1 s in aborts the trial; every logged row is whole, raw.bin matches the rows,
    and meta.json says completed = false with the reason."""
    r = robot(faults=Faults(disconnect_after_s=1.0))
    with pytest.raises(TrialAborted) as e:
        run_trial(r.path, DESIGN, Gait(), 0.2, 0.0, 0.0, 0.0, 3.0, tmp_path / "t")
    assert not e.value.result.completed and r.stats.disconnected
    meta = read_meta(tmp_path / "t")
    assert meta["completed"] is False and meta["error"]
    header, rows = csv_rows(tmp_path / "t" / "telemetry.csv")
    assert 85 <= len(rows) <= 105 and all(len(row) == len(header) for row in rows)
    assert all(len(row) == 9 for row in csv_rows(tmp_path / "t" / "commands.csv")[1])
    telemetry = [f for f in decoded_raw(tmp_path / "t") if isinstance(f.message, p.Telemetry)]
    assert len(telemetry) == len(rows) == meta["telemetry_rows"]


def test_telemetry_timeout_aborts_and_still_stops_the_robot(robot, tmp_path):
    """Real time: a robot whose telemetry stops arriving (all but 0.1 % dropped) aborts the trial on the host's
    telemetry timeout, and ENABLE 0 and STREAM 0 still reach it; a used trial folder is not overwritten."""
    r = robot(faults=Faults(drop_fraction=0.999))
    with pytest.raises(TrialAborted, match="telemetry"):
        run_trial(r.path, DESIGN, Gait(), 0.2, 0.0, 0.0, 0.0, 2.0, tmp_path / "t")
    assert not r.torque_on and r.rate_hz == 0 and r.stats.enable_off == 1
    assert read_meta(tmp_path / "t")["completed"] is False
    with pytest.raises(ValueError, match="already holds a trial"):
        run_trial(r.path, DESIGN, Gait(), 0.2, 0.0, 0.0, 0.0, 2.0, tmp_path / "t")


def test_watchdog_trips_when_the_host_stalls(robot, tmp_path):
    """Real time: a host that sends no TARGETS for 350 ms finds the robot limp 200 ms after the last one
    (status bit 1 set, torque bit clear) and aborts; only the next ENABLE 1 clears bit 1."""
    r = robot()
    with pytest.raises(TrialAborted, match="watchdog"):
        run_trial(r.path, DESIGN, Gait(stall_at=50, stall_s=0.35), 0.2, 0.0, 0.0, 0.0, 3.0, tmp_path / "t")
    assert len(r.stats.watchdog_trips) == 1 and 0.2 <= r.stats.watchdog_trips[0] < 0.215
    status = read_telemetry(tmp_path / "t")["status"]
    tripped = np.flatnonzero(status & p.STATUS_WATCHDOG_TRIPPED)
    assert len(tripped) and not np.any(status[tripped] & p.STATUS_TORQUE_ENABLED)
    assert np.all(status[tripped[0]:] & p.STATUS_WATCHDOG_TRIPPED)  # sticky
    assert read_meta(tmp_path / "t")["completed"] is False
    with RobotLink(r.path) as link:
        link.handshake()
        link.stream(100)
        assert link.telemetry(0.2).telemetry.watchdog_tripped
        link.enable(True)
        link.drain_telemetry()
        link.send_targets(DESIGNS[DESIGN].nominal_joint_angles_rad())
        sample = link.telemetry(0.2).telemetry
        assert sample.torque_enabled and not sample.watchdog_tripped


def test_targets_beyond_the_limits_never_leave_the_host(robot, tmp_path):
    """A policy that asks for far too much (+-5) only ever sends targets within the joint limits, as float32 on
    the wire, reaching them exactly: the robot never clips, never flags bit 3, never sends ERROR 2."""
    r = robot(realtime=False)

    def bang_bang(obs):
        bang_bang.k += 1
        return np.full((1, 8), 5.0 if bang_bang.k % 20 < 10 else -5.0)

    bang_bang.k = 0
    res = run_trial(r.path, DESIGN, bang_bang, 0.2, 0.0, 0.0, 0.0, 1.0, tmp_path / "t")
    assert res.completed
    targets = np.array(csv_rows(tmp_path / "t" / "commands.csv")[1], dtype=float)[:, 1:].astype(np.float32)
    limits = DESIGNS[DESIGN].joint_limits_rad()
    lower, upper = np.array([lo for lo, _ in limits]), np.array([hi for _, hi in limits])
    assert np.all(targets.astype(np.float64) >= lower) and np.all(targets.astype(np.float64) <= upper)
    lo32, hi32 = float32_safe_limits(DESIGNS[DESIGN])
    nominal = np.array(DESIGNS[DESIGN].nominal_joint_angles_rad())
    assert np.all(targets.max(0) == np.minimum(nominal + 0.5, hi32).astype(np.float32))
    assert np.all(targets.min(0) == np.maximum(nominal - 0.5, lo32).astype(np.float32))
    assert targets[:, 1].max() == np.float32(hi32[1]) and hi32[1] < 0.6  # d_vx front knee: at its limit, rounded in
    assert r.stats.targets_clipped == 0 and r.stats.errors_sent.get(p.ErrorCode.TARGET_CLIPPED, 0) == 0
    assert not np.any(read_telemetry(tmp_path / "t")["status"] & p.STATUS_TARGET_CLIPPED)


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), RuntimeError("policy blew up")])
def test_interrupt_or_exception_always_stops_the_robot(robot, tmp_path, exc):
    """Ctrl-C (propagated) or an exception (as TrialAborted) mid-trial: ENABLE 0 and STREAM 0 reach the robot
    before the port closes, and meta.json says the trial did not complete."""
    r = robot(realtime=False)
    expected = KeyboardInterrupt if isinstance(exc, KeyboardInterrupt) else TrialAborted
    with pytest.raises(expected):
        run_trial(r.path, DESIGN, Gait(raise_at=20, exc=exc), 0.2, 0.0, 0.0, 0.0, 2.0, tmp_path / "t")
    assert not r.torque_on and r.rate_hz == 0 and r.stats.enable_off == 1
    meta = read_meta(tmp_path / "t")
    assert meta["completed"] is False and meta["safe_stop_confirmed"] is True
    assert type(exc).__name__ in meta["error"]


def test_a_policy_too_slow_for_100_hz_is_refused_before_the_robot_is_touched(robot, tmp_path):
    """A policy slower than the 100 Hz loop allows is refused before the port is even opened."""
    r = robot(realtime=False)

    def slow(obs):
        time.sleep(0.02)
        return np.zeros((1, 8))

    with pytest.raises(ValueError, match="ms a step"):
        run_trial(r.path, DESIGN, slow, 0.2, 0.0, 0.0, 0.0, 1.0, tmp_path / "t")
    assert r.stats.frames_received == 0 and not (tmp_path / "t").exists()


def test_checkpoint_policy_runs_at_100_hz(robot, tmp_path):
    """Real time: a checkpoint path (loaded with torch, inside deploy only) runs fast enough for ~100 steps a second."""
    torch = pytest.importorskip("torch")
    policy = pytest.importorskip("legrepurpose.rl.policy")
    ckpt = tmp_path / "actor.pt"
    torch.save({"obs_dim": 46, "act_dim": 8, "actor": policy.make_actor(46, 8).state_dict()}, ckpt)
    r = robot()
    res = run_trial(r.path, DESIGN, str(ckpt), 0.2, 0.0, -1.0, 0.0, 1.0, tmp_path / "t")
    meta = read_meta(tmp_path / "t")
    assert res.completed and meta["policy"] == str(ckpt.resolve()) and meta["policy_latency_ms"] < 8
    assert 80 <= res.target_frames <= 102  # 100 on an idle machine; the rate itself is checked by the 5 s trial


def test_virtual_robot_follows_the_firmware_contract(robot):
    """Real time, raw bytes: silent until STREAM; PING -> INFO; STREAM 501 refused; a bad frame -> ERROR 1;
    TARGETS with torque off -> one ERROR 4 per second, not per frame; out-of-limit TARGETS are clipped with
    status bit 3 and one ERROR 2 per second; bit 3 clears with the next target inside the limits."""
    import serial

    r = robot()
    port = serial.serial_for_url(r.path, timeout=0.01)
    decoder, seq = framing.FrameDecoder(), iter(range(10_000))

    def talk(*msgs, raw: bytes = b"", wait_s: float = 0.05) -> list:
        port.write(b"".join(p.encode(m, next(seq)) for m in msgs) + raw)
        time.sleep(wait_s)
        return [f.message for f in decoder.feed(port.read(port.in_waiting))]

    try:
        assert talk(wait_s=0.15) == []
        [info] = talk(p.Ping())
        assert (info.protocol_version, info.n_joints, info.robot_id) == (1, 8, 0xF002)
        assert talk(raw=p.encode_frame(p.MsgType.STREAM, 99, (501).to_bytes(2, "little"))) == [
            p.Ack(p.MsgType.STREAM, p.AckStatus.REFUSED)]
        bad = bytearray(p.encode(p.Ping(), 98))
        bad[-1] ^= 0xFF
        assert [m.code for m in talk(raw=bytes(bad))] == [p.ErrorCode.BAD_FRAME]
        assert [m.code for m in talk(*[p.Targets([0.0] * 8)] * 20)] == [p.ErrorCode.REFUSED_TORQUE_OFF]
        assert talk(p.Enable(True), p.Stream(100), wait_s=0.01)[:2] == [
            p.Ack(p.MsgType.ENABLE, p.AckStatus.OK), p.Ack(p.MsgType.STREAM, p.AckStatus.OK)]
        out_of_range = [m for _ in range(30) for m in talk(p.Targets([3.0] * 8), wait_s=0.01)]
        assert [m.code for m in out_of_range if isinstance(m, p.Error)] == [p.ErrorCode.TARGET_CLIPPED]
        assert [m for m in out_of_range if isinstance(m, p.Telemetry)][-1].target_clipped
        nominal = DESIGNS[DESIGN].nominal_joint_angles_rad()
        back = [m for _ in range(5) for m in talk(p.Targets(nominal), wait_s=0.01) if isinstance(m, p.Telemetry)]
        assert not back[-1].target_clipped and back[-1].torque_enabled
        assert r.stats.targets_clipped == 30 and r.stats.targets_refused == 20
    finally:
        talk(p.Enable(False), p.Stream(0))
        port.close()


# --- the experiment ---


def write_answers_csv(path: Path, conditions: list[Condition], trials: int) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["condition", "trial", "distance_m", "time_s"])
        for c in conditions:
            for k in range(1, trials + 1):
                w.writerow([c.id, k, 0.1 * (1 + c.pull_n), 0.5])
    return path


def never_ask(prompt: str) -> str:
    raise AssertionError(f"a scripted run asked the operator: {prompt!r}")


def test_experiment_with_answers_runs_and_resumes(robot, tmp_path):
    """A scripted series stops where its answers file ends and a rerun resumes there: 16 conditions x 1 trial end
    up in trials.csv exactly once each, with speed = distance / time, a COT, the load set per condition, and
    every row marked virtual."""
    r = robot(realtime=False)
    conditions = paper_conditions()
    assert len({c.id for c in conditions}) == 16
    assert {(c.direction, c.fx_n) for c in conditions if c.pull_n == 2} == {(1, -2.0), (-1, 2.0)}
    partial = write_answers_csv(tmp_path / "a.csv", conditions[:6], 1)
    out = tmp_path / "hw" / "design2"
    lines = []
    first = run_experiment(r.path, DESIGN, "zero", out, answers=partial, ask=never_ask, trials=1, duration_s=0.5,
                           virtual_robot=r, print_fn=lines.append)
    assert (first.rows_written, first.skipped, first.remaining) == (6, 0, 10)
    assert any("resume" in line for line in lines)
    full = tmp_path / "a.json"
    full.write_text(json.dumps([{"condition": c.id, "trial": 1, "distance_m": 0.1 * (1 + c.pull_n), "time_s": 0.5}
                                for c in conditions]))
    second = run_experiment(r.path, DESIGN, "zero", out, answers=full, ask=never_ask, trials=1, duration_s=0.5,
                            virtual_robot=r, print_fn=lines.append)
    assert (second.rows_written, second.skipped, second.remaining) == (10, 6, 0)
    assert r.load == (conditions[-1].fx_n, conditions[-1].fz_n)
    rows = read_trials(out / "trials.csv")
    assert sorted(row["condition"] for row in rows) == sorted(c.id for c in conditions)
    for row in rows:
        assert float(row["speed_m_per_s"]) == pytest.approx(float(row["distance_m"]) / float(row["time_s"]))
        assert float(row["cot"]) > 0 and row["virtual"] == "True" and row["measured_by"] == "answers file"
        assert read_meta(out / row["log_dir"])["completed"] is True
    third = run_experiment(r.path, DESIGN, "zero", out, answers=full, ask=never_ask, trials=1, duration_s=0.5,
                           virtual_robot=r, print_fn=lines.append)
    assert (third.rows_written, third.skipped) == (0, 16)


def test_operator_answers_are_checked_and_reasked(robot, tmp_path):
    """An operator's non-numeric or out-of-range answer is refused with a message naming the field and its range,
    and asked again; the accepted values land in trials.csv."""
    r = robot(realtime=False)
    replies = iter(["", "abc", "-1", "0.12", "0", "x", "0.6"])
    prompts, lines = [], []

    def ask(prompt):
        prompts.append(prompt)
        return next(replies)

    res = run_experiment(r.path, DESIGN, "zero", tmp_path / "hw", ask=ask, trials=1, duration_s=0.3,
                         conditions=[Condition(1, 0.0, 0.0)], print_fn=lines.append)
    assert res.rows_written == 1
    text = "\n".join(lines)
    assert "distance_m must be a number in [0, 10] m; got 'abc'" in text
    assert "distance_m must be a number in [0, 10] m; got '-1'" in text
    assert "time_s must be a number in (0, 60] s; got '0'" in text and "got 'x'" in text
    row = read_trials(tmp_path / "hw" / "trials.csv")[0]
    assert (float(row["distance_m"]), float(row["time_s"]), row["measured_by"]) == (0.12, 0.6, "operator")
    assert "Enter" in prompts[0]


# --- figures and table from the produced trials ---


def load_script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"paper_figures_{name}", FIGURES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def virtual_results(tmp_path_factory) -> Path:
    """Three designs (Table II's 2, 8, 11), four conditions, two trials each, measured from the virtual robot."""
    root = tmp_path_factory.mktemp("results") / "hardware"
    conditions = [Condition(d, f, 0.0) for f in (0.0, 2.0) for d in (1, -1)]
    for design in (2, 8, 11):
        with VirtualRobot(VirtualRobotConfig(design_index=design, realtime=False)) as r:
            res = run_experiment(r.path, design, Gait(amplitude=0.4), root / f"design{design}", ask=never_ask,
                                 trials=2, duration_s=0.4, conditions=conditions, virtual_robot=r,
                                 print_fn=lambda s: None)
        assert res.rows_written == 8
    return root


def test_pruned_series_keeps_one_full_trial_and_draws_the_same_figures(virtual_results, tmp_path):
    """Keeping one example trial folder per design (`prune_trial_logs`) leaves trials.csv whole: the rows the
    figures read are unchanged and Fig. 9, Fig. 10 and Table II come out byte-identical; the kept folder is a full
    trial (raw bytes, telemetry, commands, meta) whose telemetry gives the power its row records."""
    import shutil

    from legrepurpose.hardware.experiment import prune_trial_logs

    fig9, fig10, table2 = (load_script(n) for n in ("fig9_real_speed", "fig10_real_cot", "table2_sim_vs_real"))

    def draw(root: Path, out: Path) -> list[bytes]:
        paths = [fig9.main(root, out / "fig9.png"), fig10.main(root, out / "fig10.png"),
                 table2.main(root, out / "table2.png", sim_source="paper")]
        return [q.read_bytes() for q in (*paths, out / "table2.csv", out / "table2.md")]

    root = tmp_path / "hardware"
    shutil.copytree(virtual_results, root)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "source"} for r in rows]  # noqa: E731
    before_rows, before = strip(load_trials(root)), draw(root, tmp_path / "before")
    for design in (2, 8, 11):
        assert prune_trial_logs(root / f"design{design}") == 7
        kept = [q for q in (root / f"design{design}").glob("design*/*/trial*") if q.is_dir()]
        assert len(kept) == 1
        assert sorted(f.name for f in kept[0].iterdir()) == ["commands.csv", "meta.json", "raw.bin", "telemetry.csv"]
        row = read_trials(root / f"design{design}" / "trials.csv")[0]
        assert (root / f"design{design}" / row["log_dir"]) == kept[0]
        assert float(row["power_w"]) == pytest.approx(trial_power_w(kept[0]), rel=1e-5)
    assert strip(load_trials(root)) == before_rows
    assert draw(root, tmp_path / "after") == before


def test_figure_scripts_run_on_the_trials_and_say_virtual(virtual_results, tmp_path):
    """Fig. 9, Fig. 10 and Table II draw from the produced trials.csv files; each says the data come from the
    virtual robot (simulation), not hardware; Table II lists the three designs with a rank agreement."""
    rows = load_trials(virtual_results)
    assert len(rows) == 24 and all(r["virtual"] for r in rows)
    assert all(abs(float(x["time_s"]) - 0.4) < 0.05 for x in read_trials(virtual_results / "design8" / "trials.csv"))
    mark = "virtual robot (simulation), not hardware"
    assert virtual_label(rows) == mark
    fig9, fig10, table2 = (load_script(n) for n in ("fig9_real_speed", "fig10_real_cot", "table2_sim_vs_real"))
    fig = condition_figure(rows, "speed_m_per_s", "speed", "Fig. 9")
    assert mark in fig._suptitle.get_text()
    for module, name in ((fig9, "fig9"), (fig10, "fig10")):
        out = module.main(virtual_results, tmp_path / f"{name}.png")
        assert out.read_bytes()[:8] == PNG_MAGIC
    out = table2.main(virtual_results, tmp_path / "t2" / "table2.png", sim_source="paper")
    assert out.read_bytes()[:8] == PNG_MAGIC
    md = out.with_suffix(".md").read_text()
    assert mark in md and "paper (reference data)" in md and "Spearman" in md
    header, table = csv_rows(out.with_suffix(".csv"))
    assert [int(r[0]) for r in table] == [2, 8, 11]
    assert float(table[0][header.index("sim_total_velocity_reward")]) == pytest.approx(374.9, abs=0.1)


def test_table2_reads_our_maps(virtual_results, tmp_path):
    """Table II with --sim-source ours takes the simulated totals from our maps folder and labels them ours."""
    from legrepurpose.analysis.maps import MAP_COLUMNS, TORQUE_COLUMNS

    sim = tmp_path / "eval"
    sim.mkdir()
    with open(sim / "maps.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(MAP_COLUMNS)
        for design, rv in ((2, 1.5), (8, 1.2), (11, 0.9)):
            w.writerow([design, 1, 1, 2, 3, 0.0, 0.0, -1.5, -0.5, rv, 1.0 + design / 10, *[0.1] * len(TORQUE_COLUMNS)])
    table2 = load_script("table2_sim_vs_real")
    table, agreement = table2.build_table(virtual_results, sim, "ours")
    assert [r["sim_total_velocity_reward"] for r in table] == [1.5, 1.2, 0.9]
    assert agreement["sim_label"] == "ours"
    assert math.isnan(agreement["speed"]) or -1 <= agreement["speed"] <= 1


# --- CLI ---


@pytest.fixture
def cli_main(monkeypatch):
    """legrepurpose.cli.main with only the hardware commands registered."""
    from legrepurpose import cli

    monkeypatch.setattr(cli, "COMMAND_MODULES", ("legrepurpose.cli.hardware",))
    return cli.main


def test_cli_rejects_bad_input_naming_field_and_range(cli_main, capsys):
    """Bad CLI input exits with an error naming the field and its allowed range."""
    main = cli_main

    base = ["log", "--port", "loop://", "--policy", "zero", "--out", "/nonexistent/never-written"]
    with pytest.raises(SystemExit):
        main(base + ["--design", "15"])
    assert "outside the allowed range [0, 14]" in capsys.readouterr().err
    for extra, message in ((["--vx", "0.5"], "vx must be in [-0.3, 0.3] m/s"),
                           (["--duration", "0"], "duration must be in (0, 600] s"),
                           (["--fx", "-9"], "fx must be in [-4, 4] N")):
        assert main(base + ["--design", "2", *extra]) == 2
        assert message in capsys.readouterr().err
    assert main(["virtual-robot", "--corrupt", "1.5", "--seconds", "1"]) == 2
    assert "corrupt_fraction must be a fraction in [0, 1)" in capsys.readouterr().err
    assert not Path("/nonexistent/never-written").exists()


def test_cli_virtual_robot_process_serves_the_log_command(cli_main, tmp_path):
    """`legrepurpose virtual-robot --pty` in its own process prints a port that `legrepurpose log` runs a trial on."""
    command = [sys.executable, "-m", "legrepurpose.cli.hardware", "virtual-robot", "--design", "8", "--pty",
               "--lockstep", "--seconds", "20"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO)
    try:
        port = None
        for line in proc.stdout:
            m = re.search(r"port (/dev/\S+)", line)
            if m:
                port = m.group(1)
                break
        assert port, "virtual-robot printed no port"
        assert cli_main(["log", "--port", port, "--design", "8", "--policy", "zero", "--vx", "-0.2", "--fx", "1",
                     "--duration", "0.5", "--out", str(tmp_path / "t")]) == 0
        meta = read_meta(tmp_path / "t")
        assert meta["completed"] and meta["virtual"] and meta["robot_id"] == 0xF008
    finally:
        proc.terminate()
        proc.wait(timeout=10)


# --- layering ---


def test_hardware_layer_imports_neither_torch_nor_pybullet():
    """In a fresh interpreter, importing the host-side hardware modules (and the virtual robot's module, whose
    PyBullet loads only when a robot starts) pulls in neither torch nor pybullet."""
    code = ("import sys\n"
            "import legrepurpose.hardware.protocol, legrepurpose.hardware.link, legrepurpose.hardware.deploy\n"
            "import legrepurpose.hardware.experiment, legrepurpose.hardware.virtual_robot, legrepurpose.cli.hardware\n"
            "bad = [m for m in ('torch', 'pybullet', 'torchrl', 'matplotlib') if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_action_scale_has_one_home_read_by_the_env_and_the_host():
    """One home for the action scale: task.limits defines ACTION_SCALE_RAD (the study's 0.5 rad), the env and the
    host import it from there and neither assigns its own (their sources, read: importing the env needs torch); the
    host's targets move by exactly that scale per unit action, and clip the action to [-1, 1] by default and to
    [-2, 2] for a policy with action_bound 2 (then to the joint limits)."""
    from legrepurpose.hardware.deploy import targets_from_action
    from legrepurpose.task.limits import ACTION_SCALE_RAD

    assert ACTION_SCALE_RAD == 0.5
    for module in ("envs/leg_env.py", "hardware/deploy.py"):
        tree = ast.parse((REPO / "legrepurpose" / module).read_text())
        assigned = [n for n in ast.walk(tree) if isinstance(n, (ast.Assign, ast.AnnAssign))
                    and any(getattr(t, "id", None) == "ACTION_SCALE_RAD"
                            for t in (n.targets if isinstance(n, ast.Assign) else [n.target]))]
        imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                    and any(a.name == "ACTION_SCALE_RAD" for a in n.names)]
        assert not assigned and [m.rsplit(".", 1)[-1] for m in imported] == ["limits"], module
    nominal, wide = np.linspace(-0.2, 0.2, 8), np.full(8, 10.0)
    action = np.array([-3.0, -1.0, -0.5, 0.0, 0.25, 0.5, 1.0, 3.0])
    np.testing.assert_allclose(targets_from_action(action, nominal, -wide, wide),
                               nominal + ACTION_SCALE_RAD * np.clip(action, -1, 1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(targets_from_action(action, nominal, -wide, wide, action_bound=2.0),
                               nominal + ACTION_SCALE_RAD * np.clip(action, -2, 2), rtol=0, atol=1e-15)
    np.testing.assert_allclose(targets_from_action(np.full(8, 1.5), nominal, -wide, wide, action_bound=2.0),
                               nominal + 0.75, rtol=0, atol=1e-15)
    narrow = np.full(8, 0.6)
    np.testing.assert_array_equal(targets_from_action(np.full(8, 3.0), nominal, -narrow, narrow, action_bound=2.0),
                                  narrow)
