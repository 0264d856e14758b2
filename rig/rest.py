"""Waiting for a pendulum on a serial device to come to rest before a run."""

from __future__ import annotations

__all__ = ["wait_for_rest"]


def wait_for_rest(
    port: str,
    rig,
    dt_s: float,
    still_counts: int = 1,
    window_s: float = 1.0,
    timeout_s: float = 120.0,
) -> float:
    """Sample a serial device at zero drive until its encoder is still.

    Parameters
    ----------
    port : str
        Serial device.
    rig : RigDescription
    dt_s : float
        Sample period [s].
    still_counts : int
        Largest spread of the encoder over the window [counts].
    window_s : float
        How long the encoder must stay within ``still_counts`` [s, device time].
    timeout_s : float
        Give up after this much device time [s].

    Returns
    -------
    float
        Device time waited [s].

    Raises
    ------
    TimeoutError
        The pendulum did not come to rest within ``timeout_s``.
    """
    import gc

    from .serial_backend import SerialBackend

    be = SerialBackend(port, rig)
    gc_was = gc.isenabled()
    gc.disable()  # a collector pause would starve the device's watchdog
    try:
        be.open(dt_s=dt_s)
        n = max(3, int(round(window_s / dt_s)))
        counts = []
        k = 0
        while k * dt_s < timeout_s:
            counts.append(round(be.read_angle() / rig.resolution_rad))
            be.write_drive(0.0)
            k += 1
            if len(counts) >= n and max(counts[-n:]) - min(counts[-n:]) <= still_counts:
                return k * dt_s
        raise TimeoutError(f"the pendulum did not come to rest within {timeout_s:g} s")
    finally:
        be.close()
        if gc_was:
            gc.enable()
