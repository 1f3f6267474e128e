"""Make the performance maps of a policy and everything drawn from them, then put them in place.

1. The evaluation sweep (`legrepurpose evaluate`) into a work folder, resumable: run the same command again after
   an interruption and it goes on from the designs already finished.
2. The report and the agreement with the paper's maps (`legrepurpose analyze --against paper`, with the training
   exposure from --run where given), and Fig. 5-8, in the work folder.
3. Only when all of that has finished: copies them into --out (its README.md is left alone) and, with
   --package, maps.csv into the package (`legrepurpose/data/shipped/maps.csv`, what `select` reads).

So --out always holds one complete set, from one sweep. The shipped maps:

    python scripts/make_maps.py --policy shipped --run results/policy/run --trials 32 --jobs 2 --package
"""

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIGURES = ("fig5_design0_velocity", "fig6_velocity_all", "fig7_cot_all", "fig8_leg_pairs")
OUTPUTS = ("maps.csv", "meta.json", "trials.csv", "trials.csv.gz", "analysis.txt", "design_totals.csv",
           "design_gait.csv", "symmetric_parent_prediction.csv", "agreement.md", "agreement.json",
           *(f"{f}.png" for f in FIGURES))
"""What a finished work folder gives --out (those that exist; a trials table is one of the two forms)."""


def run(*cmd, cwd=REPO):
    print("$", " ".join(str(c) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], check=True, cwd=cwd)


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text}")
    return value


def default_work(policy: str) -> Path:
    """results/tmp/maps_<first 12 hex of the policy file's sha256> (git-ignored), so a sweep of another policy
    never resumes this one's."""
    from legrepurpose.rl.policy_file import read_policy_file
    from legrepurpose.runinfo import file_sha256

    path, _ = read_policy_file(policy)
    return REPO / "results" / "tmp" / f"maps_{file_sha256(path)[:12]}"


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="shipped", help="'shipped' or a policy file")
    p.add_argument("--run", help="training run folder whose latest checkpoint is this policy (exposure section)")
    p.add_argument("--out", default=str(REPO / "results" / "maps"))
    p.add_argument("--work", help="sweep folder (default: results/tmp/maps_<policy sha256>)")
    p.add_argument("--trials", type=positive_int, default=32, help="trials per cell")
    p.add_argument("--jobs", type=positive_int, default=2)
    p.add_argument("--batch-robots", type=positive_int, default=64)
    p.add_argument("--cells", choices=("unlocked", "all", "start"), default="unlocked")
    p.add_argument("--designs", nargs="+", help="designs (default: all 15)")
    p.add_argument("--seconds", type=float, help="trial length (default: the sweep's 2 s)")
    p.add_argument("--package", action="store_true", help="also copy maps.csv into the package (what select reads)")
    args = p.parse_args()
    if args.package and (args.designs or args.cells != "unlocked"):
        p.error("--package wants the maps of every design over its unlocked cells (no --designs, --cells unlocked)")
    work = Path(args.work) if args.work else default_work(args.policy)
    out = Path(args.out)
    cli = [sys.executable, "-m", "legrepurpose.cli"]
    sweep = [*cli, "evaluate", "--policy", args.policy, "--cells", args.cells, "--trials", args.trials,
             "--jobs", args.jobs, "--batch-robots", args.batch_robots, "--out", work, "--quiet"]
    if args.designs:
        sweep += ["--designs", *args.designs]
    if args.seconds is not None:
        sweep += ["--seconds", args.seconds]
    run(*sweep)
    # from inside the work folder, so the report names its maps as `maps.csv`, beside it wherever it is copied
    analyze = [*cli, "analyze", "--maps", ".", "--against", "paper", "--out", "."]
    run(*analyze, *(["--run", Path(args.run).resolve()] if args.run else []), cwd=work)
    for fig in FIGURES:
        run(sys.executable, REPO / "paper_figures" / f"{fig}.py", "--results", work, "--out", work / f"{fig}.png")
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("trials.csv", "trials.csv.gz"):  # one trials table, of this sweep
        (out / stale).unlink(missing_ok=True)
    copied = [name for name in OUTPUTS if (work / name).exists()]
    for name in copied:
        shutil.copy2(work / name, out / name)
    print(f"copied {len(copied)} files from {work} to {out}")
    if args.package:
        target = REPO / "legrepurpose" / "data" / "shipped" / "maps.csv"
        shutil.copy2(work / "maps.csv", target)
        print(f"copied {work / 'maps.csv'} to {target}")
    meta = json.loads((work / "meta.json").read_text())
    print(f"maps of update {meta.get('trained_updates')}, {meta['config']['trials']} trials per cell; "
          f"the sweep stays in {work} (git-ignored; delete it once the maps are committed)")
