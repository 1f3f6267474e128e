"""URDF text from a design, built with ElementTree (numpy only, no PyBullet).

Model (the "reduced" leg of docs/model.md): per leg a hip joint (revolute,
pitch) carrying a thigh link (knee servo, femur and linkage), and a foot
joint (prismatic along the leg axis through the hip) carrying the foot
carriage. The knee servo rotor and the massless knee-driven carriage are
integrated in numpy by `legrepurpose.sim.robot_group`; they reach the foot through the
series spring, so the URDF needs no knee joint. Only the body and the feet
collide.

Frames: x forward (heading), y left, z up. Hip angle 0 is the leg straight
down; positive swings the foot forward, hence the hip axis is -y. Foot joint
coordinate = retraction from full extension, positive towards the hip (axis
+z of the thigh frame), within [0, travel].
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from .design import DESIGNS, HIP_LIMITS_RAD, LEG_SLOTS, Design, Leg

KNEE_SERVO_DROP_M = 0.015
"""The knee servo sits this far below the hip on the thigh link."""
FOOT_EFFORT_N = 100.0
HIP_EFFORT_NM = 10.0
JOINT_SPEED_LIMIT = 100.0


@dataclass(frozen=True)
class LinkInertia:
    """Mass, centre of mass (link frame, m) and inertia about the COM (kg m^2, 3x3)."""

    mass_kg: float
    com_m: np.ndarray
    inertia_kgm2: np.ndarray


def box_inertia(mass_kg: float, size_m) -> np.ndarray:
    """Inertia tensor of a solid box about its centre."""
    x, y, z = size_m
    return mass_kg / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


def combine_point_masses(masses, positions, own_inertias) -> LinkInertia:
    """Lump parts (mass, position, inertia about own COM) into one rigid link by the parallel-axis theorem."""
    masses = np.asarray(masses, float)
    positions = np.asarray(positions, float)
    total = masses.sum()
    com = (masses[:, None] * positions).sum(0) / total
    inertia = np.zeros((3, 3))
    for m, p, own in zip(masses, positions, own_inertias):
        d = p - com
        inertia += own + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return LinkInertia(float(total), com, inertia)


def body_inertia(design: Design) -> LinkInertia:
    """The body link: plates, hip servos, electronics and battery as one box at the origin."""
    b = design.body
    return LinkInertia(b.base_mass_kg, np.zeros(3), box_inertia(b.base_mass_kg, b.size_m))


def thigh_inertia(design: Design, leg: Leg) -> LinkInertia:
    """Knee servo near the hip plus the femur/linkage as a slender rod along the rigid offset.

    The hip servo's rotor inertia (armature, which PyBullet lacks) is added to
    the inertia about the hip axis (y); see README "Model".
    """
    servo = design.body.servo
    knee = design.body.knee_servo_mass_kg
    rod_len = leg.offset_m
    rod_i = leg.thigh_mass_kg / 12.0 * rod_len**2 * np.diag([1.0, 1.0, 0.0]) + np.diag([0, 0, 1e-8])
    servo_i = box_inertia(knee, (0.02, 0.034, 0.026))
    link = combine_point_masses(
        [knee, leg.thigh_mass_kg],
        [[0.0, 0.0, -KNEE_SERVO_DROP_M], [0.0, 0.0, -0.5 * rod_len]],
        [servo_i, rod_i],
    )
    # Half the armature on x and z keeps the tensor physical (Iyy <= Ixx + Izz);
    # PyBullet zeroes the inertia of a link that breaks the triangle inequality.
    a = servo.rotor_inertia_kgm2
    inertia = link.inertia_kgm2 + np.diag([0.5 * a, a, 0.5 * a])
    return LinkInertia(link.mass_kg, link.com_m, inertia)


def foot_inertia(design: Design, leg: Leg) -> LinkInertia:
    """The foot carriage as a solid sphere of the foot radius."""
    r = design.body.foot_radius_m
    return LinkInertia(leg.foot_mass_kg, np.zeros(3), 0.4 * leg.foot_mass_kg * r * r * np.eye(3))


def _fmt(values) -> str:
    """Space-separated numbers with a fixed precision so that output is byte-stable."""
    return " ".join(f"{float(v):.9g}" for v in np.atleast_1d(values))


def _inertial(parent: ET.Element, li: LinkInertia) -> None:
    el = ET.SubElement(parent, "inertial")
    ET.SubElement(el, "origin", xyz=_fmt(li.com_m), rpy="0 0 0")
    ET.SubElement(el, "mass", value=_fmt(li.mass_kg))
    i = li.inertia_kgm2
    ET.SubElement(
        el, "inertia",
        ixx=_fmt(i[0, 0]), ixy=_fmt(i[0, 1]), ixz=_fmt(i[0, 2]),
        iyy=_fmt(i[1, 1]), iyz=_fmt(i[1, 2]), izz=_fmt(i[2, 2]),
    )


def _visual(parent: ET.Element, xyz, geometry: str, rgba: str, **attrs) -> None:
    vis = ET.SubElement(parent, "visual")
    ET.SubElement(vis, "origin", xyz=_fmt(xyz), rpy="0 0 0")
    geo = ET.SubElement(vis, "geometry")
    ET.SubElement(geo, geometry, **attrs)
    mat = ET.SubElement(vis, "material", name=rgba.replace(" ", "_"))
    ET.SubElement(mat, "color", rgba=rgba)


def _body_link(robot: ET.Element, design: Design) -> None:
    link = ET.SubElement(robot, "link", name="body")
    _inertial(link, body_inertia(design))
    size = _fmt(design.body.size_m)
    _visual(link, [0, 0, 0], "box", "0.2 0.4 0.8 1", size=size)
    col = ET.SubElement(link, "collision")
    ET.SubElement(col, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(ET.SubElement(col, "geometry"), "box", size=size)


def _leg(robot: ET.Element, design: Design, slot: str) -> None:
    leg = design.leg_at(slot)
    b = design.body
    sx = 1.0 if slot[0] == "F" else -1.0
    sy = 1.0 if slot[1] == "L" else -1.0
    thigh, foot = f"{slot}_thigh", f"{slot}_foot"

    hip = ET.SubElement(robot, "joint", name=f"{slot}_hip", type="revolute")
    ET.SubElement(hip, "parent", link="body")
    ET.SubElement(hip, "child", link=thigh)
    ET.SubElement(hip, "origin", xyz=_fmt([sx * b.hip_x_m, sy * b.hip_y_m, b.hip_z_m]), rpy="0 0 0")
    ET.SubElement(hip, "axis", xyz="0 -1 0")
    ET.SubElement(hip, "limit", lower=_fmt(HIP_LIMITS_RAD[0]), upper=_fmt(HIP_LIMITS_RAD[1]),
                  effort=_fmt(HIP_EFFORT_NM), velocity=_fmt(JOINT_SPEED_LIMIT))
    ET.SubElement(hip, "dynamics", damping="0", friction="0")

    link = ET.SubElement(robot, "link", name=thigh)
    _inertial(link, thigh_inertia(design, leg))
    _visual(link, [0, 0, -0.5 * leg.offset_m], "cylinder", "0.8 0.8 0.8 1",
            radius="0.004", length=_fmt(leg.offset_m))
    _visual(link, [0, 0, -KNEE_SERVO_DROP_M], "box", "0.1 0.1 0.1 1", size="0.02 0.034 0.026")

    slide = ET.SubElement(robot, "joint", name=f"{slot}_foot", type="prismatic")
    ET.SubElement(slide, "parent", link=thigh)
    ET.SubElement(slide, "child", link=foot)
    ET.SubElement(slide, "origin", xyz=_fmt([0, 0, -leg.total_length_m]), rpy="0 0 0")
    ET.SubElement(slide, "axis", xyz="0 0 1")
    ET.SubElement(slide, "limit", lower="0", upper=_fmt(leg.travel_m),
                  effort=_fmt(FOOT_EFFORT_N), velocity=_fmt(JOINT_SPEED_LIMIT))
    ET.SubElement(slide, "dynamics", damping="0", friction="0")

    link = ET.SubElement(robot, "link", name=foot)
    _inertial(link, foot_inertia(design, leg))
    radius = _fmt(b.foot_radius_m)
    _visual(link, [0, 0, 0.5 * leg.travel_m], "cylinder", "0.9 0.5 0.1 1",
            radius="0.003", length=_fmt(leg.travel_m))
    _visual(link, [0, 0, 0], "sphere", "0.1 0.1 0.1 1", radius=radius)
    col = ET.SubElement(link, "collision")
    ET.SubElement(col, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(ET.SubElement(col, "geometry"), "sphere", radius=radius)
    contact = ET.SubElement(link, "contact")
    ET.SubElement(contact, "lateral_friction", value=_fmt(b.foot_friction))


def design_to_urdf(design: Design, visuals: bool = True) -> str:
    """URDF text of one design: deterministic, byte-identical for the same design.

    `visuals=False` drops the visual shapes (loading is 5x faster; the physics is identical).
    """
    robot = ET.Element("robot", name=design.name)
    robot.append(ET.Comment(
        f" legrepurpose design {design.name}: front {design.front.name}, rear {design.rear.name}, "
        f"mass {design.total_mass_kg:.6f} kg. Generated by legrepurpose.urdf; do not edit. "
    ))
    _body_link(robot, design)
    for slot in LEG_SLOTS:
        _leg(robot, design, slot)
    if not visuals:
        for link in robot.iter("link"):
            for vis in link.findall("visual"):
                link.remove(vis)
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def urdf_filename(design: Design) -> str:
    """File name of a design's URDF."""
    return f"{design.name}.urdf"


def write_urdfs(out_dir, designs: list[Design] | None = None) -> list:
    """Write each design's URDF into out_dir; returns the paths."""
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for d in DESIGNS if designs is None else designs:
        p = out / urdf_filename(d)
        p.write_text(design_to_urdf(d))
        paths.append(p)
    return paths
