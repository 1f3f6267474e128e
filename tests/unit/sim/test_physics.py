"""Closed-form physics of the PyBullet leg model: springs, servos, contacts, wrench, determinism, robustness.

Each test builds robots in a fresh DIRECT client (see conftest.py). Tests that need a load on a link other than
the body, or 2 ms samples, use the SUBSTEP config (one physics step per control step; same physics).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pybullet
import pytest
from conftest import (
    SUBSTEP,
    SYMMETRIC,
    design_values,
    foot_depth_m,
    foot_load,
    hold_in_air,
    leg_values,
    make_group,
    new_client,
    run,
)

from legrepurpose.config import SimConfig
from legrepurpose.robot import linkage
from legrepurpose.robot.design import DESIGNS, GRAVITY_M_PER_S2
from legrepurpose.sim import laws, statics
from legrepurpose.sim.floors import PLATE_HALF_EXTENTS_M, Terrain
from legrepurpose.sim.robot_group import FOOT, HIP, series_stiffness_range_n_per_m

LEG_NAMES = ("d_vx", "d_wz", "d_COT", "d_h", "d_l", "d_k")
DT = SUBSTEP.physics_dt_s


def leg_linkage_values(group, fn, angle_rad: np.ndarray) -> np.ndarray:
    """[n, 4] a closed-form linkage function (`legrepurpose.robot.linkage`) of every leg at angle_rad [n, 4],
    from the design's published linkage (not the simulator's fitted curves)."""
    out = np.empty(np.shape(angle_rad))
    for i, d in enumerate(group.designs):
        for leg, lg in enumerate(d.legs):
            out[i, leg] = fn(linkage.authors_linkage(lg.name), angle_rad[i, leg])
    return out


def series_k(group) -> np.ndarray:
    """[n, 4] torsional stiffness (N m/rad) of each leg's series flexure, from the published model."""
    return np.array([[linkage.authors_linkage(lg.name).series_flexure_k_nm_per_rad for lg in d.legs]
                     for d in group.designs])


def crank_from_foot(group, foot_m: np.ndarray) -> np.ndarray:
    """[n, 4] the crank angle (rad) whose closed-form foot travel is foot_m [n, 4] (dense-table inverse)."""
    out = np.empty(np.shape(foot_m))
    for i, d in enumerate(group.designs):
        for leg, lg in enumerate(d.legs):
            lk = linkage.authors_linkage(lg.name)
            theta = np.linspace(-0.05, 1.1, 20001) * lk.input_range_rad
            out[i, leg] = np.interp(foot_m[i, leg], linkage.foot_travel_m(lk, theta), theta)
    return out


def series_twist(group) -> np.ndarray:
    """[n, 4] twist of each series flexure, crank - knee (rad): positive when the foot is pushed up past where
    the knee alone would put it."""
    return crank_from_foot(group, group.joint_pos[:, FOOT]) - group.knee


def knee_equilibrium(group, q_des: np.ndarray, foot_force_n: np.ndarray, gain: np.ndarray):
    """(knee, crank) [n, 4] (rad) where a knee servo of `gain` holding q_des balances the parallel flexure and a
    foot force F along +retraction carried by the series flexure: k (crank - knee) = J(crank) F and
    gain (q_des - knee) + tau_p(knee) + k (crank - knee) = 0 (fixed-point iteration on the closed forms)."""
    k, knee = series_k(group), q_des.copy()
    crank = knee.copy()
    for _ in range(200):
        crank = knee + leg_linkage_values(group, linkage.travel_jacobian_m_per_rad, crank) * foot_force_n / k
        tau_p = leg_linkage_values(group, linkage.parallel_spring_torque_nm, knee)
        knee = q_des + (tau_p + k * (crank - knee)) / gain
    return knee, crank


def knee_targets(group) -> np.ndarray:
    """[n, 4] the knees' nominal targets (half the input range) from the design."""
    return design_values(group, "nominal_joint_angles_rad")[:, FOOT]


def without_friction(group, joints) -> None:
    """Zero the servo friction of `joints` (HIP or FOOT columns): with stiction a joint stops anywhere within
    friction / stiffness of its equilibrium (up to 12 mrad at the servo's gain), too coarse for statics tests."""
    group.servo.friction[:, joints] = 0.0
    group.set_hip_friction(np.arange(group.n))


# ---------------------------------------------------------------- (1) series flexure and knee servo statics

@pytest.fixture(scope="module")
def loaded_feet():
    """Symmetric designs (one per leg) welded in the air, gravity off, knee friction off, each foot pushed
    along its leg.

    The four feet of a robot carry 0.25, 0.5, 0.75 and 1.0 x the leg's largest load, which twists the series
    flexure by about 20 % of the input range. Returns (group, loads [6, 4] N, twist and knee angle averaged
    over the last 0.5 s of 1 s). The resolved series springs have no damper, so the foot keeps ringing about
    its equilibrium; the time average is the static value.
    """
    c = new_client()
    group = make_group(c, [SYMMETRIC[n] for n in LEG_NAMES], SUBSTEP)
    hold_in_air(group)
    without_friction(group, FOOT)
    loads = 0.2 * leg_values(group, "input_range_rad") * series_k(group) / leg_values(group, "moment_arm_m")
    loads = loads * np.array([0.25, 0.5, 0.75, 1.0])
    rec = run(group, 500, lambda g: np.stack([series_twist(g), g.knee]), before=foot_load(loads))
    yield group, loads, rec[250:, 0].mean(0), rec[250:, 1].mean(0)
    c.disconnect()


def test_series_flexure_static_twist_is_jacobian_times_load_over_stiffness(loaded_feet):
    """Series flexure at the crank (Hooke through the linkage): under a foot load F along the leg, the flexure
    twists by crank - knee = J(crank) F / k, J = ds/dtheta of the closed-form linkage, within 3 %, for every
    leg and load."""
    group, loads, twist, _ = loaded_feet
    _, crank = knee_equilibrium(group, knee_targets(group), loads, group.servo.gain[:, FOOT])
    expected = leg_linkage_values(group, linkage.travel_jacobian_m_per_rad, crank) * loads / series_k(group)
    np.testing.assert_allclose(twist, expected, rtol=0.03)


def test_knee_servo_static_error_balances_the_flexures(loaded_feet):
    """Knee servo statics: the foot load reaches the knee as the flexure's torsion J F, and the held knee
    settles where gain (q_des - q) + tau_p(q) + J F = 0 with the parallel flexure's closed-form curve, within
    0.5 %."""
    group, loads, _, knee = loaded_feet
    expected, _ = knee_equilibrium(group, knee_targets(group), loads, group.servo.gain[:, FOOT])
    assert np.all(expected < leg_values(group, "input_range_rad"))  # the load stays below the knee's stop
    np.testing.assert_allclose(knee, expected, rtol=0.005)



def test_standing_statics_is_the_closed_form_balance(loaded_feet):
    """`sim.statics` (the one static prediction, on the simulator's fitted curves) puts each knee and crank where
    the closed-form linkage balances servo, parallel flexure and series torsion (`knee_equilibrium`), within
    0.3 mrad (the fits' error: 0.26 mrad on d_l's crank at its largest load) over loads up to 20 % of the input
    range's twist; its knee band is friction / stiffness, the stiffness the servo's gain less the flexures'
    slope (between 0.8 and 1.2 x the gain)."""
    group, loads, _, _ = loaded_feet
    predicted = statics.standing_statics(group, loads)
    knee, crank = knee_equilibrium(group, knee_targets(group), loads, group.servo.gain[:, FOOT])
    np.testing.assert_allclose(predicted.knee_rad, knee, rtol=0, atol=3e-4)
    np.testing.assert_allclose(predicted.crank_rad, crank, rtol=0, atol=3e-4)
    # The knee friction is off in this fixture: the band is zero; with the servo's friction it is f / stiffness.
    assert np.all(predicted.knee_band_rad == 0.0)
    _, stiffness = statics.knee_equilibrium_rad(group, loads)
    gain = group.servo.gain[:, FOOT]
    assert np.all((stiffness > 0.8 * gain) & (stiffness < 1.2 * gain))


# ---------------------------------------------------------------- (2) parallel flexure statics

def test_parallel_flexure_holds_a_foot_load_on_its_curve(client):
    """Parallel flexure: with the knee servo's gain, torque limit and friction zeroed, a foot load F retracts the
    knee to where the flexure's closed-form torque balances it, tau_p(q) + J(crank) F = 0 (loads chosen for
    q at 0.2-0.65 of the input range, where every flexure is still stiff enough to settle the knee), within
    2 % in q, for all six legs (every leg as built has the flexure, d_h and d_l too, though Table I gives them
    none).

    The knee's damping is set to critical for the flexure's local stiffness and rotor inertia, so the knee
    settles within the run.
    """
    group = make_group(client, [SYMMETRIC[n] for n in LEG_NAMES], SUBSTEP)
    hold_in_air(group)
    s = group.servo
    s.gain[:, FOOT] = s.limit[:, FOOT] = s.friction[:, FOOT] = 0.0
    q = leg_values(group, "input_range_rad") * np.array([0.2, 0.35, 0.5, 0.65])
    crank, k = q.copy(), series_k(group)
    for _ in range(100):  # the load that holds the knee at q, and the crank it twists the flexure to
        load = -leg_linkage_values(group, linkage.parallel_spring_torque_nm, q) / leg_linkage_values(
            group, linkage.travel_jacobian_m_per_rad, crank)
        crank = q + leg_linkage_values(group, linkage.travel_jacobian_m_per_rad, crank) * load / k
    h = 1e-4
    slope = (leg_linkage_values(group, linkage.parallel_spring_torque_nm, q - h)
             - leg_linkage_values(group, linkage.parallel_spring_torque_nm, q + h)) / (2 * h)
    s.damping[:, FOOT] = 2.0 * np.sqrt(slope * s.rotor_inertia[:, FOOT])
    rec = run(group, 750, lambda g: g.knee, before=foot_load(load))
    np.testing.assert_allclose(rec[500:].mean(0), q, rtol=0.02)


# ---------------------------------------------------------------- (3) foot vibration

def foot_mode_stiffness_n_per_m(group) -> np.ndarray:
    """[n, 4] the series flexure's stiffness along the travel at the nominal knee angle: k / J^2 (N/m)."""
    return series_k(group) / leg_linkage_values(group, linkage.travel_jacobian_m_per_rad, knee_targets(group))**2


def _released_feet(client, knee_inertia: float | None, steps: int = 250, fraction: float = 0.01,
                   hip_friction: bool = True):
    """Symmetric designs in the air, gravity off, each foot released `fraction` of the travel beyond where its
    knee puts it.

    Returns (group, series flexure twist crank - knee [steps, 6] of the FL leg sampled every 2 ms (rad), its
    value at release [6]). knee_inertia (kg m^2) replaces the knee rotor's inertia; a huge one holds the knee
    still; without `hip_friction` the hips have no friction motor (see the foot step test). The twist is the
    flexure's own coordinate (its energy is k twist^2 / 2), so a swing conserves its
    amplitude there; a small release keeps the stiffness along the travel, k / J^2, constant over the swing.
    """
    group = make_group(client, [SYMMETRIC[n] for n in LEG_NAMES], SUBSTEP)
    hold_in_air(group)
    if not hip_friction:
        without_friction(group, HIP)
    if knee_inertia is not None:
        group.servo.rotor_inertia[:, FOOT] = knee_inertia
    rest = group.carriage_retraction_m()
    release = rest + fraction * leg_values(group, "travel_m")
    for i, b in enumerate(group.bodies):
        for leg, j in enumerate(FOOT):
            client.resetJointState(b, int(j), float(release[i, leg]), 0.0)
    group._read_state()
    twist0 = group.crank_angle() - group.knee
    return group, run(group, steps, lambda g: g.crank_angle() - g.knee)[:, :, 0], twist0[:, 0]


def _zero_crossing_omega(x: np.ndarray, dt: float) -> float:
    """Angular frequency (rad/s) from the mean spacing of upward zero crossings (linear interpolation)."""
    k = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    t = (k + x[k] / (x[k] - x[k + 1])) * dt
    return 2 * np.pi / np.diff(t).mean()


def _peaks(x: np.ndarray) -> np.ndarray:
    """|x| at its local maxima."""
    a = np.abs(x)
    k = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] > a[2:])) + 1
    return a[k]


RESOLVED = ("d_vx", "d_wz", "d_COT")
"""Legs whose foot mode the 2 ms step resolves over the whole travel (omega dt <= 0.5 at the flexure's
stiffest point); d_l's reaches 0.53 (709 N/m on 10 g), d_h's 0.93 and d_k's 1.04."""


def test_resolved_foot_modes_ring_at_sqrt_k_over_m_and_decay_at_the_flexure_damping(client):
    """Foot vibration: with the knee held, a released foot rings at sqrt(k / J^2 / m_foot) within 5 % (the
    semi-implicit step raises it by 2/dt asin(w dt / 2) / w - 1 = 0.5 %, the damping lowers it by 0.5 %), and its
    peaks fall as exp(-c t / 2 m) with the laminate's damper c (ratio `flexure_damping_ratio` at the flexure's
    stiffest point) within 10 % in rate, for every leg whose foot mode is resolved over its travel (d_vx, d_wz,
    d_COT)."""
    group, x, amplitude = _released_feet(client, knee_inertia=1e6)
    k = foot_mode_stiffness_n_per_m(group)
    for r, name in enumerate(LEG_NAMES):
        leg = group.designs[r].front
        lo, hi = series_stiffness_range_n_per_m(leg)
        resolved = np.sqrt(hi / leg.foot_mass_kg) * DT <= SUBSTEP.resolved_omega_dt
        assert resolved == (name in RESOLVED), name
        if not resolved:
            continue
        c = 2 * SUBSTEP.flexure_damping_ratio * np.sqrt(hi * leg.foot_mass_kg)
        assert group.c_series[r, 0] == pytest.approx(c, rel=1e-12), name
        omega = np.sqrt(k[r, 0] / leg.foot_mass_kg)
        assert _zero_crossing_omega(x[:, r], DT) == pytest.approx(omega, rel=0.05), name
        a = np.abs(x[:, r])
        at = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] > a[2:])) + 1
        rate = -np.polyfit(at * DT, np.log(a[at]), 1)[0]
        assert rate == pytest.approx(c / (2 * leg.foot_mass_kg), rel=0.10), name
        assert a[at[0]] < amplitude[r]


def test_unresolved_foot_modes_decay(client):
    """Foot vibration of d_h, d_l and d_k (omega dt 0.53-1.04 at their stiffest): their series flexure has a
    damper of ratio 0.2 (`unresolved_damping_ratio`) there; a released foot's oscillation decays (every peak
    lower than the one before, below 5 % of the release after 50 ms for d_h and d_k, 150 ms for d_l) and never grows."""
    group, x, amplitude = _released_feet(client, knee_inertia=1e6)
    for r, name in enumerate(LEG_NAMES):
        if name in RESOLVED:
            continue
        assert group.c_series[r, 0] > 0.0, name
        peaks = _peaks(x[:, r])
        peaks = peaks[peaks > 1e-6 * amplitude[r]]  # below that, rounding noise
        assert len(peaks) >= 3, name
        assert np.all(np.diff(peaks) < 0), name
        assert np.abs(x[75 if name == "d_l" else 25:, r]).max() < 0.05 * amplitude[r], name


def test_foot_step_is_the_semi_implicit_spring_damper(client):
    """Foot integration: with the knee held, the released foot's samples obey the one-step map of a
    semi-implicit Euler spring-damper, x[n+1] = (2 - w^2 dt^2 - b) x[n] - (1 - b) x[n-1] (+ a constant: the
    fits' offset of the rest), w^2 = k_s / m with the stiffness of the simulator's own force law there,
    k_s = k (dtheta_c/ds) / J of its fitted curves (`linkage.leg_curves`; the closed form's k / J^2 is checked
    by the frequency test), and b = c dt / m with the leg's damper, to 2e-6 on a release
    of 1e-5 of the travel (over which k_s is constant). The hips' friction motors are off: a motor is a row of
    Bullet's iterative solver, and with the thigh's mass on it that row's residual reaches the stiffest foot
    (d_k) as 7e-6 of the map's coefficient, while the hip moves 1e-10 rad."""
    group, x, _ = _released_feet(client, knee_inertia=1e6, steps=60, fraction=1e-5, hip_friction=False)
    s, k_rot = group.joint_pos[:, FOOT], series_k(group)
    k = np.array([[k_rot[i, leg] * np.polyval(np.polyder(c.crank_angle), s[i, leg]) / np.polyval(c.crank_jacobian,
                                                                                                s[i, leg])
                   for leg, c in enumerate(map(linkage.leg_curves, d.legs))] for i, d in enumerate(group.designs)])
    for r, name in enumerate(LEG_NAMES):
        leg = group.designs[r].front
        a = k[r, 0] / leg.foot_mass_kg * DT**2
        b = group.c_series[r, 0] * DT / leg.foot_mass_kg
        xs = x[1:, r]
        basis = np.stack([xs[1:-1], xs[:-2], np.ones(len(xs) - 2)], 1)
        (alpha, beta, _), *_ = np.linalg.lstsq(basis, xs[2:], rcond=None)
        assert (alpha, -beta) == (pytest.approx(2 - a - b, abs=2e-6), pytest.approx(1 - b, abs=2e-6)), name


def test_foot_oscillation_with_servo_held_knee_never_grows(client):
    """Stability with the real knee: a foot released 10 % of the travel on a servo-held knee (rotor inertia,
    damping and stiction in the loop) never swings wider than its release, for every leg."""
    _, x, amplitude = _released_feet(client, knee_inertia=None, fraction=0.1)
    assert np.all(np.abs(x[5:]).max(0) <= amplitude * 1.02)
    assert np.all(np.abs(x[-50:]).max(0) < amplitude)


# ---------------------------------------------------------------- (4)(5) servo holding, giving way, speed

def test_hip_servo_holds_below_its_torque_limit_and_gives_way_above(client):
    """Position servo: with hip friction off, a constant load torque below the torque limit is held with static
    error load / gain (within 1 %); a load of 1.25 x the limit drives the hip to its -pi/2 stop."""
    group = make_group(client, [0, 12, 10, 14], SUBSTEP)
    hold_in_air(group)
    without_friction(group, HIP)
    limit, gain = group.servo.limit[0, 0], group.servo.gain[0, 0]
    load = np.array([0.5, 0.9, -0.9, 1.25]) * limit
    # A world torque +load about y on the FL thigh: the hip axis is -y, so it drives the hip angle negative.

    def push(g):
        for i, b in enumerate(g.bodies):
            g.c.applyExternalTorque(b, int(HIP[0]), [0.0, float(load[i]), 0.0], pybullet.WORLD_FRAME)

    q = run(group, 750, lambda g: g.servo_angles[:, 0], before=push)
    np.testing.assert_allclose(q[-1, :3], -load[:3] / gain, rtol=0.01)
    np.testing.assert_allclose(q[-50:, :3].std(0), 0.0, atol=1e-5)
    assert q[-1, 3] == pytest.approx(-np.pi / 2, abs=0.02)


def test_knee_servo_holds_below_its_torque_limit_and_gives_way_above(client):
    """Position servo: with the knee's torque limit lowered to 0.1 N m and its friction off, foot loads whose
    knee torque J F is 0.5 and 0.9 x the limit are held where gain (q_des - q) + tau_p(q) + J F = 0 (1 %),
    while 3 and 4 x the limit push the knee far past limit / gain, until the foot sits on its retracted stop,
    which takes the excess (at 2 x, d_l's linkage, whose ds/dtheta changes by 0.63-1.11 x along the travel,
    balances the load short of the stop). (At the nominal 0.577 N m a foot load cannot saturate the knee: the foot
    reaches its stop first; see test_foot_stop_carries_a_load_beyond_the_travel.) Legs d_h and d_l (the softest
    parallel flexures).
    """
    group = make_group(client, [SYMMETRIC["d_h"], SYMMETRIC["d_l"]], SUBSTEP)
    hold_in_air(group)
    without_friction(group, FOOT)
    limit = 0.1
    group.servo.limit[:, FOOT] = limit
    gain = group.servo.gain[:, FOOT]
    jac = leg_linkage_values(group, linkage.travel_jacobian_m_per_rad, knee_targets(group))
    loads = np.array([0.5, 0.9, 3.0, 4.0]) * limit / jac
    run(group, 500, before=foot_load(loads))
    expected, _ = knee_equilibrium(group, knee_targets(group), loads, gain)
    np.testing.assert_allclose(group.knee[:, :2], expected[:, :2], rtol=0.01)
    assert np.all(group.knee[:, 2:] - knee_targets(group)[:, 2:] > 3 * limit / gain[:, 2:])
    np.testing.assert_allclose(group.joint_pos[:, FOOT][:, 2:], leg_values(group, "travel_m")[:, 2:], atol=5e-4)


STOP_EXCESS_N = np.array([1.0, 2.0, 3.0, 5.0])
"""Load bearing on each foot's retracted stop, beyond what its series flexure carries there."""


def _feet_on_stop(cfg):
    """Symmetric designs welded in the air, gravity off, knee friction off, each foot loaded STOP_EXCESS_N beyond
    what its series flexure can carry once the foot sits on its retracted stop (i.e. that much bears on the stop).

    Returns (the expected knee angle [6, 4], records [1000, 2, 6, 4] of (slider - travel, knee)).
    """
    c = new_client()
    group = make_group(c, [SYMMETRIC[n] for n in LEG_NAMES], cfg)
    hold_in_air(group)
    without_friction(group, FOOT)
    gain, k, q_des = group.servo.gain[:, FOOT], series_k(group), knee_targets(group)
    travel = leg_values(group, "travel_m")
    crank = crank_from_foot(group, travel)  # the crank with the foot on its stop
    knee = q_des.copy()
    for _ in range(200):  # gain (q_des - q) + tau_p(q) + k (crank - q) = 0, solved for the linear terms
        tau_p = leg_linkage_values(group, linkage.parallel_spring_torque_nm, knee)
        knee = (gain * q_des + tau_p + k * crank) / (gain + k)
    spring = k * (crank - knee) / leg_linkage_values(group, linkage.travel_jacobian_m_per_rad, crank)
    rec = run(group, 1000, lambda g: np.stack([g.joint_pos[:, FOOT] - travel, g.knee]),
              before=foot_load(spring + STOP_EXCESS_N))
    c.disconnect()
    return knee, rec


@pytest.fixture(scope="module")
def feet_on_stop():
    return _feet_on_stop(SUBSTEP)


def test_foot_stop_carries_a_load_beyond_the_travel(feet_on_stop):
    """Foot stop statics: a load that would push the foot past the travel puts it on its retracted stop (within
    0.03 mm at every step of the last second: d_k's stiff flexure leaves its foot 0.018-0.021 mm past the stop
    at 1-2 N, the other legs under 0.003 mm); the crank then sits at s^-1(travel), the series flexure carries
    only k (crank - q) / J(crank), and the knee settles where gain (q - q_des) = tau_p(q) + k (crank - q)
    (within 0.1 %), for every leg."""
    knee, rec = feet_on_stop
    np.testing.assert_allclose(rec[500:, 0], 0.0, atol=3e-5)
    np.testing.assert_allclose(rec[500:, 1], np.broadcast_to(knee, rec[500:, 1].shape), rtol=1e-3)


def test_foot_stop_is_not_overrun(feet_on_stop):
    """Foot stop as a hard limit: with 1 to 5 N bearing on the retracted stop, the foot never passes it by more
    than 0.03 mm (it would by excess x dt^2 / m_foot = 2 mm at 5 N on 10 g if the limit let go for one step;
    measured 0.023 mm, d_k at 2 N)."""
    _, rec = feet_on_stop
    overrun = rec[200:, 0].max(0)
    assert np.all(overrun < 3e-5), np.round(overrun * 1e3, 4)


def test_bullet_alone_lets_the_loaded_foot_stop_go():
    """Why RobotGroup._hold_foot_stops exists: without it (stop_snap_m = 0), Bullet's joint limit lets a loaded
    foot go once its error correction has brought it back a hair inside the stop, and the foot then passes the
    stop by about excess x dt^2 / m_foot: at 3 and 5 N of excess, on at least one of the six legs within 800
    steps, by more than 0.15 mm per newton (measured 0.21 and 0.42 mm/N; at 1 and 2 N no leg let go within the
    run, the most being d_k's 0.02 mm)."""
    _, rec = _feet_on_stop(replace(SUBSTEP, stop_snap_m=0.0))
    overrun = rec[200:, 0].max(axis=(0, 1))
    assert np.all(overrun[2:] > 1.5e-4 * STOP_EXCESS_N[2:]), np.round(overrun * 1e3, 3)


def test_a_foot_a_hair_inside_its_stop_is_put_on_it_and_no_other(client):
    """The foot-stop remedy moves a slider within stop_snap_m inside a stop exactly onto it (Bullet's own limit
    value), keeping its velocity; sliders further inside, and the hips, are left where they are."""
    group = make_group(client, [0])
    b, eps = group.bodies[0], group.cfg.stop_snap_m
    stops = group.foot_stops[0]
    start = {FOOT[0]: (stops[0, 1] - 0.5 * eps, -0.3), FOOT[1]: (stops[1, 0] + 0.5 * eps, 0.2),
             FOOT[2]: (stops[2, 1] - 3 * eps, -0.3), FOOT[3]: (0.5 * (stops[3, 0] + stops[3, 1]), 0.1)}
    for j, (pos, vel) in start.items():
        client.resetJointState(b, int(j), pos, vel)
    client.resetJointState(b, int(HIP[0]), client.getJointInfo(b, int(HIP[0]))[9] - 0.5 * eps, 0.5)  # a hair inside
    group._read_state()
    hips = [client.getJointState(b, int(j))[:2] for j in HIP]
    group._hold_foot_stops()
    after = [client.getJointState(b, int(j))[:2] for j in FOOT]
    assert [client.getJointState(b, int(j))[:2] for j in HIP] == hips
    assert after[0] == (stops[0, 1], -0.3) and group.joint_pos[0, FOOT[0]] == stops[0, 1]
    assert after[1] == (stops[1, 0], 0.2)
    assert after[2] == pytest.approx(start[FOOT[2]], abs=1e-12) and after[3] == pytest.approx(start[FOOT[3]], abs=1e-12)


def test_sim_config_refuses_values_outside_their_range():
    """Bad input: SimConfig refuses a zero physics step, a negative stop band and floor cells over half the
    patch, with a message naming the field and its allowed range."""
    for bad, field_name in [({"physics_dt_s": 0.0}, "physics_dt_s"), ({"stop_snap_m": -1e-5}, "stop_snap_m"),
                            ({"floor_cell_m": 3.0}, "floor_cell_m"), ({"substeps": 0}, "substeps"),
                            ({"contact_erp": 1.5}, "contact_erp"),
                            ({"contact_breaking_threshold": 2.0}, "contact_breaking_threshold")]:
        with pytest.raises(ValueError, match=rf"field '{field_name}' = .* outside the allowed range \["):
            replace(SUBSTEP, **bad)
    with pytest.raises(ValueError, match=r"field 'floor' is 'ice'; allowed: box, height_field"):
        replace(SUBSTEP, floor="ice")
    with pytest.raises(ValueError, match=r"field 'floor' is 'ice'; allowed: box, height_field"):
        SimConfig.for_floor("ice")


def test_hip_no_load_speed_is_torque_limit_over_damping(client):
    """Servo speed: a hip with a large target error swings at the steady speed where damping balances the
    saturated torque: within 10 % of limit / damping, and within 1 % of (limit - friction) / damping."""
    group = make_group(client, [0, 12, 10, 14, 7], SUBSTEP)
    hold_in_air(group)
    for b in group.bodies:
        client.resetJointState(b, int(HIP[0]), -1.5, 0.0)
    q_des = group.q_des.copy()
    q_des[:, 0] = np.pi / 2
    group.set_targets(q_des)
    rec = run(group, 130, lambda g: np.stack([g.servo_angles[:, 0], g.servo_speeds[:, 0]]))
    s = group.servo
    # Steady once the 15 ms rotor time constant has passed, and while the error still saturates the drive.
    saturated = (np.pi / 2 - rec[:, 0]) > 1.2 * s.limit[0, 0] / s.gain[0, 0]
    steady = rec[50:, 1][saturated[50:]]
    assert steady.size > 100
    assert steady.mean() == pytest.approx(s.limit[0, 0] / s.damping[0, 0], rel=0.10)
    assert steady.mean() == pytest.approx((s.limit[0, 0] - s.friction[0, 0]) / s.damping[0, 0], rel=0.01)
    assert steady.std() < 0.01 * steady.mean()


# ---------------------------------------------------------------- (6) standing

HEIGHT_FIELD = SimConfig.for_floor("height_field")
"""The height-field floor model (SimConfig.floor "height_field"), on which most of the shipped policy's training ran."""
FLOORS = pytest.mark.parametrize("sim_cfg", [HEIGHT_FIELD, SimConfig.for_floor("box")], ids=["height_field", "box"])
"""The physics checks that hold on both floor models (SimConfig.floor)."""


@FLOORS
def test_every_design_stands_still_under_gravity(client, sim_cfg):
    """Gravity settles a standing robot of every design, on either floor model: after 1 s, the body height
    spreads under 1 mm and the body drifts under 1 mm horizontally over 2 s, only the four feet touch the
    floor, and no joint (hip, knee, foot slider) leaves its range at any time."""
    group = make_group(client, range(len(DESIGNS)), sim_cfg)

    def state(g):
        return np.concatenate([g.base_pos, g.servo_angles, g.joint_pos[:, FOOT]], 1)

    rec = run(group, 300, state)
    pos, q, slider = rec[100:, :, :3], rec[:, :, 3:11], rec[:, :, 11:]
    assert np.all(np.ptp(pos[:, :, 2], axis=0) < 1e-3)
    assert np.all(np.linalg.norm(pos[-1, :, :2] - pos[0, :, :2], axis=1) < 1e-3)
    limits = design_values(group, "joint_limits_rad")  # [n, 8, 2]
    assert np.all(q >= limits[..., 0] - 1e-6) and np.all(q <= limits[..., 1] + 1e-6)
    assert np.all(slider >= -5e-4) and np.all(slider <= leg_values(group, "travel_m") + 5e-4)
    assert np.all(group.body_contacts() == 0)
    for i in range(group.n):
        feet = {p[3] for p in group.floor.foot_contacts(i)}
        assert feet == set(FOOT.tolist()), DESIGNS[i].name


def _foot_loads(group) -> tuple[np.ndarray, np.ndarray]:
    """([n, 4] force (N) the floor pushes each foot with along its leg (towards the hip), [n, 4] its vertical
    part), from Bullet's contact points with the foot's plate (normal and both friction directions), box floors."""
    c, rot = group.c, laws.quat_to_matrix(group.base_quat)
    hip = group.joint_pos[:, HIP]
    up = np.einsum("nij,nkj->nki", rot, np.stack([-np.sin(hip), np.zeros_like(hip), np.cos(hip)], -1))
    axial, vertical = np.zeros((group.n, 4)), np.zeros((group.n, 4))
    for i, b in enumerate(group.bodies):
        for k in range(4):
            for p in c.getContactPoints(bodyA=b, bodyB=int(group.floor.plates[i, k]), linkIndexA=int(FOOT[k])):
                force = p[9] * np.array(p[7]) + p[10] * np.array(p[11]) + p[12] * np.array(p[13])
                axial[i, k] += force @ up[i, k]
                vertical[i, k] += force[2]
    return axial, vertical


def test_standing_height_is_the_foot_point_geometry_less_the_static_deflections(client):
    """Statics of a standing robot, every design on a flat box floor after 4 s (at 1.5 s the bodies still ring
    at up to 4 mm/s and the floor's force is 3 % off the weight: the knees' stiction leaves only the flexures'
    dampers): the foot points (the feet's bottoms) are on the floor (up to r (1 - cos tilt) above it as the foot
    sphere rolls with its leg's tilt, within 0.1 mm), the floor carries the weight (0.1 %), each knee rests
    within its stiction band about the frictionless balance of servo, parallel flexure curve and series torsion
    J F (`sim.statics`), each foot slider sits at s(knee + J F / k) of the linkage for its knee and load F
    (the floor's force less the foot's weight; 0.05 mm); the body centre, at its measured tilt, stands where those leg
    lengths put it with the foot points on the floor and the hips upright (0.6 mm: the hips give a little under
    the feet's friction, most on design 8, pitched 20 degrees: 0.52 mm), below `standing_pose`'s height by no
    less than the smallest and no more than the largest of the feet's extra retractions (0.2 mm)."""
    group = make_group(client, range(len(DESIGNS)), SimConfig.for_floor("box"))
    run(group, 400)
    client.performCollisionDetection()
    feet = group.feet_world()[..., 2] - group.origins[:, None, 2]
    rot = laws.quat_to_matrix(group.base_quat)
    hip = group.joint_pos[:, HIP]
    up_z = np.einsum("nj,nkj->nk", rot[:, 2], np.stack([-np.sin(hip), np.zeros_like(hip), np.cos(hip)], -1))
    roll_up = np.array([d.body.foot_radius_m for d in group.designs])[:, None] * (1 - up_z)
    assert np.all(np.abs(feet - roll_up) < 1e-4), np.round((feet - roll_up) * 1e3, 3)
    load, vertical = _foot_loads(group)
    weight = np.array([d.weight_n for d in group.designs])
    np.testing.assert_allclose(vertical.sum(1), weight, rtol=1e-3)
    foot_weight = leg_values(group, "foot_mass_kg") * GRAVITY_M_PER_S2 * rot[:, 2, 2][:, None]
    spring = load - foot_weight
    predicted = statics.standing_statics(group, spring)
    assert np.all(np.abs(group.knee - predicted.knee_rad) <= predicted.knee_band_rad)
    slider = group.carriage_retraction_m(statics.crank_rad(group, group.knee, spring))
    np.testing.assert_allclose(group.joint_pos[:, FOOT], slider, rtol=0, atol=5e-5)
    centre = body_centre_world(group)[:, 2] - group.origins[:, 2]
    hips = np.array([[[sx * d.body.hip_x_m, sy * d.body.hip_y_m, d.body.hip_z_m] for sx, sy in
                      ((1, 1), (1, -1), (-1, 1), (-1, -1))] for d in group.designs])
    hips[..., 2] -= leg_values(group, "total_length_m") - slider  # the foot points, body frame, legs upright
    floor_to_centre = -np.einsum("nj,nkj->nk", rot[:, 2], hips) + roll_up
    np.testing.assert_allclose(centre, floor_to_centre.mean(1), rtol=0, atol=6e-4)
    standing = np.array([group.standing_pose(i)[1] for i in range(group.n)])
    extra = slider - group.carriage_retraction_m(knee_targets(group))
    assert np.all(standing - centre >= extra.min(1) - 2e-4) and np.all(standing - centre <= extra.max(1) + 2e-4)


def body_centre_world(group) -> np.ndarray:
    """[n, 3] each body centre (the hips' plane, the URDF body frame): PyBullet's base position is the body link's
    centre of mass, Body.com_m from it."""
    rot = laws.quat_to_matrix(group.base_quat)
    return group.base_pos - np.einsum("nij,nj->ni", rot, group.body_com)


def thigh_tops_m(design) -> float:
    """How far the thighs' collision capsules reach above the body centre (z) with the hips at 0: the femur's
    higher end plus its radius."""
    return max(max(0.0, leg.build.knee_m[2]) for leg in design.legs) + design.body.femur_radius_m


def _dropped_on_back(client, sim_cfg, steps: int = 100):
    """Every design dropped upside down from 0.3 m, hips held at 0. Returns (group, records [steps, n, 3] of the
    body centre's height above its floor, the body's vertical speed, and the number of non-foot contacts)."""
    group = make_group(client, range(len(DESIGNS)), sim_cfg)
    for i, b in enumerate(group.bodies):
        client.resetBasePositionAndOrientation(b, (group.origins[i] + [0, 0, 0.3]).tolist(),
                                               pybullet.getQuaternionFromEuler([np.pi, 0, 0]))
    group._read_state()

    def state(g):
        return np.stack([body_centre_world(g)[:, 2] - g.origins[:, 2], g.base_vel[:, 2], g.body_contacts()], 1)

    return group, run(group, steps, state)


@FLOORS
def test_body_dropped_on_its_back_lands_without_bouncing(client, sim_cfg):
    """Rigid body contact, on either floor model: every design dropped upside down from 0.3 m comes to rest on
    its back without bouncing: after it first touches the floor, the body rises at under 0.2 of its impact
    speed (on box floors, rigid body contacts under a contact ERP of 0.8 threw it back up at 0.6: Bullet makes
    no box-box contact ahead of the body, so it lands 4 mm deep; its contacts there are now a critically damped
    spring, BODY_CONTACT_STIFFNESS_N_PER_M). Designs whose thighs do not reach above the body's back end lying
    on it (touching, the body centre half a body height up to 0.5 mm)."""
    group, rec = _dropped_on_back(client, sim_cfg)
    for i in range(group.n):
        z, vz, touching = rec[:, i, 0], rec[:, i, 1], rec[:, i, 2] > 0
        first = int(np.argmax(touching))
        impact = -vz[:first].min()
        assert touching.any() and impact > 2.0
        assert vz[first:].max() < 0.2 * impact, (DESIGNS[i].name, np.round(vz[first:first + 10], 2))
        assert touching[-1]
        half = group.designs[i].body.size_m[2] / 2
        if thigh_tops_m(group.designs[i]) < half:
            assert abs(z[-1] - half) < 5e-4, DESIGNS[i].name


@FLOORS
def test_robot_on_its_back_rests_on_its_thighs_not_through_them(client, sim_cfg):
    """Leg links collide, on either floor model: the d_l leg's femur rises to its knee 14 mm above the hips, so
    its thigh capsule (radius 8 mm) reaches 22 mm above the body centre, past the body's 15 mm back. Dropped
    upside down, every design with d_l legs ends with thigh contacts and none through the floor (no contact
    point deeper than 1 mm); d_l / d_l lies on its four knees, body centre at the thighs' reach (1 mm: the
    hips give under the load). With leg collisions off (SimConfig.leg_collisions) its thighs sink through the
    floor and it lies on its back, half a body height up."""
    group, rec = _dropped_on_back(client, sim_cfg)
    thighs = set(HIP.tolist())  # a thigh link has its hip joint's index
    with_d_l = [i for i, d in enumerate(group.designs) if "d_l" in (d.front.name, d.rear.name)]
    assert with_d_l == [2, 6, 8, 11, 12, 13]
    client.performCollisionDetection()
    for i in with_d_l:
        points = [p for p in client.getContactPoints(bodyA=group.bodies[i]) if p[8] < 5e-4]
        assert {p[3] for p in points} & thighs, DESIGNS[i].name
        assert min(p[8] for p in points) > -1e-3, DESIGNS[i].name
    d_l = DESIGNS.index(next(d for d in DESIGNS if d.name == "d_l__d_l"))
    assert abs(rec[-1, d_l, 0] - thigh_tops_m(DESIGNS[d_l])) < 1e-3
    c = new_client()
    _, bare = _dropped_on_back(c, replace(sim_cfg, leg_collisions=False))
    c.disconnect()
    assert abs(bare[-1, d_l, 0] - DESIGNS[d_l].body.size_m[2] / 2) < 5e-4


# ---------------------------------------------------------------- (7) friction

@FLOORS
def test_push_below_friction_holds_above_slides(client, sim_cfg):
    """Coulomb friction, on either floor model: on a floor of mu = 0.2 (x the foot's 1.0), a horizontal push of
    0.5 mu W through the body centre (set_wrench, zero moment) leaves every design standing: the body leans
    elastically on its legs (< 8 mm, the most for the tallest, d_COT), then stops (< 1 mm in the last 0.5 s);
    no foot slips 1 mm; the tilt stays < 3 deg. A push of 1.5 mu W slides every design by 0.5 (F/m - mu g) t^2
    within 10 % / 20 % (rocking tall robots stick-slip a little, which lowers the mean friction).

    The push acts at the body centre, 10-20 mm above the robot's centre of mass (legs hang below); mu = 0.2
    keeps the tipping threshold (about hip_x / height >= 0.5 W) well above the sliding one, so sliding is
    the only way the robot can give.
    """
    mu, push_s = 0.2, 1.0
    n = len(DESIGNS)
    group = make_group(client, list(range(n)) * 2, sim_cfg, reset=False)
    group.floor.set_terrain(np.arange(2 * n), Terrain.flat(2 * n, friction=mu), np.random.default_rng(0))
    group.reset(np.arange(2 * n))
    run(group, 100)
    mass = np.array([d.total_mass_kg for d in group.designs])
    weight = mass * GRAVITY_M_PER_S2
    force = np.zeros((2 * n, 3))
    force[:, 0] = np.r_[np.full(n, 0.5), np.full(n, 1.5)] * mu * weight
    group.set_wrench(force, np.zeros((2 * n, 3)))

    def state(g):
        feet = [[g.c.getLinkState(b, int(j))[4][0] for j in FOOT] for b in g.bodies]  # the foot points
        tilt = np.arccos(np.clip(laws.quat_to_matrix(g.base_quat)[:, 2, 2], -1, 1))
        return np.concatenate([g.base_pos[:, :1], feet, tilt[:, None]], 1)

    start = state(group)
    rec = run(group, int(push_s / SUBSTEP.physics_dt_s / 5), state) - start
    body, feet, tilt = rec[:, :, 0], rec[:, :, 1:5], rec[:, :, 5]
    hold, slide = slice(0, n), slice(n, 2 * n)
    assert np.all(np.abs(body[:, hold]) < 8e-3)
    assert np.all(np.abs(body[-1, hold] - body[len(body) // 2, hold]) < 1e-3)
    assert np.all(np.abs(feet[:, hold]) < 1e-3)
    assert np.all(np.abs(tilt[:, hold]) < np.radians(3))
    expected = 0.5 * (force[slide, 0] / mass[slide] - mu * GRAVITY_M_PER_S2) * push_s**2
    assert np.all(body[-1, slide] > 0.9 * expected) and np.all(body[-1, slide] < 1.2 * expected)


# ---------------------------------------------------------------- (8) determinism

def _trajectory(designs, steps: int = 100, seed: int = 0, focus: int = 0) -> np.ndarray:
    """Random targets and a wrench on fresh robots; robot `focus`'s state after every step, [steps, k]."""
    c = new_client()
    group = make_group(c, designs)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        q = group.nominal.copy()
        q[focus] += 0.5 * rng.uniform(-1, 1, 8)
        group.set_targets(q)
        group.set_wrench(np.tile([0.5, 0.2, 0.0], (group.n, 1)), np.tile([0.0, 0.01, 0.0], (group.n, 1)))
        group.step()
        f = focus
        out.append(np.concatenate([group.base_pos[f] - group.origins[f], group.base_quat[f], group.base_vel[f],
                                   group.joint_pos[f], group.joint_vel[f], group.knee[f], group.knee_speed[f],
                                   group.torque[f]]))
    c.disconnect()
    return np.array(out)


def test_same_inputs_give_bit_identical_trajectories():
    """Determinism: the same designs, targets and wrench in two fresh clients give bit-identical states."""
    a, b = _trajectory([2, 10, 14]), _trajectory([2, 10, 14])
    assert np.array_equal(a, b)


def test_trajectory_does_not_depend_on_the_other_robots():
    """Isolation: a robot alone and the same robot among others (its own floor patch) follow the same
    trajectory to 1e-9 (not bitwise: the patch origins differ, so do the rounding errors)."""
    alone = _trajectory([2], focus=0)
    among = _trajectory([10, 2, 14], focus=1)
    np.testing.assert_allclose(among, alone, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- (9) robustness

def _random_targets(steps: int, seed: int = 0, cfg: SimConfig = SimConfig(), terrain: Terrain | None = None):
    """Every design under new uniform random targets (nominal +- 0.5 rad) each 10 ms step, on flat floors or on
    `terrain` (one row, given to every robot, its roughness drawn from `seed`).

    Returns (deepest foot penetration per design over the run [15] m from Bullet's contacts at the end of each
    control step, the same from geometry (`foot_depth_m`) after every 2 ms substep, whether every state stayed
    finite).
    """
    c = new_client()
    group = make_group(c, range(len(DESIGNS)), cfg, reset=terrain is None)
    if terrain is not None:
        n = group.n
        rows = Terrain(np.repeat(terrain.friction, n), np.repeat(terrain.slope, n, 0),
                       np.repeat(terrain.roughness_m, n))
        group.floor.set_terrain(np.arange(n), rows, np.random.default_rng(100 + seed))
        group.reset(np.arange(n))
    rng = np.random.default_rng(seed)
    depth, geometric, finite = np.zeros(group.n), np.zeros(group.n), True
    read = group._read_joints_and_poses

    def read_and_measure():  # after every substep's stepSimulation
        nonlocal geometric
        read()
        geometric = np.maximum(geometric, foot_depth_m(group).max(1))

    group._read_joints_and_poses = read_and_measure
    for _ in range(steps):
        group.set_targets(group.nominal + 0.5 * rng.uniform(-1, 1, group.nominal.shape))
        group.step()
        depth = np.maximum(depth, group.foot_penetration_m())
        finite &= all(np.isfinite(a).all() for a in (group.base_pos, group.base_quat, group.base_vel,
                                                     group.base_ang_vel, group.joint_pos, group.joint_vel,
                                                     group.knee, group.knee_speed, group.torque))
    c.disconnect()
    return depth, geometric, finite


ROUGH = Terrain(np.array([0.8]), np.array([[0.06, -0.04]]), np.array([0.01]))
"""The study's roughest floor: 1 cm bumps on a tilt of about 4 degrees."""


def test_foot_penetration_counts_feet_only(client):
    """foot_penetration_m measures feet: a robot lying upside down with its body 3 mm into the floor and its
    feet in the air reports no foot penetration (body_contacts counts the body)."""
    group = make_group(client, [0])
    half_height = group.designs[0].body.size_m[2] / 2
    # Upside down, the body link's centre of mass (PyBullet's base position) lies com_m below the body centre.
    centre = half_height - 0.003 - group.designs[0].body.com_m[2]
    client.resetBasePositionAndOrientation(group.bodies[0], (group.origins[0] + [0, 0, centre]).tolist(),
                                           pybullet.getQuaternionFromEuler([np.pi, 0, 0]))
    client.performCollisionDetection()
    assert group.body_contacts()[0] > 0
    assert group.foot_penetration_m()[0] == 0.0


PENETRATION_AT_2MS_M = 5e-3
"""What a 2 ms step allows on the flat height field (`HEIGHT_FIELD`, the shipped policy's training floor): a foot
arriving at 1-2.8 m/s (per-step random targets ring the series springs) sinks speed x dt before Bullet makes the
contact. Measured 3.7-5.0 mm over 10 s (seeds 1-4); walking-like motion 0.4-1 mm. On 1 cm roughness feet also
fall through it (`test_height_field_rough_feet_stay_on_the_floor`).

Why: Bullet makes no speculative (positive-distance) contact for a foot above the height field: a triangle is
only tested when the foot's bounding box touches it (plus the field's collision margin, 0 by default), and
the contact breaking threshold is `contactBreakingThreshold` (0.02) times the foot shape's size, about 0.2 mm.
Widening both does not work on triangles: the sphere-triangle test also reports the coplanar neighbouring
triangle's edge (normal tilted 40-55 degrees), and the contact cache merges points within the threshold of
each other, so from a factor of about 0.4 the real contact is replaced and loaded feet sink at 0.3-0.5 m/s
(at 0.6-1.0 they fall through; a triangle mesh with internal-edge info behaves the same). A 6 mm margin with
0.3 gives 1.8-2.9 mm. Contact ERP, solver iterations, split impulse, CCD and series-spring dampers do not get
under 2 mm either, nor does a compound of convex cells (Bullet tests a compound's child only once bounding boxes
touch: 1.3-3.8 mm). On box floors (SimConfig's default: one exact sphere-box point per foot, on a plate tangent to
the rough floor, threshold 0.6, contact ERP 0.8) the same runs give 0.3-1.4 mm, flat or rough:
`test_box_floor_random_targets_ten_seconds_within_two_mm`."""


def test_height_field_random_targets_two_seconds_no_nan_no_deep_penetration():
    """Robustness on the flat height field: 2 s of random targets at 100 Hz on every design keep every state
    finite and no foot deeper than PENETRATION_AT_2MS_M (5 mm) in the floor."""
    depth, _, finite = _random_targets(200, cfg=HEIGHT_FIELD)
    assert finite
    assert np.all(depth <= PENETRATION_AT_2MS_M), dict(zip([d.name for d in DESIGNS], np.round(depth * 1e3, 2)))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="on the height field the 2 mm penetration bound under 100 Hz random targets is "
                   "not met at the mandated 2 ms step (measured up to 5 mm); the box floor meets it")
def test_height_field_random_targets_ten_seconds_within_two_mm():
    """The 2 mm penetration bound on the flat height field: 10 s of random targets at 100 Hz on
    every design, no NaN and no foot deeper than 2 mm in the floor."""
    depth, _, finite = _random_targets(1000, seed=1, cfg=HEIGHT_FIELD)
    assert finite
    assert np.all(depth <= 2e-3), dict(zip([d.name for d in DESIGNS], np.round(depth * 1e3, 2)))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="on 1 cm roughness feet fall through the height field under 100 Hz random "
                   "targets (geometric depth 80-130 mm, seeds 1-4); box floors keep them within 1.4 mm")
def test_height_field_rough_feet_stay_on_the_floor():
    """Robustness on the rough height field: 10 s of random targets at 100 Hz on every design, on 1 cm roughness
    and a tilt, keep every foot within 2 mm of the floor's triangles (geometry, after every substep). They do
    not: a foot that sinks under a triangle has no contact from below and keeps falling (Bullet's contacts, which
    see only the feet still in touch, report at most 5 mm)."""
    _, geometric, finite = _random_targets(1000, seed=1, cfg=HEIGHT_FIELD, terrain=ROUGH)
    assert finite
    assert np.all(geometric <= 2e-3), dict(zip([d.name for d in DESIGNS], np.round(geometric * 1e3, 2)))


@pytest.mark.parametrize("terrain", [None, ROUGH], ids=["flat", "rough"])
def test_box_floor_random_targets_two_seconds_within_two_mm(terrain):
    """Robustness on box floors (SimConfig.for_floor("box")), flat and with 1 cm roughness on a tilt: 2 s of random
    targets at 100 Hz on every design keep every state finite and no foot deeper than 2 mm in the floor, both
    by Bullet's contacts and by geometry against the floor's own triangles after every substep."""
    depth, geometric, finite = _random_targets(200, cfg=SimConfig.for_floor("box"), terrain=terrain)
    assert finite
    assert np.all(depth <= 2e-3), dict(zip([d.name for d in DESIGNS], np.round(depth * 1e3, 2)))
    assert np.all(geometric <= 2e-3), dict(zip([d.name for d in DESIGNS], np.round(geometric * 1e3, 2)))


@pytest.mark.slow
def test_box_floor_random_targets_ten_seconds_within_two_mm():
    """The 2 mm penetration bound on box floors: 10 s of random targets at 100 Hz on every
    design, three seeds each flat and with 1 cm roughness on a tilt, no NaN and no foot deeper than 2 mm in the
    floor (Bullet's contacts, and geometry after every substep)."""
    for terrain in (None, ROUGH):
        for seed in (1, 2, 3):
            depth, geometric, finite = _random_targets(1000, seed=seed, cfg=SimConfig.for_floor("box"), terrain=terrain)
            assert finite
            worst = np.maximum(depth, geometric)
            assert np.all(worst <= 2e-3), (seed, dict(zip([d.name for d in DESIGNS], np.round(worst * 1e3, 2))))


def test_box_floor_top_face_is_the_tilted_plane(client):
    """Box floor geometry: a floor tilted by slope (dz/dx, dz/dy) = (0.08, -0.05) is hit by vertical rays at
    floor.height (the plane z = 0.08 x - 0.05 y through the robot's origin) to 1e-6 m, with the unit normal
    (-0.08, 0.05, 1) / |.|, and standing robots are placed on it with their lowest foot 2 mm above it."""
    group = make_group(client, [0, 5], SimConfig.for_floor("box"), reset=False)
    slope = np.array([[0.08, -0.05], [0.08, -0.05]])
    group.floor.set_terrain([0, 1], Terrain(np.full(2, 0.8), slope, np.zeros(2)), np.random.default_rng(0))
    xy = group.origins[1, :2] + np.array([[0.3, 0.2], [-1.2, 0.7], [0.6, -0.4], [1.5, -1.5]])
    hits = client.rayTestBatch([[x, y, 2.0] for x, y in xy], [[x, y, -2.0] for x, y in xy])
    rel = xy - group.origins[1, :2]
    np.testing.assert_allclose([h[3][2] for h in hits], 0.08 * rel[:, 0] - 0.05 * rel[:, 1], atol=1e-6)
    np.testing.assert_allclose(group.floor.height(1, xy), 0.08 * rel[:, 0] - 0.05 * rel[:, 1], atol=1e-9)
    np.testing.assert_allclose([h[4] for h in hits], np.tile([-0.08, 0.05, 1.0] / np.sqrt(1.0089), (4, 1)),
                               atol=1e-6)
    group.reset([0, 1])
    client.performCollisionDetection()
    feet = np.array([[client.getLinkState(group.bodies[1], int(j))[4] for j in FOOT]])[0]
    gap = feet[:, 2] - group.floor.height(1, feet[:, :2])  # the foot point is the foot's bottom
    assert abs(gap.min() - 2e-3) < 2e-4


def test_rough_height_field_floor_height_is_bullets_surface(client):
    """Floor geometry on the height field: on a tilted floor with 1 cm roughness, floor.height equals where
    vertical rays hit Bullet's triangles to 1e-6 m at 500 random points (bilinear interpolation is up to 3 mm
    off there), and robots are placed with their lowest foot 2 mm above that surface."""
    group = make_group(client, [0, 5], HEIGHT_FIELD, reset=False)
    group.floor.set_terrain([0, 1], Terrain(np.full(2, 0.8), np.array([[0.05, -0.03], [0.0, 0.0]]), np.full(2, 0.01)),
                      np.random.default_rng(0))
    for i in range(2):
        xy = group.origins[i, :2] + np.random.default_rng(i).uniform(-1.9, 1.9, (500, 2))
        hits = client.rayTestBatch([[x, y, 2.0] for x, y in xy], [[x, y, -2.0] for x, y in xy])
        assert all(h[0] == group.floor.bodies[i] for h in hits)
        np.testing.assert_allclose(group.floor.height(i, xy), [h[3][2] for h in hits], rtol=0, atol=1e-6)
    group.reset([0, 1])
    for i in range(2):
        feet = np.array([client.getLinkState(group.bodies[i], int(j))[4] for j in FOOT])
        gap = feet[:, 2] - group.floor.height(i, feet[:, :2])  # the foot point is the foot's bottom
        assert abs(gap.min() - 2e-3) < 2e-4


def test_feet_world_is_pybullets_link_frames(client):
    """Foot kinematics: feet_world (numpy forward kinematics) equals PyBullet's foot link frames for every design,
    standing and after 0.3 s of random targets (hips swung, sliders moved, body pitched and rolled), to within
    one float32 step of each coordinate plus 1e-8 m: getLinkState hands link frames over as float32 (6.04 m
    comes back as 6.040849685668945), while feet_world works in doubles."""
    group = make_group(client, range(len(DESIGNS)))

    def frames():
        return np.array([[client.getLinkState(b, int(j), computeForwardKinematics=1)[4] for j in FOOT]
                         for b in group.bodies])

    def assert_equal_to_float32(feet, ref):
        assert np.all(np.abs(feet - ref) <= np.spacing(np.abs(ref).astype(np.float32)) + 1e-8), np.abs(feet - ref).max()

    assert_equal_to_float32(group.feet_world(), frames())
    rng = np.random.default_rng(0)
    for _ in range(30):
        group.set_targets(group.nominal + 0.5 * rng.uniform(-1, 1, group.nominal.shape))
        group.step()
    assert np.ptp(group.joint_pos[:, HIP]) > 0.3
    assert_equal_to_float32(group.feet_world(), frames())


def test_box_floor_plates_lie_on_the_rough_floor(client):
    """Rough box floors: after a reset every foot's plate has its top face centred on the floor triangle under
    that foot (position to 1e-9 m) with that triangle's normal (to 1e-9), the body's box sits at the rough floor's
    mean height (half the roughness over the tilt plane), and the lowest foot starts 2 mm above the floor."""
    group = make_group(client, [0, 5], SimConfig.for_floor("box"), reset=False)
    group.floor.set_terrain([0, 1], Terrain(np.full(2, 0.8), np.array([[0.06, -0.04], [0.0, 0.03]]), np.full(2, 0.01)),
                      np.random.default_rng(0))
    group.reset([0, 1])
    half = PLATE_HALF_EXTENTS_M[2]
    for i in range(2):
        feet = group.feet_world()[i]
        z, grad = group.floor.planes(np.full(4, i), feet[:, :2])
        normal = np.concatenate([-grad, np.ones((4, 1))], 1) / np.sqrt(1 + (grad**2).sum(1, keepdims=True))
        for k, plate in enumerate(group.floor.plates[i]):
            pos, quat = client.getBasePositionAndOrientation(int(plate))
            up = laws.quat_to_matrix(np.array([quat]))[0][:, 2]
            np.testing.assert_allclose(up, normal[k], rtol=0, atol=1e-9)
            np.testing.assert_allclose(np.array(pos) + half * up, [*feet[k, :2], z[k]], rtol=0, atol=1e-9)
        gap = feet[:, 2] - z  # the foot point is the foot's bottom
        assert abs(gap.min() - 2e-3) < 2e-4
        box_top = client.rayTest([*group.origins[i, :2] + [1.5, 1.5], 2.0], [*group.origins[i, :2] + [1.5, 1.5], -2.0])
        tilt = group.terrain.slope[i] @ [1.5, 1.5]
        assert box_top[0][0] == group.floor.bodies[i] and abs(box_top[0][3][2] - (tilt + 0.005)) < 1e-6


@pytest.mark.slow
def test_height_field_random_targets_ten_seconds_no_nan_no_deep_penetration():
    """Robustness on the flat height field: 10 s of random targets at 100 Hz on every design keep every state
    finite and no foot deeper than PENETRATION_AT_2MS_M in the floor."""
    depth, _, finite = _random_targets(1000, seed=1, cfg=HEIGHT_FIELD)
    assert finite
    assert np.all(depth <= PENETRATION_AT_2MS_M), dict(zip([d.name for d in DESIGNS], np.round(depth * 1e3, 2)))


# ---------------------------------------------------------------- (10) external wrench

def _momenta(group) -> np.ndarray:
    """[n, 12]: robot centre of mass, linear momentum, angular momentum about the COM, body centre (world)."""
    c, out = group.c, []
    for b in group.bodies:
        parts = [(c.getDynamicsInfo(b, -1), *c.getBasePositionAndOrientation(b), *c.getBaseVelocity(b))]
        for j in range(c.getNumJoints(b)):
            ls = c.getLinkState(b, j, computeLinkVelocity=1)
            parts.append((c.getDynamicsInfo(b, j), ls[0], ls[1], ls[6], ls[7]))
        m = np.array([p[0][0] for p in parts])
        x, v = np.array([p[1] for p in parts]), np.array([p[3] for p in parts])
        com = (m[:, None] * x).sum(0) / m.sum()
        ang = np.zeros(3)
        for (dyn, xi, qi, vi, wi), mi in zip(parts, m):
            # Both the base pose and getLinkState's [1] are the orientation of the inertial (principal) frame.
            rot = np.array(c.getMatrixFromQuaternion(qi)).reshape(3, 3)
            ang += np.cross(np.asarray(xi) - com, mi * np.asarray(vi)) + rot @ np.diag(dyn[2]) @ rot.T @ np.asarray(wi)
        out.append(np.concatenate([com, (m[:, None] * v).sum(0), ang, x[0]]))
    return np.array(out)


def test_external_wrench_is_the_one_applied(client):
    """Wrench: on free-floating robots (gravity off, 0.3 m above the floor, yawed so that world and body frames
    differ) the linear momentum grows at F (COM acceleration F / total mass, 0.5 %), the angular momentum
    about the COM at M + (p_body - p_com) x F (2 %): the force acts at the body centre, the moment is exact;
    and a moment p x f of an upward force ahead of the body pitches the nose up."""
    group = make_group(client, [2, 0, 10], SUBSTEP, reset=False)
    yaw = np.array([0.7, 0.7, -1.0])
    group.reset(np.arange(3), yaw=yaw, clearance_m=0.3)
    client.setGravity(0, 0, 0)
    p = np.array([0.1 * np.cos(yaw[1]), 0.1 * np.sin(yaw[1]), 0.0])  # 10 cm ahead along the heading
    force = np.array([[0.3, -0.2, 0.5], [0.0, 0.0, 0.0], [0.3, -0.2, 0.5]])
    moment = np.array([[0.0, 0.0, 0.0], np.cross(p, [0.0, 0.0, 0.2]), [0.01, 0.02, 0.005]])
    group.set_wrench(force, moment)
    steps = 100
    rec = np.concatenate([_momenta(group)[None], run(group, steps, _momenta)])
    duration = steps * DT
    com, lin, ang, body = rec[..., 0:3], rec[..., 3:6], rec[..., 6:9], rec[..., 9:12]
    np.testing.assert_allclose((lin[-1] - lin[0]) / duration, force, rtol=5e-3, atol=1e-4)
    mass = np.array([d.total_mass_kg for d in group.designs])
    np.testing.assert_allclose(2 * (com[-1] - com[0]) / duration**2, force / mass[:, None], rtol=5e-3, atol=2e-3)
    arm_moment = np.cross(body - com, force[None])
    expected = arm_moment[:-1].sum(0) * DT + moment * duration
    np.testing.assert_allclose(ang[-1] - ang[0], expected, rtol=0.02, atol=2e-6)
    nose = laws.quat_to_matrix(group.base_quat)[1] @ [1.0, 0.0, 0.0]
    assert nose[2] > 0.05
    w = group.base_ang_vel[1]
    assert np.dot(w, moment[1]) / (np.linalg.norm(w) * np.linalg.norm(moment[1])) > 0.99
