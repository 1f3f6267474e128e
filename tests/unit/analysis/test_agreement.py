"""Agreement of a map with the paper's (legrepurpose.analysis.agreement): exact on the paper itself, and each
number moving as a known perturbation says it must."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from legrepurpose.analysis.agreement import COVERAGE_TARGET, agreement, write_agreement
from legrepurpose.analysis.maps import PAPER_MAPS_NAME, load_paper_maps, paper_maps_path


@pytest.fixture(scope="module")
def paper():
    return load_paper_maps()


def test_the_paper_agrees_with_itself(paper):
    """Paper vs paper: full coverage for every design, all correlations 1, no r_v difference, targets met, and the
    Table II columns over the common cells equal to the published ones (to their rounding)."""
    a = agreement(paper, paper)
    assert a["common_cells"] == len(paper) and a["designs_meeting_coverage"] == 15
    assert all(r["share_of_paper"] == 1.0 for r in a["coverage"])
    for key in ("spearman_design_total_velocity_reward", "spearman_design_median_cot", "cell_pearson_velocity_reward",
                "cell_spearman_velocity_reward"):
        assert a[key] == pytest.approx(1.0)
    assert all(t["met"] for t in a["targets"].values())
    assert all(r["mean_velocity_reward_difference"] == 0 for r in a["by_force_region"] if r["common_cells"])
    for r in a["table2"]:
        assert r["ours_total_velocity_reward"] == pytest.approx(r["table2_total_velocity_reward"], abs=0.5)
        assert r["ours_average_cot"] == pytest.approx(r["table2_average_cot"], abs=0.005)
    assert a["section3_ours"] == a["section3_paper"]


def perturbed(paper, design_up: int, delta: float, design_cut: int, keep: float):
    """The paper's maps with design_up's r_v raised by delta and design_cut keeping the first `keep` share of its
    cells."""
    rv = paper.velocity_reward + np.where(paper.design == design_up, delta, 0.0)
    m = replace(paper, velocity_reward=rv, source="ours", meta={"path": "perturbed"})
    cut = np.flatnonzero(paper.design == design_cut)
    drop = cut[int(round(keep * len(cut))):]
    mask = np.ones(len(paper), bool)
    mask[drop] = False
    return m.subset(mask), len(cut) - len(drop), len(cut)


def test_a_perturbed_copy_shows_its_known_changes(paper):
    """Design 5 raised by 0.3 everywhere, design 3 cut to 70 % of its cells: design 3's coverage share is 70 % (below
    the target, alone), design 5 differs most (mean |difference| 0.3), the force regions' differences add up to
    0.3 x design 5's cells, and per-cell r_v still correlates strongly but not perfectly."""
    ours, kept, total = perturbed(paper, 5, 0.3, 3, 0.7)
    a = agreement(ours, paper)
    cov = {r["design"]: r for r in a["coverage"]}
    assert cov[3]["share_of_paper"] == pytest.approx(kept / total) and not cov[3]["meets"]
    assert a["designs_meeting_coverage"] == 14 and kept / total < COVERAGE_TARGET
    assert a["designs_differing_most"][0] == 5
    per = {r["design"]: r for r in a["per_design"]}
    assert per[5]["mean_abs_velocity_reward_difference"] == pytest.approx(0.3)
    assert per[0]["mean_abs_velocity_reward_difference"] == pytest.approx(0.0)
    total_shift = sum(r["mean_velocity_reward_difference"] * r["common_cells"] for r in a["by_force_region"]
                      if r["common_cells"])
    assert total_shift == pytest.approx(0.3 * (paper.design == 5).sum())
    assert 0.6 < a["cell_pearson_velocity_reward"] < 1.0
    assert a["spearman_design_median_cot"] == pytest.approx(1.0)  # COT untouched


def test_write_agreement_writes_markdown_and_strict_json(paper, tmp_path):
    """agreement.md states each target met or not; agreement.json is strict JSON (NaN as null)."""
    ours, _, _ = perturbed(paper, 5, 0.3, 3, 0.7)
    md, js = write_agreement(ours, paper, tmp_path)
    text = md.read_text()
    assert "Targets" in text and text.count("target >=") == 3 and "Table II" in text
    data = json.loads(js.read_text())
    assert data["designs_differing_most"][0] == 5 and data["by_force_region"][-1]["abs_fx_N"] == 3.5


def test_analyze_against_paper_writes_agreement_next_to_the_maps(paper, tmp_path, capsys):
    """`legrepurpose analyze --maps DIR --against paper` writes DIR/agreement.md and DIR/agreement.json."""
    from legrepurpose.analysis.maps import save_maps
    from legrepurpose.cli import main

    save_maps(paper.subset(paper.design < 3), tmp_path / "maps.csv")
    assert main(["analyze", "--maps", str(tmp_path), "--against", "paper"]) == 0
    assert (tmp_path / "agreement.md").exists() and (tmp_path / "agreement.json").exists()
    assert "agreement.md" in capsys.readouterr().out


def test_the_paper_maps_name_themselves_in_the_report(paper, tmp_path):
    """The package's copy of the paper's maps names itself by its package path (meta["path"], the same on every
    machine) and the report's header line prints that name, as results/maps/agreement.md does; a copy loaded from a
    given path is named by that path."""
    assert paper.meta["path"] == PAPER_MAPS_NAME == "legrepurpose/data/reference/paper_maps.csv (package data)"
    ours, _, _ = perturbed(paper, 5, 0.3, 3, 0.7)
    md, _ = write_agreement(ours, paper, tmp_path / "default")
    header = md.read_text().splitlines()[2]
    assert header.startswith(f"Ours: `perturbed` ({len(ours)} cells); the paper's: `{PAPER_MAPS_NAME}` "
                             f"({len(paper)} cells); ")
    assert str(paper_maps_path()) not in md.read_text()
    copy = tmp_path / "paper_copy.csv"
    copy.write_bytes(paper_maps_path().read_bytes())
    a = agreement(ours, load_paper_maps(copy))
    assert a["paper"] == str(copy) and a["paper_cells"] == len(paper)
