"""The documentation cannot rot: the API reference builds without a warning, the
tutorial notebook runs, and it is the one examples/make_tutorial.py writes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_api_reference_builds_without_warnings(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-W",
            "--keep-going",
            "-q",
            "-b",
            "html",
            str(ROOT / "docs" / "api"),
            str(tmp_path / "html"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    page = (tmp_path / "html" / "rig.html").read_text()
    # generated from the docstrings: the follower and its methods are there
    assert "RecordFollower" in page and "poll" in page and "writing_path" in page
    assert "compute_tongue" in (tmp_path / "html" / "stability.html").read_text()


def test_tutorial_notebook_runs(tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import make_tutorial
    finally:
        sys.path.pop(0)
    nb_path = ROOT / "examples" / "tutorial.ipynb"
    nb = nbformat.read(nb_path, as_version=4)
    # the committed notebook is the one its script writes (cells edited in one place)
    assert [c.source for c in nb.cells] == [c.source for c in make_tutorial.build().cells]
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs)
    assert "Arnold tongue" in text and "state: mixed" in text and "mixed for wbar" in text
    assert "beta = " in text and "Hz" in text
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 4  # the figures
    assert list(tmp_path.iterdir()) == []  # nothing written in the current folder
