"""The servos' Coulomb friction with stiction and the crank's series flexure: the numpy laws in closed form,
and the simulator's hips (a PyBullet friction motor) and knees (the numpy rotor) holding and slipping."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
from conftest import SUBSTEP, SYMMETRIC, hold_in_air, make_group, new_client, run

from legrepurpose.sim import laws
from legrepurpose.sim.robot_group import FOOT, HIP

DT, INERTIA, FRICTION = 0.002, 5e-4, 0.02


def rotor_run(tau, omega0=0.0, steps=200, friction=FRICTION):
    """Knee rotors [1, k] from rest at mid range (or moving at omega0) under constant torques tau [k]."""
    tau = np.atleast_2d(np.asarray(tau, float))
    theta, omega = np.full_like(tau, 0.5), np.full_like(tau, omega0)
    out = []
    for _ in range(steps):
        theta, omega = laws.step_knee_rotor(theta, omega, tau, INERTIA, DT, 1.0, friction)
        out.append((theta.copy(), omega.copy()))
    return out


def test_knee_rotor_at_rest_does_not_move_under_a_torque_below_friction():
    """Stiction: a rotor at rest under any torque up to the friction torque (either sign) stays exactly where it
    is, step after step (no creep)."""
    theta, omega = rotor_run([0.0, 0.5 * FRICTION, -0.99 * FRICTION, FRICTION])[-1]
    np.testing.assert_array_equal(theta, 0.5)
    np.testing.assert_array_equal(omega, 0.0)


def test_knee_rotor_slips_above_friction_at_the_closed_form_rate():
    """Coulomb friction: above the friction torque a rotor at rest accelerates at a = (tau - sign(tau) f) / I,
    exactly: after n steps omega = n dt a and (semi-implicit Euler) theta - theta0 = n (n + 1) dt^2 a / 2."""
    tau = np.array([1.5 * FRICTION, -3.0 * FRICTION])
    n = 20
    theta, omega = rotor_run(tau, steps=n)[-1]
    a = (tau - np.sign(tau) * FRICTION) / INERTIA
    np.testing.assert_allclose(omega[0], n * DT * a, rtol=1e-12)
    np.testing.assert_allclose(theta[0] - 0.5, n * (n + 1) / 2 * DT**2 * a, rtol=1e-12)


def test_friction_stops_a_coasting_rotor_and_does_not_reverse_it():
    """A rotor coasting at omega0 with no other torque decelerates at f / I, stops after omega0 I / f (to a
    step) and then stays at rest: friction never turns it back."""
    omega0 = 0.5
    rec = rotor_run([0.0], omega0=omega0, steps=100)
    omega = np.array([w[0, 0] for _, w in rec])
    stop = int(np.ceil(omega0 * INERTIA / FRICTION / DT))
    np.testing.assert_allclose(omega[:stop - 1], omega0 - DT * np.arange(1, stop) * FRICTION / INERTIA, rtol=1e-12)
    assert np.all(omega >= 0.0) and np.all(omega[stop:] == 0.0)


def test_a_torque_above_friction_turns_a_moving_rotor_back_exactly():
    """A rotor moving at omega0 against a torque tau > f comes to rest after omega0 I / (tau + f) and turns
    back under tau - f for the rest of that step (piecewise constant torque, exactly)."""
    omega0, tau = 0.01, -3.0 * FRICTION
    theta, omega = laws.step_knee_rotor(np.array([0.5]), np.array([omega0]), np.array([tau]), INERTIA, DT, 1.0,
                                        FRICTION)
    t_rest = omega0 * INERTIA / (abs(tau) + FRICTION)
    assert t_rest < DT
    assert omega[0] == pytest.approx((DT - t_rest) * (tau + FRICTION) / INERTIA, rel=1e-12)


def test_frictionless_rotor_is_the_plain_semi_implicit_step():
    """With friction 0 the rotor step is the semi-implicit Euler step omega += dt tau / I, theta += dt omega,
    through a reversal too (to rounding)."""
    theta, omega = laws.step_knee_rotor(np.array([0.5, 0.5]), np.array([0.01, -0.2]), np.array([-0.5, 0.1]),
                                        INERTIA, DT, 1.0, 0.0)
    expected = np.array([0.01, -0.2]) + DT * np.array([-0.5, 0.1]) / INERTIA
    np.testing.assert_allclose(omega, expected, rtol=1e-12)
    np.testing.assert_allclose(theta, 0.5 + DT * expected, rtol=1e-12)


def test_crank_series_spring_balances_work_and_reduces_to_the_linear_spring():
    """Series flexure at the crank: the knee's torque is -J x the foot's force (virtual work through the rigid
    linkage), and for a linear linkage (J = r, crank = s / r) the force is the linear spring
    -k / r^2 (s_f - r theta) - c (v_f - r omega)."""
    r, k, c = 0.05, 1.6, 0.3
    theta, omega, s_f, v_f = 0.3, 0.2, 0.016, -0.1
    force, torque = laws.crank_series_spring(theta, omega, s_f / r, r, v_f, k, c)
    assert torque == pytest.approx(-r * force, rel=1e-12)
    assert force == pytest.approx(laws.series_spring_force(s_f, r * theta, v_f, r * omega, k / r**2, c), rel=1e-12)


def test_polyval_rows_is_numpys_polyval_per_element():
    """Per-element Horner: each entry's polynomial equals numpy.polyval of its own coefficients."""
    rng = np.random.default_rng(0)
    coeffs, x = rng.normal(size=(8, 3, 4)), rng.normal(size=(3, 4))
    out = laws.polyval_rows(coeffs, x)
    for i in range(3):
        for j in range(4):
            assert out[i, j] == pytest.approx(np.polyval(coeffs[:, i, j], x[i, j]), rel=1e-12)


# ---------------------------------------------------------------- in the simulator

def _hip_turn(load_nm: np.ndarray, friction_nm: float, steps: int = 30) -> np.ndarray:
    """FL hip angle change [robots] after `steps` 2 ms steps under a world torque load_nm about y, with the hip
    servo off (gain, limit, damping 0) and the hip friction set to friction_nm; legs in the air, no gravity."""
    client = new_client()
    group = make_group(client, [0] * len(load_nm), SUBSTEP)
    hold_in_air(group)
    s = group.servo
    s.gain[:, HIP] = s.limit[:, HIP] = s.damping[:, HIP] = 0.0
    s.friction[:, HIP] = friction_nm
    group.set_hip_friction(np.arange(group.n))
    q0 = group.servo_angles[:, 0].copy()

    def push(g):
        for i, b in enumerate(g.bodies):
            g.c.applyExternalTorque(b, int(HIP[0]), [0.0, float(load_nm[i]), 0.0], pybullet.WORLD_FRAME)

    run(group, steps, before=push)
    turn = group.servo_angles[:, 0] - q0
    client.disconnect()
    return turn


def test_hip_does_not_drift_under_a_torque_below_its_friction():
    """Hip stiction (PyBullet's friction motor): with the servo off, a load of 0.5 and 0.9 x the friction torque
    leaves the hip where it was (< 1e-5 rad over 0.5 s; the regularised law crept 0.1 rad)."""
    f = 0.0223
    turn = _hip_turn(np.array([0.5, -0.9]) * f, f, steps=250)
    assert np.all(np.abs(turn) < 1e-5), turn


def test_hip_slips_above_its_friction_at_the_closed_form_rate():
    """Hip Coulomb friction: above the friction torque the hip accelerates at (tau - f) / I, so after the same
    time its turn is (tau - f) / tau of the frictionless one (within 2 %; I cancels), for 2 and 4 x f."""
    f = 0.0223
    load = np.array([2.0, 4.0]) * f
    with_friction, without = _hip_turn(load, f), _hip_turn(load, 0.0)
    np.testing.assert_allclose(with_friction / without, (load - f) / load, rtol=0.02)


def test_knee_holds_against_a_flexure_weaker_than_its_friction_and_slips_against_a_stronger_one(client):
    """Knee stiction in the simulator: with the knee servo off (gain, limit, damping 0), d_h's parallel flexure
    (7.6 mN m at the nominal angle, below the 22.3 mN m friction) leaves the knee exactly where it is for 1 s,
    while d_vx's (50 mN m) drives it towards full extension."""
    group = make_group(client, [SYMMETRIC["d_h"], SYMMETRIC["d_vx"]], SUBSTEP)
    hold_in_air(group)
    s = group.servo
    s.gain[:, FOOT] = s.limit[:, FOOT] = s.damping[:, FOOT] = 0.0
    knee0 = group.knee.copy()
    run(group, 500)
    np.testing.assert_array_equal(group.knee[0], knee0[0])
    assert np.all(group.knee[1] < knee0[1] - 0.1)


# ---------------------------------------------------------------- backlash

def test_hip_backlash_of_zero_is_the_rigid_servo_law_exactly():
    """Band 0: the torque reaching the joint is drive - damping x speed, bit for bit, and the gap stays 0."""
    rng = np.random.default_rng(1)
    drive, speed = rng.uniform(-0.6, 0.6, (5, 8)), rng.normal(0, 3, (5, 8))
    torque, gap = laws.hip_backlash(np.zeros((5, 8)), speed, drive, 0.05, 0.0, DT)
    np.testing.assert_array_equal(torque, drive - 0.05 * speed)
    np.testing.assert_array_equal(gap, 0.0)


def test_a_hip_released_from_contact_drifts_over_the_band_then_engages():
    """Backlash: a joint moving at v0 away from a servo holding its target gets no torque while it crosses the
    band (b / 2 from the centred gap: b / (2 v0) = 50 ms here, to two steps), then the servo engages at the
    band's edge and brakes it with the rigid law's torque."""
    band, v0, gain, damping, steps = 0.02, 0.2, 1.822, 0.0508, 60
    q_des = joint = gap = 0.0
    torques = []
    for _ in range(steps):
        drive = np.clip(gain * (q_des - (joint + gap)), -0.577, 0.577)
        torque, gap = laws.hip_backlash(np.array(gap), np.array(v0), np.array(drive), damping, band, DT)
        torques.append(float(torque))
        joint += v0 * DT
    torques = np.array(torques)
    first = int(np.flatnonzero(torques != 0.0)[0])
    assert abs(first * DT - 0.5 * band / v0) <= 2 * DT
    assert np.all(torques[first:] < 0.0)
    # Engaged with the servo still at its target: the first torque is the damping's, -damping v0 (to one step).
    assert torques[first] == pytest.approx(-damping * v0, abs=gain * v0 * DT)


def test_knee_backlash_holds_the_joint_side_within_half_a_band_of_the_rotor():
    """Knee backlash: the massless joint side sits where its flexures put it while that is within b / 2 of the
    rotor (not engaged: the springs' torque does not reach the rotor), else at the band's edge (engaged);
    band 0 ties it to the rotor, always engaged."""
    rotor, band = np.full(5, 0.5), 0.04
    free = 0.5 + np.array([-0.05, -0.01, 0.0, 0.015, 0.03])
    gap, engaged = laws.knee_backlash(rotor, free, band)
    np.testing.assert_allclose(rotor - gap, np.clip(free, 0.48, 0.52))
    np.testing.assert_array_equal(engaged, [True, False, False, False, True])
    gap0, engaged0 = laws.knee_backlash(rotor, free, 0.0)
    np.testing.assert_array_equal(gap0, 0.0)
    assert np.all(engaged0)


def test_a_band_of_zero_leaves_a_robots_trajectory_bit_identical():
    """The dead-band path with every band of a robot at 0 gives that robot the rigid path's trajectory bit for bit
    (a second robot with 0.05 rad bands puts the group on the dead-band path)."""

    def trajectory(other_band: float) -> np.ndarray:
        client = new_client()
        group = make_group(client, [0, 0])
        group.servo.backlash_rad[1] = other_band
        rng, out = np.random.default_rng(0), []
        for _ in range(60):
            group.set_targets(group.nominal + 0.4 * rng.uniform(-1, 1, (2, 8)))
            group.step()
            out.append(np.concatenate([group.base_pos[0], group.joint_pos[0], group.knee[0], group.torque[0]]))
        client.disconnect()
        return np.array(out)

    np.testing.assert_array_equal(trajectory(0.05), trajectory(0.0))


def test_a_hip_with_backlash_drifts_freely_over_the_band_before_the_servo_holds_it():
    """Backlash in the simulator: under a constant load of 0.5 x the torque limit, with hip friction off, a hip
    whose servo has a 0.1 rad band gets no servo torque until it has turned b / 2, then settles b / 2 further
    than the rigid hip's load / gain (within 1 %)."""
    band = 0.1
    client = new_client()
    group = make_group(client, [0, 0], SUBSTEP)
    hold_in_air(group)
    group.servo.friction[:, HIP] = 0.0
    group.set_hip_friction(np.arange(2))
    group.servo.backlash_rad[1, HIP] = band
    load = 0.5 * group.servo.limit[0, 0]

    def push(g):
        for b in g.bodies:
            g.c.applyExternalTorque(b, int(HIP[0]), [0.0, float(load), 0.0], pybullet.WORLD_FRAME)

    rec = run(group, 750, lambda g: np.stack([g.joint_pos[:, 0], g.torque[:, 0]]), before=push)
    client.disconnect()
    angle, torque = rec[:, 0], rec[:, 1]
    free = np.abs(angle[:, 1]) < 0.45 * band
    assert free[:3].all() and np.all(torque[free, 1] == 0.0)
    np.testing.assert_allclose(angle[-1, 0], -load / group.servo.gain[0, 0], rtol=0.01)
    np.testing.assert_allclose(angle[-1, 1], -0.5 * band - load / group.servo.gain[0, 0], rtol=0.01)


def test_step_end_power_is_the_last_substeps_sample_and_power_their_mean(client, monkeypatch):
    """Per control step, `mean_positive_power` is the mean of the substeps' max(tau dq, 0) and
    `step_end_positive_power` the last substep's alone (the study's one sample per step); walking under random
    targets the two differ, so the choice is not a relabelling."""
    samples = []
    real = laws.positive_power

    def recorded(tau, dq):
        samples.append(real(tau, dq))
        return samples[-1]

    monkeypatch.setattr(laws, "positive_power", recorded)
    group = make_group(client, [0, 8])
    rng, differ = np.random.default_rng(1), False
    for _ in range(20):
        samples.clear()
        group.set_targets(group.nominal + 0.5 * rng.uniform(-1, 1, (2, 8)))
        group.step()
        assert len(samples) == group.cfg.substeps
        np.testing.assert_allclose(group.mean_positive_power, np.mean(samples, axis=0), rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(group.step_end_positive_power, samples[-1])
        differ |= not np.allclose(group.step_end_positive_power, group.mean_positive_power)
    assert differ
