"""The design data: the six legs, the 15 designs, derived quantities and user-supplied designs."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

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
def test_total_mass_within_ten_percent_of_the_study(index):
    """Each design's total mass is within 10 % of the study's simulated mass (designs.csv sim_mass_kg)."""
    ref = float(DESIGN_ROWS[index]["sim_mass_kg"])
    assert DESIGNS[index].total_mass_kg == pytest.approx(ref, rel=0.10)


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
    assert mine.total_mass_kg == pytest.approx(DESIGNS[0].body.mass_without_legs_kg + 2 * 0.03 + 2 * 0.0323)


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
