"""The backends by their command-line names: ``sim`` and ``serial:PORT``.

Apart from `rig.backends` (the base class and the simulated pendulum) so
that the serial backend, which builds on the base class, and the function
that chooses between the two do not import each other.
"""

from __future__ import annotations

from stability import LoopParameters

from .backends import Backend, SimBackend, SimOptions, parse_backend

__all__ = ["make_backend"]


def make_backend(
    spec: str, params: LoopParameters, options: SimOptions | None = None, rig=None
) -> Backend:
    """Build a backend from its name on the command line: ``sim`` or ``serial:PORT``.

    Parameters
    ----------
    spec : str
    params : LoopParameters
        For the sim backend.
    options : SimOptions, optional
        For the sim backend.
    rig : rig.RigDescription, optional
        For the serial backend (default: the example rig).

    Raises
    ------
    ValueError
        See `rig.backends.parse_backend`.
    """
    name, port = parse_backend(spec)
    if name == "serial":
        from .serial_backend import SerialBackend  # pyserial only when asked for

        return SerialBackend(port, rig)
    return SimBackend(params, options or SimOptions())
