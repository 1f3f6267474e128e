"""The paper's Section III-A analyses of performance maps (`legrepurpose.analysis.maps.PerformanceMap`).

Per design: the total velocity reward and average COT, overall and per
heading, and their heading differences (`design_totals`, `heading_summary`);
the friction-cone ratio of the unlocked region (`friction_cone_ratio`); each
asymmetric design predicted from its two symmetric parents
(`symmetric_parent_prediction`); the rank agreement of our maps with the
paper's (`rank_agreement`); Fig. 8's leg-pair matrices (`leg_pair_matrices`);
and the text tables and report that `legrepurpose analyze` and
`legrepurpose select` print (`format_table`, `format_report`). Each analysis
reads one map (rank_agreement two, kept apart, never mixed) and writes no
files. Numpy and scipy only: no torch, no pybullet.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from legrepurpose.analysis.maps import F_STEP_N, PerformanceMap
from legrepurpose.robot.design import DESIGNS, SIX_LEGS, design_label

__all__ = ["design_label"]  # re-exported: select and the figures name designs with design.design_label


def relative_difference(a: float, b: float) -> float:
    """|a - b| / ((a + b) / 2): the study's heading-difference measure (its fbrl/analyze.py)."""
    return abs(a - b) / (0.5 * (a + b)) if (a + b) else math.nan


def _nanmean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else math.nan


def design_totals(pmap: PerformanceMap) -> list[dict]:
    """Per design: total velocity reward (sum over cells) and average COT (mean over cells with one), overall,
    forward (ifx <= 3) and backward, and their heading differences.

    Heading difference = |fwd - bwd| / ((fwd + bwd) / 2), as in the study's
    analysis code. On the paper's maps it gives design 11's 17 % (velocity)
    and 33 % (COT), and mean velocity differences of 6 % (asymmetric) vs 4 %
    (symmetric), the numbers of paper III-A.2; normalising by max(fwd, bwd)
    instead gives 16 %, 28 %, 5 % and 3 %.
    """
    rows = []
    for d in pmap.designs:
        m = pmap.design == d
        fw = m & pmap.forward
        bw = m & ~pmap.forward
        f_tot, b_tot = float(pmap.velocity_reward[fw].sum()), float(pmap.velocity_reward[bw].sum())
        f_cot, b_cot = _nanmean(pmap.cot[fw]), _nanmean(pmap.cot[bw])
        des = DESIGNS[d]
        rows.append({
            "design": d, "label": design_label(d), "front": des.front.name, "rear": des.rear.name,
            "symmetric": des.front.name == des.rear.name, "n_cells": int(m.sum()),
            "total_velocity_reward": f_tot + b_tot, "average_cot": _nanmean(pmap.cot[m]),
            "forward_total_velocity_reward": f_tot, "backward_total_velocity_reward": b_tot,
            "forward_average_cot": f_cot, "backward_average_cot": b_cot,
            "velocity_heading_difference": relative_difference(f_tot, b_tot),
            "cot_heading_difference": relative_difference(f_cot, b_cot),
        })
    return rows


def heading_summary(totals: list[dict]) -> dict:
    """Mean heading differences of symmetric and asymmetric designs, and the design with the largest one."""
    out = {}
    for key in ("velocity_heading_difference", "cot_heading_difference"):
        for kind, sym in (("symmetric", True), ("asymmetric", False)):
            vals = np.array([r[key] for r in totals if r["symmetric"] == sym])
            out[f"{kind}_mean_{key}"] = _nanmean(vals)
        worst = max(totals, key=lambda r: r[key])
        out[f"largest_{key}"] = (worst["design"], worst[key])
    return out


def friction_cone_ratio(pmap: PerformanceMap, design: int) -> np.ndarray:
    """(3,) ratio per middle-column cell (ix = 1, iz = 0, 1, 2) of the unlocked region's width to its height.

    For the unlocked (fx, fz) pixels of one cell, using pixel *edges* (centre
    +- 0.5 N): ratio = max |fx edge| / (highest fz top edge - lowest fz bottom
    edge), i.e. the half-base of the isosceles triangle over its height from
    the apex (the top, where the upward force leaves the feet least normal
    force) to its base. A full-width base (|fx| up to 4 N) under a 7 N high
    triangle gives 4/7, the paper's 3/7 = 0.43 to 4/7 = 0.57 (III-A.1). NaN
    for a cell with no unlocked pixel.
    """
    out = np.full(3, np.nan)
    for iz in range(3):
        m = (pmap.design == design) & (pmap.cell[:, 0] == 1) & (pmap.cell[:, 1] == iz)
        if m.any():
            fx, fz = pmap.fx_n[m], pmap.fz_n[m]
            width = np.abs(fx).max() + 0.5 * F_STEP_N
            height = fz.max() - fz.min() + F_STEP_N
            out[iz] = width / height
    return out


def _design_by_legs(front: str, rear: str) -> int | None:
    for i, d in enumerate(DESIGNS):
        if d.front.name == front and d.rear.name == rear:
            return i
    return None


def symmetric_parent_prediction(pmap: PerformanceMap) -> list[dict]:
    """Each asymmetric design's total velocity reward and average COT predicted as the mean of its two
    symmetric parents' (front/front and rear/rear), with error = predicted - actual and |error| / actual.

    Only designs whose map and both parents' maps are present are listed (paper III-A.2's closing remark).
    """
    totals = {r["design"]: r for r in design_totals(pmap)}
    rows = []
    for d, t in totals.items():
        if t["symmetric"]:
            continue
        parents = (_design_by_legs(t["front"], t["front"]), _design_by_legs(t["rear"], t["rear"]))
        if any(p is None or p not in totals for p in parents):
            continue
        row = {"design": d, "label": t["label"], "parents": parents}
        for key in ("total_velocity_reward", "average_cot"):
            pred = 0.5 * (totals[parents[0]][key] + totals[parents[1]][key])
            row[f"{key}_actual"] = t[key]
            row[f"{key}_predicted"] = pred
            row[f"{key}_error"] = pred - t[key]
            row[f"{key}_relative_error"] = abs(pred - t[key]) / abs(t[key])
        rows.append(row)
    return rows


def rank_agreement(ours: PerformanceMap, paper: PerformanceMap) -> dict:
    """Spearman rank correlation of the per-design totals (designs in both maps), and the per-cell
    Spearman and Pearson correlation of velocity reward and COT over cells present in both.

    Also reports coverage overlap: cells in both / cells in either.
    """
    t_o = {r["design"]: r for r in design_totals(ours)}
    t_p = {r["design"]: r for r in design_totals(paper)}
    common = sorted(set(t_o) & set(t_p))
    out: dict = {"n_designs": len(common)}
    for key in ("total_velocity_reward", "average_cot"):
        a = [t_o[d][key] for d in common]
        b = [t_p[d][key] for d in common]
        out[f"spearman_{key}"] = float(stats.spearmanr(a, b).statistic) if len(common) > 2 else math.nan
    pairs = [(i, paper.row_of(d, *c)) for i, (d, c) in enumerate(zip(ours.design, ours.cell, strict=True))]
    pairs = np.array([(i, j) for i, j in pairs if j is not None], dtype=int).reshape(-1, 2)
    out["n_common_cells"] = len(pairs)
    out["cell_overlap"] = len(pairs) / (len(ours) + len(paper) - len(pairs)) if len(ours) + len(paper) else math.nan
    for name in ("velocity_reward", "cot"):
        a, b = getattr(ours, name)[pairs[:, 0]], getattr(paper, name)[pairs[:, 1]]
        ok = np.isfinite(a) & np.isfinite(b)
        enough = ok.sum() > 2 and np.ptp(a[ok]) > 0 and np.ptp(b[ok]) > 0
        out[f"cell_spearman_{name}"] = float(stats.spearmanr(a[ok], b[ok]).statistic) if enough else math.nan
        out[f"cell_pearson_{name}"] = float(stats.pearsonr(a[ok], b[ok]).statistic) if enough else math.nan
    return out


LEG_NAMES = tuple(leg.name for leg in SIX_LEGS)


def leg_pair_matrices(pmap: PerformanceMap, diagonal: str = "mean") -> dict:
    """6 x 6 matrices over SIX_LEGS (Fig. 8): entry [row, col] = (trailing leg, leading leg) in the direction of motion.

    A design moving forward has its rear leg trailing, so its forward total
    sits at [rear, front]; moving backward its front leg trails, so the
    backward total sits at [front, rear]. For the study's designs (front
    index <= rear index) forward lands below the diagonal and backward above,
    as in Fig. 8, and rows read as the paper's [rear, front] notation. A
    symmetric design's two headings share one diagonal square: `diagonal`
    'mean' shows the mean of its forward and backward values, 'forward' or
    'backward' one of them. Pairs without a design in the map are NaN.
    Returns {'legs', 'total_velocity_reward', 'average_cot', 'excluded'}, the
    last a bool matrix: True where no design of DESIGNS uses the pair (the
    study's excluded pairs, Fig. 8's X), as opposed to a design missing from the map.
    """
    if diagonal not in ("mean", "forward", "backward"):
        raise ValueError(f"diagonal must be 'mean', 'forward' or 'backward', not {diagonal!r}")
    idx = {name: i for i, name in enumerate(LEG_NAMES)}
    vel = np.full((6, 6), np.nan)
    cot = np.full((6, 6), np.nan)
    for t in design_totals(pmap):
        r, f = idx[t["rear"]], idx[t["front"]]
        fw = (t["forward_total_velocity_reward"], t["forward_average_cot"])
        bw = (t["backward_total_velocity_reward"], t["backward_average_cot"])
        if r == f:
            pick = {"mean": (0.5 * (fw[0] + bw[0]), 0.5 * (fw[1] + bw[1])), "forward": fw, "backward": bw}[diagonal]
            vel[r, r], cot[r, r] = pick
        else:
            (vel[r, f], cot[r, f]), (vel[f, r], cot[f, r]) = fw, bw
    excluded = np.ones((6, 6), bool)
    for d in DESIGNS:
        if d.front.name in idx and d.rear.name in idx:
            excluded[idx[d.rear.name], idx[d.front.name]] = excluded[idx[d.front.name], idx[d.rear.name]] = False
    return {"legs": LEG_NAMES, "total_velocity_reward": vel, "average_cot": cot, "excluded": excluded}


def format_table(rows: list[dict], columns: list[str] | None = None, floatfmt: str = ".3f") -> str:
    """Fixed-width text table of dict rows (columns default to the first row's keys)."""
    if not rows:
        return "(no rows)"
    columns = list(rows[0]) if columns is None else columns

    def cell(v) -> str:
        if isinstance(v, (float, np.floating)):
            return "-" if not math.isfinite(v) else format(float(v), floatfmt)
        return str(v)

    text = [[cell(r.get(c, "")) for c in columns] for r in rows]
    widths = [max(len(c), *(len(t[i]) for t in text)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(t.rjust(w) for t, w in zip(row, widths, strict=True)) for row in text]
    return "\n".join(lines)


def format_report(pmap: PerformanceMap) -> str:
    """The Section III-A analyses of one map as text: totals, heading differences, friction cones, predictions."""
    label = "paper (reference data)" if pmap.source == "paper" else "ours"
    totals = design_totals(pmap)
    cols = ["label", "n_cells", "total_velocity_reward", "average_cot", "forward_total_velocity_reward",
            "backward_total_velocity_reward", "velocity_heading_difference", "cot_heading_difference"]
    s = heading_summary(totals)
    cones = [{"label": design_label(d), **{f"iz={iz}": r for iz, r in enumerate(friction_cone_ratio(pmap, d))}}
             for d in pmap.designs]
    pred = symmetric_parent_prediction(pmap)
    pcols = ["label", "total_velocity_reward_actual", "total_velocity_reward_predicted",
             "total_velocity_reward_relative_error", "average_cot_actual", "average_cot_predicted",
             "average_cot_relative_error"]
    ratios = np.array([[v for k, v in c.items() if k != "label"] for c in cones])
    return "\n".join([
        f"Performance maps: {label}, {len(pmap)} cells, designs {pmap.designs}", "",
        format_table(totals, cols), "",
        "Heading difference |fwd - bwd| / mean(fwd, bwd):",
        f"  velocity: symmetric mean {s['symmetric_mean_velocity_heading_difference']:.1%}, asymmetric mean "
        f"{s['asymmetric_mean_velocity_heading_difference']:.1%}, largest design "
        f"{s['largest_velocity_heading_difference'][0]} ({s['largest_velocity_heading_difference'][1]:.1%})",
        f"  COT:      symmetric mean {s['symmetric_mean_cot_heading_difference']:.1%}, asymmetric mean "
        f"{s['asymmetric_mean_cot_heading_difference']:.1%}, largest design "
        f"{s['largest_cot_heading_difference'][0]} ({s['largest_cot_heading_difference'][1]:.1%})", "",
        "Friction-cone ratio (middle column, max |fx| edge / triangle height):",
        format_table(cones, floatfmt=".2f"),
        f"  range {np.nanmin(ratios):.2f} .. {np.nanmax(ratios):.2f}", "",
        "Asymmetric designs predicted as the mean of their symmetric parents:",
        format_table(pred, pcols),
        f"  mean relative error: velocity {np.mean([p['total_velocity_reward_relative_error'] for p in pred]):.1%}, "
        f"COT {np.mean([p['average_cot_relative_error'] for p in pred]):.1%}" if pred else "",
    ])
