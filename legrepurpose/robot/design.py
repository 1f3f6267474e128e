"""Legs, the robot body and the 15 quadruped designs: the one home of every physical quantity.

Numpy-free and torch-free on purpose: every other layer (URDF, simulation,
observation, figures, hardware) reads its numbers from here.

Units are in the field names. Leg conventions follow the robot protocol: knee
angle 0 is the foot at full extension, positive retracts the foot towards the
hip. Table I's linear leg (retraction = knee angle x moment arm) gives the
design parameters; the leg as built, its four-bar linkage and flexures, is
`legrepurpose.robot.linkage`.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, dataclass, field, fields
from functools import partial
from pathlib import Path

from ..fields import check_range

GRAVITY_M_PER_S2 = 9.81


class DesignError(ValueError):
    """A leg or design definition that violates a physical or naming rule."""


in_range = partial(check_range, error=DesignError)
"""`fields.check_range` raising DesignError."""


@dataclass(frozen=True)
class LegBuild:
    """Where a leg's parts sit on the robot as built (the study's MuJoCo model at full extension).

    Coordinates are in the leg's outboard frame: origin at the hip, x away from
    the body's centre along its length (forward for front legs, backward for
    rear ones), y away from it across (left for left legs), z up. The URDF
    mirrors them into each slot.
    """

    knee_m: tuple[float, float, float]
    """The knee joint, where the femur ends; the thigh's collision capsule runs from the hip to it."""
    knee_servo_m: tuple[float, float, float]
    """Centre of the knee servo."""
    knee_servo_pitch_rad: float
    """The knee servo box's rotation about y in the outboard frame (the study's `knee_servo_pitch`, mirrored)."""
    linkage_mass_kg: float
    """The study's femur and linkage laminate: every part of the leg but the foot and the coupler it sits on
    (and, for legs without a parallel spring, without the parallel spring's two links)."""
    linkage_com_m: tuple[float, float, float]
    """Centre of mass of that laminate."""
    linkage_inertia_kgm2: tuple[float, float, float, float, float, float]
    """Its inertia about its centre of mass: (ixx, iyy, izz, ixy, ixz, iyz)."""


@dataclass(frozen=True)
class Leg:
    """One pogo-stick-like laminate leg (paper Section II-A.2, Table I).

    The five design parameters are those of the study's design space; the
    masses are our estimates (see `SIX_LEGS`).
    """

    name: str
    """Short identifier, e.g. 'd_vx'."""
    offset_m: float
    """Hip-to-foot distance at full retraction (the rigid part of the leg)."""
    travel_m: float
    """Total linear travel of the foot along the leg axis."""
    input_range_rad: float
    """Knee servo rotation over the whole foot travel."""
    parallel_stiffness_nm_per_rad: float
    """Parallel spring (resists retraction, in parallel with the knee servo), at the knee."""
    series_stiffness_nm_per_rad: float
    """Series spring (between the knee-driven carriage and the foot), at the knee."""
    leg_mass_kg: float = 0.032
    """Mass of the leg's laminate, linkage and springs (knee servo excluded)."""
    foot_mass_kg: float = 0.010
    """Part of `leg_mass_kg` that slides with the foot (foot, slider, half the series spring)."""
    build: LegBuild | None = None
    """Where the leg's parts sit (the study's model); None: the knee servo 15 mm below the hip and the femur
    and linkage as a slender rod along the rigid offset."""

    def __post_init__(self) -> None:
        owner = f"leg '{self.name}'"
        if not self.name or not isinstance(self.name, str):
            raise DesignError(f"{owner}: field 'name' must be a non-empty string")
        in_range(owner, "offset_m", self.offset_m, 0.01, 0.30)
        in_range(owner, "travel_m", self.travel_m, 0.001, 0.20)
        if self.travel_m >= self.total_length_m * 0.95:
            raise DesignError(
                f"{owner}: field 'travel_m' = {self.travel_m} must be shorter than the leg "
                f"(allowed range (0, {0.95 * self.total_length_m:.4f}] m for total length {self.total_length_m} m)"
            )
        in_range(owner, "input_range_rad", self.input_range_rad, 0.05, 3.0)
        in_range(owner, "parallel_stiffness_nm_per_rad", self.parallel_stiffness_nm_per_rad, 0.0, 10.0)
        in_range(owner, "series_stiffness_nm_per_rad", self.series_stiffness_nm_per_rad, 1e-3, 50.0)
        in_range(owner, "leg_mass_kg", self.leg_mass_kg, 0.001, 0.5)
        in_range(owner, "foot_mass_kg", self.foot_mass_kg, 0.001, self.leg_mass_kg)
        if self.build is not None and not isinstance(self.build, LegBuild):
            raise DesignError(f"{owner}: field 'build' must be a LegBuild or None, not {type(self.build).__name__}")

    @property
    def total_length_m(self) -> float:
        """Hip-to-foot distance at full extension: offset + travel."""
        return self.offset_m + self.travel_m

    @property
    def mid_length_m(self) -> float:
        """Hip-to-foot distance at mid travel (the nominal standing length)."""
        return self.offset_m + 0.5 * self.travel_m

    @property
    def moment_arm_m(self) -> float:
        """Foot travel per knee radian: travel / input range."""
        return self.travel_m / self.input_range_rad

    @property
    def parallel_stiffness_n_per_m(self) -> float:
        """Parallel stiffness along the foot travel: rotational stiffness / moment arm^2."""
        return self.parallel_stiffness_nm_per_rad / self.moment_arm_m**2

    @property
    def series_stiffness_n_per_m(self) -> float:
        """Series stiffness along the foot travel: rotational stiffness / moment arm^2."""
        return self.series_stiffness_nm_per_rad / self.moment_arm_m**2

    @property
    def thigh_mass_kg(self) -> float:
        """Leg mass that rotates with the hip but not with the foot (knee servo excluded)."""
        return self.leg_mass_kg - self.foot_mass_kg

    def design_vector(self) -> tuple[float, float, float, float, float]:
        """The five design parameters in the study's order (offset, travel, input range, k_parallel, k_series)."""
        return (
            self.offset_m,
            self.travel_m,
            self.input_range_rad,
            self.parallel_stiffness_nm_per_rad,
            self.series_stiffness_nm_per_rad,
        )


# Table I / data/reference/legs.csv. Leg masses are not published as such: each is (the study's simulated mass
# of the symmetric design - the 0.3632 kg of body and knee servos) / 4 from designs.csv, exact to its 1 mg
# (the laminate of the study's model, fbrl/model.xml at density 1820 kg/m^3 with each leg's link sizes from
# authors_leg_model.json, weighs the same to 1 ug; legs without a parallel spring, d_h and d_l, lack its two
# links there). The foot carriage is our choice, 10 g for every leg and 20 g for d_k (docs/model.md: the
# explicit 2 ms step needs it), where the study's foot and coupler weigh 3.5-9.7 g.
#
# `LegBuild` numbers: the study's model at full extension, mirrored into the outboard frame (knee, knee servo
# and the laminate other than foot and coupler: mass, centre of mass and inertia about it). Source:
# authors_leg_model.json (mujoco_params) in fbrl/model.xml of the public repository idealabasu/curating-legs;
# tests/unit/robot/test_design.py recomputes them from the package's copy of authors_leg_model.json.
_BUILDS = {
    "d_vx": LegBuild((0.018138, -0.01565, -0.051735), (0.024810, -0.028, -0.048309), -0.474436, 0.0275520,
                     (0.004170, 0.002358, -0.047644),
                     (1.2496e-05, 1.49706e-05, 1.27834e-05, 1.154e-07, -1.0424e-06, 6.502e-07)),
    "d_wz": LegBuild((0.026723, -0.01565, -0.008384), (0.026970, -0.028, -0.000888), -1.537875, 0.0271416,
                     (0.010348, 0.003745, -0.007445),
                     (7.1963e-06, 1.22397e-05, 1.47897e-05, -1.378e-07, -8.024e-07, -6.673e-07)),
    "d_COT": LegBuild((0.010481, -0.01565, -0.080028), (0.017795, -0.028, -0.078367), -0.223288, 0.0277320,
                      (-0.001657, 0.001383, -0.072162),
                      (1.8949e-05, 2.07909e-05, 1.27289e-05, 3.885e-07, -1.8445e-06, 2.6277e-06)),
    "d_h": LegBuild((0.019974, -0.01565, -0.019698), (0.023621, -0.028, -0.013144), -1.062998, 0.0164712,
                    (0.012696, -0.001034, -0.017000),
                    (4.8082e-06, 4.2302e-06, 5.6792e-06, -4.977e-07, 2.925e-07, 3.025e-07)),
    "d_l": LegBuild((0.029610, -0.01565, 0.014003), (0.024936, -0.028, 0.019869), -2.243583, 0.0233801,
                    (0.015367, -0.000603, 0.005124),
                    (1.0895e-05, 1.33315e-05, 9.3386e-06, -5.869e-07, -4.0612e-06, -2.211e-07)),
    "d_k": LegBuild((0.003838, -0.01565, -0.028718), (0.010762, -0.028, -0.025835), -0.394696, 0.0206285,
                    (-0.000103, 0.003329, -0.018411),
                    (8.8295e-06, 6.2175e-06, 6.1651e-06, 8.12e-08, 6.354e-07, -1.1885e-06)),
}
SIX_LEGS: tuple[Leg, ...] = (
    Leg("d_vx", 0.08, 0.04, 0.6, 0.1, 1.6, leg_mass_kg=0.03229075, build=_BUILDS["d_vx"]),
    Leg("d_wz", 0.04, 0.02, 0.3, 0.1, 1.6, leg_mass_kg=0.0313445, build=_BUILDS["d_wz"]),
    Leg("d_COT", 0.12, 0.02, 0.3, 0.2, 1.6, leg_mass_kg=0.03247825, build=_BUILDS["d_COT"]),
    Leg("d_h", 0.04, 0.02, 0.6, 0.0, 2.0, leg_mass_kg=0.019988, build=_BUILDS["d_h"]),
    Leg("d_l", 0.04, 0.10, 1.5, 0.0, 1.2, leg_mass_kg=0.03306725, build=_BUILDS["d_l"]),
    Leg("d_k", 0.10, 0.02, 0.9, 0.1, 2.0, leg_mass_kg=0.028417, foot_mass_kg=0.020, build=_BUILDS["d_k"]),
)


@dataclass(frozen=True)
class Servo:
    """A position servo (XC330-T181-T as the study modelled it)."""

    gain_nm_per_rad: float = 1.822
    """Proportional gain on the position error."""
    torque_limit_nm: float = 0.577
    """Saturation of the proportional torque (stall torque)."""
    damping_nms_per_rad: float = 0.0508
    """Viscous joint damping; caps the no-load speed near torque_limit / damping = 11.4 rad/s."""
    rotor_inertia_kgm2: float = 5.17e-4
    """Reflected rotor inertia (joint armature)."""
    friction_nm: float = 0.0223
    """Coulomb friction torque."""
    torque_constant_nm_per_a: float = 0.60
    """Torque per ampere of motor current (used by the hardware side for power)."""
    backlash_rad: float = 0.0
    """Dead band of the gear train between the servo's output and its joint (0: rigid coupling)."""

    @property
    def no_load_speed_rad_per_s(self) -> float:
        """Speed at which damping balances the saturated torque."""
        return self.torque_limit_nm / self.damping_nms_per_rad


@dataclass(frozen=True)
class Body:
    """The robot body shared by every design (masses from the study's model)."""

    plate_mass_kg: float = 0.012
    """Each of the two body plates."""
    n_plates: int = 2
    hip_servo_mass_kg: float = 0.029
    knee_servo_mass_kg: float = 0.0345
    """Carried on the leg's thigh link, close to the hip."""
    microcontroller_mass_kg: float = 0.0425
    battery_mass_kg: float = 0.0427
    size_m: tuple[float, float, float] = (0.17, 0.07, 0.03)
    """Collision box of the body (x along heading, y left, z up)."""
    hip_x_m: float = 0.065
    """Hips at (+-hip_x, +-hip_y) from the body centre."""
    hip_y_m: float = 0.0425
    hip_z_m: float = 0.0
    foot_radius_m: float = 0.006
    """Radius of the foot's collision sphere (or capsule, `foot_capsule`), placed with its bottom at the foot
    point, so that the foot point itself touches the floor. The laminate tip is 3 mm thick and `foot_width_m`
    wide; Bullet contacts a sphere on a box exactly and ahead of the foot, which keeps feet within 2 mm of the
    floor (docs/model.md, "Foot")."""
    foot_friction: float = 1.0
    """Foot friction coefficient; Bullet multiplies it with the floor's."""
    servo: Servo = field(default_factory=Servo)
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.00407638)
    """Centre of mass of the body link (plates, hip servos, microcontroller, battery) from the body centre (the
    hips' plane): the microcontroller sits on top. Source: the boxes of fbrl/model.xml (idealabasu/curating-legs)."""
    inertia_kgm2: tuple[float, float, float] = (5.37267e-05, 4.79405e-04, 4.80075e-04)
    """Principal inertia (ixx, iyy, izz) of the body link about its centre of mass, axes along the body's
    (symmetric in x and y, so no products). Same source as `com_m`."""
    foot_width_m: float = 0.015
    """Width of the foot across the leg (y): the study's 15 mm foot; the collision capsule's whole length."""
    foot_capsule: bool = False
    """True: the foot collides as a capsule across its width (axis y, `foot_width_m` long in all, its bottom line
    through the foot point), the robot's line contact; Bullet's capsule-box contact then lets feet sink 2-5 mm
    under random targets (measured), so the default is the sphere."""
    femur_radius_m: float = 0.008
    """Radius of a thigh's collision capsule along the femur (hip to knee): half the femur's 16 mm depth."""
    knee_servo_size_m: tuple[float, float, float] = (0.034, 0.023, 0.020)
    """The knee servo's box (its own inertia), as in the study's model."""

    @property
    def foot_half_length_m(self) -> float:
        """Half the straight part of the foot's collision capsule (0 for the sphere)."""
        return max(0.5 * self.foot_width_m - self.foot_radius_m, 0.0) if self.foot_capsule else 0.0

    @property
    def base_mass_kg(self) -> float:
        """Mass of the rigid body link: plates, hip servos, electronics, battery."""
        return (
            self.n_plates * self.plate_mass_kg
            + 4 * self.hip_servo_mass_kg
            + self.microcontroller_mass_kg
            + self.battery_mass_kg
        )

    @property
    def mass_without_legs_kg(self) -> float:
        """Body plus the four knee servos: everything but the laminate legs."""
        return self.base_mass_kg + 4 * self.knee_servo_mass_kg


BODY = Body()

# Joint order of the robot protocol: FL hip, FL knee, FR hip, FR knee, RL hip, RL knee, RR hip, RR knee.
LEG_SLOTS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
JOINT_NAMES: tuple[str, ...] = tuple(f"{slot}_{j}" for slot in LEG_SLOTS for j in ("hip", "knee"))
MAX_MID_LENGTH_DIFFERENCE_M = 0.04
"""Designs whose front and rear mid-travel lengths differ by more than this were excluded (paper II-A.3)."""


@dataclass(frozen=True)
class Design:
    """A quadruped: one leg type at the front pair, one at the rear pair."""

    name: str
    front: Leg
    rear: Leg
    body: Body = BODY

    def leg_at(self, slot: str) -> Leg:
        """The leg mounted at slot 'FL', 'FR', 'RL' or 'RR'."""
        return self.front if slot.startswith("F") else self.rear

    @property
    def legs(self) -> tuple[Leg, Leg, Leg, Leg]:
        """Legs in protocol order FL, FR, RL, RR."""
        return (self.front, self.front, self.rear, self.rear)

    @property
    def total_mass_kg(self) -> float:
        """Body, knee servos and four legs."""
        return self.body.mass_without_legs_kg + 2 * self.front.leg_mass_kg + 2 * self.rear.leg_mass_kg

    @property
    def weight_n(self) -> float:
        """Total weight under standard gravity."""
        return self.total_mass_kg * GRAVITY_M_PER_S2

    @property
    def start_height_m(self) -> float:
        """Initial body-centre height: the longer leg's full length (study's rule; the foot point is the bottom)."""
        return max(self.front.total_length_m, self.rear.total_length_m)

    def joint_limits_rad(self) -> list[tuple[float, float]]:
        """(lower, upper) of each of the 8 servo joints, protocol order."""
        limits = []
        for leg in self.legs:
            limits.append(HIP_LIMITS_RAD)
            limits.append((0.0, leg.input_range_rad))
        return limits

    def nominal_joint_angles_rad(self) -> list[float]:
        """Action-zero pose: hips 0, knees at half their input range."""
        return [a for leg in self.legs for a in (0.0, 0.5 * leg.input_range_rad)]


HIP_LIMITS_RAD = (-math.pi / 2, math.pi / 2)
"""Hip servo range: the leg may swing a quarter turn either way of straight down."""


def build_designs(legs: tuple[Leg, ...] | list[Leg], body: Body = BODY) -> list[Design]:
    """All front/rear combinations with repetition of `legs`, in itertools order, minus the mismatched ones.

    A pair is dropped when its mid-travel lengths differ by more than
    MAX_MID_LENGTH_DIFFERENCE_M (plus 1 um for rounding), as in paper II-A.3.
    """
    designs = []
    for front, rear in itertools.combinations_with_replacement(legs, 2):
        if abs(front.mid_length_m - rear.mid_length_m) > MAX_MID_LENGTH_DIFFERENCE_M + 1e-6:
            continue
        designs.append(Design(f"{front.name}__{rear.name}", front, rear, body))
    return designs


DESIGNS: list[Design] = build_designs(SIX_LEGS)
"""The study's 15 designs, index = the paper's delta index."""


def get_design(index_or_name: int | str, designs: list[Design] | None = None) -> Design:
    """Look a design up by index or name, with an error that names the allowed values."""
    designs = DESIGNS if designs is None else designs
    if isinstance(index_or_name, str) and not index_or_name.lstrip("-").isdigit():
        for d in designs:
            if d.name == index_or_name:
                return d
        raise DesignError(f"design: unknown name {index_or_name!r}; allowed: {[d.name for d in designs]}")
    i = int(index_or_name)
    if not 0 <= i < len(designs):
        raise DesignError(f"design: index {i} is outside the allowed range [0, {len(designs) - 1}]")
    return designs[i]


def design_label(design: int | str | Design, designs: list[Design] | None = None) -> str:
    """The one way every table, figure and selection names a design: 'δ2 front d_vx / rear d_l'.

    The paper writes designs as [rear, front] (δ2 = [d_l, d_vx]); naming both
    slots leaves no doubt which leg is where. `design` is an index, a name or a
    Design of `designs` (default the study's 15).
    """
    designs = DESIGNS if designs is None else designs
    d = design if isinstance(design, Design) else get_design(design, designs)
    i = designs.index(d) if d in designs else None
    return f"{'δ' + str(i) + ' ' if i is not None else d.name + ': '}front {d.front.name} / rear {d.rear.name}"


def leg_table_rows(legs=SIX_LEGS) -> list[dict]:
    """Each leg's parameters and derived properties as a flat dict (for tables and JSON)."""
    rows = []
    for leg in legs:
        row = asdict(leg)
        row.update(
            total_length_m=leg.total_length_m,
            moment_arm_m=leg.moment_arm_m,
            parallel_stiffness_n_per_m=leg.parallel_stiffness_n_per_m,
            series_stiffness_n_per_m=leg.series_stiffness_n_per_m,
        )
        rows.append(row)
    return rows


def design_table_rows(designs: list[Design] | None = None) -> list[dict]:
    """One row per design with its derived properties."""
    designs = DESIGNS if designs is None else designs
    return [
        {
            "index": i,
            "name": d.name,
            "label": design_label(i, designs),
            "front": d.front.name,
            "rear": d.rear.name,
            "mass_kg": d.total_mass_kg,
            "front_mid_length_m": d.front.mid_length_m,
            "rear_mid_length_m": d.rear.mid_length_m,
            "start_height_m": d.start_height_m,
        }
        for i, d in enumerate(designs)
    ]


def format_design_table(designs: list[Design] | None = None) -> str:
    """The design table as fixed-width text; each row ends with the design's label (`design_label`)."""
    designs = DESIGNS if designs is None else designs
    header = (f"{'#':>2}  {'front':<6} {'rear':<6} {'mass kg':>8} {'L_mid F m':>9} {'L_mid R m':>9} "
              f"{'k_s F N/m':>9} {'k_s R N/m':>9}  design")
    lines = [header, "-" * (len(header) + 20)]
    for i, d in enumerate(designs):
        lines.append(
            f"{i:>2}  {d.front.name:<6} {d.rear.name:<6} {d.total_mass_kg:>8.4f} {d.front.mid_length_m:>9.3f} "
            f"{d.rear.mid_length_m:>9.3f} {d.front.series_stiffness_n_per_m:>9.0f} "
            f"{d.rear.series_stiffness_n_per_m:>9.0f}  {design_label(i, designs)}"
        )
    return "\n".join(lines)


_LEG_FIELDS = {f.name for f in fields(Leg)}


def load_user_designs(path: str | Path, base_legs=SIX_LEGS, body: Body = BODY) -> tuple[list[Leg], list[Design]]:
    """Read extra legs and designs from a YAML or JSON file.

    Format: ``{"legs": [{name, offset_m, travel_m, input_range_rad,
    parallel_stiffness_nm_per_rad, series_stiffness_nm_per_rad, [leg_mass_kg,
    foot_mass_kg]}...], "designs": [{"name": ..., "front": leg name, "rear":
    leg name}...]}``. Returns (all legs, the study's designs followed by the
    user's). Raises DesignError naming the offending field.
    """
    path = Path(path)
    if path.is_dir():
        raise DesignError(f"{path} is a folder; expected a YAML or JSON file of extra legs and designs")
    text = path.read_text()
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
            problem = getattr(e, "problem", None) or type(e).__name__
            raise DesignError(f"{path}: not valid YAML{where}: {problem}") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise DesignError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}): {e.msg}") from None
    if not isinstance(data, dict):
        raise DesignError(f"{path}: top level must be a mapping with keys 'legs' and/or 'designs'")
    unknown = set(data) - {"legs", "designs"}
    if unknown:
        raise DesignError(f"{path}: unknown top-level key(s) {sorted(map(str, unknown))}; allowed: 'legs', 'designs'")
    for key in ("legs", "designs"):
        entries = data.get(key) or []
        if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
            raise DesignError(f"{path}: field '{key}' must be a list of mappings (one per {key[:-1]})")
    try:
        return _user_legs_and_designs(data, base_legs, body)
    except DesignError as e:
        raise DesignError(f"{path}: {e}") from None


_DESIGN_FIELDS = {"name", "front", "rear"}


def _user_legs_and_designs(data: dict, base_legs, body: Body) -> tuple[list[Leg], list[Design]]:
    """`load_user_designs` on the file's parsed content (a mapping whose 'legs' and 'designs' are lists of
    mappings)."""
    legs = {leg.name: leg for leg in base_legs}
    for i, raw in enumerate(data.get("legs", []) or []):
        unknown = set(raw) - _LEG_FIELDS
        if unknown:
            raise DesignError(f"legs[{i}]: unknown field(s) {sorted(map(str, unknown))}; "
                              f"allowed: {sorted(_LEG_FIELDS)}")
        missing = {"name", "offset_m", "travel_m", "input_range_rad", "parallel_stiffness_nm_per_rad",
                   "series_stiffness_nm_per_rad"} - set(raw)
        if missing:
            raise DesignError(f"legs[{i}]: missing field(s) {sorted(missing)}")
        if isinstance(raw.get("build"), dict):
            raw = {**raw, "build": _leg_build(raw["build"], i)}
        leg = Leg(**raw)
        if leg.name in legs:
            raise DesignError(f"legs[{i}]: field 'name' = {leg.name!r} duplicates an existing leg name")
        legs[leg.name] = leg
    designs = build_designs(base_legs, body)
    names = {d.name for d in designs}
    for i, raw in enumerate(data.get("designs", []) or []):
        unknown = set(raw) - _DESIGN_FIELDS
        if unknown:
            raise DesignError(f"designs[{i}]: unknown field(s) {sorted(map(str, unknown))}; "
                              f"allowed: {sorted(_DESIGN_FIELDS)}")
        for key in ("front", "rear"):
            if not isinstance(raw.get(key), str) or raw.get(key) not in legs:
                raise DesignError(
                    f"designs[{i}]: field '{key}' = {raw.get(key)!r} is not a known leg; allowed: {sorted(legs)}"
                )
        name = raw.get("name") or f"{raw['front']}__{raw['rear']}"
        if not isinstance(name, str):
            raise DesignError(f"designs[{i}]: field 'name' = {name!r} must be a string")
        if name in names:
            raise DesignError(f"designs[{i}]: field 'name' = {name!r} duplicates an existing design name")
        names.add(name)
        designs.append(Design(name, legs[raw["front"]], legs[raw["rear"]], body))
    return list(legs.values()), designs


def _leg_build(raw: dict, i: int) -> LegBuild:
    """A LegBuild from a user file's mapping, with an error naming the field."""
    names = [f.name for f in fields(LegBuild)]
    if set(raw) != set(names):
        raise DesignError(f"legs[{i}]: field 'build' needs exactly the fields {names}")
    return LegBuild(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})
