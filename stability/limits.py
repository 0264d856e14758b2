"""Safe inputs: bounded sizes, complete lines, planned memory, checked before use.

- `read_input_text`: an input file (--calibration, --rig) is refused above
  `MAX_INPUT_BYTES`, or when it is not a regular file (a folder, /dev/zero).
- `complete_length`, `head_stream`, `partial_line_note`: a file still being
  written, or cut by a crash or a full disk, is read up to its last line
  end; the partial last line is dropped and said, in the same words by
  every reader (run records, free-decay recordings).
- `check_memory`: every size a user gives is checked against the planned
  memory limit (`memory_limit_bytes`, 4 GiB unless the environment variable
  ``INTERREALITY_MAX_MEMORY`` says otherwise) before it is allocated.

The rules of the outputs (replace only what the toolkit wrote, atomic
writes) are `stability.outputs`.
"""

from __future__ import annotations

import io
import os
import stat
from pathlib import Path

__all__ = [
    "MAX_INPUT_BYTES",
    "MEMORY_ENV",
    "DEFAULT_MEMORY_LIMIT",
    "InputTooLargeError",
    "MemoryLimitError",
    "read_input_text",
    "complete_length",
    "head_stream",
    "partial_line_note",
    "memory_limit_bytes",
    "check_memory",
    "format_bytes",
]

#: Largest input file (--calibration, --rig) read [bytes]; no such file is larger than a few kB.
MAX_INPUT_BYTES = 10 * 2**20

#: Environment variable that sets the planned-memory limit (bytes, or with a suffix k, M, G, T).
MEMORY_ENV = "INTERREALITY_MAX_MEMORY"

#: Planned-memory limit when `MEMORY_ENV` is not set [bytes].
DEFAULT_MEMORY_LIMIT = 4 * 2**30


class InputTooLargeError(ValueError):
    """An input file is larger than any file of its kind (exit status 2)."""


class MemoryLimitError(ValueError):
    """A request whose planned memory exceeds the limit (exit status 2)."""


# -- bounded inputs ---------------------------------------------------------------------------


def read_input_text(path, what: str, limit: int = MAX_INPUT_BYTES) -> str:
    """Read a small input file (calibration, rig) as text, refusing what no such file is.

    Parameters
    ----------
    path : str or Path
    what : str
        Its kind, for the message ("calibration", "rig").
    limit : int
        Largest size accepted [bytes].

    Raises
    ------
    ValueError
        No such file, not a regular file (a folder, a device such as
        /dev/zero), larger than ``limit``, or not UTF-8 text; the message
        starts with ``what: PATH:``.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise ValueError(f"{what}: {p}: no such file") from None
    except OSError as exc:
        raise ValueError(f"{what}: {p}: cannot be read ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise ValueError(f"{what}: {p}: is a folder; expected a {what} file")
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{what}: {p}: not a regular file; expected a {what} file")
    if st.st_size > limit:
        raise InputTooLargeError(
            f"{what}: {p}: {format_bytes(st.st_size)}; expected a {what} file of at most "
            f"{format_bytes(limit)}"
        )
    try:
        with open(p, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise ValueError(f"{what}: {p}: cannot be read ({exc.strerror})") from None
    if len(data) > limit:  # grew while read
        raise InputTooLargeError(
            f"{what}: {p}: larger than {format_bytes(limit)}; expected a {what} file"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{what}: {p}: expected UTF-8 text ({exc.reason})") from None


def complete_length(path) -> tuple[int, bool]:
    """Bytes of ``path`` up to its last line end, and whether a partial line follows.

    A record being written, or cut by SIGKILL or a full disk, may end in a
    line without its line end; a reader takes the first ``length`` bytes
    (`head_stream`) and says what it dropped (`partial_line_note`). Reads
    only the file's tail (64 KiB at a time).

    Returns
    -------
    length : int
        0 for an empty file or one without any line end.
    partial : bool
        True when bytes without a final line end follow ``length``.
    """
    p = Path(path)
    size = p.stat().st_size
    if size == 0:
        return 0, False
    with open(p, "rb") as f:
        f.seek(size - 1)
        if f.read(1) == b"\n":
            return size, False
        pos = size
        while pos > 0:
            step = min(65536, pos)
            pos -= step
            f.seek(pos)
            chunk = f.read(step)
            k = chunk.rfind(b"\n")
            if k >= 0:
                return pos + k + 1, True
    return 0, True


class _Head(io.RawIOBase):
    """The first ``limit`` bytes of a binary file, as a raw stream."""

    def __init__(self, f, limit: int):
        self._f, self._left = f, int(limit)

    def readable(self):
        return True

    def readinto(self, b):
        if self._left <= 0:
            return 0
        n = self._f.readinto(memoryview(b)[: min(len(b), self._left)])
        self._left -= n
        return n


def head_stream(f, limit: int) -> io.BufferedReader:
    """The first ``limit`` bytes of the open binary file ``f``, as a buffered stream.

    With ``limit`` from `complete_length`, a parser (pandas' C reader) sees
    only complete lines.
    """
    return io.BufferedReader(_Head(f, limit))


def partial_line_note(path, length: int) -> str:
    """What a reader says on dropping the partial last line of ``path`` after ``length`` bytes."""
    p = Path(path)
    cut = p.stat().st_size - int(length)
    return f"{p}: its last line was cut ({cut} bytes with no line end); dropped"


# -- planned memory ---------------------------------------------------------------------------

_UNITS = {"": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}


def memory_limit_bytes() -> int:
    """The planned-memory limit [bytes]: ``INTERREALITY_MAX_MEMORY`` or 4 GiB.

    The variable takes bytes or a number with a suffix k, M, G or T
    (powers of 1024), e.g. ``INTERREALITY_MAX_MEMORY=16G``.

    Raises
    ------
    ValueError
        The variable is set but not such a size.
    """
    text = os.environ.get(MEMORY_ENV, "").strip()
    if not text:
        return DEFAULT_MEMORY_LIMIT
    t = text.lower().removesuffix("b").removesuffix("i")
    unit = t[-1:] if t[-1:] in _UNITS and t[-1:] != "" else ""
    try:
        v = float(t[: len(t) - len(unit)]) * _UNITS[unit]
    except ValueError:
        v = -1.0
    if not (v > 0 and v < 2**63):
        raise ValueError(
            f"{MEMORY_ENV}: expected a size in bytes (or with k, M, G, T), found {text!r}"
        )
    return int(v)


def format_bytes(n: float) -> str:
    """A size for a message: 1.5 GiB, 12 MiB, 800 B."""
    n = float(n)
    for unit, k in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= k:
            return f"{n / k:.3g} {unit}"
    return f"{n:.0f} B"


def check_memory(flag: str, planned_bytes: float, what: str = "") -> None:
    """Refuse a request whose planned memory exceeds `memory_limit_bytes`.

    Parameters
    ----------
    flag : str
        The flag(s) whose value sets the size ("--abar", "--actuator-delay").
    planned_bytes : float
        What the request would allocate [bytes] (may be inf).
    what : str
        What is planned ("a grid of 1e8 rows"), for the message.

    Raises
    ------
    MemoryLimitError
    """
    limit = memory_limit_bytes()
    if not (planned_bytes <= limit):
        planned = "more than 1e6 TiB" if not planned_bytes < 2**60 else format_bytes(planned_bytes)
        raise MemoryLimitError(
            f"{flag}: {what or 'the request'} does not fit in memory: it plans {planned}, above "
            f"the limit of {format_bytes(limit)}; expected a smaller value (or raise the limit "
            f"with {MEMORY_ENV}=SIZE)"
        )
