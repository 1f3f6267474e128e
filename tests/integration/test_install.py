"""A non-editable install works on its own: from another directory, with nothing of the checkout beside it.

The package is installed with `pip install --no-deps --target DIR .` (a real, non-editable build of the
checkout, without the dependencies this interpreter already has) and run from an empty working directory with
only DIR on the path, so any path built from the checkout (results/, urdf/, paper_figures/, a sibling folder)
would be missing there.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """DIR holding a non-editable install of this checkout (no dependencies: this interpreter has them)."""
    target = tmp_path_factory.mktemp("site")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(REPO)],
        capture_output=True, text=True, timeout=600, check=False)
    assert build.returncode == 0, build.stderr[-2000:]
    return target


def _run(installed: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(installed)
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600,
                          check=False)


def test_installed_package_is_the_copy_not_the_checkout(installed, tmp_path):
    """The interpreter imports legrepurpose from the install, which carries the reference data and shipped maps."""
    code = ("import legrepurpose, legrepurpose.resources as r; print(legrepurpose.__file__); "
            "print(r.reference_path('paper_maps.csv')); print(r.shipped_maps_path().is_file())")
    out = _run(installed, tmp_path, "-c", code)
    assert out.returncode == 0, out.stderr
    package_file, paper_maps, shipped = out.stdout.split()
    assert Path(package_file).is_relative_to(installed)
    assert Path(paper_maps).is_relative_to(installed)
    assert shipped == "True"


@pytest.mark.parametrize("args", [
    ("analyze", "--source", "paper"),
    ("select", "--source", "paper", "--task", "pull", "--force", "2", "--speed", "0.1"),
    ("select", "--task", "pull", "--force", "1", "--speed", "0.2"),
    ("designs",),
], ids=["analyze-paper", "select-paper", "select-shipped-maps", "designs"])
def test_cli_runs_from_another_directory(installed, tmp_path, args):
    """Each command exits 0 from an empty directory on the installed package alone, with no traceback."""
    out = _run(installed, tmp_path, "-m", "legrepurpose.cli", *args)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    assert out.stdout.strip()


@pytest.mark.parametrize("script", ["fig5_design0_velocity", "fig6_velocity_all", "fig7_cot_all", "fig8_leg_pairs"])
def test_paper_figure_scripts_run_on_the_installed_package(installed, tmp_path, script):
    """Each Fig. 5-8 script draws the paper's reference maps to a PNG, run from another directory."""
    png = tmp_path / f"{script}.png"
    out = _run(installed, tmp_path, str(REPO / "paper_figures" / f"{script}.py"), "--source", "paper",
               "--out", str(png))
    assert out.returncode == 0, out.stderr
    assert png.read_bytes()[:8] == PNG_MAGIC
