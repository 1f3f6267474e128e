"""Every paper-figure script draws a PNG from our results (trials.csv) and from the paper's reference maps."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from legrepurpose.figures.style import source_label, titled
from legrepurpose.maps import TORQUE_COLUMNS

SCRIPTS_DIR = Path(__file__).resolve().parents[1] / "paper_figures"
SCRIPTS = ["fig5_design0_velocity", "fig6_velocity_all", "fig7_cot_all", "fig8_leg_pairs"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(f"paper_figures_{name}", SCRIPTS_DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory) -> Path:
    """A tiny trials.csv: designs 0, 2, 8, 12, a small triangle of cells each, two trials per cell, some COT empty."""
    d = tmp_path_factory.mktemp("results")
    rng = np.random.default_rng(0)
    with open(d / "trials.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["design", "ix", "iz", "ifx", "ifz", "px", "pz", "fx", "fz", "vx_cmd", "wz_cmd", "r_v", "cot",
                    *TORQUE_COLUMNS])
        for design in (0, 2, 8, 12):
            for ix in range(3):
                for iz in range(3):
                    for ifz in range(2, 6):
                        for ifx in range(3 - (5 - ifz) // 2, 5 + (5 - ifz) // 2):
                            for _ in range(2):
                                fx = ifx - 3.5 + rng.uniform(-0.5, 0.5)
                                cot = "" if rng.random() < 0.2 else f"{rng.uniform(0.8, 2.5):.3f}"
                                w.writerow([design, ix, iz, ifx, ifz, 0.1 * (ix - 1), 0.05 * (iz - 1), fx,
                                            ifz - 3.5, -0.2 * np.sign(fx), 0.0, rng.uniform(0.6, 1.6), cot,
                                            *rng.uniform(0.02, 0.2, 8)])
    return d


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_draws_ours(name, results_dir, tmp_path):
    """main(results_dir, out, 'ours') aggregates the synthetic trials.csv and writes a non-empty PNG."""
    out = load_script(name).main(results_dir, tmp_path / f"{name}.png", source="ours")
    assert out.read_bytes()[:8] == PNG_MAGIC and out.stat().st_size > 5000


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_draws_paper(name, tmp_path):
    """main(..., source='paper') reads the reference maps (results_dir unused) and writes a non-empty PNG."""
    out = load_script(name).main(tmp_path / "no_results_here", tmp_path / f"{name}_paper.png", source="paper")
    assert out.read_bytes()[:8] == PNG_MAGIC and out.stat().st_size > 5000


def test_paper_label():
    """Figures drawn from the paper's data say so in their title; ours never claim to be reference data."""
    assert "paper (reference data)" in titled("Fig", "paper")
    assert source_label("ours") == "ours" and "reference" not in titled("Fig", "ours")
    with pytest.raises(ValueError):
        source_label("mine")
