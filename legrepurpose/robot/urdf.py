"""URDF text from a design, built with ElementTree (numpy only, no PyBullet).

Model (the "reduced" leg of docs/model.md): per leg a hip joint (revolute,
pitch) carrying a thigh link (knee servo, femur and linkage), and a foot
joint (prismatic along the leg axis through the hip) carrying the foot
carriage. The knee servo rotor and the massless knee-driven carriage are
integrated in numpy by `legrepurpose.sim.robot_group`; they reach the foot through the
series spring, so the URDF needs no knee joint. The body (a box), the feet (a
sphere, or a capsule across the foot, its bottom at the foot point) and, unless
left out, the thighs (a capsule along the femur, hip to knee) collide.

Masses as built (the study's model, `design.LegBuild`): the body link's centre
of mass sits above the hips' plane; each thigh carries the knee servo where it
sits and the femur and linkage at their centre of mass; the foot link carries
the foot carriage.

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
"""Legs without a `LegBuild`: the knee servo sits this far below the hip on the thigh link."""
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


def rotation_y(angle_rad: float) -> np.ndarray:
    """Rotation matrix about y by angle_rad."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def inertia_matrix(ixx: float, iyy: float, izz: float, ixy: float = 0.0, ixz: float = 0.0,
                   iyz: float = 0.0) -> np.ndarray:
    """The symmetric 3x3 inertia tensor of six components."""
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def slot_mirror(slot: str) -> np.ndarray:
    """diag(sx, sy, 1): takes a leg's outboard frame (`LegBuild`) to the body-aligned thigh frame of `slot`."""
    return np.diag([1.0 if slot[0] == "F" else -1.0, 1.0 if slot[1] == "L" else -1.0, 1.0])


def body_inertia(design: Design) -> LinkInertia:
    """The body link: plates, hip servos, electronics and battery, with the study's centre of mass and inertia."""
    b = design.body
    return LinkInertia(b.base_mass_kg, np.array(b.com_m, float), np.diag(b.inertia_kgm2))


def thigh_inertia(design: Design, leg: Leg, slot: str = "RL") -> LinkInertia:
    """Knee servo where it sits plus the femur and linkage at their centre of mass, in `slot`'s thigh frame.

    The femur and linkage carry `leg.thigh_mass_kg` (the leg's mass less the
    foot carriage) at the study's linkage centre of mass, with its inertia
    scaled to that mass. A leg without a `LegBuild` has its knee servo
    KNEE_SERVO_DROP_M below the hip and a slender rod along the rigid offset.
    The hip servo's rotor inertia (armature, which PyBullet lacks) is added
    about the hip axis (y); see docs/model.md.
    """
    b = design.body
    mirror = slot_mirror(slot)
    servo_own = box_inertia(b.knee_servo_mass_kg, b.knee_servo_size_m)
    if leg.build is None:
        rod_i = leg.thigh_mass_kg / 12.0 * leg.offset_m**2 * np.diag([1.0, 1.0, 0.0]) + np.diag([0, 0, 1e-8])
        positions = [[0.0, 0.0, -KNEE_SERVO_DROP_M], [0.0, 0.0, -0.5 * leg.offset_m]]
        owns = [servo_own, rod_i]
    else:
        lb = leg.build
        turn = rotation_y(lb.knee_servo_pitch_rad)
        linkage_i = inertia_matrix(*lb.linkage_inertia_kgm2) * (leg.thigh_mass_kg / lb.linkage_mass_kg)
        positions = [mirror @ lb.knee_servo_m, mirror @ lb.linkage_com_m]
        owns = [mirror @ turn @ servo_own @ turn.T @ mirror, mirror @ linkage_i @ mirror]
    link = combine_point_masses([b.knee_servo_mass_kg, leg.thigh_mass_kg], positions, owns)
    # Half the armature on x and z keeps the tensor physical (Iyy <= Ixx + Izz);
    # PyBullet zeroes the inertia of a link that breaks the triangle inequality.
    a = b.servo.rotor_inertia_kgm2
    inertia = link.inertia_kgm2 + np.diag([0.5 * a, a, 0.5 * a])
    return LinkInertia(link.mass_kg, link.com_m, inertia)


def foot_inertia(design: Design, leg: Leg) -> LinkInertia:
    """The foot carriage as a solid cylinder across the foot (axis y), centred on its collision capsule."""
    b, m = design.body, leg.foot_mass_kg
    r, w = b.foot_radius_m, b.foot_width_m
    across = m * (3 * r * r + w * w) / 12.0
    return LinkInertia(m, np.array([0.0, 0.0, r]), np.diag([across, 0.5 * m * r * r, across]))


def femur_segment(design: Design, leg: Leg, slot: str) -> tuple[np.ndarray, np.ndarray]:
    """(hip end, knee end) of the femur in `slot`'s thigh frame: the axis of the thigh's collision capsule.

    A leg without a `LegBuild` gets a femur straight down, half its rigid offset long.
    """
    mirror = slot_mirror(slot)
    knee = np.array([0.0, 0.0, -0.5 * leg.offset_m]) if leg.build is None else np.asarray(leg.build.knee_m, float)
    knee = mirror @ knee
    return np.array([0.0, knee[1], 0.0]), knee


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


def _visual(parent: ET.Element, xyz, geometry: str, rgba: str, rpy=(0.0, 0.0, 0.0), **attrs) -> None:
    vis = ET.SubElement(parent, "visual")
    ET.SubElement(vis, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))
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


def _capsule(link: ET.Element, centre, rpy, radius: float, length: float) -> None:
    """A collision capsule: `length` between its end spheres' centres, along the rotated z axis."""
    col = ET.SubElement(link, "collision")
    ET.SubElement(col, "origin", xyz=_fmt(centre), rpy=_fmt(rpy))
    ET.SubElement(ET.SubElement(col, "geometry"), "capsule", radius=_fmt(radius), length=_fmt(length))


def _leg(robot: ET.Element, design: Design, slot: str, leg_collisions: bool) -> None:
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
    inertia = thigh_inertia(design, leg, slot)
    _inertial(link, inertia)
    _visual(link, [0, 0, -0.5 * leg.offset_m], "cylinder", "0.8 0.8 0.8 1",
            radius="0.004", length=_fmt(leg.offset_m))
    start, end = femur_segment(design, leg, slot)
    femur_len = float(np.linalg.norm(end - start))
    femur_rpy = [0.0, float(np.arctan2(end[0] - start[0], end[2] - start[2])), 0.0]
    _visual(link, 0.5 * (start + end), "box", "0.1 0.1 0.1 1", rpy=femur_rpy,
            size=_fmt([0.016, 0.0017, femur_len]))
    if leg.build is None:
        servo, servo_pitch = np.array([0.0, 0.0, -KNEE_SERVO_DROP_M]), 0.0
    else:  # mirroring x turns a pitch into its opposite
        servo, servo_pitch = slot_mirror(slot) @ leg.build.knee_servo_m, sx * leg.build.knee_servo_pitch_rad
    _visual(link, servo, "box", "0.1 0.6 0.1 1", rpy=[0.0, servo_pitch, 0.0], size=_fmt(b.knee_servo_size_m))
    if leg_collisions:
        _capsule(link, 0.5 * (start + end), femur_rpy, b.femur_radius_m, femur_len)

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
    r = b.foot_radius_m
    _visual(link, [0, 0, 0.5 * leg.travel_m], "cylinder", "0.9 0.5 0.1 1",
            radius="0.003", length=_fmt(leg.travel_m))
    _visual(link, [0, 0, r], "box", "0.1 0.1 0.1 1", size=_fmt([2 * r, b.foot_width_m, 2 * r]))
    if b.foot_half_length_m > 0:
        # Across the foot (URDF capsules run along z: turned onto y), its bottom line through the foot point.
        _capsule(link, [0, 0, r], [0.5 * np.pi, 0, 0], r, 2 * b.foot_half_length_m)
    else:  # a sphere resting on the foot point
        col = ET.SubElement(link, "collision")
        ET.SubElement(col, "origin", xyz=_fmt([0, 0, r]), rpy="0 0 0")
        ET.SubElement(ET.SubElement(col, "geometry"), "sphere", radius=_fmt(r))
    contact = ET.SubElement(link, "contact")
    ET.SubElement(contact, "lateral_friction", value=_fmt(b.foot_friction))


def design_to_urdf(design: Design, visuals: bool = True, leg_collisions: bool = True) -> str:
    """URDF text of one design: deterministic, byte-identical for the same design.

    `visuals=False` drops the visual shapes (loading is 5x faster; the physics is identical).
    `leg_collisions=False` leaves the thighs without collision shapes (only body and feet collide).
    """
    robot = ET.Element("robot", name=design.name)
    robot.append(ET.Comment(
        f" legrepurpose design {design.name}: front {design.front.name}, rear {design.rear.name}, "
        f"mass {design.total_mass_kg:.6f} kg. Generated by legrepurpose.urdf; do not edit. "
    ))
    _body_link(robot, design)
    for slot in LEG_SLOTS:
        _leg(robot, design, slot, leg_collisions)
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
