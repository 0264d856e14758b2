"""ident: calibration of a real pendulum, beta and f_r from free decays.

Builds on stability/ (the equations, the damping model and the integrator).
`calibrate` reads recordings (`ident.io`, `ident.read_text`, into the
`ident.recording` types), splits them into free-decay
events and prepares each (`ident.prepare`), fits the filterpy unscented Kalman filter with the
parameters in the state (`ident.ukf`), selects the damping model and reports
the classical cross-checks (`ident.methods`) for each decay
(`ident.fit`), with the systematic terms and the combination of decays of
`ident.uncertainty`. `OnlineEstimator` follows a
decay sample by sample. `fit_tongue` identifies f_r, beta and the
latency from where coupled runs lock (`ident.tongue_fit`, with the data
and result of `ident.tongue_data`, the likelihood of `ident.tongue_model` and what a growth
run's envelope measures, `ident.tongue_envelope`); `TongueDesign`
chooses the next run of an adaptive campaign (`ident.tongue_design`);
`fit_response` identifies f_r and beta from a response curve
(`ident.response_fit`). ident/ does not import rig/.
"""

from . import calibrate as _calibrate
from . import (
    checks,
    fit,
    io,
    methods,
    prepare,
    recording,
    residuals,
    response_data,
    response_fit,
    tongue_data,
    tongue_design,
    tongue_fit,
    tongue_model,
    tongue_points,
    tongue_summary,
    ukf,
    uncertainty,
)
from .calibrate import *  # noqa: F403
from .checks import *  # noqa: F403
from .fit import *  # noqa: F403
from .io import *  # noqa: F403
from .methods import *  # noqa: F403
from .prepare import *  # noqa: F403
from .recording import *  # noqa: F403
from .residuals import *  # noqa: F403
from .response_data import *  # noqa: F403
from .response_fit import *  # noqa: F403
from .tongue_data import *  # noqa: F403
from .tongue_design import *  # noqa: F403
from .tongue_fit import *  # noqa: F403
from .tongue_model import *  # noqa: F403
from .tongue_points import *  # noqa: F403
from .tongue_summary import *  # noqa: F403
from .ukf import *  # noqa: F403
from .uncertainty import *  # noqa: F403

__all__ = [
    *_calibrate.__all__,
    *checks.__all__,
    *fit.__all__,
    *io.__all__,
    *methods.__all__,
    *prepare.__all__,
    *recording.__all__,
    *tongue_data.__all__,
    *tongue_design.__all__,
    *residuals.__all__,
    *response_data.__all__,
    *response_fit.__all__,
    *tongue_fit.__all__,
    *tongue_model.__all__,
    *tongue_points.__all__,
    *tongue_summary.__all__,
    *ukf.__all__,
    *uncertainty.__all__,
]
