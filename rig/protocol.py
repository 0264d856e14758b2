"""The serial wire protocol, specified once in ``protocol.json``.

The host backend (`rig.serial_backend`), the emulator (`rig.emulator`) and
the firmware's generated header (``firmware/protocol.h``, checked by a test)
all follow that one file. Lines are ASCII, fields separated by single spaces,
ending in a newline.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

__all__ = ["spec", "ProtocolError", "Message", "parse", "format_line", "firmware_header"]


class ProtocolError(ValueError):
    """A malformed, unknown or out-of-range line."""


@lru_cache(maxsize=1)
def spec() -> dict:
    """The protocol specification (the parsed protocol.json)."""
    return json.loads(resources.files("rig").joinpath("protocol.json").read_text())


@dataclass(frozen=True)
class Message:
    """One parsed line: its command and integer fields by name."""

    command: str
    fields: dict


def parse(line: str | bytes, direction: str) -> Message:
    """Parse a line sent ``direction`` ("device_to_host" or "host_to_device").

    Raises
    ------
    ProtocolError
        Unknown command, wrong number of fields, non-integer field, too long.
    """
    if isinstance(line, bytes):
        try:
            line = line.decode("ascii")
        except UnicodeDecodeError:
            raise ProtocolError(f"non-ASCII line {line[:40]!r}") from None
    s = spec()
    if len(line) > s["max_line"] + 1:
        raise ProtocolError(f"line too long ({len(line)} characters, at most {s['max_line']})")
    parts = line.strip().split(" ")
    cmds = s[direction]
    if not parts or parts[0] not in cmds:
        raise ProtocolError(
            f"unknown message {line.strip()[:40]!r} (expected one of {', '.join(cmds)})"
        )
    names = cmds[parts[0]]["fields"]
    if len(parts) - 1 != len(names):
        raise ProtocolError(
            f"{parts[0]}: expected {len(names)} fields ({' '.join(names)}), found {len(parts) - 1}"
        )
    try:
        vals = [int(p) for p in parts[1:]]
    except ValueError:
        raise ProtocolError(
            f"{parts[0]}: expected integer fields, found {line.strip()[:40]!r}"
        ) from None
    return Message(parts[0], dict(zip(names, vals, strict=True)))


def format_line(command: str, *values: int, direction: str = "host_to_device") -> bytes:
    """One line, checked against the specification."""
    names = spec()[direction][command]["fields"]
    if len(values) != len(names):
        raise ProtocolError(f"{command}: expected {len(names)} fields, found {len(values)}")
    return (" ".join([command, *(str(int(v)) for v in values)]) + "\n").encode("ascii")


def firmware_header() -> str:
    """The C header the firmware includes, generated from the specification."""
    s = spec()
    lines = [
        "/* Generated from rig/protocol.json by rig.protocol.firmware_header(); do not edit. */",
        "#ifndef INTERREALITY_PROTOCOL_H",
        "#define INTERREALITY_PROTOCOL_H",
        f"#define IRR_PROTOCOL_VERSION {s['version']}",
        f"#define IRR_BAUD {s['baud']}UL",
        f"#define IRR_MAX_LINE {s['max_line']}",
        f"#define IRR_WATCHDOG_SAMPLES {s['watchdog_samples']}",
        f"#define IRR_DT_US_MIN {s['dt_us_range'][0]}UL",
        f"#define IRR_DT_US_MAX {s['dt_us_range'][1]}UL",
    ]
    for code, text in s["errors"].items():
        lines.append(f"#define IRR_E_{text.upper().replace(' ', '_')} {code}")
    lines.append("#endif")
    return "\n".join(lines) + "\n"
