"""Package layering (STYLE.md): the numpy-only layers import neither torch nor torchrl."""

import subprocess
import sys

import pytest

NUMPY_ONLY = ["legrepurpose.design", "legrepurpose.urdf", "legrepurpose.laws", "legrepurpose.task",
              "legrepurpose.observation", "legrepurpose.bullet", "legrepurpose.floors", "legrepurpose.sim",
              "legrepurpose.maps", "legrepurpose.map_analysis", "legrepurpose.metrics",
              "legrepurpose.select", "legrepurpose.hardware.protocol", "legrepurpose.hardware.framing",
              "legrepurpose.hardware.link", "legrepurpose.hardware.host_policy", "legrepurpose.rl",
              "legrepurpose.rl.resolve"]
BELOW_RL = ["legrepurpose.design", "legrepurpose.task", "legrepurpose.observation", "legrepurpose.sim",
            "legrepurpose.env", "legrepurpose.curriculum", "legrepurpose.maps", "legrepurpose.select"]
"""Layers the rl package builds on: importing one of them loads no module of legrepurpose.rl."""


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


@pytest.mark.parametrize("module", BELOW_RL)
def test_layers_below_rl_do_not_import_it(module):
    """Layering: the rl package sits above the env; importing a layer below it loads nothing of legrepurpose.rl."""
    code = (f"import sys, {module}; bad = [m for m in sys.modules if m.startswith('legrepurpose.rl')]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_the_host_resolves_zero_without_torch():
    """The host's policy argument 'zero' goes through the one resolver and loads no torch (a file would)."""
    code = ("import sys, numpy as np; from legrepurpose.hardware.host_policy import resolve_policy; "
            "p = resolve_policy('zero'); assert p.label == 'zero' and p(np.zeros((1, 46))).shape == (1, 8); "
            "sys.exit(1 if 'torch' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
