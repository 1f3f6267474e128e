"""The main job on embedded defaults (`make demo`): designs, URDFs, physics, a picture, maps, a selection."""

from __future__ import annotations

import filecmp
from argparse import Namespace
from pathlib import Path

DEMO_DESIGNS = (2, 8, 11)
"""The three designs the study took to hardware."""
DEMO_TRIALS = 4


def _section(title: str) -> None:
    print(f"\n=== {title} " + "=" * max(0, 70 - len(title)))


def run_demo(out_dir: Path, urdf_reference: str | Path | None = None) -> int:
    """Run every stage, printing where each output went; returns a process exit code."""
    from .analysis.evaluate import evaluate
    from .analysis.physics_check import run_physics_check
    from .analysis.select import select_cli
    from .config import EvalConfig
    from .figures.paper import fig6, fig8
    from .render import render_design
    from .resources import shipped_policy_path
    from .robot.design import DESIGNS, format_design_table
    from .robot.urdf import urdf_filename, write_urdfs

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _section("the 15 designs (front / rear legs)")
    print(format_design_table())

    _section("URDF generation")
    paths = write_urdfs(out_dir / "urdf")
    print(f"wrote {len(paths)} URDFs to {out_dir / 'urdf'}")
    if urdf_reference is not None:
        ref = Path(urdf_reference)
        same = all(filecmp.cmp(p, ref / urdf_filename(d), shallow=False) for p, d in zip(paths, DESIGNS))
        print(f"identical to {ref}: {same}")

    _section("physics check, design 0")
    ok = run_physics_check(0, seconds=2.0)

    _section("rendering")
    print(f"wrote {render_design(0, out_dir / 'design_0.png')}")

    _section("performance maps (few trials: a preview, not the paper's 200 per cell)")
    shipped = shipped_policy_path()
    policy = str(shipped) if shipped.is_file() else "zero"
    if policy == "zero":
        print(f"no shipped policy at {shipped}: evaluating the zero-action baseline instead")
    cells = "unlocked" if policy != "zero" else "start"
    eval_dir = out_dir / f"eval_{'policy' if policy != 'zero' else 'zero'}"
    trials = evaluate(policy, eval_dir, EvalConfig(trials=DEMO_TRIALS, cells=cells, batch_robots=32),
                      designs=list(DEMO_DESIGNS), progress=True)
    print(f"wrote {trials}")
    for name, figure in (("fig6_velocity_all", fig6), ("fig8_leg_pairs", fig8)):
        for source in ("ours", "paper"):
            print(f"wrote {figure(eval_dir, out_dir / f'{name}_{source}.png', source=source)}")

    # 0.4 N stays inside the curriculum's start cells, which is all our short training has unlocked so far.
    _section("which legs to pull a 0.4 N load at 0.2 m/s?")
    base = dict(task="pull", force=0.4, speed=0.2, payload=0.0, point=None)
    select_cli(Namespace(**base, maps=str(eval_dir), source="ours"))
    print()
    select_cli(Namespace(**base, maps=None, source="paper"))
    return 0 if ok else 1
