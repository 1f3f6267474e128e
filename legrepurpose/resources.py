"""Files the package carries: the study's reference data and the shipped policy with its maps.

Everything here is package data (`legrepurpose/data/`), found through `importlib.resources`, so an
installed package works from any working directory with nothing beside it. Nothing in the package
reads a path relative to the checkout or the current directory.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

SHIPPED = "shipped"
"""The word that names the package's own deployable policy wherever a policy file is asked for."""
REFERENCE_FILES = ("legs.csv", "designs.csv", "paper_maps.csv", "paper_table2.csv",
                   "authors_leg_model.json", "authors_leg_curves.csv")
"""The study's published numbers (data/reference/README.md says whose and from where)."""


def _data(*parts: str) -> Path:
    node = files("legrepurpose") / "data"
    for part in parts:
        node = node / part
    # The package is installed as a folder (setup.py sets zip_safe=False), so a resource is a real file.
    return Path(str(node))


def reference_path(name: str) -> Path:
    """Path of one of the study's reference files (one of REFERENCE_FILES)."""
    if name not in REFERENCE_FILES:
        raise ValueError(f"reference file must be one of {', '.join(REFERENCE_FILES)}, not {name!r}")
    path = _data("reference", name)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the package's reference data is missing (reinstall legrepurpose)")
    return path


def shipped_path(name: str) -> Path:
    """Path of a shipped artifact: 'policy.pt' (the deployable policy) or 'maps.csv' (its performance maps)."""
    if name not in ("policy.pt", "maps.csv"):
        raise ValueError(f"shipped file must be 'policy.pt' or 'maps.csv', not {name!r}")
    return _data("shipped", name)


def shipped_policy_path() -> Path:
    """The deployable policy the package ships (may be absent in a stripped install: check `.is_file()`)."""
    return shipped_path("policy.pt")


def shipped_maps_path() -> Path:
    """The shipped policy's performance maps (maps.csv: one row per design and unlocked cell)."""
    return shipped_path("maps.csv")
