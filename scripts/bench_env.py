"""Benchmark: TorchRL env throughput next to the physics floor (1 and 2 processes); training vs collection alone."""

import argparse
import gc
import json

from legrepurpose.analysis.benchmark import bench_env, bench_train
from legrepurpose.config import laptop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robots", type=int, default=64, help="robots in the env (split over the workers)")
    parser.add_argument("--steps", type=int, default=200, help="control steps per env measurement")
    parser.add_argument("--workers", type=int, default=2, help="processes of the parallel measurements")
    parser.add_argument("--updates", type=int, default=6, help="PPO updates of the training measurement")
    parser.add_argument("--train-robots-per-worker", type=int, default=laptop().robots_per_worker,
                        help="robots per collector worker in the training measurement (default: the laptop preset's)")
    parser.add_argument("--skip-train", action="store_true", help="only the env measurements")
    parser.add_argument("--json", help="also write the numbers to this JSON file")
    args = parser.parse_args()

    env = bench_env(args.robots, args.steps, args.workers)
    n, w = env["robots"], env["workers"]
    print(f"robot control steps/s, {n} robots, best of {env['rounds']} interleaved rounds "
          f"(docs/model.md floor: about 4k-6k per core on an idle machine):")
    print(f"  physics floor, 1 process      {env['floor_steps_per_s']:8.0f}")
    print(f"  full model, no env, 1 process {env['full_model_steps_per_s']:8.0f}")
    print(f"  make_env({n}).rollout         {env['env_steps_per_s']:8.0f}   env/floor {env['env_over_floor']:.2f}  "
          f"env/model {env['env_over_full_model']:.2f}")
    print(f"  ParallelEnv({w} x {n // w})        {env['parallel_env_steps_per_s']:8.0f}   "
          f"vs 1 process {env['parallel_over_serial']:.2f}  vs floor {env['parallel_over_floor']:.2f}")
    print(f"  MultiSyncCollector({w} x {n // w}) {env['collector_steps_per_s']:8.0f}   "
          f"vs 1 process {env['collector_over_serial']:.2f}  vs floor {env['collector_over_floor']:.2f}")
    result = {"env": env}
    if not args.skip_train:
        tr = bench_train(args.updates, num_workers=args.workers, robots_per_worker=args.train_robots_per_worker)
        result["train"] = tr
        print(f"training samples/s ({tr['updates']} updates of {tr['frames_per_update']} samples, "
              f"{tr['num_workers']} workers x {tr['robots_per_worker']} robots):")
        print(f"  end to end {tr['train_samples_per_s']:8.0f}   collection alone {tr['collect_samples_per_s']:8.0f}   "
              f"ratio {tr['train_over_collect']:.2f} (updates take {tr['update_share_of_time']:.0%} of the time)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
        print(f"wrote {args.json}")
    gc.collect()  # close PyBullet clients still referenced by cycles while the interpreter is whole


if __name__ == "__main__":
    main()
