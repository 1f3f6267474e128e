"""`legrepurpose select` and `analyze`: which legs for this task; the paper's Section III-A analyses of a performance
map, printed and saved."""

from __future__ import annotations

from pathlib import Path

from ..argcheck import existing_dir, existing_path, finite_in_range, integer_in_range, output_dir
from ..tables import write_table

FORCE_RANGE_N = (0.0, 20.0)
"""Allowed task force and payload, N (the maps' grid ends at 4 N; beyond it the answer is that no map covers it)."""
MIN_TRIALS_COVERED = 16
"""`select --min-trials` default: `analysis.select.MIN_TRIALS_COVERED` (kept here so the parser imports no analysis;
a test checks they agree)."""
SPEED_RANGE_M_PER_S = (-1.0, 1.0)
"""Allowed desired speed, m/s (the maps were made with commands up to 0.3 m/s; faster is answered with a note)."""


def cmd_select(args) -> int:
    from ..analysis.select import select_cli

    return select_cli(args)


def _write_csv(path: Path, rows: list[dict]) -> None:
    """The rows (columns those of the first) to `path`; nothing when there are none."""
    if rows:
        write_table(path, rows, list(rows[0]))


def _trials_next_to(path: Path) -> Path | None:
    """The trials table behind a maps folder or file (DIR/trials.csv[.gz], or the file itself), or None."""
    from ..tables import table_exists

    if path.is_file():
        return path if path.name.startswith("trials") else None
    return path / "trials.csv" if table_exists(path / "trials.csv") else None


def _trial_sections(rows: list[dict]) -> tuple[str, list[dict]]:
    """The report's reliability and per-design gait lines from a trials table's rows, and the gait rows."""
    import numpy as np

    from ..analysis import gait, map_analysis, reliability

    text = reliability.format_reliability(
        reliability.split_half_reliability(reliability.TrialValues.from_rows(rows), np.random.default_rng(0)))
    if "flipped" not in rows[0]:
        return text + "\n\n(the trials table predates the gait columns: no flip or gait summary)", []
    summary = gait.design_gait_summary(rows)
    return text + "\n\nGait per design (trial means; swing clearance in mm):\n" + map_analysis.format_table(summary), \
        summary


def _targets_on_halves(rows: list[dict], paper, trials: Path) -> str:
    """The report's lines on how far the agreement targets move with the trials drawn (half-maps of the rows of
    the trials table `trials` against the paper's maps `paper`, `reliability.agreement_on_halves`)."""
    import numpy as np

    from ..analysis import reliability

    halves = reliability.agreement_on_halves(rows, paper, np.random.default_rng(0), path=str(trials))
    return reliability.format_agreement_on_halves(halves)


def _maps_trained_updates(maps_path: Path) -> int:
    """`trained_updates` of the meta.json beside our maps (in DIR, or beside the file); ValueError naming --run and
    the file where it is missing."""
    from ..analysis.maps import sweep_meta

    meta, contents = sweep_meta(maps_path)
    updates = (contents or {}).get("trained_updates")
    if not isinstance(updates, int):
        raise ValueError(f"analyze: --run needs the maps' trained_updates to check they come from that run; {meta} "
                         "has none")
    return updates


def _training_episodes(run_dir: Path, maps_path: Path):
    """Finished training episodes per (design, cell) [n_designs, 3, 3, 8, 8] of the latest checkpoint of run_dir
    (its curriculum's `count`); ValueError naming --run and both updates when the maps come from another update."""
    import numpy as np

    from ..rl.checkpoint import latest_checkpoint, read_checkpoint

    ckpt = latest_checkpoint(run_dir)
    state = read_checkpoint(ckpt, keys=("update", "curriculum"))
    maps_updates = _maps_trained_updates(maps_path)
    if int(state["update"]) != maps_updates:
        raise ValueError(f"analyze: --run {run_dir}: its latest checkpoint {ckpt.name} is at update "
                         f"{int(state['update'])} but the maps were made by a policy trained for {maps_updates} "
                         "updates (maps of another policy)")
    return np.asarray(state["curriculum"]["count"])


def cmd_analyze(args) -> int:
    from ..analysis import map_analysis, maps
    from ..tables import read_table

    if (args.maps is None) == (args.source != "paper"):
        raise ValueError("analyze: give exactly one of --maps DIR (our maps) and --source paper (the paper's)")
    if args.against == "paper" and args.maps is None:
        raise ValueError("analyze: --against paper compares our maps with the paper's; give --maps DIR")
    if args.run is not None and args.against != "paper":
        raise ValueError("analyze: --run RUN_DIR adds the training exposure to agreement.md; it needs --against "
                         "paper")
    episodes = None if args.run is None else _training_episodes(Path(args.run), Path(args.maps))
    paper = maps.load_paper_maps()
    pmap = paper if args.source == "paper" else maps.load_maps_dir(args.maps)
    report = map_analysis.format_report(pmap)
    gait_rows: list[dict] = []
    trials = None if args.maps is None else _trials_next_to(Path(args.maps))
    rows = None if trials is None else read_table(trials)
    if rows is not None:
        section, gait_rows = _trial_sections(rows)
        report += "\n\n" + section
    if args.source != "paper":
        agreement = map_analysis.rank_agreement(pmap, paper)
        report += "\n\nAgreement with the paper's maps (reference data):\n" + "\n".join(
            f"  {k}: {v}" for k, v in agreement.items())
        if rows is not None:
            report += "\n\n" + _targets_on_halves(rows, paper, trials)
    print(report)
    if args.against == "paper":
        from ..analysis.agreement import write_agreement

        maps_path = Path(args.maps)
        where = Path(args.out) if args.out else (maps_path if maps_path.is_dir() else maps_path.parent)
        md, js = write_agreement(pmap, paper, where, episodes)
        print(f"wrote {md} and {js.name}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "analysis.txt").write_text(report + "\n")
        _write_csv(out / "design_totals.csv", map_analysis.design_totals(pmap))
        _write_csv(out / "symmetric_parent_prediction.csv", map_analysis.symmetric_parent_prediction(pmap))
        _write_csv(out / "design_gait.csv", gait_rows)
        print(f"wrote {out / 'analysis.txt'}, design_totals.csv, symmetric_parent_prediction.csv"
              + (", design_gait.csv" if gait_rows else ""))
    return 0


def register(sub, add) -> None:
    """Add the `select` and `analyze` subcommands."""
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
    p.add_argument("--min-trials", type=integer_in_range(1, 100_000), default=MIN_TRIALS_COVERED,
                   help="trials a cell needs to count as covered (default %(default)s)")

    p = add(sub, "analyze", cmd_analyze, "totals, heading differences, friction cones, parent predictions, "
                                         "agreement with the paper")
    p.add_argument("--maps", type=existing_path, help="our results folder (maps.csv or trials.csv)")
    p.add_argument("--source", choices=["ours", "paper"], default="ours")
    p.add_argument("--out", type=output_dir, help="folder for analysis.txt and the tables (and, with --against, "
                                                  "agreement.md; default for that: next to the maps)")
    p.add_argument("--against", choices=["paper"], default=None,
                   help="write agreement.md and agreement.json: our maps (--maps) against the paper's")
    p.add_argument("--run", type=existing_dir,
                   help="with --against: a training run folder whose latest checkpoint (at the maps' trained "
                        "updates) gives agreement.md the training episodes per cell")
