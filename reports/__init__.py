"""reports: the top floor of interreality.

Figures, comparison reports, and the one console script ``interreality``
(`reports.cli.main`), a thin module per subcommand in `reports.commands`
over the documented Python functions of stability/, ident/ and rig/. The
names below are imported on first use, so that the command line starts at
once (matplotlib, the rig and the theory load only for the jobs that need
them).
"""

import importlib

_WHERE = {
    "plot": "plotting",
    "make_report": "report",
    "ReportRequest": "report",
    "ReportResult": "report",
    "ReportGrids": "report",
    "FULL": "report",
    "QUICK": "report",
    "EmulatedRig": "emulated",
    "EmulatorProcess": "emulated",
    "run_emulated_experiment": "emulated",
    "emulated_tongue": "emulated",
    "load_input": "inputs",
    "ReportInput": "inputs",
    "InputError": "inputs",
    "COLORS": "figures",
    "plot_tongue": "figures",
    "plot_run": "figures",
    "plot_calibration": "figures",
    "plot_sweep": "figures",
    "plot_response": "figures",
    "plot_phase_diagram": "figures",
    "plot_time_series": "figures",
    "save_figure": "figures",
}

__all__ = list(_WHERE)


def __getattr__(name):
    if name in _WHERE:
        value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
