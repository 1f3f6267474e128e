"""Benchmark: evaluation throughput (trial-seconds simulated per second)."""

import argparse
import json

from legrepurpose.analysis.benchmark import bench_evaluate

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=8, help="trials per start cell")
    parser.add_argument("--json", help="also write the numbers to this JSON file")
    args = parser.parse_args()
    r = bench_evaluate(trials=args.trials)
    print(f"evaluate: {r['trials']} trials of 2 s in {r['wall_s']:.1f} s: {r['trial_seconds_per_s']:.1f} "
          f"trial-seconds/s ({r['robot_control_steps_per_s']:.0f} robot control steps/s, one core)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"evaluate": r}, f, indent=2)
