"""Where rths's FMU builds go and the C toolchain they use (imports only rths.caches).

:func:`cache_root` is the FMU cache, :func:`find_c_compiler` the C compiler
and :func:`fmi2_headers` fmpy's FMI 2.0 headers, shared by the FMU builds
(:mod:`rths.fmi.build`, :mod:`rths.fmi.lanefmus`) and the FMI export layer
(:mod:`rths.fmi.bridge`), which therefore do not import each other both ways.
"""

from __future__ import annotations

import os
import shlex
import shutil
from pathlib import Path

from ..caches import user_cache_dir


def cache_root() -> Path:
    """Directory holding the built FMU sets: ``$RTHS_FMU_CACHE`` or ``~/.cache/rths/fmus``."""
    return user_cache_dir("fmus", "RTHS_FMU_CACHE")  # the one rule of rths's cache directories


def find_c_compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` if set (and found), else ``cc``, ``gcc`` or ``clang``."""
    env = os.environ.get("CC", "").strip()
    if env:
        words = shlex.split(env)
        path = shutil.which(words[0])
        return [path, *words[1:]] if path else None
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def fmi2_headers() -> Path:
    """The directory of the FMI 2.0 headers that fmpy ships (``fmi2Functions.h``)."""
    import fmpy  # lazy: only to build the C FMU

    return Path(fmpy.__file__).resolve().parent / "c-code"


__all__ = ["cache_root", "find_c_compiler", "fmi2_headers"]
