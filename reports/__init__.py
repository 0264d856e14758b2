"""reports: the top floor of interreality.

Figures, comparison reports, and the one console script ``interreality``
(`reports.cli.main`), a thin module per subcommand in `reports.commands`
over the documented Python functions of stability/, ident/ and rig/.
"""

from .emulated import EmulatedRig, EmulatorProcess, emulated_tongue, run_emulated_experiment
from .figures import (
    COLORS,
    plot_calibration,
    plot_phase_diagram,
    plot_response,
    plot_run,
    plot_sweep,
    plot_time_series,
    plot_tongue,
    save_figure,
)
from .inputs import InputError, ReportInput, load_input
from .plotting import plot
from .report import FULL, QUICK, ReportGrids, ReportRequest, ReportResult, make_report

__all__ = [
    "plot",
    "make_report",
    "ReportRequest",
    "ReportResult",
    "ReportGrids",
    "FULL",
    "QUICK",
    "EmulatedRig",
    "EmulatorProcess",
    "run_emulated_experiment",
    "emulated_tongue",
    "load_input",
    "ReportInput",
    "InputError",
    "COLORS",
    "plot_tongue",
    "plot_run",
    "plot_calibration",
    "plot_sweep",
    "plot_response",
    "plot_phase_diagram",
    "plot_time_series",
    "save_figure",
]
