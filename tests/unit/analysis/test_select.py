"""Task-to-cell mapping and design ranking of legrepurpose.analysis.select."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from legrepurpose.analysis.maps import PerformanceMap, load_paper_maps
from legrepurpose.analysis.select import format_selection, rank_designs, select_cli, task_cells


def make_map(entries) -> PerformanceMap:
    """A map from (design, ix, iz, ifx, ifz, r_v, cot) tuples."""
    e = np.array(entries, dtype=float).reshape(-1, 7)
    n = len(e)
    return PerformanceMap(e[:, 0].astype(int), e[:, 1:5].astype(int), e[:, 5], e[:, 6], np.zeros((n, 8)),
                          np.full(n, 20), np.full(n, 20), np.full(n, 0.1), np.full(n, 0.05), "ours")


def test_pull_cells():
    """Pull 2.5 N forward at the centre: fx = -2.5 N (ifx 1), fz = 0 on the edge (ifz 3 and 4), ix = iz = 1."""
    q = task_cells("pull", 2.5, 0.2)
    assert (q.fx_n, q.fz_n, q.px_m) == (-2.5, 0.0, 0.0)
    assert q.cells == ((1, 1, 1, 3), (1, 1, 1, 4))
    assert task_cells("pull", 2.5, 0.2, point="rear").cells[0][0] == 0  # string at the rear: px = -0.1 m
    # on an fx edge (2 N between the -2.5 and -1.5 N cells) with a 2 N payload (fz -2: between ifz 1 and 2)
    assert set(task_cells("pull", 2.0, 0.2, payload_n=2.0).cells) == {(1, 1, 1, 1), (1, 1, 1, 2), (1, 1, 2, 1),
                                                                      (1, 1, 2, 2)}


def test_push_and_carry_cells():
    """Push 1.5 N: front cell ix = 2, the load pushes back, fx = -1.5 (ifx 2).

    Carry 2.5 N: fz = -2.5 (ifz 1), fx = 0 kept on the side of travel (ifx 3 forward, 4 backward).
    """
    q = task_cells("push", 1.5, 0.2)
    assert (q.px_m, q.fx_n) == (0.1, -1.5) and q.cells == ((2, 1, 2, 3), (2, 1, 2, 4))
    q = task_cells("carry", 2.5, 0.2)
    assert (q.fx_n, q.fz_n) == (0.0, -2.5) and q.cells == ((1, 1, 3, 1),)
    assert task_cells("carry", 2.5, -0.2).cells == ((1, 1, 4, 1),)  # backward: fx = 0 on the backward side


def test_backward_mirrors():
    """Walking backward (speed < 0) mirrors the task: fx = +force, the rear attachment is the body's front cell."""
    q = task_cells("pull", 2.5, -0.2, point="rear")
    assert q.fx_n == 2.5 and q.cells == ((2, 1, 6, 3), (2, 1, 6, 4))


def test_out_of_range_not_covered():
    """A force beyond the +-4 N grid has no cell; every design is 'not covered' and the printout says so."""
    q = task_cells("pull", 5.0, 0.2)
    assert q.cells == ()
    rows = rank_designs(load_paper_maps(), q)
    assert all(r["coverage"] == "not covered" for r in rows)
    assert "No design's map covers this task" in format_selection(q, rows, "paper (reference data)")


def test_ranking_order_synthetic():
    """Covered designs first, by r_v descending then COT ascending; a design lacking the cell is 'not covered'."""
    c = (1, 1, 2, 3)
    m = make_map([(0, *c, 1.5, 1.2), (1, *c, 1.5, 1.0), (2, *c, 1.0, 0.5), (3, 1, 1, 0, 0, 1.9, 0.1)])
    rows = rank_designs(m, [c])
    assert [r["design"] for r in rows] == [1, 0, 2, 3]
    assert [r["rank"] for r in rows] == [1, 2, 3, "-"]
    assert rows[-1]["coverage"] == "not covered"
    assert rows[0]["velocity_reward_ci95"] == pytest.approx(0.05)
    partial = rank_designs(m, [c, (1, 1, 2, 4)])
    assert {r["coverage"] for r in partial} == {"partial", "not covered"}


def test_select_cli_sources(tmp_path, capsys):
    """--source paper is labelled as the paper's reference data; --maps DIR reads our maps.csv."""
    ns = argparse.Namespace(task="pull", force=2.0, speed=0.2, payload=0.0, maps=None, source="paper")
    assert select_cli(ns) == 0
    out = capsys.readouterr().out
    assert "paper (reference data)" in out and "Best:" in out
    from legrepurpose.analysis.maps import save_maps
    save_maps(make_map([(0, 1, 1, 1, 3, 1.3, 1.1), (0, 1, 1, 1, 4, 1.1, 1.3)]), tmp_path / "maps.csv")
    ns = argparse.Namespace(task="pull", force=2.5, speed=0.2, maps=str(tmp_path), source="ours")
    assert select_cli(ns) == 0
    out = capsys.readouterr().out
    assert "maps: ours" in out and "reference" not in out and "δ0" in out
    assert select_cli(argparse.Namespace(task="pull", force=1, speed=0.2, maps=str(tmp_path / "none"),
                                         source="ours")) == 2


def test_ranking_uses_the_lower_95_percent_bound():
    """A design with a higher mean but a wide interval ranks below one whose lower bound is higher."""
    c = (1, 1, 2, 3)
    m = make_map([(0, *c, 1.6, 1.0), (1, *c, 1.5, 1.0)])
    m = PerformanceMap(m.design, m.cell, m.velocity_reward, m.cot, m.mean_abs_torque_nm, m.n_trials, m.n_cot_trials,
                       m.velocity_reward_std, np.array([0.4, 0.1]), "ours")
    rows = rank_designs(m, [c])
    assert [r["design"] for r in rows] == [1, 0]
    assert rows[0]["velocity_reward_low95"] == pytest.approx(1.4)
    assert rows[1]["velocity_reward_low95"] == pytest.approx(1.2)


def test_a_cell_with_too_few_trials_is_not_covered():
    """With the default minimum (16) a 10-trial cell does not count: the design reads 'too few trials', ranks after a
    covered one whatever its value, and the verdict says no design covers the task; min_trials=10 covers it."""
    from legrepurpose.analysis.select import MIN_TRIALS_COVERED

    c = (1, 1, 2, 3)
    m = make_map([(0, *c, 1.9, 1.0), (1, *c, 1.0, 1.0)])
    n = np.array([10, 20])
    m = PerformanceMap(m.design, m.cell, m.velocity_reward, m.cot, m.mean_abs_torque_nm, n, n,
                       m.velocity_reward_std, m.velocity_reward_ci95, "ours")
    rows = rank_designs(m, [c])
    assert MIN_TRIALS_COVERED == 16 and [(r["design"], r["coverage"]) for r in rows] == [(1, "covered"),
                                                                                        (0, "too few trials")]
    alone = rank_designs(m, [c], designs=[0])
    q = task_cells("pull", 1.5, 0.2)
    text = format_selection(q, alone, "ours")
    assert "No design's map covers this task with at least 16 trials" in text and "at least 16 trials" in text
    assert rank_designs(m, [c], min_trials=10)[0]["design"] == 0


def test_cli_default_min_trials_is_the_library_default():
    """`select --min-trials` defaults to analysis.select.MIN_TRIALS_COVERED."""
    from legrepurpose.analysis.select import MIN_TRIALS_COVERED
    from legrepurpose.cli.select import MIN_TRIALS_COVERED as CLI_DEFAULT

    assert CLI_DEFAULT == MIN_TRIALS_COVERED
