"""Helpers shared by the subcommands: ranges, refusals, outputs, provenance.

The rules are those of the project's command-line conventions: a refusal is
one line naming the argument, what was found and what is accepted (exit 2);
a runtime fault exits 1; Ctrl-C exits 130; `--json` prints exactly one JSON
object with no NaN or Infinity.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy is imported where used: the command line starts without it
    import numpy as np

__all__ = [
    "UsageError",
    "parse_grid",
    "parse_number",
    "check_output",
    "dump_json",
    "json_ready",
]


class UsageError(ValueError):
    """Bad usage or bad input: exit status 2."""


def parse_number(name: str, text: str) -> float:
    """Parse a finite float for flag ``name`` or raise `UsageError`."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise UsageError(f"--{name}: expected a number, found {text!r}") from None
    if not math.isfinite(v):
        raise UsageError(f"--{name}: expected a finite number, found {text!r}")
    return v


def parse_grid(name: str, text: str) -> np.ndarray:
    """Parse START:STOP:COUNT (inclusive, like numpy.linspace) or one number.

    Returns
    -------
    ndarray, shape (COUNT,)
    """
    import numpy as np

    parts = str(text).split(":")
    if len(parts) == 1:
        return np.array([parse_number(name, parts[0])])
    if len(parts) != 3:
        raise UsageError(f"--{name}: expected START:STOP:COUNT or a number, found {text!r}")
    start = parse_number(name, parts[0])
    stop = parse_number(name, parts[1])
    try:
        count = int(parts[2])
    except ValueError:
        raise UsageError(
            f"--{name}: expected a whole COUNT >= 1 in START:STOP:COUNT, found {parts[2]!r}"
        ) from None
    if count < 1:
        raise UsageError(
            f"--{name}: expected a COUNT >= 1 (an empty range has no points), found {count}"
        )
    if count > 1 and stop < start:
        raise UsageError(f"--{name}: expected START <= STOP, found {text!r}")
    return np.linspace(start, stop, count)


def check_output(path: str | os.PathLike, force: bool, flag: str) -> Path:
    """Refuse to overwrite ``path`` without --force, and check its folder is writable.

    Returns
    -------
    Path
    """
    p = Path(path)
    if p.exists() and not force:
        raise UsageError(f"{flag}: {p} exists; pass --force to overwrite it")
    if p.is_dir():
        raise UsageError(f"{flag}: {p} is a folder; expected a file path")
    parent = p.parent if str(p.parent) else Path(".")
    for anc in [parent, *parent.parents]:
        if anc.exists():
            if not anc.is_dir():
                raise UsageError(f"{flag}: cannot write {p}: {anc} is not a folder")
            if not os.access(anc, os.W_OK | os.X_OK):
                raise UsageError(f"{flag}: cannot write {p}: {anc} is not writable")
            break
    return p


def json_ready(obj):
    """``obj`` for JSON: numpy values as Python ones, paths as text, NaN and inf as None."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    import numpy as np

    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dump_json(obj: dict, stream=None) -> None:
    """Write one JSON object (NaN and inf become null) and a newline."""
    stream = stream or sys.stdout
    stream.write(json.dumps(json_ready(obj), allow_nan=False) + "\n")
    stream.flush()
