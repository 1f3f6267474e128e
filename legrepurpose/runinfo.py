"""What makes a run folder describe itself: config, git commit and diff, package versions."""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
"""Git is asked about the code that runs: the package's own folder (no repository for an installed wheel)."""
PACKAGES = ("legrepurpose", "torch", "torchrl", "tensordict", "pybullet", "numpy", "scipy", "matplotlib", "pyserial")


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=PACKAGE_DIR, capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a result depends on, plus Python and the platform."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_state() -> dict[str, str]:
    """Commit hash, branch and whether the tree has uncommitted changes."""
    return {"commit": _git("rev-parse", "HEAD").strip(), "branch": _git("rev-parse", "--abbrev-ref", "HEAD").strip(),
            "dirty": bool(_git("status", "--porcelain").strip())}


def write_run_info(run_dir: str | Path, config: dict) -> None:
    """Write config.json, git.json, git.diff and versions.json into run_dir."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    (run_dir / "git.json").write_text(json.dumps(git_state(), indent=2) + "\n")
    (run_dir / "git.diff").write_text(_git("diff", "HEAD"))
    (run_dir / "versions.json").write_text(json.dumps(package_versions(), indent=2) + "\n")


def file_sha256(path) -> str:
    """Hex digest of a file (ties a results table to the exact checkpoint)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
