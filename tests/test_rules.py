"""Domain rules declared once: the unlock threshold, the task input ranges and the design argument."""

import argparse

import pytest

from legrepurpose import task
from legrepurpose.design import DESIGNS


def test_unlock_threshold_is_read_from_one_place():
    """The curriculum's default, the start-cell report and the training figure all use task.UNLOCK_THRESHOLD_RV,
    the study's 2 exp(-25 (0.1^2 + 0.1^2)) = 1.2131 printed as 1.21."""
    from legrepurpose import report
    from legrepurpose.curriculum import CurriculumConfig
    from legrepurpose.figures import training

    assert task.UNLOCK_THRESHOLD_RV == pytest.approx(float(task.velocity_reward(0.1, 0.1, 0.0, 0.0)), abs=0.005)
    assert CurriculumConfig().threshold_rv is task.UNLOCK_THRESHOLD_RV
    assert report.UNLOCK_THRESHOLD_RV is task.UNLOCK_THRESHOLD_RV
    assert training.UNLOCK_THRESHOLD_RV is task.UNLOCK_THRESHOLD_RV
    assert not hasattr(report, "UNLOCK_THRESHOLD") and not hasattr(training, "UNLOCK_THRESHOLD")


def test_task_input_ranges_are_read_from_one_place():
    """The reset's sampling box, the curriculum's command range, the selection's trained speed and the force grid
    edge are task.INPUT_LIMITS."""
    from legrepurpose import maps, select
    from legrepurpose.curriculum import CurriculumConfig

    lim = task.INPUT_LIMITS
    ranges = task.TaskRanges()
    assert ranges.force_box == (lim["px"], lim["pz"], lim["fx"], lim["fz"])
    assert (ranges.vx_max_m_per_s, ranges.wz_max_rad_per_s) == (lim["vx"], lim["wz"])
    cfg = CurriculumConfig()
    assert (cfg.vx_max_m_per_s, cfg.wz_max_rad_per_s) == (lim["vx"], lim["wz"])
    assert select.MAX_TRAINED_SPEED_M_PER_S == lim["vx"]
    assert maps.F_LIMIT_N == lim["fx"] == lim["fz"] == cfg.force_high[2] == -cfg.force_low[3]


@pytest.mark.parametrize("name", ["vx", "wz", "px", "pz", "fx", "fz"])
def test_rollout_and_hardware_checks_take_the_declared_range(name):
    """Each task input is accepted at its declared limit and refused just beyond it, naming the field and range,
    by the rollout's inputs and (for vx, wz, fx, fz) the hardware trial's check."""
    from legrepurpose.env_cli import RolloutInputs
    from legrepurpose.hardware.deploy import check_task_input

    hi = task.INPUT_LIMITS[name]
    RolloutInputs(**{name: -hi}).validate()
    with pytest.raises(ValueError, match=rf"--{name} = .* \[{-hi}, {hi}\]"):
        RolloutInputs(**{name: hi * 1.01}).validate()
    check_task_input(name, hi)
    with pytest.raises(ValueError, match=rf"{name} must be in \[{-hi:g}, {hi:g}\] {task.INPUT_UNITS[name]}"):
        check_task_input(name, -hi * 1.01)
