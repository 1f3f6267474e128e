"""Package layering (STYLE.md): the numpy-only layers import neither torch nor torchrl, and each layer
imports only the layers below it (robot, task, sim, envs, rl, analysis; hardware beside them)."""

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

NUMPY_ONLY = ["legrepurpose.robot.design", "legrepurpose.robot.urdf", "legrepurpose.sim.laws",
              "legrepurpose.task.rewards", "legrepurpose.task.commands", "legrepurpose.task.observation",
              "legrepurpose.task.symmetry", "legrepurpose.sim.bullet",
              "legrepurpose.sim.floors", "legrepurpose.sim.robot_group", "legrepurpose.analysis.maps",
              "legrepurpose.analysis.map_analysis", "legrepurpose.task.metrics", "legrepurpose.analysis.select",
              "legrepurpose.analysis.gait", "legrepurpose.analysis.reliability", "legrepurpose.analysis.agreement",
              "legrepurpose.hardware.protocol", "legrepurpose.hardware.framing", "legrepurpose.hardware.link",
              "legrepurpose.hardware.host_policy", "legrepurpose.rl", "legrepurpose.rl.resolve", "legrepurpose.config",
              "legrepurpose.fields"]
BELOW_RL = ["legrepurpose.robot.design", "legrepurpose.task.rewards", "legrepurpose.task.commands",
            "legrepurpose.task.observation",
            "legrepurpose.sim.robot_group", "legrepurpose.envs.leg_env", "legrepurpose.envs.curriculum",
            "legrepurpose.analysis.maps", "legrepurpose.analysis.select"]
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


COMMANDS = ["designs", "urdf", "render", "physics-check", "model-check", "demo", "rollout", "train", "warmstart",
            "evaluate", "select", "analyze", "virtual-robot", "log", "experiment"]
"""The subcommands, in the order `legrepurpose --help` lists them."""


def test_cli_registers_the_documented_commands_and_lets_an_import_error_through(monkeypatch):
    """`build_parser` registers exactly the subcommands README.md's Command line lists, each once; a command module
    that fails to import fails the parser (the module list is explicit: nothing is skipped as if optional)."""
    from legrepurpose import cli

    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == COMMANDS
    block = (REPO / "README.md").read_text().split("## Command line", 1)[1].split("```")[1]
    assert sorted(re.findall(r"^legrepurpose ([a-z-]+)", block, re.MULTILINE)) == sorted(COMMANDS)

    monkeypatch.setitem(sys.modules, "legrepurpose.cli.select", None)  # its import now raises ModuleNotFoundError
    with pytest.raises(ModuleNotFoundError, match="legrepurpose.cli.select"):
        cli.build_parser()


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


LAYERS = {
    "robot": (("torch", "torchrl", "tensordict", "pybullet"), ("sim", "task", "envs", "rl", "analysis", "hardware")),
    "task": (("torch", "torchrl", "tensordict", "pybullet"), ("sim", "envs", "rl", "analysis", "hardware")),
    "sim": (("torch", "torchrl", "tensordict"), ("envs", "rl", "analysis", "hardware")),
    "envs": ((), ("rl", "analysis", "hardware")),
    "hardware": (("torch", "torchrl", "tensordict", "pybullet"), ("envs", "analysis", "figures", "cli")),
}
"""Per layer: the libraries and the package layers that importing any of its modules may not load."""


def _layer_modules(layer):
    return sorted(f"legrepurpose.{layer}.{p.stem}" for p in (REPO / "legrepurpose" / layer).glob("*.py")
                  if p.stem != "__init__") + [f"legrepurpose.{layer}"]


@pytest.mark.parametrize("layer", sorted(LAYERS))
def test_layer_order(layer):
    """Layer order: every module of a layer, imported in a fresh interpreter, loads none of the libraries and
    none of the package layers above it (robot < task < sim < envs < rl < analysis; hardware loads neither
    torch nor pybullet until a simulated body is built)."""
    libs, above = LAYERS[layer]
    modules = _layer_modules(layer)
    assert len(modules) > 1
    code = ("import importlib, sys\n"
            f"for m in {modules!r}: importlib.import_module(m)\n"
            f"bad = [m for m in sys.modules if m in {libs!r} or m.split('.')[:2] in "
            f"[['legrepurpose', a] for a in {above!r}]]\n"
            "assert not bad, bad\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
