"""`legrepurpose analyze`: the paper's Section III-A analyses of a performance map, printed and saved."""

from __future__ import annotations

from pathlib import Path

from .argcheck import existing_path, output_dir
from .tables import write_table


def _write_csv(path: Path, rows: list[dict]) -> None:
    """The rows (columns those of the first) to `path`; nothing when there are none."""
    if rows:
        write_table(path, rows, list(rows[0]))


def cmd_analyze(args) -> int:
    from . import map_analysis, maps

    if (args.maps is None) == (args.source != "paper"):
        raise ValueError("analyze: give exactly one of --maps DIR (our maps) and --source paper (the paper's)")
    pmap = maps.load_paper_maps() if args.source == "paper" else maps.load_maps_dir(args.maps)
    report = map_analysis.format_report(pmap)
    if args.source != "paper":
        agreement = map_analysis.rank_agreement(pmap, maps.load_paper_maps())
        report += "\n\nAgreement with the paper's maps (reference data):\n" + "\n".join(
            f"  {k}: {v}" for k, v in agreement.items())
    print(report)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "analysis.txt").write_text(report + "\n")
        _write_csv(out / "design_totals.csv", map_analysis.design_totals(pmap))
        _write_csv(out / "symmetric_parent_prediction.csv", map_analysis.symmetric_parent_prediction(pmap))
        print(f"wrote {out / 'analysis.txt'}, design_totals.csv, symmetric_parent_prediction.csv")
    return 0


def register(sub, add) -> None:
    """Add the `analyze` subcommand."""
    p = add(sub, "analyze", cmd_analyze, "totals, heading differences, friction cones, parent predictions, "
                                         "agreement with the paper")
    p.add_argument("--maps", type=existing_path, help="our results folder (maps.csv or trials.csv)")
    p.add_argument("--source", choices=["ours", "paper"], default="ours")
    p.add_argument("--out", type=output_dir, help="folder for analysis.txt and the tables")
