"""The real-world validation of paper Section II-C.2: an operator-guided series of logged trials, one row each.

For one design: v_cmd = [+-0.2 m/s, 0], a box dragged behind the robot on a
level string through the body centre (pull |f_x| in 0, 1, 2, 3 N) and a
payload strapped on (f_z in 0, -2 N), at p = 0; 3 trials of 5 s per
condition. Before each trial the operator sets the condition up and presses
Enter; after it they type the tape-measured distance (m) and the stopwatch
time (s). Each trial is a `deploy.run_trial` folder; `trials.csv` gathers
one row per trial (`TRIALS_COLUMNS`) and a rerun skips the trials already in
it, so an interrupted series resumes where it stopped.

Force signs: the policy's f_x is the load on the robot in its heading frame,
and the study always commands v_x against it. The box trails the robot, so
its drag opposes the motion: walking forward (v_x = +0.2) it pulls backward,
f_x = -|f|; walking backward (v_x = -0.2) it is tied on the front and
f_x = +|f|. So `Condition.fx_n = -direction x pull_n`.

Measurements come from the operator (`ask`), from an answers file (scripted
runs: `load_answers`) or, for a virtual robot run in this process, from its
true displacement and torque-on time (`virtual_robot=`: the honest stand-in
for the tape and the stopwatch); the row's `measured_by` says which, and its
`virtual` flag marks any run on a virtual robot. `experiment.json` lists each
session's settings (policy, port, trial length, how measurements were made).
"""

from __future__ import annotations

import csv
import datetime
import json
import math
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from legrepurpose.hardware.deploy import TrialAborted, run_trial
from legrepurpose.hardware.host_policy import resolve_policy
from legrepurpose.hardware.trial_log import trial_power_w
from legrepurpose.robot.design import GRAVITY_M_PER_S2, get_design
from legrepurpose.tables import open_table, read_table, table_exists
from legrepurpose.task.metrics import cost_of_transport

COMMAND_SPEED_M_PER_S = 0.2
"""|v_x| commanded in every trial."""
PULL_FORCES_N = (0.0, 1.0, 2.0, 3.0)
"""Drag of the box, |f_x|, N."""
PAYLOAD_FORCES_N = (0.0, -2.0)
"""Vertical load f_z, N (negative: a payload's weight)."""
DIRECTIONS = (1, -1)
"""+1 forward, -1 backward."""
TRIALS_PER_CONDITION = 3
TRIAL_DURATION_S = 5.0
DISTANCE_RANGE_M = (0.0, 10.0)
"""Allowed tape-measured distance, m (inclusive)."""
TIME_RANGE_S = (0.0, 60.0)
"""Allowed stopwatch time, s (exclusive of 0)."""
TRIALS_COLUMNS = ("design", "condition", "direction", "vx_cmd_m_per_s", "fx_n", "fz_n", "trial", "distance_m",
                  "time_s", "speed_m_per_s", "power_w", "cot", "log_dir", "virtual", "measured_by")
"""Columns of trials.csv (power_w: mean positive mechanical power over the torque-on telemetry, W;
cot = power / (m g speed) with m the robot's mass, payload excluded: `metrics.cost_of_transport`, the simulation's
COT, empty where the robot did not move or the power is unknown)."""


@dataclass(frozen=True)
class Condition:
    """One loading condition: direction of walking, the box's drag and the payload."""

    direction: int
    """+1 forward (v_x = +0.2 m/s), -1 backward."""
    pull_n: float
    """Magnitude of the box's drag, N (>= 0)."""
    fz_n: float
    """Vertical load, N (negative: payload)."""

    @property
    def vx_m_per_s(self) -> float:
        return COMMAND_SPEED_M_PER_S * self.direction

    @property
    def fx_n(self) -> float:
        """Heading-frame f_x on the robot: the trailing box pulls against the motion."""
        return -self.direction * self.pull_n + 0.0  # + 0.0: no -0.0 in the logs

    @property
    def id(self) -> str:
        return f"{'fwd' if self.direction > 0 else 'bwd'}_pull{self.pull_n:g}N_fz{self.fz_n:g}N"

    def setup_text(self) -> str:
        """What the operator has to prepare."""
        walk = "forward (+x)" if self.direction > 0 else "backward (-x)"
        side = "behind it (rear)" if self.direction > 0 else "in front of it (it walks backward)"
        box = (f"tie the box {side} with a level string through the body centre, weighted for {self.pull_n:g} N "
               "of drag" if self.pull_n else "no box")
        payload = (f"strap {-self.fz_n:g} N ({-self.fz_n / GRAVITY_M_PER_S2 * 1000:.0f} g) onto the body centre"
                   if self.fz_n else "no payload")
        return f"walk {walk} at {COMMAND_SPEED_M_PER_S} m/s; {box}; {payload}; robot on the start mark"


def paper_conditions() -> list[Condition]:
    """The 16 conditions in the order run: payload, then pull, then direction (fewest changes of the set-up)."""
    return [Condition(d, f, fz) for fz in PAYLOAD_FORCES_N for f in PULL_FORCES_N for d in DIRECTIONS]


# --- measurements ---


def parse_measurement(name: str, text, lo: float, hi: float, unit: str, lo_inclusive: bool = True) -> float:
    """`text` as a float in the allowed range, else ValueError naming `name` and the range."""
    rule = f"{name} must be a number in {'[' if lo_inclusive else '('}{lo:g}, {hi:g}] {unit}"
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{rule}; got {text!r}") from None
    if not math.isfinite(value) or value > hi or value < lo or (value == lo and not lo_inclusive):
        raise ValueError(f"{rule}; got {text!r}")
    return value


def parse_distance(text) -> float:
    return parse_measurement("distance_m", text, *DISTANCE_RANGE_M, "m")


def parse_time(text) -> float:
    return parse_measurement("time_s", text, *TIME_RANGE_S, "s", lo_inclusive=False)


def ask_until_valid(ask: Callable[[str], str], prompt: str, parse: Callable[[str], float],
                    print_fn: Callable[[str], None] = print) -> float:
    """Ask until `parse` accepts the answer; each refusal prints its message (field and allowed range)."""
    while True:
        reply = ask(prompt)
        try:
            return parse(reply.strip())
        except ValueError as e:
            print_fn(f"  {e}; try again")


class Answers:
    """Distances and times of scripted trials, keyed by (condition id, trial) or by position in the schedule."""

    def __init__(self, entries: list[dict], source: str = "answers") -> None:
        self.source = source
        self._keyed, self._positional = {}, []
        for i, e in enumerate(entries):
            if "distance_m" not in e or "time_s" not in e:
                raise ValueError(f"{source}: entry {i} needs distance_m and time_s; got {sorted(e)}")
            if e.get("condition") not in (None, "") and e.get("trial") not in (None, ""):
                self._keyed[(str(e["condition"]), int(e["trial"]))] = e
            else:
                self._positional.append(e)

    def lookup(self, condition_id: str, trial: int, position: int) -> tuple[float, float] | None:
        """(distance_m, time_s) of one trial, validated; None when the file has no entry for it."""
        entry = self._keyed.get((condition_id, trial))
        if entry is None and position < len(self._positional):
            entry = self._positional[position]
        if entry is None:
            return None
        try:
            return parse_distance(entry["distance_m"]), parse_time(entry["time_s"])
        except ValueError as e:
            raise ValueError(f"{self.source}, condition {condition_id} trial {trial}: {e}") from None


def load_answers(path: str | Path) -> Answers:
    """Answers from JSON (a list of {condition, trial, distance_m, time_s}, or {"trials": [...]}) or CSV
    (columns distance_m, time_s, optionally condition and trial). Entries without condition and trial are
    taken in schedule order."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        data = json.loads(path.read_text())
        entries = data.get("trials", []) if isinstance(data, dict) else data
        if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
            raise ValueError(f"{path}: expected a list of objects (or {{'trials': [...]}})")
    else:
        entries = read_table(path)
    return Answers(entries, str(path))


# --- trials.csv ---


def read_trials(path: str | Path) -> list[dict]:
    """Rows of one trials.csv as dicts of strings (empty list if the file does not exist)."""
    path = Path(path)
    if not table_exists(path):
        return []
    with open_table(path) as f:
        reader = csv.DictReader(f)
        missing = set(TRIALS_COLUMNS) - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"{path}: not a trials.csv of this version, missing column(s) {sorted(missing)}")
        return list(reader)


def _append_row(path: Path, row: dict) -> None:
    """Append one trial's row (the header first in a new file): the table grows trial by trial, so an interrupted
    series keeps every trial it finished."""
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=TRIALS_COLUMNS)
        if new:
            w.writeheader()
        w.writerow(row)
        f.flush()


def _fmt(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:.6g}"


def _record_session(path: Path, session: dict, print_fn) -> None:
    """Append this run's settings to experiment.json; warn when a resumed series changes policy or trial length."""
    sessions = json.loads(path.read_text())["sessions"] if path.exists() else []
    for key in ("design", "policy", "duration_s"):
        earlier = {str(s[key]) for s in sessions}
        if earlier and earlier != {str(session[key])}:
            print_fn(f"warning: {key} = {session[key]!r} differs from earlier sessions of this series "
                     f"({sorted(earlier)})")
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"sessions": [*sessions, session]}, indent=2) + "\n")
    os.replace(tmp, path)


def check_series(out_dir: str | Path, design: int, duration_s: float) -> None:
    """ValueError unless `out_dir` is new or a series of this design and trial length: resuming a series of another
    design or duration into it would mix two experiments in one trials.csv."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"experiment: --out {out} is a file; a series folder is expected")
    path = out / "experiment.json"
    try:
        sessions = json.loads(path.read_text())["sessions"] if path.exists() else []
        earlier = {(int(s["design"]), float(s["duration_s"])) for s in sessions}
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"experiment: {path} is not a series record ({type(e).__name__}: {e})") from None
    earlier |= {(int(r["design"]), None) for r in read_trials(out / "trials.csv")}
    designs = sorted({d for d, _ in earlier})
    durations = sorted({t for _, t in earlier if t is not None})
    if designs and designs != [design]:
        raise ValueError(f"experiment: {out} holds a series of design {', '.join(map(str, designs))}; design {design} "
                         "needs another --out")
    if durations and durations != [float(duration_s)]:
        raise ValueError(f"experiment: {out} holds a series of {', '.join(f'{t:g}' for t in durations)} s trials; "
                         f"--duration {duration_s:g} needs another --out (or the series' own duration)")


def _fresh_dir(base: Path) -> Path:
    """`base`, or base_retryN when an aborted attempt already used it."""
    if not base.exists():
        return base
    n = 1
    while base.with_name(f"{base.name}_retry{n}").exists():
        n += 1
    return base.with_name(f"{base.name}_retry{n}")


@dataclass(frozen=True)
class ExperimentResult:
    """How far a run of the series got."""

    trials_csv: Path
    rows_written: int
    """Trials run and recorded by this call."""
    skipped: int
    """Trials already in trials.csv (resumed past)."""
    remaining: int
    """Trials of the series still missing from trials.csv."""


def run_experiment(port_url: str, design: int, policy, out_dir: str | Path, answers=None, ask=input, *,
                   trials: int = TRIALS_PER_CONDITION, duration_s: float = TRIAL_DURATION_S,
                   conditions: list[Condition] | None = None, virtual_robot=None,
                   print_fn: Callable[[str], None] = print) -> ExperimentResult:
    """Walk through the series (see the module docstring); returns how far it got.

    answers: an `Answers`, a path to one, or None (ask the operator). virtual_robot: a started
    `VirtualRobot` in this process whose load is set for each condition and whose true displacement
    and torque-on time are the measurements unless answers are given. `ask` is only called for an
    operator-run series. Quitting ('q' at a set-up prompt) returns; KeyboardInterrupt propagates
    after the running trial has stopped the robot.
    """
    if not (isinstance(trials, int) and trials >= 1):
        raise ValueError(f"trials must be an integer >= 1; got {trials!r}")
    get_design(design)  # DesignError names the allowed range
    check_series(out_dir, design, duration_s)
    answers = load_answers(answers) if isinstance(answers, (str, Path)) else answers
    policy_fn = resolve_policy(policy)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trials_csv = out / "trials.csv"
    done = {(int(r["design"]), r["condition"], int(r["trial"])) for r in read_trials(trials_csv)}
    _record_session(out / "experiment.json", {
        "design": design, "policy": policy_fn.label, "port": port_url, "trials_per_condition": trials,
        "duration_s": duration_s, "virtual_robot_in_process": virtual_robot is not None,
        "measured_by": "answers file" if answers is not None else "virtual robot" if virtual_robot else "operator",
        "start_time": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }, print_fn)
    schedule = [(c, k) for c in (conditions or paper_conditions()) for k in range(1, trials + 1)]
    scripted = answers is not None or virtual_robot is not None
    written = skipped = 0
    warned = False
    for position, (cond, k) in enumerate(schedule):
        if (design, cond.id, k) in done:
            skipped += 1
            continue
        answer = answers.lookup(cond.id, k, position) if answers is not None else None
        if answers is not None and answer is None:
            print_fn(f"{answers.source} has no entry for {cond.id} trial {k}: stopping here; rerun to resume")
            break
        print_fn(f"[{position + 1}/{len(schedule)}] design {design}, {cond.id}, trial {k}: {cond.setup_text()}")
        if virtual_robot is not None:
            virtual_robot.set_load(cond.fx_n, cond.fz_n)
        if not scripted and ask("  set up, then press Enter to start (q to quit) ").strip().lower() == "q":
            break
        result = _run_one(port_url, design, policy_fn, cond, k, duration_s, out, scripted, ask, print_fn)
        if result is None:
            break
        if result.virtual and virtual_robot is None and not warned:
            print_fn("  warning: this robot is a virtual robot in another process; its load is its own "
                     "--fx/--fz, not the condition's")
            warned = True
        distance, time_s, measured_by = _measure(answer, virtual_robot, cond.direction, ask, print_fn)
        row = _trial_row(design, cond, k, distance, time_s, result, out, virtual_robot is not None, measured_by)
        _append_row(trials_csv, row)
        written += 1
        print_fn(f"  speed {row['speed_m_per_s']} m/s, power {row['power_w']} W, COT {row['cot']} ({measured_by})")
    remaining = len(schedule) - skipped - written
    if remaining:
        print_fn(f"{remaining} trial(s) of the series remain; run the same command again to resume")
    return ExperimentResult(trials_csv, written, skipped, remaining)


def _trial_row(design: int, cond: Condition, k: int, distance: float, time_s: float, result, out: Path,
               in_process_virtual: bool, measured_by: str) -> dict:
    """One row of trials.csv: the measurements, the power from the trial's telemetry and the COT."""
    power = trial_power_w(result.out_dir)
    speed = distance / time_s
    return {
        "design": design, "condition": cond.id, "direction": cond.direction, "vx_cmd_m_per_s": cond.vx_m_per_s,
        "fx_n": cond.fx_n, "fz_n": cond.fz_n, "trial": k, "distance_m": _fmt(distance), "time_s": _fmt(time_s),
        "speed_m_per_s": _fmt(speed), "power_w": _fmt(power),
        "cot": _fmt(cost_of_transport(power, get_design(design).total_mass_kg, speed)),
        "log_dir": str(result.out_dir.relative_to(out)), "virtual": bool(result.virtual) or in_process_virtual,
        "measured_by": measured_by,
    }


def _run_one(port_url, design, policy_fn, cond: Condition, k: int, duration_s: float, out: Path, scripted: bool,
             ask, print_fn):
    """Run one trial, offering the operator a retry when it aborts; None if they quit. Scripted runs raise."""
    while True:
        log_dir = _fresh_dir(out / f"design{design}" / cond.id / f"trial{k}")
        try:
            return run_trial(port_url, design, policy_fn, cond.vx_m_per_s, 0.0, cond.fx_n, cond.fz_n, duration_s,
                             log_dir, condition={"id": cond.id, "trial": k, "direction": cond.direction,
                                                 "pull_n": cond.pull_n, "fz_n": cond.fz_n})
        except TrialAborted as e:
            if scripted:
                raise
            print_fn(f"  {e}")
            if ask("  Enter to retry this trial, q to quit ").strip().lower() == "q":
                return None


def _measure(answer, virtual_robot, direction: int, ask, print_fn) -> tuple[float, float, str]:
    """(distance_m, time_s, measured_by) of the trial just run."""
    if answer is not None:
        return answer[0], answer[1], "answers file"
    if virtual_robot is not None:
        run = virtual_robot.last_run()
        progress = run.progress_m(direction)
        if progress < run.distance_m - 0.005:
            print_fn(f"  the virtual robot moved {run.distance_m:.3f} m but gained only {progress:.3f} m "
                     "along the commanded direction; recording the latter")
        return progress, run.time_s, "virtual robot displacement"
    distance = ask_until_valid(ask, "  tape-measured distance (m): ", parse_distance, print_fn)
    time_s = ask_until_valid(ask, "  elapsed time (s): ", parse_time, print_fn)
    return distance, time_s, "operator"


def prune_trial_logs(out_dir: str | Path, keep: int = 1) -> int:
    """Keep the trial folders of the first `keep` rows of out_dir/trials.csv and delete the other trial folders of
    the series; returns how many were deleted.

    The figures and Table II read trials.csv alone (one row per trial: condition, speed, power, COT), so a kept
    series stays complete for them; the kept folders are full examples (raw bytes, telemetry, commands, meta).
    Folders that no row names (aborted attempts) go too. The rows' `log_dir` keeps naming every trial's folder.
    """
    out = Path(out_dir)
    rows = read_trials(out / "trials.csv")
    if not rows:
        raise ValueError(f"{out}: no trials.csv rows; nothing says which trial folders belong to the series")
    kept = {(out / r["log_dir"]).resolve() for r in rows[:keep]}
    removed = 0
    for folder in sorted(out.glob("design*/*/trial*")):
        if folder.is_dir() and folder.resolve() not in kept:
            shutil.rmtree(folder)
            removed += 1
    for cond in sorted(out.glob("design*/*")):
        if cond.is_dir() and not any(cond.iterdir()):
            cond.rmdir()
    return removed


# --- reading results back (the figure scripts) ---


def load_trials(results_dir: str | Path) -> list[dict]:
    """Every row of every trials.csv under `results_dir` (recursively), typed; `source` names the file."""
    rows = []
    for path in sorted(Path(results_dir).glob("**/trials.csv")):
        for r in read_trials(path):
            rows.append({
                "design": int(r["design"]), "condition": r["condition"], "direction": int(r["direction"]),
                "fx_n": float(r["fx_n"]), "fz_n": float(r["fz_n"]), "pull_n": abs(float(r["fx_n"])),
                "trial": int(r["trial"]), "distance_m": _float(r["distance_m"]), "time_s": _float(r["time_s"]),
                "speed_m_per_s": _float(r["speed_m_per_s"]),
                "power_w": _float(r["power_w"]), "cot": _float(r["cot"]),
                "virtual": r["virtual"].strip().lower() == "true", "source": str(path),
            })
    return rows


def _float(text: str) -> float:
    return float(text) if text not in (None, "") else math.nan


def condition_summary(rows: list[dict], field: str) -> list[dict]:
    """Per (design, direction, pull, fz): mean, min, max and count of `field` over the trials (NaNs left out)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["design"], r["direction"], r["pull_n"], r["fz_n"]), []).append(r)
    out = []
    for (design, direction, pull, fz), rs in sorted(groups.items()):
        v = np.array([r[field] for r in rs], dtype=float)
        v = v[np.isfinite(v)]
        out.append({"design": design, "direction": direction, "pull_n": pull, "fz_n": fz, "n": len(v),
                    "mean": float(v.mean()) if len(v) else math.nan, "min": float(v.min()) if len(v) else math.nan,
                    "max": float(v.max()) if len(v) else math.nan, "virtual": any(r["virtual"] for r in rs)})
    return out


def virtual_label(rows: list[dict]) -> str:
    """The title mark of a figure from these rows: '' for hardware only, else it says the data are simulated."""
    flags = {r["virtual"] for r in rows}
    if flags == {True}:
        return "virtual robot (simulation), not hardware"
    if True in flags:
        return "includes virtual robot (simulation) runs, not hardware"
    return ""
