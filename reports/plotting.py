"""One entry point for figures: `plot` draws any result object of the toolkit.

The lower floors (stability, ident, rig) never import matplotlib; their
result objects are drawn here, on the top floor, by the figure functions of
`reports.figures`::

    import reports, stability
    tongue = stability.compute_tongue(stability.TongueRequest())
    fig = reports.plot(tongue)              # a new figure
    reports.plot(tongue, ax=my_axes)        # or into axes of your own
"""

from __future__ import annotations

__all__ = ["plot"]


def plot(result, ax=None, **options):
    """Draw a result: a tongue, a run, a record, a sweep, a response curve or a calibration.

    Parameters
    ----------
    result : object
        `stability.TongueResult` (the tongue's edges against abar, Fig. 3),
        `rig.RunOutcome` or `rig.RecordData` (theta and phi against time,
        Fig. 2), `rig.SweepResult` or a sweep's `xarray.Dataset` (the state
        map), `rig.ResponseCurve` (X against wbar, Fig. 4),
        `ident.CalibrationResult` (the decays and their fit) or
        `reports.ReportResult` (opens nothing; its figures are files: the
        first one's path is returned).
    ax : matplotlib.axes.Axes, optional
        Draw into these axes; by default a new figure.
    **options
        Passed to the figure function (e.g. ``continuous=`` for a sweep).

    Returns
    -------
    matplotlib.figure.Figure or pathlib.Path
        The figure drawn on (a report: its first figure file).

    Raises
    ------
    TypeError
        An object that is none of these.
    """
    from . import figures

    kind = type(result).__name__
    if kind == "TongueResult":
        return figures.plot_tongue(result, ax=ax, **options)
    if kind == "RunOutcome":
        return figures.plot_run(result.samples(), ax=ax, **options)
    if kind == "RecordData":
        return figures.plot_run(result, ax=ax, **options)
    if kind == "SweepResult":
        return figures.plot_sweep(result.dataset, ax=ax, **options)
    if kind == "Dataset" and "state" in getattr(result, "data_vars", {}):
        return figures.plot_sweep(result, ax=ax, **options)
    if kind == "ResponseCurve":
        return figures.plot_response(result, ax=ax, **options)
    if kind == "CalibrationResult":
        return figures.plot_calibration(result, ax=ax, **options)
    if kind == "ReportResult":
        return result.figures[0] if result.figures else result.html
    raise TypeError(
        "result: expected a TongueResult, RunOutcome, RecordData, SweepResult, sweep "
        f"Dataset, ResponseCurve, CalibrationResult or ReportResult, found {kind}"
    )
