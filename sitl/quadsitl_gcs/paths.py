"""Where the repository, its missions and the daemon binary are.

The package lives at `<repo>/sitl/quadsitl_gcs/`, so the repository root is two
levels up; `QUADSITL_BIN` overrides the binary (e.g. a debug build).
"""

import os
from pathlib import Path

SITL_DIR = Path(__file__).resolve().parent.parent
REPO_DIR = SITL_DIR.parent
MISSIONS_DIR = REPO_DIR / "missions"
FIGURES_DIR = SITL_DIR / "figures"


def quadsitl_bin() -> Path:
    """The daemon binary: $QUADSITL_BIN, else the release build of this repo."""
    env = os.environ.get("QUADSITL_BIN")
    if env:
        return Path(env)
    return REPO_DIR / "target" / "release" / "quadsitl"
