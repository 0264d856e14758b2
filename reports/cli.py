"""The console script ``interreality``: one subcommand per job.

Each subcommand is a module of `reports.commands` with ``add_parser`` (its
flags) and ``run`` (a thin call into the packages' functions). Exit status:
0 done, 1 runtime fault, 2 bad usage or input, 130 interrupted. No
traceback unless ``--debug``.
"""

from __future__ import annotations

import argparse
import sys

from ._common import UsageError
from .commands import tongue

__all__ = ["main", "build_parser", "COMMANDS"]

COMMANDS = {"tongue": tongue}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, via main()
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    p = _Parser(prog="interreality", description=__doc__.splitlines()[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, mod in COMMANDS.items():
        sp = sub.add_parser(name, help=mod.HELP, description=mod.__doc__)
        sp.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks"
        )
        mod.add_parser(sp)
    return p


def main(argv=None) -> int:
    """Run the command line; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default: sys.argv[1:]).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args(argv)
        if args.version:
            from ._common import software_version

            print(software_version())
            return 0
        if args.command is None:
            build_parser().print_help(sys.stderr)
            return 2
        return int(COMMANDS[args.command].run(args) or 0)
    except KeyboardInterrupt:
        print("interreality: interrupted", file=sys.stderr)
        return 130
    except (UsageError, ValueError) as exc:
        if debug:
            raise
        print(f"interreality: {_one_line(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # a runtime fault: device, file system, solver
        if debug:
            raise
        print(f"interreality: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
        return 1


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
