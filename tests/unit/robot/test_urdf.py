"""The generated URDFs: reproducible text, joints and inertias that match the design data, and PyBullet's reading."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pybullet
import pytest
import yourdfpy

from legrepurpose.robot.design import DESIGNS, HIP_LIMITS_RAD, JOINT_NAMES, LEG_SLOTS, Design
from legrepurpose.robot.urdf import design_to_urdf, urdf_filename

URDF_DIR = Path(__file__).resolve().parents[3] / "urdf"
PB_JOINT_NAMES = [f"{slot}_{j}" for slot in LEG_SLOTS for j in ("hip", "foot")]
"""PyBullet joint order: per leg a hip (revolute) then the foot slider (prismatic); the knee lives in numpy."""
INDICES = range(len(DESIGNS))


@pytest.fixture(scope="module")
def parsed(tmp_path_factory) -> dict[int, tuple[Path, yourdfpy.URDF]]:
    """Each design's freshly generated URDF, written to a temporary file, and its parse by yourdfpy.

    yourdfpy knows no <capsule>, so it reads a copy without the collision shapes (`collision_shapes` reads those
    from the file itself).
    """
    out = tmp_path_factory.mktemp("urdf")
    result = {}
    for i, d in enumerate(DESIGNS):
        path = out / urdf_filename(d)
        path.write_text(design_to_urdf(d))
        root = ET.fromstring(design_to_urdf(d))
        for link in root.iter("link"):
            for col in link.findall("collision"):
                link.remove(col)
        bare = out / f"bare_{urdf_filename(d)}"
        bare.write_text(ET.tostring(root, encoding="unicode"))
        result[i] = path, yourdfpy.URDF.load(str(bare), load_meshes=False, build_scene_graph=False,
                                             load_collision_meshes=False, build_collision_scene_graph=False)
    return result


def collision_shapes(text: str) -> dict[str, list[tuple[str, dict, np.ndarray, np.ndarray]]]:
    """Per link name, its collision shapes as (geometry tag, attributes as floats, origin xyz, rotation 3x3)."""
    out = {}
    for link in ET.fromstring(text).iter("link"):
        shapes = []
        for col in link.findall("collision"):
            origin, (geo,) = col.find("origin"), list(col.find("geometry"))
            attrs = {k: np.array(v.split(), float) if " " in v else float(v) for k, v in geo.attrib.items()}
            rot = np.array(pybullet.getMatrixFromQuaternion(
                pybullet.getQuaternionFromEuler([float(v) for v in origin.get("rpy").split()]))).reshape(3, 3)
            shapes.append((geo.tag, attrs, np.array(origin.get("xyz").split(), float), rot))
        if shapes:
            out[link.get("name")] = shapes
    return out


# ---------------------------------------------------------------- reproducible text

def test_checked_in_urdfs_are_byte_identical_to_regenerated_ones():
    """urdf/ holds exactly one file per design, each byte-identical to what design_to_urdf produces now."""
    assert URDF_DIR.is_dir(), "urdf/ is missing: regenerate with legrepurpose.robot.urdf.write_urdfs('urdf')"
    expected = {urdf_filename(d): design_to_urdf(d) for d in DESIGNS}
    assert sorted(p.name for p in URDF_DIR.glob("*.urdf")) == sorted(expected)
    stale = [name for name, text in expected.items() if (URDF_DIR / name).read_bytes() != text.encode()]
    assert not stale, f"stale URDFs (regenerate with write_urdfs('urdf')): {stale}"


def test_urdf_text_is_deterministic_within_and_across_processes():
    """Two calls, and a fresh interpreter with another hash seed, give the same text for every design."""
    here = [hashlib.sha256(design_to_urdf(d).encode()).hexdigest() for d in DESIGNS]
    assert here == [hashlib.sha256(design_to_urdf(d).encode()).hexdigest() for d in DESIGNS]
    code = ("import hashlib; from legrepurpose.robot.design import DESIGNS; "
            "from legrepurpose.robot.urdf import design_to_urdf; "
            "print(' '.join(hashlib.sha256(design_to_urdf(d).encode()).hexdigest() for d in DESIGNS))")
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    other = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert other.stdout.split() == here


def test_designs_get_distinct_urdfs():
    """No two designs share a URDF (the text depends on the legs)."""
    assert len({design_to_urdf(d) for d in DESIGNS}) == len(DESIGNS)


def test_dropping_visuals_changes_nothing_else():
    """visuals=False removes every <visual> and leaves links, inertials, collisions and joints unchanged."""
    for d in DESIGNS:
        full, bare = ET.fromstring(design_to_urdf(d)), ET.fromstring(design_to_urdf(d, visuals=False))
        assert not bare.findall(".//visual")
        for link in full.iter("link"):
            for vis in link.findall("visual"):
                link.remove(vis)
        assert _bare_xml(full) == _bare_xml(bare)


def _bare_xml(root: ET.Element) -> bytes:
    """XML bytes without the indentation whitespace."""
    for el in root.iter():
        el.text = el.text.strip() if el.text else None
        el.tail = None
    return ET.tostring(root)


# ---------------------------------------------------------------- joints and links vs the design

def _leg_joint_expectations(design: Design):
    """(name, type, axis, lower, upper) of the 8 URDF joints, from the design data."""
    out = []
    for slot in LEG_SLOTS:
        leg = design.leg_at(slot)
        out.append((f"{slot}_hip", "revolute", (0, -1, 0), *HIP_LIMITS_RAD))
        out.append((f"{slot}_foot", "prismatic", (0, 0, 1), 0.0, leg.travel_m))
    return out


@pytest.mark.parametrize("index", INDICES)
def test_joints_match_the_design(parsed, index):
    """Hips revolute about -y within +-pi/2 at (+-hip_x, +-hip_y); foot sliders prismatic along +z within
    [0, travel], mounted at full leg length below the hip."""
    design = DESIGNS[index]
    robot = parsed[index][1].robot
    joints = {j.name: j for j in robot.joints}
    assert [j.name for j in robot.joints] == PB_JOINT_NAMES
    for name, jtype, axis, lower, upper in _leg_joint_expectations(design):
        j = joints[name]
        assert j.type == jtype
        np.testing.assert_allclose(j.axis, axis, atol=1e-12)
        assert j.limit.lower == pytest.approx(lower, abs=1e-8)
        assert j.limit.upper == pytest.approx(upper, abs=1e-8)
    b = design.body
    for slot in LEG_SLOTS:
        hip, foot = joints[f"{slot}_hip"], joints[f"{slot}_foot"]
        sx, sy = (1 if slot[0] == "F" else -1), (1 if slot[1] == "L" else -1)
        assert (hip.parent, hip.child, foot.parent, foot.child) == ("body", f"{slot}_thigh", f"{slot}_thigh",
                                                                    f"{slot}_foot")
        np.testing.assert_allclose(hip.origin[:3, 3], [sx * b.hip_x_m, sy * b.hip_y_m, b.hip_z_m], atol=1e-9)
        np.testing.assert_allclose(foot.origin[:3, 3], [0, 0, -design.leg_at(slot).total_length_m], atol=1e-9)
        np.testing.assert_allclose(hip.origin[:3, :3], np.eye(3), atol=1e-12)


@pytest.mark.parametrize("index", INDICES)
def test_every_link_has_a_physical_inertia(parsed, index):
    """Every link has an inertial with positive mass and a symmetric positive-definite inertia whose principal
    moments satisfy the triangle inequality (I1 + I2 >= I3), and the link masses add up to the design's."""
    robot = parsed[index][1].robot
    assert len(robot.links) == 9
    for link in robot.links:
        assert link.inertial is not None, link.name
        assert link.inertial.mass > 0, link.name
        inertia = np.asarray(link.inertial.inertia)
        np.testing.assert_allclose(inertia, inertia.T, atol=1e-15)
        moments = np.sort(np.linalg.eigvalsh(inertia))
        assert moments[0] > 0, link.name
        assert moments[0] + moments[1] >= moments[2] * (1 - 1e-9), link.name
    assert sum(link.inertial.mass for link in robot.links) == pytest.approx(DESIGNS[index].total_mass_kg, abs=1e-9)


@pytest.mark.parametrize("index", INDICES)
def test_link_masses_follow_the_design(parsed, index):
    """Body = base mass; each thigh = knee servo + leg mass outside the foot; each foot = the foot carriage."""
    design = DESIGNS[index]
    masses = {link.name: link.inertial.mass for link in parsed[index][1].robot.links}
    assert masses["body"] == pytest.approx(design.body.base_mass_kg, abs=1e-9)
    for slot in LEG_SLOTS:
        leg = design.leg_at(slot)
        assert masses[f"{slot}_thigh"] == pytest.approx(design.body.knee_servo_mass_kg + leg.thigh_mass_kg, abs=1e-9)
        assert masses[f"{slot}_foot"] == pytest.approx(leg.foot_mass_kg, abs=1e-9)


@pytest.mark.parametrize("index", INDICES)
def test_body_feet_and_thighs_collide_and_feet_have_friction(parsed, index):
    """The body collides as its box; each foot as a sphere of foot_radius_m resting on the foot point (the foot
    link's origin), or, with foot_capsule, as a capsule across the foot (axis y, foot_width_m long in all) whose
    lowest line passes through the foot point; each thigh as
    a capsule of femur_radius_m whose axis runs from the hip to the knee of the study's model (mirrored into the
    slot). Without leg collisions only body and feet collide. Each foot declares the body's foot friction as
    <contact><lateral_friction>."""
    design = DESIGNS[index]
    b = design.body
    path, _ = parsed[index]
    shapes = collision_shapes(design_to_urdf(design))
    assert sorted(shapes) == sorted(["body"] + [f"{s}_{part}" for s in LEG_SLOTS for part in ("foot", "thigh")])
    ((tag, attrs, xyz, _),) = shapes["body"]
    assert tag == "box" and np.allclose(attrs["size"], b.size_m) and np.allclose(xyz, 0.0)
    capsule = collision_shapes(design_to_urdf(replace(design, body=replace(b, foot_capsule=True))))
    for slot in LEG_SLOTS:
        for tag_wanted, ((tag, attrs, xyz, _),) in [("sphere", shapes[f"{slot}_foot"]),
                                                     ("capsule", capsule[f"{slot}_foot"])]:
            assert tag == tag_wanted and attrs["radius"] == pytest.approx(b.foot_radius_m)
            assert xyz[2] - attrs["radius"] == pytest.approx(0.0, abs=1e-12)  # its bottom at the foot point
            np.testing.assert_allclose(xyz[:2], 0.0, atol=1e-12)
        ((_, attrs, _, rot),) = capsule[f"{slot}_foot"]
        assert attrs["length"] + 2 * attrs["radius"] == pytest.approx(b.foot_width_m)
        np.testing.assert_allclose(np.abs(rot[:, 2]), [0, 1, 0], atol=1e-8)  # the axis runs across the foot
        ((tag, attrs, xyz, rot),) = shapes[f"{slot}_thigh"]
        leg = design.leg_at(slot)
        sx, sy = (1 if slot[0] == "F" else -1), (1 if slot[1] == "L" else -1)
        knee = np.array(leg.build.knee_m) * [sx, sy, 1]
        ends = sorted([tuple(xyz + s * 0.5 * attrs["length"] * rot[:, 2]) for s in (1, -1)], key=lambda e: e[2])
        assert tag == "capsule" and attrs["radius"] == pytest.approx(b.femur_radius_m)
        np.testing.assert_allclose([ends[0], ends[1]], sorted([tuple(knee), (0, knee[1], 0)], key=lambda e: e[2]),
                                   atol=1e-8)
    bare = collision_shapes(design_to_urdf(design, leg_collisions=False))
    assert sorted(bare) == sorted(["body"] + [f"{s}_foot" for s in LEG_SLOTS])
    # yourdfpy does not keep <contact>; read it from the XML.
    root = ET.parse(path).getroot()
    friction = {link.get("name"): link.find("contact/lateral_friction") for link in root.iter("link")}
    for name, el in friction.items():
        if name.endswith("_foot"):
            assert float(el.get("value")) == b.foot_friction
        else:
            assert el is None, name


# ---------------------------------------------------------------- PyBullet's reading

@pytest.mark.parametrize("index", INDICES)
def test_pybullet_reads_masses_inertias_joints_and_friction(client, parsed, index):
    """Loaded with URDF_USE_INERTIA_FROM_FILE, PyBullet's link masses sum to the design mass (1e-6 kg), every
    link's centre of mass (link frame) and inertia tensor (its principal moments turned by its principal axes)
    are the file's, and joint names, types, axes and limits and foot friction are the design's."""
    design = DESIGNS[index]
    path, urdf = parsed[index]
    body = client.loadURDF(str(path), flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
    links = {link.name: link for link in urdf.robot.links}
    assert client.getNumJoints(body) == 8
    total = client.getDynamicsInfo(body, -1)[0]

    def assert_inertial_is_the_files(dyn, link):
        declared = np.asarray(link.inertial.inertia)
        np.testing.assert_allclose(sorted(dyn[2]), np.sort(np.linalg.eigvalsh(declared)), rtol=1e-6)
        axes = np.array(client.getMatrixFromQuaternion(dyn[4])).reshape(3, 3)
        np.testing.assert_allclose(axes @ np.diag(dyn[2]) @ axes.T, declared, rtol=0,
                                   atol=1e-6 * np.abs(declared).max())
        np.testing.assert_allclose(dyn[3], link.inertial.origin[:3, 3], rtol=0, atol=1e-9)

    assert_inertial_is_the_files(client.getDynamicsInfo(body, -1), links["body"])
    np.testing.assert_allclose(client.getDynamicsInfo(body, -1)[3], design.body.com_m, atol=1e-9)
    expected = {name: rest for name, *rest in _leg_joint_expectations(design)}
    for j in range(8):
        info = client.getJointInfo(body, j)
        name, link_name = info[1].decode(), info[12].decode()
        jtype, axis, lower, upper = expected[name]
        assert name == PB_JOINT_NAMES[j]
        assert info[2] == {"revolute": pybullet.JOINT_REVOLUTE, "prismatic": pybullet.JOINT_PRISMATIC}[jtype]
        # PyBullet gives the axis in the child link's inertial frame (its principal axes).
        inertial_axes = np.array(client.getMatrixFromQuaternion(client.getDynamicsInfo(body, j)[4])).reshape(3, 3)
        np.testing.assert_allclose(inertial_axes @ np.asarray(info[13]), axis, atol=1e-9)
        assert (info[8], info[9]) == (pytest.approx(lower, abs=1e-8), pytest.approx(upper, abs=1e-8))
        dyn = client.getDynamicsInfo(body, j)
        total += dyn[0]
        assert_inertial_is_the_files(dyn, links[link_name])
        if name.endswith("_foot"):
            assert dyn[1] == pytest.approx(design.body.foot_friction)
    assert total == pytest.approx(design.total_mass_kg, abs=1e-6)


def test_protocol_joint_names_pair_with_pybullet_joints():
    """Protocol joint k (hip/knee) is driven through PyBullet joint k (hip/foot slider) of the same leg."""
    for proto, pb_name in zip(JOINT_NAMES, PB_JOINT_NAMES):
        assert proto.split("_")[0] == pb_name.split("_")[0]
        assert (proto.endswith("hip")) == (pb_name.endswith("hip"))
    assert math.isclose(HIP_LIMITS_RAD[1], math.pi / 2) and math.isclose(HIP_LIMITS_RAD[0], -math.pi / 2)
