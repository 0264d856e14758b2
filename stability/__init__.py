"""stability: the ground floor of interreality.

Physical parameters (`params`), the equations of motion (paper eqs. 1, 3, 4
in `step` and `equations`, their linearisation 5, 6 in `symbolic`), the loop
step of the rig (`step`), and the theory of the Arnold tongue: symbolic
(`symbolic`), the continuous closed form (`tongue`), the sampled-data
boundary of the actual loop (`sampled`), the uncertainty band
(`uncertainty`), the criticality of its edges (`criticality`) and the
whole job (`analysis`). Imports nothing of the other packages of the
project. Every public name of the modules is listed here.
"""

from . import (
    analysis,
    calibration,
    criticality,
    equations,
    metadata,
    outputs,
    params,
    sampled,
    step,
    symbolic,
    tongue,
    uncertainty,
)
from .analysis import *  # noqa: F403
from .calibration import *  # noqa: F403
from .criticality import *  # noqa: F403
from .equations import *  # noqa: F403
from .metadata import *  # noqa: F403
from .outputs import *  # noqa: F403
from .params import *  # noqa: F403
from .sampled import *  # noqa: F403
from .step import *  # noqa: F403
from .symbolic import *  # noqa: F403
from .tongue import *  # noqa: F403
from .uncertainty import *  # noqa: F403

__version__ = software_version()  # noqa: F405

__all__ = [
    *params.__all__,
    *step.__all__,
    *equations.__all__,
    *symbolic.__all__,
    *tongue.__all__,
    *sampled.__all__,
    *uncertainty.__all__,
    *analysis.__all__,
    *criticality.__all__,
    *calibration.__all__,
    *metadata.__all__,
    *outputs.__all__,
    "__version__",
]
