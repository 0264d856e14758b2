"""Bring-up of a new or changed rig: `check_rig`, behind ``interreality check-rig``.

1. the handshake (protocol version, counts per revolution, clock scale);
2. the round-trip latency, from PING/PONG pairs (p50, p99), and from it the
   output delay in whole steps for the theory (`stability.sampled_boundaries`
   with ``delay_steps``);
3. the encoder zero with the pendulum hanging at rest: the median count over
   one second of samples at zero drive, refused if the encoder is not still;
4. a drive pulse of known size: the response theta_n is regressed on the
   response of the model to the same pulse with a_r = 1 (the loop step's own
   `stability.real_step` with the nominal beta, f_r and dt), giving the
   drive's sign and an estimate of a_r; a negative slope is a reversed
   actuator, a slope far from the rig file's a_r a wrong lever or scaling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stability import LoopParameters, initial_state, parameter_vector, real_step
from stability.step import STATE_TH

from .backends import BackendError
from .description import RigDescription
from .serial_backend import SerialBackend

__all__ = ["BringUpReport", "check_rig"]


@dataclass(frozen=True)
class BringUpReport:
    """What check-rig found.

    Attributes
    ----------
    handshake : dict
    latency_p50_s, latency_p99_s : float
        Host-device round trip [s].
    delay_steps : int
        round(latency_p50 * clock / dt): the output delay for the theory.
    zero_count : int
        Encoder count at rest.
    still_counts : int
        Peak-to-peak of the counts at rest.
    pulse_rad : float
        Drive pulse applied [rad].
    a_r_estimate : float
        Signed estimate of a_r (negative: the drive is reversed).
    a_r_rig : float
        The rig file's a_r.
    sign_ok : bool
    a_r_ok : bool
        |a_r_estimate| within 25 % of the rig file's.
    problems : list of str
    rig : RigDescription
        The rig with zero, sign and bring-up results written in.
    late_replies : int
        Replies the device counted late during the pulse and its response; a
        late one was applied a sample after it was meant, so the estimate does
        not stand for the rig (a problem says so).
    """

    handshake: dict
    latency_p50_s: float
    latency_p99_s: float
    delay_steps: int
    zero_count: int
    still_counts: int
    pulse_rad: float
    a_r_estimate: float
    a_r_rig: float
    sign_ok: bool
    a_r_ok: bool
    problems: list = field(default_factory=list)
    rig: RigDescription | None = None
    late_replies: int = 0

    def to_dict(self) -> dict:
        """The JSON object of ``check-rig --json`` (without the rig)."""
        d = dict(self.__dict__)
        d.pop("rig")
        d["ok"] = not self.problems
        return d


def _samples(be: SerialBackend, drives):
    th = []
    for dr in drives:
        th.append(be.read_angle())
        be.write_drive(dr)
    return np.array(th)


def check_rig(
    port: str,
    rig: RigDescription,
    params: LoopParameters,
    *,
    pulse_rad: float = 0.3,
    pings: int = 20,
    rest_s: float = 1.0,
    response_s: float = 3.0,
) -> BringUpReport:
    """Run the bring-up checks against a serial device.

    Parameters
    ----------
    port : str
        Device path.
    rig : RigDescription
        The rig file's description (a_r, sign, DAC scaling).
    params : LoopParameters
        Nominal beta, f_r and dt of the real pendulum.
    pulse_rad : float
        Drive pulse [rad] (clamped to the rig's drive limit).
    pings : int
        PING/PONG round trips for the latency.
    rest_s, response_s : float
        Device time at rest, and of the pulse response [s].

    Returns
    -------
    BringUpReport

    Raises
    ------
    rig.BackendError
        Device faults; the drive is left at zero.
    """
    dt = params.dt_s
    be = SerialBackend(port, rig.replace(zero_count=0))
    problems = []
    try:
        hs = be.connect()
        rt = np.array([be.ping(k) for k in range(pings)])
        p50, p99 = float(np.percentile(rt, 50)), float(np.percentile(rt, 99))
        delay = int(round(p50 * be.clock_scale / dt))
        be.open(initial_drive=0.0, dt_s=dt)
        n_rest = max(5, int(round(rest_s / dt)))
        counts = np.round(_samples(be, [0.0] * n_rest) / rig.resolution_rad).astype(int)
        zero = int(np.median(counts))
        still = int(np.ptp(counts))
        if still > 3:
            problems.append(
                f"the encoder was not still at rest ({still} counts peak to peak); "
                "let the pendulum hang at rest and run check-rig again"
            )
        be.rig = be.rig.replace(zero_count=zero)
        p = min(abs(pulse_rad), 0.9 * rig.drive_limit_rad)
        n_pre = 3
        n_pulse = max(1, int(round(0.1 / dt)))
        n_resp = max(10, int(round(response_s / dt)))
        drives = [0.0] * n_pre + [p] * n_pulse + [0.0] * n_resp
        late0 = be.late_replies
        theta = _samples(be, drives)
        late = be.late_replies - late0
    finally:
        be.close()
    # the model's response to the applied (DAC-quantised) pulse per unit a_r,
    # computed at a_r = 1e-3 (the linear regime) and scaled up
    applied = [
        (rig.code(d) - rig.dac_zero_code) * rig.drive_sign / rig.codes_per_rad for d in drives
    ]
    small = 1e-3
    unit = params.replace(a_r=small, a_v=0.0, delay_steps=0)
    pv = parameter_vector(unit)
    x = initial_state(0.0, 0)
    u = np.empty(len(applied))
    for k, dr in enumerate(applied):
        u[k] = x[STATE_TH] / small
        real_step(x, pv, dr)
    a_hat = float(theta @ u / (u @ u))
    sign_ok = a_hat > 0
    a_ok = abs(abs(a_hat) - rig.a_r) <= 0.25 * rig.a_r
    if not sign_ok:
        problems.append(
            f"the drive is reversed: the pendulum answered a pulse with the opposite "
            f"sign (a_r estimate {a_hat:.3g}); drive.sign is flipped in the rig file"
        )
    if late:
        problems.append(
            f"{late} replies reached the device late during the pulse (the host fell "
            "behind): the a_r estimate does not stand for the rig; run check-rig again"
        )
    if not a_ok:
        problems.append(
            f"a_r measured {abs(a_hat):.3g}, the rig file says {rig.a_r:.3g}: check "
            "the lever arm, the amplifier and the DAC scaling"
        )
    new = rig.replace(
        zero_count=zero,
        drive_sign=rig.drive_sign if sign_ok else -rig.drive_sign,
        bringup={
            "latency_p50_s": p50,
            "latency_p99_s": p99,
            "delay_steps": delay,
            "a_r_measured": abs(a_hat),
            "a_r_rig": rig.a_r,
            "sign_ok": sign_ok,
            "still_counts": still,
            "pulse_rad": p,
        },
    )
    if not math.isfinite(a_hat):
        raise BackendError("check-rig: no response to the drive pulse")
    return BringUpReport(
        hs, p50, p99, delay, zero, still, p, a_hat, rig.a_r, sign_ok, a_ok, problems, new, late
    )
