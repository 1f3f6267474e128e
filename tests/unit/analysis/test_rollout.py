"""Trial summaries of a rollout in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from legrepurpose.analysis.rollout import summarise


def test_rollout_cot_and_settled_reward_in_closed_form():
    """COT = mean positive power / (m g |mean vx|) over t >= 1 s only, and only for |vx_cmd| > 0.1 m/s."""
    t = np.arange(300) * 0.01
    power, vx = np.where(t < 1.0, 50.0, 2.0), np.where(t < 1.0, 0.0, -0.2)
    rv = np.where(t < 1.0, 0.0, 1.5)
    out = summarise(rv, vx, power, mass_kg=0.5, vx_cmd=-0.2)
    assert out["cot"] == pytest.approx(2.0 / (0.5 * 9.81 * 0.2))
    assert out["mean_r_v_settled"] == pytest.approx(1.5) and out["mean_r_v"] == pytest.approx(1.0)
    assert summarise(rv, vx, power, mass_kg=0.5, vx_cmd=0.1)["cot"] is None
    assert summarise(rv[:100], vx[:100], power[:100], mass_kg=0.5, vx_cmd=0.2)["cot"] is None
