"""Package layering (STYLE.md): the numpy-only layers import neither torch nor torchrl."""

import subprocess
import sys

import pytest

NUMPY_ONLY = ["legrepurpose.design", "legrepurpose.urdf", "legrepurpose.laws", "legrepurpose.task",
              "legrepurpose.observation", "legrepurpose.bullet", "legrepurpose.floors", "legrepurpose.sim",
              "legrepurpose.maps", "legrepurpose.map_analysis", "legrepurpose.metrics",
              "legrepurpose.select", "legrepurpose.hardware.protocol", "legrepurpose.hardware.framing",
              "legrepurpose.hardware.link"]


@pytest.mark.parametrize("module", NUMPY_ONLY)
def test_numpy_only_layer_does_not_import_torch(module):
    """Layering: importing a bottom layer in a fresh interpreter leaves torch and torchrl unimported."""
    code = (f"import sys, {module}; bad = [m for m in ('torch', 'torchrl', 'tensordict') if m in sys.modules]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_cli_parser_starts_without_torch():
    """The command line builds its parser (all subcommands) without importing torch, so `designs` is instant."""
    code = ("import sys; from legrepurpose.cli import build_parser; build_parser(); "
            "sys.exit(1 if 'torch' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
