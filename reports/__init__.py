"""reports: the top floor of interreality.

Figures, comparison reports, and the one console script ``interreality``
(`reports.cli.main`), a thin module per subcommand in `reports.commands`
over the documented Python functions of stability/, ident/ and rig/.
"""

from .figures import plot_run, plot_tongue, save_figure

__all__ = ["plot_tongue", "plot_run", "save_figure"]
