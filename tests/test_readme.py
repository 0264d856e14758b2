"""The README's front page: its tour is made of commands that parse, its links exist."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

from reports.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_the_tour_is_ten_commands_that_parse():
    tour = README.split("## A ten-line tour", 1)[1].split("\n## ", 1)[0]
    cmds = [ln.split("#", 1)[0].strip() for ln in tour.splitlines() if ln.startswith("    ")]
    assert len(cmds) == 10
    p = build_parser()
    for c in cmds:
        argv = shlex.split(c)
        assert argv[0] == "interreality", c
        p.parse_args(argv[1:])  # a usage error raises


def test_every_linked_page_exists():
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target
