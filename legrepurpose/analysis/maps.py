"""Performance maps: per design and force cell, the mean velocity reward, COT and servo torques.

A map covers the study's 3 x 3 x 8 x 8 force-application grid (paper II-B.2):
cell indices (ix, iz, ifx, ifz) give the application point p = [px, pz] and
the force f = [fx, fz] at the cell centres below. Only cells that a design's
curriculum unlocked have a row. The velocity command always opposes fx, so
cells with fx < 0 (ifx <= 3) are forward locomotion (pulling or pushing a load
while walking forward) and ifx >= 4 backward (paper III-A).

Sources: the paper's reference maps (`load_paper_maps`, labelled "paper") and
our own evaluation, aggregated from one row per trial (`maps_from_trials`,
labelled "ours"). The analyses (`legrepurpose.analysis.map_analysis`) reproduce the
paper's Section III-A numbers on the reference data; they never mix the two sources.

Numpy, scipy and the csv module only: no torch, no pybullet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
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
EXTRA_COLUMNS = ("n_trials", "n_cot_trials", "velocity_reward_std", "velocity_reward_ci95")
"""Columns `save_maps` appends after MAP_COLUMNS (absent from the paper's file)."""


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

    def __post_init__(self) -> None:
        n = len(self.design)
        if self.cell.shape != (n, 4) or self.mean_abs_torque_nm.shape != (n, 8):
            raise ValueError(f"PerformanceMap: cell {self.cell.shape} / torque {self.mean_abs_torque_nm.shape} "
                             f"do not match {n} rows (expected ({n}, 4) and ({n}, 8))")
        for name in ("velocity_reward", "cot", "n_trials", "n_cot_trials", "velocity_reward_std",
                     "velocity_reward_ci95"):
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
    def designs(self) -> list[int]:
        """Design indices present, ascending."""
        return sorted(int(d) for d in np.unique(self.design))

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
                              self.velocity_reward_std[mask], self.velocity_reward_ci95[mask], self.source, self.meta)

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
    )


def load_paper_maps(path: str | Path | None = None) -> PerformanceMap:
    """The paper's reference maps (source 'paper'); default the package's copy."""
    return load_maps(paper_maps_path() if path is None else path, source="paper")


def maps_from_trials(trials_csv: str | Path) -> PerformanceMap:
    """Aggregate one-row-per-trial results into cells.

    Per (design, ix, iz, ifx, ifz): mean r_v, its sample std and 95 % CI
    half-width t(0.975, n-1) std / sqrt(n); mean COT over the trials whose
    `cot` is non-empty (NaN if none); mean of each torque column over all
    trials. Trial columns needed: design, ix, iz, ifx, ifz, r_v, cot and the
    eight mean_abs_torque_* columns.
    """
    path = Path(trials_csv)
    rows = _read_rows(path)
    missing = {"design", "ix", "iz", "ifx", "ifz", "r_v", "cot", *TORQUE_COLUMNS} - set(rows[0])
    if missing:
        raise ValueError(f"{path}: missing column(s) {sorted(missing)}")
    keys = np.array([[_design_index(r["design"])] + [int(r[k]) for k in ("ix", "iz", "ifx", "ifz")] for r in rows])
    rv = np.array([float(r["r_v"]) for r in rows])
    cot = np.array([_float(r["cot"]) for r in rows])
    tau = np.array([[float(r[k]) for k in TORQUE_COLUMNS] for r in rows])
    cells, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.ravel()
    n = np.bincount(inv).astype(int)
    mean_rv = np.bincount(inv, rv) / n
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.bincount(inv, (rv - mean_rv[inv]) ** 2) / (n - 1)
        std = np.where(n > 1, np.sqrt(var), np.nan)
        ci = np.where(n > 1, stats.t.ppf(0.975, np.maximum(n - 1, 1)) * std / np.sqrt(n), np.nan)
        counted = np.isfinite(cot)
        n_cot = np.bincount(inv, counted.astype(float)).astype(int)
        mean_cot = np.where(n_cot > 0, np.bincount(inv, np.where(counted, cot, 0.0)) / n_cot, np.nan)
    mean_tau = np.stack([np.bincount(inv, tau[:, j]) / n for j in range(8)], axis=1)
    return PerformanceMap(cells[:, 0], cells[:, 1:], mean_rv, mean_cot, mean_tau, n, n_cot, std, ci,
                          source="ours", meta={"path": str(table_path(path)), "n_trial_rows": len(rows)})


def load_maps_dir(results_dir: str | Path, source: str = "ours") -> PerformanceMap:
    """Our maps from a folder: DIR/maps.csv if present, else aggregated from DIR/trials.csv (or that file itself);
    either may be stored as .csv.gz (`tables`)."""
    p = Path(results_dir)
    if p.is_file():
        return maps_from_trials(p) if p.name.startswith("trials") else load_maps(p, source)
    if table_exists(p / "maps.csv"):
        return load_maps(p / "maps.csv", source)
    if table_exists(p / "trials.csv"):
        return maps_from_trials(p / "trials.csv")
    raise FileNotFoundError(f"{p}: neither maps.csv nor trials.csv found (run the evaluation first)")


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
            values += [int(pmap.n_trials[i]), int(pmap.n_cot_trials[i]), _fmt(pmap.velocity_reward_std[i]),
                       _fmt(pmap.velocity_reward_ci95[i])]
        return dict(zip(columns, values, strict=True))

    return write_table(path, (row(i) for i in range(len(pmap))), columns)
