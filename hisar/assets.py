"""Where ``assets/`` is: the source tree's top-level folder, or its copy inside an installed wheel."""

from __future__ import annotations

import os
from pathlib import Path


def assets_dir() -> Path:
    """The assets folder; ``HISAR_ASSETS`` overrides the lookup."""
    override = os.environ.get("HISAR_ASSETS")
    candidates = [Path(override)] if override else []
    here = Path(__file__).resolve().parent
    candidates += [here.parent / "assets", here / "_assets"]
    for path in candidates:
        if (path / "hisar.urdf").is_file():
            return path
    raise FileNotFoundError(f"HISAR assets not found in any of: {', '.join(map(str, candidates))}")


def asset(name: str) -> Path:
    return assets_dir() / name
