"""`legrepurpose select`: which legs for this task."""

from __future__ import annotations


def cmd_select(args) -> int:
    from .select import select_cli

    return select_cli(args)


def register(sub, add) -> None:
    """Add the `select` subcommand."""
    p = add(sub, "select", cmd_select, "rank the designs for a pulling, pushing or carrying task")
    p.add_argument("--task", choices=["pull", "push", "carry"], required=True)
    p.add_argument("--force", type=float, required=True, help="task force magnitude, N (carry: payload weight)")
    p.add_argument("--speed", type=float, required=True, help="desired speed, m/s (negative: backward)")
    p.add_argument("--payload", type=float, default=0.0, help="extra downward load, N")
    p.add_argument("--point", choices=["center", "rear", "front"], default=None,
                   help="where the load acts (default: the task's own)")
    p.add_argument("--maps", help="results folder with maps.csv or trials.csv (default: results/)")
    p.add_argument("--source", choices=["ours", "paper"], default="ours")
