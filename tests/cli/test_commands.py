"""Command smoke runs: rollout, render, designs, urdf, the benchmark and the other scripts."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from legrepurpose import cli
from legrepurpose.rl.checkpoint import latest_checkpoint
from legrepurpose.robot.design import DESIGNS

REPO = Path(__file__).resolve().parents[2]


def test_rollout_cli_writes_a_gif(tmp_path, capsys):
    """`legrepurpose rollout ... --gif` writes an animated GIF and prints the mean r_v and the COT."""
    gif = tmp_path / "r.gif"
    rc = cli.main(["rollout", "--design", "3", "--vx", "0.2", "--fx", "-1", "--seconds", "1.2", "--every", "10",
                   "--no-randomization", "--gif", str(gif)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "mean r_v" in out and "cost of transport" in out and str(gif) in out
    with Image.open(gif) as im:
        assert im.is_animated and im.n_frames >= 2 and im.size == (320, 240)


def test_rollout_cli_runs_a_checkpoint_policy(smoke_run, capsys):
    """`--policy PATH` drives the robot with a trained checkpoint's mean action."""
    run_dir, _ = smoke_run
    assert cli.main(["rollout", "--policy", str(latest_checkpoint(run_dir)), "--seconds", "0.2"]) == 0
    assert "mean r_v" in capsys.readouterr().out


@pytest.mark.parametrize("args, field", [
    (["--vx", "0.31"], "--vx"), (["--wz", "-0.4"], "--wz"), (["--px", "0.2"], "--px"), (["--pz", "0.08"], "--pz"),
    (["--fx", "4.5"], "--fx"), (["--fz", "-5"], "--fz"), (["--seconds", "0"], "--seconds"),
    (["--policy", "no/such/file.pt"], "--policy"),
])
def test_rollout_cli_rejects_bad_inputs_naming_the_field(args, field, capsys):
    """Out-of-range task inputs or a missing policy file exit with code 2 and a message naming the field."""
    assert cli.main(["rollout", *args]) == 2
    assert field in capsys.readouterr().err


def test_render_cli_writes_a_png(tmp_path):
    """`legrepurpose render` writes a PNG of the asked size that shows something (not one flat colour)."""
    png = tmp_path / "d.png"
    assert cli.main(["render", "--design", "d_vx__d_l", "--out", str(png), "--width", "160", "--height", "120"]) == 0
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size == (160, 120)
        assert len(np.unique(np.asarray(im.convert("RGB")).reshape(-1, 3), axis=0)) > 10


def test_designs_cli_lists_the_15_designs(capsys):
    """`legrepurpose designs` prints one row per design, in index order."""
    assert cli.main(["designs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = [line.split() for line in lines if line.split() and line.split()[0].isdigit()]
    assert [int(r[0]) for r in rows] == list(range(15))
    assert [(r[1], r[2]) for r in rows] == [(d.front.name, d.rear.name) for d in DESIGNS]


def test_urdf_cli_writes_every_design(tmp_path):
    """`legrepurpose urdf --design all --out DIR` writes 15 well-formed URDFs, one per design."""
    assert cli.main(["urdf", "--design", "all", "--out", str(tmp_path)]) == 0
    files = sorted(tmp_path.glob("*.urdf"))
    assert len(files) == len(DESIGNS)
    for f in files:
        assert ET.parse(f).getroot().tag == "robot"


@pytest.mark.slow
def test_bench_env_script_runs_on_a_tiny_budget(tmp_path):
    """scripts/bench_env.py runs end to end on a tiny budget and writes its numbers as JSON."""
    out = tmp_path / "bench.json"
    script = REPO / "scripts" / "bench_env.py"
    done = subprocess.run([sys.executable, str(script), "--robots", "4", "--steps", "20", "--updates", "2",
                           "--train-robots-per-worker", "2",
                           "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["env"]["env_steps_per_s"] > 0 and result["env"]["floor_steps_per_s"] > 0
    assert result["train"]["train_samples_per_s"] > 0 and result["train"]["collect_samples_per_s"] > 0


def test_diagnose_gait_script_runs_and_keeps_the_hips_inside_each_limit(tmp_path):
    """scripts/diagnose_gait.py runs one design end to end and writes its tables: 3 conditions x 5 hip limits; in
    every row the hips' clipped mean action lies inside the row's limit, and at limits of 1 or less the share of
    steps at the limit is at least the share where the unclipped mean passes 1 (each such step is at the limit)."""
    script = REPO / "scripts" / "diagnose_gait.py"
    done = subprocess.run([sys.executable, str(script), "--trials", "4", "--designs", "2", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=600, cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((tmp_path / "hip_limit_diagnosis.json").read_text())
    rows = result["rows"]
    assert len(rows) == 15 and (tmp_path / "hip_limit_diagnosis.md").exists()
    assert {(r["condition"], r["hip_limit"]) for r in rows} == {
        (c, h) for c in ("standing", "walking", "start_cells") for h in (2.0, 1.5, 1.0, 0.75, 0.5)}
    for r in rows:
        assert max(abs(r["front_hip_action"]), abs(r["rear_hip_action"])) <= r["hip_limit"] + 1e-9
        if r["hip_limit"] <= 1.0:
            assert r["hip_at_limit_share"] >= r["raw_beyond_1_share"]


def test_diagnose_gait_script_refuses_bad_trials(tmp_path):
    """--trials must be a positive multiple of 4; the error names the flag."""
    done = subprocess.run([sys.executable, str(REPO / "scripts" / "diagnose_gait.py"), "--trials", "6", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.returncode == 2 and "--trials" in done.stderr


def test_make_maps_script_puts_one_complete_set_in_place(tmp_path):
    """scripts/make_maps.py on one design's start cells: the sweep, the report, the agreement and Fig. 5-8 land in
    --out together with the sweep's meta.json; a stale trials table there is replaced by this sweep's, whose
    trials keep both mean powers (the substep mean and the step-end sample, two different estimates); the
    agreement report names its maps as the maps.csv beside it, not the work folder; --out's README.md is left
    alone."""
    import csv

    work, out = tmp_path / "work", tmp_path / "out"
    out.mkdir()
    (out / "trials.csv.gz").write_bytes(b"stale")
    (out / "README.md").write_text("kept")
    cmd = [sys.executable, str(REPO / "scripts" / "make_maps.py"), "--designs", "0", "--cells", "start",
           "--trials", "2", "--seconds", "0.4", "--jobs", "1", "--batch-robots", "8", "--work", str(work),
           "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    for name in ("maps.csv", "meta.json", "trials.csv", "analysis.txt", "agreement.md", "agreement.json",
                 "fig5_design0_velocity.png", "fig6_velocity_all.png", "fig7_cot_all.png", "fig8_leg_pairs.png"):
        assert (out / name).exists(), name
    assert not (out / "trials.csv.gz").exists() and (out / "README.md").read_text() == "kept"
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 * 2
    substep = np.array([float(r["mean_power_w"]) for r in rows])
    step_end = np.array([float(r["mean_power_step_end_w"]) for r in rows])
    assert np.all(np.isfinite(step_end)) and np.all(step_end >= 0) and not np.allclose(step_end, substep)
    assert json.loads((out / "meta.json").read_text()) == json.loads((work / "meta.json").read_text())
    assert json.loads((out / "agreement.json").read_text())["ours"] == "maps.csv"
    assert str(work) not in (out / "agreement.md").read_text()


def test_make_maps_script_refuses_to_package_partial_maps(tmp_path):
    """--package with --designs (maps of part of the designs) is refused before anything runs, naming the flags."""
    done = subprocess.run([sys.executable, str(REPO / "scripts" / "make_maps.py"), "--designs", "0", "--package",
                           "--work", str(tmp_path / "w"), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.returncode == 2 and "--package" in done.stderr and not (tmp_path / "w").exists()
