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
    "grid_count",
    "parse_number",
    "check_output",
    "dump_json",
    "json_ready",
]


class UsageError(ValueError):
    """Bad usage or bad input: exit status 2."""


#: Largest magnitude of each physical flag, in its unit: far beyond any pendulum, and small
#: enough that no power of it in the theory or the loop overflows (``--beta 1e308`` is refused).
MAGNITUDE_LIMITS = {
    "beta": 1e6,
    "fr": 1e6,
    "dt": 1e3,
    "phi0": 1e3,
    "theta0": 1e3,
    "wbar": 1e6,
    "abar": 1e6,
    "av": 1e6,
    "ar": 1e6,
    "wbar-min": 1e6,
    "wbar-max": 1e6,
    "sigma-beta": 1e6,
    "sigma-fr": 1e6,
    "true-beta": 1e6,
    "true-fr": 1e6,
    "true-ar": 1e6,
    "noise": 1e3,
    "quadratic": 1e6,
    "coulomb": 1e9,
    "drive-limit": 1e3,
    "kick": 1e3,
    "pulse": 1e3,
    "angle-scale": 1e12,
}


def parse_number(name: str, text: str) -> float:
    """Parse a finite float for flag ``name`` or raise `UsageError`.

    Physical flags are also bounded in magnitude (`MAGNITUDE_LIMITS`).
    """
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise UsageError(f"--{name}: expected a number, found {text!r}") from None
    if not math.isfinite(v):
        raise UsageError(f"--{name}: expected a finite number, found {text!r}")
    lim = MAGNITUDE_LIMITS.get(name)
    if lim is not None and abs(v) > lim:
        raise UsageError(
            f"--{name}: expected a number of magnitude at most {lim:g}, found {text!r}"
        )
    return v


def _grid_parts(name: str, text: str):
    """(start, stop, count) of START:STOP:COUNT or one number, validated, nothing allocated."""
    parts = str(text).split(":")
    if len(parts) == 1:
        try:
            float(parts[0])
        except ValueError:  # neither a number nor a grid: say both
            raise UsageError(
                f"--{name}: expected a number or START:STOP:COUNT, found {text!r}"
            ) from None
        v = parse_number(name, parts[0])
        return v, v, 1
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
    return start, stop, count


def grid_count(name: str, text: str) -> int:
    """The COUNT of a grid flag (1 for one number), validated, nothing allocated: a command
    plans its whole job's memory from the counts before `parse_grid` allocates an axis."""
    return _grid_parts(name, text)[2]


def parse_grid(name: str, text: str) -> np.ndarray:
    """Parse START:STOP:COUNT (inclusive, like numpy.linspace) or one number.

    Returns
    -------
    ndarray, shape (COUNT,)
    """
    import numpy as np

    start, stop, count = _grid_parts(name, text)
    if count == 1 and ":" not in str(text):
        return np.array([start])
    from stability import check_memory

    check_memory(f"--{name}", 8.0 * count, f"an axis of {count} values")
    from stability import grid_axis

    return grid_axis(start, stop, count)


def check_output(
    path: str | os.PathLike, force: bool, flag: str, recognise=None, kind=None
) -> Path:
    """Refuse an existing ``path`` without --force, or one this toolkit did not write.

    With --force an existing file is replaced only when it is an output of
    interreality (`stability.written_by_us`, or ``recognise(path)``); the
    folder must be writable. Writers then replace it atomically.

    Returns
    -------
    Path
    """
    from stability import check_replace

    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{flag}: {p} is a folder; expected a file path")
    check_replace(p, force, flag, recognise, kind)
    parent = p.parent if str(p.parent) else Path(".")
    for anc in [parent, *parent.parents]:
        if anc.exists():
            if not anc.is_dir():
                raise UsageError(f"{flag}: cannot write {p}: {anc} is not a folder")
            if not os.access(anc, os.W_OK | os.X_OK):
                raise UsageError(f"{flag}: cannot write {p}: {anc} is not writable")
            break
    return p


#: argparse destinations that name the files a command reads, and those it writes
INPUT_DESTS = ("files", "calibration", "rig", "campaign", "decay", "experiment", "sweep")
OUTPUT_DESTS = ("out", "plot", "csv", "init")


def check_outputs_apart(args) -> None:
    """Refuse a command line whose output would overwrite one of its inputs
    (`stability.check_apart`); a report's folder is refused only when it is an input itself."""
    from stability import check_apart

    def pairs(dests):
        got = []
        for d in dests:
            v = getattr(args, d, None)
            for p in v if isinstance(v, (list, tuple)) else [v]:
                if isinstance(p, (str, os.PathLike)) and str(p):
                    got.append(("--" + d.replace("_", "-") if d != "files" else "FILE", p))
        return got

    outs, ins = pairs(OUTPUT_DESTS), pairs(INPUT_DESTS)
    if getattr(args, "command", None) == "report":  # its other files are never touched
        from stability import same_path

        outs = [(f, p) for f, p in outs if any(same_path(p, i) for _, i in ins)]
    check_apart(outs, ins)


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
