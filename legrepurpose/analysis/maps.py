"""Performance maps: per design and force cell, the mean velocity reward, COT and servo torques.

A map covers the study's 3 x 3 x 8 x 8 force-application grid (paper II-B.2):
cell indices (ix, iz, ifx, ifz) give the application point p = [px, pz] and
the force f = [fx, fz] at the cell centres below. Only cells that a design's
curriculum unlocked have a row. The velocity command always opposes fx, so
cells with fx < 0 (ifx <= 3) are forward locomotion (pulling or pushing a load
while walking forward) and ifx >= 4 backward (paper III-A).

Sources: the paper's reference maps (`load_paper_maps`, labelled "paper") and
our own evaluation, aggregated from one row per trial (`maps_from_trials`,
labelled "ours"). Our cells also carry their trial count, the Student-t 95 %
interval of the mean r_v, the median COT with its order-statistic 95 %
interval, the number of flipped trials (counted in r_v, left out of COT and
speed) and the mean speed. The analyses (`legrepurpose.analysis.map_analysis`) reproduce the
paper's Section III-A numbers on the reference data; they never mix the two sources.

Numpy, scipy and the csv module only: no torch, no pybullet.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy import stats

from legrepurpose.resources import reference_path
from legrepurpose.robot.design import DESIGNS, JOINT_NAMES
from legrepurpose.tables import read_table, table_exists, table_path, write_table

PX_CENTRES_M = np.array([-0.1, 0.0, 0.1])
"""Application-point x of cell ix = 0, 1, 2 (rear, centre, front), body frame."""
PZ_CENTRES_M = np.array([-0.05, 0.0, 0.05])
"""Application-point z of cell iz = 0, 1, 2 (below, level with, above the body centre)."""
F_CENTRES_N = np.arange(8) - 3.5
"""Force component at cell ifx or ifz = 0..7: -3.5 ... 3.5 N in 1 N steps; cell edges at the integers."""
F_STEP_N = 1.0
F_LIMIT_N = float(F_CENTRES_N[-1] + F_STEP_N / 2)
"""Outer edge of the force grid (N): fx and fz cells run from -F_LIMIT_N to +F_LIMIT_N."""
N_FORWARD_FX_CELLS = 4
"""ifx < 4 (fx < 0) is forward locomotion, ifx >= 4 backward."""
TORQUE_COLUMNS = tuple(f"mean_abs_torque_{j}" for j in JOINT_NAMES)
MAP_COLUMNS = ("design", "ix", "iz", "ifx", "ifz", "px_m", "pz_m", "fx_N", "fz_N", "velocity_reward", "cot",
               *TORQUE_COLUMNS)
"""Columns of the paper's reference maps (package data `data/reference/paper_maps.csv`), in order."""
INTERVAL_COLUMNS = ("velocity_reward_ci95_low", "velocity_reward_ci95_high", "cot_median", "cot_ci95_low",
                    "cot_ci95_high", "n_flipped", "mean_vx_m_per_s", "velocity_reward_yaw_exact")
"""Columns of the trial statistics (`PerformanceMap`'s fields of the same names; the r_v bounds are derived)."""
EXTRA_COLUMNS = ("n_trials", "n_cot_trials", "velocity_reward_std", "velocity_reward_ci95", *INTERVAL_COLUMNS)
"""Columns `save_maps` appends after MAP_COLUMNS (absent from the paper's file; older files of ours stop after
velocity_reward_ci95 or later, and read with the columns they lack unknown)."""
CONFIDENCE = 0.95
"""Level of every interval in a map: r_v's Student-t interval and COT's order-statistic interval of the median."""


OPTIONAL_FIELDS = ("cot_median", "cot_ci95_low", "cot_ci95_high", "n_flipped", "mean_vx_m_per_s",
                   "velocity_reward_yaw_exact")
"""`PerformanceMap` fields that default to NaN (unknown) and are stored under their own names."""


PAPER_MAPS_NAME = "legrepurpose/data/reference/paper_maps.csv (package data)"
"""How the package's copy of the paper's maps names itself (`meta["path"]`): its path in the package, the same on
every machine, for reports to print."""


def paper_maps_path() -> Path:
    """Where the paper's reference maps live (package data)."""
    return reference_path("paper_maps.csv")


@dataclass(frozen=True)
class PerformanceMap:
    """Column arrays, one entry per (design, cell) row; n rows in all.

    Cell centres (px_m, pz_m, fx_n, fz_n) are derived from the indices, never
    stored, so a map cannot disagree with the grid.
    """

    design: np.ndarray
    """(n,) int: index into `legrepurpose.robot.design.DESIGNS`."""
    cell: np.ndarray
    """(n, 4) int: [ix, iz, ifx, ifz]."""
    velocity_reward: np.ndarray
    """(n,) mean r_v = 2 exp(-25 |v - v_cmd|^2) over the trials' second halves."""
    cot: np.ndarray
    """(n,) mean cost of transport over the trials where it was counted; NaN where none was."""
    mean_abs_torque_nm: np.ndarray
    """(n, 8) mean absolute servo torque, joint order `JOINT_NAMES`."""
    n_trials: np.ndarray
    """(n,) int trials behind each row; 0 where the file did not record it (the paper's)."""
    n_cot_trials: np.ndarray
    """(n,) int trials whose COT was counted; 0 where unknown or none."""
    velocity_reward_std: np.ndarray
    """(n,) sample standard deviation of r_v across trials; NaN when unknown or n_trials < 2."""
    velocity_reward_ci95: np.ndarray
    """(n,) half-width of the 95 % confidence interval of the mean r_v (Student t); NaN when unknown."""
    source: str = "ours"
    """'paper' for the reference data, 'ours' for our evaluation."""
    meta: dict = field(default_factory=dict, compare=False)
    """Free-form provenance (file read, etc.)."""
    cot_median: np.ndarray | None = None
    """(n,) median COT over the trials where it was counted (flipped trials left out); None: all NaN (unknown)."""
    cot_ci95_low: np.ndarray | None = None
    """(n,) lower end of the distribution-free 95 % interval of the median COT (`median_interval`); NaN when fewer
    than 6 trials counted (no order-statistic interval reaches 95 % below that) or unknown."""
    cot_ci95_high: np.ndarray | None = None
    """(n,) upper end of that interval."""
    n_flipped: np.ndarray | None = None
    """(n,) float trials whose robot flipped (body up axis below the termination's threshold at some step); NaN
    where the trials did not record it (tables from before the `flipped` column, the paper's)."""
    mean_vx_m_per_s: np.ndarray | None = None
    """(n,) mean heading-frame speed over the trials whose robot did not flip (m/s); NaN when unknown or none."""
    velocity_reward_yaw_exact: np.ndarray | None = None
    """(n,) mean over all trials of the r_v each would have scored with its yaw rate exactly on command
    (`task.metrics.trial_metrics`); minus velocity_reward, what yaw tracking cost the cell. NaN when unknown
    (the paper's, tables from before the column)."""

    def __post_init__(self) -> None:
        n = len(self.design)
        for name in OPTIONAL_FIELDS:
            value = getattr(self, name)
            object.__setattr__(self, name, np.full(n, np.nan) if value is None else np.asarray(value, float))
        if self.cell.shape != (n, 4) or self.mean_abs_torque_nm.shape != (n, 8):
            raise ValueError(f"PerformanceMap: cell {self.cell.shape} / torque {self.mean_abs_torque_nm.shape} "
                             f"do not match {n} rows (expected ({n}, 4) and ({n}, 8))")
        for name in ("velocity_reward", "cot", "n_trials", "n_cot_trials", "velocity_reward_std",
                     "velocity_reward_ci95", *OPTIONAL_FIELDS):
            if getattr(self, name).shape != (n,):
                shape = getattr(self, name).shape
                raise ValueError(f"PerformanceMap: field '{name}' has shape {shape}, expected ({n},)")
        if n and (self.cell.min() < 0 or self.cell[:, :2].max() > 2 or self.cell[:, 2:].max() > 7):
            raise ValueError("PerformanceMap: cell indices outside the 3 x 3 x 8 x 8 grid")

    def __len__(self) -> int:
        return len(self.design)

    @property
    def px_m(self) -> np.ndarray:
        return PX_CENTRES_M[self.cell[:, 0]]

    @property
    def pz_m(self) -> np.ndarray:
        return PZ_CENTRES_M[self.cell[:, 1]]

    @property
    def fx_n(self) -> np.ndarray:
        return F_CENTRES_N[self.cell[:, 2]]

    @property
    def fz_n(self) -> np.ndarray:
        return F_CENTRES_N[self.cell[:, 3]]

    @property
    def forward(self) -> np.ndarray:
        """(n,) bool: forward locomotion (fx < 0, vx_cmd > 0)."""
        return self.cell[:, 2] < N_FORWARD_FX_CELLS

    @property
    def velocity_reward_ci95_low(self) -> np.ndarray:
        """(n,) lower end of the 95 % interval of the mean r_v (mean - half-width); NaN when unknown."""
        return self.velocity_reward - self.velocity_reward_ci95

    @property
    def velocity_reward_ci95_high(self) -> np.ndarray:
        """(n,) upper end of the 95 % interval of the mean r_v; NaN when unknown."""
        return self.velocity_reward + self.velocity_reward_ci95

    @property
    def designs(self) -> list[int]:
        """Design indices present, ascending."""
        return sorted(int(d) for d in np.unique(self.design))

    def cells_per_design(self, n_designs: int) -> np.ndarray:
        """(n_designs,) int: the number of cells of each design 0..n_designs-1 (0 where a design has none)."""
        return np.bincount(self.design.astype(int), minlength=n_designs)[:n_designs]

    @cached_property
    def _index(self) -> dict[tuple[int, int, int, int, int], int]:
        return {(int(d), *map(int, c)): i for i, (d, c) in enumerate(zip(self.design, self.cell, strict=True))}

    def row_of(self, design: int, ix: int, iz: int, ifx: int, ifz: int) -> int | None:
        """Row index of one design's cell, or None where that cell was not unlocked."""
        return self._index.get((int(design), int(ix), int(iz), int(ifx), int(ifz)))

    def subset(self, mask: np.ndarray) -> PerformanceMap:
        """The rows where `mask` is true, same source."""
        return PerformanceMap(self.design[mask], self.cell[mask], self.velocity_reward[mask], self.cot[mask],
                              self.mean_abs_torque_nm[mask], self.n_trials[mask], self.n_cot_trials[mask],
                              self.velocity_reward_std[mask], self.velocity_reward_ci95[mask], self.source, self.meta,
                              **{k: getattr(self, k)[mask] for k in OPTIONAL_FIELDS})

    def grid(self, design: int, values: np.ndarray | str = "velocity_reward") -> np.ndarray:
        """(3, 3, 8, 8) array [ix, iz, ifx, ifz] of one design's values (field name or (n,) array), NaN elsewhere."""
        v = getattr(self, values) if isinstance(values, str) else np.asarray(values)
        out = np.full((3, 3, 8, 8), np.nan)
        m = self.design == design
        ix, iz, ifx, ifz = self.cell[m].T
        out[ix, iz, ifx, ifz] = v[m]
        return out


def _float(text: str | None) -> float:
    """CSV field to float; empty, missing or 'nan' is NaN."""
    return float(text) if text not in (None, "") else math.nan


def _design_index(text: str) -> int:
    """A design column entry (index or DESIGNS name) to its index."""
    if text.strip().lstrip("-").isdigit():
        return int(text)
    names = [d.name for d in DESIGNS]
    if text not in names:
        raise ValueError(f"design {text!r} is neither an index nor one of {names}")
    return names.index(text)


def _read_rows(path: Path) -> list[dict]:
    rows = read_table(path)  # plain or .csv.gz
    if not rows:
        raise ValueError(f"{path}: no rows")
    return rows


def load_maps(path: str | Path, source: str = "ours") -> PerformanceMap:
    """Read a map CSV with the paper's columns (plus, optionally, EXTRA_COLUMNS as `save_maps` writes)."""
    path = Path(path)
    rows = _read_rows(path)
    missing = set(MAP_COLUMNS) - set(rows[0])
    if missing:
        raise ValueError(f"{path}: missing column(s) {sorted(missing)}")
    col = {k: [r.get(k) for r in rows] for k in (*MAP_COLUMNS, *EXTRA_COLUMNS)}
    n = len(rows)

    def opt(name: str, default: float) -> np.ndarray:
        return np.array([default if x in (None, "") else float(x) for x in col[name]])

    return PerformanceMap(
        design=np.array([_design_index(x) for x in col["design"]]),
        cell=np.array([[int(r[k]) for k in ("ix", "iz", "ifx", "ifz")] for r in rows], dtype=int).reshape(n, 4),
        velocity_reward=np.array([_float(x) for x in col["velocity_reward"]]),
        cot=np.array([_float(x) for x in col["cot"]]),
        mean_abs_torque_nm=np.array([[_float(r[k]) for k in TORQUE_COLUMNS] for r in rows]).reshape(n, 8),
        n_trials=opt("n_trials", 0).astype(int),
        n_cot_trials=opt("n_cot_trials", 0).astype(int),
        velocity_reward_std=opt("velocity_reward_std", math.nan),
        velocity_reward_ci95=opt("velocity_reward_ci95", math.nan),
        source=source,
        meta={"path": str(path)},
        **{k: opt(k, math.nan) for k in OPTIONAL_FIELDS},
    )


def load_paper_maps(path: str | Path | None = None) -> PerformanceMap:
    """The paper's reference maps (source 'paper'); default the package's copy, whose meta["path"] is then its
    package path (`PAPER_MAPS_NAME`) rather than this machine's; a given path is kept as given."""
    if path is not None:
        return load_maps(path, source="paper")
    pmap = load_maps(paper_maps_path(), source="paper")
    return replace(pmap, meta={**pmap.meta, "path": PAPER_MAPS_NAME})


def t_halfwidth(std: np.ndarray, n: np.ndarray, confidence: float = CONFIDENCE) -> np.ndarray:
    """Half-width t(1 - alpha/2, n - 1) std / sqrt(n) of the Student-t interval of a mean; NaN where n < 2."""
    n = np.asarray(n)
    with np.errstate(invalid="ignore", divide="ignore"):
        half = stats.t.ppf(0.5 + confidence / 2, np.maximum(n - 1, 1)) * std / np.sqrt(n)
    return np.where(n > 1, half, np.nan)


def median_interval(values, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """(median, low, high) of finite `values`, with the distribution-free order-statistic interval of the median.

    The interval [x_(k), x_(n+1-k)] of the sorted values covers the true
    median with probability 1 - 2 P(B <= k - 1), B ~ Binomial(n, 1/2); k is
    the largest that keeps that at or above `confidence`. At 95 % it needs
    n >= 6 (n = 5 covers at most 94 %): below that low and high are NaN. NaN
    throughout for no values.
    """
    x = np.sort(np.asarray(values, float)[np.isfinite(values)])
    n = len(x)
    if n == 0:
        return math.nan, math.nan, math.nan
    tail = stats.binom.cdf(np.arange(n), n, 0.5)  # P(B <= j), j = k - 1
    ok = np.flatnonzero(2 * tail <= 1 - confidence + 1e-12)
    if not len(ok):
        return float(np.median(x)), math.nan, math.nan
    k = int(ok[-1]) + 1
    return float(np.median(x)), float(x[k - 1]), float(x[n - k])


def _cell_medians(cot: np.ndarray, inv: np.ndarray, n_cells: int) -> np.ndarray:
    """(n_cells, 3) median, low, high of each cell's COT values (`median_interval`)."""
    order = np.argsort(inv, kind="stable")
    bounds = np.searchsorted(inv[order], np.arange(n_cells + 1))
    return np.array([median_interval(cot[order[a:b]]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)])


def _flags(rows: list[dict], name: str) -> np.ndarray | None:
    """A 0/1 trial column as bool, or None where the table has no such column (older tables)."""
    if rows[0].get(name) in (None, ""):
        return None
    return np.array([bool(int(float(r[name]))) for r in rows])


def maps_from_trials(trials_csv: str | Path) -> PerformanceMap:
    """Aggregate one-row-per-trial results into cells.

    Per (design, ix, iz, ifx, ifz): mean r_v over all trials, its sample std
    and Student-t 95 % interval (`t_halfwidth`); a flipped trial counts here
    as the failure it is. COT and speed leave flipped trials out (a robot on
    its back has no gait to score): mean COT over the others whose `cot` is
    non-empty (NaN if none), their median COT with its order-statistic 95 %
    interval (`median_interval`), and their mean vx. Mean of each torque
    column over all trials. Trial columns needed: design, ix, iz, ifx, ifz,
    r_v, cot and the eight mean_abs_torque_* columns; `flipped`, `mean_vx` and
    `r_v_yaw_exact` are used where present (without `flipped`, n_flipped is
    NaN and no trial is left out; without `r_v_yaw_exact`, its cell mean is
    NaN).
    """
    path = Path(trials_csv)
    return maps_from_rows(_read_rows(path), str(table_path(path)))


def maps_from_rows(rows: list[dict], path: str) -> PerformanceMap:
    """`maps_from_trials` of trial rows already read (`path` names their table in errors and in meta)."""
    if not rows:
        raise ValueError(f"{path}: the trials table has no rows")
    missing = {"design", "ix", "iz", "ifx", "ifz", "r_v", "cot", *TORQUE_COLUMNS} - set(rows[0])
    if missing:
        raise ValueError(f"{path}: missing column(s) {sorted(missing)}")
    keys = np.array([[_design_index(r["design"])] + [int(r[k]) for k in ("ix", "iz", "ifx", "ifz")] for r in rows])
    rv = np.array([float(r["r_v"]) for r in rows])
    flipped = _flags(rows, "flipped")
    kept = np.ones(len(rows), bool) if flipped is None else ~flipped
    cot = np.where(kept, [_float(r["cot"]) for r in rows], np.nan)
    vx = np.where(kept, [_float(r.get("mean_vx")) for r in rows], np.nan)
    tau = np.array([[float(r[k]) for k in TORQUE_COLUMNS] for r in rows])
    rv_yaw_exact = np.array([_float(r.get("r_v_yaw_exact")) for r in rows])
    cells, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.ravel()
    n = np.bincount(inv).astype(int)
    mean_rv = np.bincount(inv, rv) / n
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.bincount(inv, (rv - mean_rv[inv]) ** 2) / (n - 1)
        std = np.where(n > 1, np.sqrt(var), np.nan)
        counted = np.isfinite(cot)
        n_cot = np.bincount(inv, counted.astype(float)).astype(int)
        mean_cot = np.where(n_cot > 0, np.bincount(inv, np.where(counted, cot, 0.0)) / n_cot, np.nan)
        moving = np.isfinite(vx)
        n_vx = np.bincount(inv, moving.astype(float))
        mean_vx = np.where(n_vx > 0, np.bincount(inv, np.where(moving, vx, 0.0)) / n_vx, np.nan)
    medians = _cell_medians(cot, inv, len(cells))
    n_flipped = np.full(len(cells), np.nan) if flipped is None else np.bincount(inv, flipped.astype(float))
    mean_tau = np.stack([np.bincount(inv, tau[:, j]) / n for j in range(8)], axis=1)
    mean_rv_yaw_exact = np.bincount(inv, rv_yaw_exact) / n  # NaN for a cell with any trial lacking it
    return PerformanceMap(cells[:, 0], cells[:, 1:], mean_rv, mean_cot, mean_tau, n, n_cot, std, t_halfwidth(std, n),
                          source="ours", meta={"path": path, "n_trial_rows": len(rows)},
                          cot_median=medians[:, 0], cot_ci95_low=medians[:, 1], cot_ci95_high=medians[:, 2],
                          n_flipped=n_flipped, mean_vx_m_per_s=mean_vx, velocity_reward_yaw_exact=mean_rv_yaw_exact)


def sweep_meta(path: str | Path) -> tuple[Path, dict | None]:
    """(path, contents) of the evaluation sweep's meta.json beside our maps: in `path` when it is a folder, else
    beside the file; contents None where there is none."""
    p = Path(path)
    meta = (p if p.is_dir() else p.parent) / "meta.json"
    return meta, (json.loads(meta.read_text()) if meta.is_file() else None)


def load_maps_dir(results_dir: str | Path, source: str = "ours") -> PerformanceMap:
    """Our maps from a folder: DIR/maps.csv if present, else aggregated from DIR/trials.csv (or that file itself);
    either may be stored as .csv.gz (`tables`). The sweep's meta.json beside them, where there is one, gives
    meta["cot_gate"] and meta["power_sampling"] ("substep_mean" for a sweep older than the choice), and
    "cot_regated_from" / "power_regated_from" for a re-counted sweep."""
    p = Path(results_dir)
    if p.is_file():
        pmap = maps_from_trials(p) if p.name.startswith("trials") else load_maps(p, source)
    elif table_exists(p / "maps.csv"):
        pmap = load_maps(p / "maps.csv", source)
    elif table_exists(p / "trials.csv"):
        pmap = maps_from_trials(p / "trials.csv")
    else:
        raise FileNotFoundError(f"{p}: neither maps.csv nor trials.csv found (run the evaluation first)")
    _, meta = sweep_meta(p)
    if meta is not None:
        config = meta.get("config") or {}
        pmap.meta["cot_gate"] = config.get("cot_gate")
        pmap.meta["power_sampling"] = config.get("power_sampling", "substep_mean")
        for key in ("cot_regated_from", "power_regated_from"):
            if key in meta:
                pmap.meta[key] = meta[key]
    return pmap


def _fmt(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:.6f}"


def save_maps(pmap: PerformanceMap, path: str | Path, extra: bool = True) -> Path:
    """Write MAP_COLUMNS (the paper's file layout), then EXTRA_COLUMNS unless extra=False."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = MAP_COLUMNS + (EXTRA_COLUMNS if extra else ())

    def row(i: int) -> dict:
        values = [int(pmap.design[i]), *map(int, pmap.cell[i]),
                  f"{pmap.px_m[i]:g}", f"{pmap.pz_m[i]:g}", f"{pmap.fx_n[i]:g}", f"{pmap.fz_n[i]:g}",
                  _fmt(pmap.velocity_reward[i]), _fmt(pmap.cot[i]), *map(_fmt, pmap.mean_abs_torque_nm[i])]
        if extra:
            flips = pmap.n_flipped[i]
            values += [int(pmap.n_trials[i]), int(pmap.n_cot_trials[i]), _fmt(pmap.velocity_reward_std[i]),
                       _fmt(pmap.velocity_reward_ci95[i]), _fmt(pmap.velocity_reward_ci95_low[i]),
                       _fmt(pmap.velocity_reward_ci95_high[i]), _fmt(pmap.cot_median[i]), _fmt(pmap.cot_ci95_low[i]),
                       _fmt(pmap.cot_ci95_high[i]), int(flips) if math.isfinite(flips) else "",
                       _fmt(pmap.mean_vx_m_per_s[i]), _fmt(pmap.velocity_reward_yaw_exact[i])]
        return dict(zip(columns, values, strict=True))

    return write_table(path, (row(i) for i in range(len(pmap))), columns)
