"""Table II (`table2`): simulated total r_v and average COT next to the real average speed and COT, per design.

Real: every trials.csv under the results folder (`legrepurpose experiment` writes them); a design's average
speed (and COT) is the mean over its loading conditions of the mean over that condition's trials, as the paper
averages "all the conditions for each design" (speed stands in for the velocity reward, which the tape cannot
give). Beside it, the design's COT of the whole experiment, `real_energy_cot`: all its trials' energy over its
weight times all their distance (`task.metrics.cost_of_transport` of the pooled power and speed). A trial that
all but stalls carries its small distance at its weight instead of a COT of 50 or more that sets the mean of
means; it is ours, not a figure of the paper. Sim: the per-design totals (`map_analysis.design_totals`) of our
evaluation maps (`--sim DIR`, maps.csv or trials.csv) or, with `--sim-source paper`, of the paper's maps,
labelled as the paper's. The rank agreement is Spearman's rho over the designs in both: sim total velocity
reward vs real average speed, sim average COT vs real average (and energy) COT, and our real side against the
paper's real robot. Writes OUT (a PNG of the table) and OUT with .csv and .md suffixes; the Markdown adds the
paper's own Table II as reference. Real numbers from virtual-robot trials are marked so.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from legrepurpose.analysis.map_analysis import design_totals
from legrepurpose.figures import style
from legrepurpose.hardware.experiment import condition_summary, load_trials, virtual_label
from legrepurpose.resources import reference_path
from legrepurpose.robot.design import DESIGNS, design_label, get_design
from legrepurpose.tables import read_table, write_table
from legrepurpose.task.metrics import cost_of_transport

COLUMNS = ("design", "rear_leg", "front_leg", "sim_total_velocity_reward", "sim_average_cot",
           "real_average_speed_m_per_s", "real_average_cot", "n_trials", "real_virtual", "real_energy_cot")
"""The paper's paper_table2.csv columns, then the trial count, whether the real side is a virtual robot, and the
pooled COT of the whole experiment (`real_averages`)."""


def real_averages(rows: list[dict]) -> dict[int, dict]:
    """Per design: mean over conditions of the per-condition mean speed and COT (the paper's averages), trial
    count, virtual flag, and the pooled COT of all its trials (energy over weight times distance; trials
    without a finite power, distance or time left out)."""
    out = {}
    speed, cot = condition_summary(rows, "speed_m_per_s"), condition_summary(rows, "cot")
    for d in sorted({r["design"] for r in rows}):
        s = np.array([c["mean"] for c in speed if c["design"] == d])
        c = np.array([c["mean"] for c in cot if c["design"] == d])
        mine = [r for r in rows if r["design"] == d]
        out[d] = {"real_average_speed_m_per_s": _nanmean(s), "real_average_cot": _nanmean(c),
                  "n_trials": len(mine), "real_virtual": any(r["virtual"] for r in mine),
                  "real_energy_cot": pooled_cot(mine, get_design(d).total_mass_kg)}
    return out


def pooled_cot(rows: list[dict], mass_kg: float) -> float:
    """COT of a set of trials taken as one run: sum(P_i t_i) / (m g sum |d_i|), the mean power and speed over
    their total time (`cost_of_transport`, NaN where that speed is a standstill)."""
    p, t, d = (np.array([r[k] for r in rows], dtype=float) for k in ("power_w", "time_s", "distance_m"))
    ok = np.isfinite(p) & np.isfinite(t) & np.isfinite(d) & (t > 0)
    if not ok.any():
        return math.nan
    total_s = t[ok].sum()
    return float(cost_of_transport((p[ok] * t[ok]).sum() / total_s, mass_kg, np.abs(d[ok]).sum() / total_s))


def _nanmean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else math.nan


def spearman(a: list[float], b: list[float]) -> float:
    """Spearman's rho of paired values where both are finite; NaN with fewer than 3 pairs or a constant side."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return math.nan
    return float(stats.spearmanr(a[ok], b[ok]).statistic)


def build_table(results_dir: str | Path, sim_dir: str | Path | None, sim_source: str) -> tuple[list[dict], dict]:
    """Table rows (COLUMNS) for every design with real trials, and the agreement: Spearman sim vs real
    (speed, cot, energy_cot), real vs the paper's real robot (paper_real_speed, paper_real_cot,
    paper_real_energy_cot), and the two sides' labels."""
    trials = load_trials(results_dir)
    if not trials:
        raise FileNotFoundError(f"{results_dir}: no trials.csv found (run `legrepurpose experiment` first)")
    if sim_source == "ours" and sim_dir is None:
        raise ValueError("table2: our simulated maps need a folder (--sim DIR), or use --sim-source paper")
    sim = {t["design"]: t for t in design_totals(style.load_source(sim_source, sim_dir))}
    table = []
    for d, real in real_averages(trials).items():
        s = sim.get(d, {})
        table.append({"design": d, "rear_leg": DESIGNS[d].rear.name, "front_leg": DESIGNS[d].front.name,
                      "sim_total_velocity_reward": s.get("total_velocity_reward", math.nan),
                      "sim_average_cot": s.get("average_cot", math.nan), **real})
    def col(name: str) -> list[float]:
        return [r[name] for r in table]

    paper = {int(r["design"]): r for r in read_table(reference_path("paper_table2.csv"))}
    def published(name: str) -> list[float]:
        return [float(paper[r["design"]][name]) if r["design"] in paper else math.nan for r in table]

    agreement = {
        "paper_real_speed": spearman(col("real_average_speed_m_per_s"), published("real_average_speed_m_per_s")),
        "paper_real_cot": spearman(col("real_average_cot"), published("real_average_cot")),
        "paper_real_energy_cot": spearman(col("real_energy_cot"), published("real_average_cot")),
        "speed": spearman(col("sim_total_velocity_reward"), col("real_average_speed_m_per_s")),
        "cot": spearman(col("sim_average_cot"), col("real_average_cot")),
        "energy_cot": spearman(col("sim_average_cot"), col("real_energy_cot")),
        "sim_label": style.source_label(sim_source), "real_label": virtual_label(trials) or "hardware",
    }
    return table, agreement


def _cell(v) -> str:
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)


def _rho(v: float) -> str:
    return "n/a (needs >= 3 designs with both values, not all tied)" if not math.isfinite(v) else f"{v:+.2f}"


def write_csv(table: list[dict], path: Path) -> Path:
    """Table II's rows to `path` (non-finite values as empty fields)."""
    return write_table(path, ({k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
                              for r in table), COLUMNS)


def write_markdown(table: list[dict], agreement: dict, path: Path) -> Path:
    lines = ["# Table II: simulation vs real world", "",
             f"Sim: {agreement['sim_label']}. Real: {agreement['real_label']}.", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(r[c]) for c in COLUMNS) + " |" for r in table]
    lines += ["", "Rank agreement (Spearman's rho over designs):",
              f"- sim total velocity reward vs real average speed: {_rho(agreement['speed'])}",
              f"- sim average COT vs real average COT: {_rho(agreement['cot'])}",
              f"- sim average COT vs real energy COT (ours, pooled over the trials): {_rho(agreement['energy_cot'])}"]
    lines += ["", "Our real side against the paper's real robot (Spearman's rho over these designs):",
              f"- average speed: {_rho(agreement['paper_real_speed'])}",
              f"- average COT: {_rho(agreement['paper_real_cot'])}",
              f"- energy COT (ours) vs the paper's average COT: {_rho(agreement['paper_real_energy_cot'])}"]
    rows = read_table(reference_path("paper_table2.csv"))
    cols = list(rows[0])
    lines += ["", "## The paper's Table II (reference data, not ours)", "", "| " + " | ".join(cols) + " |",
              "|" + "---|" * len(cols), *("| " + " | ".join(r[c] for c in cols) + " |" for r in rows)]
    path.write_text("\n".join(lines) + "\n")
    return path


def draw(table: list[dict], agreement: dict, out_path: Path) -> Path:
    style.apply_style()
    header = ["design", "sim total r_v", "sim avg COT", "real avg speed (m/s)", "real avg COT",
              "real energy COT", "trials"]
    cells = [[design_label(r["design"]), _cell(r["sim_total_velocity_reward"]),
              _cell(r["sim_average_cot"]), _cell(r["real_average_speed_m_per_s"]), _cell(r["real_average_cot"]),
              _cell(r["real_energy_cot"]), str(r["n_trials"])] for r in table]
    fig, ax = plt.subplots(figsize=(8.5, 1.2 + 0.3 * len(cells)))
    ax.axis("off")
    ax.table(cellText=cells, colLabels=header, loc="center", cellLoc="center").scale(1, 1.3)
    title = f"Table II: sim [{agreement['sim_label']}] vs real [{agreement['real_label']}]"
    ax.set_title(title, fontsize=8)
    fig.text(0.5, 0.02, f"Spearman rho: sim total r_v vs real speed {_rho(agreement['speed'])}; "
             f"sim COT vs real COT {_rho(agreement['cot'])} (energy COT {_rho(agreement['energy_cot'])})",
             ha="center", fontsize=7)
    return style.save(fig, out_path)


def table2(results_dir: str | Path, out_path: str | Path, sim_dir: str | Path | None = None,
           sim_source: str = "ours") -> Path:
    """Build Table II from the trials under `results_dir` and the simulated maps (`sim_dir` for ours, or
    `sim_source` 'paper'); writes the PNG at `out_path` and .csv, .md next to it; returns the PNG's path."""
    table, agreement = build_table(style.require_results(results_dir), sim_dir, sim_source)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(table, out.with_suffix(".csv"))
    write_markdown(table, agreement, out.with_suffix(".md"))
    return draw(table, agreement, out)
