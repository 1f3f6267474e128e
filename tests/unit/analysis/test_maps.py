"""Performance-map loading, aggregation and the paper's Section III-A analyses."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from scipy import stats

from legrepurpose.analysis.map_analysis import (
    design_totals,
    friction_cone_ratio,
    heading_summary,
    leg_pair_matrices,
    rank_agreement,
    symmetric_parent_prediction,
)
from legrepurpose.analysis.maps import (
    TORQUE_COLUMNS,
    PerformanceMap,
    load_maps,
    load_paper_maps,
    maps_from_trials,
    median_interval,
    paper_maps_path,
    save_maps,
)
from legrepurpose.analysis.reliability import TrialValues, format_reliability, spearman_brown, split_half_reliability
from legrepurpose.resources import reference_path

TRIAL_COLUMNS = ["design", "ix", "iz", "ifx", "ifz", "px", "pz", "fx", "fz", "vx_cmd", "wz_cmd", "r_v", "cot",
                 *TORQUE_COLUMNS]


def make_map(entries, source="ours") -> PerformanceMap:
    """A map from (design, ix, iz, ifx, ifz, r_v, cot) tuples; torques 0.1 N m, stats unknown."""
    e = np.array(entries, dtype=float).reshape(-1, 7)
    n = len(e)
    return PerformanceMap(e[:, 0].astype(int), e[:, 1:5].astype(int), e[:, 5], e[:, 6], np.full((n, 8), 0.1),
                          np.zeros(n, int), np.zeros(n, int), np.full(n, np.nan), np.full(n, np.nan), source)


def write_trials(path, rows) -> None:
    """rows: (design, ix, iz, ifx, ifz, r_v, cot-or-'', torque) tuples, written as trials.csv."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRIAL_COLUMNS)
        for d, ix, iz, ifx, ifz, rv, cot, tau in rows:
            fx = ifx - 3.5
            w.writerow([d, ix, iz, ifx, ifz, 0.1 * (ix - 1), 0.05 * (iz - 1), fx, ifz - 3.5,
                        -0.2 if fx > 0 else 0.2, 0.0, rv, cot, *[tau] * 8])


@pytest.fixture(scope="module")
def paper():
    return load_paper_maps()


def test_paper_totals_reproduce_table2(paper):
    """Summing r_v and averaging COT per design of paper_maps.csv gives Table II: 374.9/1.29, 348.3/1.13, 282.7/1.79."""
    totals = {r["design"]: r for r in design_totals(paper)}
    for d, vel, cot in [(2, 374.9, 1.29), (8, 348.3, 1.13), (11, 282.7, 1.79)]:
        assert totals[d]["total_velocity_reward"] == pytest.approx(vel, abs=0.05)
        assert totals[d]["average_cot"] == pytest.approx(cot, abs=0.005)
    with open(reference_path("paper_table2.csv")) as f:
        for row in csv.DictReader(f):
            t = totals[int(row["design"])]
            assert round(t["total_velocity_reward"]) == float(row["sim_total_velocity_reward"])
            assert round(t["average_cot"], 2) == float(row["sim_average_cot"])
            assert (t["rear"], t["front"]) == (row["rear_leg"], row["front_leg"])


def test_paper_heading_differences(paper):
    """Heading differences on the paper's maps: design 11 largest with 17 % velocity / 33 % COT; 6 % vs 4 % means."""
    totals = design_totals(paper)
    s = heading_summary(totals)
    assert s["largest_velocity_heading_difference"][0] == 11
    assert round(100 * s["largest_velocity_heading_difference"][1]) in (17, 18)  # 17.47 %
    assert round(100 * totals[11]["cot_heading_difference"]) == 33
    assert round(100 * s["asymmetric_mean_velocity_heading_difference"]) == 6
    assert round(100 * s["symmetric_mean_velocity_heading_difference"]) == 4
    for t in totals:
        assert t["forward_total_velocity_reward"] + t["backward_total_velocity_reward"] == pytest.approx(
            t["total_velocity_reward"])


def test_trials_aggregation_hand_computed(tmp_path):
    """Cell means, std, t-based 95 % CI, COT averaged only over trials where it was counted, names as designs."""
    p = tmp_path / "trials.csv"
    write_trials(p, [(0, 1, 1, 3, 3, 1.0, "2.0", 0.1), ("d_vx__d_vx", 1, 1, 3, 3, 1.2, "", 0.2),
                     (0, 1, 1, 3, 3, 1.4, "4.0", 0.3), (2, 0, 2, 5, 1, 0.8, "", 0.5)])
    m = maps_from_trials(p)
    assert len(m) == 2 and m.source == "ours"
    i = m.row_of(0, 1, 1, 3, 3)
    assert m.velocity_reward[i] == pytest.approx(1.2)
    assert m.velocity_reward_std[i] == pytest.approx(0.2)
    assert m.velocity_reward_ci95[i] == pytest.approx(stats.t.ppf(0.975, 2) * 0.2 / math.sqrt(3))
    assert m.cot[i] == pytest.approx(3.0) and m.n_cot_trials[i] == 2 and m.n_trials[i] == 3
    assert np.allclose(m.mean_abs_torque_nm[i], 0.2)
    j = m.row_of(2, 0, 2, 5, 1)
    assert math.isnan(m.cot[j]) and math.isnan(m.velocity_reward_ci95[j]) and m.n_trials[j] == 1
    assert (m.px_m[j], m.pz_m[j], m.fx_n[j], m.fz_n[j]) == (-0.1, 0.05, 1.5, -2.5)
    assert not m.forward[j] and m.forward[i]


def test_save_load_round_trip(tmp_path, paper):
    """save_maps writes the paper's columns first; load_maps reads back the same values."""
    sub = paper.subset(paper.design == 2)
    path = save_maps(sub, tmp_path / "maps.csv")
    with open(path) as f:
        header = next(csv.reader(f))
    with open(paper_maps_path()) as f:
        paper_header = next(csv.reader(f))
    assert header[: len(paper_header)] == paper_header
    back = load_maps(path)
    assert np.array_equal(back.cell, sub.cell)
    assert np.allclose(back.velocity_reward, sub.velocity_reward, atol=1e-6)
    assert np.allclose(back.cot, sub.cot, atol=1e-6, equal_nan=True)


def test_friction_cone_ratio_paper_range(paper):
    """On the paper's maps every middle-column ratio lies in 0.3..0.7 and spans the reported 3/7 to 4/7."""
    r = np.array([friction_cone_ratio(paper, d) for d in paper.designs])
    assert np.all((r > 0.3) & (r < 0.7))
    assert r.min() == pytest.approx(3 / 7) and r.max() == pytest.approx(4 / 7)


def test_friction_cone_ratio_synthetic_triangle():
    """Triangles with apex at fz top edge +3 N and base at -4 N: full base 4/7, narrower base 3/7, empty cell NaN."""
    entries = []
    for iz, base_half in ((1, 4), (2, 3)):
        for ifz in range(7):  # ifz 0 (base) .. 6 (apex)
            half = max(1, base_half - ifz // 2)
            entries += [(0, 1, iz, ifx, ifz, 1.0, 1.0) for ifx in range(4 - half, 4 + half)]
    r = friction_cone_ratio(make_map(entries), 0)
    assert math.isnan(r[0])
    assert r[1] == pytest.approx(4 / 7) and r[2] == pytest.approx(3 / 7)


def test_symmetric_parent_prediction_arithmetic():
    """Design 2 (front d_vx, rear d_l) predicted as the mean of designs 0 and 12: absolute and relative errors."""
    m = make_map([(0, 1, 1, 3, 3, 1.0, 1.0), (0, 1, 1, 4, 3, 1.0, 3.0), (12, 1, 1, 3, 3, 1.0, 4.0),
                  (2, 1, 1, 3, 3, 1.2, 2.5)])
    (row,) = symmetric_parent_prediction(m)
    assert row["design"] == 2 and row["parents"] == (0, 12)
    assert row["total_velocity_reward_predicted"] == pytest.approx(1.5)
    assert row["total_velocity_reward_error"] == pytest.approx(0.3)
    assert row["total_velocity_reward_relative_error"] == pytest.approx(0.25)
    assert row["average_cot_predicted"] == pytest.approx(3.0)
    assert row["average_cot_relative_error"] == pytest.approx(0.2)


def test_leg_pair_matrix_placement(paper):
    """Forward totals sit below the diagonal at [rear, front], backward above; excluded pairs are NaN."""
    m = make_map([(2, 1, 1, 3, 3, 5.0, 1.0), (2, 1, 1, 4, 3, 3.0, 2.0), (0, 1, 1, 3, 3, 1.0, 1.0),
                  (0, 1, 1, 4, 3, 2.0, 3.0)])
    mats = leg_pair_matrices(m)
    v, c = mats["total_velocity_reward"], mats["average_cot"]
    vx, dl = mats["legs"].index("d_vx"), mats["legs"].index("d_l")
    assert (v[dl, vx], c[dl, vx]) == (5.0, 1.0) and dl > vx  # design 2 forward: [rear d_l, front d_vx]
    assert (v[vx, dl], c[vx, dl]) == (3.0, 2.0)
    assert v[vx, vx] == 1.5 and c[vx, vx] == 2.0  # symmetric: mean of the headings
    assert np.isfinite(v).sum() == 3
    pv = leg_pair_matrices(paper)["total_velocity_reward"]
    assert np.isfinite(pv).sum() == 2 * 15 - 6  # 15 designs, 6 of them on the diagonal
    wz = mats["legs"].index("d_wz")
    assert np.isnan(pv[wz, vx]) and np.isnan(pv[vx, wz])  # d_vx with d_wz: lengths too different, excluded
    assert mats["excluded"][wz, vx] and not mats["excluded"][dl, vx] and mats["excluded"].sum() == 36 - 24
    for d in design_totals(paper):  # every forward total of the study's designs lies below the diagonal
        r, f = mats["legs"].index(d["rear"]), mats["legs"].index(d["front"])
        if r != f:
            assert r > f and pv[r, f] == d["forward_total_velocity_reward"]
            assert pv[f, r] == d["backward_total_velocity_reward"]


def test_rank_agreement_paper_with_itself(paper):
    """The paper's maps agree perfectly with themselves: Spearman 1 for totals and cells, full overlap."""
    r = rank_agreement(paper, paper)
    assert r["n_designs"] == 15 and r["cell_overlap"] == 1.0
    for key in ("spearman_total_velocity_reward", "spearman_average_cot", "cell_spearman_velocity_reward",
                "cell_pearson_cot"):
        assert r[key] == pytest.approx(1.0)


def test_analyze_cli_prints_and_saves_the_paper_analyses(tmp_path, capsys):
    """`legrepurpose analyze --source paper --out DIR` prints the Section III-A analyses (Table II totals among
    them) and saves analysis.txt and the per-design totals table."""
    from legrepurpose.cli import main

    assert main(["analyze", "--source", "paper", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "374.9" in text and "Friction-cone ratio" in text
    assert (tmp_path / "analysis.txt").exists() and (tmp_path / "design_totals.csv").exists()


def write_flip_trials(path, rows) -> None:
    """rows: (design, ix, iz, ifx, ifz, r_v, cot-or-'', mean_vx, flipped) tuples, written with the newer columns."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["design", "ix", "iz", "ifx", "ifz", "r_v", "cot", "mean_vx", "flipped", *TORQUE_COLUMNS])
        for d, ix, iz, ifx, ifz, rv, cot, vx, flip in rows:
            w.writerow([d, ix, iz, ifx, ifz, rv, cot, vx, flip, *[0.1] * 8])


def test_flipped_trials_count_in_r_v_but_not_in_cot_or_speed(tmp_path):
    """A flipped trial's r_v enters the cell mean (a flip fails the task); its COT and speed do not."""
    p = tmp_path / "trials.csv"
    write_flip_trials(p, [(0, 1, 1, 3, 3, 1.6, "2.0", 0.2, 0), (0, 1, 1, 3, 3, 0.0, "50.0", 0.01, 1),
                          (0, 1, 1, 3, 3, 1.4, "4.0", 0.1, 0)])
    m = maps_from_trials(p)
    assert m.velocity_reward[0] == pytest.approx(1.0) and m.n_trials[0] == 3
    assert m.n_flipped[0] == 1 and m.n_cot_trials[0] == 2
    assert m.cot[0] == pytest.approx(3.0) and m.cot_median[0] == pytest.approx(3.0)
    assert m.mean_vx_m_per_s[0] == pytest.approx(0.15)


def test_median_interval_is_the_order_statistic_interval():
    """The 95 % interval of the median: none below 6 values (5 cover 94 %); [x1, x6] for 6 (coverage 1 - 2/64);
    [x10, x23] for 32 (binomial tail P(B <= 9) = 0.010 <= 0.025 < P(B <= 10) = 0.025)."""
    assert np.isnan(median_interval(np.arange(1, 6))[1])
    assert median_interval(np.arange(1, 7)) == (3.5, 1.0, 6.0)
    med, lo, hi = median_interval(np.arange(1, 33))
    assert (med, lo, hi) == (16.5, 10.0, 23.0)
    assert 2 * stats.binom.cdf(9, 32, 0.5) <= 0.05 < 2 * stats.binom.cdf(10, 32, 0.5)


def test_new_columns_round_trip_and_old_files_read_as_unknown(tmp_path):
    """save_maps writes the interval and flip columns and load_maps reads them back; a file of the older layout
    (without them) loads with those fields NaN."""
    p = tmp_path / "trials.csv"
    write_flip_trials(p, [(0, 1, 1, 3, 3, 1.0 + 0.1 * k, str(1.0 + k), 0.1, int(k == 0)) for k in range(8)])
    m = maps_from_trials(p)
    back = load_maps(save_maps(m, tmp_path / "maps.csv"))
    for name in ("cot_median", "cot_ci95_low", "cot_ci95_high", "n_flipped", "mean_vx_m_per_s",
                 "velocity_reward_ci95_low"):
        assert np.allclose(getattr(back, name), getattr(m, name), atol=1e-6, equal_nan=True), name
    assert back.cot_ci95_low[0] == pytest.approx(2.0) and back.cot_ci95_high[0] == pytest.approx(8.0)
    old = load_maps(save_maps(m, tmp_path / "old.csv", extra=False))
    assert np.isnan(old.cot_median).all() and np.isnan(old.n_flipped).all()


def test_split_half_reliability_is_one_for_noiseless_cells_and_near_zero_for_pure_noise():
    """Cells whose trials all equal the cell's value repeat exactly (reliability 1), and so does the designs'
    median-COT order over ten designs; cells whose trials are noise around one shared value have split-half
    reliability near 0 (|mean| < 0.1 over 200 cells)."""
    rng = np.random.default_rng(0)
    cell = np.repeat(np.arange(200), 8)
    keys = np.array([[0, 1, 1, c // 8, c % 8] for c in range(200)]) % np.array([15, 3, 3, 8, 8])
    value = rng.uniform(0.5, 2.0, 200)[cell]
    exact = TrialValues(cell, keys, value, value + 1.0)
    r = split_half_reliability(exact, np.random.default_rng(1), n_splits=5)
    assert r["cell_velocity_reward"] == pytest.approx(1.0) and r["cell_cot_median"] == pytest.approx(1.0)
    noise = TrialValues(cell, keys, rng.normal(1.0, 0.3, len(cell)), rng.normal(2.0, 0.3, len(cell)))
    r = split_half_reliability(noise, np.random.default_rng(1), n_splits=20)
    assert abs(r["cell_velocity_reward"]) < 0.1 and r["n_cells"] == 200
    spread = keys.copy()
    spread[:, 0] = np.arange(200) % 10  # ten designs of 20 cells, each design's COT apart from the next
    r = split_half_reliability(TrialValues(cell, spread, value, spread[cell, 0] + value / 10), np.random.default_rng(1),
                               n_splits=5)
    assert r["design_median_cot"] == pytest.approx(1.0)
    assert "design median COT (Spearman): 1.000" in format_reliability(r)


def test_split_half_reliability_matches_spearman_brown_of_the_known_signal_share():
    """Cell value = signal (var s2) + trial noise (var e2): the reliability of a mean of n trials is
    s2 / (s2 + e2 / n); with s2 = e2 and n = 8 that is 8/9."""
    rng = np.random.default_rng(3)
    cell = np.repeat(np.arange(2000), 8)
    keys = np.stack([np.zeros(2000, int), *np.unravel_index(np.arange(2000) % 576, (3, 3, 8, 8))], 1)
    rv = rng.normal(0, 1, 2000)[cell] + rng.normal(0, 1, len(cell))
    r = split_half_reliability(TrialValues(cell, keys, rv, np.full(len(cell), np.nan)), np.random.default_rng(4), 10)
    assert r["cell_velocity_reward"] == pytest.approx(8 / 9, abs=0.02)
    assert spearman_brown(0.5) == pytest.approx(2 / 3)


def test_cells_per_design_counts_each_design_and_sums_to_the_map(paper):
    """cells_per_design: the paper's 15 counts sum to its 4121 cells, match a row count per design, and a design
    absent from a map counts 0."""
    counts = paper.cells_per_design(15)
    assert counts.sum() == len(paper) == 4121
    assert [int(c) for c in counts] == [int((paper.design == d).sum()) for d in range(15)]
    one = paper.subset(paper.design == 3)
    assert list(one.cells_per_design(5)) == [0, 0, 0, int(counts[3]), 0]


def test_the_yaw_exact_r_v_is_a_cell_mean_and_unknown_without_its_column(tmp_path):
    """A cell's velocity_reward_yaw_exact is the mean of its trials' r_v_yaw_exact over all of them (a flipped trial
    included, as in r_v), survives save/load, and is NaN where the trials table has no such column."""
    p = tmp_path / "trials.csv"
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["design", "ix", "iz", "ifx", "ifz", "r_v", "cot", "flipped", *TORQUE_COLUMNS, "r_v_yaw_exact"])
        for rv, exact, flip in ((1.0, 1.5, 0), (0.0, 0.0, 1), (1.2, 1.2, 0)):
            w.writerow([0, 1, 1, 3, 3, rv, "", flip, *[0.1] * 8, exact])
    m = maps_from_trials(p)
    assert m.velocity_reward_yaw_exact[0] == pytest.approx(0.9) and m.velocity_reward[0] == pytest.approx(2.2 / 3)
    back = load_maps(save_maps(m, tmp_path / "maps.csv"))
    assert back.velocity_reward_yaw_exact[0] == pytest.approx(0.9)
    q = tmp_path / "old_trials.csv"
    write_flip_trials(q, [(0, 1, 1, 3, 3, 1.0, "", 0.1, 0)])
    assert np.isnan(maps_from_trials(q).velocity_reward_yaw_exact).all()
