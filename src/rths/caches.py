"""Where rths keeps what it derives once and reuses: the user's cache directory.

Every cache rths writes lives under one base, ``$XDG_CACHE_HOME/rths`` (default
``~/.cache/rths``), one subdirectory per kind, each with its own override
variable (``RTHS_FMU_CACHE`` for the FMUs, ``RTHS_MOTION_CACHE`` for the
decoded built-in records).
"""

from __future__ import annotations

import os
from pathlib import Path


def user_cache_dir(kind: str, override: str) -> Path:
    """The cache directory of ``kind``: ``$<override>`` if set, else ``<base>/rths/<kind>``.

    Parameters
    ----------
    kind : str
        Subdirectory name under the base (``"fmus"``, ``"motions"``).
    override : str
        Name of the environment variable that replaces the whole path.
    """
    env = os.environ.get(override)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "rths" / kind
