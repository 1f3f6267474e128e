"""Hardware subcommands of `legrepurpose`: virtual-robot, log, experiment (wired in by legrepurpose.cli).

    legrepurpose virtual-robot --design 2 --pty                  # prints the pty to give --port
    legrepurpose log --port /dev/ttyACM0 --design 2 --policy ckpt.pt --vx 0.2 --fx -1 --out results/hardware/t1
    legrepurpose experiment --port /dev/ttyACM0 --design 2 --policy ckpt.pt --out results/hardware/design2
    legrepurpose experiment --virtual --design 2 --policy zero --out results/hardware/virtual2 --trials 1

To run the virtual robot and the host as two processes on one machine, either
give the host the pty path that `virtual-robot --pty` prints, or make a pty
pair (`socat -d -d pty,raw,echo=0 pty,raw,echo=0`) and pass one end to
`virtual-robot --port` and the other to the host. Imports stay inside the
handlers: PyBullet loads only for the virtual robot, torch only for a
checkpoint.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from legrepurpose.argcheck import checkpoint_file, design_index, existing_file, finite, integer_in_range, output_dir
from legrepurpose.task.limits import INPUT_LIMITS


def _add_task_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--design", type=design_index, required=True, help="design, index 0-14 or name")
    p.add_argument("--policy", required=True, help="policy file: 'shipped' (the package's deployable policy), a "
                   "deployable policy or a training checkpoint; or 'zero' (nominal pose, no torch)")
    p.add_argument("--duration", type=finite, default=5.0, help="trial length, s (robot clock), > 0")


# --- handlers ---


def _check_policy(policy: str) -> None:
    """'zero', or a checkpoint that reads whole (before the robot is touched or torch loads)."""
    if policy != "zero":
        checkpoint_file(policy, "--policy", ("zero",))


def cmd_virtual_robot(args) -> int:
    from legrepurpose.hardware.deploy import check_task_input
    from legrepurpose.hardware.virtual_config import Faults, VirtualRobotConfig
    from legrepurpose.hardware.virtual_robot import VirtualRobot

    for name, value in (("fx", args.fx), ("fz", args.fz)):
        check_task_input(name, value)
    if args.seconds is not None and args.seconds <= 0:
        raise ValueError(f"seconds must be > 0; got {args.seconds!r}")
    faults = Faults(args.corrupt, args.drop, args.disconnect_after)
    config = VirtualRobotConfig(design_index=args.design, fx_n=args.fx, fz_n=args.fz, realtime=not args.lockstep,
                                faults=faults, seed=args.seed)
    robot = VirtualRobot(config, port_url=args.port)
    try:
        robot.start()
    except OSError as e:  # serial.SerialException: no such device, busy, no permission
        raise ValueError(f"--port {args.port}: cannot serve on it ({' '.join(str(e).split())})") from None
    print(f"virtual robot (simulation), design {args.design}, load fx={args.fx:g} N fz={args.fz:g} N, "
          f"{'lockstep' if args.lockstep else 'real time'}: port {robot.path}", flush=True)
    start = time.monotonic()
    try:
        while robot.running and (args.seconds is None or time.monotonic() - start < args.seconds):
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        robot.stop()
    s = robot.stats
    print(f"stopped: {s.physics_steps} physics steps, {s.telemetry_sent} telemetry frames sent "
          f"({s.telemetry_dropped} dropped, {s.frames_corrupted} corrupted), {s.targets_received} TARGETS received "
          f"({s.targets_clipped} clipped, {s.targets_refused} refused), watchdog trips {len(s.watchdog_trips)}"
          f"{', disconnected (fault injection)' if s.disconnected else ''}")
    if robot.error is not None:
        print(f"legrepurpose virtual-robot: error: {robot.error!r}", file=sys.stderr)
        return 1
    return 0


def cmd_log(args) -> int:
    from legrepurpose.hardware.deploy import TrialAborted, check_trial_inputs, run_trial

    check_trial_inputs(args.design, args.vx, args.wz, args.fx, args.fz, args.duration, args.telemetry_hz)
    _check_policy(args.policy)
    try:
        r = run_trial(args.port, args.design, args.policy, args.vx, args.wz, args.fx, args.fz, args.duration,
                      Path(args.out), telemetry_hz=args.telemetry_hz)
    except TrialAborted as e:
        cause = " ".join(str(e.__cause__ or e).split())
        print(f"legrepurpose log: trial aborted, robot stopped: {cause}; partial log (meta.json completed=false) in "
              f"{e.result.out_dir}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"interrupted; robot stopped; partial log in {args.out}", file=sys.stderr)
        return 130
    kind = "virtual robot (simulation)" if r.virtual else "robot"
    print(f"{kind}: {r.telemetry_rows} telemetry rows, {r.target_frames} target frames in {r.robot_elapsed_s:.2f} s, "
          f"{r.bad_frames} bad frames; log in {r.out_dir}")
    return 0


def cmd_experiment(args) -> int:
    from legrepurpose.hardware.deploy import MAX_DURATION_S, TrialAborted
    from legrepurpose.hardware.experiment import check_series, run_experiment

    if (args.port is None) == (not args.virtual):
        raise ValueError("give exactly one of --port URL and --virtual")
    if not 0 < args.duration <= MAX_DURATION_S:
        raise ValueError(f"duration must be in (0, {MAX_DURATION_S:g}] s; got {args.duration!r}")
    _check_policy(args.policy)
    check_series(args.out, args.design, args.duration)
    robot = None
    if args.virtual:
        from legrepurpose.hardware.virtual_config import VirtualRobotConfig
        from legrepurpose.hardware.virtual_robot import VirtualRobot

        robot = VirtualRobot(VirtualRobotConfig(design_index=args.design, realtime=not args.lockstep)).start()
        print(f"virtual robot (simulation) on {robot.path}; distances and times from its true motion")
    try:
        r = run_experiment(robot.path if robot else args.port, args.design, args.policy, Path(args.out),
                           answers=args.answers, trials=args.trials, duration_s=args.duration, virtual_robot=robot)
    except TrialAborted as e:
        print(f"legrepurpose experiment: trial aborted, robot stopped: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; robot stopped; rerun the same command to resume", file=sys.stderr)
        return 130
    finally:
        if robot is not None:
            robot.stop()
    print(f"{r.rows_written} trial(s) recorded, {r.skipped} already there, {r.remaining} remaining: {r.trials_csv}")
    return 0


# --- registration ---


def register(sub, add) -> None:
    """Add virtual-robot, log and experiment to the `legrepurpose` subparsers `sub`."""
    p = add(sub, "virtual-robot", cmd_virtual_robot,
            "run a simulated robot behind the serial protocol (a pty it creates, or --port)")
    p.add_argument("--design", type=design_index, default=2, help="design, index 0-14 or name")
    p.add_argument("--fx", type=finite, default=0.0, help="horizontal load at the body centre, heading frame, N, "
                   f"|fx| <= {INPUT_LIMITS['fx']:g} (negative pulls backward)")
    p.add_argument("--fz", type=finite, default=0.0,
                   help=f"vertical load, N, |fz| <= {INPUT_LIMITS['fz']:g} (negative: payload)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="create a pseudo-terminal and print its path (default)")
    where.add_argument("--port", help="serial URL to serve on instead (e.g. one end of a socat pty pair)")
    p.add_argument("--corrupt", type=finite, default=0.0, help="fraction of outgoing bytes, [0, 1)")
    p.add_argument("--drop", type=finite, default=0.0, help="fraction of telemetry frames, [0, 1)")
    p.add_argument("--disconnect-after", type=finite, default=None,
                   help="close the port after this many seconds (> 0)")
    p.add_argument("--seconds", type=finite, default=None,
                   help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--lockstep", action="store_true", help="one physics step per TARGETS frame, not real time")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault injection")

    p = add(sub, "log", cmd_log, "run and log one trial of a policy on the robot (raw bytes, telemetry, commands)")
    p.add_argument("--port", required=True, help="serial URL: /dev/ttyACM0, a pty path, socket://host:port")
    _add_task_args(p)
    p.add_argument("--vx", type=finite, default=0.2, help=f"velocity command, m/s, |vx| <= {INPUT_LIMITS['vx']:g}")
    p.add_argument("--wz", type=finite, default=0.0, help=f"yaw-rate command, rad/s, |wz| <= {INPUT_LIMITS['wz']:g}")
    p.add_argument("--fx", type=finite, default=0.0, help="load the policy is told, heading frame, N")
    p.add_argument("--fz", type=finite, default=0.0, help="vertical load the policy is told, N")
    p.add_argument("--telemetry-hz", type=integer_in_range(100, 500), default=100)
    p.add_argument("--out", type=output_dir, required=True, help="trial folder to write")

    p = add(sub, "experiment", cmd_experiment,
            "the paper's real-world series (16 loading conditions x 3 trials), operator-guided and resumable")
    p.add_argument("--port", default=None, help="serial URL of the robot")
    p.add_argument("--virtual", action="store_true",
                   help="run against a virtual robot in this process, measured from its true motion")
    p.add_argument("--lockstep", action="store_true", help="with --virtual: faster than real time")
    _add_task_args(p)
    p.add_argument("--out", type=output_dir, required=True, help="series folder (trials.csv and one folder per trial)")
    p.add_argument("--answers", type=existing_file, default=None,
                   help="JSON or CSV of distance_m/time_s per trial (scripted run)")
    p.add_argument("--trials", type=integer_in_range(1, 100), default=3, help="trials per condition")


def main(argv: list[str] | None = None) -> int:
    """`python -m legrepurpose.cli.hardware ...`: the hardware subcommands alone (no training-stack imports)."""
    from legrepurpose import cli

    parser = cli.Parser(prog="legrepurpose", description=__doc__.splitlines()[0])
    register(parser.add_subparsers(dest="command", required=True), cli._add)
    return cli.run(parser, argv)


if __name__ == "__main__":
    sys.exit(main())
