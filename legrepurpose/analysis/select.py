"""Design selection: turn a task (pull, push, carry) into force cells and rank the designs' maps over them.

Sign conventions (body frame, x forward, z up; paper II-B.1): the map's force
is the one the load exerts on the robot, and the velocity command always
opposes fx. Walking forward (speed > 0) against a load therefore means
fx = -force (ifx <= 3, the left halves of Figs. 5-7):

`point` ('rear', 'center', 'front') is taken relative to the direction of
travel, so 'rear' is the trailing end.

- pull: a string from the robot's rear to a load behind it pulls back,
  fx = -force. It attaches at the body centre by default, as in the paper's
  real experiment (the string ran level through the body centre, II-C.2),
  or at the rear cell (px = -0.1 m) with point='rear'.
- push: the robot pushes a load ahead of it; the load pushes back on the
  robot's front, towards the body, fx = -force, at the front cell
  (px = +0.1 m) by default.
- carry: a payload weighs on the body centre, fz = -force, fx = 0.

`payload_n` adds a downward fz = -payload to any task. A negative speed means
walking backward: the robot's front becomes the trailing end, so the
geometry mirrors (ix -> 2 - ix) and fx = +force. A force component exactly on
a cell edge (the integers, e.g. the paper's 0, 1, 2, 3 N) belongs to both
cells that share the edge; both are requested, except that fx = 0 stays on
the side of the direction of travel.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from legrepurpose.analysis.map_analysis import design_label, format_table
from legrepurpose.analysis.maps import F_LIMIT_N, PX_CENTRES_M, PerformanceMap, load_maps_dir, load_paper_maps
from legrepurpose.resources import shipped_maps_path
from legrepurpose.robot.design import DESIGNS
from legrepurpose.task.limits import INPUT_LIMITS
from legrepurpose.task.metrics import COT_MIN_SPEED_M_PER_S

TASKS = ("pull", "push", "carry")
POINTS = ("rear", "center", "front")
DEFAULT_POINT = {"pull": "center", "push": "front", "carry": "center"}
MIN_TRIALS_COVERED = 16
"""Trials a cell needs before `select` counts it as covered: with 16 the 95 % interval of a cell's mean r_v is
about half a trial's standard deviation either side (t(0.975, 15) / sqrt(16) = 0.53 sd), against 1.6 sd at 4
trials."""
PAPER_TRIALS_PER_CELL = 200
"""Trials per cell behind the paper's maps (paper II-C.1); its file does not record the count."""
MAX_TRAINED_SPEED_M_PER_S = INPUT_LIMITS["vx"]
"""Velocity commands were sampled up to this magnitude (paper II-B.2); maps say nothing about faster walking."""


@dataclass(frozen=True)
class TaskQuery:
    """A task as the maps see it: one force application and the cells that contain it."""

    task: str
    force_n: float
    speed_m_per_s: float
    payload_n: float
    point: str
    px_m: float
    pz_m: float
    fx_n: float
    fz_n: float
    cells: tuple[tuple[int, int, int, int], ...]
    """(ix, iz, ifx, ifz) of each cell containing the force; empty when it lies outside the grid."""

    @property
    def forward(self) -> bool:
        return self.speed_m_per_s >= 0


def _force_cells(f: float, side: int = 0) -> list[int]:
    """Indices of the 1 N cells containing force component f (two on an edge); side -1/+1 keeps f = 0 on that side."""
    if not -F_LIMIT_N <= f <= F_LIMIT_N:
        return []
    if f == 0 and side:
        return [3] if side < 0 else [4]
    lo = math.floor(f + F_LIMIT_N)  # cell whose lower edge is <= f
    idx = [lo - 1, lo] if f == round(f) else [lo]
    return [i for i in idx if 0 <= i <= 7]


def task_cells(task: str, force_n: float, speed_m_per_s: float, payload_n: float = 0.0,
               point: str | None = None) -> TaskQuery:
    """The force application of a task and the grid cells containing it (see the module docstring for signs)."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, not {task!r}")
    point = DEFAULT_POINT[task] if point is None else point
    if point not in POINTS:
        raise ValueError(f"point must be one of {POINTS}, not {point!r}")
    if force_n < 0 or payload_n < 0:
        raise ValueError(f"force ({force_n}) and payload ({payload_n}) are magnitudes in N and must be >= 0")
    heading = 1.0 if speed_m_per_s >= 0 else -1.0
    ix = {"rear": 0, "center": 1, "front": 2}[point]
    if heading < 0:  # walking backward: the body's front trails, so mirror the attachment point
        ix = 2 - ix
    if task == "carry":
        fx, fz = 0.0, 0.0 - force_n - payload_n  # 0.0 - x: no negative zero in the printout
    else:
        fx, fz = 0.0 - heading * force_n, 0.0 - payload_n
    ifx = _force_cells(fx, side=-1 if heading > 0 else 1)
    ifz = _force_cells(fz)
    cells = tuple((ix, 1, a, b) for a in ifx for b in ifz)
    return TaskQuery(task, force_n, speed_m_per_s, payload_n, point, float(PX_CENTRES_M[ix]), 0.0, fx, fz, cells)


def speed_error_m_per_s(velocity_reward: float) -> float:
    """Constant speed-tracking error that gives this mean r_v: sqrt(ln(2 / r_v) / 25) (Jensen: a lower bound)."""
    if not 0 < velocity_reward <= 2:
        return math.nan
    return math.sqrt(math.log(2.0 / velocity_reward) / 25.0)


def cell_trials(pmap: PerformanceMap) -> np.ndarray:
    """(n,) trials behind each row: the recorded count; for the paper's maps, which do not record it,
    PAPER_TRIALS_PER_CELL; 0 for our maps written before the count was (those cells count as too few)."""
    unknown = pmap.n_trials <= 0
    return np.where(unknown, PAPER_TRIALS_PER_CELL if pmap.source == "paper" else 0, pmap.n_trials)


def rank_designs(pmap: PerformanceMap, cells, designs: list[int] | None = None,
                 min_trials: int = MIN_TRIALS_COVERED) -> list[dict]:
    """Rank designs over the requested cells by the lower end of the 95 % interval of their mean r_v.

    Per design, over the requested cells its map has: mean r_v, the 95 %
    half-width of that mean (cells taken as independent: sqrt(sum ci^2) / n),
    its lower end `velocity_reward_low95` (the mean itself where the maps
    give no interval, as the paper's do not), and the mean over the cells of
    their median COT (their mean COT where the map has no median). A requested
    cell is covered where the map has it with at least `min_trials` trials;
    coverage is 'covered' (every requested cell), 'partial' (some), 'too few
    trials' (the map has cells but none with enough trials) or 'not covered'.
    Order: coverage in that order, then the lower bound (higher first), then
    COT (lower first). Designs without any of the cells get rank '-'.
    """
    if not 1 <= min_trials <= 100_000:
        raise ValueError(f"select: min_trials = {min_trials} is outside the allowed range [1, 100000]")
    cells = list(cells.cells if isinstance(cells, TaskQuery) else cells)
    designs = pmap.designs if designs is None else designs
    trials = cell_trials(pmap)
    rows = []
    for d in designs:
        idx = np.array([i for i in (pmap.row_of(d, *c) for c in cells) if i is not None], dtype=int)
        n, n_cov = len(idx), int((trials[idx] >= min_trials).sum())
        coverage = ("not covered" if n == 0 or not cells else "covered" if n_cov == len(cells)
                    else "partial" if n_cov else "too few trials")
        mean_rv = float(pmap.velocity_reward[idx].mean()) if n else math.nan
        ci = float(np.sqrt(np.sum(pmap.velocity_reward_ci95[idx] ** 2)) / n) if n else math.nan
        # A cell's median COT where the map has one: one trial that barely moved makes a mean COT huge.
        cot = np.where(np.isfinite(pmap.cot_median[idx]), pmap.cot_median[idx], pmap.cot[idx])
        rows.append({
            "design": d, "label": design_label(d), "coverage": coverage, "cells_covered": f"{n_cov}/{len(cells)}",
            "cells_in_map": f"{n}/{len(cells)}",
            "min_trials": int(trials[idx].min()) if n else 0,
            "velocity_reward": mean_rv, "velocity_reward_ci95": ci,
            "velocity_reward_low95": mean_rv - ci if math.isfinite(ci) else mean_rv,
            "speed_error_m_per_s": speed_error_m_per_s(mean_rv) if n else math.nan,
            "cot": float(np.nanmean(cot)) if n and np.isfinite(cot).any() else math.nan,
            "mass_kg": DESIGNS[d].total_mass_kg,
        })
    order = {"covered": 0, "partial": 1, "too few trials": 2, "not covered": 3}
    rows.sort(key=lambda r: (order[r["coverage"]], -np.nan_to_num(r["velocity_reward_low95"], nan=-np.inf),
                             np.nan_to_num(r["cot"], nan=np.inf)))
    for rank, r in enumerate(rows, 1):
        r["rank"] = rank if r["coverage"] != "not covered" else "-"
    return rows


def _verdict(query: TaskQuery, rows: list[dict], min_trials: int) -> str:
    """The plain answer under the ranking."""
    if not query.cells:
        return "No design's map covers this task: the force lies outside the grid the maps were made on."
    covered = [r for r in rows if r["coverage"] == "covered"]
    if covered:
        b = covered[0]
        return (f"Best: {b['label']} (r_v {b['velocity_reward']:.3f}, "
                f"lower 95 % bound {b['velocity_reward_low95']:.3f}, "
                f"COT {b['cot']:.2f}); {len(covered)} of {len(rows)} designs cover the task.")
    partial = [r for r in rows if r["coverage"] == "partial"]
    few = [r for r in rows if r["coverage"] == "too few trials"]
    text = f"No design's map covers this task with at least {min_trials} trials in every cell"
    if partial:
        return text + f"; {len(partial)} cover part of it (best: {partial[0]['label']})."
    if few:
        return text + (f"; {len(few)} have its cells with fewer trials (best by the same ranking: {few[0]['label']}, "
                       f"r_v {few[0]['velocity_reward']:.3f}): evaluate more trials before acting on it.")
    return text + "."


def format_selection(query: TaskQuery, rows: list[dict], source_label: str,
                     min_trials: int = MIN_TRIALS_COVERED) -> str:
    """The ranking as text, with the task, the cells, the data source, the ranking rule and a plain verdict."""
    direction = "forward" if query.forward else "backward"
    head = [
        f"Task: {query.task}, force {query.force_n:g} N, payload {query.payload_n:g} N, "
        f"speed {query.speed_m_per_s:g} m/s ({direction}), applied at the {query.point}",
        f"  as the maps see it: p = [{query.px_m:g}, {query.pz_m:g}] m, f = [{query.fx_n:g}, {query.fz_n:g}] N",
        f"  cells (ix, iz, ifx, ifz): {list(query.cells) if query.cells else 'none, outside the +-4 N grid'}",
        f"  maps: {source_label}",
        "  ranked by the lower end of the 95 % interval of mean r_v (Student t; the mean where the maps give no "
        "interval)",
        f"  a cell counts as covered with at least {min_trials} trials (the paper's maps: "
        f"{PAPER_TRIALS_PER_CELL} per cell)",
    ]
    if abs(query.speed_m_per_s) > MAX_TRAINED_SPEED_M_PER_S:
        head.append(f"  note: the maps were made with speed commands up to {MAX_TRAINED_SPEED_M_PER_S} m/s; "
                    "this speed is beyond them")
    if abs(query.speed_m_per_s) <= COT_MIN_SPEED_M_PER_S:
        head.append(f"  note: COT was only counted above {COT_MIN_SPEED_M_PER_S} m/s")
    cols = ["rank", "label", "coverage", "cells_covered", "cells_in_map", "min_trials", "velocity_reward",
            "velocity_reward_ci95", "velocity_reward_low95", "speed_error_m_per_s", "cot", "mass_kg"]
    return "\n".join([*head, "", format_table(rows, cols), "", _verdict(query, rows, min_trials)])


def _load(source: str, maps: str | None) -> tuple[PerformanceMap, str]:
    """The maps for `select_cli` and their label."""
    if source == "paper":
        pmap = load_paper_maps()
        return pmap, f"paper (reference data), {pmap.meta['path']}"
    if source != "ours":
        raise ValueError(f"source must be 'paper' or 'ours', not {source!r}")
    path = Path(maps) if maps else shipped_maps_path()
    pmap = load_maps_dir(path)
    return pmap, f"ours, {pmap.meta['path']}"


def select_cli(args) -> int:
    """`legrepurpose select`: args has task, force, speed, and optionally payload, point, maps, source, min_trials."""
    query = task_cells(args.task, args.force, args.speed, getattr(args, "payload", 0.0) or 0.0,
                       getattr(args, "point", None))
    try:
        pmap, label = _load(getattr(args, "source", None) or "ours", getattr(args, "maps", None))
    except FileNotFoundError as e:
        print(f"legrepurpose select: error: {e}", file=sys.stderr)
        return 2
    min_trials = getattr(args, "min_trials", None) or MIN_TRIALS_COVERED
    print(format_selection(query, rank_designs(pmap, query, min_trials=min_trials), label, min_trials))
    return 0
