"""Benchmark: robot control steps per second of the full model next to the bare physics floor (one run)."""

import argparse
import json

from legrepurpose.analysis.benchmark import bench_sim

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=200, help="control steps per measurement")
    parser.add_argument("--json", help="also write the numbers to this JSON file")
    args = parser.parse_args()
    result = {"sim": bench_sim(steps=args.steps)}
    for name, row in result["sim"].items():
        print(f"sim {name:>10}: full {row['full_steps_per_s']:8.0f}  floor {row['floor_steps_per_s']:8.0f}  "
              f"ratio {row['ratio']:.2f}  | physics-only {row['physics_only_steps_per_s']:8.0f}  "
              f"share {row['physics_share']:.2f}  (robot control steps/s, one core)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
        print(f"wrote {args.json}")
