"""A quick, printed physics check of one design (the demo's; the full verification lives in tests/)."""

from __future__ import annotations

import numpy as np

from ..robot.design import GRAVITY_M_PER_S2, get_design
from ..sim import laws
from ..sim.bullet import new_client
from ..sim.robot_group import FOOT, N_JOINTS, RobotGroup
from ..sim.statics import crank_rad


def series_loads_n(group, i: int) -> np.ndarray:
    """[4] force (N) that each series spring of robot i carries at rest, from the floor's contact forces.

    The floor's force on each foot (normal plus friction), projected on that leg's axis, less the foot's own
    weight, is what the series spring carries (positive: compressing it).
    """
    g, design = group, group.designs[i]
    force = np.zeros((4, 3))
    for p in g.floor.foot_contacts(i):
        force[(p[3] - 1) // 2] += p[9] * np.array(p[7]) + p[10] * np.array(p[11]) + p[12] * np.array(p[13])
    axes = np.array([laws.quat_to_matrix(np.array([g.c.getLinkState(g.bodies[i], int(j))[5]]))[0][:, 2]
                     for j in FOOT])
    foot_weight = np.array([leg.foot_mass_kg for leg in design.legs]) * GRAVITY_M_PER_S2
    return (force * axes).sum(1) - foot_weight * axes[:, 2]


def standing_checks(design, seconds: float) -> dict:
    """Settle a robot on a level floor; report height spread, spring deflection vs F/k, penetration."""
    g = RobotGroup(new_client(), [design])
    g.reset([0])
    steps = int(round(seconds / g.cfg.control_dt_s))
    heights = []
    for _ in range(steps):
        g.step()
        heights.append(g.base_pos[0, 2])
    last = np.array(heights[len(heights) // 2:])
    load = series_loads_n(g, 0)
    # The series flexure twists by (crank - knee) = J F / k, J = ds/dtheta at the crank (docs/model.md, "The leg").
    deflection = g.crank_angle()[0] - g.knee[0]
    expected = (crank_rad(g, g.knee, load[None]) - g.knee)[0]
    return {"height_spread_mm": 1e3 * (last.max() - last.min()), "series_twist_mrad": 1e3 * deflection,
            "jf_over_k_mrad": 1e3 * expected, "penetration_mm": 1e3 * g.foot_penetration_m()[0]}


def random_target_check(design, seconds: float, seed: int = 0) -> dict:
    """Random servo targets for `seconds`: the state stays finite and feet do not sink into the floor."""
    rng = np.random.default_rng(seed)
    g = RobotGroup(new_client(), [design])
    g.reset([0])
    worst = 0.0
    for k in range(int(round(seconds / g.cfg.control_dt_s))):
        if k % 10 == 0:
            g.set_targets(g.nominal + 0.5 * rng.uniform(-1, 1, (1, N_JOINTS)))
        g.step()
        worst = max(worst, g.foot_penetration_m()[0])
    finite = bool(np.isfinite(g.base_pos).all() and np.isfinite(g.joint_pos).all())
    return {"finite": finite, "max_penetration_mm": 1e3 * worst}


def run_physics_check(design_index, seconds: float = 2.0) -> bool:
    """Print the checks for one design; True when all pass."""
    design = get_design(design_index)
    stand = standing_checks(design, seconds)
    rand = random_target_check(design, seconds)
    err = np.abs(stand["series_twist_mrad"] - stand["jf_over_k_mrad"]) / np.maximum(stand["jf_over_k_mrad"], 1e-9)
    checks = [
        ("standing body height spread < 1 mm", stand["height_spread_mm"] < 1.0, f"{stand['height_spread_mm']:.3f} mm"),
        ("series flexure twist = J F / k within 5 %", bool((err < 0.05).all()),
         "twist " + np.array2string(stand["series_twist_mrad"], precision=3) + " mrad vs J F / k "
         + np.array2string(stand["jf_over_k_mrad"], precision=3) + " mrad"),
        ("standing foot penetration < 2 mm", stand["penetration_mm"] < 2.0, f"{stand['penetration_mm']:.3f} mm"),
        ("random targets: state finite", rand["finite"], str(rand["finite"])),
        ("random targets: penetration < 2 mm", rand["max_penetration_mm"] < 2.0,
         f"{rand['max_penetration_mm']:.3f} mm"),
    ]
    print(f"physics check of design {design.name} ({seconds:g} s each):")
    for name, ok, value in checks:
        print(f"  [{'ok' if ok else 'FAIL'}] {name}: {value}")
    return all(ok for _, ok, _ in checks)
