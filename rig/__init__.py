"""rig: coupled runs on simulated (and, through the same interface, real) pendula.

Builds on stability/: the parameters, the damping model and the loop step,
which the rig runs and never copies. `run_loop` drives
`stability.virtual_step` against a `Backend`; `SimBackend` replaces the real
pendulum by eq. (3) through `stability.real_step`. Records are append-only
CSV with a JSON sidecar (`rig.record`), followed while they grow by
`RecordFollower` (`rig.follow`); the final state is classified on the
stream (`rig.classify`). Every public name of the modules is a name of the
package, its module imported on first use (`stability.lazy`).
"""

from stability.lazy import lazy_package

#: submodules, cheapest first (the order in which a public name is looked up)
_MODULES = (
    "parent",
    "locking",
    "protocol",
    "description",
    "record",
    "follow",
    "classify",
    "backends",
    "registry",
    "pacing",
    "loop",
    "run",
    "batch",
    "store",
    "edges",
    "grid",
    "response",
    "response_file",
    "rest",
    "campaigns",
    "trace",
    "settle",
    "friction",
    "adaptive",
    "serial_backend",
    "emulator",
    "bringup",
)

__getattr__, __dir__ = lazy_package(__name__, _MODULES, globals())
