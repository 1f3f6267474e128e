"""`legrepurpose select`: which legs for this task."""

from __future__ import annotations

from .argcheck import existing_path, finite_in_range

FORCE_RANGE_N = (0.0, 20.0)
"""Allowed task force and payload, N (the maps' grid ends at 4 N; beyond it the answer is that no map covers it)."""
SPEED_RANGE_M_PER_S = (-1.0, 1.0)
"""Allowed desired speed, m/s (the maps were made with commands up to 0.3 m/s; faster is answered with a note)."""


def cmd_select(args) -> int:
    from .select import select_cli

    return select_cli(args)


def register(sub, add) -> None:
    """Add the `select` subcommand."""
    p = add(sub, "select", cmd_select, "rank the designs for a pulling, pushing or carrying task")
    p.add_argument("--task", choices=["pull", "push", "carry"], required=True)
    p.add_argument("--force", type=finite_in_range(*FORCE_RANGE_N, "N"), required=True,
                   help="task force magnitude, N (carry: payload weight), in [{:g}, {:g}]".format(*FORCE_RANGE_N))
    p.add_argument("--speed", type=finite_in_range(*SPEED_RANGE_M_PER_S, "m/s"), required=True,
                   help="desired speed, m/s (negative: backward), in [{:g}, {:g}]".format(*SPEED_RANGE_M_PER_S))
    p.add_argument("--payload", type=finite_in_range(*FORCE_RANGE_N, "N"), default=0.0,
                   help="extra downward load, N, in [{:g}, {:g}]".format(*FORCE_RANGE_N))
    p.add_argument("--point", choices=["center", "rear", "front"], default=None,
                   help="where the load acts (default: the task's own)")
    p.add_argument("--maps", type=existing_path,
                   help="folder with maps.csv or trials.csv (default: the shipped policy's maps)")
    p.add_argument("--source", choices=["ours", "paper"], default="ours")
