"""The report's sections and captions speak of the values they describe (no fast report run)."""

from __future__ import annotations

import pytest

from reports.report_figures import FIGURES, phase_diagram_caption
from reports.sections import SECTIONS, critical_table, simulated_edges


def _content(dt_s: float, refine):
    return {
        "parameters": {"dt": dt_s},
        "simulation": {"sweep": {"refine": refine, "boundaries": []}},
        "table": [],
    }


@pytest.mark.parametrize(
    ("dt_s", "refine", "said_dt", "said_edges"),
    [
        # the paper's loop period and the refinement tolerance of rig.refine_edges' default
        (0.035, {"tolerance": 0.002, "lengthened_runs": 0}, "dt = 35 ms", "bisected to 0.002"),
        # another period and tolerance: the caption follows them
        (0.01, {"tolerance": 0.0005, "lengthened_runs": 3}, "dt = 10 ms", "bisected to 0.0005"),
        # an unrefined sweep: its edges are the grid's midpoints
        (0.02, None, "dt = 20 ms", "midpoints between the grid points"),
    ],
)
def test_captions_and_the_table_text_state_the_reports_values(dt_s, refine, said_dt, said_edges):
    c = _content(dt_s, refine)
    cap = phase_diagram_caption(c)
    assert said_dt in cap and said_edges in cap
    assert simulated_edges(c) in cap
    if dt_s != 0.035:
        assert "35 ms" not in cap
    text = critical_table(c)["blocks"][0][1]
    assert said_edges in text
    assert ("lengthened" in text) is (refine is not None)


def test_sections_and_figures_are_registered_once_each():
    # a new section or figure is one function in one list: names are unique
    assert len({f.__name__ for f in SECTIONS}) == len(SECTIONS)
    assert len({name for name, _ in FIGURES}) == len(FIGURES)
