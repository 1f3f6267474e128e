"""The design data: the six legs, the 15 designs, derived quantities and user-supplied designs."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from legrepurpose.resources import reference_path
from legrepurpose.robot.design import (
    DESIGNS,
    SIX_LEGS,
    DesignError,
    Leg,
    get_design,
    load_user_designs,
)


def _csv(name: str) -> list[dict]:
    with open(reference_path(name), newline="") as f:
        return list(csv.DictReader(f))


LEG_ROWS = {r["name"]: r for r in _csv("legs.csv")}
DESIGN_ROWS = _csv("designs.csv")
LEGS = {leg.name: leg for leg in SIX_LEGS}


# ---------------------------------------------------------------- the 15 designs

def test_designs_are_the_filtered_combinations_in_itertools_order():
    """The designs are combinations_with_replacement of the six legs, in order, minus mid-length gaps > 0.04 m."""
    names = ["d_vx", "d_wz", "d_COT", "d_h", "d_l", "d_k"]
    mid = {n: float(LEG_ROWS[n]["offset_m"]) + 0.5 * float(LEG_ROWS[n]["travel_m"]) for n in names}
    expected = [(f, r) for f, r in itertools.combinations_with_replacement(names, 2)
                if round(abs(mid[f] - mid[r]), 9) <= 0.04]
    assert len(expected) == 15
    assert [(d.front.name, d.rear.name) for d in DESIGNS] == expected
    assert [(r["front_leg"], r["rear_leg"]) for r in DESIGN_ROWS] == expected


def test_pairs_exactly_at_the_length_limit_are_kept():
    """Pairs whose mid-travel lengths differ by exactly 0.04 m (designs 6, 8, 11) are kept despite rounding."""
    at_limit = [i for i, d in enumerate(DESIGNS) if abs(round(d.front.mid_length_m - d.rear.mid_length_m, 9)) == 0.04]
    assert at_limit == [6, 8, 11]


@pytest.mark.parametrize("index, front, rear", [(2, "d_vx", "d_l"), (8, "d_COT", "d_l"), (11, "d_h", "d_l")])
def test_paper_design_indices(index, front, rear):
    """The paper's delta_2, delta_8 and delta_11 have the published front and rear legs (paper writes [rear, front])."""
    d = get_design(index)
    assert (d.front.name, d.rear.name) == (front, rear)
    assert get_design(d.name) is d


def test_get_design_rejects_out_of_range_index_and_unknown_name():
    """Looking up a design outside [0, 14] or by an unknown name raises DesignError naming the allowed values."""
    with pytest.raises(DesignError, match=r"\[0, 14\]"):
        get_design(15)
    with pytest.raises(DesignError, match="d_vx__d_vx"):
        get_design("no_such_design")


# ---------------------------------------------------------------- derived quantities vs the study

@pytest.mark.parametrize("name", list(LEGS))
def test_leg_parameters_and_derived_quantities_match_the_study(name):
    """Each leg's parameters, total length, moment arm and linear stiffnesses equal legs.csv (Table I)."""
    leg, row = LEGS[name], LEG_ROWS[name]
    assert leg.design_vector() == pytest.approx(
        [float(row[k]) for k in ("offset_m", "travel_m", "input_range_rad",
                                 "parallel_stiffness_Nm_per_rad", "series_stiffness_Nm_per_rad")], abs=1e-12)
    assert leg.total_length_m == pytest.approx(float(row["total_length_m"]), abs=1e-9)
    assert leg.moment_arm_m == pytest.approx(float(row["moment_arm_m"]), abs=1e-6)  # csv rounds to 1 um
    assert leg.parallel_stiffness_n_per_m == pytest.approx(float(row["parallel_stiffness_N_per_m"]), rel=1e-9, abs=1e-9)
    assert leg.series_stiffness_n_per_m == pytest.approx(float(row["series_stiffness_N_per_m"]), rel=1e-9)


def test_linear_stiffness_is_rotational_over_moment_arm_squared():
    """k_linear = k_rot / r^2 with r = travel / input range (independent of the csv's rounding)."""
    for leg in SIX_LEGS:
        r = leg.travel_m / leg.input_range_rad
        assert leg.series_stiffness_n_per_m == pytest.approx(leg.series_stiffness_nm_per_rad / r**2, rel=1e-12)
        assert leg.parallel_stiffness_n_per_m == pytest.approx(leg.parallel_stiffness_nm_per_rad / r**2, rel=1e-12)


@pytest.mark.parametrize("index", range(15))
def test_total_mass_equals_the_study_within_its_rounding(index):
    """Each design's total mass equals the study's simulated mass (designs.csv sim_mass_kg, given to 1 mg)
    within half its last digit."""
    ref = float(DESIGN_ROWS[index]["sim_mass_kg"])
    assert abs(DESIGNS[index].total_mass_kg - ref) <= 5e-7 + 1e-12


# The study's model (fbrl/model.xml in idealabasu/curating-legs): laminate density, the femur's two discs
# (radius, half thickness) that model.xml sizes itself, and the body's boxes (mass, centre, half sizes).
LAMINATE_DENSITY_KG_PER_M3 = 1820.0
FEMUR_DISCS_M = ((0.008, 0.00085, "hip"), (0.02, 0.00085, "knee"))
BODY_BOXES = [(0.012, (0, 0, 0.01285), (0.06525, 0.015, 0.00085)), (0.012, (0, 0, -0.01285), (0.06525, 0.015, 0.00085)),
              (0.0425, (0, 0, 0.0216), (0.03455, 0.0147, 0.0079)), (0.0427, (0, 0, 0), (0.0225, 0.0115, 0.011))] + [
    (0.029, (sx * 0.0575, sy * 0.0115, 0), (0.017, 0.0115, 0.01)) for sx in (1, -1) for sy in (1, -1)]


def _rot_y(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])


def _lump(parts) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, centre of mass, inertia about it) of parts (mass, position, own inertia about their centre)."""
    mass = sum(m for m, _, _ in parts)
    com = sum(m * np.asarray(p, float) for m, p, _ in parts) / mass
    inertia = sum(own + m * (np.dot(p - com, p - com) * np.eye(3) - np.outer(p - com, p - com))
                  for m, p, own in ((m, np.asarray(p, float), own) for m, p, own in parts))
    return mass, com, inertia


def _box(mass: float, half, turn=np.eye(3)) -> np.ndarray:
    x, y, z = 2 * np.asarray(half, float)
    return turn @ (mass / 12 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])) @ turn.T


def _study_leg(p: dict, parallel_spring: bool) -> tuple[list, float]:
    """The laminate parts (mass, position, own inertia) of a left rear leg of the study's model at full extension,
    without the foot and its coupler, in MuJoCo's leg frame; and the foot and coupler's mass."""
    parts = []

    def box(name, y):
        half = [p[f"{name}_l"], p[f"{name}_w"], p[f"{name}_h"]]
        m = LAMINATE_DENSITY_KG_PER_M3 * 8 * np.prod(half)
        parts.append((m, [p[f"{name}_x"], y, p[f"{name}_z"]], _box(m, half, _rot_y(p[f"{name}_pitch"]))))

    box("femur", -p["femur_y"])
    for r, hh, where in FEMUR_DISCS_M:
        m = LAMINATE_DENSITY_KG_PER_M3 * np.pi * r * r * 2 * hh
        at = [0, -p["femur_y"], 0] if where == "hip" else [p["knee_x"], -p["femur_y"], p["knee_z"]]
        parts.append((m, at, np.diag([m * (3 * r * r + 4 * hh * hh) / 12, 0.5 * m * r * r,
                                      m * (3 * r * r + 4 * hh * hh) / 12])))
    for name in ["input", "ss"] + (["ps", "ps_coupler"] if parallel_spring else []):
        box(name, p[f"{name}_y"])
    for name in ("ground", "crank", "rocker"):
        box(name, 0.0)
    foot = LAMINATE_DENSITY_KG_PER_M3 * 8 * sum(p[f"{n}_l"] * p[f"{n}_w"] * p[f"{n}_h"] for n in ("coupler", "foot"))
    return parts, foot


@pytest.mark.parametrize("name", list(LEGS))
def test_leg_builds_are_the_study_model(name):
    """Each leg's LegBuild (knee, knee servo, femur and linkage mass, centre of mass and inertia) is the study's
    MuJoCo model at full extension recomputed from the package's authors_leg_model.json, mirrored into the
    outboard frame (x away from the body's centre: MuJoCo's rear-leg x flipped); the laminate (linkage + foot
    and coupler) weighs the leg's mass to 1 ug, so the total masses are the study's; the foot point is where
    the foot's tip is, at the leg's full length below the hip."""
    with open(reference_path("authors_leg_model.json")) as f:
        p = json.load(f)[name]["mujoco_params"]
    leg, build = LEGS[name], LEGS[name].build
    parts, foot = _study_leg(p, leg.parallel_stiffness_nm_per_rad > 0)
    mass, com, inertia = _lump(parts)
    flip = np.diag([-1.0, 1.0, 1.0])
    assert build.linkage_mass_kg == pytest.approx(mass, abs=1e-7)
    assert mass + foot == pytest.approx(leg.leg_mass_kg, abs=1e-6)
    np.testing.assert_allclose(build.linkage_com_m, flip @ com, atol=1e-6)
    i = flip @ inertia @ flip
    declared = np.array(build.linkage_inertia_kgm2)
    np.testing.assert_allclose(declared, [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]], rtol=1e-3, atol=1e-10)
    np.testing.assert_allclose(build.knee_m, [-p["knee_x"], -p["femur_y"], p["knee_z"]], atol=1e-6)
    np.testing.assert_allclose(build.knee_servo_m, [-p["knee_servo_x"], -p["knee_servo_y"], p["knee_servo_z"]],
                               atol=1e-6)
    turn = _rot_y(p["knee_servo_pitch"])
    np.testing.assert_allclose(flip @ turn @ flip, _rot_y(np.degrees(build.knee_servo_pitch_rad)), atol=1e-6)
    tip = np.array([p["foot_x"], 0, p["foot_z"]]) + p["foot_l"] * _rot_y(p["foot_pitch"])[:, 0]
    assert np.hypot(tip[0], tip[2] + leg.total_length_m) < 1.5e-3


def test_body_centre_of_mass_and_inertia_are_the_study_models():
    """The body link's mass, centre of mass and principal inertia are those of the study's body boxes (plates,
    hip servos, microcontroller, battery in fbrl/model.xml), to 1e-8 m and 1e-5 relative; its axes are the
    body's (no products of inertia)."""
    mass, com, inertia = _lump([(m, c, _box(m, half)) for m, c, half in BODY_BOXES])
    body = DESIGNS[0].body
    assert body.base_mass_kg == pytest.approx(mass, abs=1e-12)
    np.testing.assert_allclose(body.com_m, com, atol=1e-8)
    np.testing.assert_allclose(inertia - np.diag(np.diag(inertia)), 0.0, atol=1e-15)
    np.testing.assert_allclose(body.inertia_kgm2, np.diag(inertia), rtol=1e-5)


def test_total_mass_is_the_sum_of_its_parts():
    """Total mass = two plates + four hip and four knee servos + electronics + battery + four legs."""
    for d in DESIGNS:
        b = d.body
        parts = (b.n_plates * b.plate_mass_kg + 4 * (b.hip_servo_mass_kg + b.knee_servo_mass_kg)
                 + b.microcontroller_mass_kg + b.battery_mass_kg + sum(leg.leg_mass_kg for leg in d.legs))
        assert d.total_mass_kg == pytest.approx(parts, abs=1e-12)


# ---------------------------------------------------------------- user designs

NEW_LEG = {"name": "d_new", "offset_m": 0.06, "travel_m": 0.03, "input_range_rad": 0.6,
           "parallel_stiffness_nm_per_rad": 0.05, "series_stiffness_nm_per_rad": 1.0, "leg_mass_kg": 0.03}
NEW_DESIGN = {"name": "mine", "front": "d_new", "rear": "d_vx"}


def _write(tmp_path: Path, suffix: str, data: dict) -> Path:
    path = tmp_path / f"designs{suffix}"
    path.write_text(yaml.safe_dump(data) if suffix == ".yaml" else json.dumps(data))
    return path


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_load_user_designs_adds_a_leg_and_a_design(tmp_path, suffix):
    """A YAML or JSON file adds its leg after the six and its design after the study's 15, with the given values."""
    legs, designs = load_user_designs(_write(tmp_path, suffix, {"legs": [NEW_LEG], "designs": [NEW_DESIGN]}))
    assert [leg.name for leg in legs] == [leg.name for leg in SIX_LEGS] + ["d_new"]
    assert [d.name for d in designs[:15]] == [d.name for d in DESIGNS]
    assert len(designs) == 16
    mine = designs[15]
    assert (mine.name, mine.front.name, mine.rear.name) == ("mine", "d_new", "d_vx")
    assert mine.front == Leg(**NEW_LEG)
    assert mine.front.series_stiffness_n_per_m == pytest.approx(1.0 / 0.05**2)
    assert mine.total_mass_kg == pytest.approx(DESIGNS[0].body.mass_without_legs_kg + 2 * 0.03
                                               + 2 * LEGS["d_vx"].leg_mass_kg)
    assert mine.front.build is None


def test_user_design_name_defaults_to_front__rear(tmp_path):
    """A design given without a name is called '<front>__<rear>'."""
    _, designs = load_user_designs(_write(tmp_path, ".json", {"legs": [NEW_LEG],
                                                                "designs": [{"front": "d_l", "rear": "d_new"}]}))
    assert designs[-1].name == "d_l__d_new"


def _bad_leg(**changes) -> dict:
    return {"legs": [{**NEW_LEG, **changes}]}


@pytest.mark.parametrize("data, field, allowed", [
    (_bad_leg(series_stiffness_nm_per_rad=-1.0), "series_stiffness_nm_per_rad", "[0.001, 50.0]"),
    (_bad_leg(parallel_stiffness_nm_per_rad=-0.1), "parallel_stiffness_nm_per_rad", "[0.0, 10.0]"),
    (_bad_leg(offset_m=0.01, travel_m=0.2), "travel_m", "allowed range"),
    (_bad_leg(travel_m=0.5), "travel_m", "[0.001, 0.2]"),
    (_bad_leg(input_range_rad=0.0), "input_range_rad", "[0.05, 3.0]"),
    (_bad_leg(foot_mass_kg=0.05), "foot_mass_kg", "[0.001, 0.03]"),
    ({"legs": [NEW_LEG], "designs": [{"front": "d_new", "rear": "d_nope"}]}, "rear", "'d_vx'"),
    ({"designs": [{"front": "d_zz", "rear": "d_vx"}]}, "front", "'d_COT'"),
])
def test_invalid_user_values_raise_design_error_naming_field_and_range(tmp_path, data, field, allowed):
    """Negative stiffness, travel too long for the leg, bad ranges and unknown leg names raise DesignError whose
    message names the field and the allowed range (or the allowed names)."""
    with pytest.raises(DesignError) as err:
        load_user_designs(_write(tmp_path, ".yaml", data))
    assert f"'{field}'" in str(err.value)
    assert allowed in str(err.value)


@pytest.mark.parametrize("data, field", [
    ({"legs": [{**NEW_LEG, "name": "d_vx"}]}, "name"),
    ({"legs": [NEW_LEG, NEW_LEG]}, "name"),
    ({"designs": [{"name": "d_vx__d_vx", "front": "d_vx", "rear": "d_vx"}]}, "name"),
    ({"designs": [NEW_DESIGN | {"front": "d_l"}, NEW_DESIGN | {"front": "d_k"}]}, "name"),
])
def test_duplicate_names_raise_design_error(tmp_path, data, field):
    """A leg or design name that repeats an existing (study or user) name raises DesignError naming the field."""
    with pytest.raises(DesignError) as err:
        load_user_designs(_write(tmp_path, ".json", data))
    assert f"'{field}'" in str(err.value)
    assert "duplicate" in str(err.value)


def test_unknown_leg_field_raises_design_error_listing_the_allowed_fields(tmp_path):
    """A misspelt leg field is rejected, and the message lists the allowed field names."""
    with pytest.raises(DesignError, match="series_stiffness_nm_per_rad"):
        load_user_designs(_write(tmp_path, ".json", {"legs": [{**NEW_LEG, "stiffness": 1.0}]}))


def test_leg_rejects_non_finite_values():
    """A NaN or infinite parameter is outside every allowed range."""
    with pytest.raises(DesignError, match="offset_m"):
        Leg("x", float("nan"), 0.02, 0.3, 0.1, 1.6)
    with pytest.raises(DesignError, match="series_stiffness_nm_per_rad"):
        Leg("x", 0.05, 0.02, 0.3, 0.1, float("inf"))
