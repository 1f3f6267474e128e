"""Ship a training run's latest checkpoint: the deployable policy, one resumable copy, a curve, start cells.

Writes the deployable policy file (`legrepurpose/data/shipped/policy.pt`, or --policy-out), makes
results/policy/run/ the one resumable copy of the run (its files and latest checkpoint), draws the
training and coverage curves, writes what holds coverage back (coverage_limits.md) and compares the
policy with zero action on the start cells. Then (with --hardware)
runs the paper's experiment against the virtual robot for designs 2, 8 and 11 with the shipped policy,
into results/hardware/virtual/, keeps one example trial folder per design (trials.csv has every trial)
and draws Fig. 9, Fig. 10 and Table II from those logs.
"""

import argparse
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(*cmd):
    print("$", " ".join(str(c) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], check=True, cwd=REPO)


if __name__ == "__main__":
    from legrepurpose.analysis.report import (
        command_following,
        format_budget,
        format_comparison,
        format_following,
        ship_checkpoint,
        start_cell_comparison,
        tracking_budget,
        write_coverage_limits,
    )
    from legrepurpose.hardware.experiment import prune_trial_logs

    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--run", default=str(REPO / "runs" / "laptop"))
    p.add_argument("--out", default=str(REPO / "results" / "policy"))
    p.add_argument("--policy-out", default=None,
                   help="deployable policy file (default: the package's, legrepurpose/data/shipped/policy.pt)")
    p.add_argument("--trials", type=int, default=8, help="trials per start cell")
    p.add_argument("--hardware", action="store_true", help="also run the virtual-robot experiment")
    p.add_argument("--hardware-trials", type=int, default=3)
    args = p.parse_args()
    out = Path(args.out)
    policy_file = ship_checkpoint(args.run, out, args.policy_out)
    print(f"shipped {policy_file}")
    policy = "shipped" if args.policy_out is None else policy_file  # results then name the package's policy
    py, cli = sys.executable, [sys.executable, "-m", "legrepurpose.cli"]
    run(py, REPO / "paper_figures" / "training_curve.py", "--results", out / "run", "--out", out / "training_curve.png")
    run(py, REPO / "paper_figures" / "coverage_curve.py", "--results", out / "run", "--out", out / "coverage_curve.png")
    print(write_coverage_limits(out / "run", out).read_text())
    import shutil

    for name, pol in (("policy", policy), ("zero", "zero")):
        target = out / f"eval_start_{name}"
        # Both sweeps are run anew: a new policy needs a new sweep, and the zero-action baseline changes with the
        # model's code, which a sweep's arguments do not record (a minute on two cores).
        if target.exists():
            shutil.rmtree(target)
        run(*cli, "evaluate", "--policy", pol, "--cells", "start", "--trials", args.trials, "--out", target,
            "--batch-robots", 4 * args.trials, "--quiet")
    rows = start_cell_comparison(out / "eval_start_policy" / "trials.csv", out / "eval_start_zero" / "trials.csv")
    tables = {name: out / f"eval_start_{name}" / "trials.csv" for name in ("policy", "zero")}
    text = (format_comparison(rows) + "\n\nCommand following on the same trials:\n\n"
            + "\n".join(f"- {format_following(name, command_following(t))}" for name, t in tables.items())
            + "\n\nWhere the velocity reward goes (r_v is scored per step; steady: as if each trial's speeds were "
            "steady at their means):\n\n"
            + "\n".join(f"- {format_budget(name, tracking_budget(t))}" for name, t in tables.items()))
    (out / "start_cells.md").write_text(text + "\n")
    print(text)
    if args.hardware:
        hw = REPO / "results" / "hardware" / "virtual"
        for d in (2, 8, 11):
            if (hw / f"design_{d}").exists():
                shutil.rmtree(hw / f"design_{d}")  # the experiment resumes a folder: start it over for the new policy
            run(*cli, "experiment", "--virtual", "--lockstep", "--design", d, "--policy", policy,
                "--trials", args.hardware_trials, "--out", hw / f"design_{d}")
            removed = prune_trial_logs(hw / f"design_{d}")
            print(f"design {d}: kept one example trial folder, removed {removed} (trials.csv keeps every trial)")
        run(py, REPO / "paper_figures" / "fig9_real_speed.py", "--results", hw, "--out", hw / "fig9_speed.png")
        run(py, REPO / "paper_figures" / "fig10_real_cot.py", "--results", hw, "--out", hw / "fig10_cot.png")
        run(py, REPO / "paper_figures" / "table2_sim_vs_real.py", "--results", hw, "--sim-source", "paper",
            "--out", hw / "table2_paper_sim_vs_virtual.png")
        run(py, REPO / "paper_figures" / "table2_sim_vs_real.py", "--results", hw, "--sim", out / "eval_start_policy",
            "--out", hw / "table2_our_start_cells_vs_virtual.png")
