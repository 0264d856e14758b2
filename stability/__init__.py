"""stability: the ground floor of interreality.

Physical parameters (`params`), the equations of motion (paper eqs. 1, 3, 4
in `step` and `equations`, their linearisation 5, 6 in `symbolic`), the loop
step of the rig (`step`), and the theory of the Arnold tongue: symbolic
(`symbolic`), the continuous closed form (`tongue`), the sampled-data
boundary of the actual loop (`sampled`), the uncertainty band
(`uncertainty`), the criticality of its edges (`criticality`) and the
whole job (`analysis`). Imports nothing of the other packages of the
project. Every public name of the modules is a name of the package; each
module is imported on first use of one of its names (`stability.lazy`), so
that importing the package costs nothing.
"""

from ._blas_probe import install as _install_blas_probe
from .lazy import lazy_package
from .metadata import software_version

_install_blas_probe()  # numba's BLAS probe without importing scipy.linalg (stability._blas_probe)

__version__ = software_version()

#: submodules, cheapest first (the order in which a public name is looked up)
_MODULES = (
    "params",
    "paper",
    "damping_model",
    "model",
    "damping",
    "metadata",
    "limits",
    "outputs",
    "replacing",
    "calibration",
    "states",
    "records",
    "step",
    "tongue",
    "sampled",
    "sampled_many",
    "decay_bound",
    "uncertainty",
    "criticality",
    "sampled_hopf",
    "onset",
    "orbits",
    "analysis",
    "display",
    "equations",
    "symbolic",
)

__getattr__, __dir__ = lazy_package(__name__, _MODULES, globals())
