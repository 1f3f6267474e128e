"""`legrepurpose designs`, `urdf`, `render`, `physics-check`, `model-check` and `demo`: the designs, their URDFs and
pictures, the physics checks, the model check's table, and the main job on its defaults."""

from __future__ import annotations

from pathlib import Path

from ..argcheck import (
    design_index,
    design_or_all,
    distinct,
    existing_dir,
    existing_file,
    finite_in_range,
    integer_in_range,
    output_dir,
    output_file,
)

PHYSICS_CHECK_S = (0.1, 60.0)
"""Allowed `physics-check --seconds` (each check simulates this long; the default is 2 s)."""
MODEL_CHECK_S = (0.1, 60.0)
"""Allowed `model-check` durations (--stance-s, --drop-s, --trot-s), s."""


def cmd_designs(args) -> int:
    from ..robot.design import DESIGNS, format_design_table, load_user_designs

    designs = DESIGNS if not args.extra else load_user_designs(args.extra)[1]
    print(format_design_table(designs))
    return 0


def cmd_urdf(args) -> int:
    from ..robot.design import DESIGNS, get_design
    from ..robot.urdf import write_urdfs

    designs = DESIGNS if args.design == "all" else [get_design(args.design)]
    for p in write_urdfs(args.out, designs):
        print(f"wrote {p}")
    return 0


def cmd_render(args) -> int:
    from ..render import render_design

    path = render_design(args.design, args.out, width=args.width, height=args.height)
    print(f"wrote {path}")
    return 0


def cmd_physics_check(args) -> int:
    from ..analysis.physics_check import run_physics_check

    return 0 if run_physics_check(args.design, seconds=args.seconds) else 1


def cmd_model_check(args) -> int:
    from ..analysis.model_check import ModelCheckConfig, run_model_check

    designs = distinct("--designs", args.designs)
    cfg = ModelCheckConfig(stance_s=args.stance_s, drop_record_s=args.drop_s, trot_s=args.trot_s,
                           transient_s=args.transient_s)
    path = run_model_check(designs, args.out, cfg)
    print((path.parent / "model_check.md").read_text(), end="")
    print(f"wrote {path}, {path.parent / 'model_check.md'}")
    return 0


def cmd_demo(args) -> int:
    from ..demo import run_demo

    return run_demo(out_dir=Path(args.out), urdf_reference=args.urdf_reference)


def register(sub, add) -> None:
    """Add designs, urdf, render, physics-check, model-check and demo."""
    p = add(sub, "designs", cmd_designs, "print the 15 designs with derived properties")
    p.add_argument("--extra", type=existing_file, help="YAML/JSON file with extra legs and designs")

    p = add(sub, "urdf", cmd_urdf, "write URDF files")
    p.add_argument("--design", type=design_or_all, default="all", help="index 0-14, name, or 'all'")
    p.add_argument("--out", type=output_dir, required=True, help="folder for the URDF files")

    p = add(sub, "render", cmd_render, "render one design standing, offscreen (TinyRenderer), to PNG")
    p.add_argument("--design", type=design_index, default=0, help="index 0-14 or name")
    p.add_argument("--out", type=output_file, required=True, help="PNG file to write")
    p.add_argument("--width", type=integer_in_range(16, 4096), default=640)
    p.add_argument("--height", type=integer_in_range(16, 4096), default=480)

    p = add(sub, "physics-check", cmd_physics_check, "run the closed-form physics checks on one design")
    p.add_argument("--design", type=design_index, default=0, help="index 0-14 or name")
    p.add_argument("--seconds", type=finite_in_range(*PHYSICS_CHECK_S, "s"), default=2.0,
                   help="simulated time of each check, s, in [{:g}, {:g}]".format(*PHYSICS_CHECK_S))

    p = add(sub, "model-check", cmd_model_check,
            "stance height, drop settling and an open-loop trot per design, as model_check.csv and .md")
    p.add_argument("--designs", type=design_index, nargs="+", default=[0, 2, 8, 11],
                   help="designs (index 0-14 or name), each once (default: 0 2 8 11)")
    p.add_argument("--out", type=output_dir, required=True, help="folder for model_check.csv, .md and config.json")
    seconds = finite_in_range(*MODEL_CHECK_S, "s")
    p.add_argument("--stance-s", type=seconds, default=2.0, help="time standing before the height is read, s")
    p.add_argument("--drop-s", type=seconds, default=2.0, help="time recorded after the 10 mm drop, s")
    p.add_argument("--trot-s", type=seconds, default=4.0, help="time of the open-loop trot, transient included, s")
    p.add_argument("--transient-s", type=finite_in_range(0.0, MODEL_CHECK_S[1], "s"), default=1.0,
                   help="start of the trot left out of its averages, s (less than --trot-s)")

    p = add(sub, "demo", cmd_demo, "the main job on its embedded defaults (what `make demo` runs)")
    p.add_argument("--out", type=output_dir, required=True,
                   help="folder for everything the demo writes (make demo: results/demo)")
    p.add_argument("--urdf-reference", type=existing_dir,
                   help="folder of checked-in URDFs to compare the generated ones with")
