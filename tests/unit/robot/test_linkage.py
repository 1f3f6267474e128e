"""The leg's linkage (legrepurpose.robot.linkage): closed-form foot travel, Jacobian and parallel-spring torque
against the study's published curves, the fits the simulator evaluates against the closed form, and the series
flexure's stiffness along the travel."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from legrepurpose.resources import reference_path
from legrepurpose.robot import linkage
from legrepurpose.robot.design import SIX_LEGS, Leg

LEGS = {leg.name: leg for leg in SIX_LEGS}


def reference_curves() -> dict[str, dict[str, np.ndarray]]:
    """Per leg, the columns of authors_leg_curves.csv as arrays."""
    out: dict[str, dict[str, list]] = {}
    with reference_path("authors_leg_curves.csv").open() as f:
        for row in csv.DictReader(f):
            cols = out.setdefault(row["leg"], {})
            for key, value in row.items():
                if key != "leg":
                    cols.setdefault(key, []).append(float(value))
    return {leg: {k: np.array(v) for k, v in cols.items()} for leg, cols in out.items()}


CURVES = reference_curves()


def test_every_study_leg_has_its_published_linkage():
    """Each of Table I's six legs has a linkage in the reference model, with Table I's input range."""
    assert sorted(CURVES) == sorted(LEGS)
    for name, leg in LEGS.items():
        lk = linkage.authors_linkage(name)
        assert lk is not None and lk.input_range_rad == pytest.approx(leg.input_range_rad)
    assert linkage.authors_linkage("not_a_leg") is None


@pytest.mark.parametrize("name", sorted(LEGS))
def test_closed_form_foot_travel_and_lateral_offset_match_the_published_curves(name):
    """Loop closure: s(theta) reproduces the published foot travel to < 0.05 mm (it does to 1e-8 m), and the
    foot's offset from the leg axis its published lateral offset, at all 11 knee angles."""
    lk, ref = linkage.authors_linkage(name), CURVES[name]
    theta = ref["knee_input_rad"]
    assert np.abs(linkage.foot_travel_m(lk, theta) - ref["foot_travel_m"]).max() < 5e-5
    assert np.abs(linkage.foot_travel_m(lk, theta) - ref["foot_travel_m"]).max() < 1e-7
    assert np.abs(linkage.foot_lateral_m(lk, theta) - ref["foot_lateral_m"]).max() < 1e-7


@pytest.mark.parametrize("name", sorted(LEGS))
def test_jacobian_is_the_derivative_of_the_travel(name):
    """ds/dtheta in closed form equals a central difference of the closed-form s (to 1e-9 m/rad) and, within
    the table's coarse spacing, the slope of the published travel between neighbouring knee angles."""
    lk, ref = linkage.authors_linkage(name), CURVES[name]
    theta = np.linspace(0.01, lk.input_range_rad - 0.01, 50)
    h = 1e-6
    fd = (linkage.foot_travel_m(lk, theta + h) - linkage.foot_travel_m(lk, theta - h)) / (2 * h)
    np.testing.assert_allclose(linkage.travel_jacobian_m_per_rad(lk, theta), fd, atol=1e-9)
    t, s = ref["knee_input_rad"], ref["foot_travel_m"]
    mid, slope = 0.5 * (t[1:] + t[:-1]), np.diff(s) / np.diff(t)
    np.testing.assert_allclose(linkage.travel_jacobian_m_per_rad(lk, mid), slope, rtol=0.01)


def test_travel_per_radian_differs_from_table_one_by_up_to_a_few_percent_at_full_range():
    """The chord travel at the full input range is 0-8 % below Table I's travel for five legs (d_k's 2 % above);
    the local ratio ds/dtheta / moment arm varies more along the way (0.63-1.11 for d_l)."""
    for name, leg in LEGS.items():
        lk = linkage.authors_linkage(name)
        ratio = linkage.foot_travel_m(lk, lk.input_range_rad) / leg.travel_m
        assert 0.9 < ratio < 1.03, name
    ratios = {name: linkage.travel_jacobian_m_per_rad(linkage.authors_linkage(name),
                                                       np.linspace(0, leg.input_range_rad, 101)) / leg.moment_arm_m
              for name, leg in LEGS.items()}
    assert ratios["d_l"].min() < 0.65 and ratios["d_l"].max() > 1.1


@pytest.mark.parametrize("name", sorted(LEGS))
def test_parallel_flexure_torque_matches_the_published_curve(name):
    """The parallel flexure through its four-bar: the torque on the knee equals minus the published torque
    (our sign: resisting retraction) to 1e-8 N m, is zero at full extension and concave (d_l's even turns over
    near its full range, as published)."""
    lk, ref = linkage.authors_linkage(name), CURVES[name]
    torque = linkage.parallel_spring_torque_nm(lk, ref["knee_input_rad"])
    np.testing.assert_allclose(torque, -ref["parallel_spring_torque_nm"], atol=1e-8)
    assert abs(torque[0]) < 1e-12 and np.all(np.diff(-torque, 2) < 0)


def test_parallel_flexure_is_concave_and_stiffer_than_table_one_at_nominal():
    """d_vx: the flexure's torque at half range is about 1.6 x Table I's linear k theta and equal to it at the
    full range (within 5 %); the curve is concave (its slope falls along the travel)."""
    leg, lk = LEGS["d_vx"], linkage.authors_linkage("d_vx")
    half, full = 0.5 * leg.input_range_rad, leg.input_range_rad
    linear = leg.parallel_stiffness_nm_per_rad
    assert -linkage.parallel_spring_torque_nm(lk, half) / (linear * half) == pytest.approx(1.66, abs=0.05)
    assert -linkage.parallel_spring_torque_nm(lk, full) / (linear * full) == pytest.approx(1.0, abs=0.05)
    theta = np.linspace(0, full, 50)
    assert np.all(np.diff(-linkage.parallel_spring_torque_nm(lk, theta), 2) < 0)


@pytest.mark.parametrize("name", sorted(LEGS))
def test_polynomial_fits_stay_close_to_the_closed_form(name):
    """The simulator's fits over the input range: travel within 0.01 mm, ds/dtheta within 1 % of its largest
    value, parallel torque within 0.2 % of its largest value, and, from the foot's position out to Table I's
    travel, the crank angle within 1 mrad and ds/dtheta there within 1 % (the worst, d_l's, 0.5 mrad and 0.7 %;
    the others' 3 urad and 0.01 %)."""
    leg, lk = LEGS[name], linkage.authors_linkage(name)
    c = linkage.leg_curves(leg)
    theta = np.linspace(0, lk.input_range_rad, 1001)
    s, jac = linkage.foot_travel_m(lk, theta), linkage.travel_jacobian_m_per_rad(lk, theta)
    torque = linkage.parallel_spring_torque_nm(lk, theta)
    assert np.abs(np.polyval(c.travel, theta) - s).max() < 1e-5
    assert np.abs(np.polyval(c.jacobian, theta) - jac).max() < 0.01 * jac.max()
    assert np.abs(np.polyval(c.parallel_torque, theta) - torque).max() < 2e-3 * np.abs(torque).max()
    wide = np.linspace(0, max(1.0, leg.travel_m / s[-1]) * lk.input_range_rad, 500)
    wide = wide[linkage.foot_travel_m(lk, wide) <= leg.travel_m + 1e-9]
    s_wide = linkage.foot_travel_m(lk, wide)
    assert np.abs(np.polyval(c.crank_angle, s_wide) - wide).max() < 1e-3
    jac_wide = linkage.travel_jacobian_m_per_rad(lk, wide)
    assert np.abs(np.polyval(c.crank_jacobian, s_wide) - jac_wide).max() < 0.01 * jac_wide.max()
    if name != "d_l":
        assert np.abs(np.polyval(c.crank_angle, s_wide) - wide).max() < 1e-5


def test_a_leg_the_study_did_not_build_gets_table_one_linear_curves_exactly():
    """A user leg (no published linkage): s = moment arm x theta, ds/dtheta = moment arm, parallel torque -k theta,
    crank angle s / moment arm, series stiffness Table I's, all exact."""
    leg = Leg("user_leg", 0.06, 0.03, 0.5, 0.15, 1.5)
    c = linkage.leg_curves(leg)
    theta = np.linspace(0, 0.5, 11)
    np.testing.assert_allclose(np.polyval(c.travel, theta), leg.moment_arm_m * theta, atol=1e-15)
    np.testing.assert_allclose(np.polyval(c.jacobian, theta), leg.moment_arm_m, atol=1e-15)
    np.testing.assert_allclose(np.polyval(c.parallel_torque, theta), -0.15 * theta, atol=1e-15)
    np.testing.assert_allclose(np.polyval(c.crank_angle, leg.moment_arm_m * theta), theta, atol=1e-12)
    np.testing.assert_allclose(np.polyval(c.crank_jacobian, leg.moment_arm_m * theta), leg.moment_arm_m, atol=1e-15)
    assert c.series_k_nm_per_rad == 1.5


def test_series_flexure_along_the_travel_is_not_linear():
    """The torsional series flexure at the crank has stiffness k / (ds/dtheta)^2 along the travel: it departs
    from Table I's linear k / moment arm^2 by more than 5 % somewhere on every leg (up to 2.5 x on d_l), which
    is why the simulator models it at the crank instead."""
    spread = {}
    for name, leg in LEGS.items():
        lk = linkage.authors_linkage(name)
        jac = linkage.travel_jacobian_m_per_rad(lk, np.linspace(0, lk.input_range_rad, 201))
        k = lk.series_flexure_k_nm_per_rad / jac**2 / leg.series_stiffness_n_per_m
        spread[name] = (k.min(), k.max())
    assert all(max(hi - 1, 1 - lo) > 0.05 for lo, hi in spread.values())
    assert spread["d_l"][1] > 2.4


def test_linkage_refuses_a_bad_field():
    """A linkage design with a link outside its range is refused with the field's name."""
    from legrepurpose.robot.design import DesignError

    good = linkage.authors_linkage("d_vx")
    with pytest.raises(DesignError, match="l_ab_m"):
        linkage.LinkageDesign(**{**good.__dict__, "l_ab_m": -0.01})
