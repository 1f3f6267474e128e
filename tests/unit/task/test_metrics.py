"""The scores of a run (cost of transport, settled-window means), each computed in one place."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from legrepurpose.analysis.rollout import summarise
from legrepurpose.hardware import experiment
from legrepurpose.robot.design import GRAVITY_M_PER_S2, get_design
from legrepurpose.task import metrics


def test_cost_of_transport_on_a_hand_computed_case():
    """COT = P / (m g |v|): 3 W carrying 2 kg at 0.25 m/s (either direction) is 3 / (2 x 9.81 x 0.25) = 0.6116."""
    assert metrics.cost_of_transport(3.0, 2.0, 0.25) == pytest.approx(0.611621, rel=1e-5)
    assert metrics.cost_of_transport(3.0, 2.0, -0.25) == pytest.approx(3.0 / (2.0 * GRAVITY_M_PER_S2 * 0.25))
    assert isinstance(metrics.cost_of_transport(3.0, 2.0, 0.25), float)
    np.testing.assert_allclose(metrics.cost_of_transport(np.array([3.0, 6.0]), 2.0, np.array([0.25, 0.5])),
                               [0.611621] * 2, rtol=1e-5)


@pytest.mark.parametrize("power, speed", [(3.0, 0.0), (3.0, -0.0), (3.0, 1e-7), (3.0, math.nan), (3.0, math.inf),
                                          (math.nan, 0.2), (math.inf, 0.2)])
def test_cost_of_transport_is_nan_for_a_robot_that_does_not_move_or_unknown_inputs(power, speed):
    """A standing robot (|v| <= 1e-6 m/s) or a non-finite power or speed has no COT: NaN, never inf."""
    assert math.isnan(metrics.cost_of_transport(power, 2.0, speed))
    assert np.isnan(metrics.cost_of_transport(np.array([power]), 2.0, np.array([speed]))).all()


def test_settled_mean_on_a_hand_computed_series():
    """The settled mean runs over steps >= settle only: [9, 9, 1, 2, 3] from step 2 is 2; an empty window is NaN."""
    assert metrics.settled_mean([9.0, 9.0, 1.0, 2.0, 3.0], 2) == pytest.approx(2.0)
    np.testing.assert_allclose(metrics.settled_mean([[9.0, 9.0, 1.0, 2.0, 3.0], [0, 0, 4, 4, 4]], 2), [2.0, 4.0])
    assert np.isnan(metrics.settled_mean([1.0, 2.0], 2))
    assert metrics.settle_steps(metrics.SETTLE_S, 0.01) == 100


def _series(speed, power=2.0, steps=300, settle=100):
    """A 3 s run at 100 Hz: start-up (0 m/s, 50 W, r_v 0) for 1 s, then `speed` and `power`, r_v 1.5."""
    t = np.arange(steps)
    return (np.where(t < settle, 0.0, 1.5), np.where(t < settle, 0.0, speed), np.where(t < settle, 50.0, power))


def _experiment_cot(monkeypatch, tmp_path, distance_m, time_s, power_w, design=0):
    monkeypatch.setattr(experiment, "trial_power_w", lambda _: power_w)
    result = SimpleNamespace(out_dir=tmp_path / "trial1", virtual=True)
    cond = experiment.paper_conditions()[0]
    row = experiment._trial_row(design, cond, 1, distance_m, time_s, result, tmp_path, False, "answers file")
    return row["cot"]


def test_evaluation_rollout_and_experiment_give_the_same_cot(monkeypatch, tmp_path):
    """The sweep's trial metrics, the rollout's summary and a real trial's row score one COT from the same mean
    power, mass and speed (2 W at 0.2 m/s for design 0), all through `metrics.cost_of_transport`."""
    mass = get_design(0).total_mass_kg
    expected = 2.0 / (mass * GRAVITY_M_PER_S2 * 0.2)
    rv, vx, power = _series(0.2)
    sweep = metrics.trial_metrics(rv[None], vx[None], power[None], np.ones((1, 300)), 100, np.array([0.2]), mass)
    rollout = summarise(rv, vx, power, mass, 0.2)
    real = _experiment_cot(monkeypatch, tmp_path, 1.0, 5.0, 2.0)
    assert sweep["cot"][0] == pytest.approx(expected) and rollout["cot"] == pytest.approx(expected)
    assert float(real) == pytest.approx(expected, rel=1e-5)
    assert sweep["r_v"][0] == pytest.approx(1.5) == rollout["mean_r_v_settled"]


def test_a_robot_that_does_not_move_has_no_cot_anywhere(monkeypatch, tmp_path):
    """Zero speed: NaN in the sweep's metrics (an empty trials.csv field), None in the rollout's summary, an empty
    field in the experiment's trials.csv row; the same when the power is unknown."""
    mass = get_design(0).total_mass_kg
    rv, vx, power = _series(0.0)
    sweep = metrics.trial_metrics(rv[None], vx[None], power[None], np.ones((1, 300)), 100, np.array([0.2]), mass)
    assert np.isnan(sweep["cot"][0])
    assert summarise(rv, vx, power, mass, 0.2)["cot"] is None
    assert _experiment_cot(monkeypatch, tmp_path, 0.0, 5.0, 2.0) == ""
    assert _experiment_cot(monkeypatch, tmp_path, 1.0, 5.0, math.nan) == ""
