"""The rig description file (TOML): encoder, DAC, actuator, lever, pendulum.

From the geometry the coupling of the real pendulum follows (the paper:
a = m l x_drive / I). A drive of 1 rad (the virtual angle the loop sends)
becomes the DAC code

    code = dac.zero_code + drive.sign * round(drive * drive.volts_per_rad * codes_per_volt)

with codes_per_volt = dac.max_code / dac.volts_span (a unipolar DAC behind a
bipolar amplifier: zero drive is mid-scale, not code 0), moves the actuator
by metres_per_volt * volts and, through the lever, the pendulum's pivot by

    x_per_drive = drive.volts_per_rad * actuator.metres_per_volt
                  * lever.pendulum_arm_m / lever.actuator_arm_m      [m per rad]

so that

    a_r = pendulum.mass_kg * pendulum.com_m * x_per_drive / pendulum.inertia_kg_m2 .

The drive limit is the smaller of the DAC's range and the actuator's travel,
expressed in rad of drive.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import tomli_w

from stability.limits import read_input_text
from stability.outputs import atomic_write_text

__all__ = ["RigDescription", "read_rig", "write_rig", "rig_template", "EXAMPLE_RIG"]


@dataclass(frozen=True)
class RigDescription:
    """A rig, as its TOML file describes it (SI units throughout).

    Attributes
    ----------
    counts_per_rev : int
        Encoder counts per revolution.
    zero_count : int
        Encoder count with the pendulum hanging at rest.
    dac_zero_code, dac_max_code, dac_min_code : int
        Zero-drive code, largest and smallest allowed codes.
    dac_volts_span : float
        Output span from code 0 to dac_max_code [V].
    volts_per_rad : float
        Amplifier volts per rad of drive [V/rad].
    drive_sign : int
        +1 or -1: the sign that makes the lever drive the pendulum as eq. (3)
        assumes (set by check-rig).
    metres_per_volt : float
        Actuator displacement per volt [m/V].
    travel_m : float
        Largest actuator displacement either way [m].
    actuator_arm_m, pendulum_arm_m : float
        Lever: pivot to actuator, pivot to pendulum [m].
    mass_kg, com_m, inertia_kg_m2 : float
        Pendulum mass, pivot to centre of mass [m], moment of inertia about
        the pivot [kg m^2].
    bringup : dict
        What check-rig measured (latency, delay steps, a_r, sign, time).
    """

    counts_per_rev: int = 4096
    zero_count: int = 0
    dac_zero_code: int = 2048
    dac_max_code: int = 4095
    dac_min_code: int = 0
    dac_volts_span: float = 10.0
    volts_per_rad: float = 4.0
    drive_sign: int = 1
    metres_per_volt: float = 0.0006
    travel_m: float = 0.003
    actuator_arm_m: float = 0.02
    pendulum_arm_m: float = 0.15
    mass_kg: float = 0.0004
    com_m: float = 0.07685
    inertia_kg_m2: float = 0.0004 * 0.1537**2 / 3
    bringup: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in (
            "dac_volts_span",
            "volts_per_rad",
            "metres_per_volt",
            "travel_m",
            "actuator_arm_m",
            "pendulum_arm_m",
            "mass_kg",
            "com_m",
            "inertia_kg_m2",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"rig: {name}: expected a number > 0, found {v!r}")
        if self.drive_sign not in (1, -1):
            raise ValueError(f"rig: drive_sign: expected 1 or -1, found {self.drive_sign!r}")
        if not (0 <= self.dac_min_code < self.dac_zero_code < self.dac_max_code):
            raise ValueError(
                "rig: expected dac_min_code < dac_zero_code < dac_max_code, found "
                f"{self.dac_min_code}, {self.dac_zero_code}, {self.dac_max_code}"
            )
        if int(self.counts_per_rev) != self.counts_per_rev or self.counts_per_rev < 4:
            raise ValueError(
                f"rig: counts_per_rev: expected a whole number >= 4, found {self.counts_per_rev!r}"
            )

    @property
    def codes_per_rad(self) -> float:
        """DAC codes per rad of drive."""
        return self.volts_per_rad * self.dac_max_code / self.dac_volts_span

    @property
    def x_per_drive_m(self) -> float:
        """Pivot displacement per rad of drive [m/rad]."""
        return self.volts_per_rad * self.metres_per_volt * self.pendulum_arm_m / self.actuator_arm_m

    @property
    def a_r(self) -> float:
        """a_r = m l_c x_per_drive / I (dimensionless, the paper's a)."""
        return self.mass_kg * self.com_m * self.x_per_drive_m / self.inertia_kg_m2

    @property
    def drive_limit_rad(self) -> float:
        """Largest |drive| [rad]: the DAC's range and the actuator's travel."""
        dac = (
            min(self.dac_max_code - self.dac_zero_code, self.dac_zero_code - self.dac_min_code)
            / self.codes_per_rad
        )
        travel = self.travel_m / (self.metres_per_volt * self.volts_per_rad)
        return min(dac, travel)

    @property
    def resolution_rad(self) -> float:
        """One encoder count [rad]."""
        return 2 * math.pi / self.counts_per_rev

    @property
    def a_r_measured(self) -> float | None:
        """a_r measured by check-rig from a drive pulse (``[bringup] a_r_measured``), or None."""
        v = self.bringup.get("a_r_measured")
        return float(v) if isinstance(v, (int, float)) and math.isfinite(v) and v > 0 else None

    def coupling_a_r(self, prefer: str = "measured") -> tuple[float, str]:
        """The a_r a run uses, and which one it is.

        Parameters
        ----------
        prefer : {"measured", "geometric"}
            The measured a_r (check-rig's, when the file has one) or the
            geometric one (`a_r`, from the lever and the pendulum).

        Returns
        -------
        (float, str)
            a_r [dimensionless] and "measured" or "geometric".
        """
        if prefer not in ("measured", "geometric"):
            raise ValueError(f"rig-ar: expected measured or geometric, found {prefer!r}")
        m = self.a_r_measured
        if prefer == "measured" and m is not None:
            return m, "measured"
        return self.a_r, "geometric"

    def code(self, drive: float) -> int:
        """DAC code for a drive [rad], clamped to the allowed codes."""
        c = self.dac_zero_code + self.drive_sign * int(round(drive * self.codes_per_rad))
        return max(self.dac_min_code, min(self.dac_max_code, c))

    def angle(self, count: int) -> float:
        """Encoder count to theta [rad]."""
        return (count - self.zero_count) * self.resolution_rad

    def replace(self, **kw) -> RigDescription:
        """A copy with some fields changed."""
        d = asdict(self)
        d.update(kw)
        return RigDescription(**d)


_SECTIONS = {
    "encoder": {"counts_per_rev": "counts_per_rev", "zero_count": "zero_count"},
    "dac": {
        "zero_code": "dac_zero_code",
        "max_code": "dac_max_code",
        "min_code": "dac_min_code",
        "volts_span": "dac_volts_span",
    },
    "drive": {"volts_per_rad": "volts_per_rad", "sign": "drive_sign"},
    "actuator": {"metres_per_volt": "metres_per_volt", "travel_m": "travel_m"},
    "lever": {"actuator_arm_m": "actuator_arm_m", "pendulum_arm_m": "pendulum_arm_m"},
    "pendulum": {"mass_kg": "mass_kg", "com_m": "com_m", "inertia_kg_m2": "inertia_kg_m2"},
}


_INT_FIELDS = (
    "counts_per_rev",
    "zero_count",
    "dac_zero_code",
    "dac_max_code",
    "dac_min_code",
    "drive_sign",
)


def _check_value(p, sec: str, key: str, attr: str, v):
    """A value of the rig file of the right type, or ValueError naming the file and the field."""
    where = f"rig: {p}: {sec}.{key}"
    if attr in _INT_FIELDS:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{where}: expected a whole number, found {v!r}")
        if abs(v) > 2**31:
            raise ValueError(f"{where}: expected a whole number below 2**31, found {v!r}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: expected a number, found {v!r}")
    if not math.isfinite(v):
        raise ValueError(f"{where}: expected a finite number, found {v!r}")
    return float(v)


_FIELD_KEYS = {
    attr: f"{sec}.{key}" for sec, keys in _SECTIONS.items() for key, attr in keys.items()
}


def read_rig(path) -> RigDescription:
    """Read a rig file; missing keys take the defaults of `RigDescription`.

    The file is refused above `stability.MAX_INPUT_BYTES` or when it is not
    a regular file, and every value is checked for its type (a whole number
    or a finite number), its section for being a table, and the pendulum's
    inertia for being possible (parallel-axis theorem: I >= m l_c^2).

    Raises
    ------
    ValueError
        Not TOML, unknown sections or keys, or bad values (naming the file and the field).
    """
    p = Path(path)
    text = read_input_text(p, "rig")
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"rig: {p}: expected a TOML rig description ({exc})") from exc
    kw = {}
    for sec, body in d.items():
        if sec in _SECTIONS or sec in ("bringup", "derived"):
            if not isinstance(body, dict):
                raise ValueError(f"rig: {p}: [{sec}]: expected a table, found {body!r}")
        if sec == "bringup":
            kw["bringup"] = dict(body)
            continue
        if sec == "derived":  # written for the reader's information, recomputed
            continue
        if sec not in _SECTIONS:
            raise ValueError(
                f"rig: {p}: unknown section [{sec}] (expected "
                f"{', '.join(list(_SECTIONS) + ['bringup'])})"
            )
        for k, v in body.items():
            if k not in _SECTIONS[sec]:
                raise ValueError(
                    f"rig: {p}: unknown key {sec}.{k} (expected {', '.join(_SECTIONS[sec])})"
                )
            kw[_SECTIONS[sec][k]] = _check_value(p, sec, k, _SECTIONS[sec][k], v)
    try:
        rig = RigDescription(**kw)
    except (TypeError, ValueError) as exc:
        msg = str(exc).removeprefix("rig: ")
        for attr, key in _FIELD_KEYS.items():  # the file's names for the fields
            if msg.startswith(attr + ":"):
                msg = key + msg[len(attr) :]
        raise ValueError(f"rig: {p}: {msg}") from exc
    least = rig.mass_kg * rig.com_m**2
    if rig.inertia_kg_m2 < least * (1 - 1e-9):
        raise ValueError(
            f"rig: {p}: pendulum.inertia_kg_m2: expected at least mass_kg * com_m^2 = "
            f"{least:.4g} kg m^2 (parallel-axis theorem), found {rig.inertia_kg_m2!r}"
        )
    return rig


def write_rig(rig: RigDescription, path) -> Path:
    """Write a rig file (with the derived a_r and drive limit as comments' values)."""
    d = asdict(rig)
    out = {sec: {k: d[attr] for k, attr in keys.items()} for sec, keys in _SECTIONS.items()}
    out["derived"] = {
        "a_r": rig.a_r,
        "drive_limit_rad": rig.drive_limit_rad,
        "x_per_drive_m": rig.x_per_drive_m,
    }
    if rig.bringup:
        out["bringup"] = rig.bringup
    p = Path(path)
    text = tomli_w.dumps(out)
    atomic_write_text(
        p, "# interreality rig description (SI units); [derived] is recomputed on read\n" + text
    )
    return p


EXAMPLE_RIG = RigDescription()


#: How to measure each field of the rig file: (section, key, unit, how).
_HOW = {
    ("encoder", "counts_per_rev"): (
        "counts per revolution",
        "the encoder's data sheet (4 x lines for a quadrature encoder)",
    ),
    ("encoder", "zero_count"): (
        "counts",
        "the count with the pendulum hanging still; check-rig measures and writes it",
    ),
    ("dac", "zero_code"): ("DAC code", "the code that gives 0 V at the amplifier's output"),
    ("dac", "max_code"): ("DAC code", "largest code allowed (2^bits - 1 for the full range)"),
    ("dac", "min_code"): ("DAC code", "smallest code allowed"),
    ("dac", "volts_span"): ("V", "output voltage from code 0 to max_code, with a voltmeter"),
    ("drive", "volts_per_rad"): (
        "V per rad of drive",
        "the amplifier's volts per rad of the drive the loop sends (a design choice)",
    ),
    ("drive", "sign"): (
        "+1 or -1",
        "the sign that moves the pendulum as eq. (3) assumes; check-rig sets it",
    ),
    ("actuator", "metres_per_volt"): (
        "m/V",
        "actuator displacement per volt: apply a known voltage, measure the travel",
    ),
    ("actuator", "travel_m"): ("m", "largest displacement either way, from the data sheet"),
    ("lever", "actuator_arm_m"): ("m", "lever pivot to the actuator's point of contact, ruler"),
    ("lever", "pendulum_arm_m"): ("m", "lever pivot to the pendulum's pivot, ruler"),
    ("pendulum", "mass_kg"): ("kg", "weigh the pendulum"),
    ("pendulum", "com_m"): (
        "m",
        "pivot to the centre of mass: balance the pendulum on an edge",
    ),
    ("pendulum", "inertia_kg_m2"): (
        "kg m^2",
        "about the pivot; from the small-swing period T: I = m g com T^2 / (4 pi^2), "
        "at least m com^2",
    ),
}


def rig_template() -> str:
    """A commented rig file: every field with its unit, how to measure it, and its default.

    ``interreality check-rig --init FILE`` writes it; `read_rig` reads it
    unchanged as `RigDescription` () (the built-in rig), so that it can be
    edited field by field.

    Returns
    -------
    str
        TOML text.
    """
    d = asdict(RigDescription())
    lines = [
        "# interreality rig description (SI units). Edit each value for your rig, then run",
        "#   interreality check-rig --backend serial:PORT --rig THIS_FILE",
        "# which measures the encoder zero, the drive sign, the latency and a_r and writes them",
        "# here. The coupling follows from the geometry (the paper: a = m l x_drive / I):",
        "#   a_r = mass_kg * com_m * x_per_drive / inertia_kg_m2,",
        "#   x_per_drive = volts_per_rad * metres_per_volt * pendulum_arm_m / actuator_arm_m.",
        "# run, record-decay and sweep use the a_r check-rig measured once there is one",
        "# (--rig-ar geometric: the one from the geometry).",
    ]
    for sec, keys in _SECTIONS.items():
        lines += ["", f"[{sec}]"]
        for key, attr in keys.items():
            unit, how = _HOW[(sec, key)]
            lines.append(f"# [{unit}] {how}")
            lines.append(f"{key} = {tomli_w.dumps({'v': d[attr]}).split('=', 1)[1].strip()}")
    return "\n".join(lines) + "\n"
