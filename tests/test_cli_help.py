"""The help of every subcommand: each option's help, default, unit and examples.

Independent truth is the parser itself: the test walks every subcommand's
actions as argparse holds them, renders each help line with the project's
formatter, and parses every example of every epilog with the same parser.
"""

from __future__ import annotations

import argparse
import re
import shlex

import pytest

from reports.cli import COMMANDS, HelpFormatter, build_parser


def _subparsers():
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return p, sub.choices


def _options(sp):
    return [a for a in sp._actions if not isinstance(a, argparse._HelpAction)]


def _rendered(sp, action) -> str:
    f = HelpFormatter(sp.prog)
    return f._expand_help(action)


def test_every_subcommand_is_walked():
    _, subs = _subparsers()
    assert set(subs) == set(COMMANDS) and len(subs) >= 9


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_option_has_help_and_a_shown_default(name):
    _, subs = _subparsers()
    sp = subs[name]
    valued = 0
    for a in _options(sp):
        assert a.help and len(a.help) > 8, f"{name} {a.option_strings or a.dest}: no help"
        text = _rendered(sp, a)
        if a.nargs == 0:  # a flag: no value, no default to show
            continue
        assert "default" in text or "required" in text, (
            f"{name} {a.option_strings or a.dest}: help shows no default: {text!r}"
        )
        if a.required or (not a.option_strings and a.nargs not in ("?", "*")):
            # a positional is required unless optional by its nargs (monitor [TARGET])
            assert a.required or a.nargs in ("+",)
            assert "required" in text, f"{name} {a.dest}: required but not said"
        valued += 1
    # the default was checked on at least one option of every command (each takes a value)
    assert valued >= 1


@pytest.mark.parametrize("name", list(COMMANDS))
def test_required_options_are_required_in_the_usage_line(name):
    _, subs = _subparsers()
    sp = subs[name]
    usage = " ".join(sp.format_usage().split())
    for a in _options(sp):
        if a.required and a.option_strings:
            flag = a.option_strings[-1]
            assert re.search(rf"(?<!\[){re.escape(flag)} ", usage), (name, flag, usage)


@pytest.mark.parametrize("name", list(COMMANDS))
def test_examples_parse_and_text_has_no_markup(name):
    p, subs = _subparsers()
    sp = subs[name]
    assert sp.epilog and sp.epilog.startswith("examples:"), name
    lines = [ln.strip() for ln in sp.epilog.splitlines()[1:] if ln.strip()]
    assert 2 <= len(lines) <= 3, (name, lines)
    for ln in lines:
        argv = shlex.split(ln)
        assert argv[:2] == ["interreality", name], ln
        ns = p.parse_args(argv[1:])  # a usage error raises: the example must parse
        assert ns.command == name
    text = sp.format_help()
    for bad in ("`", "``", ":func:", ":class:", "thin layer", "Thin layer"):
        assert bad not in text, (name, bad)


# the shared physical flags: their unit in the help, as CLI.md names them
UNITS = {
    "--beta": "[1/s]",
    "--fr": "[Hz]",
    "--dt": "[s]",
    "--duration": "[s]",
    "--phi0": "[rad]",
    "--wbar": "[dimensionless]",
    "--abar": "[dimensionless]",
    "--noise": "[rad]",
}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_physical_flags_carry_their_unit(name):
    _, subs = _subparsers()
    for a in _options(subs[name]):
        for flag in a.option_strings:
            if flag in UNITS:
                assert UNITS[flag] in a.help, (name, flag, a.help)


def test_quiet_and_verbose_on_every_subcommand():
    p, subs = _subparsers()
    for name, sp in subs.items():
        flags = {s for a in sp._actions for s in a.option_strings}
        assert {"-q", "--quiet", "-v", "--verbose"} <= flags, name


@pytest.mark.parametrize("name", list(COMMANDS))
def test_an_empty_value_is_refused_for_every_option(name, capsys, tmp_path, monkeypatch):
    # an empty value (a script's unset variable) is never read as "not given": exit 2, one
    # line naming the flag, nothing run and nothing written; in both spellings, and as a
    # positional argument
    from reports.cli import main

    monkeypatch.chdir(tmp_path)
    _, subs = _subparsers()
    flags = [
        a.option_strings[-1]
        for a in _options(subs[name])
        if a.option_strings and a.nargs != 0 and a.option_strings[-1].startswith("--")
    ]
    assert flags
    calls = [([name, f, ""], f) for f in flags] + [([name, f"{f}="], f) for f in flags]
    calls.append(([name, ""], "an argument"))
    for argv, flag in calls:
        assert main(argv) == 2, argv
        out, err = capsys.readouterr()
        assert out == ""
        assert err == f"interreality: {flag}: expected a value, found an empty one ('')\n"
    assert list(tmp_path.iterdir()) == []
