"""Reading and writing record files: PEER NGA ``.AT2`` and one/two-column text.

Everything that cannot be read raises :class:`rths.errors.RthsInputError` with
a message naming the file and line; nothing is returned half-loaded.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RthsInputError, require_positive
from .motion import _UNIT_ALIASES, UNITS, G, Motion, _unit_factor

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[EeDd][-+]?\d+)?"
_AT2_WEST2_RE = re.compile(rf"NPTS\s*=\s*(\d+)\s*,?\s*DT\s*=\s*({_NUMBER})", re.IGNORECASE)
_AT2_WEST1_RE = re.compile(rf"^\s*(\d+)\s+({_NUMBER})\s+NPTS\s*,?\s*DT", re.IGNORECASE)


# --------------------------------------------------------------------------
# File readers
# --------------------------------------------------------------------------
def _read_lines(path: str | os.PathLike) -> list[str]:
    p = Path(path)
    try:
        # errors="replace": a Latin-1 station name in a header must not stop
        # the read; bad bytes in the data still fail as non-numeric values.
        text = p.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise RthsInputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise RthsInputError(f"{path}: is a directory, not a record file") from None
    except OSError as exc:
        raise RthsInputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return text.splitlines()


def _parse_number(token: str, path: Any, lineno: int) -> float:
    try:
        value = float(token)
    except ValueError:
        raise RthsInputError(f"{path}, line {lineno}: non-numeric value {token!r}") from None
    if not math.isfinite(value):
        raise RthsInputError(f"{path}, line {lineno}: value {token!r} is not finite")
    return value


def read_at2(path: str | os.PathLike) -> Motion:
    """Read a PEER NGA ``.AT2`` acceleration file.

    Parameters
    ----------
    path : str or path-like
        The file. Four header lines, then the acceleration values (any number
        per line, whitespace separated). The fourth line gives NPTS and DT in
        either the NGA-West2 form ``NPTS=  5372, DT=   .0100 SEC`` or the
        NGA-West1 form ``4096    0.0100    NPTS, DT``. The third line states the
        units (``... IN UNITS OF G``; cm/s² and m/s² are also understood).

    Returns
    -------
    Motion
        ``id`` is ``str(path)``; acceleration in m/s². ``metadata`` holds the
        header (``title``), a best-effort ``event``, ``station``, ``component``
        from the second line, ``rsn`` from an ``RSN<n>`` file name, ``pga_g``.

    Raises
    ------
    RthsInputError
        Missing or malformed header, NPTS not matching the data (truncated
        file or extra values), non-numeric or non-finite values; the message
        names the file and line.
    """
    lines = _read_lines(path)
    if len(lines) < 4:
        raise RthsInputError(
            f"{path}, line {len(lines) + 1}: file ends inside the 4-line AT2 header"
        )
    m2 = _AT2_WEST2_RE.search(lines[3])
    m1 = _AT2_WEST1_RE.search(lines[3])
    if m2:
        header_style, npts_s, dt_s = "NGA-West2", m2.group(1), m2.group(2)
    elif m1:
        header_style, npts_s, dt_s = "NGA-West1", m1.group(1), m1.group(2)
    else:
        raise RthsInputError(
            f"{path}, line 4: expected 'NPTS= n, DT= dt SEC' (NGA-West2) or "
            f"'n dt NPTS, DT' (NGA-West1), got {lines[3].strip()!r}"
        )
    npts = int(npts_s)
    dt = float(dt_s.replace("D", "E").replace("d", "e"))
    if npts < 1:
        raise RthsInputError(f"{path}, line 4: NPTS must be >= 1, got {npts}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise RthsInputError(f"{path}, line 4: DT must be > 0, got {dt_s!r}")

    units = _at2_units(lines[2], path)
    values: list[float] = []
    last_line = 4
    for lineno, line in enumerate(lines[4:], start=5):
        tokens = line.split()
        if not tokens:
            continue
        for tok in tokens:
            if len(values) == npts:
                raise RthsInputError(
                    f"{path}, line {lineno}: more values than NPTS={npts} "
                    f"given in the header (line 4)"
                )
            values.append(_parse_number(tok, path, lineno))
        last_line = lineno
    if len(values) < npts:
        raise RthsInputError(
            f"{path}, line {last_line}: file is truncated: header (line 4) gives "
            f"NPTS={npts} but the data end after {len(values)} values"
        )

    meta: dict[str, Any] = {
        "source": "file",
        "format": f"AT2 ({header_style})",
        "path": str(path),
        "title": lines[1].strip(),
        "units": units,
        "scale": 1.0,
        "fema_factor": None,
        "year": None,
        "magnitude": None,
    }
    meta.update(_at2_title_fields(lines[1]))
    rsn = re.search(r"RSN(\d+)", Path(path).name, re.IGNORECASE)
    meta["rsn"] = int(rsn.group(1)) if rsn else None
    acc = np.asarray(values) * UNITS[units]
    return _file_motion(path, dt, acc, meta)


def _at2_units(line: str, path: Any) -> str:
    text = line.upper()
    if "VELOCITY" in text or "DISPLACEMENT" in text:
        raise RthsInputError(f"{path}, line 3: not an acceleration record: {line.strip()!r}")
    m = re.search(r"UNITS\s+OF\s+(\S+)", text)
    if not m:
        return "g"  # PEER acceleration files are in g; older ones may not say so
    word = m.group(1).rstrip(".,")
    if word == "G":
        return "g"
    key = _UNIT_ALIASES.get(word.lower().replace("sec", "s"))
    if key is None:
        raise RthsInputError(f"{path}, line 3: unknown units {m.group(1)!r}")
    return key


def _at2_title_fields(line: str) -> dict[str, Any]:
    # NGA-West2: "Event, date, Station, component"; NGA-West1:
    # "EVENT date, STATION, component (owner station)". Best effort only.
    parts = [p.strip() for p in line.split(",")]
    if len(parts) >= 4:
        return {"event": parts[0], "station": ", ".join(parts[2:-1]), "component": parts[-1]}
    if len(parts) == 3:
        return {"event": parts[0], "station": parts[1], "component": parts[2]}
    return {"event": None, "station": None, "component": None}


def _file_motion(path: Any, dt: float, acc_ms2: np.ndarray, meta: dict[str, Any]) -> Motion:
    meta["pga_g"] = float(np.max(np.abs(acc_ms2))) / G
    meta["dt"] = dt
    meta["npts"] = int(acc_ms2.size)
    meta["duration"] = (acc_ms2.size - 1) * dt
    return Motion(str(path), dt, acc_ms2, meta)


def _split_row(line: str) -> list[str]:
    if "," in line:
        parts = [p.strip() for p in line.split(",")]
        while parts and parts[-1] == "":  # tolerate a trailing comma
            parts.pop()
        return parts
    return line.split()


def read_text(path: str | os.PathLike, dt: float | None = None, units: str = "g") -> Motion:
    """Read a two-column (time, acceleration) or one-column (acceleration) text file.

    Parameters
    ----------
    path : str or path-like
        The file. Columns separated by commas or whitespace; blank lines and
        lines starting with ``#`` are skipped; the first other line may be a
        header (e.g. ``time,acc``). The time column [s] must be uniformly
        spaced (within 1 % of a step; rounding in printed times is fine).
    dt : float, optional
        Time step [s]. Required for one-column files; for two-column files it
        is checked against the time column (0.1 % tolerance).
    units : {"g", "m/s2", "cm/s2"}
        Units of the acceleration column. Default ``"g"``.

    Returns
    -------
    Motion
        ``id`` is ``str(path)``; acceleration in m/s². If the time column does
        not start at 0, the first sample is taken as t = 0 and the original
        start is kept in ``metadata["t0"]``.

    Raises
    ------
    RthsInputError
        Empty file, non-numeric or non-finite values, rows with the wrong
        number of columns (e.g. a truncated last line), non-uniform or
        non-increasing time column, missing or inconsistent ``dt``; the
        message names the file and line.
    """
    units, factor = _unit_factor(units)
    if dt is not None:
        dt = require_positive(f"{path}: dt", dt)
    rows: list[list[float]] = []
    linenos: list[int] = []
    ncol: int | None = None
    header: str | None = None
    for lineno, raw in enumerate(_read_lines(path), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tokens = _split_row(line)
        if ncol is None and header is None and not rows:
            try:
                [float(t) for t in tokens]
            except ValueError:
                header = line  # the optional header line
                continue
        if ncol is None:
            ncol = len(tokens)
            if ncol not in (1, 2):
                raise RthsInputError(
                    f"{path}, line {lineno}: expected 1 column (acceleration) or 2 "
                    f"(time, acceleration), found {ncol}"
                )
        elif len(tokens) != ncol:
            raise RthsInputError(
                f"{path}, line {lineno}: expected {ncol} column(s) like the lines "
                f"above, found {len(tokens)} (truncated file?)"
            )
        rows.append([_parse_number(t, path, lineno) for t in tokens])
        linenos.append(lineno)
    if not rows:
        raise RthsInputError(f"{path}: no data (empty file)")

    data = np.asarray(rows)
    meta: dict[str, Any] = {
        "source": "file",
        "path": str(path),
        "units": units,
        "header": header,
        "scale": 1.0,
        "fema_factor": None,
        "rsn": None,
        "event": None,
        "year": None,
        "magnitude": None,
        "station": None,
        "component": None,
    }
    if ncol == 1:
        if dt is None:
            raise RthsInputError(
                f"{path}: one column of data and no time step: give dt (--motion-dt)"
            )
        meta["format"] = "text (1 column)"
        return _file_motion(path, dt, data[:, 0] * factor, meta)

    t = data[:, 0]
    meta["format"] = "text (2 columns)"
    step = _uniform_step(t, linenos, path)
    if dt is not None and abs(step - dt) > 1e-3 * dt:
        raise RthsInputError(
            f"{path}: dt={dt:g} s was given but the time column has a step of {step:g} s"
        )
    if t[0] != 0.0:
        meta["t0"] = float(t[0])
    return _file_motion(path, dt if dt is not None else step, data[:, 1] * factor, meta)


def _uniform_step(t: np.ndarray, linenos: list[int], path: Any) -> float:
    """Step of a uniformly spaced time column, or an error naming the bad line."""
    if t.size < 2:
        raise RthsInputError(f"{path}, line {linenos[0]}: a time column needs at least two rows")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        raise RthsInputError(
            f"{path}, line {linenos[bad[0] + 1]}: time {t[bad[0] + 1]:g} s does not "
            f"increase (previous row {t[bad[0]]:g} s)"
        )
    # Printed times carry rounding, so allow 1 % of a step; a skipped or
    # repeated sample is off by a whole step. The median step locates the
    # first bad row; the mean step (end to end) is the one returned, and the
    # rows must also stay on its grid (no slow drift).
    median = float(np.median(steps))
    off_step = np.flatnonzero(np.abs(steps - median) > 0.01 * median)
    step = (t[-1] - t[0]) / (t.size - 1)
    off_grid = np.flatnonzero(np.abs(t - (t[0] + np.arange(t.size) * step)) > 0.01 * step)
    if off_step.size or off_grid.size:
        k = int(off_step[0]) + 1 if off_step.size else int(off_grid[0])
        raise RthsInputError(
            f"{path}, line {linenos[k]}: time column is not uniform (step "
            f"{t[k] - t[k - 1]:g} s here, {median:g} s typically)"
        )
    return float(step)


def write_text(
    motion: Motion,
    path: str | os.PathLike,
    *,
    units: str = "g",
    delimiter: str = ",",
) -> None:
    """Write a motion as a two-column text file that :func:`read_text` reads back.

    Parameters
    ----------
    motion : Motion
        The motion.
    path : str or path-like
        Output file.
    units : {"g", "m/s2", "cm/s2"}
        Units of the acceleration column.
    delimiter : str
        Column separator, ``","`` (CSV) or ``" "``.

    Notes
    -----
    Values are written with 17 significant digits, so the round trip is exact.
    """
    units, factor = _unit_factor(units)
    acc = motion.acceleration / factor
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(f"# {motion.id}, dt = {motion.dt!r} s\n")
        fh.write(f"time_s{delimiter}acceleration_{units.replace('/', '_per_')}\n")
        for tk, ak in zip(motion.time.tolist(), acc.tolist(), strict=True):
            fh.write(f"{tk!r}{delimiter}{ak!r}\n")


def _is_at2(path: str | os.PathLike) -> bool:
    if Path(path).suffix.lower() == ".at2":
        return True
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            first = fh.readline()
    except OSError:
        return False
    return first.lstrip().upper().startswith("PEER")


__all__ = [
    "read_at2",
    "read_text",
    "write_text",
]
