"""Agreement of a map with the paper's (legrepurpose.analysis.agreement): exact on the paper itself, and each
number moving as a known perturbation says it must."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from legrepurpose.analysis.agreement import COVERAGE_TARGET, agreement, format_agreement, write_agreement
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
    for key in ("spearman_design_total_velocity_reward", "spearman_design_mean_velocity_reward",
                "spearman_design_median_cot", "cell_pearson_velocity_reward", "cell_spearman_velocity_reward"):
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


def test_the_mean_rank_is_free_of_the_cell_count_and_the_total_rank_is_not(paper):
    """Ours = the paper's r_v in reverse order of its designs' means, on the paper's cells: the designs' mean r_v
    then rank with Spearman -1 whatever their cell counts, while the totals, carried by the counts, still rank
    positively."""
    means = {d: paper.velocity_reward[paper.design == d].mean() for d in range(15)}
    order = sorted(means, key=means.get)
    swapped = {d: means[order[14 - k]] for k, d in enumerate(order)}  # highest mean -> lowest, and so on
    rv = np.array([swapped[int(d)] for d in paper.design])
    ours = replace(paper, velocity_reward=rv, source="ours", meta={"path": "reversed"})
    a = agreement(ours, paper)
    assert a["spearman_design_mean_velocity_reward"] == pytest.approx(-1.0)
    assert a["spearman_design_total_velocity_reward"] > 0
    assert "free of the count" in format_agreement(a)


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


# ---------------------------------------------------------------- training exposure

BIN_EPISODES = ((0, 39, 7), (40, 199, 120), (200, 999, 500), (1000, 100_000))
"""Episode counts cycled through the cells of each exposure bin (its edges among them)."""


def exposed(paper, sizes, shifts):
    """The paper's first sum(sizes) rows (design 0) as the paper's map, ours equal to it but for known r_v
    differences, and the training episodes: bin b takes the next sizes[b] rows, its episodes cycled from
    BIN_EPISODES[b] and its differences alternating +a, -c for shifts[b] = (a, c)."""
    rows = np.arange(len(paper)) < sum(sizes)
    ref = replace(paper.subset(rows), meta={"path": "paper rows"})
    assert set(ref.design.tolist()) == {0}
    episodes = np.zeros((15, 3, 3, 8, 8), dtype=np.int64)
    diff, start = np.zeros(len(ref)), 0
    for size, counts, (a, c) in zip(sizes, BIN_EPISODES, shifts, strict=True):
        k = np.arange(size)
        cells = ref.cell[start:start + size]
        episodes[(0, *cells.T)] = np.resize(counts, size)
        diff[start:start + size] = np.where(k % 2 == 0, a, -c)
        start += size
    ours = replace(ref, velocity_reward=ref.velocity_reward + diff, source="ours", meta={"path": "exposed"})
    return ours, ref, episodes


def test_exposure_bins_hold_their_cells_and_known_differences(paper):
    """Bins of 60, 70, 56 and 20 cells (episode edges 39/40, 199/200, 999/1000 included) whose differences
    alternate +a, -c: each bin counts its cells, its mean difference is (a - c) / 2 and its mean |difference|
    (a + c) / 2, our mean r_v is the paper's mean there plus the mean difference; a bin shifted by a constant keeps
    Pearson 1; the gap (0.4 in the least-trained bin, 0.15 in the most-trained bin of >= 50 cells) shrinks."""
    sizes, shifts = (60, 70, 56, 20), ((0.6, 0.2), (0.3, 0.1), (0.25, 0.05), (0.1, -0.1))
    ours, ref, episodes = exposed(paper, sizes, shifts)
    e = agreement(ours, ref, episodes)["by_exposure"]
    assert [b["episodes"] for b in e["bins"]] == ["< 40", "40-199", "200-999", ">= 1000"]
    start = 0
    for b, size, (a, c) in zip(e["bins"], sizes, shifts, strict=True):
        assert b["common_cells"] == size
        assert b["mean_velocity_reward_difference"] == pytest.approx((a - c) / 2)
        assert b["mean_abs_velocity_reward_difference"] == pytest.approx((abs(a) + abs(c)) / 2)
        paper_mean = ref.velocity_reward[start:start + size].mean()
        assert b["paper_mean_velocity_reward"] == pytest.approx(paper_mean)
        assert b["ours_mean_velocity_reward"] == pytest.approx(paper_mean + (a - c) / 2)
        start += size
    assert e["bins"][3]["cell_pearson_velocity_reward"] == pytest.approx(1.0)
    assert e["bins"][0]["cell_pearson_velocity_reward"] < 1.0
    assert e["verdict"] == "shrinks"


def test_the_exposure_verdict_reads_the_bins_of_at_least_50_cells(paper):
    """The verdict compares the least- and most-trained bins of >= 50 cells: a most-trained gap of 0.35 against
    0.4 does not shrink (the 20-cell bin's 0.0 gap is left out); with a single bin of >= 50 cells it is undecided;
    the markdown says which, and gives the two compared bins' signed mean differences (+0.2 and 0) beside it."""
    ours, ref, episodes = exposed(paper, (60, 70, 56, 20), ((0.6, 0.2), (0.3, 0.1), (0.35, 0.35), (0.0, 0.0)))
    a = agreement(ours, ref, episodes)
    assert a["by_exposure"]["verdict"] == "does not shrink"
    assert "The gap does not shrink with exposure" in format_agreement(a)
    assert ("signed mean difference is +0.200 in the least-trained of those bins (< 40 episodes) and +0.000 in the "
            "most-trained (200-999)") in format_agreement(a)
    ours, ref, episodes = exposed(paper, (60, 40, 30, 20), ((0.6, 0.2), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
    a = agreement(ours, ref, episodes)
    assert a["by_exposure"]["verdict"] == "undecided"
    assert "exposure cannot be read" in format_agreement(a) and "signed mean difference" not in format_agreement(a)


def test_the_exposure_spearman_follows_a_difference_that_grows_with_episodes(paper):
    """Differences that rise with each cell's (distinct) episodes give a Spearman of +1 with log10(1 + episodes);
    falling ones give -1."""
    ours, ref, episodes = exposed(paper, (60, 70, 56, 20), ((0.0, 0.0),) * 4)
    n = 7 * np.arange(len(ref))[::-1]
    episodes[(ref.design, *ref.cell.T)] = n
    for sign in (1.0, -1.0):
        rising = replace(ours, velocity_reward=ref.velocity_reward + sign * 1e-6 * n)
        e = agreement(rising, ref, episodes)["by_exposure"]
        assert e["spearman_log_episodes_velocity_reward_difference"] == pytest.approx(sign)


def test_without_episodes_the_report_is_unchanged(paper, tmp_path):
    """Without episodes there is no exposure key and no section; with them, agreement.md is the same text with the
    section inserted before Section III-A, and agreement.json gains only "by_exposure"."""
    ours, ref, episodes = exposed(paper, (60, 70, 56, 20), ((0.6, 0.2), (0.3, 0.1), (0.25, 0.05), (0.1, -0.1)))
    md, js = write_agreement(ours, ref, tmp_path / "plain")
    md_e, js_e = write_agreement(ours, ref, tmp_path / "exposure", episodes)
    plain, with_exposure = md.read_text(), md_e.read_text()
    assert "By training exposure" not in plain and "by_exposure" not in agreement(ours, ref)
    start = with_exposure.index("\n## By training exposure")
    end = with_exposure.index("\n## Section III-A")
    assert with_exposure[:start] + with_exposure[end:] == plain
    data, data_e = json.loads(js.read_text()), json.loads(js_e.read_text())
    assert data == {k: v for k, v in data_e.items() if k != "by_exposure"}


@pytest.mark.parametrize("episodes, words", [(np.zeros((15, 3, 3, 8), int), "shape"),
                                             (np.zeros((15, 3, 3, 8, 8)), "integer"),
                                             (-np.ones((15, 3, 3, 8, 8), int), ">= 0")])
def test_bad_episodes_are_refused_naming_them(paper, episodes, words):
    """Episodes of another shape, not integers, or negative: ValueError naming 'episodes'."""
    with pytest.raises(ValueError, match=f"'episodes'.*{words}"):
        agreement(paper, paper, episodes)


def _run_with_checkpoint(run_dir, update: int, count: np.ndarray):
    """A run folder whose only checkpoint is a hand-made dict with the given update and curriculum count."""
    import torch

    (run_dir / "checkpoints").mkdir(parents=True)
    torch.save({"update": update, "curriculum": {"count": count}}, run_dir / "checkpoints" / f"ckpt_{update:07d}.pt")
    return run_dir


def test_analyze_against_paper_with_run_adds_the_exposure_of_its_checkpoint(paper, tmp_path, capsys):
    """`analyze --maps DIR --against paper --run RUN_DIR` where the checkpoint's update is the maps'
    trained_updates: agreement.md has the exposure section and agreement.json bins every common cell by the
    checkpoint's counts (all 250 episodes here: one bin)."""
    from legrepurpose.analysis.maps import save_maps
    from legrepurpose.cli import main

    maps_dir = tmp_path / "maps"
    save_maps(paper.subset(paper.design < 3), maps_dir / "maps.csv")
    (maps_dir / "meta.json").write_text(json.dumps({"trained_updates": 12}))
    run = _run_with_checkpoint(tmp_path / "run", 12, np.full((15, 3, 3, 8, 8), 250, dtype=np.int64))
    assert main(["analyze", "--maps", str(maps_dir), "--against", "paper", "--run", str(run)]) == 0
    assert "## By training exposure" in (maps_dir / "agreement.md").read_text()
    bins = json.loads((maps_dir / "agreement.json").read_text())["by_exposure"]["bins"]
    assert [b["common_cells"] for b in bins] == [0, 0, int((paper.design < 3).sum()), 0]
    capsys.readouterr()


@pytest.mark.parametrize("gate, regated, words", [
    ("measured", None, "where the measured |mean vx| > 0.1 m/s"),
    ("command", None, "where the commanded |vx| > 0.1 m/s"),
    ("measured", "command", "re-counted from a sweep run with 'command'"),
    (None, None, "not recorded"),
])
def test_the_report_says_which_trials_our_cot_counts(paper, tmp_path, gate, regated, words):
    """agreement.md states our COT's counting rule, read from the sweep's meta.json beside maps.csv (and that it
    was re-counted, where it was); without a meta.json it says the rule is not recorded."""
    from legrepurpose.analysis.maps import load_maps_dir, save_maps

    save_maps(paper.subset(paper.design < 3), tmp_path / "maps.csv")
    if gate is not None:
        meta = {"config": {"cot_gate": gate}, **({"cot_regated_from": regated} if regated else {})}
        (tmp_path / "meta.json").write_text(json.dumps(meta))
    md, _ = write_agreement(load_maps_dir(tmp_path), paper, tmp_path)
    assert words in md.read_text()


def test_leg_effect_test_finds_leg_effects_where_they_are_and_none_in_a_common_offset():
    """leg_effect_test: per-design gaps built as an offset plus one effect per leg (counted per pair) are predicted
    exactly from the other designs (leave-one-out RMSE ~ 0 < the common offset's), verdict 'legs'; a common offset
    plus noise is not predicted better by leg effects, verdict 'common to all designs'; the per-leg means average
    the designs that carry each leg."""
    from legrepurpose.analysis.agreement import leg_effect_test
    from legrepurpose.robot.design import DESIGNS

    effect = {"d_vx": 0.0, "d_wz": -0.1, "d_COT": 0.05, "d_h": -0.2, "d_l": 0.1, "d_k": -0.05}
    designs = list(range(len(DESIGNS)))
    built = [-0.1 + effect[DESIGNS[k].front.name] + effect[DESIGNS[k].rear.name] for k in designs]
    g = leg_effect_test(built, designs)
    assert g["loo_rmse_legs"] < 1e-9 < g["loo_rmse_common"] and g["verdict"] == "legs"
    assert g["mean_difference"] == pytest.approx(np.mean(built))
    d_k = [b for k, b in zip(designs, built, strict=True) if DESIGNS[k].rear.name == "d_k"]
    assert {r["leg"]: r["rear_mean_difference"] for r in g["per_leg"]}["d_k"] == pytest.approx(np.mean(d_k))
    noise = np.random.default_rng(0).normal(0.0, 0.02, len(designs))
    g = leg_effect_test(-0.12 + noise, designs)
    assert g["verdict"] == "common to all designs"
    assert g["loo_rmse_common"] == pytest.approx(np.std(noise, ddof=1) * np.sqrt(15 / 14), rel=1e-9)


def test_the_turning_split_finds_a_leg_gap_that_is_all_yaw_and_says_so(paper):
    """Ours = the paper's r_v lowered by a common 0.1 (plus small per-design noise) and by 0.1 per d_wz leg, the
    d_wz part all yaw cost (the yaw-exact r_v only the common 0.1 below the paper's): the split recovers the mean
    yaw cost and the share kept, the designs' spread mostly gone with exact yaw, a yaw cost that follows the
    designs' gaps and the legs (the report giving both leg models' RMS, its verdict's evidence), and with exact yaw
    no leg effect left; the paper's own maps (no yaw-exact r_v) get no such section."""
    from legrepurpose.robot.design import DESIGNS

    noise = np.random.default_rng(0).normal(0.0, 0.005, len(DESIGNS))
    yaw = np.array([0.1 * ((x.front.name == "d_wz") + (x.rear.name == "d_wz")) for x in DESIGNS])
    exact = paper.velocity_reward - 0.1 + noise[paper.design]
    ours = replace(paper, velocity_reward=exact - yaw[paper.design], velocity_reward_yaw_exact=exact,
                   source="ours", meta={"path": "turning"})
    a = agreement(ours, paper)
    g = a["by_turning"]
    assert g["yaw_cost"] == pytest.approx(yaw[paper.design].mean())
    assert g["yaw_kept_share"] == pytest.approx(ours.velocity_reward.mean() / exact.mean())
    assert g["std_design_gap_yaw_exact"] == pytest.approx(np.std(noise, ddof=1), rel=1e-6)
    assert g["std_design_gap"] > 5 * g["std_design_gap_yaw_exact"]
    assert g["pearson_design_yaw_cost_with_gap"] > 0.95
    assert g["by_legs_yaw_cost"]["verdict"] == "legs"
    assert a["by_legs"]["verdict"] == "legs" and g["by_legs_yaw_exact"]["verdict"] == "common to all designs"
    text = format_agreement(a)
    assert "Is the gap in turning?" in text and "the part of the gap that follows the legs is in turning" in text
    cost = g["by_legs_yaw_cost"]
    assert (f"RMS {cost['loo_rmse_legs']:.3f} per leg, {cost['loo_rmse_legs_by_position']:.3f} by position, "
            f"against {cost['loo_rmse_common']:.3f}") in text  # the verdict's evidence: both leg models
    assert "by_turning" not in agreement(paper, paper)
    assert "Is the gap in turning?" not in format_agreement(agreement(paper, paper))


def test_a_leg_gap_in_speed_tracking_is_read_as_not_turning(paper):
    """The same d_wz gap put in the speed error instead (yaw cost 0.2 on every design): with exact yaw the leg
    effect survives, the yaw cost follows no leg, and the report says the leg part of the gap is not in
    turning."""
    from legrepurpose.robot.design import DESIGNS

    noise = np.random.default_rng(1).normal(0.0, 0.005, len(DESIGNS))
    legs = np.array([0.1 * ((x.front.name == "d_wz") + (x.rear.name == "d_wz")) for x in DESIGNS])
    exact = paper.velocity_reward - legs[paper.design] + 0.1
    ours = replace(paper, velocity_reward=exact - 0.2 - noise[paper.design], velocity_reward_yaw_exact=exact,
                   source="ours", meta={"path": "speed"})
    a = agreement(ours, paper)
    g = a["by_turning"]
    assert g["by_legs_yaw_exact"]["verdict"] == "legs" and g["by_legs_yaw_cost"]["verdict"] == "common to all designs"
    assert "the part of the gap that follows the legs is not in turning" in format_agreement(a)


# ---------------------------------------------------------------- targets on half-maps


def _trial_rows(pmap, n_trials: int, noise: float, seed: int) -> list[dict]:
    """Trial rows of every cell of `pmap`: its r_v and COT, plus N(0, noise) on r_v, n_trials each."""
    from legrepurpose.analysis.maps import TORQUE_COLUMNS

    rng = np.random.default_rng(seed)
    rows = []
    for k in range(len(pmap)):
        for _ in range(n_trials):
            rows.append({"design": str(int(pmap.design[k])), **{c: str(int(v)) for c, v in
                         zip(("ix", "iz", "ifx", "ifz"), pmap.cell[k], strict=True)},
                         "r_v": repr(float(pmap.velocity_reward[k] + rng.normal(0.0, noise))),
                         "cot": repr(float(pmap.cot[k])), "flipped": "0", **{c: "0" for c in TORQUE_COLUMNS}})
    return rows


def test_half_maps_of_noiseless_trials_agree_as_the_full_map(paper):
    """Trials that all equal the paper's cell values: every half-map is the paper's map, so every target is
    exactly 1 on every half (min = mean = max); with trial noise on r_v the cells' Pearson falls below 1 and
    spreads over the halves while the COT rank (COT without noise) stays 1; and a split count outside its range
    is refused naming it."""
    from legrepurpose.analysis.reliability import agreement_on_halves, format_agreement_on_halves

    h = agreement_on_halves(_trial_rows(paper, 2, 0.0, 0), paper, np.random.default_rng(0), n_splits=2)
    assert h["n_half_maps"] == 4
    for v in h["targets"].values():
        assert v["min"] == pytest.approx(1.0) and v["max"] == pytest.approx(1.0)
    noisy = agreement_on_halves(_trial_rows(paper, 4, 0.3, 1), paper, np.random.default_rng(0), n_splits=2)
    cell = noisy["targets"]["cell_pearson_velocity_reward"]
    assert cell["max"] < 0.99 and cell["min"] < cell["max"]
    assert noisy["targets"]["spearman_design_median_cot"]["min"] == pytest.approx(1.0)
    assert "4 half-maps" in format_agreement_on_halves(noisy)
    with pytest.raises(ValueError, match="n_splits = 0 is outside the allowed range"):
        agreement_on_halves(_trial_rows(paper, 2, 0.0, 0), paper, np.random.default_rng(0), n_splits=0)
