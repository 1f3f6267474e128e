"""The trial folder that `deploy.run_trial` writes, and reading it back.

Four files: raw.bin (every byte received), telemetry.csv
(`TELEMETRY_COLUMNS`), commands.csv (`COMMAND_COLUMNS`) and meta.json
(replaced atomically). `TrialLog` holds the open files and flushes each row as
it is written, so a crash keeps what came before; `read_meta`,
`read_telemetry` and `trial_power_w` (the mean positive mechanical power of
the torque-on rows, `positive_power_w`, from which the experiment's COT
comes) read a finished or an interrupted folder. Standard library and numpy
only: no torch, no PyBullet.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from legrepurpose.hardware import protocol as p
from legrepurpose.tables import open_table

_VEC8 = tuple(range(p.N_JOINTS))
TELEMETRY_COLUMNS = ("t_us", *(f"q{i}" for i in _VEC8), *(f"dq{i}" for i in _VEC8),
                     *(f"current{i}" for i in _VEC8), "gyro_x", "gyro_y", "gyro_z",
                     "gravity_x", "gravity_y", "gravity_z", "battery_v", "status")
"""Columns of telemetry.csv (rad, rad/s, A, rad/s, unit vector, V, status bits)."""
COMMAND_COLUMNS = ("t_host_s", *(f"target{i}" for i in _VEC8))
"""Columns of commands.csv (s, rad)."""


def positive_power_w(current_a: np.ndarray, dq_rad_per_s: np.ndarray, kt_nm_per_a: np.ndarray) -> np.ndarray:
    """[n] positive mechanical power summed over servos: sum_j max(kt_j I_j dq_j, 0), W; inputs [n, 8]."""
    return np.maximum(np.asarray(kt_nm_per_a) * np.asarray(current_a) * np.asarray(dq_rad_per_s), 0.0).sum(-1)


def _fmt(v: float) -> str:
    return format(float(v), ".9g")  # 9 significant digits round-trip a float32


def _write_json(path: Path, data: dict) -> None:
    """Write atomically: a crash leaves the old file or the new one, never half of one."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


class TrialLog:
    """The open files of one trial folder; every row is flushed as it is written."""

    def __init__(self, out_dir: str | Path) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._raw = open(self.dir / "raw.bin", "wb", buffering=0)  # unbuffered: each chunk lands as it comes
        self._telemetry = open(self.dir / "telemetry.csv", "w", newline="")
        self._commands = open(self.dir / "commands.csv", "w", newline="")
        self._tw, self._cw = csv.writer(self._telemetry), csv.writer(self._commands)
        self._tw.writerow(TELEMETRY_COLUMNS)
        self._cw.writerow(COMMAND_COLUMNS)
        self._telemetry.flush()
        self._commands.flush()
        self.telemetry_rows = self.command_rows = 0

    def raw(self, data: bytes) -> None:
        """RobotLink's raw_sink (called on its reader thread)."""
        if not self._raw.closed:
            self._raw.write(data)

    def telemetry(self, t: p.Telemetry) -> None:
        self._tw.writerow([t.t_us, *map(_fmt, t.q_rad), *map(_fmt, t.dq_rad_per_s), *map(_fmt, t.current_a),
                           *map(_fmt, t.gyro_rad_per_s), *map(_fmt, t.gravity), _fmt(t.battery_v), t.status])
        self._telemetry.flush()
        self.telemetry_rows += 1

    def command(self, t_host_s: float, targets: np.ndarray) -> None:
        self._cw.writerow([f"{t_host_s:.6f}", *map(_fmt, targets)])
        self._commands.flush()
        self.command_rows += 1

    def meta(self, meta: dict) -> None:
        _write_json(self.dir / "meta.json", meta)

    def close(self) -> None:
        for f in (self._raw, self._telemetry, self._commands):
            f.close()


# --- reading a trial folder back ---


def read_meta(trial_dir: str | Path) -> dict:
    """The trial's meta.json."""
    return json.loads((Path(trial_dir) / "meta.json").read_text())


def read_telemetry(trial_dir: str | Path) -> dict[str, np.ndarray]:
    """telemetry.csv as column arrays (t_us and status as int)."""
    with open_table(Path(trial_dir) / "telemetry.csv") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = [r for r in reader if len(r) == len(header)]
    data = np.array(rows, dtype=np.float64).reshape(-1, len(header))
    cols = {name: data[:, i] for i, name in enumerate(header)}
    cols["t_us"], cols["status"] = cols["t_us"].astype(np.int64), cols["status"].astype(np.int64)
    return cols


def trial_power_w(trial_dir: str | Path) -> float:
    """Mean positive mechanical power (W) over the trial's torque-on telemetry rows; NaN if there are none.

    Power per row = sum over servos of max(kt x current x joint velocity, 0), kt from meta.json (INFO).
    """
    cols = read_telemetry(trial_dir)
    kt = read_meta(trial_dir).get("torque_constants_nm_per_a") or [math.nan] * p.N_JOINTS
    on = (cols["status"] & p.STATUS_TORQUE_ENABLED) != 0
    if not on.any():
        return math.nan
    current = np.stack([cols[f"current{i}"] for i in _VEC8], -1)[on]
    dq = np.stack([cols[f"dq{i}"] for i in _VEC8], -1)[on]
    return float(positive_power_w(current, dq, np.asarray(kt, dtype=float)).mean())
