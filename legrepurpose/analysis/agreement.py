"""How far our performance maps agree with the paper's: coverage, ranks, cells, Table II, Section III-A numbers.

`agreement(ours, paper)` compares two maps kept apart (never averaged
together). Coverage is counted per design against the paper's unlocked
cells; every value comparison is made over the cells both maps have
(common cells), so that a design's coverage does not masquerade as its
performance. The Section III-A numbers (friction-cone ratio, parent-average
prediction) are those of `map_analysis`, computed on each map in full.
Targets (`TARGETS`) are stated met or not. Given the training episodes per
cell (the curriculum's `count`), the common cells are also binned by how
often the policy trained there (`EXPOSURE_BINS`), so a lab can read whether
the gap to the paper shrinks with training (training) or not (our model).
Whether the designs' gaps are the sum of what their front and rear legs
contribute, or one offset common to all designs, is tested by predicting each
design from the others (`leg_effect_test`): a leg modelled unlike the study's would
show as a leg effect. Where our maps keep the r_v each trial would have scored
with its yaw rate exactly on command (`velocity_reward_yaw_exact`), the
designs' gaps are also read against what yaw tracking cost each (`_by_turning`):
whether the part of the gap that differs between designs, and its leg
component, is in turning.
`write_agreement` writes agreement.md and agreement.json. Numpy and scipy only.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from ..resources import reference_path
from ..robot.design import DESIGNS
from ..tables import read_table
from .map_analysis import design_label, friction_cone_ratio, symmetric_parent_prediction
from .maps import F_CENTRES_N, PerformanceMap

TARGETS = {"spearman_design_total_velocity_reward": 0.6, "spearman_design_median_cot": 0.8,
           "cell_pearson_velocity_reward": 0.6}
"""Agreement we aim for: Spearman of the designs' r_v totals and median COT, Pearson of the cells' r_v."""
COVERAGE_TARGET = 0.9
"""A design covers the paper's map where it has at least this share of the paper's unlocked cells."""
TABLE2_DESIGNS = (2, 8, 11)
"""The designs of the paper's Table II."""
FX_REGIONS_N = tuple(float(f) for f in np.unique(np.abs(F_CENTRES_N)))
"""|fx| cell centres (N) that name the force regions: 0.5, 1.5, 2.5, 3.5."""
EXPOSURE_BINS = ((0, 40, "< 40"), (40, 200, "40-199"), (200, 1000, "200-999"), (1000, math.inf, ">= 1000"))
"""Training-episode bins of the common cells: (lowest count, first count above, name), counts of finished training
episodes per (design, cell)."""
EXPOSURE_MIN_BIN_CELLS = 50
"""A bin takes part in the exposure verdict only with at least this many common cells."""
EXPOSURE_SHRINK_RATIO = 0.75
"""The gap shrinks with exposure where the mean |r_v difference| of the most-trained bin with at least
EXPOSURE_MIN_BIN_CELLS cells is below this share of that of the least-trained such bin."""


def common_rows(ours: PerformanceMap, paper: PerformanceMap) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (i into ours, j into paper) of the (design, cell) pairs both maps have, in ours' order."""
    pairs = [(i, paper.row_of(d, *c)) for i, (d, c) in enumerate(zip(ours.design, ours.cell, strict=True))]
    pairs = np.array([(i, j) for i, j in pairs if j is not None], dtype=int).reshape(-1, 2)
    return pairs[:, 0], pairs[:, 1]


def _correlation(test, a, b) -> float:
    """`test`'s (scipy.stats.spearmanr or pearsonr) statistic over the pairs where both a and b are finite; nan with
    fewer than 3 such pairs or where either side is constant on them."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return math.nan
    return float(test(a[ok], b[ok]).statistic)


def _spearman(a, b) -> float:
    """Spearman's rank correlation of a and b (`_correlation`)."""
    return _correlation(stats.spearmanr, a, b)


def _pearson(a, b) -> float:
    """Pearson's correlation of a and b (`_correlation`)."""
    return _correlation(stats.pearsonr, a, b)


def _median(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.median(x)) if len(x) else math.nan


def coverage_by_design(ours: PerformanceMap, paper: PerformanceMap) -> list[dict]:
    """Per design of the paper's map: our and the paper's unlocked-cell counts, the cells in both, and the share of
    the paper's cells we have (meets: share >= COVERAGE_TARGET)."""
    i, _ = common_rows(ours, paper)
    n = max(paper.designs) + 1
    paper_n, ours_n, common_n = paper.cells_per_design(n), ours.cells_per_design(n), ours.subset(i).cells_per_design(n)
    rows = []
    for d in paper.designs:
        n_paper, n_ours, n_common = int(paper_n[d]), int(ours_n[d]), int(common_n[d])
        share = n_common / n_paper if n_paper else math.nan
        rows.append({"design": d, "label": design_label(d), "ours_cells": n_ours, "paper_cells": n_paper,
                     "common_cells": n_common, "share_of_paper": share, "meets": bool(share >= COVERAGE_TARGET)})
    return rows


def _per_design(ours: PerformanceMap, paper: PerformanceMap, i: np.ndarray, j: np.ndarray) -> list[dict]:
    """Per design over the common cells: totals and median COT of both maps, and the r_v difference."""
    rows = []
    for d in sorted(set(ours.design[i].tolist())):
        m = ours.design[i] == d
        a, b = ours.velocity_reward[i[m]], paper.velocity_reward[j[m]]
        rows.append({"design": d, "label": design_label(d), "common_cells": int(m.sum()),
                     "ours_total_velocity_reward": float(a.sum()), "paper_total_velocity_reward": float(b.sum()),
                     "ours_mean_velocity_reward": float(a.mean()), "paper_mean_velocity_reward": float(b.mean()),
                     "ours_average_cot": _mean_finite(ours.cot[i[m]]),
                     "paper_average_cot": _mean_finite(paper.cot[j[m]]),
                     "ours_median_cot": _median(ours.cot[i[m]]), "paper_median_cot": _median(paper.cot[j[m]]),
                     "mean_velocity_reward_difference": float((a - b).mean()),
                     "mean_abs_velocity_reward_difference": float(np.abs(a - b).mean())})
    return rows


def leg_effect_test(differences, designs) -> dict:
    """Are the designs' mean r_v differences [n] (ours - paper; designs [n], indices into DESIGNS) made of leg
    effects? Three least-squares models, each scored by predicting every design from the others (leave one out):
    one offset common to all designs; that offset plus one effect per leg, counted once per pair it makes (0, 1 or
    2); and the offset plus an effect of the front leg and one of the rear leg. Returns the mean and spread
    across designs, each model's leave-one-out RMSE, the verdict ('legs' where a leg model predicts a held-out
    design better than the common offset, else 'common to all designs') and the mean difference of the designs
    with each leg at the front and at the rear."""
    d = np.asarray(differences, dtype=float)
    designs = [DESIGNS[int(k)] for k in designs]
    legs = sorted({x.front.name for x in designs} | {x.rear.name for x in designs})
    common = np.ones((len(d), 1))
    front = [[float(x.front.name == leg) for x in designs] for leg in legs[1:]]
    rear = [[float(x.rear.name == leg) for x in designs] for leg in legs[1:]]
    pooled = np.column_stack([common] + [np.add(f, r) for f, r in zip(front, rear, strict=True)])
    by_position = np.column_stack([common] + front + rear)

    def loo_rmse(x: np.ndarray) -> float:
        errors = []
        for k in range(len(d)):
            keep = np.arange(len(d)) != k
            coef = np.linalg.lstsq(x[keep], d[keep], rcond=None)[0]
            errors.append(d[k] - x[k] @ coef)
        return float(np.sqrt(np.mean(np.square(errors))))

    rmse_common, rmse_legs, rmse_position = loo_rmse(common), loo_rmse(pooled), loo_rmse(by_position)
    per_leg = [{"leg": leg,
                "front_mean_difference": _mean_finite(d[[x.front.name == leg for x in designs]]),
                "rear_mean_difference": _mean_finite(d[[x.rear.name == leg for x in designs]])} for leg in legs]
    return {"mean_difference": float(d.mean()), "std_across_designs": float(d.std(ddof=1)),
            "loo_rmse_common": rmse_common, "loo_rmse_legs": rmse_legs, "loo_rmse_legs_by_position": rmse_position,
            "verdict": "legs" if min(rmse_legs, rmse_position) < rmse_common else "common to all designs",
            "per_leg": per_leg}


def _mean_finite(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else math.nan


def _fx_regions(ours: PerformanceMap, i: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """(|fx| centre, mask over the common rows i) of each force region `FX_REGIONS_N`, empty ones included."""
    absfx = np.abs(ours.fx_n[i])
    return [(f, np.isclose(absfx, f)) for f in FX_REGIONS_N]


def _by_force_region(ours: PerformanceMap, paper: PerformanceMap, i: np.ndarray, j: np.ndarray) -> list[dict]:
    """Mean r_v difference (ours - paper) over the common cells of each |fx| region."""
    diff = ours.velocity_reward[i] - paper.velocity_reward[j]
    rows = []
    for f, m in _fx_regions(ours, i):
        rows.append({"abs_fx_N": f, "common_cells": int(m.sum()),
                     "mean_velocity_reward_difference": float(diff[m].mean()) if m.any() else math.nan})
    return rows


def _by_turning(ours: PerformanceMap, paper: PerformanceMap, i: np.ndarray, j: np.ndarray) -> dict | None:
    """The r_v gap (ours - paper, common cells) read against our yaw tracking. Per design and per |fx| region:
    our mean r_v, what it would have been with every trial's yaw rate exactly on command (the speed error
    alone), the yaw cost (their difference), the share of the yaw-exact r_v our r_v keeps, the paper's r_v, and
    the gap with and without exact yaw. The paper's maps do not split their r_v (its policy pays its own yaw
    error), so the level of the gap cannot be split; how it differs between designs can: the spread of the
    designs' gaps with and without exact yaw, the Pearson across designs of the yaw cost with how far each
    trails the paper (paper - ours), `leg_effect_test` of the yaw cost (does turning follow the legs?) and of the
    gaps left with exact yaw (does the leg component survive it?). None where our maps do not keep the yaw-exact
    r_v on every common cell."""
    exact = ours.velocity_reward_yaw_exact[i]
    if not len(i) or not np.isfinite(exact).all():
        return None
    a, b = ours.velocity_reward[i], paper.velocity_reward[j]

    def row(m: np.ndarray) -> dict:
        return {"common_cells": int(m.sum()), "ours_mean_velocity_reward": float(a[m].mean()),
                "ours_yaw_exact_mean_velocity_reward": float(exact[m].mean()),
                "yaw_cost": float((exact - a)[m].mean()),
                "yaw_kept_share": float(a[m].mean() / exact[m].mean()) if exact[m].mean() > 0 else math.nan,
                "paper_mean_velocity_reward": float(b[m].mean()),
                "mean_velocity_reward_difference": float((a - b)[m].mean()),
                "yaw_exact_mean_velocity_reward_difference": float((exact - b)[m].mean())}

    designs = sorted(set(ours.design[i].tolist()))
    per_design = [{"design": d, "label": design_label(d), **row(ours.design[i] == d)} for d in designs]
    regions = [{"abs_fx_N": f, **row(m)} for f, m in _fx_regions(ours, i) if m.any()]
    gaps = np.array([r["mean_velocity_reward_difference"] for r in per_design])
    gaps_exact = np.array([r["yaw_exact_mean_velocity_reward_difference"] for r in per_design])
    costs = np.array([r["yaw_cost"] for r in per_design])
    out = {**row(np.ones(len(i), bool)), "per_design": per_design, "by_force_region": regions,
           "std_design_gap": float(gaps.std(ddof=1)) if len(gaps) > 1 else math.nan,
           "std_design_gap_yaw_exact": float(gaps_exact.std(ddof=1)) if len(gaps) > 1 else math.nan,
           "pearson_design_yaw_cost_with_gap": _pearson(costs, -gaps)}
    if len(per_design) >= 3:
        out["by_legs_yaw_cost"] = leg_effect_test(costs, designs)
        out["by_legs_yaw_exact"] = leg_effect_test(gaps_exact, designs)
    return out


def _table2(per_design: list[dict]) -> list[dict]:
    """Table II's designs over the common cells, beside the paper's published simulation columns."""
    published = {int(r["design"]): r for r in read_table(reference_path("paper_table2.csv"))}
    by = {r["design"]: r for r in per_design}
    rows = []
    for d in TABLE2_DESIGNS:
        r, p = by.get(d, {}), published[d]
        rows.append({"design": d, "label": design_label(d), "common_cells": r.get("common_cells", 0),
                     "ours_total_velocity_reward": r.get("ours_total_velocity_reward", math.nan),
                     "paper_maps_total_velocity_reward": r.get("paper_total_velocity_reward", math.nan),
                     "table2_total_velocity_reward": float(p["sim_total_velocity_reward"]),
                     "ours_average_cot": r.get("ours_average_cot", math.nan),
                     "paper_maps_average_cot": r.get("paper_average_cot", math.nan),
                     "table2_average_cot": float(p["sim_average_cot"])})
    return rows


def _section3(pmap: PerformanceMap) -> dict:
    """Friction-cone ratio range and parent-average prediction errors of one map (`map_analysis`)."""
    cones = np.array([friction_cone_ratio(pmap, d) for d in pmap.designs])
    pred = symmetric_parent_prediction(pmap)

    def mean(key):
        return float(np.mean([p[key] for p in pred])) if pred else math.nan

    return {"friction_cone_ratio_min": float(np.nanmin(cones)) if np.isfinite(cones).any() else math.nan,
            "friction_cone_ratio_max": float(np.nanmax(cones)) if np.isfinite(cones).any() else math.nan,
            "friction_cone_ratio_mean": float(np.nanmean(cones)) if np.isfinite(cones).any() else math.nan,
            "parent_prediction_designs": len(pred),
            "parent_prediction_velocity_relative_error": mean("total_velocity_reward_relative_error"),
            "parent_prediction_cot_relative_error": mean("average_cot_relative_error")}


def _cell_episodes(ours: PerformanceMap, i: np.ndarray, episodes) -> np.ndarray:
    """Training episodes [len(i)] of our rows i, read from `episodes` [n_designs, 3, 3, 8, 8] (int, >= 0)."""
    episodes = np.asarray(episodes)
    designs = int(ours.design.max()) + 1 if len(ours) else 0
    if episodes.ndim != 5 or episodes.shape[1:] != (3, 3, 8, 8) or episodes.shape[0] < designs:
        raise ValueError(f"agreement: 'episodes' has shape {episodes.shape}, expected (n_designs, 3, 3, 8, 8) with "
                         f"n_designs >= {designs} (the maps' designs)")
    if not np.issubdtype(episodes.dtype, np.integer) or (episodes < 0).any():
        raise ValueError("agreement: 'episodes' must hold integer counts >= 0 (finished training episodes per cell)")
    return episodes[(ours.design[i], *ours.cell[i].T)].astype(np.int64)


def _exposure_verdict(bins: list[dict]) -> str:
    """'shrinks', 'does not shrink' or 'undecided' (fewer than two bins with EXPOSURE_MIN_BIN_CELLS cells): the
    mean |difference| of the most-trained such bin against EXPOSURE_SHRINK_RATIO x that of the least-trained."""
    big = [b for b in bins if b["common_cells"] >= EXPOSURE_MIN_BIN_CELLS]
    if len(big) < 2:
        return "undecided"
    low, high = big[0]["mean_abs_velocity_reward_difference"], big[-1]["mean_abs_velocity_reward_difference"]
    return "shrinks" if high < EXPOSURE_SHRINK_RATIO * low else "does not shrink"


def _by_exposure(ours: PerformanceMap, paper: PerformanceMap, i: np.ndarray, j: np.ndarray, episodes) -> dict:
    """The common cells binned by training episodes (EXPOSURE_BINS): per bin the cell count, mean and mean |r_v
    difference| (ours - paper), per-cell Pearson of r_v and both maps' mean r_v; the Spearman of log10(1 + episodes)
    with the difference over all common cells; and the verdict (`_exposure_verdict`)."""
    n = _cell_episodes(ours, i, episodes)
    a, b = ours.velocity_reward[i], paper.velocity_reward[j]
    diff = a - b
    bins = []
    for lo, hi, name in EXPOSURE_BINS:
        m = (n >= lo) & (n < hi)
        bins.append({"episodes": name, "common_cells": int(m.sum()),
                     "mean_velocity_reward_difference": _mean_finite(diff[m]),
                     "mean_abs_velocity_reward_difference": _mean_finite(np.abs(diff[m])),
                     "cell_pearson_velocity_reward": _pearson(a[m], b[m]),
                     "ours_mean_velocity_reward": _mean_finite(a[m]), "paper_mean_velocity_reward": _mean_finite(b[m])})
    return {"bins": bins, "spearman_log_episodes_velocity_reward_difference": _spearman(np.log10(1.0 + n), diff),
            "verdict": _exposure_verdict(bins)}


def agreement(ours: PerformanceMap, paper: PerformanceMap, episodes=None) -> dict:
    """Every agreement number of ours with the paper's maps (see the module docstring); JSON-ready but for NaN.

    episodes: optional int array [n_designs, 3, 3, 8, 8] of finished training episodes per (design, cell) (the
    training curriculum's `count`); given, the result has "by_exposure" (`_by_exposure`).
    """
    i, j = common_rows(ours, paper)
    coverage = coverage_by_design(ours, paper)
    per_design = _per_design(ours, paper, i, j)
    out = {
        "ours": ours.meta.get("path", ours.source), "paper": paper.meta.get("path", paper.source),
        "ours_cot_gate": ours.meta.get("cot_gate"), "ours_cot_regated_from": ours.meta.get("cot_regated_from"),
        "ours_power_sampling": ours.meta.get("power_sampling"),
        "ours_power_regated_from": ours.meta.get("power_regated_from"),
        "common_cells": len(i), "ours_cells": len(ours), "paper_cells": len(paper),
        "coverage": coverage, "designs_meeting_coverage": sum(r["meets"] for r in coverage),
        "spearman_design_total_velocity_reward": _spearman([r["ours_total_velocity_reward"] for r in per_design],
                                                           [r["paper_total_velocity_reward"] for r in per_design]),
        "spearman_design_mean_velocity_reward": _spearman([r["ours_mean_velocity_reward"] for r in per_design],
                                                          [r["paper_mean_velocity_reward"] for r in per_design]),
        "spearman_design_median_cot": _spearman([r["ours_median_cot"] for r in per_design],
                                                [r["paper_median_cot"] for r in per_design]),
        "cell_pearson_velocity_reward": _pearson(ours.velocity_reward[i], paper.velocity_reward[j]),
        "cell_spearman_velocity_reward": _spearman(ours.velocity_reward[i], paper.velocity_reward[j]),
        "per_design": per_design, "table2": _table2(per_design),
        "section3_ours": _section3(ours), "section3_paper": _section3(paper),
        "by_force_region": _by_force_region(ours, paper, i, j),
        "designs_differing_most": [r["design"] for r in sorted(
            per_design, key=lambda r: -r["mean_abs_velocity_reward_difference"])][:3],
    }
    if len(per_design) >= 3:
        out["by_legs"] = leg_effect_test([r["mean_velocity_reward_difference"] for r in per_design],
                                         [r["design"] for r in per_design])
    turning = _by_turning(ours, paper, i, j)
    if turning is not None:
        out["by_turning"] = turning
    if episodes is not None:
        out["by_exposure"] = _by_exposure(ours, paper, i, j, episodes)
    out["targets"] = {k: {"target": t, "value": out[k], "met": bool(out[k] >= t)} for k, t in TARGETS.items()}
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _md_table(rows: list[dict], columns: list[str], floatfmt: str = ".3f") -> str:
    def cell(v):
        if isinstance(v, (float, np.floating)):
            return "-" if not math.isfinite(v) else format(float(v), floatfmt)
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


EXPOSURE_READINGS = {
    "shrinks": "The gap shrinks with exposure: training explains part of it.",
    "does not shrink": "The gap does not shrink with exposure: training does not explain it.",
    "undecided": f"Fewer than two bins have {EXPOSURE_MIN_BIN_CELLS} cells: exposure cannot be read from these maps.",
}
"""agreement.md's sentence for each exposure verdict (`_exposure_verdict`)."""


def _format_exposure(e: dict) -> list[str]:
    """agreement.md's lines of the "by training exposure" section."""
    return [
        "", "## By training exposure", "",
        "Common cells binned by their finished training episodes (the training curriculum's count per design and "
        "cell); differences are ours - paper.", "",
        _md_table(e["bins"], ["episodes", "common_cells", "mean_velocity_reward_difference",
                              "mean_abs_velocity_reward_difference", "cell_pearson_velocity_reward",
                              "ours_mean_velocity_reward", "paper_mean_velocity_reward"]),
        "", f"Spearman of log10(1 + episodes) with the r_v difference: "
        f"{e['spearman_log_episodes_velocity_reward_difference']:.3f}.", "",
        EXPOSURE_READINGS[e["verdict"]] + f" (Rule: shrinks where the mean |difference| of the most-trained bin with "
        f">= {EXPOSURE_MIN_BIN_CELLS} cells is below {EXPOSURE_SHRINK_RATIO}x that of the least-trained one.)"
        + _exposure_level_line(e["bins"]),
    ]


def _exposure_level_line(bins: list[dict]) -> str:
    """The signed mean difference of the two bins the verdict compares: the rule reads the scatter about the
    paper's cells (mean |difference|), this says whether the level of the gap moved with it."""
    big = [b for b in bins if b["common_cells"] >= EXPOSURE_MIN_BIN_CELLS]
    if len(big) < 2:
        return ""
    low, high = big[0], big[-1]
    return (f" The signed mean difference is {low['mean_velocity_reward_difference']:+.3f} in the least-trained of "
            f"those bins ({low['episodes']} episodes) and {high['mean_velocity_reward_difference']:+.3f} in the "
            f"most-trained ({high['episodes']}).")


COT_GATE_RULES = {
    "measured": "where the measured |mean vx| > 0.1 m/s (the rule of the study's code, which made the paper's maps)",
    "command": "where the commanded |vx| > 0.1 m/s (the paper's text; the study's code, which made its maps, "
               "counted the measured speed instead, so the two COTs differ in rule as well as in model)",
}

POWER_RULES = {
    "substep_mean": "the mean over every physics substep (the study's code sampled one value per 10 ms control "
                    "step, which reads lower where the servos' power peaks between samples)",
    "step_end": "one sample at the end of each 10 ms control step (as the study's code)",
}


def _format_legs(g: dict) -> list[str]:
    """The per-design gap tested for leg effects (`leg_effect_test`), as lines of agreement.md."""
    reading = ("a leg effect predicts a held-out design better than one common offset, so part of the gap follows "
               "the legs (their model or how the policy uses them)" if g["verdict"] == "legs" else
               "the legs do not predict a held-out design better than one common offset, so the gap is common to "
               "all designs: what they share (the policy and its training, the body, the servos, the contacts), "
               "not one leg's model")
    return ["", f"Is the gap in the legs? The designs' mean r_v differences average {g['mean_difference']:.3f} "
            f"(spread {g['std_across_designs']:.3f} across designs). Predicting each design from the others, one "
            f"common offset misses by {g['loo_rmse_common']:.3f} (RMS), the offset plus one effect per leg by "
            f"{g['loo_rmse_legs']:.3f}, plus front- and rear-leg effects by {g['loo_rmse_legs_by_position']:.3f}: "
            f"{reading}.", "",
            _md_table(g["per_leg"], ["leg", "front_mean_difference", "rear_mean_difference"])]


def _format_turning(g: dict) -> list[str]:
    """The gap read against our yaw tracking (`_by_turning`), as lines of agreement.md."""
    lines = ["", "## Is the gap in turning?", "",
             "Our mean r_v over the common cells beside what it would have been with every trial's yaw rate exactly "
             "on command (the same trials' speed error alone). The paper's maps do not split their r_v (its policy "
             "pays its own yaw error), so the level of the gap cannot be split this way; how it differs between "
             "designs can.", "",
             f"Yaw tracking costs our r_v {g['yaw_cost']:.3f} on average (our r_v keeps {g['yaw_kept_share']:.0%} of "
             f"the yaw-exact {g['ours_yaw_exact_mean_velocity_reward']:.3f}). The designs' gaps to the paper "
             f"spread {g['std_design_gap']:.3f} across designs, {g['std_design_gap_yaw_exact']:.3f} with exact yaw; "
             f"the yaw cost correlates {g['pearson_design_yaw_cost_with_gap']:.2f} (Pearson) with how far each "
             "design trails the paper (paper - ours)."]
    cost, left = g.get("by_legs_yaw_cost"), g.get("by_legs_yaw_exact")
    if cost is not None and left is not None:
        follows = "follows the legs" if cost["verdict"] == "legs" else "is common to all designs"
        kept = ("still predicts a held-out design better than one common offset: the part of the gap that follows "
                "the legs is not in turning" if left["verdict"] == "legs" else
                "no longer predicts a held-out design better than one common offset: the part of the gap that "
                "follows the legs is in turning")
        lines += ["", f"The yaw cost {follows} (leave-one-out RMS {cost['loo_rmse_legs']:.3f} per leg, "
                      f"{cost['loo_rmse_legs_by_position']:.3f} by position, against {cost['loo_rmse_common']:.3f} "
                      "for one common offset). With exact yaw, a leg effect "
                      f"(LOO RMS {left['loo_rmse_legs']:.3f} per leg, {left['loo_rmse_legs_by_position']:.3f} by "
                      f"position, against {left['loo_rmse_common']:.3f}) {kept}.", "",
                  _md_table([{"leg": c["leg"], "front_yaw_cost": c["front_mean_difference"],
                              "rear_yaw_cost": c["rear_mean_difference"],
                              "front_yaw_exact_difference": e["front_mean_difference"],
                              "rear_yaw_exact_difference": e["rear_mean_difference"]}
                             for c, e in zip(cost["per_leg"], left["per_leg"], strict=True)],
                            ["leg", "front_yaw_cost", "rear_yaw_cost", "front_yaw_exact_difference",
                             "rear_yaw_exact_difference"])]
    columns = ["common_cells", "ours_mean_velocity_reward", "ours_yaw_exact_mean_velocity_reward", "yaw_cost",
               "yaw_kept_share", "paper_mean_velocity_reward", "mean_velocity_reward_difference",
               "yaw_exact_mean_velocity_reward_difference"]
    return lines + ["", _md_table(g["per_design"], ["label", *columns]), "",
                    _md_table(g["by_force_region"], ["abs_fx_N", *columns])]


def _cot_gate_line(a: dict) -> str:
    """The report's sentence on which trials our COT counts (`EvalConfig.cot_gate`)."""
    gate = a.get("ours_cot_gate")
    if gate not in COT_GATE_RULES:
        return "Our COT's counting rule is not recorded (no meta.json beside the maps)."
    line = f"Our COT counts trials {COT_GATE_RULES[gate]}; cot_gate '{gate}'"
    if a.get("ours_cot_regated_from"):
        line += f", re-counted from a sweep run with '{a['ours_cot_regated_from']}'"
    power = a.get("ours_power_sampling")
    if power in POWER_RULES:
        line += f". Its mean power is {POWER_RULES[power]}; power_sampling '{power}'"
        if a.get("ours_power_regated_from"):
            line += f", re-counted from a sweep run with '{a['ours_power_regated_from']}'"
    return line + "."


def format_agreement(a: dict) -> str:
    """agreement.md: the numbers of `agreement` as Markdown, targets stated met or not; the exposure section only
    where `a` has one."""
    t = a["targets"]

    def verdict(key):
        return f"{t[key]['value']:.3f} (target >= {t[key]['target']}: {'met' if t[key]['met'] else 'not met'})"

    s3o, s3p = a["section3_ours"], a["section3_paper"]
    n_designs = len(a["coverage"])
    return "\n".join([
        "# Agreement of our performance maps with the paper's (reference data)", "",
        f"Ours: `{a['ours']}` ({a['ours_cells']} cells); the paper's: `{a['paper']}` ({a['paper_cells']} cells); "
        f"{a['common_cells']} cells in both. Values are compared over the cells in both; the paper's numbers are "
        "its own (MuJoCo, 200 trials per cell), never mixed with ours.", "",
        _cot_gate_line(a), "",
        "## Targets", "",
        f"- Spearman of the designs' total r_v: {verdict('spearman_design_total_velocity_reward')}; a total "
        "grows with a design's common cells, so this also ranks coverage. Of their mean r_v over the same "
        f"cells, free of the count: {a['spearman_design_mean_velocity_reward']:.3f} (no target)",
        f"- Spearman of the designs' median COT: {verdict('spearman_design_median_cot')}",
        f"- Pearson of the cells' r_v: {verdict('cell_pearson_velocity_reward')} "
        f"(Spearman {a['cell_spearman_velocity_reward']:.3f})", "",
        "## Coverage per design", "",
        f"{a['designs_meeting_coverage']} of {n_designs} designs have at least {COVERAGE_TARGET:.0%} of the paper's "
        "unlocked cells.", "",
        _md_table(a["coverage"], ["label", "ours_cells", "paper_cells", "common_cells", "share_of_paper", "meets"]),
        "", "## Per design over the common cells", "",
        _md_table(a["per_design"], ["label", "common_cells", "ours_total_velocity_reward",
                                    "paper_total_velocity_reward", "ours_median_cot", "paper_median_cot",
                                    "mean_velocity_reward_difference", "mean_abs_velocity_reward_difference"]),
        "", "Designs that differ most (mean |r_v difference|): "
        + ", ".join(design_label(d) for d in a["designs_differing_most"]) + ".",
        *(_format_legs(a["by_legs"]) if "by_legs" in a else []),
        *(_format_turning(a["by_turning"]) if "by_turning" in a else []), "",
        "## Table II over the common cells", "",
        "Simulation columns; `table2_*` are the paper's published values over its full maps.", "",
        _md_table(a["table2"], ["label", "common_cells", "ours_total_velocity_reward",
                                "paper_maps_total_velocity_reward", "table2_total_velocity_reward", "ours_average_cot",
                                "paper_maps_average_cot", "table2_average_cot"]),
        "", "## Mean r_v difference (ours - paper) by force region", "",
        _md_table(a["by_force_region"], ["abs_fx_N", "common_cells", "mean_velocity_reward_difference"]),
        *(_format_exposure(a["by_exposure"]) if "by_exposure" in a else []),
        "", "## Section III-A numbers, each map in full", "",
        _md_table([{"map": "ours", **s3o}, {"map": "paper", **s3p}],
                  ["map", "friction_cone_ratio_min", "friction_cone_ratio_max", "parent_prediction_designs",
                   "parent_prediction_velocity_relative_error", "parent_prediction_cot_relative_error"]),
        "",
    ])


def write_agreement(ours: PerformanceMap, paper: PerformanceMap, out_dir, episodes=None) -> tuple[Path, Path]:
    """Write agreement.md and agreement.json into `out_dir` (with the exposure section where `episodes` is given,
    see `agreement`); returns their paths."""
    a = agreement(ours, paper, episodes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "agreement.md", out / "agreement.json"
    md.write_text(format_agreement(a))
    js.write_text(json.dumps(_jsonable(a), indent=2, allow_nan=False) + "\n")
    return md, js

