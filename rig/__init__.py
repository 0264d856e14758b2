"""rig: coupled runs on simulated (and, through the same interface, real) pendula.

Builds on stability/: the parameters, the damping model and the loop step,
which the rig runs and never copies. `run_loop` drives
`stability.virtual_step` against a `Backend`; `SimBackend` replaces the real
pendulum by eq. (3) through `stability.real_step`. Records are append-only
CSV with a JSON sidecar (`rig.record`), followed while they grow by
`RecordFollower` (`rig.follow`); the final state is classified on the
stream (`rig.classify`).
"""

from . import (
    backends,
    batch,
    bringup,
    classify,
    description,
    emulator,
    follow,
    grid,
    loop,
    protocol,
    record,
    run,
    serial_backend,
)
from .backends import *  # noqa: F403
from .batch import *  # noqa: F403
from .bringup import *  # noqa: F403
from .classify import *  # noqa: F403
from .description import *  # noqa: F403
from .emulator import *  # noqa: F403
from .follow import *  # noqa: F403
from .grid import *  # noqa: F403
from .loop import *  # noqa: F403
from .protocol import *  # noqa: F403
from .record import *  # noqa: F403
from .run import *  # noqa: F403
from .serial_backend import *  # noqa: F403

__all__ = [
    *backends.__all__,
    *batch.__all__,
    *bringup.__all__,
    *classify.__all__,
    *description.__all__,
    *emulator.__all__,
    *follow.__all__,
    *grid.__all__,
    *loop.__all__,
    *protocol.__all__,
    *record.__all__,
    *run.__all__,
    *serial_backend.__all__,
]
