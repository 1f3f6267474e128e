"""The leg's four-bar linkage and flexures: foot travel, its Jacobian and the spring torques (numpy only).

Each laminate leg turns knee rotation into foot travel through a crossed
four-bar A-B-C-D (A the knee axis, AB the crank the knee servo drives, D fixed
to the thigh), the foot E a point of the coupler BC. Its parallel spring is a
laminate flexure (a pseudo-rigid-body torsion joint of stiffness
`parallel_flexure_k_nm_per_rad`) at the far end of a second four-bar driven by
the same input; its series spring a torsional flexure between the servo horn
and the crank. The geometry and the laminate's layer thicknesses are those of
the study's published leg model (data/reference/README.md); the closed forms
below are the loop-closure solution of both linkages and reproduce the
published curves (`authors_leg_curves.csv`) to 1e-8 (tests/unit/robot/test_linkage.py).

Knee angle theta (rad) is 0 at full extension, positive retracting, as
everywhere in the package. Foot travel s(theta) is measured along the leg
axis, the chord from the foot's position at theta = 0 to that at the full
input range (the study's convention), so s(0) = 0 and s is a little short of
Table I's travel at the full range.

For the simulator's hot loop each leg's curves are also fitted by low-order
polynomials on [0, input range] (`LegCurves`); their error against the closed
form is bounded in the tests.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np

from ..resources import reference_path
from .design import in_range

# The laminate's layers (m) and the pseudo-rigid-body constants of the study's leg model.
LINK_THIN_M, ADHESIVE_M, JOINT_M, LINK_M = 0.45e-3, 0.015e-3, 0.1e-3, 0.72e-3
COUPLER_OFFSET_M = LINK_THIN_M + 2 * ADHESIVE_M + JOINT_M + LINK_M
"""Offset of the coupler's and the foot link's centre lines from the joint line (the laminate's stack)."""
PRB_GAMMA = 0.85
"""Pseudo-rigid-body characteristic radius factor of the flexures."""
SPRING_CRANK_M = 0.020
"""Input link of the parallel spring's four-bar (A-F)."""
SPRING_GROUND_M = 0.015
"""Fixed part of the parallel spring's ground link (A-I), to which the flexure's unbent part adds."""


@dataclass(frozen=True)
class LinkageDesign:
    """One leg's linkage design vector (the study's) and its flexures' stiffness."""

    l_ab_m: float
    """Crank, from the knee axis A to the coupler joint B."""
    l_bc_m: float
    """Coupler, B to the rocker joint C."""
    l_cd_m: float
    """Rocker, C to its fixed pivot D."""
    l_ad_m: float
    """Ground link, A to D."""
    l_be_m: float
    """Coupler joint B to the foot E."""
    input_offset_rad: float
    """Crank angle from AD at knee angle 0."""
    l_ps_m: float
    """Length of the parallel spring's flexure."""
    l_ss_m: float
    """Length of the series spring's flexure."""
    input_range_rad: float
    """Knee servo rotation over the whole travel (Table I)."""
    parallel_flexure_k_nm_per_rad: float
    """Torsional stiffness of the parallel spring's flexure (at its pseudo-rigid-body joint)."""
    series_flexure_k_nm_per_rad: float
    """Torsional stiffness of the series flexure between the servo horn and the crank."""

    def __post_init__(self) -> None:
        for name in ("l_ab_m", "l_bc_m", "l_cd_m", "l_ad_m", "l_be_m", "l_ps_m", "l_ss_m"):
            in_range("linkage", name, getattr(self, name), 1e-3, 0.3)
        in_range("linkage", "input_offset_rad", self.input_offset_rad, -np.pi, np.pi)
        in_range("linkage", "input_range_rad", self.input_range_rad, 0.05, 3.0)
        in_range("linkage", "parallel_flexure_k_nm_per_rad", self.parallel_flexure_k_nm_per_rad, 0.0, 10.0)
        in_range("linkage", "series_flexure_k_nm_per_rad", self.series_flexure_k_nm_per_rad, 1e-3, 50.0)


@lru_cache(maxsize=1)
def _authors_model() -> dict:
    return json.loads(reference_path("authors_leg_model.json").read_text())


def authors_linkage(leg_name: str) -> LinkageDesign | None:
    """The published linkage of one of the study's six legs, or None for a leg the study did not build."""
    entry = _authors_model().get(leg_name)
    if entry is None:
        return None
    x = entry["linkage_design_vector"]
    return LinkageDesign(
        x["l_ab"], x["l_bc"], x["l_cd"], x["l_ad"], x["l_be"], x["input_offset"], x["l_ps"], x["l_ss"],
        entry["leg_parameters"]["input_range_rad"], entry["parallel_flexure_k_theta_nm_per_rad"],
        entry["series_flexure_k_theta_nm_per_rad"])


def _four_bar(l_ab, l_bc, l_cd, l_ad, phi, crossed: bool):
    """Joints B, C [..., 2] of a four-bar with A at the origin and D at (l_ad, 0), crank angle phi (rad)."""
    l_bd = np.sqrt(l_ad**2 + l_ab**2 - 2 * l_ad * l_ab * np.cos(phi))
    cos_bcd = (l_bc**2 + l_cd**2 - l_bd**2) / (2 * l_bc * l_cd)
    if np.any(np.abs(cos_bcd) > 1.0):
        raise ValueError("linkage: the four-bar does not close at this input angle")
    sin_bcd = np.sqrt(1.0 - cos_bcd**2) * (-1.0 if crossed else 1.0)
    t_bdc = np.arctan2(l_bc / l_bd * sin_bcd, (l_bd**2 + l_cd**2 - l_bc**2) / (2 * l_bd * l_cd))
    t_adb = np.arctan2(l_ab / l_bd * np.sin(phi), (l_bd**2 + l_ad**2 - l_ab**2) / (2 * l_bd * l_ad))
    t_adc = t_adb + t_bdc
    b = np.stack([l_ab * np.cos(phi), l_ab * np.sin(phi)], -1)
    c = np.stack([l_ad - l_cd * np.cos(t_adc), l_cd * np.sin(t_adc)], -1)
    return b, c


def _foot_and_velocity(lk: LinkageDesign, theta):
    """Foot point E and dE/dtheta [..., 2] in the linkage frame (A at the origin, D on +x)."""
    phi = np.asarray(theta, float) + lk.input_offset_rad
    b, c = _four_bar(lk.l_ab_m, lk.l_bc_m, lk.l_cd_m, lk.l_ad_m, phi, True)
    # E sits on the coupler's side, at a fixed angle from BC set by the laminate's stack.
    t_cbe = -np.arccos(COUPLER_OFFSET_M / lk.l_bc_m) - np.arccos(COUPLER_OFFSET_M / lk.l_be_m)
    coupler = np.arctan2(c[..., 1] - b[..., 1], c[..., 0] - b[..., 0])
    rocker = np.arctan2(c[..., 1], c[..., 0] - lk.l_ad_m)
    to_e = coupler + t_cbe
    e = b + lk.l_be_m * np.stack([np.cos(to_e), np.sin(to_e)], -1)
    # Velocity loop closure a w2 sin(t2 - t4) + b w3 sin(t3 - t4) = 0, with w2 = 1 (per knee radian).
    w3 = -lk.l_ab_m * np.sin(phi - rocker) / (lk.l_bc_m * np.sin(coupler - rocker))
    de = (lk.l_ab_m * np.stack([-np.sin(phi), np.cos(phi)], -1)
          + w3[..., None] * lk.l_be_m * np.stack([-np.sin(to_e), np.cos(to_e)], -1))
    return e, de


def leg_axis(lk: LinkageDesign) -> tuple[np.ndarray, np.ndarray]:
    """(foot at theta = 0 [2], unit leg axis [2]): the chord of the foot's path over the input range."""
    e, _ = _foot_and_velocity(lk, np.array([0.0, lk.input_range_rad]))
    axis = e[1] - e[0]
    return e[0], axis / np.linalg.norm(axis)


def foot_travel_m(lk: LinkageDesign, theta) -> np.ndarray:
    """Foot retraction s(theta) (m) along the leg axis, s(0) = 0; theta any shape (rad)."""
    origin, axis = leg_axis(lk)
    e, _ = _foot_and_velocity(lk, theta)
    return (e - origin) @ axis


def foot_lateral_m(lk: LinkageDesign, theta) -> np.ndarray:
    """The foot's distance (m) from the leg axis through the knee A, perpendicular to the axis."""
    _, axis = leg_axis(lk)
    e, _ = _foot_and_velocity(lk, theta)
    return e @ np.array([axis[1], -axis[0]])


def travel_jacobian_m_per_rad(lk: LinkageDesign, theta) -> np.ndarray:
    """ds/dtheta (m/rad) in closed form (velocity loop closure), theta any shape."""
    _, axis = leg_axis(lk)
    _, de = _foot_and_velocity(lk, theta)
    return de @ axis


def parallel_spring_torque_nm(lk: LinkageDesign, theta) -> np.ndarray:
    """Torque (N m) of the parallel flexure on the knee: negative (resists retraction), zero at theta = 0.

    The flexure is the rocker joint G-H of a second (open) four-bar A-F-G-H
    driven by the knee; its torsion k (angle - rest angle) is mapped to the
    input by the four-bar's static transmission (virtual work through the
    coupler FG).
    """
    theta = np.asarray(theta, float)
    h_offset = LINK_M - LINK_THIN_M
    l_gh = lk.l_ps_m * PRB_GAMMA
    l_ah = np.hypot(SPRING_GROUND_M + lk.l_ps_m * (1 - PRB_GAMMA), h_offset)
    t_had = np.arcsin(h_offset / l_ah)
    t_fah = np.pi + lk.input_offset_rad - t_had
    l_fh = np.sqrt(l_ah**2 + SPRING_CRANK_M**2 - 2 * l_ah * SPRING_CRANK_M * np.cos(t_fah))
    t_ahf = np.arcsin(SPRING_CRANK_M / l_fh * np.sin(t_fah))
    t_fhg = np.pi + t_had - t_ahf
    l_fg = np.sqrt(l_fh**2 + l_gh**2 - 2 * l_fh * l_gh * np.cos(t_fhg))
    f, g = _four_bar(SPRING_CRANK_M, l_fg, l_gh, l_ah, t_fah + theta, False)
    h = np.stack([np.full_like(theta, l_ah), np.zeros_like(theta)], -1)

    def angle(v1, v2):
        return np.arctan2(v1[..., 0] * v2[..., 1] - v1[..., 1] * v2[..., 0], (v1 * v2).sum(-1))

    flexure = (t_had - angle(g - h, h)) * lk.parallel_flexure_k_nm_per_rad
    force = flexure / l_gh / np.sin(np.pi + angle(g - f, h - g))
    return -force * np.sin(np.pi + angle(f, g - f)) * SPRING_CRANK_M


@dataclass(frozen=True)
class LegCurves:
    """Polynomial fits of one leg's curves, for vectorised evaluation in the hot loop.

    Coefficients are highest power first (numpy.polyval's order), all of length `DEGREE + 1`. The curves of
    theta cover [0, input range]; those of s cover the foot slider's travel [0, Table I's travel] (s(range)
    falls 0-2 % either side of it).
    """

    travel: tuple[float, ...]
    """s(theta) (m) from theta (rad)."""
    jacobian: tuple[float, ...]
    """ds/dtheta (m/rad) from theta: the derivative of `travel`'s polynomial."""
    crank_angle: tuple[float, ...]
    """theta (rad) from s (m): the inverse of the travel curve (the crank angle a foot position implies)."""
    crank_jacobian: tuple[float, ...]
    """ds/dtheta (m/rad) at the crank angle `crank_angle` gives, from s (m)."""
    parallel_torque: tuple[float, ...]
    """Parallel spring torque on the knee (N m) from theta (rad)."""
    series_k_nm_per_rad: float
    """Torsional stiffness of the series flexure at the crank."""
    DEGREE = 7


def _fit(x, y, degree: int) -> tuple[float, ...]:
    return tuple(np.polynomial.polynomial.Polynomial.fit(x, y, degree).convert().coef[::-1].tolist())


@cache
def leg_curves(leg) -> LegCurves:
    """The fitted curves of a `design.Leg`: its published linkage if the study built it, else Table I's
    linear leg (s = moment arm x theta, parallel torque = -k theta), exactly."""
    deg, lk = LegCurves.DEGREE, authors_linkage(leg.name)
    pad = (0.0,) * (deg - 1)
    if lk is None or abs(lk.input_range_rad - leg.input_range_rad) > 1e-9:
        r, k = leg.moment_arm_m, leg.parallel_stiffness_nm_per_rad
        return LegCurves((*pad, r, 0.0), (*pad, 0.0, r), (*pad, 1.0 / r, 0.0), (*pad, 0.0, r), (*pad, -k, 0.0),
                         leg.series_stiffness_nm_per_rad)
    # Chebyshev nodes: the least-squares fit is then close to the minimax one.
    theta = 0.5 * lk.input_range_rad * (1 - np.cos(np.linspace(0, np.pi, 200)))
    travel = _fit(theta, foot_travel_m(lk, theta), deg)
    jacobian = (0.0, *np.polyder(np.array(travel)).tolist())
    # The foot slider reaches Table I's travel, up to 2 % past s(range): fit the inverse out beyond there.
    wide = np.linspace(-0.05, 1.1, 400) * lk.input_range_rad
    s_wide = foot_travel_m(lk, wide)
    crank = _fit(s_wide, wide, deg)
    crank_jacobian = _fit(s_wide, travel_jacobian_m_per_rad(lk, wide), deg)
    torque = _fit(theta, parallel_spring_torque_nm(lk, theta), deg)
    return LegCurves(travel, jacobian, crank, crank_jacobian, torque, lk.series_flexure_k_nm_per_rad)
