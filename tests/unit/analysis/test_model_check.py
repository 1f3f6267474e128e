"""The model check (legrepurpose/analysis/model_check.py): its detectors, its static prediction, its command."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from legrepurpose.analysis import model_check as mc
from legrepurpose.cli import main
from legrepurpose.robot.design import get_design


def test_settling_time_of_an_exponential_decay_is_tau_ln_a_over_band():
    """y = y_f + A exp(-t / tau) leaves the band |y - y_f| <= b for the last time at tau ln(A / b), exactly
    (the detector interpolates between samples: the error is second order in the 1 ms sample step)."""
    t = np.arange(0.0, 2.0, 1e-3)
    tau, amp, band, final = 0.12, 0.01, 5e-4, 0.1
    y = final + amp * np.exp(-t / tau)
    assert mc.settling_time_s(t, y, final, band) == pytest.approx(tau * np.log(amp / band), abs=2e-5)
    assert mc.settling_time_s(t + 3.0, y, final, band) == pytest.approx(tau * np.log(amp / band), abs=2e-5)
    assert mc.settling_time_s(t, np.full_like(t, final), final, band) == 0.0
    assert np.isnan(mc.settling_time_s(t, y, final - 1.0, band))


def test_settling_and_overshoot_of_a_damped_step_response_match_the_closed_form():
    """The step response y = y_f + A e^(-s t) (cos w t + (s / w) sin w t) (released at rest A above y_f) first
    undershoots y_f at t = pi / w by A e^(-s pi / w); it settles at the last extremum that leaves the band,
    between the envelope time ln(A sqrt(1 + (s/w)^2) / b) / s less half a period and that time."""
    t = np.arange(0.0, 3.0, 2e-4)
    s, w, amp, band, final = 4.0, 60.0, 0.01, 5e-4, 0.095
    y = final + amp * np.exp(-s * t) * (np.cos(w * t) + s / w * np.sin(w * t))
    # The samples miss pi / w by up to half a step: a relative error of (w dt)^2 / 8 at most.
    assert mc.overshoot(y, final) == pytest.approx(amp * np.exp(-s * np.pi / w), rel=1e-4)
    assert mc.overshoot(2 * final - y, final) == pytest.approx(amp * np.exp(-s * np.pi / w), rel=1e-4)
    envelope = np.log(amp * np.hypot(1.0, s / w) / band) / s
    settle = mc.settling_time_s(t, y, final, band)
    assert envelope - np.pi / w < settle <= envelope
    # Exactly: the last sample outside the band lies just before the detector's time, the rest inside it.
    k = np.searchsorted(t, settle)
    assert abs(y[k - 1] - final) > band and (np.abs(y[k:] - final) <= band).all()


def test_stance_height_is_the_standing_pose_less_the_static_deflections():
    """Settled at the nominal pose on a level floor, the body centre stands where `sim.statics` puts it (the
    linkage's travel s(knee + J F / k), the knee balancing servo, parallel flexure curve and series torsion),
    within 1 mm, for level and pitched designs; the deflections themselves are millimetres, so the check has
    teeth; the series flexures carry the weight less the feet's within 10 % (a pitched body's legs also carry
    load across them)."""
    designs = [0, 2, 8, 11]
    rows = mc.stance([get_design(d) for d in designs], mc.ModelCheckConfig(stance_s=1.5))
    for d, row in zip(designs, rows):
        assert row["stance_height_m"] == pytest.approx(row["predicted_height_m"], abs=1e-3), d
        assert row["nominal_pose_height_m"] - row["stance_height_m"] > 2e-3, d
        design = get_design(d)
        above_springs_n = (design.total_mass_kg - sum(leg.foot_mass_kg for leg in design.legs)) * 9.81
        assert row["series_load_n"].sum() == pytest.approx(above_springs_n, rel=0.1), d


def test_model_check_command_writes_its_table(tmp_path):
    """Smoke: `legrepurpose model-check` on one design with short durations writes model_check.csv (one row,
    finite numbers, the stance height near the design's) and the markdown table; a transient as long as the trot
    is refused with one line naming the field."""
    out = tmp_path / "mc"
    argv = ["model-check", "--designs", "2", "--out", str(out), "--stance-s", "0.5", "--drop-s", "0.6",
            "--trot-s", "0.6", "--transient-s", "0.2"]
    assert main(argv) == 0
    with open(out / "model_check.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and rows[0]["design"] == "2" and list(rows[0]) == list(mc.COLUMNS)
    assert all(np.isfinite(float(rows[0][k])) for k in mc.COLUMNS if k not in ("design", "name", "settling_time_s"))
    assert 80.0 < float(rows[0]["stance_height_mm"]) < 110.0
    table = (out / "model_check.md").read_text().splitlines()
    assert len(table) == 3 and table[2].startswith("| 2 |")
    assert (out / "config.json").is_file()
    assert main(argv[:-2] + ["--transient-s", "0.6"]) == 2
