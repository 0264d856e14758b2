"""The console script ``interreality``: one subcommand per job.

Each subcommand is a module of `reports.commands` with ``HELP`` (one line),
``DESCRIPTION`` and ``EXAMPLES`` (the text of its help), ``add_parser`` (its
flags) and ``run`` (a call into the packages' functions). Exit status: 0
done, 1 runtime fault, 2 bad usage or input, 130 interrupted. No traceback
unless ``--debug``. Every subcommand takes ``-q/--quiet`` and
``-v/--verbose``, which set the level of the standard `logging` module
(messages on stderr) and switch the progress display off and on.
"""

from __future__ import annotations

import argparse
import errno
import logging
import sys

from ._common import UsageError, check_outputs_apart
from .commands import (
    calibrate,
    check_rig,
    emulate,
    identify,
    monitor,
    record_decay,
    report,
    response,
    run,
    sweep,
    tongue,
)

__all__ = ["main", "build_parser", "COMMANDS", "HelpFormatter", "configure_logging"]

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
    "monitor": monitor,
}


DESCRIPTION = "Interreality experiments: a simulated and a real pendulum coupled in real time."

EXAMPLES = """examples:
  interreality tongue --plot tongue.png
  interreality run --wbar 1.1 --abar 0.25 --realtime
  interreality report --quick
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, via main()
        prefix = "the following arguments are required: "
        if message.startswith(prefix):
            names = message[len(prefix) :]
            raise UsageError(f"{names}: expected a value, found nothing (required)")
        raise UsageError(message)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help that shows every option's default and marks the required ones.

    An option whose help text does not already say its default gets
    ``(default: VALUE)`` from its argparse default; a required option gets
    ``(required)``; a flag (no value) gets nothing. Descriptions and example
    epilogs keep their line breaks.
    """

    def __init__(self, prog, indent_increment=2, max_help_position=30, width=None):
        super().__init__(prog, indent_increment, max_help_position, width)

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default is argparse.SUPPRESS or action.nargs == 0:
            return text
        if action.required and action.option_strings:
            return text if "required" in text else f"{text} (required)"
        if "default" in text or action.default in (None, []) or not action.option_strings:
            return text
        return f"{text} (default: %(default)s)"


def add_verbosity_flags(p) -> None:
    """-q/--quiet and -v/--verbose of every subcommand."""
    g = p.add_argument_group("messages")
    g.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="only errors on stderr: no progress display, no notes or warnings",
    )
    g.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="more on stderr: -v notes of each step, -vv debugging detail (default: 0, "
        "warnings and a progress display on a terminal)",
    )


def configure_logging(quiet: bool = False, verbose: int = 0) -> None:
    """Messages of the ``interreality`` loggers on stderr at the level asked for.

    Parameters
    ----------
    quiet : bool
        Errors only.
    verbose : int
        0 warnings, 1 notes (INFO), 2 or more debugging detail (DEBUG).
    """
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO)[min(verbose, 1)]
    if verbose >= 2 and not quiet:
        level = logging.DEBUG
    root = logging.getLogger("interreality")
    root.setLevel(level)
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        h = _StderrHandler()
        h.setFormatter(logging.Formatter("interreality: %(message)s"))
        root.addHandler(h)
    root.propagate = False


class _StderrHandler(logging.StreamHandler):
    """A handler writing to whatever sys.stderr is when a message comes."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    p = _Parser(
        prog="interreality",
        description=DESCRIPTION,
        epilog=EXAMPLES,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, mod in COMMANDS.items():
        sp = sub.add_parser(
            name,
            help=mod.HELP,
            description=getattr(mod, "DESCRIPTION", None),
            epilog=getattr(mod, "EXAMPLES", None),
            formatter_class=HelpFormatter,
        )
        sp.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks"
        )
        mod.add_parser(sp)
        add_verbosity_flags(sp)
    return p


def _serve_parent() -> None:
    """A child started to serve another process (the emulator, the live view) ends with it.

    The parent names itself in the environment (`rig.parent.PARENT_ENV`);
    the variable is removed here, so that this process's own children do
    not take it for theirs.
    """
    import os

    from rig import PARENT_ENV, exit_with_parent

    pid = os.environ.pop(PARENT_ENV, None)
    if pid is None:
        return
    try:
        exit_with_parent(int(pid))
    except ValueError:  # not a process id: nothing to watch
        pass


def _refuse_empty(argv) -> None:
    """An empty argument (``--out ""``, ``--calibration=``, a positional ``""``) is refused.

    No flag of any subcommand takes an empty value: one is a script's unset
    variable, and read as "not given" it would run the job on a default (a
    report on the embedded data, a record under runs/) instead of the file
    meant.
    """
    for k, tok in enumerate(argv):
        if tok == "--":
            break
        flag = None
        if tok.startswith("--") and tok.endswith("=") and tok.count("=") == 1:
            flag = tok[:-1]
        elif tok == "":
            prev = argv[k - 1] if k else ""
            flag = prev if prev.startswith("--") and "=" not in prev else "an argument"
        if flag is not None:
            raise UsageError(f"{flag}: expected a value, found an empty one ('')")


def main(argv=None) -> int:
    """Run the command line; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default: sys.argv[1:]).
    """
    process = argv is None  # the console script (or python -m reports.cli): this process's job
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    _sigterm_as_interrupt()
    if process:
        _quick_exit.arm()
        _serve_parent()
    try:
        _refuse_empty(argv)
        args = build_parser().parse_args(argv)
        args.argv = argv  # the command line as given, for the provenance of what it writes
        if args.version:
            from stability import software_version

            print(software_version())
            return 0
        if args.command is None:
            build_parser().print_help(sys.stderr)
            return 2
        configure_logging(args.quiet, args.verbose)
        check_outputs_apart(args)
        if process:
            _one_blas_thread(COMMANDS[args.command], args)
        status = int(COMMANDS[args.command].run(args) or 0)
        quick = getattr(COMMANDS[args.command], "exit_without_teardown", None)
        if process and quick is not None and quick(args):
            _quick_exit.status = status
        return status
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
        plain = ("RigFault", "BackendError", "ProtocolError")  # their messages say it all
        name = "" if type(exc).__name__ in plain else f"{type(exc).__name__}: "
        print(f"interreality: {name}{_one_line(exc)}{kept}", file=sys.stderr)
        return 1


class _QuickExit:
    """The process's end without tearing the interpreter down, for a command that allows it.

    After a sweep, Python's own end (clearing every module and freeing the
    compiled engine's objects: numba's typing registries, LLVM's modules)
    takes 0.2-0.4 s of CPU and up to a second of wall time on a loaded
    machine, a fifth of the command's fixed start. A command whose module's
    ``exit_without_teardown(args)`` says so (its files all closed when its
    ``run`` returns) ends through `os._exit` once Python has done what matters at
    exit: threads joined (before any exit handler runs), every exit handler
    registered after this one run (atexit runs them last in, first out:
    zarr's, multiprocessing's, weakref finalizers'), and then here logging
    shut down and stdout and stderr flushed. Armed only when `main` is the
    process's entry (no ``argv`` given); the status is set only when the
    command returned, so an exception leaves Python's usual end.
    """

    def __init__(self):
        self.status: int | None = None
        self._armed = False

    def arm(self) -> None:
        """Register the exit handler (once), before the command imports anything of its own."""
        if not self._armed:
            import atexit

            atexit.register(self._end)
            self._armed = True

    def _end(self) -> None:
        if self.status is None:
            return
        import os

        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # closed, or a broken pipe: nothing more to say
                pass
        os._exit(self.status)


_quick_exit = _QuickExit()


def _one_blas_thread(command, args) -> None:
    """numpy's OpenBLAS on one thread for a command whose ``one_blas_thread(args)`` says so.

    numpy's OpenBLAS starts a worker a core at numpy's import, which spin
    about 0.1 s of CPU, taken from the start on a busy machine; a command
    that makes no BLAS call large enough for a second thread (a simulated
    sweep: the engine is compiled code; a trace's theory factors matrices of a
    few rows) does not need them. Only before
    numpy is imported (its BLAS reads ``OPENBLAS_NUM_THREADS`` when it loads)
    and only when the variable is not set already: a user's setting stands.
    Child processes the command starts inherit it.
    """
    import os

    allowed = getattr(command, "one_blas_thread", None)
    if allowed is not None and "numpy" not in sys.modules and allowed(args):
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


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
