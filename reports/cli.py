"""The console script ``interreality``: one subcommand per job.

Each subcommand is a module of `reports.commands` with ``add_parser`` (its
flags) and ``run`` (a thin call into the packages' functions). Exit status:
0 done, 1 runtime fault, 2 bad usage or input, 130 interrupted. No
traceback unless ``--debug``.
"""

from __future__ import annotations

import argparse
import errno
import sys

from ._common import UsageError
from .commands import (
    calibrate,
    check_rig,
    emulate,
    identify,
    record_decay,
    report,
    response,
    run,
    sweep,
    tongue,
)

__all__ = ["main", "build_parser", "COMMANDS"]

COMMANDS = {
    "tongue": tongue,
    "run": run,
    "record-decay": record_decay,
    "calibrate": calibrate,
    "emulate": emulate,
    "check-rig": check_rig,
    "sweep": sweep,
    "response": response,
    "identify": identify,
    "report": report,
}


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
    _sigterm_as_interrupt()
    try:
        args = build_parser().parse_args(argv)
        args.argv = argv  # the command line as given, for the provenance of what it writes
        if args.version:
            from stability import software_version

            print(software_version())
            return 0
        if args.command is None:
            build_parser().print_help(sys.stderr)
            return 2
        return int(COMMANDS[args.command].run(args) or 0)
    except KeyboardInterrupt as exc:
        rec = getattr(getattr(exc, "result", None), "record", None)
        kept = f"; record kept: {rec}" if rec else ""
        print(f"interreality: interrupted, drive at zero{kept}", file=sys.stderr)
        return 130
    except FileExistsError as exc:
        print(f"interreality: {_one_line(exc)}", file=sys.stderr)
        return 2
    except (UsageError, ValueError) as exc:
        if debug:
            raise
        print(f"interreality: {_one_line(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # a runtime fault: device, file system, solver
        if debug:
            raise
        full = _no_space(exc)
        if full is not None:
            print(f"interreality: {full}", file=sys.stderr)
            return 1
        rec = getattr(getattr(exc, "result", None), "record", None)
        kept = f"; drive at zero; record kept: {rec}" if rec else ""
        name = "" if type(exc).__name__ == "RigFault" else f"{type(exc).__name__}: "
        print(f"interreality: {name}{_one_line(exc)}{kept}", file=sys.stderr)
        return 1


def _sigterm_as_interrupt() -> None:
    """SIGTERM stops a run like Ctrl-C: safe state, record closed, exit 130."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):
        pass


def _no_space(exc: BaseException) -> str | None:
    """The message "no space left on device writing PATH" when a full disk caused ``exc``."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            msg = str(exc.strerror or "")
            if "writing" in msg:
                return msg
            where = exc.filename or "a file"
            return f"no space left on device writing {where}"
        exc = exc.__cause__ or exc.__context__
    return None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
