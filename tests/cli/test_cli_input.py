"""Bad input, interrupts and data safety at the command line: each case answered with one stderr line that names
the argument, file or field, a non-zero exit, no traceback, and nothing already written destroyed or mixed."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from legrepurpose import cli

REPO = Path(__file__).resolve().parents[2]


def answer(argv: list[str], capsys) -> tuple[int, list[str]]:
    """(exit code, stderr lines) of `legrepurpose ARGV` in this process; a parser error's SystemExit counts as its
    code."""
    try:
        code = cli.main(argv)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err.splitlines()


def assert_one_line(code: int, lines: list[str], *names: str) -> None:
    assert code != 0
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0]
    for name in names:
        assert name in lines[0], (name, lines[0])


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "legrepurpose.cli", *args]


def truncated_checkpoint(path: Path) -> Path:
    """The first 3000 bytes of a real torch checkpoint: what a copy cut short leaves."""
    import torch

    torch.save({"actor": {"w": torch.zeros(4096)}, "obs_dim": 46, "act_dim": 8}, path)
    path.write_bytes(path.read_bytes()[:3000])
    return path


@pytest.fixture
def bad_pt(tmp_path) -> Path:
    return truncated_checkpoint(tmp_path / "cut short.pt")


# ---------------------------------------------------------------- unreadable checkpoints

@pytest.mark.parametrize("argv", [
    ["rollout", "--seconds", "0.1", "--policy", "{pt}"],
    ["evaluate", "--policy", "{pt}", "--trials", "1", "--cells", "start", "--designs", "0", "--out", "{tmp}/ev"],
    ["experiment", "--virtual", "--lockstep", "--design", "2", "--policy", "{pt}", "--out", "{tmp}/ex"],
    ["log", "--port", "loop://", "--design", "2", "--policy", "{pt}", "--out", "{tmp}/log"],
])
def test_a_truncated_policy_file_is_refused_naming_it(argv, bad_pt, tmp_path, capsys):
    """rollout, evaluate, experiment and log given a truncated .pt answer with one line naming the file (no torch
    traceback) and write nothing."""
    argv = [a.format(pt=bad_pt, tmp=tmp_path) for a in argv]
    assert_one_line(*answer(argv, capsys), bad_pt.name)
    assert sorted(p.name for p in tmp_path.iterdir()) == [bad_pt.name]


def test_a_file_that_is_not_a_checkpoint_is_refused_naming_it(tmp_path, capsys):
    """A text file passed as --policy (a wrong .pt) is refused naming the file."""
    wrong = tmp_path / "notes.pt"
    wrong.write_text("not a checkpoint\n")
    assert_one_line(*answer(["rollout", "--policy", str(wrong)], capsys), "notes.pt")


def test_evaluate_of_an_actor_file_over_unlocked_cells_is_refused_naming_it(tmp_path, capsys):
    """A whole torch file without a curriculum (a warmstart actor.pt) given to `evaluate --cells unlocked` is refused
    in one line naming the file, and no results folder is made."""
    import torch

    actor = tmp_path / "actor.pt"
    torch.save({"actor": {}, "obs_dim": 46, "act_dim": 8}, actor)
    code, lines = answer(["evaluate", "--policy", str(actor), "--designs", "0", "--out", str(tmp_path / "ev")], capsys)
    assert_one_line(code, lines, "actor.pt", "--cells")
    assert not (tmp_path / "ev").exists()


def test_init_actor_truncated_is_refused_naming_the_field_and_file(bad_pt, tmp_path, capsys):
    """`train --init-actor` with a truncated file answers with one line naming init_actor and the file; no run
    folder is made."""
    code, lines = answer(["train", "--preset", "smoke", "--run-dir", str(tmp_path / "r"), "--init-actor", str(bad_pt),
                          "--quiet"], capsys)
    assert code == 2
    assert_one_line(code, lines, "'init_actor'", bad_pt.name)
    assert not (tmp_path / "r").exists()


# ---------------------------------------------------------------- training runs

def _smoke(**changes):
    from legrepurpose.config import smoke

    return dataclasses.replace(smoke(), **changes)


def _train(cfg, run_dir: Path) -> None:
    import torch

    from legrepurpose.rl.runner import train

    torch.manual_seed(0)
    train(cfg, run_dir, progress=False)


def _read_log(run_dir: Path) -> list[dict]:
    with open(run_dir / "log.csv", newline="") as f:
        return list(csv.DictReader(f))


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_train_refuses_a_run_dir_that_holds_a_run(tmp_path, capsys):
    """`train --run-dir` on a folder with another run's checkpoints answers with one line pointing to --resume and
    leaves every file of that run as it was (no mixed config, log or checkpoints)."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "ckpt_0000002.pt").write_bytes(b"old run")
    (run / "config.json").write_text('{"preset": "laptop"}\n')
    (run / "log.csv").write_text("update,frames\n1,10\n2,20\n")
    before = _snapshot(run)
    code, lines = answer(["train", "--preset", "smoke", "--run-dir", str(run), "--quiet"], capsys)
    assert_one_line(code, lines, "--resume", str(run))
    assert _snapshot(run) == before


def test_train_refuses_a_run_dir_with_a_log_but_no_checkpoint(tmp_path, capsys):
    """A folder whose run logged updates but was killed before its first checkpoint is refused too (one line)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "log.csv").write_text("update,frames\n1,10\n")
    assert_one_line(*answer(["train", "--preset", "smoke", "--run-dir", str(run), "--quiet"], capsys), "log.csv")
    assert (run / "log.csv").read_text() == "update,frames\n1,10\n"


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_train_refuses_a_bad_max_minutes(value, tmp_path, capsys):
    """`train --max-minutes -1` (or NaN) answers with one line naming max_minutes; no run folder is made."""
    code, lines = answer(["train", "--preset", "smoke", "--run-dir", str(tmp_path / "r"), "--max-minutes", value,
                          "--quiet"], capsys)
    assert_one_line(code, lines, "max")
    assert "max_minutes" in lines[0] or "--max-minutes" in lines[0]
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("extra, name", [(["--max-minutes", "-1"], "max_minutes"),
                                         (["--entropy-coef", "-0.5"], "entropy_coef")])
def test_resume_with_a_bad_override_leaves_the_run_as_it_was(extra, name, tmp_path, capsys):
    """`train --resume DIR` with an out-of-range override answers with one line naming the field and rewrites
    neither config.json nor anything else of the run."""
    from legrepurpose.config import to_dict

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(to_dict(_smoke())))
    (run / "checkpoints" / "ckpt_0000002.pt").write_bytes(b"not read: the override is refused first")
    before = _snapshot(run)
    assert_one_line(*answer(["train", "--resume", str(run), *extra, "--quiet"], capsys), name)
    assert _snapshot(run) == before


def test_resume_falls_back_to_the_newest_intact_checkpoint(tmp_path, capsys):
    """`train --resume` whose newest checkpoint is truncated says so in one stderr line, resumes from the one
    before (kept as it was), sets the bad one aside as *.unreadable (not deleted), and logs each update once."""
    run = tmp_path / "run"
    _train(_smoke(total_updates=2, checkpoint_every=1), run)
    newest = run / "checkpoints" / "ckpt_0000002.pt"
    cut = newest.read_bytes()[:5000]
    newest.write_bytes(cut)
    capsys.readouterr()
    code, lines = answer(["train", "--resume", str(run), "--total-updates", "3", "--quiet"], capsys)
    assert code == 0, lines
    assert len(lines) == 1 and "ckpt_0000002.pt" in lines[0] and "ckpt_0000001.pt" in lines[0], lines
    assert "Traceback" not in lines[0]
    assert (run / "checkpoints" / "ckpt_0000002.pt.unreadable").read_bytes() == cut
    assert [int(r["update"]) for r in _read_log(run)] == [1, 2, 3]
    names = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert names == ["ckpt_0000001.pt", "ckpt_0000002.pt", "ckpt_0000002.pt.unreadable", "ckpt_0000003.pt"]


def test_resume_with_no_intact_checkpoint_is_refused_and_renames_nothing(tmp_path, capsys):
    """With every checkpoint unreadable, `train --resume` answers with one line naming them and changes nothing."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    from legrepurpose.config import to_dict

    (run / "config.json").write_text(json.dumps(to_dict(_smoke())))
    bad = truncated_checkpoint(run / "checkpoints" / "ckpt_0000004.pt")
    before = _snapshot(run)
    assert_one_line(*answer(["train", "--resume", str(run), "--quiet"], capsys), bad.name)
    assert _snapshot(run) == before


def test_resume_drops_log_rows_past_its_checkpoint(tmp_path):
    """After a kill between checkpoints, log.csv holds rows past the last checkpoint (and maybe a cut-off row); the
    resume drops them before appending, so each update is logged exactly once and in order, the rows up to the
    checkpoint stay byte for byte, and resumes.jsonl records how many rows went."""
    from legrepurpose.rl.runner import train

    run = tmp_path / "run"
    _train(_smoke(total_updates=2, checkpoint_every=2), run)
    text = (run / "log.csv").read_bytes()
    header, *rows = text.decode().splitlines(keepends=True)
    fake = [rows[-1].replace("2,", "3,", 1), rows[-1].replace("2,", "4,", 1)]
    (run / "log.csv").write_bytes(text + "".join(fake).encode() + b"5,12")  # two stale rows, one cut short
    train(_smoke(), run, resume=True, overrides={"total_updates": 4}, progress=False)
    after = (run / "log.csv").read_bytes()
    assert after.startswith(text)
    logged = _read_log(run)
    assert [int(r["update"]) for r in logged] == [1, 2, 3, 4]
    assert [int(r["frames"]) for r in logged] == [128 * u for u in (1, 2, 3, 4)]
    assert json.loads((run / "resumes.jsonl").read_text().splitlines()[-1])["log_rows_dropped"] == 3


def test_truncate_log_keeps_rows_up_to_the_update():
    """truncate_log keeps the header and the whole rows with update <= the checkpoint's, in order."""
    import tempfile

    from legrepurpose.rl.logger import truncate_log

    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "log.csv"
        log.write_bytes(b"update,x\r\n1,a\r\n2,b\r\n3,c\r\n2,")
        assert truncate_log(log, 2) == 2
        assert log.read_bytes() == b"update,x\r\n1,a\r\n2,b\r\n"
        assert truncate_log(log, 2) == 0


def _wait_for(predicate, proc, seconds: float = 240) -> None:
    deadline = time.time() + seconds
    while time.time() < deadline and proc.poll() is None and not predicate():
        time.sleep(0.05)


def _interrupt(cmd: list[str], ready) -> tuple[subprocess.Popen, str]:
    """Run `cmd`, send it SIGINT once `ready()` holds, and return the finished process and its stderr.

    The child starts with SIGINT's default action, as under a terminal: a shell without job control (a script's
    background job) starts its children ignoring SIGINT, and Python then installs no KeyboardInterrupt handler."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for(ready, proc)
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc, err


def test_ctrl_c_in_train_writes_a_checkpoint_and_exits_130(tmp_path):
    """SIGINT during `train` stops after the update under way, writes its checkpoint, exits 130 with one stderr line
    naming it and --resume, and no traceback; the checkpoint holds the last logged update."""
    import torch

    run = tmp_path / "run"
    proc, err = _interrupt(_cli("train", "--preset", "smoke", "--total-updates", "500", "--checkpoint-every", "400",
                                "--run-dir", str(run), "--quiet"),
                           lambda: (run / "log.csv").is_file() and len((run / "log.csv").read_text().splitlines()) >= 3)
    assert proc.returncode == 130, err
    lines = err.splitlines()
    assert_one_line(proc.returncode, lines, "interrupted", "--resume")
    ckpts = sorted((run / "checkpoints").glob("ckpt_*.pt"))
    assert ckpts and ckpts[-1].name in lines[0]
    state = torch.load(ckpts[-1], weights_only=False)
    assert state["update"] == len(_read_log(run)) >= 2


def test_ctrl_c_in_evaluate_keeps_finished_designs_and_exits_130(tmp_path):
    """SIGINT during `evaluate` exits 130 with one stderr line and no traceback, keeping each finished design's
    part, and the same command then finishes from there."""
    out = tmp_path / "ev"
    args = ("evaluate", "--policy", "zero", "--cells", "start", "--trials", "2", "--seconds", "1", "--batch-robots",
            "8", "--designs", *map(str, range(15)), "--out", str(out), "--quiet")
    proc, err = _interrupt(_cli(*args), lambda: (out / "parts" / "design_00.csv").exists())
    assert proc.returncode == 130, err
    assert_one_line(proc.returncode, err.splitlines(), "interrupted", "kept")
    first = (out / "parts" / "design_00.csv").read_bytes()
    assert not (out / "trials.csv").exists()
    again = subprocess.run(_cli(*args), capture_output=True, text=True, env=_env(), timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert (out / "parts" / "design_00.csv").read_bytes() == first
    with open(out / "trials.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 15 * 4 * 2


# ---------------------------------------------------------------- evaluate

def test_evaluate_refuses_repeated_designs_before_torch(tmp_path):
    """`evaluate --designs 0 0` (which would double design 0's trials) answers with one line naming --designs, before
    torch is imported, and writes nothing."""
    code = ("import sys\nfrom legrepurpose import cli\nrc = cli.main(['evaluate', '--policy', 'zero', '--designs', "
            f"'0', '0', '--out', {str(tmp_path / 'ev')!r}])\nprint('torch' in sys.modules)\nsys.exit(rc)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=120)
    assert done.returncode == 2
    assert_one_line(done.returncode, done.stderr.splitlines(), "--designs", "0")
    assert done.stdout.strip() == "False"
    assert not (tmp_path / "ev").exists()


def test_a_failed_evaluate_start_leaves_no_meta_that_blocks_the_rerun(tmp_path, capsys, monkeypatch):
    """When the policy fails to load, evaluate answers in one line and leaves no meta.json; the corrected rerun into
    the same folder then runs."""
    from legrepurpose.analysis import evaluate as evaluate_mod

    def broken(policy):
        raise ValueError(f"policy {policy} could not be loaded")

    out = tmp_path / "ev"
    argv = ["evaluate", "--policy", "zero", "--cells", "start", "--trials", "1", "--seconds", "0.2", "--designs", "0",
            "--batch-robots", "4", "--out", str(out), "--quiet"]
    monkeypatch.setattr(evaluate_mod, "load_policy_fn", broken)
    assert_one_line(*answer(argv, capsys), "could not be loaded")
    assert not (out / "meta.json").exists()
    monkeypatch.undo()
    code, _ = answer(argv, capsys)
    assert code == 0 and (out / "meta.json").is_file() and (out / "trials.csv").is_file()


# ---------------------------------------------------------------- files, folders, ranges

def _extra_files(tmp_path: Path) -> dict[str, Path]:
    files = {"malformed.yaml": "legs: [\n  - name: x\n", "legs-not-a-list.yaml": "legs: {name: x}\n",
             "top-level-list.yaml": "- 1\n- 2\n", "design-entry-not-a-mapping.yaml": "designs: [d_h]\n",
             "unknown-key.yaml": "leggs: []\n", "malformed.json": '{"legs": [', "bad-leg-type.yaml":
                 "legs:\n  - {name: x, offset_m: short, travel_m: 0.02, input_range_rad: 1,\n"
                 "     parallel_stiffness_nm_per_rad: 0.1, series_stiffness_nm_per_rad: 1}\n"}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return {name: tmp_path / name for name in files}


@pytest.mark.parametrize("name", ["malformed.yaml", "legs-not-a-list.yaml", "top-level-list.yaml",
                                  "design-entry-not-a-mapping.yaml", "unknown-key.yaml", "malformed.json",
                                  "bad-leg-type.yaml"])
def test_a_bad_extra_design_file_is_refused_naming_the_file(name, tmp_path, capsys):
    """Malformed YAML/JSON or a wrong structure in `designs --extra FILE` raises DesignError naming the file, and
    the command answers with one line."""
    from legrepurpose.robot.design import DesignError, load_user_designs

    path = _extra_files(tmp_path)[name]
    with pytest.raises(DesignError, match=name):
        load_user_designs(path)
    assert_one_line(*answer(["designs", "--extra", str(path)], capsys), name)


@pytest.mark.parametrize("argv, names", [
    (["rollout", "--policy", "{dir}"], ["--policy", "{dir}"]),
    (["evaluate", "--policy", "{dir}", "--out", "{tmp}/ev"], ["--policy", "{dir}"]),
    (["evaluate", "--policy", "zero", "--out", "{file}"], ["--out", "{file}"]),
    (["urdf", "--out", "{file}"], ["--out", "{file}"]),
    (["render", "--out", "{dir}"], ["--out", "{dir}"]),
    (["designs", "--extra", "{dir}"], ["--extra", "{dir}"]),
    (["analyze"], ["--maps", "--source"]),
    (["analyze", "--maps", "{tmp}/nowhere"], ["--maps", "nowhere"]),
    (["select", "--task", "pull", "--force", "2", "--speed", "0.2", "--maps", "{tmp}/nowhere"], ["--maps"]),
    (["virtual-robot", "--port", "{tmp}/no-such-tty", "--seconds", "1"], ["no-such-tty"]),
    (["train", "--preset", "smoke", "--run-dir", "{file}"], ["--run-dir", "{file}"]),
    (["train", "--resume", "{tmp}/nowhere"], ["--resume", "nowhere"]),
    (["experiment", "--virtual", "--design", "2", "--policy", "zero", "--out", "{file}"], ["--out", "{file}"]),
])
def test_a_folder_for_a_file_or_the_reverse_is_refused_naming_it(argv, names, tmp_path, capsys):
    """A folder where a file is expected (or the reverse), a missing input or device: one line naming the argument
    or the path, and nothing written."""
    (tmp_path / "a folder").mkdir()
    (tmp_path / "a file").write_text("x\n")
    subs = {"dir": tmp_path / "a folder", "file": tmp_path / "a file", "tmp": tmp_path}
    argv = [a.format(**subs) for a in argv]
    assert_one_line(*answer(argv, capsys), *[n.format(**subs) for n in names])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a file", "a folder"]
    assert (tmp_path / "a file").read_text() == "x\n" and not any((tmp_path / "a folder").iterdir())


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "1e6", "61"])
def test_physics_check_refuses_seconds_outside_its_range(value, capsys):
    """`physics-check --seconds` 0, negative, NaN, infinite or beyond 60 s: one line naming --seconds and the
    allowed range."""
    assert_one_line(*answer(["physics-check", "--seconds", value], capsys), "--seconds", "[0.1, 60]")


@pytest.mark.parametrize("args, name", [
    (["--force", "nan", "--speed", "0.2"], "--force"), (["--force", "25", "--speed", "0.2"], "--force"),
    (["--force", "-1", "--speed", "0.2"], "--force"), (["--force", "2", "--speed", "nan"], "--speed"),
    (["--force", "2", "--speed", "3"], "--speed"), (["--force", "2", "--speed", "0.2", "--payload", "inf"],
                                                     "--payload"),
])
def test_select_refuses_nan_or_out_of_range_numbers(args, name, capsys):
    """`select --speed/--force/--payload` NaN or out of range: one line naming the option and its range."""
    assert_one_line(*answer(["select", "--task", "pull", *args], capsys), name, "allowed range")


@pytest.mark.parametrize("extra, name", [(["--design", "8"], "design"), (["--design", "2", "--duration", "3"],
                                                                          "--duration")])
def test_experiment_refuses_a_series_of_another_design_or_duration(extra, name, tmp_path, capsys):
    """`experiment --out DIR` where DIR holds a series of design 2 with 5 s trials refuses another design or trial
    length (one line naming it) and leaves the series as it was."""
    out = tmp_path / "series"
    out.mkdir()
    (out / "experiment.json").write_text(json.dumps({"sessions": [{"design": 2, "policy": "zero", "duration_s": 5.0}]}))
    before = _snapshot(out)
    argv = ["experiment", "--virtual", "--lockstep", "--policy", "zero", "--out", str(out), *extra]
    assert_one_line(*answer(argv, capsys), name, str(out))
    assert _snapshot(out) == before


def test_parser_errors_are_one_line(capsys):
    """A missing required argument or an unknown option is one line `legrepurpose CMD: error: ...` (no usage
    block), exit code 2."""
    for argv, name in ((["urdf"], "--out"), (["designs", "--bogus"], "--bogus"), (["evaluate", "--policy", "zero",
                                                                                   "--out", "x", "--trials", "y"],
                                                                                  "--trials")):
        code, lines = answer(argv, capsys)
        assert code == 2 and lines[0].startswith(f"legrepurpose {argv[0]}: error:")
        assert_one_line(code, lines, name)


def _maps_and_run(tmp_path: Path, maps_updates: int | None, run_update: int) -> tuple[Path, Path]:
    """A maps folder (the paper's first three designs) whose meta.json records `maps_updates` (no meta.json for
    None), and a run folder whose one checkpoint is a hand-made {"update", "curriculum"} dict."""
    import numpy as np
    import torch

    from legrepurpose.analysis.maps import load_paper_maps, save_maps

    paper = load_paper_maps()
    maps_dir, run = tmp_path / "maps", tmp_path / "run"
    save_maps(paper.subset(paper.design < 3), maps_dir / "maps.csv")
    if maps_updates is not None:
        (maps_dir / "meta.json").write_text(json.dumps({"trained_updates": maps_updates}))
    (run / "checkpoints").mkdir(parents=True)
    count = np.full((15, 3, 3, 8, 8), 5, dtype=np.int64)
    torch.save({"update": run_update, "curriculum": {"count": count}}, run / "checkpoints" / "ckpt_0000009.pt")
    return maps_dir, run


@pytest.mark.parametrize("maps_updates, names", [(7, ["--run", "update 9", "7 updates"]),
                                                 (None, ["--run", "meta.json"])])
def test_analyze_refuses_a_run_whose_update_is_not_the_maps(maps_updates, names, tmp_path, capsys):
    """`analyze --maps DIR --against paper --run RUN_DIR` whose latest checkpoint is at another update than the
    maps' trained_updates (maps of another policy), or maps without that record: one line naming --run and both
    updates (or meta.json), and no agreement.md written."""
    maps_dir, run = _maps_and_run(tmp_path, maps_updates, 9)
    argv = ["analyze", "--maps", str(maps_dir), "--against", "paper", "--run", str(run)]
    assert_one_line(*answer(argv, capsys), *names)
    assert not (maps_dir / "agreement.md").exists()


def test_analyze_refuses_run_without_against(tmp_path, capsys):
    """`analyze --maps DIR --run RUN_DIR` without --against paper: one line naming --run and --against."""
    maps_dir, run = _maps_and_run(tmp_path, 9, 9)
    assert_one_line(*answer(["analyze", "--maps", str(maps_dir), "--run", str(run)], capsys), "--run", "--against")


# ---------------------------------------------------------------- PyBullet's own output

def test_building_a_sim_prints_no_argv0_line(capfd):
    """A CLI run that builds PyBullet clients (physics-check) prints no `argv[0]=` line on the terminal."""
    capfd.readouterr()
    assert cli.main(["physics-check", "--design", "0", "--seconds", "0.1"]) in (0, 1)
    out, err = capfd.readouterr()
    assert "argv[0]" not in out and "argv[0]" not in err
    assert "design" in out.lower()


def test_a_cli_process_prints_neither_argv0_nor_the_build_time(tmp_path):
    """In a fresh process (`legrepurpose physics-check`), neither PyBullet's `argv[0]=` (stdout, at each connect)
    nor its build-time line (stderr, at import) comes out."""
    done = subprocess.run(_cli("physics-check", "--seconds", "0.1"), capture_output=True, text=True, env=_env(),
                          timeout=120)
    assert "argv[0]" not in done.stdout
    assert "build time" not in done.stderr and "argv[0]" not in done.stderr, done.stderr
