"""The repository stays light: what results/ tracks, how big it is, and that what it keeps is complete for
the readers that draw from it (results/README.md says what each folder holds)."""

from __future__ import annotations

import gzip
import subprocess
from pathlib import Path

import pytest

from legrepurpose.tables import open_table, read_table, table_path

REPO = Path(__file__).resolve().parents[2]
MAX_RESULTS_BYTES = 20_000_000
MAX_FILE_BYTES = 5_000_000


def _tracked(folder: str) -> list[Path]:
    """Files git tracks under `folder` of this checkout; skips the test outside a git checkout."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", folder], cwd=REPO, capture_output=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        pytest.skip("git is not available")
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    files = [REPO / name for name in out.stdout.decode().split("\0") if name]
    if not files:
        pytest.skip(f"git tracks nothing under {folder}/ here")
    return files


def test_tracked_results_are_under_20_mb_with_no_file_over_5_mb():
    """`git ls-files results` adds up to under 20 MB, and no tracked file under results/ exceeds 5 MB."""
    files = [f for f in _tracked("results") if f.is_file()]
    sizes = {f.relative_to(REPO).as_posix(): f.stat().st_size for f in files}
    assert sum(sizes.values()) < MAX_RESULTS_BYTES, f"results/ tracks {sum(sizes.values()) / 1e6:.1f} MB"
    big = {name: size for name, size in sizes.items() if size > MAX_FILE_BYTES}
    assert not big, f"tracked results files over 5 MB: {big}"


def test_results_hold_one_resumable_checkpoint_no_policy_copy_and_no_code():
    """results/ tracks exactly one training checkpoint (the resumable run's latest), no full policy copy beside
    the package's deployable file, no evaluation parts/ and no code."""
    names = [f.relative_to(REPO).as_posix() for f in _tracked("results")]
    checkpoints = [n for n in names if n.startswith("results/policy/run/checkpoints/")]
    assert len(checkpoints) == 1 and checkpoints[0].endswith(".pt")
    assert "results/policy/policy.pt" not in names
    assert not [n for n in names if "/parts/" in n]
    assert not [n for n in names if n.endswith((".py", ".sh", ".ipynb"))]
    tracked = set(names)
    for name in ("config.json", "resumes.jsonl"):  # what `train --resume results/policy/run` reads, with the log
        assert f"results/policy/run/{name}" in tracked
    assert {"results/policy/run/log.csv", "results/policy/run/log.csv.gz"} & tracked  # plain or packed


def test_kept_virtual_robot_series_are_complete_for_the_figures():
    """Each virtual-robot series keeps its whole trials.csv (16 conditions x 3 trials) and one full example trial
    folder, the one its first row names."""
    from legrepurpose.hardware.experiment import read_trials

    root = REPO / "results" / "hardware" / "virtual"
    if not root.is_dir():
        pytest.skip("no virtual-robot results in this checkout")
    for design in (2, 8, 11):
        series = root / f"design_{design}"
        rows = read_trials(series / "trials.csv")
        assert len(rows) == 48 and {r["virtual"] for r in rows} == {"True"}
        kept = [q for q in series.glob("design*/*/trial*") if q.is_dir()]
        assert kept == [series / rows[0]["log_dir"]]
        assert sorted(f.name for f in kept[0].iterdir()) == ["commands.csv", "meta.json", "raw.bin", "telemetry.csv"]


def test_tables_read_plain_and_gzipped_csv_alike(tmp_path):
    """A table stored as NAME.csv.gz reads as NAME.csv would, whether named with or without .gz; a plain file
    is preferred when both exist."""
    text = "design,r_v\n0,1.5\n1,0.25\n"
    (tmp_path / "plain.csv").write_text(text)
    with gzip.open(tmp_path / "packed.csv.gz", "wt", newline="") as f:
        f.write(text)
    rows = read_table(tmp_path / "plain.csv")
    assert rows == [{"design": "0", "r_v": "1.5"}, {"design": "1", "r_v": "0.25"}]
    assert read_table(tmp_path / "packed.csv") == rows == read_table(tmp_path / "packed.csv.gz")
    assert table_path(tmp_path / "packed.csv").name == "packed.csv.gz"
    (tmp_path / "packed.csv").write_text("design,r_v\n")
    assert table_path(tmp_path / "packed.csv").name == "packed.csv"
    with open_table(tmp_path / "packed.csv.gz") as f:
        assert f.readline().strip() == "design,r_v"


def test_compressed_results_feed_their_readers():
    """The results tables are read where they are cited: results/maps/maps.csv is the package's shipped maps
    (same cells, same values) and, where the trials table is kept, it aggregates to them; the checkpoint
    evaluations give per-design r_v, and an earlier run's log.csv.gz draws a training curve's columns."""
    import numpy as np

    from legrepurpose.analysis.maps import load_maps, maps_from_trials
    from legrepurpose.analysis.report import per_design_rv
    from legrepurpose.resources import shipped_maps_path
    from legrepurpose.tables import table_exists

    folder = REPO / "results" / "maps"
    shipped = load_maps(shipped_maps_path())
    ref = np.lexsort((*shipped.cell.T[::-1], shipped.design))
    kept = [load_maps(folder / "maps.csv")]
    if table_exists(folder / "trials.csv"):
        kept.append(maps_from_trials(folder / "trials.csv"))
    for ours in kept:
        assert len(ours.design) == len(shipped.design) > 0
        order = np.lexsort((*ours.cell.T[::-1], ours.design))
        assert np.array_equal(ours.cell[order], shipped.cell[ref])
        np.testing.assert_allclose(ours.velocity_reward[order], shipped.velocity_reward[ref], atol=1e-5)
    rv = per_design_rv(REPO / "results" / "policy" / "checkpoint_evals" / "ckpt_4547_box_floor" / "trials.csv")
    assert len(rv) == 15 and np.mean([v[0] for v in rv.values()]) == pytest.approx(1.260, abs=5e-4)
    log = read_table(REPO / "results" / "training_runs" / "laptop_entropy0.001_75min" / "log.csv")
    assert len(log) > 1000 and "update" in log[0]


def test_the_package_maps_are_the_package_policys_maps_over_all_its_unlocked_cells():
    """The shipped maps belong to the shipped policy: results/maps/meta.json names the package's policy.pt by
    its sha256 and training update, and the package's maps.csv holds exactly that policy's unlocked cells, one
    row each. A policy shipped without remaking its maps fails here."""
    import json

    import torch

    from legrepurpose.analysis.maps import load_maps
    from legrepurpose.resources import shipped_maps_path, shipped_policy_path
    from legrepurpose.rl.policy_file import unlocked_cells
    from legrepurpose.runinfo import file_sha256

    policy_path = shipped_policy_path()
    if not policy_path.is_file():
        pytest.skip("no shipped policy in this install")
    meta = json.loads((REPO / "results" / "maps" / "meta.json").read_text())
    state = torch.load(policy_path, map_location="cpu", weights_only=False)
    assert meta["policy_sha256"] == file_sha256(policy_path), "results/maps were made with another policy"
    assert meta["trained_updates"] == state["update"]
    maps = load_maps(shipped_maps_path())
    for design, cells in enumerate(unlocked_cells(state, len(state["design_names"]), policy_path)):
        ours = maps.cell[maps.design == design]
        assert len(ours) == len(cells), f"design {design}: {len(ours)} map rows for {len(cells)} unlocked cells"
        assert {tuple(c) for c in ours.tolist()} == {tuple(c) for c in cells.tolist()}, f"design {design}"
